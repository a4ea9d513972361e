"""How many demos does Lift need, and does DART-style action noise matter? (notebooks 02 and 03)

The summer report trained on 6 demos and got a policy that "was not useful". This study answers the
question it could not: it trains the same recipe on the first N demos of one recorded set, for each
N, action noise and training seed, and evaluates every policy on the same unseen seeds::

    python -m dp_lab study data --config lift_lowdim --demos 5 10 25 50 100 --noise 0 0.2 \\
        --seeds 0 1 --episodes 50 --work outputs/data_study --out data/studies/lift_data_lowdim.json

The data. For each action noise, :func:`prepare_data` records ``max(demos)`` scripted demos (demo s
is episode seed s, so the first N demos of the set are the same N demos whatever the largest N), with
the executed action noised and the expert's clean action recorded (``record_demos(action_noise=)``),
and renders the observations the config needs. Training on N demos uses ``data.max_episodes = N``
and ``data.val_ratio = 0``: every one of the N demos is trained on.

Seeds. Evaluation uses the evaluation seeds (1,000,000 up), which no demo and no choice touched:
the study picks nothing, it measures.

Resuming. Each cell is one ``train`` run folder in ``work`` with its evaluation ``eval.json`` beside
it; a cell whose evaluation exists is read back, not redone, so a killed study goes on where it
stopped. The results JSON and its plot are written at the end.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Sequence

__all__ = ["prepare_data", "cell_config", "fitting_batch", "window_count", "data_study", "cell_name", "summarise", "run_cell"]


KEYBOARD_MAX_STEPS = 400   # a keyboard-like Lift demo takes about four times the expert's 54 steps


def cell_name(config: str, n_demos: int, noise: float, seed: int) -> str:
    return f"{config}_n{n_demos}_noise{noise:g}_seed{seed}"


def prepare_data(work: Path, noise: float, n_demos: int, cameras: Sequence[str], size: int = 84,
                 task: str = "Lift", fast: bool = False, keyboard: bool = False) -> Path:
    """Record, convert, render and buffer ``n_demos`` demos with ``noise`` under ``work``; the zarr path.

    One folder per noise and cameras (``work/noise<σ>/``, ``work/noise<σ>_<camera>..._<size>px/``): the
    demos are the same in both (seeded expert, seeded noise), rendered for each. A finished buffer with at least ``n_demos`` episodes
    and the ``cameras`` is reused; otherwise the folder's files (dp_lab's own) are made again.
    ``keyboard`` records them as robosuite's keyboard teleop would (``record_demos(keyboard=True)``),
    in ``work/keyboard_noise<σ>...``.
    """
    from ..data.collect import record_demos
    from ..data.dataset import hdf5_to_zarr
    from ..data.observations import states_to_obs
    from ..data.robomimic import convert
    from ..data.replay_buffer import ReplayBuffer

    folder = Path(work) / (("keyboard_" if keyboard else "") + f"noise{noise:g}" + "".join(f"_{c}" for c in cameras)
                           + (f"_{size}px" if cameras else ""))
    zarr_path = folder / "buffer.zarr"
    keys = [f"{c}_image" for c in cameras] + ["action_abs"]   # a buffer from before absolute actions is made again
    if zarr_path.exists():
        try:
            buf = ReplayBuffer.open(zarr_path)
            if buf.n_episodes >= n_demos and all(k in buf for k in keys):
                return zarr_path
        except (OSError, ValueError, KeyError):   # an unfinished or foreign buffer: made again below
            pass
    folder.mkdir(parents=True, exist_ok=True)
    demo = folder / "demo.hdf5"
    if not _has_demos(demo, n_demos, noise, keyboard):   # recording is the slow part: a finished file is kept
        demo = record_demos(task, n_demos, demo, seed_start=0, action_noise=noise, overwrite=True, keyboard=keyboard,
                            max_steps=KEYBOARD_MAX_STEPS if keyboard else None)["path"]
    convert(demo, val_ratio=0.0)
    obs = states_to_obs(demo, "obs.hdf5", camera_names=tuple(cameras), camera_height=size,
                            camera_width=size, exclude_next_obs=True, overwrite=True)
    hdf5_to_zarr(obs, zarr_path, overwrite=True)
    return zarr_path


def _has_demos(path: Path, n_demos: int, noise: float, keyboard: bool = False) -> bool:
    """Whether ``path`` is a demo file dp_lab recorded with ``noise`` (and by keyboard or not), holding at
    least ``n_demos`` demos."""
    import h5py

    from .. import safety
    if safety.mark_of(path) != "demo":
        return False
    try:
        with h5py.File(path, "r") as f:
            return (float(f["data"].attrs.get("dp_lab_action_noise", -1)) == float(noise)
                    and bool(f["data"].attrs.get("dp_lab_keyboard", False)) == keyboard
                    and sum(k.startswith("demo_") for k in f["data"]) >= n_demos)
    except (OSError, KeyError):
        return False


def cell_config(cfg, buf, n_demos: int, seed: int = 0):
    """``cfg`` trained on the first ``n_demos`` episodes of ``buf`` (all of them: no validation split).

    The batch is the preset's, or the largest power of two the demos have windows for: five Lift
    demos without action noise hold 245 training windows, fewer than the presets' batch of 256, so
    that cell trains on batches of 128 (for the same number of steps); five noisy ones hold 265.
    """
    from ..config import with_overrides

    return with_overrides(cfg, [f"data.max_episodes={n_demos}", "data.val_ratio=0.0", f"train.seed={seed}",
                                f"train.batch_size={fitting_batch(buf, cfg, n_demos)}"])


def window_count(buf, cfg, n_demos: int) -> int:
    """The training windows of ``cfg``'s horizons in the first ``n_demos`` episodes of ``buf``."""
    from ..data.sampler import SequenceSampler

    hc = cfg.horizon
    return len(SequenceSampler(buf, hc.horizon, hc.n_obs_steps, hc.n_action_steps,
                               episode_ids=list(range(min(n_demos, buf.n_episodes))), keys=["action"], obs_keys=[]))


def fitting_batch(buf, cfg, n_demos: int) -> int:
    """The largest power-of-two fraction of ``cfg``'s batch that ``n_demos`` episodes of ``buf`` fill."""
    n = window_count(buf, cfg, n_demos)
    batch = cfg.train.batch_size
    while batch > n and batch > 1:
        batch //= 2
    return batch


def _cell(cfg, zarr_path: Path, run_dir: Path, n_demos: int, noise: float, seed: int, episodes: int,
          seed_start: int, progress: bool, max_steps: int | None = None, workers: int = 1) -> dict:
    """Train (or resume) one cell and evaluate it; the row, read back if it was done before."""
    from ..data.replay_buffer import ReplayBuffer

    cfg = cell_config(cfg, ReplayBuffer.open(zarr_path), n_demos, seed)
    return run_cell(cfg, zarr_path, run_dir, {"config": cfg.name, "n_demos": n_demos, "action_noise": noise,
                                              "train_seed": seed}, episodes, seed_start, progress, max_steps,
                    workers=workers)


def run_cell(cfg, zarr_path: Path, run_dir: Path, row: dict, episodes: int, seed_start: int, progress: bool,
             max_steps: int | None = None, study_episodes: int = 0, workers: int = 1) -> dict:
    """Train ``cfg`` on ``zarr_path`` into ``run_dir`` (resuming), evaluate its EMA policy on
    ``episodes`` seeds from ``seed_start``, and return ``row`` with the outcome. The row is saved as
    ``run_dir/eval.json``; a study run again reads it back instead of redoing a finished cell with the
    same config and seeds. ``study_episodes`` > 0 also evaluates on the study seeds (from
    ``dp_lab.studies.inference.STUDY_SEEDS_START``), the seeds a choice between runs may be made on.
    ``workers`` processes play the episodes (the same outcomes as one; the design grid, which trains a
    cell per core, keeps one)."""
    import json

    from .. import safety
    from ..sim.evaluate import evaluate_checkpoint
    from ..safety.marks import MARK
    from .inference import STUDY_SEEDS_START
    from ..config import Config
    from ..training.loop import train

    eval_path = run_dir / "eval.json"
    if eval_path.exists():
        done = json.loads(eval_path.read_text())
        done.pop(MARK, None)
        stored = done.get("train_config")   # read back, so a config field newer than the row counts as its default
        stored = Config.from_dict(stored).to_dict() if isinstance(stored, dict) else stored
        if (done.get("episodes"), done.get("seed_start"), done.get("max_steps"), stored,
                done.get("study_episodes", 0)) == (episodes, seed_start, max_steps, cfg.to_dict(), study_episodes):
            return done
    run = train(cfg, zarr_path, run_dir, resume=True, progress=progress)
    t0 = time.perf_counter()
    res = evaluate_checkpoint(run_dir / "checkpoint.pt", episodes=episodes, seed=seed_start, progress=progress,
                              max_steps=max_steps, overwrite=True, workers=workers)
    row = {**row, "episodes": episodes, "seed_start": seed_start, "max_steps": max_steps,
           "successes": res["successes"], "success_rate": res["success_rate"], "ci95": res["ci95"],
           "mean_steps": res["mean_steps"], "train_steps": cfg.train.num_steps, "batch_size": cfg.train.batch_size,
           "train_seconds": run["train_seconds"], "val_loss": run["metrics"].get("val_loss"),
           "eval_seconds": time.perf_counter() - t0, "inference_ms": res["inference_ms"], "machine": res["machine"],
           "per_episode": res["per_episode"], "train_config": cfg.to_dict(), "precision": run["precision"]}
    if study_episodes:
        study = evaluate_checkpoint(run_dir / "checkpoint.pt", episodes=study_episodes, seed=STUDY_SEEDS_START,
                                    progress=progress, max_steps=max_steps, overwrite=True, workers=workers)
        row.update(study_episodes=study_episodes, study_successes=study["successes"])
    safety.write_json(safety.Output(eval_path, "eval", overwrite=True), row)
    return row


def data_study(config: str = "lift_lowdim", demos: Sequence[int] = (5, 10, 25, 50, 100),
               noises: Sequence[float] = (0.0, 0.2), seeds: Sequence[int] = (0,), episodes: int = 50,
               work: str | Path = "outputs/data_study", seed_start: int | None = None,
               overrides: Sequence[str] = (), max_steps: int | None = None, progress: bool = True,
               workers: int = 1) -> dict:
    """Success over unseen seeds for each (N demos, action noise, training seed); JSON-ready.

    Returns {"config", "demos", "noises", "seeds", "episodes", "seed_start", "rows": [...],
    "cells": [...]}: one row per run (success with its 95% Wilson interval, training and evaluation
    seconds) and one cell per (N, noise) pooling its seeds' episodes (the pooled interval counts
    every episode, so it says how sure the mean is, not how much seeds differ; the per-seed rates
    are listed beside it).
    """
    from ..config import get_preset, with_overrides
    from ..sim.envs import EVAL_SEEDS_START
    from ..sim.interface import camera_names_for

    cfg = with_overrides(get_preset(config), list(overrides))
    seed_start = EVAL_SEEDS_START if seed_start is None else int(seed_start)
    demos = sorted(int(n) for n in demos)
    if not demos or demos[0] < 1:
        raise ValueError(f"data_study: demos must be positive counts, got {demos}")
    work = Path(work)
    cams = camera_names_for(cfg.obs.keys)
    rows = []
    for noise in noises:
        zarr_path = prepare_data(work, float(noise), demos[-1], cams, task=cfg.data.task)
        for n in demos:
            for seed in seeds:
                run_dir = work / "runs" / cell_name(config, n, float(noise), int(seed))
                rows.append(_cell(cfg, zarr_path, run_dir, n, float(noise), int(seed), episodes, seed_start,
                                  progress, max_steps, workers))
                r = rows[-1]
                print(f"[data study] {config} N={n} noise={noise:g} seed={seed}: {r['successes']}/{episodes} "
                      f"(train {r['train_seconds'] / 60:.1f} min)", flush=True)
    return summarise({"config": config, "demos": demos, "noises": [float(x) for x in noises],
                      "seeds": [int(s) for s in seeds], "episodes": episodes, "seed_start": seed_start,
                      "overrides": list(overrides), "rows": rows})


def summarise(result: dict) -> dict:
    """Add ``cells``: per (n_demos, action_noise), the seeds' rates and the pooled Wilson interval."""
    from ..sim.evaluate import wilson_interval

    cells = {}
    for r in result["rows"]:
        c = cells.setdefault((r["n_demos"], r["action_noise"]), {"n_demos": r["n_demos"],
                                                                 "action_noise": r["action_noise"],
                                                                 "seed_rates": [], "successes": 0, "episodes": 0,
                                                                 "train_minutes": []})
        c["seed_rates"].append(r["success_rate"])
        c["successes"] += r["successes"]
        c["episodes"] += r["episodes"]
        c["train_minutes"].append(round(r["train_seconds"] / 60, 2))
    for c in cells.values():
        c["success_rate"] = c["successes"] / c["episodes"]
        c["ci95"] = list(wilson_interval(c["successes"], c["episodes"]))
    result["cells"] = sorted(cells.values(), key=lambda c: (c["action_noise"], c["n_demos"]))
    return result
