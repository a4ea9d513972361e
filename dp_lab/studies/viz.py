"""The plots the notebooks share: image grids, the T_o / T_a / T_p timeline, training metrics, the
studies' results, planned chunks, failure phases and the workspace. (A study with a plot of its own keeps it
beside it: the learning curve in :mod:`.curves`, the toy's FiLM ablation in :mod:`.toy_film`, the grid in
:mod:`.design_grid`.)"""

from __future__ import annotations

import numpy as np

__all__ = ["image_grid", "plot_horizons", "plot_compression", "plot_metrics", "plot_study", "plot_modes",
           "plot_chunks", "plot_failure_phases", "plot_workspace", "plot_data_study"]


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
    mse = [(r["step"], r["train_action_mse_error"]) for r in rows
           if r.get("train_action_mse_error") is not None]   # None: a pretraining run samples no actions
    if mse:
        axes[1].plot(*zip(*mse), "o-", ms=3, color="tab:green")
    axes[1].set_yscale("log")
    axes[1].set_xlabel("step")
    axes[1].set_title("train_action_mse_error (sampled chunk vs demo)", fontsize=9)
    return axes


def plot_study(rows: list[dict], x_key: str, x_label: str, y2_key: str, y2_label: str, log_x: bool = False,
               ax=None):
    """A study from :mod:`dp_lab.studies`: success rate (with its 95% interval) and a second quantity.

    ``rows`` [{x_key, success_rate, ci95, y2_key, ...}]; success is drawn on the left axis, ``y2_key``
    (smoothness, latency) on the right. Returns the figure.
    """
    import matplotlib.pyplot as plt

    ax = ax or plt.subplots(figsize=(6.5, 3.2))[1]
    x = np.array([r[x_key] for r in rows], dtype=float)
    p = np.array([r["success_rate"] for r in rows])
    lo = p - np.array([r["ci95"][0] for r in rows])
    hi = np.array([r["ci95"][1] for r in rows]) - p
    n = rows[0]["episodes"]
    ax.errorbar(x, p, yerr=[lo, hi], fmt="o-", color="tab:blue", capsize=3, label=f"success ({n} episodes, 95% CI)")
    ax.set_ylim(-0.03, 1.05)
    ax.set_ylabel("success rate", color="tab:blue")
    ax.set_xlabel(x_label)
    if log_x:
        ax.set_xscale("log")
    ax.set_xticks(x, [f"{v:g}" for v in x])
    ax2 = ax.twinx()
    ax2.plot(x, [r[y2_key] for r in rows], "s--", color="tab:red", label=y2_label)
    ax2.set_ylabel(y2_label, color="tab:red")
    if y2_key == "inference_ms":
        ax2.set_yscale("log")
    handles = ax.get_legend_handles_labels()[0] + ax2.get_legend_handles_labels()[0]
    ax.legend(handles, [h.get_label() for h in handles], fontsize=7, loc="lower left")
    ax.figure.tight_layout()
    return ax.figure


def plot_modes(result: dict, axes=None):
    """:func:`dp_lab.studies.modes_study` at one start where the demos disagree; returns the figure.

    Left, open loop: the yaw command each sampled chunk starts with (histogram), the commands the
    demos start the two good turns with, and the regression baseline's one answer. Right, closed
    loop: how far the hand had turned after ``rollout_steps`` steps in each rollout, against the
    two good turns and the baseline's rollout.
    """
    import matplotlib.pyplot as plt

    if axes is None:
        _, axes = plt.subplots(1, 2, figsize=(11, 3.4))
    ax = axes[0]
    ax.hist(result["sample_commands"], bins=20, range=(-1.05, 1.05), color="tab:blue", alpha=0.7,
            label=f"diffusion: {result['n_samples']} sampled chunks")
    for i, c in enumerate(result["demo_commands"]):
        ax.axvline(c, color="tab:green", ls=":", lw=2, label="demos, the two good turns" if i == 0 else None)
    ax.axvline(result["baseline_command"], color="tab:red", lw=2, label="MSE regression: its one chunk")
    ax.set_xlabel("yaw command of the first action (-1 turn right ... +1 turn left)")
    ax.set_ylabel("chunks")
    ax.set_title(f"Stack, seed {result['seed']}: open loop", fontsize=9)
    ax.legend(fontsize=7, loc="upper center")
    ax = axes[1]
    deg = np.rad2deg
    turns = deg(result["rollout_turns"])
    ax.plot(turns, np.arange(len(turns)), "o", color="tab:blue", label="diffusion: one rollout each")
    ax.plot([deg(result["baseline_rollout_turn"])], [-1], "v", color="tab:red", ms=9, label="MSE regression")
    for i, t in enumerate(result["demo_turns"]):
        ax.axvline(deg(t), color="tab:green", ls=":", lw=2, label="the two good turns" if i == 0 else None)
    ax.axvline(0, color="0.7", lw=0.8)
    ax.set_yticks([])
    ax.set_xlabel(f"hand's yaw turn after {result['rollout_steps']} steps (deg)")
    ax.set_title("closed loop, same start, different diffusion noise", fontsize=9)
    ax.legend(fontsize=7, loc="upper center")
    axes[0].figure.tight_layout()
    return axes[0].figure


def plot_chunks(rollout: dict, n_obs_steps: int, dims=(0, 1, 2, 6), names=("dx", "dy", "dz", "gripper"),
                every: int = 1, axes=None):
    """Each predicted chunk drawn over the actions a rollout executed, one panel per action dim.

    ``rollout`` from :func:`dp_lab.sim.rollout.run_rollout` with ``record_chunks=True``: its
    ``actions`` (T, D_a) and ``chunks`` [(t, (T_p, D_a))]. A chunk planned at step t covers steps
    t - (T_o - 1) ... t - (T_o - 1) + T_p - 1; its first T_a actions after index T_o - 1 are the ones
    that ran. ``every`` draws every n-th chunk. Returns the axes.
    """
    import matplotlib.pyplot as plt

    actions = np.asarray(rollout["actions"])
    chunks = rollout.get("chunks")
    if not chunks:
        raise ValueError("plot_chunks: the rollout has no chunks; run it with record_chunks=True")
    if axes is None:
        _, axes = plt.subplots(len(dims), 1, figsize=(9, 1.6 * len(dims)), sharex=True)
    colors = plt.cm.viridis(np.linspace(0, 1, len(chunks)))
    for ax, d, name in zip(axes, dims, names):
        ax.plot(np.arange(len(actions)), actions[:, d], color="black", lw=1.5, label="executed")
        for i, (t, chunk) in enumerate(chunks[::every]):
            steps = t - (n_obs_steps - 1) + np.arange(len(chunk))
            ax.plot(steps, chunk[:, d], color=colors[i * every], lw=0.8, alpha=0.8,
                    label="predicted chunks (colour: when planned)" if i == 0 else None)
        ax.set_ylabel(name)
    axes[0].legend(fontsize=7, loc="upper right")
    axes[-1].set_xlabel("step")
    return axes


def plot_failure_phases(results: dict[str, dict], ax=None):
    """Bars of how far failed episodes got (Stack, Can, Square: the same four phases), one group per result.

    ``results`` {label: evaluate() result or a checkpoint record's "eval"}, each with
    ``failure_phases`` {phase: count} and ``episodes``. Returns the axes.
    """
    import matplotlib.pyplot as plt

    from ..sim.rollout import STACK_PHASES

    phases = list(STACK_PHASES[:-1])
    ax = ax or plt.subplots(figsize=(6, 2.8))[1]
    width = 0.8 / max(1, len(results))
    x = np.arange(len(phases))
    for i, (label, res) in enumerate(results.items()):
        counts = [res.get("failure_phases", {}).get(p, 0) for p in phases]
        ax.bar(x + i * width, counts, width, label=f"{label} ({sum(counts)} failed of {res['episodes']})")
    ax.set_xticks(x + width * (len(results) - 1) / 2, phases)
    ax.set_xlabel("furthest phase a failed episode reached")
    ax.set_ylabel("failed episodes")
    ax.legend(fontsize=7)
    return ax


def plot_workspace(ws: dict, cube_range: float = 0.03, down_deg: float = 15.0, axes=None):
    """Top and side views of where a robot's grip site can reach, from ``reachable_workspace()``.

    Grey: any configuration with the grip site above the table top; coloured: those with the
    gripper within ``down_deg`` of pointing down (what a top-down grasp needs), coloured by the
    Jacobian's condition number (log scale; high: near a singularity, where equal hand motions need
    very unequal joint motions). The table top
    and the square where Lift places the cube (+-``cube_range`` m) are drawn. Returns the axes.
    """
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    if axes is None:
        _, axes = plt.subplots(1, 2, figsize=(10, 4))
    keep = ws["above_table"]  # below the table top is not reachable in the scene
    p = ws["points"][keep]
    cond = ws["jacobian_cond"][keep]
    down = np.rad2deg(ws["down_angle"][keep]) < down_deg
    views = [(0, 1, "x (m)", "y (m)", "top view"), (0, 2, "x (m)", "z (m)", "side view")]
    for ax, (i, j, xl, yl, title) in zip(axes, views):
        ax.scatter(p[:, i], p[:, j], s=1, color="0.8", label="reachable")
        sc = ax.scatter(p[down, i], p[down, j], s=4, c=cond[down], cmap="viridis", norm=LogNorm(),
                        label=f"pointing down (within {down_deg:g} deg)")
        ax.plot(ws["base"][i], ws["base"][j], "k^", ms=9, label="base")
        if j == 1:
            tx, ty = ws["table_x"], ws["table_y"]
            ax.plot([tx[0], tx[1], tx[1], tx[0], tx[0]], [ty[0], ty[0], ty[1], ty[1], ty[0]], "k-", lw=1, label="table")
            r = cube_range
            ax.plot([-r, r, r, -r, -r], [-r, -r, r, r, -r], "r-", lw=1.5, label="cube placements")
        else:
            ax.axhline(ws["table_z"], color="k", lw=1, label="table top")
            ax.plot([-cube_range, cube_range], [ws["table_z"] + 0.02] * 2, "r-", lw=3, label="cube")
        ax.set_xlabel(xl)
        ax.set_ylabel(yl)
        ax.set_title(title, fontsize=9)
        ax.set_aspect("equal")
    axes[0].legend(fontsize=7, loc="upper left")
    plt.colorbar(sc, ax=axes, label="Jacobian condition number", shrink=0.8)
    return axes


def plot_data_study(results: list[dict], ax=None):
    """The data study (:mod:`dp_lab.studies.data_scaling`): success against the number of demos.

    ``results``: one or more study results (e.g. the low-dim and the image policy), each with
    ``cells`` [{n_demos, action_noise, success_rate, ci95, seed_rates}]. One line per (config, noise),
    with the pooled 95% Wilson interval; each training seed's rate is a small dot. Returns the figure.
    """
    import matplotlib.pyplot as plt

    ax = ax or plt.subplots(figsize=(6.5, 3.4))[1]
    styles = {0.0: "--", 0.2: "-"}
    for k, res in enumerate(results):
        for noise in sorted({c["action_noise"] for c in res["cells"]}):
            cells = [c for c in res["cells"] if c["action_noise"] == noise]
            x = np.array([c["n_demos"] for c in cells], dtype=float)
            p = np.array([c["success_rate"] for c in cells])
            err = [p - np.array([c["ci95"][0] for c in cells]), np.array([c["ci95"][1] for c in cells]) - p]
            line = ax.errorbar(x * (1 + 0.03 * k), p, yerr=err, fmt="o" + styles.get(noise, ":"), capsize=3,
                               color=f"C{k}", alpha=1.0 if noise else 0.7,
                               label=f"{res['config']}, action noise {noise:g}")
            for xi, c in zip(x, cells):
                ax.plot([xi * (1 + 0.03 * k)] * len(c["seed_rates"]), c["seed_rates"], ".", ms=3,
                        color=line[0].get_color())
    ax.set_xscale("log")
    ticks = sorted({c["n_demos"] for r in results for c in r["cells"]})
    ax.set_xticks(ticks, [str(t) for t in ticks])
    ax.minorticks_off()
    ax.set_ylim(-0.03, 1.05)
    ax.set_xlabel("demos trained on")
    ax.set_ylabel("success on unseen seeds")
    n = results[0]["episodes"]
    ax.set_title(f"Lift: success against data ({n} evaluation episodes per seed, 95% CI)", fontsize=9)
    ax.legend(fontsize=7, loc="lower right")
    ax.figure.tight_layout()
    return ax.figure
