"""The command line: ``python -m dp_lab <command> --help``.

Commands, in the order of the data path:
    collect        scripted demos -> robosuite demo.hdf5 (through DataCollectionWrapper)
    teleop         your own demos, by keyboard or gamepad, on a local page -> the same demo.hdf5
    merge          several demo.hdf5 files -> one, each demo marked human or scripted
    convert        robomimic's convert_robosuite: env_args, num_samples, train/valid mask
    states-to-obs  robomimic's dataset_states_to_obs: render cameras and low-dim obs from states
    to-zarr        robomimic-style image hdf5 -> compressed zarr replay buffer
    train, eval, export   a policy from a dataset; its success rate on unseen episodes; a small copy
    curve          a run's learning curve: each of its snapshots evaluated on the study seeds
    study          horizon / steps / modes (notebook 04), data (03), film (01), design (06): JSON and a plot
    quickstart     the course's main job, end to end

Every command checks its outputs before its work and never replaces what dp_lab did not make
(dp_lab.safety); ``--dry-run`` stops after those checks and prints what would be written. An expected
failure (bad input, a refused output, a corrupt file, Ctrl-C) is one line on stderr and exit code 2;
``--debug`` (or DP_LAB_DEBUG=1) shows the full traceback instead.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
from pathlib import Path


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (and exit code 2), like every other expected failure."""

    def error(self, message):
        self.exit(2, f"error: {self.prog}: {message} (see --help)\n")


def _common(default) -> argparse.ArgumentParser:
    """--dry-run and --debug, before or after the command (the command's copy must not reset them)."""
    p = _Parser(add_help=False)
    p.add_argument("--dry-run", action="store_true", default=default,
                   help="check inputs and outputs, print what would be written, and stop")
    p.add_argument("--debug", action="store_true", default=default, help="show the full traceback of an error")
    return p


def _add(sub, name: str, help: str, description: str | None = None) -> argparse.ArgumentParser:
    return sub.add_parser(name, help=help, description=description or help, parents=[_common(argparse.SUPPRESS)],
                          formatter_class=argparse.ArgumentDefaultsHelpFormatter)


def _overwrite(c: argparse.ArgumentParser) -> None:
    c.add_argument("--overwrite", action="store_true", help="replace existing outputs, if dp_lab made them")


def _int(lo: int, hi: int):
    """An argparse type: a whole number in [lo, hi]."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"{value} is not in [{lo}, {hi}]")
        return value
    return parse


def _float(lo: float, hi: float, hi_open: bool = False):
    """An argparse type: a finite number in [lo, hi] (or [lo, hi) with ``hi_open``)."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not (lo <= value <= hi) or (hi_open and value == hi):
            raise argparse.ArgumentTypeError(f"{value} is not in [{lo}, {hi}{')' if hi_open else ']'}")
        return value
    return parse


SEED = _int(0, 2**31 - 1)


def cmd_collect(a: argparse.Namespace) -> int:
    from .data.robosuite_io import record_demos
    r = record_demos(a.task, a.n_demos, a.out, seed_start=a.seed, robot=a.robot, max_steps=a.max_steps,
                     action_noise=a.action_noise, overwrite=a.overwrite, style=a.style)
    print(f"{r['successes']} demos ({r['attempts']} attempts, mean {sum(r['steps']) / len(r['steps']):.0f} steps) "
          f"-> {r['path']}")
    return 0


def cmd_teleop(a: argparse.Namespace) -> int:
    from . import safety
    from .data.demo_files import check_appendable, env_info
    from .teleop.server import serve
    safety.ready(check_appendable(a.out, a.task, env_info(a.task, a.robot)))   # --dry-run stops here
    serve(a.task, robot=a.robot, out=a.out, size=a.size, port=a.port, open_browser=not a.no_browser)
    return 0


def cmd_merge(a: argparse.Namespace) -> int:
    from .data.demo_files import merge_demos
    r = merge_demos(a.inputs, a.out, overwrite=a.overwrite)
    print(f"{r['demos']} demos ({r['human']} human, {r['scripted']} scripted) -> {r['path']}")
    return 0


def cmd_convert(a: argparse.Namespace) -> int:
    from .data.robosuite_io import convert
    print(f"converted {convert(a.dataset, val_ratio=a.val_ratio, out=a.out, overwrite=a.overwrite)}")
    return 0


def cmd_states_to_obs(a: argparse.Namespace) -> int:
    import time

    from .data.robosuite_io import states_to_obs
    t0 = time.perf_counter()
    out = states_to_obs(a.dataset, a.output_name, done_mode=a.done_mode, camera_names=a.camera_names,
                        camera_height=a.camera_height, camera_width=a.camera_width, workers=a.workers,
                        n_demos=a.n, exclude_next_obs=a.exclude_next_obs, fast_render=not a.default_render,
                        overwrite=a.overwrite)
    import h5py
    with h5py.File(out) as f:
        total = int(f["data"].attrs["total"])
    dt = time.perf_counter() - t0
    print(f"{total} transitions in {dt:.1f} s ({total / dt:.1f} transitions/s) -> {out}")
    return 0


def cmd_to_zarr(a: argparse.Namespace) -> int:
    from .data.robosuite_io import hdf5_to_zarr
    buf = hdf5_to_zarr(a.dataset, a.out, obs_keys=a.obs_keys, overwrite=a.overwrite)
    rep = buf.compression_report()
    raw = sum(r["raw_bytes"] for r in rep.values())
    stored = sum(r["stored_bytes"] for r in rep.values())
    print(f"{buf.n_episodes} episodes, {buf.n_steps} steps, {raw / 2**20:.1f} MiB raw -> "
          f"{stored / 2**20:.1f} MiB on disk ({raw / max(stored, 1):.1f}x) -> {a.out}")
    return 0


def cmd_train(a: argparse.Namespace) -> int:
    import json

    from .config import get_preset, with_overrides
    from .train import train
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
    from .evaluate import evaluate_checkpoint
    res = evaluate_checkpoint(a.checkpoint, episodes=a.episodes, seed=a.seed, video=a.video, json_path=a.json,
                              video_episodes=a.video_episodes, sampler=a.sampler,
                              num_inference_steps=a.inference_steps, n_action_steps=a.action_steps,
                              max_steps=a.max_steps, overwrite=a.overwrite, video_size=a.video_size,
                              workers=a.workers)
    lo, hi = res["ci95"]
    print(f"success {res['successes']}/{res['episodes']} = {res['success_rate']:.0%} (95% CI {lo:.0%}-{hi:.0%}), "
          f"mean length {res['mean_steps']:.0f} steps, {res['episodes_per_minute']:.1f} episodes/min")
    if a.video:
        print(f"video: {a.video}")
    if a.json:
        print(f"json: {a.json}")
    return 0


def cmd_curve(a: argparse.Namespace) -> int:
    from .curves import learning_curve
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

    from .checkpoint import export_checkpoint
    out = export_checkpoint(a.checkpoint, a.out, half=not a.fp32, n_action_steps=a.action_steps,
                            overwrite=a.overwrite)
    print(f"{out}: {os.path.getsize(out) / 2**20:.1f} MiB")
    return 0


def cmd_study(a: argparse.Namespace) -> int:
    import matplotlib
    matplotlib.use("Agg")

    from . import safety, studies, viz
    from .checkpoint import load_policy
    if not a.plot.lower().endswith(".png"):
        raise ValueError(f"--plot {a.plot}: the plot is written as a .png")
    if a.which == "data":
        return _study_data(a)
    if a.which == "film":
        return _study_film(a)
    if a.which == "design":
        return _study_design(a)
    if not a.checkpoint:
        raise ValueError(f"study {a.which} needs --checkpoint: the policy it studies")
    if a.which == "modes" and not a.dataset:
        raise ValueError("study modes needs --dataset: the data the regression baseline trains on")
    reads = [a.checkpoint, a.dataset]
    json_out = safety.Output(a.json, "study", a.overwrite, reads=reads)
    plot_out = safety.Output(a.plot, "plot", a.overwrite, reads=reads)
    safety.ready(json_out, plot_out)
    policy = load_policy(a.checkpoint)
    task, robot = policy.cfg.data.task, policy.cfg.data.robot
    a.seed = studies.STUDY_SEEDS_START if a.seed is None else a.seed
    if a.which == "horizon":
        values = a.values or [1, 2, 4, 8, policy.horizon - policy.n_obs_steps + 1]
        out = studies.horizon_study(policy, task, values, episodes=a.episodes, seed_start=a.seed, robot=robot,
                                    workers=a.workers)
        fig = viz.plot_study(out, "n_action_steps", "action horizon T_a", "mean_action_change",
                             "action change per step (lower: smoother)")
    elif a.which == "steps":
        out = studies.inference_steps_study(policy, task, a.values or [1, 2, 5, 10, 100], episodes=a.episodes,
                                            seed_start=a.seed, robot=robot, workers=a.workers)
        fig = viz.plot_study(out, "num_inference_steps", "DDIM denoising steps", "inference_ms",
                             "ms per action chunk", log_x=True)
    else:
        from .regression import train_regression
        baseline = train_regression(policy.cfg, a.dataset, steps=a.baseline_steps)
        out = studies.modes_study(policy, baseline, task, robot=robot)
        out["baseline"] = {"steps": a.baseline_steps, "train_seconds": baseline.train_seconds, "dataset": a.dataset}
        fig = viz.plot_modes(out)
    rows = out if isinstance(out, list) else [out]
    import shlex
    record = {"study": a.which, "command": "python -m dp_lab " + shlex.join(sys.argv[1:]),
              "checkpoint": a.checkpoint, "task": task, "rows": rows}
    safety.write_json(json_out, record)
    safety.save_figure(plot_out, fig, dpi=120, bbox_inches="tight")
    for r in rows:
        print({k: (round(v, 3) if isinstance(v, float) else v) for k, v in r.items()
               if not isinstance(v, list) or k in ("ci95", "demo_turns", "rollout_turns")})
    print(f"json: {a.json}\nplot: {a.plot}")
    return 0


def _study_film(a: argparse.Namespace) -> int:
    from . import FAST, safety, viz
    from .toy_study import film_study
    json_out = safety.Output(a.json, "study", a.overwrite)
    plot_out = safety.Output(a.plot, "plot", a.overwrite)
    safety.ready(json_out, plot_out)
    return _write_study(a, json_out, plot_out, "film", film_study(a.seeds, fast=FAST), viz.plot_film_study)


def _study_design(a: argparse.Namespace) -> int:
    from . import safety
    from .design_study import design_study, parse_pairs, plot_design
    budget = parse_pairs(a.budget, "--budget", float)
    datasets = parse_pairs(a.data, "--data")
    for path in datasets.values():
        if not Path(path).exists():
            raise FileNotFoundError(f"--data: {path}: no such dataset")
    json_out = safety.Output(a.json, "study", a.overwrite, reads=list(datasets.values()))
    plot_out = safety.Output(a.plot, "plot", a.overwrite, reads=list(datasets.values()))
    safety.ready(json_out, plot_out)
    out = design_study(a.tasks, budget, a.seeds, episodes=a.episodes, study_episodes=a.study_episodes,
                       work=a.work or "outputs/design",
                       datasets=datasets, workers=a.workers, overrides=a.set or [], seed_start=a.seed,
                       max_steps=a.max_steps, obs=a.obs, backbones=a.backbones, spaces=a.spaces)
    return _write_study(a, json_out, plot_out, "design", out, plot_design, lambda c: (
        f"{c['task']:>5} {c['backbone']:>11} {c['action_space']:>8}: {_rate(c)}, {c['train_steps']} steps, "
        f"train {c['train_seconds']} s"))


def _rate(c: dict) -> str:
    return f"{c['successes']}/{c['episodes']} = {c['success_rate']:.0%} (95% CI {c['ci95'][0]:.0%}-{c['ci95'][1]:.0%})"


def _write_study(a: argparse.Namespace, json_out, plot_out, name: str, result: dict, plot, line=None) -> int:
    """Write a study's record (with the command that made it) and its plot; print a line per cell."""
    import shlex

    from . import safety
    out = {"study": name, "command": "python -m dp_lab " + shlex.join(sys.argv[1:]), **result}
    safety.write_json(json_out, out)
    safety.save_figure(plot_out, plot(out), dpi=120, bbox_inches="tight")
    for c in out.get("cells", []) if line else []:
        print(line(c))
    print(f"json: {a.json}\nplot: {a.plot}")
    return 0


def _study_data(a: argparse.Namespace) -> int:
    from . import safety, viz
    from .config import get_preset, with_overrides
    from .data_study import data_study
    with_overrides(get_preset(a.config), a.set or [])   # a bad preset or override fails here, before work
    json_out = safety.Output(a.json, "study", a.overwrite)
    plot_out = safety.Output(a.plot, "plot", a.overwrite)
    safety.ready(json_out, plot_out)
    out = data_study(a.config, a.demos, a.noise, a.seeds, episodes=a.episodes, work=a.work or "outputs/data_study",
                     seed_start=a.seed, overrides=a.set or [])
    return _write_study(a, json_out, plot_out, "data", out, lambda o: viz.plot_data_study([o]), lambda c: (
        f"N={c['n_demos']:>3} noise={c['action_noise']:g}: {_rate(c)}, train {c['train_minutes']} min"))


def cmd_quickstart(a: argparse.Namespace) -> int:
    from .quickstart import run_lift, run_toy
    if a.toy:
        out = run_toy(Path(a.out), fast=a.fast, overwrite=a.overwrite)
        print(f"figure: {out['figure']}")
        print(f"diffusion samples  left {out['diffusion']['left']:.0%}  right {out['diffusion']['right']:.0%}  "
              f"through the obstacle {out['diffusion']['gap']:.0%}")
        print(f"MSE regressor      through the obstacle {out['regressor']['gap']:.0%}")
        return 0
    out = run_lift(Path(a.out), fast=a.fast, overwrite=a.overwrite)
    lo, hi = out["ci95"]
    print(f"\nLift low-dim policy: success {out['success_rate']:.0%} on {out['episodes']} unseen episodes "
          f"(95% CI {lo:.0%}-{hi:.0%}); trained {out['train_s'] / 60:.1f} min, whole run {out['total_s'] / 60:.1f} min")
    print(f"video: {out['video']}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from .runtime import is_fast
    from .sim.tasks import TASKS
    p = _Parser(prog="python -m dp_lab", description="Diffusion Policy course tools.", parents=[_common(False)])
    sub = p.add_subparsers(dest="command", required=True, metavar="command")

    c = _add(sub, "collect", "record scripted expert demos into a robosuite demo.hdf5")
    c.add_argument("--task", default="Lift", choices=sorted(TASKS), help="a task of dp_lab.sim.tasks.TASKS")
    c.add_argument("--n-demos", type=_int(1, 100_000), default=20, help="successful demos to record")
    c.add_argument("--out", default="outputs/lift/demo.hdf5", help="output demo.hdf5")
    c.add_argument("--seed", type=SEED, default=0, help="first episode seed; attempt i uses seed + i")
    c.add_argument("--robot", default="Panda")
    c.add_argument("--max-steps", type=_int(1, 100_000), default=None,
                   help="step limit per episode (default: per task)")
    c.add_argument("--action-noise", type=_float(0, 1), default=0.0,
                   help="std of noise added to executed arm actions; the file keeps the clean labels")
    c.add_argument("--style", default=None, help="the expert's demo style, where it has styles "
                   "(NutAssemblySquare: ph, one proficient style; mh, a mixture of three operators' qualities)")
    _overwrite(c)
    c.set_defaults(func=cmd_collect)

    c = _add(sub, "teleop", "record your own demos by keyboard or gamepad on a local page",
             "Serve the teleop page on 127.0.0.1 and open it: drive the robot with the keys (W/S, A/D, R/F, "
             "space for the gripper) or a gamepad; each saved episode is appended to --out, a robosuite "
             "demo.hdf5 that convert, states-to-obs and to-zarr take as they are.")
    c.add_argument("--task", default="Lift", choices=sorted(TASKS), help="a task of dp_lab.sim.tasks.TASKS")
    c.add_argument("--robot", default="Panda", choices=["Panda", "MyCobot"])
    c.add_argument("--out", default="demos/human.hdf5", help="demo.hdf5 to append saved demos to")
    c.add_argument("--size", type=_int(32, 512), default=128, help="camera view side, pixels")
    c.add_argument("--port", type=_int(0, 65535), default=8765, help="port on 127.0.0.1 (0: any free one)")
    c.add_argument("--no-browser", action="store_true", help="print the address instead of opening a browser")
    c.set_defaults(func=cmd_teleop)

    c = _add(sub, "merge", "merge demo.hdf5 files into one, each demo marked human or scripted",
             "Merge robosuite demo.hdf5 files (from collect, teleop or robosuite's own recorder) into a new one: "
             "demos renumbered in input order, each keeping its seed and model_file and gaining source "
             "(human or scripted) and origin (file:demo). The inputs must share env, robot and controller.")
    c.add_argument("--inputs", nargs="+", required=True, help="demo.hdf5 files, in the order to merge")
    c.add_argument("--out", required=True, help="the merged demo.hdf5")
    _overwrite(c)
    c.set_defaults(func=cmd_merge)

    c = _add(sub, "convert", "add robomimic's env_args, num_samples and train/valid mask",
             "Add robomimic's env_args, num_samples and a train/valid mask: in place for a demo.hdf5 that dp_lab "
             "recorded, or into a copy (--out) for any other, such as one from robosuite's own collection.")
    c.add_argument("--dataset", required=True, help="a robosuite demo.hdf5")
    c.add_argument("--out", default=None, help="write the converted copy here (default: in place, for dp_lab's "
                   "own demo files only)")
    c.add_argument("--val-ratio", type=_float(0, 1, hi_open=True), default=0.1)
    _overwrite(c)
    c.set_defaults(func=cmd_convert)

    c = _add(sub, "states-to-obs", "render observations from a demo file's states (robomimic's dataset_states_to_obs)")
    c.add_argument("--dataset", required=True, help="a converted demo.hdf5")
    c.add_argument("--output-name", "--output_name", default="image.hdf5",
                   help="output file name (beside the dataset) or path")
    c.add_argument("--done-mode", "--done_mode", type=int, default=2, choices=[0, 1, 2],
                   help="0: done on success, 1: done at the end, 2: both")
    c.add_argument("--camera-names", "--camera_names", nargs="*", default=["agentview", "robot0_eye_in_hand"])
    c.add_argument("--camera-height", "--camera_height", type=_int(8, 2048), default=84)
    c.add_argument("--camera-width", "--camera_width", type=_int(8, 2048), default=84)
    c.add_argument("--workers", type=_int(1, 256), default=None, help="processes (default: one per CPU)")
    c.add_argument("--n", type=_int(1, 100_000), default=None, help="only the first n demos")
    c.add_argument("--default-render", action="store_true",
                   help="keep robosuite's shadows, reflections and multisampling (slower)")
    c.add_argument("--exclude-next-obs", "--exclude_next_obs", action="store_true",
                   help="skip next_obs (halves the file; training does not use it)")
    _overwrite(c)
    c.set_defaults(func=cmd_states_to_obs)

    c = _add(sub, "to-zarr", "write a robomimic-style image hdf5 into a compressed zarr replay buffer")
    c.add_argument("--dataset", required=True, help="an image hdf5 from states-to-obs")
    c.add_argument("--out", required=True, help="output folder, e.g. lift.zarr")
    c.add_argument("--obs-keys", nargs="*", default=None, help="obs keys to keep (default: all)")
    _overwrite(c)
    c.set_defaults(func=cmd_to_zarr)

    c = _add(sub, "train", "train a diffusion policy on a zarr replay buffer or an image hdf5")
    c.add_argument("--dataset", required=True, help="a .zarr replay buffer, or a robomimic-style image .hdf5 "
                   "(cached to .zarr beside it on first use)")
    c.add_argument("--config", default="lift_lowdim", help="a named preset (see dp_lab.config.PRESETS)")
    c.add_argument("--out", required=True, help="output folder: checkpoint.pt, metrics.jsonl")
    c.add_argument("--steps", type=_int(1, 100_000_000), default=None, help="override train.num_steps")
    c.add_argument("--seed", type=SEED, default=None, help="override train.seed")
    c.add_argument("--set", nargs="*", metavar="PART.FIELD=VALUE", help="config overrides, e.g. train.lr=3e-4")
    c.add_argument("--resume", action="store_true", help="resume --out's checkpoint, which must exist; with "
                   "--set train.num_steps=N (or --steps N) it extends a finished run")
    c.add_argument("--no-resume", action="store_true", help="refuse to run if --out holds a checkpoint "
                   "(default: resume it)")
    c.add_argument("--overwrite", action="store_true", help="with --no-resume: train a new run and, when it "
                   "ends, put it in place of the dp_lab run in --out")
    c.set_defaults(func=cmd_train)

    c = _add(sub, "eval", "evaluate a checkpoint in closed loop on unseen seeded episodes")
    c.add_argument("--checkpoint", required=True)
    c.add_argument("--episodes", type=_int(1, 100_000), default=50)
    c.add_argument("--seed", type=SEED, default=None, help="first episode seed (default: the evaluation range, "
                   "disjoint from training demos)")
    c.add_argument("--video", default=None, help="write an mp4 grid of the first episodes here")
    c.add_argument("--video-episodes", type=_int(0, 100), default=4)
    c.add_argument("--video-size", type=_int(16, 1024), default=None, help="video frame size in px (default 256)")
    c.add_argument("--json", default=None, help="write the results here")
    c.add_argument("--sampler", choices=["ddpm", "ddim"], default=None, help="default: the checkpoint's config")
    c.add_argument("--inference-steps", type=_int(1, 100_000), default=None)
    c.add_argument("--action-steps", type=_int(1, 1024), default=None, help="T_a to execute per chunk (default: config)")
    c.add_argument("--max-steps", type=_int(1, 100_000), default=None)
    c.add_argument("--workers", type=_int(1, 256), default=1, help="processes playing episodes, a core each "
                   "(same results as 1, seed for seed)")
    _overwrite(c)
    c.set_defaults(func=cmd_eval)

    c = _add(sub, "curve", "a run's learning curve: each snapshot evaluated on the same study episodes",
             "evaluate every snapshot a run kept (train --set train.snapshot_every=N) on the same episodes of the "
             "study seeds (2,000,000 up), with Wilson intervals; resumes from --json; prints the best step to "
             "measure on the evaluation seeds")
    c.add_argument("--run", required=True, help="a train --out folder with snapshots/")
    c.add_argument("--episodes", type=_int(1, 100_000), default=20)
    c.add_argument("--seed", type=SEED, default=None, help="first episode seed (default: the study seeds, 2,000,000)")
    c.add_argument("--json", default=None, help="keep the curve here (and resume from it)")
    c.add_argument("--plot", default=None, help="plot it here (.png): success against steps and minutes")
    c.add_argument("--sampler", choices=["ddpm", "ddim"], default=None, help="default: the checkpoint's config")
    c.add_argument("--inference-steps", type=_int(1, 100_000), default=None)
    c.add_argument("--action-steps", type=_int(1, 1024), default=None, help="T_a to execute per chunk (default: config)")
    c.add_argument("--max-steps", type=_int(1, 100_000), default=None)
    c.add_argument("--workers", type=_int(1, 256), default=1, help="processes playing episodes, a core each")
    c.add_argument("--overwrite", action="store_true", help="start --json again when it holds other settings")
    c.set_defaults(func=cmd_curve)

    c = _add(sub, "export", "a small, shippable copy of a checkpoint: EMA weights only, fp16")
    c.add_argument("--checkpoint", required=True)
    c.add_argument("--out", required=True)
    c.add_argument("--fp32", action="store_true", help="keep float32 weights")
    c.add_argument("--action-steps", type=_int(1, 1024), default=None,
                   help="T_a the copy runs with by default (an inference choice; default: as trained)")
    _overwrite(c)
    c.set_defaults(func=cmd_export)

    c = _add(sub, "study", "studies: T_a, DDIM steps, multimodality (notebook 04); demos and noise (03)",
             "horizon: success and smoothness against T_a; steps: success and latency against DDIM steps; "
             "modes: sampled chunks at a start where the demos disagree, next to an MSE-regression baseline; "
             "data: train --config on the first N demos for each --demos, --noise and --seeds, and evaluate "
             "each policy on the evaluation seeds (dp_lab.data_study). horizon, steps and modes use the study "
             "seeds (from 2,000,000), apart from training and evaluation seeds. film: notebook 01's toy with "
             "FiLM and with the bias alone, for each --seeds (dp_lab.toy_study; DP_LAB_FAST=1 shortens it). "
             "design: unet and transformer x delta and absolute actions, each cell trained for the same "
             "--budget seconds of one core, for each --seeds (dp_lab.design_study).")
    c.add_argument("which", choices=["horizon", "steps", "modes", "data", "film", "design"])
    c.add_argument("--checkpoint", default=None, help="horizon, steps, modes: the policy studied")
    c.add_argument("--episodes", type=_int(1, 100_000), default=20, help="episodes per setting")
    c.add_argument("--seed", type=SEED, default=None, help="first episode seed (default: the study seeds "
                   "from 2,000,000; data: the "
                   "evaluation seeds, from 1,000,000)")
    c.add_argument("--config", default="lift_lowdim", help="data: the preset trained in every cell")
    c.add_argument("--demos", type=_int(1, 100_000), nargs="+", default=[5, 10, 25, 50, 100],
                   help="data: numbers of demos")
    c.add_argument("--noise", type=_float(0, 1), nargs="+", default=[0.0, 0.2],
                   help="data: DART-style action noise (std in normalised action units) of the recorded demos")
    c.add_argument("--seeds", type=SEED, nargs="+", default=[0], help="data: training seeds per cell; film: training seeds")
    c.add_argument("--set", nargs="*", metavar="PART.FIELD=VALUE", help="data: config overrides for every cell")
    c.add_argument("--work", default=None, help="data, design: where the demos, buffers and runs go (default "
                   "outputs/data_study, outputs/design) "
                   "(a rerun reads back the cells that finished)")
    c.add_argument("--values", type=_int(1, 100_000), nargs="*", default=None,
                   help="T_a values (horizon; default 1 2 4 8 15) or DDIM step counts (steps; default 1 2 5 10 100)")
    c.add_argument("--dataset", default=None, help="modes: the dataset the regression baseline trains on")
    c.add_argument("--tasks", nargs="+", default=["Stack", "Lift"], help="design: the tasks")
    c.add_argument("--budget", nargs="+", metavar="TASK=SECONDS", default=[],
                   help="design: seconds of one core each cell trains for, per task, e.g. Stack=360 Lift=180")
    c.add_argument("--data", nargs="*", metavar="TASK=ZARR", default=[],
                   help="design: a task's replay buffer (with action_abs); default: recorded under --work/<task>")
    c.add_argument("--study-episodes", type=_int(0, 100_000), default=20,
                   help="design: study-seed episodes per run, on which the runs to ship are picked")
    c.add_argument("--workers", type=_int(1, 64), default=2, help="design: cells trained at once, a core each; "
                   "horizon, steps: processes playing episodes (the same results as one)")
    c.add_argument("--obs", choices=["lowdim", "image"], default="lowdim",
                   help="design: low-dim observations, or both cameras at 84 px plus proprioception (Lift only)")
    c.add_argument("--backbones", nargs="+", choices=["unet", "transformer"], default=["unet", "transformer"],
                   help="design: the backbones of the grid")
    c.add_argument("--spaces", nargs="+", choices=["delta", "absolute"], default=["delta", "absolute"],
                   help="design: the action spaces of the grid")
    c.add_argument("--max-steps", type=_int(1, 100_000), default=None,
                   help="design: actions per episode (default: the task's, Lift 200, Stack 400)")
    c.add_argument("--baseline-steps", type=_int(1, 10_000_000), default=3000, help="modes: regression training steps")
    c.add_argument("--json", required=True)
    c.add_argument("--plot", required=True, help="a .png")
    _overwrite(c)
    c.set_defaults(func=cmd_study)

    c = _add(sub, "quickstart", "run Lift end to end: collect, render, zarr, train, evaluate, video",
             "Collect 100 Lift demos, render them, build the zarr, train a low-dim policy, evaluate it on 50 "
             "unseen episodes and write a video. --toy runs the 2D multimodal toy instead.")
    c.add_argument("--toy", action="store_true", help="the 2D multimodal toy of notebook 01")
    c.add_argument("--out", default="outputs/quickstart", help="output folder")
    c.add_argument("--fast", action="store_true", default=is_fast(), help="shrink training, as DP_LAB_FAST=1 does")
    c.add_argument("--overwrite", action="store_true", help="replace an earlier quickstart's outputs in --out")
    c.set_defaults(func=cmd_quickstart)
    return p


def _one_line(exc: BaseException, kept: list) -> str:
    if isinstance(exc, OSError) and exc.strerror:   # a read-only or full disk, a missing file ...
        where = f"{exc.filename}: " if exc.filename else ""
        done = f"kept what was finished before: {', '.join(map(str, kept))}" if kept else "nothing was written"
        return f"{where}{exc.strerror}; {done} (temporary files were removed)"
    text = str(exc.args[0]) if isinstance(exc, KeyError) and exc.args else str(exc)
    return " ".join(text.split()) or type(exc).__name__


def _interrupted(signum, frame):   # SIGTERM: the same clean-up and message as Ctrl-C
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    """Run one command; an expected failure is one line on stderr and exit code 2."""
    previous = signal.signal(signal.SIGTERM, _interrupted) if signal.getsignal(signal.SIGTERM) == signal.SIG_DFL \
        else None
    try:
        return _run(argv)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _run(argv: list[str] | None) -> int:
    debug = os.environ.get("DP_LAB_DEBUG", "") not in ("", "0")
    try:
        from . import safety
        from .data.robosuite_io import CollectionError
    except KeyboardInterrupt:   # while importing: nothing has started
        print("interrupted: nothing written", file=sys.stderr)
        return 2
    before = len(safety.committed())
    try:
        args = build_parser().parse_args(argv)
        debug = debug or args.debug
        safety.DRY_RUN = args.dry_run
        return args.func(args)
    except safety.DryRun as plan:
        print(plan)
        return 0
    except KeyboardInterrupt as exc:
        if debug:
            raise
        kept = [str(p) for p in safety.committed()[before:]]
        why = str(exc.args[0]) if exc.args else ("kept " + ", ".join(kept) if kept else "nothing written")
        print(f"interrupted: {why}", file=sys.stderr)
        return 2
    except (ValueError, KeyError, OSError, FloatingPointError, CollectionError) as exc:   # expected: one line
        if debug:
            raise
        print(f"error: {_one_line(exc, safety.committed()[before:])}", file=sys.stderr)
        return 2
    finally:
        safety.DRY_RUN = False


if __name__ == "__main__":
    code = main()
    signal.signal(signal.SIGINT, signal.SIG_IGN)   # done: a Ctrl-C while Python shuts down changes nothing
    sys.exit(code)
