"""``states-to-obs``: robomimic's ``dataset_states_to_obs`` step, the frames a robot would have seen.

It reloads each demo's ``model_file``, sets every state, and writes::

    data/demo_N/obs/<key>        (T, ...)  low-dim keys, and <camera>_image (T, H, W, 3) uint8, upright
    data/demo_N/next_obs/<key>   (T, ...)  the observation after actions[t]
    data/demo_N/{actions, states, rewards, dones}
    data/demo_N/actions_abs      (T, 7)    the OSC goal each delta action aimed at (position and
                                           axis-angle, base frame: dp_lab.sim.absolute), for an
                                           OSC_POSE delta arm; to-zarr turns it into "action_abs"

``done_mode`` as robomimic: 0 done when the next state is a success, 1 done at the last step only,
2 both. Each state is rendered once (next_obs is obs shifted by one, plus the final frame), demos are
spread over worker processes, and render settings are re-applied after every reload.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np

from .. import safety
from ..config.checks import check_count
from .hdf5 import MAX_DEMOS, DatasetError, check_demos, open_hdf5, read_env_args

__all__ = ["DEFAULT_CAMERAS", "states_to_obs"]

DEFAULT_CAMERAS = ("agentview", "robot0_eye_in_hand")
_WORKER: dict = {}   # a worker process's env, and the model XML it last loaded


def _make_args(env_args: dict) -> tuple[str, object, dict]:
    """(task, robot, the other keywords) of a file's env_args, as make_env takes them."""
    kwargs = dict(env_args.get("env_kwargs", {}))
    task = kwargs.pop("env_name", None) or env_args["env_name"]
    robot = kwargs.pop("robots", "Panda")
    if isinstance(robot, (list, tuple)):
        robot = robot[0] if len(robot) == 1 else list(robot)
    for k in ("has_renderer", "has_offscreen_renderer", "use_camera_obs", "camera_names", "camera_heights",
              "camera_widths", "camera_depths", "hard_reset", "ignore_done", "reward_shaping", "render_camera"):
        kwargs.pop(k, None)
    return task, robot, kwargs


def _env_from_args(env_args: dict, camera_names: Sequence[str], height: int, width: int, fast_render: bool = True):
    from ..sim.envs import make_env

    task, robot, kwargs = _make_args(env_args)
    # Every worker reloads its first demo's model before its first frame (_render_demo), and the reload
    # makes a new render context, single-sampled through without_multisampling: making this env with
    # the fast settings would remake its first context for nothing (0.6 s under llvmpipe).
    env = make_env(task, robot=robot, camera_names=tuple(camera_names), camera_size=height,
                   camera_heights=height, camera_widths=width, fast_render=False, **kwargs)
    env._dp_lab_fast_render = bool(fast_render)   # what reset_from_xml reads: the settings, after the reload
    return env


def _worker_init(env_args: dict, camera_names: Sequence[str], height: int, width: int, fast_render: bool,
                 ignore_ctrl_c: bool = False) -> None:
    if ignore_ctrl_c:   # a worker process: the parent handles Ctrl-C and shuts the pool down
        import signal
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    _WORKER.pop("xml", None)   # a new env holds no demo's model yet (a stale entry would skip the reload)
    _WORKER["env"] = _env_from_args(env_args, camera_names, height, width, fast_render)


def _render_demo(job: tuple) -> dict:
    """In a worker: every observation of one demo. job = (name, model_file, states, actions, done_mode)."""
    from ..sim.absolute import convertible, delta_to_absolute
    from ..sim.envs import format_obs, reset_from_xml

    name, model_file, states, actions, done_mode = job
    env = _WORKER["env"]
    # Reload the demo's own model (Lift's cube size lives in it), unless this worker has it loaded
    # already: demos recorded by one env share one XML, and a reload costs about a second.
    if _WORKER.get("xml") != model_file:
        reset_from_xml(env, model_file)
        _WORKER["xml"] = model_file
    # the goals the controller aimed at, for absolute-action training (see dp_lab.sim.absolute)
    actions_abs = delta_to_absolute(env, None, states, actions) if convertible(env) else None
    frames, rewards, success = [], [], []
    for t in range(len(states) + 1):
        if t < len(states):
            env.sim.set_state_from_flattened(states[t])
            env.sim.forward()
        else:                          # the state after the last action: play it
            env.sim.set_state_from_flattened(states[-1])
            env.sim.forward()
            env.step(actions[-1])
        frames.append(format_obs(env._get_observations(force_update=True)))
        if t > 0:
            rewards.append(float(env.reward(actions[t - 1])))  # Stack.reward needs the action
            success.append(bool(env._check_success()))
    T = len(states)
    dones = np.zeros(T, dtype=np.int64)
    if done_mode in (1, 2):
        dones[-1] = 1
    if done_mode in (0, 2):
        dones |= np.array(success, dtype=np.int64)
    keys = frames[0].keys()
    stacked = {k: np.stack([fr[k] for fr in frames]) for k in keys}
    return {"name": name, "obs": {k: v[:-1] for k, v in stacked.items()},
            "next_obs": {k: v[1:] for k, v in stacked.items()},
            "rewards": np.array(rewards, dtype=np.float64), "dones": dones, "actions_abs": actions_abs}


def _render_jobs(jobs: Iterator[tuple], env_args, cams, h, w, workers: int, fast_render: bool) -> Iterator[dict]:
    if workers <= 1:
        _worker_init(env_args, cams, h, w, fast_render)
        try:
            for job in jobs:
                yield _render_demo(job)
        finally:
            _WORKER.pop("env").close()
        return
    from ..runtime import pool_map

    # a worker that dies (seen once, mid-study, with no OOM) restarts the pool once: see pool_map
    yield from pool_map(_render_demo, jobs, workers, initializer=_worker_init,
                        initargs=(env_args, cams, h, w, fast_render, True))


def states_to_obs(dataset: str | os.PathLike, output_name: str = "image.hdf5", done_mode: int = 2,
                  camera_names: Sequence[str] = DEFAULT_CAMERAS, camera_height: int = 84, camera_width: int = 84,
                  workers: int | None = None, n_demos: int | None = None, exclude_next_obs: bool = False,
                  fast_render: bool = True, overwrite: bool = False, progress: bool = True) -> Path:
    """Render every demo's states into observations; write a robomimic-layout hdf5 beside ``dataset``.

    ``output_name`` is a file name (placed in the dataset's folder) or a path. ``workers`` defaults to
    one process per CPU (each renders whole demos), or fewer for small files, where starting a
    worker would cost more than it saves. ``exclude_next_obs`` halves the file, as robomimic's
    ``--exclude-next-obs`` does (the replay buffer does not need it). ``fast_render=False`` keeps
    robosuite's default shadows, reflections and multisampling. Returns the output path.
    """
    from tqdm.auto import tqdm

    _check_args(done_mode, camera_height, camera_width, workers, n_demos)
    dataset = Path(dataset)
    out = Path(output_name)
    if out.parent == Path("."):
        out = dataset.parent / out
    target = safety.Output(out, "observations", overwrite=overwrite, reads=[dataset])
    camera_names = tuple(camera_names)
    with open_hdf5(dataset) as src:
        keys = check_demos(src)[:n_demos]
        n_steps = sum(src["data"][k]["actions"].shape[0] for k in keys)
        if workers is None:  # a worker costs a start-up (~4 s: imports, env, GL context) and a frame ~15 ms a
            # camera, so a second one pays from ~150 transitions (measured: 648 in 15.2 s on 2, 29.4 s on 1)
            workers = min(os.cpu_count() or 1, len(keys), max(1, n_steps // 150))
        env_args = read_env_args(src)
        from ..sim.setup import check_make_args
        task, _, kwargs = _make_args(env_args)
        check_make_args(task, kwargs, f"states-to-obs: {dataset}")   # before any worker starts
        _check_cameras(env_args, camera_names, src["data"][keys[0]].attrs["model_file"], dataset)
        env_args_out = json.loads(json.dumps(env_args))
        env_args_out.setdefault("env_kwargs", {}).update(
            has_offscreen_renderer=bool(camera_names), use_camera_obs=bool(camera_names),
            camera_names=list(camera_names), camera_heights=camera_height, camera_widths=camera_width)

        def jobs():
            for k in keys:
                g = src["data"][k]
                yield (k, g.attrs["model_file"], g["states"][()], g["actions"][()], done_mode)

        safety.ready(target)
        with target.write() as tmp, safety.hdf5_file(tmp, "w") as dst:
            data = dst.create_group("data")
            total = 0
            with tqdm(total=n_steps, unit="step", desc="states-to-obs", disable=not progress) as bar:
                for res in _render_jobs(jobs(), env_args, camera_names, camera_height, camera_width, workers,
                                        fast_render):   # (the bar closes however this ends: an error starts a line)
                    dst.room()   # a full disk stops the rendering at once
                    n = _write_demo(data, src["data"][res["name"]], res, exclude_next_obs)
                    total += n
                    bar.update(n)
            data.attrs["total"] = total
            data.attrs["env_args"] = json.dumps(env_args_out, indent=4)
            if "mask" in src:
                for k in src["mask"]:
                    names = [n for n in src["mask"][k][()] if n.decode() in keys]
                    dst.create_dataset(f"mask/{k}", data=np.array(names, dtype="S"))
    return out


def _check_args(done_mode, camera_height, camera_width, workers, n_demos) -> None:
    if done_mode not in (0, 1, 2):
        raise ValueError(f"done_mode must be 0, 1 or 2, got {done_mode}")
    for name, v in (("camera_height", camera_height), ("camera_width", camera_width)):
        check_count(name, v, 8, 2048)
    if workers is not None:
        check_count("workers", workers, 1, 256)
    if n_demos is not None:
        check_count("n_demos", n_demos, 1, MAX_DEMOS)


def _write_demo(data, g_src, res: dict, exclude_next_obs: bool) -> int:
    """One rendered demo into the output's ``data`` group, beside its source's attributes; its steps."""
    g = data.create_group(res["name"])
    g.attrs["model_file"] = g_src.attrs["model_file"]
    for a in g_src.attrs:
        if a not in ("model_file", "num_samples"):
            g.attrs[a] = g_src.attrs[a]
    n = g_src["actions"].shape[0]
    g.attrs["num_samples"] = n
    g.create_dataset("actions", data=g_src["actions"][()])
    if res["actions_abs"] is not None:
        g.create_dataset("actions_abs", data=res["actions_abs"])
    g.create_dataset("states", data=g_src["states"][()])
    g.create_dataset("rewards", data=res["rewards"])
    g.create_dataset("dones", data=res["dones"])
    for part in ("obs",) if exclude_next_obs else ("obs", "next_obs"):
        for k, v in res[part].items():
            if v.ndim == 4:  # images: a chunk per frame, light gzip
                g.create_dataset(f"{part}/{k}", data=v, chunks=(1,) + v.shape[1:], compression="gzip",
                                 compression_opts=1)
            else:
                g.create_dataset(f"{part}/{k}", data=v)
    return n


def _check_cameras(env_args: dict, camera_names: Sequence[str], model_xml: str, dataset: Path) -> None:
    """Fail before any rendering if a camera is not in the demo's model."""
    cams = set(re.findall(r"<camera[^>]*\bname=\"([^\"]+)\"", model_xml))
    bad = [c for c in camera_names if c not in cams]
    if bad:
        raise DatasetError(f"{dataset}: unknown camera {bad[0]!r}; the {env_args.get('env_name')} model has "
                           f"cameras {sorted(cams)}")
