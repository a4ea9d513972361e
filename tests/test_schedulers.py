"""Our DDPM/DDIM against diffusers' schedulers, step by step over whole trajectories."""

import itertools

import pytest
import torch

diffusers = pytest.importorskip("diffusers")

from dp_lab.core.schedulers import DDIMScheduler, DDPMScheduler, make_betas, make_scheduler

TOL = 1e-5


def fake_model(x: torch.Tensor, t: int) -> torch.Tensor:
    """A fixed, smooth stand-in for a network: the same output for both schedulers."""
    return torch.tanh(0.7 * x + 0.01 * t) - 0.3 * torch.sin(x)


CONFIGS = list(itertools.product(
    [10, 100],                          # num_train_timesteps
    ["linear", "squaredcos_cap_v2"],    # beta_schedule
    ["epsilon", "sample", "v_prediction"],
    [(True, 1.0), (True, 0.5), (False, 1.0)],  # clip_sample, clip_sample_range
))


def kwargs_of(T, schedule, pred, clip):
    return dict(num_train_timesteps=T, beta_schedule=schedule, prediction_type=pred,
                clip_sample=clip[0], clip_sample_range=clip[1])


@pytest.mark.parametrize("T,schedule,pred,clip", CONFIGS)
def test_betas_and_add_noise_match_diffusers(T, schedule, pred, clip):
    ours = DDPMScheduler(**kwargs_of(T, schedule, pred, clip))
    ref = diffusers.DDPMScheduler(**kwargs_of(T, schedule, pred, clip))
    torch.testing.assert_close(ours.alphas_cumprod, ref.alphas_cumprod, atol=TOL, rtol=0)
    g = torch.Generator().manual_seed(0)
    x0 = torch.randn(32, 16, 7, generator=g)
    noise = torch.randn(32, 16, 7, generator=g)
    k = torch.randint(0, T, (32,), generator=g)
    torch.testing.assert_close(ours.add_noise(x0, noise, k), ref.add_noise(x0, noise, k), atol=TOL, rtol=0)
    if pred == "v_prediction":
        torch.testing.assert_close(ours.get_velocity(x0, noise, k), ref.get_velocity(x0, noise, k),
                                   atol=TOL, rtol=0)


def run_trajectory(sched, steps, seed, step_kwargs, ours: bool):
    sched.set_timesteps(steps)
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(4, 16, 2, generator=g)
    path = [x]
    for t in sched.timesteps:
        out = sched.step(fake_model(x, int(t)), t if ours else int(t), x, generator=g, **step_kwargs)
        x = out.prev_sample
        path.append(x)
    return torch.stack(path)


@pytest.mark.parametrize("T,schedule,pred,clip", CONFIGS)
@pytest.mark.parametrize("variance_type", ["fixed_small", "fixed_small_log", "fixed_large"])
def test_ddpm_trajectory_matches_diffusers(T, schedule, pred, clip, variance_type):
    kw = kwargs_of(T, schedule, pred, clip)
    for steps in sorted({T, max(1, T // 3), 1}):
        ours = run_trajectory(DDPMScheduler(**kw, variance_type=variance_type), steps, 1, {}, True)
        ref = run_trajectory(diffusers.DDPMScheduler(**kw, variance_type=variance_type), steps, 1, {}, False)
        assert ours.shape == ref.shape
        torch.testing.assert_close(ours, ref, atol=TOL, rtol=0)
        assert torch.isfinite(ours).all()


@pytest.mark.parametrize("T,schedule,pred,clip", CONFIGS)
@pytest.mark.parametrize("eta", [0.0, 0.5, 1.0])
def test_ddim_trajectory_matches_diffusers(T, schedule, pred, clip, eta):
    kw = kwargs_of(T, schedule, pred, clip)
    for steps in sorted({T, max(1, T // 4), 2, 1}):
        ours = run_trajectory(DDIMScheduler(**kw), steps, 2, {"eta": eta}, True)
        ref = run_trajectory(diffusers.DDIMScheduler(**kw), steps, 2, {"eta": eta}, False)
        torch.testing.assert_close(ours, ref, atol=TOL, rtol=0)


@pytest.mark.parametrize("spacing", ["leading", "trailing"])
def test_timesteps_match_diffusers(spacing):
    for T in (10, 100, 1000):
        for steps in sorted({1, 2, 3, 5, 7, 10, T // 3, T}):
            for ours, ref in ((DDIMScheduler(num_train_timesteps=T, timestep_spacing=spacing),
                               diffusers.DDIMScheduler(num_train_timesteps=T, timestep_spacing=spacing)),
                              (DDPMScheduler(num_train_timesteps=T, timestep_spacing=spacing),
                               diffusers.DDPMScheduler(num_train_timesteps=T, timestep_spacing=spacing))):
                ours.set_timesteps(steps)
                ref.set_timesteps(steps)
                assert ours.timesteps.tolist() == ref.timesteps.tolist(), (T, steps)
    one = DDIMScheduler(num_train_timesteps=100, timestep_spacing=spacing)
    one.set_timesteps(1)   # DDIM-1: at k = 0 (leading, the reference's), or from pure noise at k = K - 1 (trailing)
    assert one.timesteps.tolist() == ([0] if spacing == "leading" else [99])


def test_trailing_takes_n_steps_where_diffusers_takes_one_more_at_minus_one():
    for n in (29, 31, 58, 62, 97):   # K / n rounds down in floating point: arange gives n + 1
        ours = DDIMScheduler(num_train_timesteps=100, timestep_spacing="trailing")
        ref = diffusers.DDIMScheduler(num_train_timesteps=100, timestep_spacing="trailing")
        ours.set_timesteps(n)
        ref.set_timesteps(n)
        assert len(ref.timesteps) == n + 1 and int(ref.timesteps[-1]) == -1
        assert ours.timesteps.tolist() == ref.timesteps[:n].tolist() and int(ours.timesteps.min()) >= 0


@pytest.mark.parametrize("T,schedule,pred,clip", CONFIGS[::5])
def test_trailing_trajectories_match_diffusers(T, schedule, pred, clip):
    kw = {**kwargs_of(T, schedule, pred, clip), "timestep_spacing": "trailing"}
    for steps in sorted({T, max(1, T // 3), 3, 2, 1}):
        for ours, ref, extra in ((DDIMScheduler(**kw), diffusers.DDIMScheduler(**kw), {"eta": 0.5}),
                                 (DDPMScheduler(**kw), diffusers.DDPMScheduler(**kw), {})):
            a = run_trajectory(ours, steps, 3, extra, True)
            b = run_trajectory(ref, steps, 3, extra, False)
            torch.testing.assert_close(a, b, atol=TOL, rtol=0)


def test_explicit_noise_equals_generator_noise():
    """An injected noise tensor gives exactly the step the generator would have given."""
    s = DDPMScheduler(num_train_timesteps=50)
    x = torch.randn(3, 8, 2)
    eps = torch.randn(3, 8, 2)
    z = torch.randn(3, 8, 2, generator=torch.Generator().manual_seed(5))
    a = s.step(eps, 20, x, generator=torch.Generator().manual_seed(5)).prev_sample
    b = s.step(eps, 20, x, noise=z).prev_sample
    assert torch.equal(a, b)
    c = s.step(eps, 20, x, noise=torch.zeros_like(z)).prev_sample
    assert not torch.allclose(a, c)  # the noise term is really there
    with pytest.raises(ValueError, match="shape"):
        s.step(eps, 20, x, noise=torch.zeros(2, 2))


def test_ddim_eta0_is_deterministic_and_inverts_add_noise():
    """With a perfect eps-model, one DDIM step from k straight to the end recovers x_0 exactly."""
    s = DDIMScheduler(num_train_timesteps=100, clip_sample=False)
    s.set_timesteps(1)
    x0 = torch.randn(5, 16, 3)
    eps = torch.randn(5, 16, 3)
    k = int(s.timesteps[0])
    xk = s.add_noise(x0, eps, torch.full((5,), k))
    out = s.step(eps, k, xk)
    torch.testing.assert_close(out.prev_sample, x0, atol=1e-4, rtol=0)


def test_bad_arguments():
    with pytest.raises(ValueError, match="beta_schedule"):
        make_betas(10, "quadratic")
    with pytest.raises(ValueError, match="prediction_type"):
        DDPMScheduler(prediction_type="noise")
    with pytest.raises(ValueError, match="num_inference_steps"):
        DDIMScheduler(num_train_timesteps=10).set_timesteps(11)
    with pytest.raises(ValueError, match="scheduler"):
        make_scheduler("euler")
    with pytest.raises(ValueError, match="timestep_spacing 'linspace'"):
        DDIMScheduler(timestep_spacing="linspace")
