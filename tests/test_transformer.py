"""The DP-T backbone: the reference's size, causal masks, decay groups, and the whole policy path with it."""

import subprocess
import sys

import pytest
import torch
from torch import nn

from dp_lab.policy.checkpoint import export_checkpoint, load_checkpoint, load_policy
from dp_lab.config import Config, ModelConfig, TransformerConfig, get_preset, with_overrides
from dp_lab.policy.diffusion import ConditionalDiffusion
from dp_lab.nets.transformer import TransformerForDiffusion
from dp_lab.training.loop import train



def test_the_papers_size_has_the_reference_parameter_count():
    """input/output 7, T_p 16, T_o 2, 38 obs features a step, 8 layers, 4 heads, width 256, no
    condition encoder layers: the reference TransformerForDiffusion has 8,972,295 parameters."""
    net = TransformerForDiffusion(7, 7, horizon=16, n_obs_steps=2, cond_dim=38, n_layer=8, n_head=4, n_emb=256,
                                  n_cond_layers=0)
    assert sum(p.numel() for p in net.parameters()) == 8_972_295
    # and the config's defaults are that network
    cd = ConditionalDiffusion(7, 76, 16, backbone="transformer", transformer=TransformerConfig(), n_obs_steps=2)
    assert sum(p.numel() for p in cd.parameters()) == 8_972_295


def small(causal=True, n_cond_layers=0):
    torch.manual_seed(0)
    return TransformerForDiffusion(3, 3, horizon=8, n_obs_steps=2, cond_dim=5, n_layer=2, n_head=2, n_emb=32,
                                   causal_attn=causal, n_cond_layers=n_cond_layers).eval()


@pytest.mark.parametrize("n_cond_layers", [0, 1])
def test_a_future_action_token_does_not_change_an_earlier_output(n_cond_layers):
    net = small(n_cond_layers=n_cond_layers)
    x, cond, k = torch.randn(4, 8, 3), torch.randn(4, 10), torch.tensor([0, 10, 50, 99])
    with torch.no_grad():
        y = net(x, k, cond)
        assert y.shape == (4, 8, 3)
        for j in range(8):
            x2 = x.clone()
            x2[:, j] += 1.0
            d = (net(x2, k, cond) - y).abs().amax(dim=(0, 2))
            assert torch.all(d[:j] == 0), (j, d)      # tokens before j never see token j
            assert torch.all(d[j:j + 1] > 1e-4), (j, d)
        # observation step 1 (the current one) is hidden from action token 0 only. (With a transformer
        # encoder over the condition, n_cond_layers > 0, the condition tokens mix first, as in the reference.)
        c2 = cond.reshape(4, 2, 5).clone()
        c2[:, 1] += 1.0
        d = (net(x, k, c2) - y).abs().amax(dim=(0, 2))
        assert torch.all(d[1:] > 1e-5), d
        assert (d[0] == 0) == (n_cond_layers == 0), d
        # the diffusion step reaches every token
        assert torch.all((net(x, k + 1, cond) - y).abs().amax(dim=(0, 2)) > 1e-6)


def test_without_the_causal_mask_every_token_sees_the_whole_chunk():
    net = small(causal=False)
    x, cond, k = torch.randn(2, 8, 3), torch.randn(2, 10), torch.tensor([5, 5])
    with torch.no_grad():
        x2 = x.clone()
        x2[:, -1] += 1.0
        assert torch.all((net(x2, k, cond) - net(x, k, cond)).abs().amax(dim=(0, 2)) > 1e-6)


def test_cond_may_be_flat_or_per_step_and_bad_lengths_are_refused():
    net = small()
    x, cond = torch.randn(2, 8, 3), torch.randn(2, 2, 5)
    with torch.no_grad():
        torch.testing.assert_close(net(x, 7, cond), net(x, torch.tensor([7, 7]), cond.reshape(2, 10)))
    with pytest.raises(ValueError, match="T_p=8"):
        net(torch.randn(2, 6, 3), 7, cond)
    with pytest.raises(ValueError, match="T_o=3 equal steps"):
        ConditionalDiffusion(3, 10, 8, backbone="transformer", n_obs_steps=3)


def test_weight_decay_groups_are_the_papers():
    net = small()
    decay, no_decay = net.optim_groups(1e-3)
    assert decay["weight_decay"] == 1e-3 and no_decay["weight_decay"] == 0.0
    ids = lambda ps: {id(p) for p in ps}
    assert ids(decay["params"]) | ids(no_decay["params"]) == ids(net.parameters())
    assert not ids(decay["params"]) & ids(no_decay["params"])
    assert ids([net.pos_emb, net.cond_pos_emb, net.ln_f.weight, net.head.bias]) <= ids(no_decay["params"])
    linear_weights = [m.weight for m in net.modules() if isinstance(m, nn.Linear)]
    attn = [m.in_proj_weight for m in net.modules() if isinstance(m, nn.MultiheadAttention)]
    assert ids(decay["params"]) == ids(linear_weights + attn)


def test_config_parts_are_typed_and_old_configs_read_as_the_unet():
    with pytest.raises(ValueError, match="ModelConfig.backbone"):
        ModelConfig(backbone="mlp")
    with pytest.raises(ValueError, match="n_emb.*divisible by n_head"):
        TransformerConfig(n_emb=30, n_head=4)
    with pytest.raises(ValueError, match="p_drop_attn"):
        with_overrides(get_preset("lift_lowdim"), ["transformer.p_drop_attn=1.5"])
    old = get_preset("lift_lowdim").to_dict()
    del old["model"], old["transformer"]    # a checkpoint from before the transformer
    assert Config.from_dict(old).model.backbone == "unet"
    assert get_preset("lift_lowdim_transformer").model.backbone == "transformer"


TINY_T = ["model.backbone=transformer", "transformer.n_layer=2", "transformer.n_head=2", "transformer.n_emb=32",
          "train.batch_size=16", "train.num_steps=6", "train.warmup_steps=2", "train.val_every=3",
          "train.sample_every=3", "train.checkpoint_every=3"]


@pytest.fixture
def buffer_path(sample_zarr):   # the shipped sample as a zarr, built once a run (conftest.py)
    return sample_zarr


def test_a_transformer_policy_trains_resumes_exactly_and_exports(buffer_path, tmp_path):
    cfg = with_overrides(get_preset("lift_lowdim_transformer"), TINY_T)
    train(cfg, buffer_path, tmp_path / "full", progress=False)
    train(cfg, buffer_path, tmp_path / "part", progress=False, stop_at=3)
    train(cfg, buffer_path, tmp_path / "part", progress=False)
    a, b = (load_checkpoint(tmp_path / r / "checkpoint.pt") for r in ("full", "part"))
    assert a["step"] == b["step"] == 6
    for k in a["model"]:
        torch.testing.assert_close(a["model"][k], b["model"][k], atol=1e-5, rtol=1e-5, msg=k)
    # the optimiser kept the paper's groups: decayed weights at 1e-3, the rest undecayed
    assert [g["weight_decay"] for g in a["optimizer"]["param_groups"]] == [1e-3, 0.0]
    policy = load_policy(tmp_path / "full" / "checkpoint.pt")
    assert isinstance(policy.diffusion.net, TransformerForDiffusion)
    obs = {k: torch.zeros(3, 2, policy.shapes[k]) for k in policy.obs_keys}
    out = policy.predict_action(obs, generator=torch.Generator().manual_seed(0))
    assert out["action"].shape == (3, policy.n_action_steps, 7) and torch.isfinite(out["action_pred"]).all()
    small_copy = export_checkpoint(tmp_path / "full" / "checkpoint.pt", tmp_path / "small.pt")
    again = load_policy(small_copy).predict_action(obs, generator=torch.Generator().manual_seed(0))
    torch.testing.assert_close(again["action"], out["action"], atol=2e-2, rtol=0)   # fp16 weights


def test_an_image_policy_keeps_its_encoders_at_the_train_decay(buffer_path, tmp_path):
    cfg = with_overrides(get_preset("lift_lowdim_transformer"), TINY_T + [
        "obs.lowdim_keys=[\"robot0_eef_pos\"]", "obs.image_keys=[\"agentview_image\"]", "obs.image_channels=[8,8,8]",
        "obs.num_keypoints=4", "obs.image_feature_dim=8", "train.num_steps=2", "train.batch_size=4"])
    train(cfg, buffer_path, tmp_path / "img", progress=False)
    groups = load_checkpoint(tmp_path / "img" / "checkpoint.pt")["optimizer"]["param_groups"]
    assert [g["weight_decay"] for g in groups] == [1e-3, 0.0, cfg.train.weight_decay]


@pytest.mark.full
def test_the_command_line_trains_and_evaluates_a_transformer(buffer_path, tmp_path):
    run = [sys.executable, "-m", "dp_lab"]
    subprocess.run(run + ["train", "--dataset", str(buffer_path), "--config", "lift_lowdim_transformer",
                          "--out", str(tmp_path / "cli"), "--set", *TINY_T], check=True, capture_output=True)
    r = subprocess.run(run + ["eval", "--checkpoint", str(tmp_path / "cli" / "checkpoint.pt"), "--episodes", "1",
                              "--max-steps", "8", "--json", str(tmp_path / "eval.json")],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    import json
    res = json.loads((tmp_path / "eval.json").read_text())
    assert res["episodes"] == 1 and res["inference_ms"] > 0
