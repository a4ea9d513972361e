"""The toy with fewer steps: DDPM, DDIM and flow side by side, and what one step does to two modes (notebook 08).

Three models learn notebook 01's go-around-the-obstacle task from the same demos:

* ``epsilon``: DDPM's noise prediction (notebook 01's model), sampled by DDPM-100, DDIM-10 and DDIM-1;
* ``flow``: flow matching's velocity on straight paths (:mod:`dp_lab.core.flow`), Euler at 10, 2 and 1 steps;
* ``reflow``: a flow student of the epsilon model's DDIM-10 (:func:`.toy.train_diffusion` with a
  teacher): trained on the teacher's (noise, path) pairs, whose straight lines cross less.

Each samples paths from the same unseen starts and the same starting noise. A row says which side
each path takes (``left``, ``right``, or ``hit``: through the obstacle, the average of the two),
how straight the sampler's own path from noise to result is (:func:`dp_lab.core.flow.straightness`,
in the network's units: 1 is a straight line, DDPM's injected noise makes it far more), and how far
each path is from the demo on its side (``ideal_path``, world units). With the reference's
("leading") step spacing DDIM-1 takes its one step at k = 0, where the network takes its input for
an almost clean path, so it returns the noise itself, clipped. One Euler step of an exact flow
lands on the mean of the two sides, into the obstacle (``tests/test_flow.py`` shows it on a
Gaussian); the question is whether the learned flow does, and whether one step of the reflow
student keeps both sides::

    python -m dp_lab study toy-steps --json data/studies/toy_steps.json --plot data/studies/toy_steps.png
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
import torch

from . import toy

__all__ = ["SAMPLERS", "toy_steps_config", "train_toy_models", "sampler_row", "toy_steps_study", "plot_toy_steps"]

SAMPLERS = {"epsilon": (("ddpm", 100), ("ddim", 10), ("ddim", 1)),
            "flow": (("euler", 10), ("euler", 2), ("euler", 1)),
            "reflow": (("euler", 10), ("euler", 2), ("euler", 1))}


def toy_steps_config(objective: str, fast: bool = False, seed: int = 0, train_steps: int | None = None):
    """Notebook 01's toy config with ``objective`` ("epsilon" or "flow"), training ``seed`` and, if given,
    ``train_steps``."""
    cfg = toy.toy_config(fast=fast)
    train = replace(cfg.train, seed=seed, **({"num_steps": train_steps} if train_steps else {}))
    return replace(cfg, model=replace(cfg.model, objective=objective), train=train)


def train_toy_models(demos: int = 400, fast: bool = False, seed: int = 0, progress: bool = False,
                     train_steps: int | None = None) -> dict:
    """{"epsilon", "flow", "reflow"}: ToyResults trained on the same ``demos`` demos (the reflow student on
    4,096 of the epsilon model's DDIM-10 couplings, for the same number of steps)."""
    obs, paths, _ = toy.make_demos(demos, seed=seed)
    cfg = {k: toy_steps_config(k, fast, seed, train_steps) for k in ("epsilon", "flow")}
    eps = toy.train_diffusion(obs, paths, cfg["epsilon"], progress)
    flow = toy.train_diffusion(obs, paths, cfg["flow"], progress)
    reflow = toy.train_diffusion(obs, paths, cfg["flow"], progress, teacher=eps)
    return {"epsilon": eps, "flow": flow, "reflow": reflow}


def sampler_row(result: toy.ToyResult, starts: np.ndarray, sampler: str, steps: int, seed: int = 0) -> dict:
    """One model and sampler from ``starts`` (N, 2), the same noise for every row of one seed."""
    from ..core.flow import straightness

    t0 = time.perf_counter()
    paths, denoising = toy.sample_paths(result, starts, seed=seed, return_path=True, sampler=sampler,
                                        num_inference_steps=steps)
    seconds = time.perf_counter() - t0
    norm = result.act_norm.normalize(torch.as_tensor(denoising))   # the sampler's own path, in network units
    shares = toy.mode_shares(paths)
    return {"sampler": sampler, "steps": steps, "left": shares["left"], "right": shares["right"],
            "hit": shares["gap"], "straightness": float(straightness(norm).mean()),
            "ideal_path": toy.ideal_path_error(paths, starts), "sample_seconds": seconds}


def toy_steps_study(fast: bool = False, seed: int = 0, starts: int = 200, demos: int = 400,
                    models: dict | None = None, train_steps: int | None = None) -> dict:
    """Every model of :func:`train_toy_models` with each of its :data:`SAMPLERS` from ``starts`` unseen
    start points: {"rows": [{"model", "sampler", "steps", "left", "right", "hit", "straightness", ...}]}."""
    models = models or train_toy_models(demos, fast, seed, train_steps=train_steps)
    points, _, _ = toy.make_demos(starts, seed=seed + 1000)   # starts no demo began from
    rows = []
    for name, result in models.items():
        for sampler, steps in SAMPLERS[name]:
            row = sampler_row(result, points, sampler, steps, seed)
            rows.append({"model": name, **row, "train_seconds": result.seconds,
                         "train_steps": len(result.losses)})
    return {"fast": fast, "seed": seed, "starts": starts, "demos": demos, "rows": rows}


def plot_toy_steps(study: dict):
    """Left: each row's share of paths on each side and through the obstacle; right: the straightness."""
    import matplotlib.pyplot as plt

    rows = study["rows"]
    labels = [f"{r['model']}\n{r['sampler']}-{r['steps']}" for r in rows]
    x = np.arange(len(rows))
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 3.6))
    bottom = np.zeros(len(rows))
    for key, colour in (("left", "tab:blue"), ("right", "tab:orange"), ("hit", "tab:red")):
        v = np.array([r[key] for r in rows])
        a.bar(x, v, bottom=bottom, color=colour, label=key)
        bottom += v
    a.set(ylabel=f"share of {study['starts']} paths", ylim=(0, 1.02))
    a.set_xticks(x, labels, fontsize=6)
    a.legend(fontsize=7, loc="upper right")
    b.bar(x, [r["straightness"] for r in rows], color="0.5")
    b.axhline(1, color="k", lw=0.8, ls=":")
    b.set(ylabel="path length / chord (1: straight)", yscale="log")
    b.set_xticks(x, labels, fontsize=6)
    fig.tight_layout()
    return fig
