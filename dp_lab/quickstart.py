"""``python -m dp_lab quickstart``: the course's main job, end to end, with no arguments.

For now it is the 2D multimodal toy: train a diffusion model and an MSE regressor on the same
demos, sample both at an observation with two valid answers, and save the comparison figure.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from . import toy


def run_toy(out: Path, fast: bool = False, n_demos: int = 2000, n_samples: int = 200) -> dict:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    obs, paths, _ = toy.make_demos(n_demos, seed=0)
    cfg = toy.toy_config(fast)
    result = toy.train_diffusion(obs, paths, cfg, progress=True)
    regressor = toy.train_regressor(obs, paths, steps=300 if fast else 1000)

    query = np.tile(np.array([[0.0, -1.0]], dtype=np.float32), (n_samples, 1))
    diff_paths = toy.sample_paths(result, query, seed=1)
    with torch.no_grad():
        reg_paths = regressor(torch.as_tensor(query)).numpy()

    fig, axes = plt.subplots(1, 3, figsize=(10, 3.6))
    toy.plot_paths(axes[0], paths[np.abs(obs[:, 0]) < 0.05], "demos (start x = 0)")
    toy.plot_paths(axes[1], reg_paths[:1], "MSE regression", alpha=1.0)
    toy.plot_paths(axes[2], diff_paths, "diffusion (DDIM-10)")
    fig.tight_layout()
    figure = out / "toy_modes.png"
    fig.savefig(figure, dpi=120)
    plt.close(fig)

    summary = {"figure": str(figure), "config": cfg.to_dict(), "train_seconds": result.seconds,
               "diffusion": toy.mode_shares(diff_paths), "regressor": toy.mode_shares(reg_paths)}
    (out / "toy_summary.json").write_text(json.dumps(summary, indent=2))
    return summary
