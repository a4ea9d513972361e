"""Equal tuning effort: one small sweep for both backbones, read on the study seeds (notebook 06).

The paper says the transformer (DP-T) is harder to tune than the U-Net. The converged grid
(:mod:`.converged`) trains each backbone with its preset's optimiser settings, so a backbone that
needs other settings would lose there for want of a search. This study gives both the same search::

    python -m dp_lab study tuning --tasks Lift --train-steps 1000 --study-episodes 20 --workers 2 \\
        --json data/studies/tuning.json --plot data/studies/tuning.png

Each backbone trains once for every peak learning rate of :data:`LRS` and warm-up of :data:`WARMUPS`
(the presets use 1e-3 after 100 steps; the paper 1e-4), DP-T at its preset's attention dropout; DP-T
also trains with each other dropout of :data:`DROPOUTS` at the preset's learning rate and warm-up.
Everything else is the grid's recipe for the task (``design_grid.grid_config``): delta actions, one
training seed, log-spaced snapshots from step 125, a cosine decay planned for ``--train-steps``. Each
setting's learning curve (:mod:`.curves`) is read on the study episodes (from 2,000,000); the
evaluation seeds are never touched, since a sweep chooses and the converged grid measures.

A setting is named ``<Task>_<backbone>_seed<k>_lr<lr>_wu<warm-up>[_drop<p>]``; one whose curve is in
``--curves`` (by default ``data/studies/tuning``) and reaches ``--train-steps`` is held and skipped, so
the sweep can run in pieces. :func:`tuning_table` reads every held setting: its success at each step
and its steps and minutes to 90%; and for each backbone the spread the search found: how many of
its settings reach 90% within the budget, its best setting, and whether the preset is within noise
of that best (the Wilson intervals of their last points overlap; apart only when they separate).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Sequence

__all__ = ["LRS", "WARMUPS", "DROPOUTS", "settings", "setting_name", "parse_setting", "run_setting",
           "tuning_table", "plot_tuning"]

LRS = (1e-4, 3e-4, 1e-3)
WARMUPS = (100, 500)
DROPOUTS = (0.0, 0.1, 0.3)   # DP-T's transformer.p_drop_attn; its preset's (the paper's) is 0.3
_NAME = re.compile(r"(Lift|Stack)_(unet|transformer)_seed(\d{1,9})_lr([0-9.e+-]+)_wu(\d+)(?:_drop([0-9.]+))?")


def _preset(task: str, backbone: str) -> dict:
    from .design_grid import grid_config
    cfg = grid_config(task, backbone, "delta", 0)
    out = {"lr": cfg.train.lr, "warmup_steps": cfg.train.warmup_steps}
    return {**out, "p_drop_attn": cfg.transformer.p_drop_attn} if backbone == "transformer" else out


def settings(task: str, backbone: str) -> list[dict]:
    """The sweep of one backbone: every lr x warm-up (DP-T at its preset's dropout), then, for DP-T,
    each other dropout at the preset's lr and warm-up. The preset is one of them."""
    preset = _preset(task, backbone)
    grid = [{"lr": lr, "warmup_steps": wu} for lr in LRS for wu in WARMUPS]
    if backbone != "transformer":
        return grid
    p0 = preset["p_drop_attn"]
    return ([{**g, "p_drop_attn": p0} for g in grid]
            + [{**preset, "p_drop_attn": p} for p in DROPOUTS if p != p0])


def setting_name(task: str, backbone: str, seed: int, setting: dict) -> str:
    """``Lift_transformer_seed0_lr0.0003_wu500_drop0.3``: what :func:`parse_setting` reads back."""
    name = f"{task}_{backbone}_seed{seed}_lr{setting['lr']:g}_wu{setting['warmup_steps']}"
    return name + (f"_drop{setting['p_drop_attn']:g}" if "p_drop_attn" in setting else "")


def parse_setting(name: str) -> dict | None:
    """{"task", "backbone", "seed", "setting"} of a name :func:`setting_name` wrote; None for another file."""
    m = _NAME.fullmatch(name)
    if m is None:
        return None
    task, backbone, seed, lr, wu, drop = m.groups()
    setting = {"lr": float(lr), "warmup_steps": int(wu)}
    if drop is not None:
        setting["p_drop_attn"] = float(drop)
    return {"task": task, "backbone": backbone, "seed": int(seed), "setting": setting}


def _overrides(setting: dict) -> list[str]:
    sets = [f"train.lr={setting['lr']!r}", f"train.warmup_steps={setting['warmup_steps']}"]
    return sets + ([f"transformer.p_drop_attn={setting['p_drop_attn']!r}"] if "p_drop_attn" in setting else [])


def run_setting(task: str, backbone: str, setting: dict, train_steps: int, dataset: str | Path | None = None,
                seed: int = 0, work: str | Path = "outputs/tuning", curves: str | Path = "data/studies/tuning",
                episodes: int = 20, workers: int = 2, max_steps: int | None = None, overrides: Sequence[str] = (),
                progress: bool = True, log=print) -> dict:
    """Train one setting and read its curve (both resuming); skipped when ``curves`` holds its curve to
    ``train_steps``. ``overrides`` go after the setting's (for tests). Returns {"setting", "skipped"}."""
    from ..runtime import shipped
    from .converged import DATASETS, SNAPSHOTS, train_and_curve
    from .curves import read_curve
    from .design_grid import grid_config

    name = setting_name(task, backbone, seed, setting)
    curve_json = Path(curves) / f"{name}.json"
    if curve_json.exists() and read_curve(curve_json)["last_step"] >= train_steps:
        log(f"{name}: held in {curve_json}, skipped")
        return {"setting": name, "skipped": True}
    cfg = grid_config(task, backbone, "delta", seed, train_steps, (*SNAPSHOTS, *_overrides(setting), *overrides))
    train_and_curve(name, cfg, Path(dataset or shipped(*DATASETS[task])), Path(work) / name, curve_json,
                    curve_json.with_suffix(".png"), episodes, workers, max_steps, progress, log)
    return {"setting": name, "skipped": False}


def _score(row: dict) -> tuple:
    """Higher is better: success at the last step, then reaching 90% sooner."""
    reach = row["reaches_0.9"]
    return row["last"]["successes"] / row["last"]["episodes"], -(reach["step"] if reach else float("inf"))


def tuning_table(curves: str | Path = "data/studies/tuning") -> dict:
    """Every setting held in ``curves``: {"settings": [...], "backbones": [the spread of each]}."""
    from .converged import brief
    from .curves import read_curve

    rows = []
    for path in sorted(Path(curves).glob("*.json")):
        named = parse_setting(path.stem)
        if named is None:
            continue
        curve = read_curve(path)
        pts = sorted(curve["points"], key=lambda p: p["step"])
        reach = curve["first_reaching"].get("0.9")
        by_step = {p["step"]: p for p in pts}
        rows.append({**named, "name": path.stem, "preset": named["setting"] == _preset(named["task"], named["backbone"]),
                     "points": [brief(p) for p in pts], "last": brief(pts[-1]), "status": curve["status"],
                     "reaches_0.9": None if reach is None else brief(by_step[reach["step"]])})
    groups: dict[tuple, list] = {}
    for r in rows:
        groups.setdefault((r["task"], r["backbone"]), []).append(r)
    spread = []
    for (task, backbone), rs in sorted(groups.items()):
        best = max(rs, key=_score)
        preset = next((r for r in rs if r["preset"]), None)
        spread.append({"task": task, "backbone": backbone, "settings": len(rs),
                       "reaching_0.9": sum(r["reaches_0.9"] is not None for r in rs),
                       "last_successes": sorted(r["last"]["successes"] for r in rs),
                       "best": best["name"], "best_last": best["last"], "best_reaches_0.9": best["reaches_0.9"],
                       "preset": None if preset is None else preset["name"],
                       "preset_within_noise_of_best": None if preset is None else
                       preset["last"]["ci95"][1] >= best["last"]["ci95"][0]})
    return {"settings": rows, "backbones": spread}


def plot_tuning(table: dict):
    """Success against training steps, a panel per task and backbone, a line per setting (the preset's thick)."""
    import matplotlib.pyplot as plt

    keys = [(b["task"], b["backbone"]) for b in table["backbones"]]
    if not keys:
        raise ValueError("the sweep holds no setting yet")
    fig, axes = plt.subplots(1, len(keys), figsize=(5 * len(keys), 3.6), sharey=True, squeeze=False)
    for ax, (task, backbone) in zip(axes[0], keys):
        for r in (r for r in table["settings"] if (r["task"], r["backbone"]) == (task, backbone)):
            steps = [p["step"] for p in r["points"]]
            rate = [p["successes"] / p["episodes"] for p in r["points"]]
            label = r["name"].split(f"seed{r['seed']}_")[1] + (" (preset)" if r["preset"] else "")
            ax.plot(steps, rate, "o-", ms=3, lw=2.5 if r["preset"] else 1, label=label)
        ax.set(title=f"{task}, {backbone}", xlabel="training steps", xscale="log", ylim=(-0.02, 1.02))
        ax.legend(fontsize=6, loc="upper left")
    axes[0][0].set_ylabel("success (study episodes)")
    fig.tight_layout()
    return fig
