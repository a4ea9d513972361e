import pytest
import torch

from dp_lab import ConditionalUnet1D, UnetConfig, get_preset
from dp_lab.nets.unet1d import Conv1d


def n_params(m):
    return sum(p.numel() for p in m.parameters())


def test_paper_size_parameter_count():
    """Same architecture as the reference at the paper's size: 65,763,591 parameters."""
    m = ConditionalUnet1D(input_dim=7, global_cond_dim=38, diffusion_step_embed_dim=256,
                          down_dims=[256, 512, 1024], kernel_size=5, n_groups=8)
    assert n_params(m) == 65_763_591


def test_paper_preset_matches_the_paper():
    u = get_preset("paper").unet
    m = ConditionalUnet1D(7, 38, u.diffusion_step_embed_dim, u.down_dims, u.kernel_size, u.n_groups)
    assert n_params(m) == 65_763_591


@pytest.mark.parametrize("horizon", [4, 8, 16, 32])
def test_shapes(horizon):
    m = ConditionalUnet1D(7, 12, 32, (16, 32, 64), 5, 8)
    x = torch.randn(3, horizon, 7)
    out = m(x, torch.tensor([0, 5, 99]), torch.randn(3, 12))
    assert out.shape == (3, horizon, 7)
    # a scalar timestep is broadcast over the batch
    assert m(x, 5, torch.randn(3, 12)).shape == (3, horizon, 7)


@pytest.mark.parametrize("horizon", [2, 6, 10, 15])
def test_horizon_that_cannot_be_halved_is_a_clear_error(horizon):
    m = ConditionalUnet1D(2, 0, 32, (16, 32, 64), 5, 8)
    with pytest.raises(ValueError, match="multiple of 4"):
        m(torch.randn(1, horizon, 2), 0)


def test_bad_condition_shapes():
    m = ConditionalUnet1D(2, 4, 32, (16, 32), 3, 8)
    with pytest.raises(ValueError, match="global_cond"):
        m(torch.randn(2, 8, 2), 0, torch.randn(2, 5))
    with pytest.raises(ValueError, match="global_cond"):
        m(torch.randn(2, 8, 2), 0, None)
    with pytest.raises(ValueError, match="sample"):
        m(torch.randn(2, 8, 3), 0, torch.randn(2, 4))


def test_output_depends_on_condition_and_step_film():
    torch.manual_seed(0)
    m = ConditionalUnet1D(2, 4, 32, (16, 32), 3, 8).eval()
    x = torch.randn(2, 8, 2)
    c = torch.randn(2, 4)
    base = m(x, 3, c)
    assert not torch.allclose(base, m(x, 3, c + 1.0), atol=1e-4)
    assert not torch.allclose(base, m(x, 50, c), atol=1e-4)
    # rows are independent: GroupNorm normalises per sample, so batch composition does not leak
    torch.testing.assert_close(m(x[:1], 3, c[:1]), base[:1], atol=1e-5, rtol=0)


def test_bias_only_conditioning_is_smaller():
    a = ConditionalUnet1D(2, 4, 32, (16, 32), 3, 8, cond_predict_scale=True)
    b = ConditionalUnet1D(2, 4, 32, (16, 32), 3, 8, cond_predict_scale=False)
    assert n_params(b) < n_params(a)
    assert b(torch.randn(1, 8, 2), 1, torch.randn(1, 4)).shape == (1, 8, 2)


@pytest.mark.parametrize("cin,cout", [(3, 64), (512, 512), (64, 64)])
def test_gemm_conv_equals_nn_conv1d(cin, cout):
    """The CPU fast path computes the same convolution as nn.Conv1d, forward and backward."""
    torch.manual_seed(0)
    conv = Conv1d(cin, cout, 5, padding=2)
    x = torch.randn(4, cin, 8, requires_grad=True)
    try:
        Conv1d.use_gemm = True
        y1 = conv(x)
        g1 = torch.autograd.grad(y1.square().sum(), [x, conv.weight, conv.bias])
        Conv1d.use_gemm = False
        y2 = conv(x)
        g2 = torch.autograd.grad(y2.square().sum(), [x, conv.weight, conv.bias])
    finally:
        Conv1d.use_gemm = True
    torch.testing.assert_close(y1, y2, atol=1e-4, rtol=1e-4)
    for a, b in zip(g1, g2):
        torch.testing.assert_close(a, b, atol=1e-3, rtol=1e-4)


def test_seeded_init_is_reproducible():
    torch.manual_seed(3)
    a = ConditionalUnet1D(2, 4, 32, (16, 32), 3, 8)
    torch.manual_seed(3)
    b = ConditionalUnet1D(2, 4, 32, (16, 32), 3, 8)
    x, c = torch.randn(2, 8, 2), torch.randn(2, 4)
    assert torch.equal(a(x, 7, c), b(x, 7, c))


def test_unet_config_validation():
    with pytest.raises(ValueError, match="n_groups"):
        UnetConfig(down_dims=(60, 128))
    with pytest.raises(ValueError, match="kernel_size"):
        UnetConfig(kernel_size=4)


@pytest.mark.parametrize("cin,cout", [(3, 64), (64, 64), (512, 512)])
def test_bf16_autocast_conv_is_the_fp32_conv_to_bf16_precision(cin, cout):
    """Under bf16 autocast every conv takes the GEMM path (see Conv1d.all_gemm_under_autocast): the
    same convolution as nn.Conv1d in fp32, to bf16's ~3 significant digits, gradients fp32."""
    torch.manual_seed(0)
    conv = Conv1d(cin, cout, 5, padding=2)
    x = torch.randn(4, cin, 8, requires_grad=True)
    try:
        Conv1d.use_gemm = False
        ref = conv(x)
        g_ref = torch.autograd.grad(ref.square().sum(), [x, conv.weight, conv.bias])
    finally:
        Conv1d.use_gemm = True
    with torch.autocast("cpu", dtype=torch.bfloat16):
        y = conv(x)
    assert y.dtype == torch.bfloat16
    g = torch.autograd.grad(y.float().square().sum(), [x, conv.weight, conv.bias])
    assert (y.float() - ref).abs().max() <= 0.02 * ref.abs().max()
    for a, b in zip(g, g_ref):
        assert a.dtype == torch.float32
        assert (a - b).abs().max() <= 0.03 * b.abs().max()


def test_bf16_unet_matches_fp32():
    torch.manual_seed(0)
    net = ConditionalUnet1D(7, global_cond_dim=20, down_dims=(64, 128, 256), diffusion_step_embed_dim=64)
    x, t, c = torch.randn(8, 16, 7), torch.randint(0, 100, (8,)), torch.randn(8, 20)
    ref = net(x, t, c)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        y = net(x, t, c).float()
    assert (y - ref).abs().max() <= 0.05 * ref.abs().max()
