"""The paper's two other design choices, measured on one CPU budget (notebook 06).

Diffusion Policy offers two denoising networks, the CNN (``unet``) and the time-series transformer
(DP-T), and reports that it works best when the actions are positions (``absolute`` OSC goals) rather
than velocities (``delta`` commands). This study trains every combination on the same data, for the
same number of CPU seconds, and evaluates each policy on the same unseen seeds::

    python -m dp_lab study design --tasks Stack Lift --budget Stack=360 Lift=180 --seeds 0 1 \\
        --episodes 50 --work outputs/design --json data/studies/design.json --plot data/studies/design.png

The budget. A transformer step costs more than a U-Net step, so "the same training" could mean the
same steps or the same time. On a CPU what a learner spends is time, so every cell gets the same
seconds of one core: before the grid, :func:`step_seconds` times each (task, backbone) recipe's
optimiser step on one thread (steps 5 to 25 of a short run), and a cell trains
``round(budget / step time)`` steps with the preset's recipe otherwise unchanged (its cosine schedule
ends at that step). The delta and absolute cells of a backbone share one step count (their networks
differ only in the action width, 7 against 10). Each cell's measured training time is reported beside
it, so the budget can be checked.

The cells. ``(task, backbone)`` picks the preset (:data:`PRESETS`); ``data.action_space`` picks the
actions; ``train.seed`` the training seed. Cells run ``workers`` at a time, one torch thread each (a
2-core machine runs two). Each is a ``train`` run folder under ``work/runs`` with its ``eval.json``,
so a study run again goes on where it stopped (:func:`dp_lab.studies.data_scaling.run_cell`).

Seeds. Success is measured on the evaluation seeds (from 1,000,000). Each run is also evaluated on
``study_episodes`` study seeds (from 2,000,000): :func:`pick` chooses the runs to ship on those,
never on the evaluation seeds. Latency is timed afterwards on a quiet machine (:func:`latency_ms`).

Over 300 lines: the grid's budget, its cells, their rerun, summary and plot are one procedure that
notebook 06 reads from top to bottom.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Sequence

from .measures import goal_error_cm, latency_ms

__all__ = ["PRESETS", "BACKBONES", "SPACES", "parse_pairs", "grid_config", "step_seconds", "design_study", "rerun",
           "latency_ms", "pick", "plot_design"]

PRESETS = {("Lift", "lowdim", "unet"): "lift_lowdim", ("Lift", "lowdim", "transformer"): "lift_lowdim_transformer",
           ("Stack", "lowdim", "unet"): "stack_lowdim", ("Stack", "lowdim", "transformer"): "stack_lowdim_transformer",
           ("Lift", "image", "unet"): "lift_image", ("Lift", "image", "transformer"): "lift_image_transformer"}
OBS = ("lowdim", "image")
BACKBONES = ("unet", "transformer")
SPACES = ("delta", "absolute")
DEMOS = {"Lift": 100, "Stack": 200}   # the shipped policies' data: seeds 0.., action noise 0.2


def parse_pairs(items: Sequence[str], what: str, cast=str) -> dict:
    """``["Stack=360", "Lift=180"]`` -> {"Stack": 360.0, ...}; one line of error on a bad item."""
    out = {}
    for item in items or ():
        key, sep, value = item.partition("=")
        if not sep or not key or not value:
            raise ValueError(f"{what}: {item!r} must look like TASK=VALUE, e.g. Stack=360")
        try:
            out[key] = cast(value)
        except ValueError:
            raise ValueError(f"{what}: {item!r}: {value!r} is not a {cast.__name__}") from None
    return out


def grid_config(task: str, backbone: str, space: str, seed: int, steps: int | None = None,
                extra: Sequence[str] = (), obs: str = "lowdim"):
    """The grid's recipe for a cell: the (task, obs, backbone) preset with its action space, training
    seed, ``steps`` (None: the preset's) and ``extra`` overrides."""
    from ..config import get_preset, with_overrides
    sets = [f"data.action_space={space}", f"train.seed={seed}", *extra]
    if steps is not None:
        sets.append(f"train.num_steps={steps}")
    return with_overrides(get_preset(PRESETS[(task, obs, backbone)]), sets)


def _key(task: str, backbone: str, obs: str) -> str:
    """"Lift/unet" for a low-dim recipe, "Lift/image/unet" for an image one."""
    return f"{task}/{backbone}" if obs == "lowdim" else f"{task}/{obs}/{backbone}"


def step_seconds(task: str, backbone: str, zarr_path: Path, work: Path, extra: Sequence[str] = (),
                 obs: str = "lowdim") -> float:
    """Seconds per optimiser step of the (task, obs, backbone) recipe on one torch thread: steps 5 to
    25 of two short runs (set-up, the first steps and validation left out)."""
    from ..runtime import torch_threads
    from ..training.loop import train

    seconds = {}
    with torch_threads(1):
        for n in (5, 25):
            cfg = grid_config(task, backbone, "delta", 0, n, [*extra, "train.val_every=100000000",
                                                       "train.sample_every=100000000"], obs)
            run = train(cfg, zarr_path, work / "probe" / f"{_key(task, backbone, obs).replace('/', '_')}_{n}",
                        resume=False, overwrite=True, progress=False)
            seconds[n] = run["metrics"]["seconds"]
    return (seconds[25] - seconds[5]) / 20


def _timings(tasks, datasets: dict, work: Path, overrides, obs: str = "lowdim", backbones=BACKBONES) -> dict:
    """{"task/backbone" (or "task/image/backbone"): step seconds}, probed once and kept in ``work/step_seconds.json``, so a study
    run again gives its cells the same step counts and reads them back (a changed recipe is probed
    again)."""
    from .. import safety
    from ..config import Config
    from ..safety.marks import MARK

    path = work / "step_seconds.json"
    known = json.loads(path.read_text()) if path.is_file() else {}
    known.pop(MARK, None)
    timing = {}
    for t in tasks:
        for b in backbones:
            key = _key(t, b, obs)
            recipe = grid_config(t, b, "delta", 0, None, overrides, obs).to_dict()
            entry = known.get(key)
            was = entry.get("recipe") if entry else None   # read back: a field newer than the entry is its default
            was = Config.from_dict(was).to_dict() if isinstance(was, dict) else was
            if not (entry and was == recipe and entry.get("dataset") == str(datasets[t])):
                entry = {"recipe": recipe, "dataset": str(datasets[t]),
                         "seconds": step_seconds(t, b, datasets[t], work, overrides, obs)}
                known[key] = entry
                safety.write_json(safety.Output(path, "study", overwrite=True), known)
            timing[key] = entry["seconds"]
    return timing


def _job(job: dict) -> dict:
    """In a worker process: one cell on one thread (see :func:`dp_lab.studies.data_scaling.run_cell`)."""
    import torch

    from ..config import Config
    from .data_scaling import run_cell

    torch.set_num_threads(1)
    cfg = Config.from_dict(job["config"])
    return run_cell(cfg, Path(job["zarr"]), Path(job["run_dir"]), job["row"], job["episodes"], job["seed_start"],
                    progress=False, max_steps=job["max_steps"], study_episodes=job["study_episodes"])


def _job_of(row: dict, cfg, zarr: Path, work: Path, episodes: int, seed_start: int, study_episodes: int,
            max_steps: int | None) -> dict:
    return {"config": cfg.to_dict(), "zarr": str(zarr), "run_dir": str(work / "runs" / row["run"]), "row": row,
            "episodes": episodes, "seed_start": seed_start, "study_episodes": study_episodes, "max_steps": max_steps}


def _precision_of(row: dict) -> str:
    """The precision a row's run trained in: "auto" is timed at start-up and can choose differently on a
    busy machine, so a rerun pins what the run used. Rows from before ``train.precision`` were fp32."""
    if "precision" in row:
        return row["precision"]
    return row["train_config"]["train"].get("precision", "fp32")


def rerun(result: dict, runs: Sequence[str], datasets: dict, work: str | Path, episodes: int,
          overrides: Sequence[str] = (), workers: int = 2, max_steps: int | None = None) -> list[dict]:
    """Train and evaluate ``runs`` (names of ``result``'s rows) again, exactly as the study did: each
    row's recorded config (plus ``overrides``) in the precision it trained in, on ``datasets``
    {task: zarr}, ``workers`` at a time on one thread each, evaluated on the study's first ``episodes``
    evaluation seeds. Returns their rows (:func:`dp_lab.studies.data_scaling.run_cell`), in the order of ``runs``;
    notebook 06 retrains two Lift cells."""
    from ..config import Config, with_overrides
    from ..runtime import pool_map

    by_name = {r["run"]: r for r in result["rows"]}
    unknown = [r for r in runs if r not in by_name]
    if unknown:
        raise ValueError(f"rerun: no run named {unknown} in the study; its runs are {sorted(by_name)}")
    jobs = []
    for name in runs:
        old = by_name[name]
        if old["task"] not in datasets:
            raise ValueError(f"rerun: {name} needs a dataset for {old['task']} (datasets={{task: zarr}})")
        cfg = with_overrides(Config.from_dict(old["train_config"]), [f"train.precision={_precision_of(old)}",
                                                                      *overrides])
        row = {k: old[k] for k in ("run", "task", "obs", "backbone", "action_space", "train_seed", "config") if k in old}
        jobs.append(_job_of(row, cfg, Path(datasets[old["task"]]), Path(work), episodes, result["seed_start"], 0,
                            max_steps))
    return list(pool_map(_job, jobs, workers))


def design_study(tasks: Sequence[str] = ("Stack", "Lift"), budget: dict | None = None, seeds: Sequence[int] = (0, 1),
                 episodes: int = 50, study_episodes: int = 20, work: str | Path = "outputs/design",
                 datasets: dict | None = None, workers: int = 2, overrides: Sequence[str] = (),
                 seed_start: int | None = None, max_steps: int | None = None, obs: str = "lowdim",
                 backbones: Sequence[str] = BACKBONES, spaces: Sequence[str] = SPACES) -> dict:
    """Success, training time and steps for every (task, backbone, action space, seed); JSON-ready.

    ``budget`` {task: seconds of one core per cell}; ``datasets`` {task: zarr with "action_abs"}, by
    default recorded under ``work/<task>`` (:func:`dp_lab.studies.data_scaling.prepare_data`, with both cameras
    at 84 px for ``obs="image"``). ``backbones`` and ``spaces`` pick part of the grid. Returns {"tasks",
    "budget", "step_seconds", "rows" (one per run), "cells" (seeds pooled, Wilson interval), ...}.
    """
    from ..config import CAMERAS
    from .data_scaling import prepare_data
    from ..runtime import pool_map
    from ..sim.envs import EVAL_SEEDS_START

    budget = dict(budget or {})
    missing = [t for t in tasks if t not in budget]
    if missing or any(t not in DEMOS for t in tasks):
        raise ValueError(f"design_study: tasks must be among {sorted(DEMOS)}, each with a --budget; "
                         f"missing budgets for {missing}")
    for t, s in budget.items():
        if not 0 < s <= 86_400:
            raise ValueError(f"design_study: budget {t}={s} must be in (0, 86400] seconds")
    if obs not in OBS or not set(backbones) <= set(BACKBONES) or not set(spaces) <= set(SPACES) or not (
            backbones and spaces):
        raise ValueError(f"design_study: obs must be one of {OBS}, backbones among {BACKBONES}, spaces among "
                         f"{SPACES}; got {obs!r}, {list(backbones)}, {list(spaces)}")
    absent = [(t, obs, b) for t in tasks for b in backbones if (t, obs, b) not in PRESETS]
    if absent:
        raise ValueError(f"design_study: no preset for {absent}; the grid has {sorted(PRESETS)}")
    work = Path(work)
    seed_start = EVAL_SEEDS_START if seed_start is None else int(seed_start)
    datasets = {t: Path(p) for t, p in (datasets or {}).items()}
    cameras = tuple(k.removesuffix("_image") for k in CAMERAS) if obs == "image" else ()
    for t in tasks:
        if t not in datasets:
            datasets[t] = prepare_data(work / t, 0.2, DEMOS[t], cameras, task=t)
    timing = _timings(tasks, datasets, work, overrides, obs, backbones)
    jobs = []
    for t in tasks:
        for b in backbones:   # the transformer first: the longest jobs start first
            steps = max(1, round(budget[t] / timing[_key(t, b, obs)]))
            for space in spaces:
                for seed in seeds:
                    cfg = grid_config(t, b, space, int(seed), steps, overrides, obs)
                    prefix = t if obs == "lowdim" else f"{t}_{obs}"
                    row = {"run": f"{prefix}_{b}_{space}_seed{seed}", "task": t, "obs": obs, "backbone": b,
                           "action_space": space, "train_seed": int(seed), "config": cfg.name}
                    jobs.append(_job_of(row, cfg, datasets[t], work, episodes, seed_start, study_episodes, max_steps))
    jobs.sort(key=lambda j: (j["row"]["backbone"] != "transformer", j["row"]["task"] != "Stack"))
    rows = []
    for row in pool_map(_job, jobs, workers):
        rows.append(row)
        print(f"[design] {row['run']}: {row['successes']}/{row['episodes']}, {row['train_steps']} steps in "
              f"{row['train_seconds']:.0f} s", flush=True)
    out = {"tasks": list(tasks), "obs": obs, "backbones": list(backbones), "spaces": list(spaces),
           "budget_seconds": budget, "step_seconds": timing, "seeds": [int(s) for s in seeds],
           "episodes": episodes, "seed_start": seed_start, "study_episodes": study_episodes, "workers": workers,
           "overrides": list(overrides), "datasets": {t: str(p) for t, p in datasets.items()},
           "rows": rows}
    out["curves"] = {r["run"]: _curve(work / "runs" / r["run"] / "metrics.jsonl") for r in rows}
    out["goal_error_cm"] = {r["run"]: goal_error_cm(work / "runs" / r["run"] / "checkpoint.pt", datasets[r["task"]])
                            for r in rows}
    first = [r for r in rows if r["action_space"] == spaces[0] and r["train_seed"] == int(seeds[0])]
    out["latency_ms"] = {_key(r["task"], r["backbone"], obs): latency_ms(work / "runs" / r["run"] / "checkpoint.pt")
                         for r in first}
    return summarise(out)


def _curve(metrics: Path) -> dict:
    """A run's logged training curve: {"step", "seconds", "loss", "val_loss"}, lists of equal length."""
    rows = [json.loads(line) for line in metrics.read_text().splitlines() if line.strip()]
    return {k: [r.get(k) for r in rows] for k in ("step", "seconds", "loss", "val_loss")}


def summarise(result: dict) -> dict:
    """Add ``cells``: per (task, backbone, action space) the seeds pooled, with a Wilson interval."""
    from ..sim.evaluate import wilson_interval

    cells = {}
    for r in result["rows"]:
        c = cells.setdefault((r["task"], r["backbone"], r["action_space"]), {
            "task": r["task"], "backbone": r["backbone"], "action_space": r["action_space"], "seed_rates": [],
            "successes": 0, "episodes": 0, "train_steps": r["train_steps"], "train_seconds": []})
        c["seed_rates"].append(r["success_rate"])
        c["successes"] += r["successes"]
        c["episodes"] += r["episodes"]
        c["train_seconds"].append(round(r["train_seconds"], 1))
    for c in cells.values():
        c["success_rate"] = c["successes"] / c["episodes"]
        c["ci95"] = list(wilson_interval(c["successes"], c["episodes"]))
    order = {(t, b, s): i for i, (t, b, s) in enumerate(
        (t, b, s) for t in result["tasks"] for b in BACKBONES for s in SPACES)}
    result["cells"] = sorted(cells.values(), key=lambda c: order[(c["task"], c["backbone"], c["action_space"])])
    return result


def pick(result: dict, task: str, **where) -> dict:
    """The run to ship among ``result``'s rows of ``task`` matching ``where`` (e.g. backbone="transformer"):
    most successes on the study seeds, then the lower final validation loss. Never the evaluation seeds."""
    rows = [r for r in result["rows"] if r["task"] == task and all(r[k] == v for k, v in where.items())]
    if not rows:
        raise ValueError(f"pick: no {task} run with {where}")
    return max(rows, key=lambda r: (r.get("study_successes", 0), -(r.get("val_loss") or 0.0)))


def plot_design(result: dict):
    """One column per task. Top: success (pooled, Wilson 95%) of each backbone and action space, each
    seed a dot, the steps each backbone's budget bought under its name. Below (when the result has
    ``curves``): every run's training loss against its steps (U-Net solid, transformer dashed)."""
    import matplotlib.pyplot as plt
    import numpy as np

    tasks = result["tasks"]
    curves = result.get("curves") or {}
    name = (lambda t: t) if result.get("obs", "lowdim") == "lowdim" else (lambda t: f"{t}, {result['obs']}")
    fig, axes = plt.subplots(2 if curves else 1, len(tasks), figsize=(4.6 * len(tasks), 7.0 if curves else 3.6),
                             squeeze=False)
    colours = {"delta": "#4c72b0", "absolute": "#dd8452"}
    for ax, task in zip(axes[1] if curves else (), tasks):
        for r in result["rows"]:
            c = curves.get(r["run"])
            if r["task"] != task or not c:
                continue
            ax.plot(c["step"], c["loss"], color=colours[r["action_space"]], ls="-" if r["backbone"] == "unet" else "--",
                    lw=1, alpha=0.8, label=f"{r['backbone']}, {r['action_space']}" if r["train_seed"] == result["seeds"][0]
                    else None)
        ax.set(xlabel="optimiser step", ylabel="training loss", yscale="log", title=f"{name(task)}: loss against steps")
        ax.legend(fontsize=7)
    for ax, task in zip(axes[0], tasks):
        cells = [c for c in result["cells"] if c["task"] == task]
        for i, b in enumerate(BACKBONES):
            for j, space in enumerate(SPACES):
                c = next((c for c in cells if c["backbone"] == b and c["action_space"] == space), None)
                if c is None:
                    continue
                x = i + (j - 0.5) * 0.36
                lo, hi = c["ci95"]
                ax.bar(x, c["success_rate"], 0.34, color=colours[space], label=space if i == 0 else None)
                ax.errorbar(x, c["success_rate"], [[c["success_rate"] - lo], [hi - c["success_rate"]]], color="k",
                            capsize=3, lw=1)
                ax.plot(np.full(len(c["seed_rates"]), x), c["seed_rates"], "o", color="k", ms=3, alpha=0.6)
        steps = {b: next((c["train_steps"] for c in cells if c["backbone"] == b), 0) for b in BACKBONES}
        ax.set_xticks(range(len(BACKBONES)), [f"{b}\n{steps[b]} steps" for b in BACKBONES])
        ax.set_ylim(0, 1.05)
        ax.set_ylabel("success on the evaluation seeds")
        ax.set_title(f"{name(task)}: {result['budget_seconds'][task]:g} s of one core a cell")
        ax.legend(title="actions", fontsize=8, loc="upper right")
    fig.tight_layout()
    return fig
