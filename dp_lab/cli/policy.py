"""A policy's commands: train it, evaluate it on unseen episodes, read its learning curve, export a small copy."""

from __future__ import annotations

import argparse
from pathlib import Path

from .args import SEED, add_command, add_overwrite, whole


def cmd_train(a: argparse.Namespace) -> int:
    import json

    from ..config import get_preset, with_overrides
    from ..training.loop import train
    cfg = get_preset(a.config)
    sets = list(a.set or [])
    if a.steps is not None:
        sets.append(f"train.num_steps={a.steps}")
    if a.seed is not None:
        sets.append(f"train.seed={a.seed}")
    cfg = with_overrides(cfg, sets)
    if a.resume and a.no_resume:
        raise ValueError("--resume and --no-resume contradict each other; pass one")
    summary = train(cfg, a.dataset, a.out, resume="must" if a.resume else "never" if a.no_resume else "auto",
                    overwrite=a.overwrite)
    print(json.dumps({k: summary[k] for k in ("checkpoint", "steps", "train_seconds", "metrics")}, indent=2))
    return 0


def cmd_eval(a: argparse.Namespace) -> int:
    from ..sim.evaluate import evaluate_checkpoint
    res = evaluate_checkpoint(a.checkpoint, episodes=a.episodes, seed=a.seed, video=a.video, json_path=a.json,
                              video_episodes=a.video_episodes, sampler=a.sampler,
                              num_inference_steps=a.inference_steps, n_action_steps=a.action_steps,
                              max_steps=a.max_steps, overwrite=a.overwrite, video_size=a.video_size,
                              workers=a.workers, timestep_spacing=a.timestep_spacing)
    lo, hi = res["ci95"]
    print(f"success {res['successes']}/{res['episodes']} = {res['success_rate']:.0%} (95% CI {lo:.0%}-{hi:.0%}), "
          f"mean length {res['mean_steps']:.0f} steps, {res['episodes_per_minute']:.1f} episodes/min")
    if a.video:
        print(f"video: {a.video}")
    if a.json:
        print(f"json: {a.json}")
    return 0


def cmd_curve(a: argparse.Namespace) -> int:
    from ..studies.curves import learning_curve
    res = learning_curve(a.run, episodes=a.episodes, seed=a.seed, workers=a.workers, json_path=a.json,
                         plot=a.plot, overwrite=a.overwrite, max_steps=a.max_steps, n_action_steps=a.action_steps,
                         sampler=a.sampler, num_inference_steps=a.inference_steps)
    b, p = res["best"], res["plateau"]
    print(f"best: step {b['step']}, {b['success_rate']:.0%} ({b['ci95'][0]:.0%}-{b['ci95'][1]:.0%}); "
          + (f"plateaued from step {p['step']} ({p['train_seconds'] / 60:.1f} min)" if res["status"] == "plateaued"
             else f"still rising at its last step, {res['last_step']}: train longer to see its plateau"))
    print(f"measure the pick on the evaluation seeds: python -m dp_lab eval --checkpoint "
          f"{Path(a.run) / 'snapshots' / ('step_%08d.pt' % b['step'])} --episodes 50")
    for path in (a.json, a.plot):
        if path:
            print(f"{'json' if path == a.json else 'plot'}: {path}")
    return 0


def cmd_export(a: argparse.Namespace) -> int:
    import os

    from ..policy.checkpoint import export_checkpoint
    out = export_checkpoint(a.checkpoint, a.out, half=not a.fp32, n_action_steps=a.action_steps,
                            overwrite=a.overwrite)
    print(f"{out}: {os.path.getsize(out) / 2**20:.1f} MiB")
    return 0


def _add_episode_settings(c, workers_help: str) -> None:
    """How ``eval`` and ``curve`` play their episodes: the sampler, T_a, the episode length, processes."""
    c.add_argument("--sampler", choices=["ddpm", "ddim", "euler", "heun"], default=None,
                   help="ddpm or ddim for an epsilon policy, euler or heun for a flow one (default: the checkpoint's config)")
    c.add_argument("--inference-steps", type=whole(1, 100_000), default=None)
    c.add_argument("--action-steps", type=whole(1, 1024), default=None, help="T_a to execute per chunk (default: config)")
    c.add_argument("--max-steps", type=whole(1, 100_000), default=None)
    c.add_argument("--workers", type=whole(1, 256), default=1, help=workers_help)


def register(sub) -> None:
    """Add this group's commands to the ``python -m dp_lab`` parser."""
    c = add_command(sub, "train", "train a diffusion policy on a zarr replay buffer or an image hdf5")
    c.add_argument("--dataset", required=True, help="a .zarr replay buffer, or a robomimic-style image .hdf5 "
                   "(cached to .zarr beside it on first use)")
    c.add_argument("--config", default="lift_lowdim", help="a named preset (see dp_lab.config.PRESETS)")
    c.add_argument("--out", required=True, help="output folder: checkpoint.pt, metrics.jsonl")
    c.add_argument("--steps", type=whole(1, 100_000_000), default=None, help="override train.num_steps")
    c.add_argument("--seed", type=SEED, default=None, help="override train.seed")
    c.add_argument("--set", nargs="*", metavar="PART.FIELD=VALUE", help="config overrides, e.g. train.lr=3e-4")
    c.add_argument("--resume", action="store_true", help="resume --out's checkpoint, which must exist; with "
                   "--set train.num_steps=N (or --steps N) it extends a finished run")
    c.add_argument("--no-resume", action="store_true", help="refuse to run if --out holds a checkpoint "
                   "(default: resume it)")
    c.add_argument("--overwrite", action="store_true", help="with --no-resume: train a new run and, when it "
                   "ends, put it in place of the dp_lab run in --out")
    c.set_defaults(func=cmd_train)

    c = add_command(sub, "eval", "evaluate a checkpoint in closed loop on unseen seeded episodes")
    c.add_argument("--checkpoint", required=True)
    c.add_argument("--episodes", type=whole(1, 100_000), default=50)
    c.add_argument("--seed", type=SEED, default=None, help="first episode seed (default: the evaluation range, "
                   "disjoint from training demos)")
    c.add_argument("--video", default=None, help="write an mp4 grid of the first episodes here")
    c.add_argument("--video-episodes", type=whole(0, 100), default=4)
    c.add_argument("--video-size", type=whole(16, 1024), default=None, help="video frame size in px (default 256)")
    c.add_argument("--json", default=None, help="write the results here")
    _add_episode_settings(c, workers_help="processes playing episodes, a core each "
                          "(same results as 1, seed for seed)")
    c.add_argument("--timestep-spacing", choices=["leading", "trailing"], default=None,
                   help="the steps DDPM and DDIM take (default: the checkpoint's config; leading is the reference's, "
                   "trailing starts from pure noise at k = K - 1)")
    add_overwrite(c)
    c.set_defaults(func=cmd_eval)

    c = add_command(sub, "curve", "a run's learning curve: each snapshot evaluated on the same study episodes",
                    "evaluate every snapshot a run kept (train --set train.snapshot_every=N) on the same episodes of the "
                    "study seeds (2,000,000 up), with Wilson intervals; resumes from --json; prints the best step to "
                    "measure on the evaluation seeds")
    c.add_argument("--run", required=True, help="a train --out folder with snapshots/")
    c.add_argument("--episodes", type=whole(1, 100_000), default=20)
    c.add_argument("--seed", type=SEED, default=None, help="first episode seed (default: the study seeds, 2,000,000)")
    c.add_argument("--json", default=None, help="keep the curve here (and resume from it)")
    c.add_argument("--plot", default=None, help="plot it here (.png): success against steps and minutes")
    _add_episode_settings(c, workers_help="processes playing episodes, a core each")
    c.add_argument("--overwrite", action="store_true", help="start --json again when it holds other settings")
    c.set_defaults(func=cmd_curve)

    c = add_command(sub, "export", "a small, shippable copy of a checkpoint: EMA weights only, fp16")
    c.add_argument("--checkpoint", required=True)
    c.add_argument("--out", required=True)
    c.add_argument("--fp32", action="store_true", help="keep float32 weights")
    c.add_argument("--action-steps", type=whole(1, 1024), default=None,
                   help="T_a the copy runs with by default (an inference choice; default: as trained)")
    add_overwrite(c)
    c.set_defaults(func=cmd_export)
