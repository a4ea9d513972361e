"""The data path's commands: collect, teleop, merge, convert, states-to-obs, to-zarr, and to and from
lerobot's format (:mod:`dp_lab.data`)."""

from __future__ import annotations

import argparse
import json

from .args import SEED, add_command, add_overwrite, number, whole


def cmd_collect(a: argparse.Namespace) -> int:
    from ..data.collect import record_demos
    r = record_demos(a.task, a.n_demos, a.out, seed_start=a.seed, robot=a.robot, max_steps=a.max_steps,
                     action_noise=a.action_noise, overwrite=a.overwrite, style=a.style,
                     keyboard=a.keyboard, camera_names=tuple(a.camera_names), camera_size=a.camera_size)
    print(f"{r['successes']} demos ({r['attempts']} attempts, mean {sum(r['steps']) / len(r['steps']):.0f} steps) "
          f"-> {r['path']}")
    return 0


def cmd_teleop(a: argparse.Namespace) -> int:
    from .. import safety
    from ..data.demo_files import check_appendable, env_info
    from ..data.self_recorded import check_self_appendable
    from ..sim.tasks import get_task
    from ..teleop.server import serve
    spec = get_task(a.task, "teleop")
    out = check_self_appendable(a.out, spec) if spec.make_env is not None else check_appendable(a.out, a.task, env_info(a.task, a.robot))
    safety.ready(out)   # --dry-run stops here
    serve(a.task, robot=a.robot, out=a.out, size=a.size, port=a.port, open_browser=not a.no_browser)
    return 0


def cmd_merge(a: argparse.Namespace) -> int:
    from ..data.demo_files import merge_demos
    r = merge_demos(a.inputs, a.out, overwrite=a.overwrite)
    print(f"{r['demos']} demos ({r['human']} human, {r['scripted']} scripted) -> {r['path']}")
    return 0


def cmd_convert(a: argparse.Namespace) -> int:
    from ..data.robomimic import convert
    print(f"converted {convert(a.dataset, val_ratio=a.val_ratio, out=a.out, overwrite=a.overwrite)}")
    return 0


def cmd_states_to_obs(a: argparse.Namespace) -> int:
    import time

    from ..data.observations import states_to_obs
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
    from ..data.dataset import hdf5_to_zarr
    buf = hdf5_to_zarr(a.dataset, a.out, obs_keys=a.obs_keys, overwrite=a.overwrite)
    rep = buf.compression_report()
    raw = sum(r["raw_bytes"] for r in rep.values())
    stored = sum(r["stored_bytes"] for r in rep.values())
    print(f"{buf.n_episodes} episodes, {buf.n_steps} steps, {raw / 2**20:.1f} MiB raw -> "
          f"{stored / 2**20:.1f} MiB on disk ({raw / max(stored, 1):.1f}x) -> {a.out}")
    return 0


def _pairs(items: list[str], what: str) -> dict[str, str]:
    bad = [x for x in items if x.count("=") != 1 or x.startswith("=") or x.endswith("=")]
    if bad:
        raise ValueError(f"--rename wants {what}, got {bad[0]!r}")
    return dict(x.split("=") for x in items)


def cmd_to_lerobot(a: argparse.Namespace) -> int:
    from ..data.lerobot import META, write_lerobot
    out = write_lerobot(a.dataset, a.out, task=a.task, fps=a.fps, rename=_pairs(a.rename, "KEY=LEROBOT_NAME"),
                        overwrite=a.overwrite)
    info = json.loads((out / "meta" / "info.json").read_text())
    print(f"{info['total_episodes']} episodes, {info['total_frames']} frames at {info['fps']} Hz, features "
          f"{[k for k in info['features'] if k not in META]} -> {a.out}")
    return 0


def cmd_from_lerobot(a: argparse.Namespace) -> int:
    from ..data.lerobot import read_lerobot
    buf = read_lerobot(a.root, a.out, keys=a.keys, rename=_pairs(a.rename, "LEROBOT_NAME=KEY"), env_name=a.task,
                       overwrite=a.overwrite)
    print(f"{buf.n_episodes} episodes, {buf.n_steps} steps, keys {list(buf.keys)} -> {a.out}")
    return 0



def register(sub) -> None:
    """Add this group's commands to the ``python -m dp_lab`` parser."""
    from ..sim.tasks import TASKS
    c = add_command(sub, "collect", "record scripted expert demos into a robosuite demo.hdf5")
    c.add_argument("--task", default="Lift", choices=sorted(TASKS), help="a task of dp_lab.sim.tasks.TASKS")
    c.add_argument("--n-demos", type=whole(1, 100_000), default=20, help="successful demos to record")
    c.add_argument("--out", default="outputs/lift/demo.hdf5", help="output demo.hdf5")
    c.add_argument("--seed", type=SEED, default=0, help="first episode seed; attempt i uses seed + i")
    c.add_argument("--robot", default="Panda")
    c.add_argument("--max-steps", type=whole(1, 100_000), default=None,
                   help="step limit per episode (default: per task)")
    c.add_argument("--action-noise", type=number(0, 1), default=0.0,
                   help="std of noise added to executed arm actions; the file keeps the clean labels")
    c.add_argument("--keyboard", action="store_true", help="record as robosuite's keyboard teleop would (the "
                   "summer report's demos): one key at a time, fixed steps; give --max-steps room (Lift: 400)")
    c.add_argument("--style", default=None, help="the expert's demo style, where it has styles "
                   "(NutAssemblySquare: ph, one proficient style; mh, a mixture of three operators' qualities; "
                   "PushT: replan, steps back before every push; steady, walks faster and pushes on from its contact)")
    c.add_argument("--camera-names", nargs="*", default=[], help="a task that records itself (PushT: overhead): its "
                   "cameras, rendered as it records (a robosuite task's come from states-to-obs)")
    c.add_argument("--camera-size", type=whole(16, 1024), default=96, help="with --camera-names: their size in px")
    add_overwrite(c)
    c.set_defaults(func=cmd_collect)

    c = add_command(sub, "teleop", "record your own demos by keyboard or gamepad on a local page",
                    "Serve the teleop page on 127.0.0.1 and open it: drive the robot with the keys (W/S, A/D, R/F, "
                    "space for the gripper) or a gamepad; each saved episode is appended to --out, a robosuite "
                    "demo.hdf5 that convert, states-to-obs and to-zarr take as they are.")
    c.add_argument("--task", default="Lift", choices=sorted(TASKS), help="a task of dp_lab.sim.tasks.TASKS")
    c.add_argument("--robot", default="Panda", choices=["Panda", "MyCobot"])
    c.add_argument("--out", default="demos/human.hdf5", help="demo.hdf5 to append saved demos to")
    c.add_argument("--size", type=whole(32, 512), default=128, help="camera view side, pixels")
    c.add_argument("--port", type=whole(0, 65535), default=8765, help="port on 127.0.0.1 (0: any free one)")
    c.add_argument("--no-browser", action="store_true", help="print the address instead of opening a browser")
    c.set_defaults(func=cmd_teleop)

    c = add_command(sub, "merge", "merge demo.hdf5 files into one, each demo marked human or scripted",
                    "Merge robosuite demo.hdf5 files (from collect, teleop or robosuite's own recorder) into a new one: "
                    "demos renumbered in input order, each keeping its seed and model_file and gaining source "
                    "(human or scripted) and origin (file:demo). The inputs must share env, robot and controller.")
    c.add_argument("--inputs", nargs="+", required=True, help="demo.hdf5 files, in the order to merge")
    c.add_argument("--out", required=True, help="the merged demo.hdf5")
    add_overwrite(c)
    c.set_defaults(func=cmd_merge)

    c = add_command(sub, "convert", "add robomimic's env_args, num_samples and train/valid mask",
                    "Add robomimic's env_args, num_samples and a train/valid mask: in place for a demo.hdf5 that dp_lab "
                    "recorded, or into a copy (--out) for any other, such as one from robosuite's own collection.")
    c.add_argument("--dataset", required=True, help="a robosuite demo.hdf5")
    c.add_argument("--out", default=None, help="write the converted copy here (default: in place, for dp_lab's "
                   "own demo files only)")
    c.add_argument("--val-ratio", type=number(0, 1, hi_open=True), default=0.1)
    add_overwrite(c)
    c.set_defaults(func=cmd_convert)

    c = add_command(sub, "states-to-obs", "render observations from a demo file's states (robomimic's dataset_states_to_obs)")
    c.add_argument("--dataset", required=True, help="a converted demo.hdf5")
    c.add_argument("--output-name", "--output_name", default="image.hdf5",
                   help="output file name (beside the dataset) or path")
    c.add_argument("--done-mode", "--done_mode", type=int, default=2, choices=[0, 1, 2],
                   help="0: done on success, 1: done at the end, 2: both")
    c.add_argument("--camera-names", "--camera_names", nargs="*", default=["agentview", "robot0_eye_in_hand"])
    c.add_argument("--camera-height", "--camera_height", type=whole(8, 2048), default=84)
    c.add_argument("--camera-width", "--camera_width", type=whole(8, 2048), default=84)
    c.add_argument("--workers", type=whole(1, 256), default=None, help="processes (default: one per CPU)")
    c.add_argument("--n", type=whole(1, 100_000), default=None, help="only the first n demos")
    c.add_argument("--default-render", action="store_true",
                   help="keep robosuite's shadows, reflections and multisampling (slower)")
    c.add_argument("--exclude-next-obs", "--exclude_next_obs", action="store_true",
                   help="skip next_obs (halves the file; training does not use it)")
    add_overwrite(c)
    c.set_defaults(func=cmd_states_to_obs)

    c = add_command(sub, "to-zarr", "write a robomimic-style image hdf5 into a compressed zarr replay buffer")
    c.add_argument("--dataset", required=True, help="an image hdf5 from states-to-obs")
    c.add_argument("--out", required=True, help="output folder, e.g. lift.zarr")
    c.add_argument("--obs-keys", nargs="*", default=None, help="obs keys to keep (default: all)")
    add_overwrite(c)
    c.set_defaults(func=cmd_to_zarr)
    _register_lerobot(sub)


def _register_lerobot(sub) -> None:
    c = add_command(sub, "to-lerobot", "write demos as a LeRobotDataset (format v3.0) that lerobot reads",
                    "Write a replay buffer (to-zarr's folder) or a demo hdf5 with observations as a LeRobotDataset "
                    "v3.0 folder: parquet data with camera frames as PNG, meta/info.json, stats, tasks and "
                    "episodes. Open it with lerobot's LeRobotDataset(repo_id, root=OUT).")
    c.add_argument("--dataset", required=True, help="a replay buffer (.zarr) or a demo hdf5 with obs")
    c.add_argument("--out", required=True, help="the dataset folder to write")
    c.add_argument("--task", default=None, help="the episodes' task text (default: the recorded env's name)")
    c.add_argument("--fps", type=whole(1, 1000), default=None, help="control rate (default: the recorded one)")
    c.add_argument("--rename", nargs="*", default=[], metavar="KEY=NAME",
                   help="a lerobot name for a key (default: observation.<key>, observation.images.<camera>)")
    add_overwrite(c)
    c.set_defaults(func=cmd_to_lerobot)

    c = add_command(sub, "from-lerobot", "read a LeRobotDataset (v2.1 or v3.0) into a replay buffer",
                    "Read a LeRobotDataset folder (such as a downloaded lerobot/pusht) into a zarr replay buffer that "
                    "train reads: action and every observation feature not stored as video.")
    c.add_argument("--root", required=True, help="the LeRobotDataset folder (holding meta/info.json)")
    c.add_argument("--out", required=True, help="output folder, e.g. pusht.zarr")
    c.add_argument("--keys", nargs="*", default=None, help="lerobot features to keep (default: all but video)")
    c.add_argument("--rename", nargs="*", default=[], metavar="NAME=KEY",
                   help="a dp_lab key for a feature, e.g. observation.state=agent_pos")
    c.add_argument("--task", default=None, help="the task the demos are of (e.g. PushT), recorded for train's check")
    add_overwrite(c)
    c.set_defaults(func=cmd_from_lerobot)
