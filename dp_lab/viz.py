"""Small matplotlib helpers the notebooks share: image grids and the T_o / T_a / T_p timeline."""

from __future__ import annotations

import numpy as np

__all__ = ["image_grid", "plot_horizons", "plot_compression"]


def image_grid(images, ncols: int = 5, titles=None, size: float = 1.8):
    """Show images (N, H, W, 3) uint8 in a grid; returns the figure."""
    import matplotlib.pyplot as plt

    images = list(images)
    nrows = max(1, -(-len(images) // ncols))
    fig, axes = plt.subplots(nrows, ncols, figsize=(size * ncols, size * nrows), squeeze=False)
    for i, ax in enumerate(axes.flat):
        ax.axis("off")
        if i < len(images):
            ax.imshow(images[i])
            if titles is not None:
                ax.set_title(titles[i], fontsize=8)
    fig.tight_layout()
    return fig


def plot_horizons(actions: np.ndarray, n_obs_steps: int, n_action_steps: int, dims=(0, 1, 2),
                  names=("dx", "dy", "dz"), ax=None):
    """Draw one training window's actions (T_p, D_a) with the observed, executed and predicted spans."""
    import matplotlib.pyplot as plt

    horizon = len(actions)
    ax = ax or plt.subplots(figsize=(8, 3))[1]
    t = np.arange(horizon)
    ax.axvspan(-0.5, n_obs_steps - 0.5, color="tab:green", alpha=0.15, label=f"observed: T_o = {n_obs_steps}")
    start = n_obs_steps - 1
    ax.axvspan(start - 0.4, start + n_action_steps - 0.6, color="tab:orange", alpha=0.2,
               label=f"executed: T_a = {n_action_steps}")
    for d, name in zip(dims, names):
        ax.plot(t, actions[:, d], "o-", ms=3, label=name)
    ax.set_xlim(-0.5, horizon - 0.5)
    ax.set_xticks(t)
    ax.set_xlabel(f"step in the window (predicted: T_p = {horizon})")
    ax.set_ylabel("action")
    ax.legend(fontsize=7, ncol=2, loc="upper right")
    return ax


def plot_compression(report: dict, ax=None):
    """Bar chart of raw against stored bytes per key, from ReplayBuffer.compression_report()."""
    import matplotlib.pyplot as plt

    keys = sorted(report, key=lambda k: -report[k]["raw_bytes"])[:8]
    raw = np.array([report[k]["raw_bytes"] for k in keys]) / 2**20
    stored = np.array([report[k]["stored_bytes"] for k in keys]) / 2**20
    ax = ax or plt.subplots(figsize=(7, 3))[1]
    y = np.arange(len(keys))
    ax.barh(y - 0.2, raw, 0.4, label="raw")
    ax.barh(y + 0.2, stored, 0.4, label="on disk")
    ax.set_yticks(y, keys, fontsize=8)
    ax.invert_yaxis()
    ax.set_xlabel("MiB")
    ax.legend()
    return ax


def plot_metrics(metrics_path, axes=None):
    """Plot a run's metrics.jsonl: loss and val_loss, and the sampled-action MSE, against step."""
    import json

    import matplotlib.pyplot as plt

    rows = [json.loads(line) for line in open(metrics_path)]
    if axes is None:
        _, axes = plt.subplots(1, 2, figsize=(9, 3))
    step = [r["step"] for r in rows]
    axes[0].plot(step, [r["loss"] for r in rows], label="train loss")
    val = [(r["step"], r["val_loss"]) for r in rows if r.get("val_loss") is not None]
    if val:
        axes[0].plot(*zip(*val), "o-", ms=3, label="val_loss (held-out episodes)")
    axes[0].set_yscale("log")
    axes[0].set_xlabel("step")
    axes[0].legend(fontsize=8)
    mse = [(r["step"], r["train_action_mse_error"]) for r in rows if "train_action_mse_error" in r]
    if mse:
        axes[1].plot(*zip(*mse), "o-", ms=3, color="tab:green")
    axes[1].set_yscale("log")
    axes[1].set_xlabel("step")
    axes[1].set_title("train_action_mse_error (sampled chunk vs demo)", fontsize=9)
    return axes
