"""Learning curves: a run's success against its training steps and seconds, read off its snapshots.

    python -m dp_lab train ... --set train.snapshot_every=250 train.snapshot_spacing=log --out RUN
    python -m dp_lab curve --run RUN --episodes 20 --workers 2 --json curve.json --plot curve.png

Every snapshot (:mod:`dp_lab.training.snapshots`) is evaluated on the same episodes, from the study seeds
(``studies.STUDY_SEEDS_START``, 2,000,000 up: never a training demo's seed, never an evaluation seed),
so the curve may be used to choose (a step, a recipe) and the choice is then measured on the
evaluation seeds (``eval --checkpoint RUN/snapshots/step_<picked>.pt``), which played no part in it.

Each point carries its Wilson interval. From the points, :func:`summarise` says

* ``best``: the highest success (on a tie, the later step: as good, and trained longer);
* ``plateau``: the first point whose interval holds the best point's rate and every later point's;
  the curve has ``plateaued`` when some later point confirms it, else it is ``rising`` (or has only
  just arrived) and the run was too short to say;
* ``first_reaching``: the first step (and seconds) at which success reached 0.5, 0.8 and 0.9.

:func:`at_minutes` reads a curve at a budget: the snapshot a run stopped after that many minutes
would have kept. Comparing recipes at equal minutes is comparing curves there.

It resumes: the points already in ``--json`` (same episodes, seed and settings) are kept and only the
snapshots that have none are evaluated; the JSON is written again after each point.
"""

from __future__ import annotations

import os
from pathlib import Path

from .. import safety
from ..training.snapshots import list_snapshots

__all__ = ["learning_curve", "summarise", "read_curve", "at_minutes", "shifted", "plot_learning_curves", "LEVELS"]

LEVELS = (0.5, 0.8, 0.9)   # the success rates first_reaching reports


def _settings(episodes, seed, max_steps, n_action_steps, sampler, num_inference_steps) -> dict:
    return {"episodes": episodes, "seed": seed, "max_steps": max_steps, "n_action_steps": n_action_steps,
            "sampler": sampler, "num_inference_steps": num_inference_steps}


def read_curve(path: str | os.PathLike) -> dict:
    """A curve JSON written by :func:`learning_curve`, checked to be one."""
    import json

    p = Path(path)
    if safety.mark_of(p) != "curve":
        raise ValueError(f"{p} is not a learning curve dp_lab wrote")
    return json.loads(p.read_text())


def summarise(points: list[dict], levels=LEVELS) -> dict:
    """best, plateau, status and first_reaching of ``points`` (each {"step", "train_seconds",
    "success_rate", "ci95"}, any order); see the module docstring."""
    pts = sorted(points, key=lambda p: p["step"])
    if not pts:
        raise ValueError("a curve needs at least one point")
    best = max(pts, key=lambda p: (p["success_rate"], p["step"]))
    plateau = None
    for i, p in enumerate(pts):
        lo, hi = p["ci95"]
        if lo <= best["success_rate"] <= hi and all(lo <= q["success_rate"] <= hi for q in pts[i:]):
            plateau = p
            break
    status = "plateaued" if plateau is not None and plateau["step"] < pts[-1]["step"] else "rising"
    first = {}
    for level in levels:
        hit = next((p for p in pts if p["success_rate"] >= level), None)
        first[f"{level:g}"] = None if hit is None else {"step": hit["step"], "train_seconds": hit["train_seconds"]}
    brief = lambda p: None if p is None else {k: p[k] for k in ("step", "train_seconds", "success_rate", "ci95")}
    return {"best": brief(best), "plateau": brief(plateau), "status": status, "first_reaching": first,
            "last_step": pts[-1]["step"]}


def at_minutes(curve: dict, minutes: float) -> dict | None:
    """The last point of ``curve`` taken within ``minutes`` of training (None if none was): what a run
    stopped at that budget would have. A curve whose last point came sooner ran out of steps first;
    its last point is returned, as the run it had then is the run it has."""
    pts = sorted(curve["points"], key=lambda p: p["step"])
    within = [p for p in pts if p["train_seconds"] <= 60 * minutes]
    return within[-1] if within else None


def learning_curve(run: str | os.PathLike, episodes: int = 20, seed: int | None = None, workers: int = 1,
                   json_path: str | os.PathLike | None = None, plot: str | os.PathLike | None = None,
                   overwrite: bool = False, max_steps: int | None = None, n_action_steps: int | None = None,
                   sampler: str | None = None, num_inference_steps: int | None = None, progress: bool = True,
                   log=print) -> dict:
    """Evaluate each snapshot of training run ``run`` on ``episodes`` study episodes; the JSON-ready curve.

    ``json_path`` is where the curve is kept and resumed from (an existing one of other settings is
    refused unless ``overwrite``, which starts it again); ``plot`` a PNG of success against steps and
    against training minutes. Both are checked before any episode runs.
    """
    from ..policy.checkpoint import load_checkpoint
    from ..config.checks import check_count
    from ..sim.evaluate import evaluate_checkpoint
    from ..sim.evaluate import wilson_interval
    from .inference import STUDY_SEEDS_START

    check_count("episodes", episodes, 1, 100_000)
    check_count("workers", workers, 1, 256)
    seed = STUDY_SEEDS_START if seed is None else seed
    check_count("seed", seed, 0, 2**31 - 1 - episodes)
    run = Path(run)
    snaps = list_snapshots(run)
    if not snaps:
        raise ValueError(f"{run} holds no snapshots ({run / 'snapshots'}): train it with --set "
                         "train.snapshot_every=N (and train.snapshot_spacing=log for log-spaced steps)")
    settings = _settings(episodes, seed, max_steps, n_action_steps, sampler, num_inference_steps)
    json_out = safety.Output(json_path, "curve", overwrite=True, reads=[run]) if json_path else None
    # the curve's own plot, drawn again from the points each time (only a curve plot dp_lab drew is replaced)
    png_out = safety.Output(plot, "curve_plot", overwrite=True, reads=[run]) if plot else None
    old = {}
    if json_out is not None and json_out.path.exists():
        was = read_curve(json_out.path)
        if was.get("settings") != settings or Path(was.get("run", "")).resolve() != run.resolve():
            if not overwrite:
                raise safety.OutputError(f"{json_out.shown} holds the curve of {was.get('run')} with settings "
                                         f"{was.get('settings')}, not these: pass --overwrite to start it again")
        else:
            old = {p["step"]: p for p in was.get("points", [])}
    safety.ready(json_out, png_out)

    def save(curve: dict) -> None:   # after every point: where a killed curve resumes from
        if json_out is not None:
            safety.write_json(safety.Output(json_out.path, "curve", overwrite=True, reads=[run]),
                              {**curve, **summarise(curve["points"])})

    res = {"run": str(run), "settings": settings, "points": []}
    for step, path in snaps:
        if step in old and old[step].get("snapshot") == path.name:
            res["points"].append(old[step])
            continue
        ev = evaluate_checkpoint(path, episodes=episodes, seed=seed, max_steps=max_steps, sampler=sampler,
                                 num_inference_steps=num_inference_steps, n_action_steps=n_action_steps,
                                 workers=workers, progress=progress)
        meta = load_checkpoint(path).get("meta", {})
        point = {"step": step, "train_seconds": float(meta.get("train_seconds", float("nan"))),
                 "snapshot": path.name, "successes": ev["successes"], "episodes": ev["episodes"],
                 "success_rate": ev["success_rate"], "ci95": list(wilson_interval(ev["successes"], ev["episodes"])),
                 "mean_steps": ev["mean_steps"], "failure_phases": ev.get("failure_phases"),
                 "per_episode": [{k: e[k] for k in ("seed", "success", "steps")} for e in ev["per_episode"]],
                 "machine": ev.get("machine")}
        point.update({k: v for k, v in ev.items() if k.startswith("mean_max_")})   # a scored task's (Push-T: coverage)
        res["points"].append(point)
        lo, hi = point["ci95"]
        log(f"step {step:>7}: {point['successes']}/{point['episodes']} = {point['success_rate']:.0%} "
            f"({lo:.0%}-{hi:.0%}) after {point['train_seconds'] / 60:.1f} min of training")
        save(res)
    save(res)
    res.update(summarise(res["points"]))
    if png_out is not None:
        import matplotlib.pyplot as plt

        fig = plot_learning_curves({run.name: res})
        safety.save_figure(png_out, fig, dpi=110, bbox_inches="tight")
        plt.close(fig)
    return res


def shifted(curve: dict, seconds: float) -> dict:
    """``curve`` with ``seconds`` added to every point's training time: a second stage's curve read
    against the whole recipe's minutes (a policy on pretrained encoders, with the pretraining first)."""
    points = [{**p, "train_seconds": p["train_seconds"] + seconds} for p in curve["points"]]
    return {**curve, "points": points, **summarise(points)}   # the summary's minutes shifted with them


def plot_learning_curves(curves: dict[str, dict], axes=None):
    """Success (with its Wilson interval, shaded) against training steps and against training minutes,
    one line per curve of :func:`learning_curve` ({label: curve}); the plateau's start
    marked where a curve has plateaued."""
    import matplotlib.pyplot as plt

    if axes is None:
        fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), sharey=True)
    for label, c in curves.items():
        pts = sorted(c["points"], key=lambda p: p["step"])
        rate = [p["success_rate"] for p in pts]
        lo, hi = [p["ci95"][0] for p in pts], [p["ci95"][1] for p in pts]
        for ax, x in zip(axes, ([p["step"] for p in pts], [p["train_seconds"] / 60 for p in pts])):
            line, = ax.plot(x, rate, "o-", ms=3, label=f"{label} ({c.get('status', '?')})")
            ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.15, lw=0)
            plateau = c.get("plateau")
            if plateau and c.get("status") == "plateaued":
                px = plateau["step"] if ax is axes[0] else plateau["train_seconds"] / 60
                ax.axvline(px, color=line.get_color(), ls=":", lw=1)
    n = {c["settings"]["episodes"] for c in curves.values()}
    axes[0].set(xlabel="training steps", ylabel=f"success ({'/'.join(map(str, sorted(n)))} study episodes)",
                ylim=(-0.02, 1.02))
    axes[0].set_xscale("log")
    steps = sorted({p["step"] for c in curves.values() for p in c["points"]})
    axes[0].minorticks_off()
    axes[0].set_xticks(steps if len(steps) <= 10 else steps[::-(-len(steps) // 10)])
    axes[0].set_xticklabels([f"{s:,}" for s in axes[0].get_xticks()], rotation=45, fontsize=7)
    axes[1].set(xlabel="training minutes (wall clock of the run)")
    axes[0].legend(fontsize=7, loc="lower right")
    axes[0].figure.tight_layout()
    return axes[0].figure
