"""The design grid at convergence: every cell trained until its learning curve has plateaued (notebook 06).

The budgeted grid (:mod:`.design_grid`) asks "which recipe wins after N seconds?". This study asks
the question a paper's claim is about: which wins once each has learned what it can, and how long
each takes to get there. A cell is named ``<Task>_<backbone>_<action space>_seed<k>``, e.g.
``Stack_transformer_delta_seed0``, or ``<Task>_image_...`` for a cell that sees the two cameras (Lift only: the
image presets of ``design_grid.PRESETS``; no image buffer ships, so such a cell trains on ``--data Lift_image=ZARR``),
and runs three steps, each resumable::

    python -m dp_lab study converged --cells Lift_unet_delta_seed1 Stack_transformer_delta_seed0 \\
        --train-steps 4000 --json data/studies/converged.json --plot data/studies/converged.png

1. ``train`` the grid's recipe for the cell (the preset of ``design_grid.PRESETS``, the action space
   and training seed set) for ``--train-steps`` on the task's shipped buffer, keeping log-spaced
   snapshots from step 125 (``work/<cell>``, by default ``outputs/curves/<cell>``);
2. its learning curve (:mod:`.curves`): each snapshot on the same 20 study episodes, into
   ``curves/<cell>.json`` and ``.png`` (by default ``data/studies/curves``);
3. the curve's pick (its best point) on the 50 evaluation episodes, into ``curves/<cell>_eval.json``.

A cell whose ``_eval.json`` is already in ``curves`` is held and skipped, so the study can be run in
pieces on machines that keep nothing but the repository. Then :func:`grid_table` reads every cell held
there into the study's JSON: each cell's success at 2, 4, 8 and 16 minutes of training (what a run
stopped then would have), its plateau, the steps and minutes to 90% of the study episodes, and its
converged success on the evaluation episodes; and each recipe's seeds pooled (:func:`pool`).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Sequence

__all__ = ["parse_cell", "data_key", "dataset_of", "run_cell", "train_and_curve", "brief", "grid_table", "pool", "plot_converged", "BUDGET_MINUTES", "DATASETS"]

BUDGET_MINUTES = (2, 4, 8, 16)
DATASETS = {"Lift": ("lift_lowdim", "low_dim.zarr"), "Stack": ("stack_lowdim", "low_dim.zarr")}   # under data/
SNAPSHOTS = ("train.snapshot_every=125", "train.snapshot_spacing=log")
_CELL = re.compile(r"(Lift|Stack)(_image)?_(unet|transformer)_(delta|absolute)(_flow)?_seed(\d{1,9})")


def parse_cell(name: str) -> dict:
    """``"Stack_transformer_delta_seed0"`` -> {"task", "obs", "backbone", "action_space", "objective", "seed"}; a
    clear error else. ``_image`` after the task makes an image cell (``Lift_image_unet_delta_seed0``; ``obs``
    "image", else "lowdim"). A ``_flow`` before the seed trains the same recipe with the flow-matching
    objective (``Lift_unet_delta_flow_seed0``, notebook 08); without it the cell is DDPM's (``epsilon``)."""
    from .design_grid import PRESETS

    m = _CELL.fullmatch(name)
    if m is None:
        raise ValueError(f"cell {name!r}: expected <Lift|Stack>[_image]_<unet|transformer>_<delta|absolute>[_flow]_seed<k>, "
                         "e.g. Lift_unet_delta_seed1")
    task, image, backbone, space, flow, seed = m.groups()
    obs = "image" if image else "lowdim"
    if (task, obs, backbone) not in PRESETS:
        raise ValueError(f"cell {name!r}: the grid has no {task} {obs} recipe (design_grid.PRESETS); image cells are Lift's")
    return {"task": task, "obs": obs, "backbone": backbone, "action_space": space,
            "objective": "flow" if flow else "epsilon", "seed": int(seed)}


def data_key(cell: dict) -> str:
    """The ``--data`` name of a cell's buffer: its task (``Lift``), or ``Lift_image`` for an image cell."""
    return cell["task"] if cell["obs"] == "lowdim" else f"{cell['task']}_{cell['obs']}"


def dataset_of(name: str, given: dict | None = None) -> Path:
    """Cell ``name``'s buffer: ``given[data_key]`` (the ``--data`` pairs) if there, else its task's shipped
    low-dim buffer; an image cell must be given one (none ships), a clear error else."""
    from ..runtime import shipped

    cell = parse_cell(name)
    key = data_key(cell)
    if given and key in given:
        return Path(given[key])
    if cell["obs"] != "lowdim":
        raise ValueError(f"cell {name!r} needs a buffer with both cameras (none ships): --data {key}=ZARR")
    return Path(shipped(*DATASETS[cell["task"]]))


def _paths(curves: Path, name: str) -> dict:
    return {"curve": curves / f"{name}.json", "plot": curves / f"{name}.png", "eval": curves / f"{name}_eval.json"}


def run_cell(name: str, train_steps: int, dataset: str | Path | None = None, work: str | Path = "outputs/curves",
             curves: str | Path = "data/studies/curves", episodes: int = 20, eval_episodes: int = 50,
             workers: int = 2, max_steps: int | None = None, overrides: Sequence[str] = (), progress: bool = True,
             log=print) -> dict:
    """Train, curve and evaluate cell ``name`` (see the module docstring); skipped when ``curves`` holds
    its evaluation. ``overrides`` (``part.field=value``) go after the cell's recipe, ``max_steps`` caps
    the episodes (both for tests). Returns {"cell", "skipped", "picked_step"}."""
    from ..sim.evaluate import evaluate_checkpoint
    from ..training.snapshots import list_snapshots
    from .design_grid import grid_config

    cell = parse_cell(name)
    out = _paths(Path(curves), name)
    if out["eval"].exists():
        log(f"{name}: held in {out['eval']}, skipped")
        return {"cell": name, "skipped": True, "picked_step": None}
    dataset = Path(dataset) if dataset is not None else dataset_of(name)
    run = Path(work) / name
    cfg = grid_config(cell["task"], cell["backbone"], cell["action_space"], cell["seed"], train_steps,
                      (*SNAPSHOTS, f"model.objective={cell['objective']}", *overrides), obs=cell["obs"])
    curve = train_and_curve(name, cfg, dataset, run, out["curve"], out["plot"], episodes, workers, max_steps,
                            progress, log)
    picked = curve["best"]["step"]
    snapshot = dict(list_snapshots(run))[picked]
    log(f"{name}: the curve picked step {picked} ({curve['status']}); {eval_episodes} evaluation episodes")
    evaluate_checkpoint(snapshot, episodes=eval_episodes, workers=workers, json_path=str(out["eval"]),
                        max_steps=max_steps, progress=progress)
    return {"cell": name, "skipped": False, "picked_step": picked}


def train_and_curve(name: str, cfg, dataset: Path, run: Path, curve_json: Path, curve_plot: Path, episodes: int,
                    workers: int, max_steps: int | None, progress: bool, log) -> dict:
    """Train ``cfg`` into ``run`` (resuming) with its snapshots, then its learning curve on ``episodes``
    study episodes (resuming too): the first two steps of a cell, shared with :mod:`.tuning`."""
    from ..training.loop import train
    from .curves import learning_curve

    log(f"{name}: training {cfg.train.num_steps} steps into {run}")
    train(cfg, dataset, run, resume="auto", progress=progress, log=log)
    return learning_curve(run, episodes=episodes, workers=workers, json_path=curve_json, plot=curve_plot,
                          max_steps=max_steps, progress=progress, log=log)


def brief(point: dict | None) -> dict | None:
    """A curve point in a table: its step, minutes of training, successes of episodes and interval."""
    if point is None:
        return None
    return {"step": point["step"], "minutes": round(point["train_seconds"] / 60, 2),
            "successes": point["successes"], "episodes": point["episodes"], "ci95": point["ci95"]}


def grid_table(curves: str | Path = "data/studies/curves", budgets: Sequence[float] = BUDGET_MINUTES) -> dict:
    """Every cell held in ``curves`` (a curve and its evaluation): {"cells": [...], "recipes": pool(...)}."""
    import json

    from .curves import at_minutes, read_curve

    rows = []
    for path in sorted(Path(curves).glob("*_eval.json")):
        name = path.name[: -len("_eval.json")]
        if _CELL.fullmatch(name) is None or not (Path(curves) / f"{name}.json").exists():
            continue   # another study's evaluation (e.g. a run planned short)
        curve, ev = read_curve(Path(curves) / f"{name}.json"), json.loads(path.read_text())
        picked = int(Path(ev["checkpoint"]).stem.split("_")[-1])
        by_step = {p["step"]: p for p in curve["points"]}
        reach = curve["first_reaching"].get("0.9")
        rows.append({**parse_cell(name), "cell": name, "last_step": curve["last_step"], "status": curve["status"],
                     "at_minutes": {f"{m:g}": brief(at_minutes(curve, m)) for m in budgets},
                     "plateau": brief(by_step.get((curve["plateau"] or {}).get("step"))),
                     "reaches_0.9": None if reach is None else brief(by_step[reach["step"]]),
                     "picked_step": picked, "successes": ev["successes"], "episodes": ev["episodes"],
                     "success_rate": ev["success_rate"], "ci95": ev["ci95"], "machine": ev.get("machine"),
                     "train_precision": ev.get("train_precision")})
    return {"budget_minutes": list(budgets), "cells": rows, "recipes": pool(rows)}


def pool(rows: Sequence[dict]) -> list[dict]:
    """Each recipe (task, obs, backbone, action space, objective) with its seeds' evaluation episodes added
    up, and the Wilson interval of the sum; ``seeds_agree`` says whether every seed's interval holds the pooled rate."""
    from ..sim.evaluate import wilson_interval

    groups: dict[tuple, list] = {}
    for r in rows:
        key = (r["task"], r.get("obs", "lowdim"), r["backbone"], r["action_space"], r.get("objective", "epsilon"))
        groups.setdefault(key, []).append(r)
    out = []
    for (task, obs, backbone, space, objective), rs in sorted(groups.items()):
        k, n = sum(r["successes"] for r in rs), sum(r["episodes"] for r in rs)
        rate = k / n
        out.append({"task": task, "obs": obs, "backbone": backbone, "action_space": space, "objective": objective,
                    "seeds": [r["seed"] for r in rs],
                    "successes": k, "episodes": n, "success_rate": rate, "ci95": list(wilson_interval(k, n)),
                    "seeds_agree": all(r["ci95"][0] <= rate <= r["ci95"][1] for r in rs)})
    return out


def plot_converged(table: dict, curves: str | Path = "data/studies/curves"):
    """One row of axes a task (and observation): success against training steps and against minutes, a
    line per cell. Where a row's cells ran on more than one CPU, each line names its own: minutes compare
    only within one."""
    import matplotlib.pyplot as plt

    from .curves import plot_learning_curves, read_curve

    rows = sorted({(r["task"], r.get("obs", "lowdim")) for r in table["cells"]}, key=lambda t: (t[0], t[1] != "lowdim"))
    if not rows:
        raise ValueError(f"{curves}: no cell of the converged grid is held there yet")
    fig, axes = plt.subplots(len(rows), 2, figsize=(10, 3.6 * len(rows)), sharey=True, squeeze=False)
    for row, (task, obs) in zip(axes, rows):
        cells = [r for r in table["cells"] if (r["task"], r.get("obs", "lowdim")) == (task, obs)]
        mixed = len({r.get("machine") for r in cells}) > 1
        label = lambda r: f"{r['cell']} ({(r.get('machine') or 'CPU not recorded').split(',')[0]})" if mixed else r["cell"]
        plot_learning_curves({label(r): read_curve(Path(curves) / f"{r['cell']}.json") for r in cells}, axes=row)
        row[0].set_title(task if obs == "lowdim" else f"{task}, {obs}", fontsize=9, loc="left")
    fig.tight_layout()
    return fig
