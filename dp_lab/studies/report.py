"""The summer report's failure, taken apart one factor at a time (notebook 03).

The report trained one policy on 6 Lift demos and found it "not useful". The data study
(:mod:`.data_scaling`) showed that 5 of the course's scripted demos, with the course's recipe, give a
policy that lifts the cube in 60-70% of unseen episodes: the number of demos alone does not explain
the report. Two things the report did differently are measured here, each against the course's
choice, with everything else held fixed (Lift, low-dim observations, the ``lift_lowdim`` network,
the first ``n_demos`` demos, no action noise, all of them trained on)::

    python -m dp_lab study report --demos 6 --seeds 0 --episodes 50 --max-steps 400 \\
        --work outputs/report --json data/studies/report.json --plot data/studies/report.png

* **The demos.** ``keyboard``: recorded as robosuite's keyboard teleop records them, which is how the
  report recorded its own (one key at a time, fixed steps: the scripted expert through
  :class:`~dp_lab.sim.tasks.keyboard.KeyboardLikeExpert`, ``record_demos(keyboard=True)``);
  ``scripted``: the smooth scripted expert, as the course records. Same episode seeds.
* **The training budget.** ``report``: the reference Colab's recipe that the report's notebook
  followed (100 epochs of batches of 64 windows, AdamW at lr 1e-4 with 500 warm-up steps; the
  epochs fix the steps, so longer demos train longer); ``course``: the ``lift_lowdim`` preset
  (2,000 steps of up to 256 windows at lr 1e-3).

Each cell is evaluated on the evaluation seeds with ``max_steps`` actions (400: twice Lift's 200, as
keyboard demos are slow), and its successes within Lift's own 200 are counted from the same
episodes (an episode stops at its first success, so the first 200 actions are those of a 200-action
episode).

* **The cameras** (``obs="image"``): the report trained from camera images at 96 px, where the course's
  image policies see 84 px. An image cell trains ``lift_image`` (both cameras plus proprioception) on
  the same demos rendered at ``camera_size`` px, with the paper's crop ratio (76 of 84), its own
  rows (``"obs": "image"``), in its own run folders::

    python -m dp_lab study report --obs image --camera-size 96 --sources keyboard --demos 6 --seeds 0 \\
        --episodes 50 --max-steps 400 --work outputs/report --json data/studies/report_image.json \\
        --plot data/studies/report_image.png

Cells resume and are read back like the data study's (:func:`.data_scaling.run_cell`).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Sequence

__all__ = ["REPORT_RECIPE", "REPORT_EPOCHS", "SOURCES", "BUDGETS", "OBS", "REPORT_CAMERA_SIZE", "budget_config",
           "base_config", "report_study", "input_of", "plot_report"]

REPORT_RECIPE = ("train.lr=1e-4", "train.warmup_steps=500", "train.batch_size=64")   # the reference Colab's
REPORT_EPOCHS = 100
SOURCES = ("keyboard", "scripted")
BUDGETS = ("report", "course")
LIFT_STEPS = 200   # Lift's own episode length (DEFAULT_MAX_STEPS)
OBS = ("lowdim", "image")
REPORT_CAMERA_SIZE = 96   # the report's camera images
COURSE_CAMERA_SIZE = 84   # the course's, which lift_image's crop (76) was set for


def base_config(obs: str = "lowdim", camera_size: int = REPORT_CAMERA_SIZE):
    """The network a cell trains: ``lift_lowdim``, or for ``"image"`` ``lift_image`` on cameras of
    ``camera_size`` px, its crop scaled to keep the paper's ratio (76 of 84: 87 of 96)."""
    from ..config import get_preset, with_overrides

    if obs not in OBS:
        raise ValueError(f"observations {obs!r}: expected one of {', '.join(OBS)}")
    if obs == "lowdim":
        return get_preset("lift_lowdim")
    cfg = get_preset("lift_image")
    return with_overrides(cfg, [f"obs.crop_size={round(camera_size * cfg.obs.crop_size / COURSE_CAMERA_SIZE)}"])


def budget_config(cfg, buf, n_demos: int, budget: str, seed: int = 0):
    """``cfg`` on the first ``n_demos`` episodes of ``buf`` (:func:`.data_scaling.cell_config`) with
    the ``budget``'s recipe: ``"course"`` keeps ``cfg``'s; ``"report"`` is :data:`REPORT_RECIPE` for
    :data:`REPORT_EPOCHS` epochs of the demos' windows."""
    from ..config import with_overrides
    from .data_scaling import cell_config, window_count

    if budget not in BUDGETS:
        raise ValueError(f"budget {budget!r}: expected one of {', '.join(BUDGETS)}")
    cfg = cell_config(cfg, buf, n_demos, seed)
    if budget == "course":
        return cfg
    steps = REPORT_EPOCHS * math.ceil(window_count(buf, cfg, n_demos) / 64)
    return with_overrides(cfg, [*REPORT_RECIPE, f"train.num_steps={steps}"])


def report_study(n_demos: int = 6, sources: Sequence[str] = SOURCES, budgets: Sequence[str] = BUDGETS,
                 seeds: Sequence[int] = (0,), episodes: int = 50, max_steps: int = 400,
                 work: str | Path = "outputs/report", overrides: Sequence[str] = (), progress: bool = True,
                 log=print, workers: int = 1, obs: str = "lowdim", camera_size: int = REPORT_CAMERA_SIZE) -> dict:
    """Success on the evaluation seeds for each demo source x budget x training seed; JSON-ready
    ({"n_demos", "max_steps", "rows": [...]}, a row a run, with ``successes_within_200``).
    ``overrides`` (``part.field=value``) go after each cell's recipe (for tests); ``workers`` processes
    play the evaluation episodes (the same outcomes as one); ``obs`` and ``camera_size`` pick the
    network and its input (:func:`base_config`)."""
    from ..config import with_overrides
    from ..data.replay_buffer import ReplayBuffer
    from ..sim.envs import EVAL_SEEDS_START
    from ..sim.interface import camera_names_for
    from .data_scaling import prepare_data, run_cell, window_count

    for s in sources:
        if s not in SOURCES:
            raise ValueError(f"demo source {s!r}: expected one of {', '.join(SOURCES)}")
    for b in budgets:
        if b not in BUDGETS:
            raise ValueError(f"budget {b!r}: expected one of {', '.join(BUDGETS)}")
    work, base, rows = Path(work), base_config(obs, camera_size), []
    cameras, size = camera_names_for(base.obs.keys), int(camera_size)
    tag = f"_image{size}px" if cameras else ""   # low-dim cells keep the folders they had
    for source in sources:
        zarr = prepare_data(work, 0.0, n_demos, cameras, size=size, task="Lift", keyboard=source == "keyboard")
        buf = ReplayBuffer.open(zarr)
        lengths = [int(e - s) for s, e in zip([0, *buf.episode_ends[:-1]], buf.episode_ends)][:n_demos]
        for budget in budgets:
            for seed in seeds:
                cfg = with_overrides(budget_config(base, buf, n_demos, budget, int(seed)), list(overrides))
                row = run_cell(cfg, zarr, work / "runs" / f"{source}_{budget}_n{n_demos}_seed{seed}{tag}",
                               {"source": source, "budget": budget, "n_demos": n_demos, "train_seed": int(seed),
                                "obs": obs, "camera_size": size if cameras else None,
                                "demo_steps": lengths, "windows": window_count(buf, cfg, n_demos)},
                               episodes, EVAL_SEEDS_START, progress, max_steps, workers=workers)
                row["successes_within_200"] = sum(e["success"] and e["steps"] <= LIFT_STEPS for e in row["per_episode"])
                rows.append(row)
                log(f"[report] {obs} {source} demos, {budget} budget, seed {seed}: {row['successes']}/{episodes} in "
                    f"{max_steps} actions, {row['successes_within_200']} in {LIFT_STEPS} "
                    f"({cfg.train.num_steps} steps of {cfg.train.batch_size}, {row['train_seconds'] / 60:.1f} min)")
    return {"n_demos": n_demos, "max_steps": max_steps, "seeds": [int(s) for s in seeds], "rows": rows}


def input_of(row: dict) -> str:
    """What a row's policy saw: ``"low-dim"`` or ``"<size> px cameras"``."""
    return f"{row['camera_size']} px cameras" if row.get("obs") == "image" else "low-dim"


def plot_report(result: dict):
    """Success with its Wilson interval for each demo source, budget and input, within 200 and within
    ``max_steps`` actions (rows of several studies may be joined in one ``result``)."""
    import matplotlib.pyplot as plt

    from ..sim.evaluate import wilson_interval

    rows = result["rows"]
    cells = sorted({(r["source"], r["budget"], input_of(r)) for r in rows},
                   key=lambda c: (c[2] != "low-dim", c[2], SOURCES.index(c[0]), BUDGETS.index(c[1])))
    inputs = sorted({c[2] for c in cells})
    fig, ax = plt.subplots(figsize=(max(6.4, 1.3 * len(cells)), 3.4))
    for j, (key, label) in enumerate((("successes_within_200", f"within {LIFT_STEPS} actions"),
                                      ("successes", f"within {result['max_steps']} actions"))):
        for i, cell in enumerate(cells):
            got = [r for r in rows if (r["source"], r["budget"], input_of(r)) == cell]
            k, n = sum(r[key] for r in got), sum(r["episodes"] for r in got)
            lo, hi = wilson_interval(k, n)
            x = i + (j - 0.5) * 0.36
            ax.bar(x, k / n, 0.34, color=f"C{j}", label=label if i == 0 else None)
            ax.errorbar(x, k / n, [[k / n - lo], [hi - k / n]], color="k", capsize=3, lw=1)
    ax.set_xticks(range(len(cells)), [f"{s} demos\n{b} budget" + (f"\n{i}" if len(inputs) > 1 else "")
                                      for s, b, i in cells], fontsize=8)
    ax.set(ylim=(0, 1.05), ylabel="success, evaluation episodes",
           title=f"Lift from {result['n_demos']} demos, {', '.join(inputs)}")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig
