"""The toy notebook's claim, in numbers: diffusion keeps both modes, regression averages them."""

import numpy as np
import torch

from dp_lab import toy


def test_demos_are_bimodal_and_valid():
    obs, paths, side = toy.make_demos(1000, seed=0)
    assert obs.shape == (1000, 2) and paths.shape == (1000, toy.HORIZON, 2)
    shares = toy.mode_shares(paths)
    assert shares["gap"] == 0.0
    assert 0.45 < shares["left"] < 0.55
    assert (toy.classify(paths) == side).all()
    assert toy.side_switches(paths) == 0.0


def test_diffusion_recovers_both_modes_and_regression_does_not():
    obs, paths, _ = toy.make_demos(2000, seed=0)
    result = toy.train_diffusion(obs, paths, toy.toy_config(fast=True))
    query = np.tile(np.array([[0.0, -1.0]], dtype=np.float32), (200, 1))

    samples = toy.sample_paths(result, query, seed=1, sampler="ddpm", num_inference_steps=100)
    shares = toy.mode_shares(samples)
    assert shares["left"] > 0.25 and shares["right"] > 0.25, shares
    assert shares["gap"] <= 0.05, shares
    assert toy.side_switches(samples) <= 0.05  # a sequence commits to one side

    regressor = toy.train_regressor(obs, paths, steps=300)
    with torch.no_grad():
        mean_path = regressor(torch.as_tensor(query[:1])).numpy()
    assert toy.classify(mean_path)[0] == 0  # the average path runs into the obstacle
    assert abs(mean_path[0, toy.MIDDLE, 0]).max() < toy.RADIUS

    # committing one waypoint at a time mixes the modes
    single = toy.sample_single_steps(result, query[:40], seed=2, sampler="ddpm", num_inference_steps=100)
    assert toy.side_switches(single) > 0.5
