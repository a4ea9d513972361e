"""The toy notebook's claims, in numbers: diffusion keeps both modes, regression averages them, the
loops the notebook writes out are the library's, and where the samples' diversity comes from."""

import copy
from dataclasses import replace

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from dp_lab.studies import toy
from dp_lab.policy.diffusion import ConditionalDiffusion
from dp_lab.core.schedulers import DDPMScheduler, make_scheduler

QUERY = np.tile(np.array([[0.0, -1.0]], dtype=np.float32), (200, 1))


@pytest.fixture(scope="module")
def balanced():
    obs, paths, _ = toy.make_demos(2000, seed=0)
    return obs, paths, toy.train_diffusion(obs, paths, toy.toy_config(fast=True))


def test_demos_are_bimodal_and_valid():
    obs, paths, side = toy.make_demos(1000, seed=0)
    assert obs.shape == (1000, 2) and paths.shape == (1000, toy.HORIZON, 2)
    shares = toy.mode_shares(paths)
    assert shares["gap"] == 0.0
    assert 0.45 < shares["left"] < 0.55
    assert (toy.classify(paths) == side).all()
    assert toy.side_switches(paths) == 0.0
    assert toy.ideal_path_error(paths, obs) < 0.05  # the demos are their noise-free path plus 0.02 noise


def test_unbalanced_demos():
    _, paths, side = toy.make_demos(2000, seed=0, left_share=0.8)
    assert 0.77 < (side < 0).mean() < 0.83
    assert toy.mode_shares(paths)["gap"] == 0.0
    with pytest.raises(ValueError, match="left_share"):
        toy.make_demos(10, left_share=1.5)


def _written_out_train_step(model, optimizer, a0, obs, generator):
    """The notebook's training step, line for line."""
    scheduler = model.noise_scheduler
    eps = torch.randn(a0.shape, generator=generator)
    k = torch.randint(0, scheduler.num_train_timesteps, (len(a0),), generator=generator)
    a_k = scheduler.add_noise(a0, eps, k)
    loss = F.mse_loss(model.net(a_k, k, obs), eps)
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()
    return loss.item()


@torch.no_grad()
def _written_out_sampling_loop(net, scheduler, obs, num_steps, generator):
    """The notebook's sampling loop, line for line."""
    scheduler.set_timesteps(num_steps)
    a = torch.randn(len(obs), toy.HORIZON, 2, generator=generator)
    for k in scheduler.timesteps.tolist():
        eps_hat = net(a, torch.full((len(obs),), k), obs)
        a = scheduler.step(eps_hat, k, a, generator=generator).prev_sample
    return a


def test_written_out_loops_match_the_library():
    cfg = toy.toy_config(fast=True)
    torch.manual_seed(0)
    model = ConditionalDiffusion(2, 2, toy.HORIZON, cfg.unet, cfg.scheduler)
    obs, paths, _ = toy.make_demos(64, seed=0)
    a0, o = torch.as_tensor(paths) * 0.9, torch.as_tensor(obs)

    ours, lib = copy.deepcopy(model), copy.deepcopy(model)
    opt_ours = torch.optim.AdamW(ours.parameters(), lr=1e-3)
    opt_lib = torch.optim.AdamW(lib.parameters(), lr=1e-3)
    loss_ours = _written_out_train_step(ours, opt_ours, a0, o, torch.Generator().manual_seed(1))
    loss_lib = lib.compute_loss(a0, o, generator=torch.Generator().manual_seed(1))
    opt_lib.zero_grad()
    loss_lib.backward()
    opt_lib.step()
    assert abs(loss_ours - loss_lib.item()) <= 1e-6
    assert max((p - q).abs().max().item() for p, q in zip(ours.parameters(), lib.parameters())) <= 1e-6

    for sampler, steps in [("ddim", 10), ("ddpm", 100)]:
        sched = make_scheduler(sampler, **cfg.scheduler.scheduler_kwargs())
        a = _written_out_sampling_loop(model.net, sched, o[:8], steps, torch.Generator().manual_seed(2))
        b = model.sample(o[:8], sampler=sampler, num_inference_steps=steps, generator=torch.Generator().manual_seed(2))
        assert torch.allclose(a, b, atol=1e-6), (sampler, (a - b).abs().max())


def test_the_reports_update_is_ddpms_posterior():
    """A^{k-1} = alpha (A^k - gamma eps + N(0, sigma^2)), alpha = 1/sqrt(alpha_k), gamma = beta_k/sqrt(1 - abar_k),
    sigma^2 = alpha_k beta~_k: the DDPM step (without x_0 clipping, which the formula does not have)."""
    sched = DDPMScheduler(num_train_timesteps=100, clip_sample=False)
    sched.set_timesteps(100)
    gen = torch.Generator().manual_seed(0)
    for k in (99, 50, 10, 1):
        a_k, eps, z = (torch.randn(4, toy.HORIZON, 2, generator=gen) for _ in range(3))
        alpha_k, abar_k, abar_prev = sched.alphas[k], sched.alphas_cumprod[k], sched.alphas_cumprod[k - 1]
        beta_k = 1 - alpha_k
        alpha, gamma = 1 / alpha_k.sqrt(), beta_k / (1 - abar_k).sqrt()
        sigma2 = alpha_k * (1 - abar_prev) / (1 - abar_k) * beta_k
        mean = sched.step(eps, k, a_k, noise=torch.zeros_like(a_k)).prev_sample
        assert torch.allclose(mean, alpha * (a_k - gamma * eps), rtol=1e-4, atol=1e-5)   # float32 precision
        noisy = sched.step(eps, k, a_k, noise=z).prev_sample
        assert torch.allclose(noisy, alpha * (a_k - gamma * eps + sigma2.sqrt() * z), rtol=1e-4, atol=1e-5)
        if k >= 50:  # where alpha_k is far enough from 1 to tell: sigma^2 = beta~_k would add too much noise
            wrong = alpha * (a_k - gamma * eps + (sigma2 / alpha_k).sqrt() * z)
            assert not torch.allclose(noisy, wrong, rtol=1e-4, atol=1e-5)


@pytest.mark.full
def test_diffusion_recovers_both_modes_and_regression_does_not(balanced):
    obs, paths, result = balanced
    samples = toy.sample_paths(result, QUERY, seed=1, sampler="ddpm", num_inference_steps=100)
    shares = toy.mode_shares(samples)
    assert shares["left"] > 0.25 and shares["right"] > 0.25, shares
    assert shares["gap"] <= 0.05, shares
    assert toy.side_switches(samples) <= 0.05  # a sequence commits to one side

    regressor = toy.train_regressor(obs, paths, steps=300)
    with torch.no_grad():
        mean_path = regressor(torch.as_tensor(QUERY[:1])).numpy()
    assert toy.classify(mean_path)[0] == 0  # the average path runs into the obstacle
    assert abs(mean_path[0, toy.MIDDLE, 0]).max() < toy.RADIUS

    # the open-loop worst case: waypoint i from independent sample i mixes the modes
    single = toy.sample_single_steps(result, QUERY[:40], seed=2, sampler="ddpm", num_inference_steps=100)
    assert toy.side_switches(single) > 0.5


@pytest.mark.full   # the trained toy takes 22 s; DDIM's determinism itself is in test_schedulers
def test_ddim_is_deterministic_given_the_start_noise(balanced):
    _, _, result = balanced
    sides = toy.fixed_noise_sides(result, QUERY[0], n_starts=10, n_runs=5, seed=0, sampler="ddim", eta=0.0)
    assert (sides == sides[:, :1]).all()               # one A^K, one side
    assert (sides == -1).any() and (sides == 1).any()  # different A^K, both sides


def test_replan_demos_pair_each_position_with_the_next_waypoints():
    _, paths, _ = toy.make_demos(3, seed=0)
    obs, chunks = toy.replan_demos(paths, horizon=8)
    assert obs.shape == (3 * 15, 2) and chunks.shape == (3 * 15, 8, 2)
    np.testing.assert_array_equal(obs[0], paths[0, 0])           # demo 0 at waypoint 0 ...
    np.testing.assert_array_equal(chunks[0], paths[0, 1:9])      # ... and its next 8 waypoints
    np.testing.assert_array_equal(obs[15 + 3], paths[1, 3])      # demo 1 at waypoint 3
    np.testing.assert_array_equal(chunks[14], np.repeat(paths[0, -1:], 8, axis=0))  # the last: padded with the goal
    np.testing.assert_array_equal(chunks[10, :5], paths[0, 11:])
    np.testing.assert_array_equal(chunks[10, 5:], np.repeat(paths[0, -1:], 3, axis=0))



def test_closed_loop_starts_where_told_and_checks_its_action_steps():
    _, paths, _ = toy.make_demos(64, seed=0)
    obs, chunks = toy.replan_demos(paths, horizon=4)
    cfg = toy.toy_config(fast=True, horizon=4)
    result = toy.train_diffusion(obs, chunks, replace(cfg, train=replace(cfg.train, num_steps=2, warmup_steps=1)))
    starts = np.array([[0.1, -1.0], [-0.1, -1.0]], dtype=np.float32)
    for ta in (1, 3, 4):
        executed = toy.closed_loop(result, starts, n_action_steps=ta, seed=0)
        assert executed.shape == (2, toy.HORIZON, 2)
        np.testing.assert_array_equal(executed[:, 0], starts)
    with pytest.raises(ValueError, match="n_action_steps"):
        toy.closed_loop(result, starts, n_action_steps=5)


def test_unet_figure_draws_every_level():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import FancyBboxPatch

    from dp_lab.config import UnetConfig

    for down_dims in [(32, 64), (32, 64, 128)]:
        model = ConditionalDiffusion(2, 2, toy.HORIZON, UnetConfig(down_dims=down_dims, diffusion_step_embed_dim=64))
        fig, ax = plt.subplots()
        toy.draw_unet(ax, model.net)
        n = len(down_dims)
        boxes = [p for p in ax.patches if isinstance(p, FancyBboxPatch)]
        # input, output, condition, final conv, mid, and one box per down and per up level
        assert len(boxes) == 5 + n + (n - 1)
        texts = " ".join(t.get_text() for t in ax.texts)
        assert f"{down_dims[-2]}->{down_dims[-1]}" in texts and "FiLM scale and bias" in texts
        plt.close(fig)


@pytest.mark.full
def test_the_film_study_runs_and_its_shipped_result_backs_the_notebook():
    """The study's rows (fast mode here), and the shipped full-size study that notebook 01 shows: FiLM's
    closed-loop paths lie closer to the demos than the bias-only model's, for every training seed."""
    import json
    from pathlib import Path

    from dp_lab.studies import toy_film

    out = toy_film.film_study(seeds=(0,), fast=True, progress=False)
    assert [(r["seed"], r["film"]) for r in out["rows"]] == [(0, True), (0, False)]
    for r in out["rows"]:
        assert r["steps"] == toy_film.FAST_STEPS and 0 <= r["hit"] <= 1 and r["nearest_demo"] > 0
        assert abs(r["left"] + r["right"] + r["hit"] - 1) < 1e-9
    with pytest.raises(ValueError, match="distinct"):
        toy_film.film_study(seeds=(1, 1), fast=True)
    shipped = json.loads((Path(__file__).resolve().parents[1] / "data" / "studies" / "toy_film.json").read_text())
    assert shipped["study"] == "film" and not shipped["fast"] and len(shipped["seeds"]) >= 2
    assert shipped["command"].startswith("python -m dp_lab study film")
    for seed in shipped["seeds"]:
        film, bias = ({r["film"]: r for r in shipped["rows"] if r["seed"] == seed}[k] for k in (True, False))
        assert film["steps"] == bias["steps"] == toy_film.FULL_STEPS
        assert film["nearest_demo"] < bias["nearest_demo"] and film["final_loss"] < bias["final_loss"]
