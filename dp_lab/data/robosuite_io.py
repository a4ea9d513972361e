"""robosuite and robomimic hdf5 files: record demos, convert, render states to observations.

The data path's first three steps, each a function and a command (``python -m dp_lab <cmd>``):

1. ``collect`` (:func:`record_demos`): scripted experts through robosuite's ``DataCollectionWrapper``
   into the ``demo.hdf5`` layout robosuite's ``collect_human_demonstrations`` writes::

       data                attrs: date, time, repository_version, env, env_info (JSON)
       data/demo_1         attrs: model_file (the MJCF XML the episode ran in)
           states          (T, D_state) flattened MuJoCo states, states[t] is the state before actions[t]
           actions         (T, D_a)

2. ``convert`` (:func:`convert`), robomimic's ``convert_robosuite`` step, in place: ``data.attrs["env_args"]``
   (JSON: type 1 = robosuite, env_name, env_version, env_kwargs), ``num_samples`` per demo, ``total``,
   and a train/valid split as ``mask/train`` and ``mask/valid`` (demo names as bytes).

3. ``states-to-obs`` (:func:`states_to_obs`), robomimic's ``dataset_states_to_obs`` step: reload each
   demo's ``model_file``, set every state, and write what the robot would have seen::

       data/demo_N/obs/<key>        (T, ...)  low-dim keys, and <camera>_image (T, H, W, 3) uint8, upright
       data/demo_N/next_obs/<key>   (T, ...)  the observation after actions[t]
       data/demo_N/{actions, states, rewards, dones}
       data/demo_N/actions_abs      (T, 7)    the OSC goal each delta action aimed at (position and
                                              axis-angle, base frame: dp_lab.sim.absolute), for an
                                              OSC_POSE delta arm; to-zarr turns it into "action_abs"

   ``done_mode`` as robomimic: 0 done when the next state is a success, 1 done at the last step only,
   2 both. Each state is rendered once (next_obs is obs shifted by one, plus the final frame),
   demos are spread over worker processes, and render settings are re-applied after every reload.

Demos are read in numeric order (``demo_0``/``demo_1`` first, ``demo_10`` after ``demo_9``). Every
output goes through :mod:`dp_lab.safety`: checked before the work, written to a temporary path and
renamed at the end (an error, Ctrl-C or a kill leaves nothing partial behind), and never over a file
dp_lab did not make or over an input. Bad input raises :class:`DatasetError`, naming the file, the demo
and the key; a run whose scripted demos fail raises :class:`CollectionError`.

A demo recorded by hand with robosuite's keyboard teleop goes through unchanged::

    python -m robosuite.scripts.collect_human_demonstrations --environment Lift --robots Panda \\
        --device keyboard --directory demos/
    python -m dp_lab convert --dataset demos/<timestamp>/demo.hdf5 --out demos/demo.hdf5
    python -m dp_lab states-to-obs --dataset demos/<timestamp>/demo.hdf5 --output-name image.hdf5
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import re
import shutil
from pathlib import Path
from typing import Iterator, Sequence

import h5py
import numpy as np

from .. import safety

__all__ = ["DatasetError", "CollectionError", "demo_keys", "read_env_args", "check_demos", "record_demos", "gather_demos",
           "convert", "states_to_obs", "DEFAULT_CAMERAS", "iter_demos"]

DEFAULT_CAMERAS = ("agentview", "robot0_eye_in_hand")
_DEMO = re.compile(r"^demo_(\d+)$")
ROBOSUITE_ENV_TYPE = 1  # robomimic's EnvType.ROBOSUITE_TYPE


class DatasetError(ValueError):
    """A dataset file that can't be used, with the file, demo and key it is about."""


class CollectionError(RuntimeError):
    """Too few scripted demos succeeded; nothing was written."""


# ------------------------------------------------------------------------------------------------
# Reading and checking
# ------------------------------------------------------------------------------------------------

MAX_DEMOS = 100_000   # a sane cap on demo counts and indices


def check_count(name: str, value, lo: int, hi: int) -> int:
    """``value`` as an int in [lo, hi], or a ValueError naming ``name`` (bools and floats refused)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} must be a whole number, got {value!r}")
    if not lo <= value <= hi:
        raise ValueError(f"{name} must be in [{lo}, {hi}], got {value}")
    return int(value)


def _open(path: str | os.PathLike, mode: str = "r") -> h5py.File:
    path = Path(path)
    if not path.exists():
        raise DatasetError(f"{path}: no such file")
    if not h5py.is_hdf5(path):
        raise DatasetError(f"{path}: not an HDF5 file; expected a robosuite demo.hdf5 or a robomimic hdf5")
    try:
        f = h5py.File(path, mode)
    except OSError as exc:
        raise DatasetError(f"{path}: can't be read as HDF5 ({str(exc).split('(')[-1].rstrip(')')}); it may be "
                           "truncated or corrupt: make it again") from None
    if "data" not in f or not isinstance(f["data"], h5py.Group):
        f.close()
        raise DatasetError(f"{path}: not a robosuite or robomimic dataset: it has no 'data' group "
                           f"(top-level keys: {sorted(h5py.File(path, 'r').keys())})")
    return f


def demo_keys(f: h5py.File) -> list[str]:
    """The ``demo_N`` groups under ``data/``, in numeric order. Raises if there are none."""
    keys = [k for k in f["data"].keys() if _DEMO.match(k)]
    if not keys:
        raise DatasetError(f"{f.filename}: empty dataset: no demo_N groups under data/")
    return sorted(keys, key=lambda k: int(_DEMO.match(k).group(1)))


def check_demos(f: h5py.File, need_obs: Sequence[str] = ()) -> list[str]:
    """Check every demo has model_file, states and actions of the same length (and ``need_obs`` keys)."""
    keys = demo_keys(f)
    for k in keys:
        g = f["data"][k]
        where = f"{f.filename}: data/{k}"
        if "model_file" not in g.attrs:
            raise DatasetError(f"{where}: no 'model_file' attribute (the MJCF XML the demo ran in). "
                               "robosuite's DataCollectionWrapper records it; re-record the demo with it.")
        for key in ("states", "actions"):
            if key not in g:
                raise DatasetError(f"{where}: no '{key}' dataset")
        n_s, n_a = g["states"].shape[0], g["actions"].shape[0]
        if n_s != n_a:
            raise DatasetError(f"{where}: {n_s} states but {n_a} actions; states[t] must be the state "
                               "before actions[t], one each")
        if n_a == 0:
            raise DatasetError(f"{where}: the demo has no steps")
        for key in need_obs:
            if "obs" not in g or key not in g["obs"]:
                have = sorted(g["obs"].keys()) if "obs" in g else []
                raise DatasetError(f"{where}: unknown obs key {key!r}; this file has {have}")
    return keys


def read_env_args(f: h5py.File) -> dict:
    """robomimic's env meta (``data.attrs['env_args']``); tells to run ``convert`` if it is missing."""
    if "env_args" not in f["data"].attrs:
        hint = " (it has robosuite's env_info: run `python -m dp_lab convert --dataset ...` first)" \
            if "env_info" in f["data"].attrs else ""
        raise DatasetError(f"{f.filename}: no data.attrs['env_args']{hint}")
    return json.loads(f["data"].attrs["env_args"])


def iter_demos(path: str | os.PathLike, keys: Sequence[str] | None = None) -> Iterator[tuple[str, dict]]:
    """Yield (demo name, {"action": (T, 7), "<obs key>": ...}) from a robomimic image hdf5, in order.

    A file whose demos have ``actions_abs`` (T, 7), the OSC goals states-to-obs writes, adds
    "action_abs" (T, 10) float32: the same goals with rotation 6D (:func:`dp_lab.sim.absolute.to_policy_action`;
    float32 keeps a shipped buffer small and is exact to a fraction of a micrometre here).
    """
    from ..sim.absolute import to_policy_action

    with _open(path) as f:
        names = check_demos(f, need_obs=keys or ())
        for name in names:
            g = f["data"][name]
            obs_keys = list(keys) if keys is not None else sorted(g["obs"].keys())
            ep = {"action": g["actions"][()]}
            if "actions_abs" in f["data"][names[0]]:   # all demos or none, as states-to-obs writes them
                if "actions_abs" not in g:
                    raise DatasetError(f"{path}: data/{name} has no actions_abs, but data/{names[0]} has; "
                                       "make the file again with states-to-obs")
                ep["action_abs"] = to_policy_action(g["actions_abs"][()]).astype(np.float32)
            for k in obs_keys:
                ep[k] = g["obs"][k][()]
            yield name, ep


# ------------------------------------------------------------------------------------------------
# 1. Recording
# ------------------------------------------------------------------------------------------------

def gather_demos(raw_dir: str | os.PathLike, out_path: "str | os.PathLike | safety.Output", env_info: dict,
                 seeds: Sequence[int] | None = None, keep: Sequence[bool] | None = None,
                 overwrite: bool = False) -> Path:
    """Gather DataCollectionWrapper's episode folders into one robosuite ``demo.hdf5``.

    Like robosuite's ``gather_demonstrations_as_hdf5``, it keeps successful episodes only and drops the
    last state (recorded after the last action). Unlike it, episodes keep recording order, and
    ``seeds`` (one per episode folder, in that order) are stored as each demo's ``attrs['seed']``.

    "Successful" is robosuite's rule unless ``keep`` (one flag per folder) says otherwise: robosuite
    keeps an episode that was a success at *any* step, so a Stack episode where cubeA sat on cubeB for
    a moment and then fell off counts. The recorder passes ``keep`` = success at the last step.
    """
    out = safety.as_output(out_path, "demo", overwrite=overwrite, reads=[raw_dir])
    with out.write() as tmp:
        _gather_into(tmp, Path(raw_dir), env_info, seeds, keep)
    return out.shown


def _gather_into(tmp: Path, raw_dir: Path, env_info: dict, seeds, keep, attrs: dict | None = None,
                 demo_attrs: dict | None = None) -> None:
    """Write the kept episodes in ``raw_dir`` into a new hdf5 at ``tmp`` (``attrs`` go on ``data``,
    ``demo_attrs`` on every demo)."""
    from .demo_files import _stamp, _write_demo, read_episode

    # the wrapper names folders ep_<seconds>_<fraction> from time.time(): sort by that time
    eps = sorted((p for p in raw_dir.iterdir() if p.is_dir() and p.name.startswith("ep_")),
                 key=lambda p: float(".".join(p.name.split("_")[1:3])))
    if seeds is not None and len(seeds) != len(eps):
        raise ValueError(f"{raw_dir}: {len(eps)} episode folders but {len(seeds)} seeds")
    if keep is not None and len(keep) != len(eps):
        raise ValueError(f"{raw_dir}: {len(eps)} episode folders but {len(keep)} keep flags")

    with h5py.File(tmp, "w") as f:
        grp = f.create_group("data")
        n = 0
        env_name = None
        for i, ep in enumerate(eps):
            try:
                demo = read_episode(ep)
            except ValueError as exc:
                raise DatasetError(str(exc)) from None
            if demo is None or not (demo["success"] if keep is None else keep[i]):
                continue
            env_name = demo["env"]
            n += 1
            demo["attrs"] = dict(demo_attrs or {})
            if seeds is not None:
                demo["attrs"]["seed"] = int(seeds[i])
            _write_demo(grp, n, demo)
        if n == 0:
            raise DatasetError(f"{raw_dir}: no successful episodes to gather")
        _stamp(grp, env_name, env_info)
        grp.attrs.update(attrs or {})


def _collection_wrapper(env, directory: str, action_noise: float):
    """robosuite's DataCollectionWrapper; with ``action_noise`` it executes a noisy action but records
    the expert's clean one as the label (DART, Laskey et al. 2017), so the demos visit the states a
    slightly-off policy reaches and show how to recover from them."""
    from robosuite.wrappers import DataCollectionWrapper

    class CleanLabelCollection(DataCollectionWrapper):
        def __init__(self, env, directory):
            # flush only at episode ends, so the last recorded action is always this step's
            super().__init__(env, directory, flush_freq=10**9)
            self.noise_rng = np.random.default_rng(0)

        def step(self, action):
            clean = np.asarray(action, dtype=np.float64)
            noisy = clean.copy()
            noisy[:-1] = np.clip(noisy[:-1] + self.noise_rng.normal(0.0, action_noise, noisy.shape[0] - 1), -1, 1)
            ret = super().step(noisy)
            self.action_infos[-1]["actions"] = clean
            return ret

    return CleanLabelCollection(env, directory) if action_noise > 0 else DataCollectionWrapper(env, directory)


def record_demos(task: str, n_demos: int, out_path: str | os.PathLike, seed_start: int = 0,
                 robot: str = "Panda", max_steps: int | None = None, max_attempts: int | None = None,
                 action_noise: float = 0.0, overwrite: bool = False, progress: bool = True,
                 style: str | None = None) -> dict:
    """Record ``n_demos`` successful scripted demos of ``task`` into a robosuite ``demo.hdf5``.

    Episode ``seed_start + i`` is attempt ``i``; a failed attempt is skipped (robosuite keeps only
    successes), so the file records each demo's seed in ``attrs['seed']``. ``action_noise`` (std, in
    action units, arm dims only) perturbs the executed actions while the file keeps the expert's
    clean actions as labels; then ``states`` no longer follow from replaying ``actions``. ``style``
    picks one of the expert's demo styles, for experts that have them (NutAssemblySquare: "ph", "mh").
    Returns {"path", "seeds", "attempts", "successes", "steps"}.
    """
    from tqdm.auto import tqdm

    from ..sim.envs import make_env
    from ..sim.experts import make_expert, run_episode
    from .demo_files import env_info
    from ..sim.tasks import get_task

    spec = get_task(task, "record_demos")
    check_count("n_demos", n_demos, 1, MAX_DEMOS)
    check_count("seed_start", seed_start, 0, 2**31 - 1)
    if max_steps is not None:
        check_count("max_steps", max_steps, 1, 100_000)
    if not (np.isfinite(action_noise) and 0 <= action_noise <= 1):
        raise ValueError(f"action_noise must be in [0, 1] (a std in action units), got {action_noise}")
    expert_kwargs = {} if style is None else {"style": style}
    if style is not None:
        styles = getattr(type(spec.make_expert(robot)), "STYLES", ())
        if style not in styles:
            raise ValueError(f"record_demos: style {style!r} is not one of the {task} expert's styles "
                             f"({', '.join(styles) or 'it has none'})")
    out = safety.as_output(out_path, "demo", overwrite=overwrite)
    safety.ready(out)
    max_steps = max_steps or spec.demo_max_steps
    max_attempts = max_attempts or 2 * n_demos + 10
    info = env_info(task, robot)
    env = make_env(task, robot=robot, controller_configs=info["controller_configs"], control_freq=20)
    tried, seeds, lengths, kept = [], [], [], []
    bar = tqdm(total=n_demos, desc=f"collect {task}", disable=not progress)
    try:
        with out.write() as tmp:   # the wrapper's episode folders go beside tmp, and go with it
            raw = tmp.parent / "raw"
            # The wrapper reloads the model from its own XML on every reset (that XML is the demo's
            # model_file), records states and actions on every step, and flushes an episode on the next reset.
            wrapped = _collection_wrapper(env, str(raw), action_noise)
            while len(seeds) < n_demos and len(tried) < max_attempts:
                seed = seed_start + len(tried)
                tried.append(seed)
                if action_noise > 0:
                    wrapped.noise_rng = np.random.default_rng([0xD1A7, seed])
                with contextlib.redirect_stdout(io.StringIO()):  # the wrapper prints a line per episode
                    ep = run_episode(wrapped, make_expert(task, robot=robot, **expert_kwargs), seed,
                                     max_steps=max_steps)
                kept.append(bool(ep["success"]))  # solved at the last step, not just at some step
                if ep["success"]:
                    seeds.append(seed)
                    lengths.append(ep["steps"])
                    bar.update(1)
            wrapped.close()  # flushes the last episode
            bar.close()
            if len(seeds) < n_demos:
                raise CollectionError(f"only {len(seeds)} of {n_demos} {task} demos succeeded in {len(tried)} "
                                      f"attempts; nothing was written to {out.shown}")
            _gather_into(tmp, raw, info, tried, kept, attrs={"dp_lab_action_noise": float(action_noise),
                                                           "dp_lab_expert_style": style or "default"},
                         demo_attrs={"source": "scripted", "device": "expert"})
    finally:
        env.close()
    path = out.shown
    return {"path": path, "seeds": seeds, "attempts": len(tried), "successes": len(seeds),
            "steps": lengths}


# ------------------------------------------------------------------------------------------------
# 2. convert
# ------------------------------------------------------------------------------------------------

def convert(dataset: str | os.PathLike, val_ratio: float = 0.1, seed: int = 0,
            out: str | os.PathLike | None = None, overwrite: bool = False) -> Path:
    """robomimic's ``convert_robosuite``: add env_args, num_samples, total and mask/{train,valid}.

    In place (``out=None``) only for a demo file dp_lab recorded: a file robosuite (or anyone else)
    wrote is never changed, so convert that one into a copy with ``out``. Either way it works on a
    copy that replaces the target only when complete. Returns the converted file's path.
    """
    if not (isinstance(val_ratio, (int, float)) and 0 <= val_ratio < 1):
        raise ValueError(f"val_ratio must be in [0, 1), got {val_ratio!r}")
    dataset = Path(dataset)
    with _open(dataset) as f:
        keys = check_demos(f)
        if "env_args" not in f["data"].attrs and "env_info" not in f["data"].attrs:
            raise DatasetError(f"{dataset}: data has neither 'env_info' (robosuite) nor 'env_args' "
                               "(robomimic) attributes; can't tell which env recorded it")
    if out is None:
        if safety.mark_of(dataset) != "demo":
            raise safety.OutputError(f"{dataset} was not recorded by dp_lab, so convert does not change it in "
                                     "place: pass --out (out=) to write a converted copy")
        target = safety.Output(dataset, "demo", overwrite=True)
    else:
        target = safety.Output(out, "demo", overwrite=overwrite, reads=[dataset])
    safety.ready(target)
    with target.write() as tmp:
        shutil.copyfile(dataset, tmp)
        with h5py.File(tmp, "a") as f:
            data = f["data"]
            if "env_info" in data.attrs:
                meta = {"type": ROBOSUITE_ENV_TYPE, "env_name": str(data.attrs["env"]),
                        "env_version": str(data.attrs.get("repository_version", "")),
                        "env_kwargs": json.loads(data.attrs["env_info"])}
                data.attrs["env_args"] = json.dumps(meta, indent=4)
            total = 0
            for k in keys:
                n = int(data[k]["actions"].shape[0])
                data[k].attrs["num_samples"] = n
                total += n
            data.attrs["total"] = total
            rng = np.random.default_rng(seed)
            n_val = max(1, int(round(val_ratio * len(keys)))) if len(keys) > 1 else 0
            val = set(rng.choice(len(keys), n_val, replace=False).tolist()) if n_val else set()
            if "mask" in f:
                del f["mask"]
            f.create_dataset("mask/train", data=np.array([k for i, k in enumerate(keys) if i not in val], dtype="S"))
            f.create_dataset("mask/valid", data=np.array([k for i, k in enumerate(keys) if i in val], dtype="S"))
    return target.shown


# ------------------------------------------------------------------------------------------------
# 3. states-to-obs
# ------------------------------------------------------------------------------------------------

_WORKER: dict = {}


def _env_from_args(env_args: dict, camera_names: Sequence[str], height: int, width: int, fast_render: bool = True):
    from ..sim.envs import make_env

    kwargs = dict(env_args.get("env_kwargs", {}))
    task = kwargs.pop("env_name", None) or env_args["env_name"]
    robot = kwargs.pop("robots", "Panda")
    if isinstance(robot, (list, tuple)):
        robot = robot[0] if len(robot) == 1 else list(robot)
    for k in ("has_renderer", "has_offscreen_renderer", "use_camera_obs", "camera_names", "camera_heights",
              "camera_widths", "camera_depths", "hard_reset", "ignore_done", "reward_shaping", "render_camera"):
        kwargs.pop(k, None)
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

    if done_mode not in (0, 1, 2):
        raise ValueError(f"done_mode must be 0, 1 or 2, got {done_mode}")
    for name, v in (("camera_height", camera_height), ("camera_width", camera_width)):
        check_count(name, v, 8, 2048)
    if workers is not None:
        check_count("workers", workers, 1, 256)
    if n_demos is not None:
        check_count("n_demos", n_demos, 1, MAX_DEMOS)
    dataset = Path(dataset)
    out = Path(output_name)
    if out.parent == Path("."):
        out = dataset.parent / out
    target = safety.Output(out, "observations", overwrite=overwrite, reads=[dataset])
    camera_names = tuple(camera_names)
    with _open(dataset) as src:
        keys = check_demos(src)[:n_demos]
        n_steps = sum(src["data"][k]["actions"].shape[0] for k in keys)
        if workers is None:  # a worker costs a start-up (~4 s: imports, env, GL context) and a frame ~15 ms a
            # camera, so a second one pays from ~150 transitions (measured: 648 in 15.2 s on 2, 29.4 s on 1)
            workers = min(os.cpu_count() or 1, len(keys), max(1, n_steps // 150))
        env_args = read_env_args(src)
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
        with target.write() as tmp, h5py.File(tmp, "w") as dst:
            data = dst.create_group("data")
            total = 0
            bar = tqdm(total=n_steps, unit="step",
                       desc="states-to-obs", disable=not progress)
            for res in _render_jobs(jobs(), env_args, camera_names, camera_height, camera_width, workers,
                                    fast_render):
                g_src = src["data"][res["name"]]
                g = data.create_group(res["name"])
                g.attrs["model_file"] = g_src.attrs["model_file"]
                for a in g_src.attrs:
                    if a not in ("model_file", "num_samples"):
                        g.attrs[a] = g_src.attrs[a]
                n = g_src["actions"].shape[0]
                g.attrs["num_samples"] = n
                total += n
                g.create_dataset("actions", data=g_src["actions"][()])
                if res["actions_abs"] is not None:
                    g.create_dataset("actions_abs", data=res["actions_abs"])
                g.create_dataset("states", data=g_src["states"][()])
                g.create_dataset("rewards", data=res["rewards"])
                g.create_dataset("dones", data=res["dones"])
                for part in ("obs",) if exclude_next_obs else ("obs", "next_obs"):
                    for k, v in res[part].items():
                        if v.ndim == 4:  # images: a chunk per frame, light gzip
                            g.create_dataset(f"{part}/{k}", data=v, chunks=(1,) + v.shape[1:],
                                             compression="gzip", compression_opts=1)
                        else:
                            g.create_dataset(f"{part}/{k}", data=v)
                bar.update(n)
            bar.close()
            data.attrs["total"] = total
            data.attrs["env_args"] = json.dumps(env_args_out, indent=4)
            if "mask" in src:
                for k in src["mask"]:
                    names = [n for n in src["mask"][k][()] if n.decode() in keys]
                    dst.create_dataset(f"mask/{k}", data=np.array(names, dtype="S"))
    return out


def _check_cameras(env_args: dict, camera_names: Sequence[str], model_xml: str, dataset: Path) -> None:
    """Fail before any rendering if a camera is not in the demo's model."""
    cams = set(re.findall(r"<camera[^>]*\bname=\"([^\"]+)\"", model_xml))
    bad = [c for c in camera_names if c not in cams]
    if bad:
        raise DatasetError(f"{dataset}: unknown camera {bad[0]!r}; the {env_args.get('env_name')} model has "
                           f"cameras {sorted(cams)}")


# ------------------------------------------------------------------------------------------------
# 4. to-zarr
# ------------------------------------------------------------------------------------------------

MAX_ABS_VALUE = 1e6   # an action or low-dim observation beyond this is a broken file, not a robot


def check_values(where: str, key: str, arr: np.ndarray) -> None:
    """Raise DatasetError if float array ``arr`` has a NaN, an inf or a value beyond MAX_ABS_VALUE."""
    if arr.dtype.kind != "f" or arr.size == 0:
        return
    bad = ~np.isfinite(arr) | (np.abs(arr) > MAX_ABS_VALUE)
    if bad.any():
        t = int(np.argwhere(bad)[0][0])
        raise DatasetError(f"{where}: {key} has {arr[np.unravel_index(np.argmax(bad), arr.shape)]} at step {t} "
                           f"(non-finite, or beyond +-{MAX_ABS_VALUE:g}); fix or drop that demo")


def source_stamp(path: Path) -> dict:
    """What identifies the hdf5 a zarr was made from: a rewritten file gets a new stamp."""
    st = path.stat()
    return {"file": path.name, "bytes": st.st_size, "mtime_ns": st.st_mtime_ns}


def hdf5_to_zarr(dataset: str | os.PathLike, out: str | os.PathLike, obs_keys: Sequence[str] | None = None,
                 zarr_format: int = 2, overwrite: bool = False):
    """Copy a robomimic-style image hdf5 into a zarr replay buffer, one episode at a time.

    Keys become ``data/action`` and ``data/<obs key>``; the episodes keep the file's numeric demo
    order. The root attrs keep ``env_args``, the source file (and its ``source_stamp``), the demo names
    and the validation episodes (``val_episodes``, indices into the buffer, from ``mask/valid``).
    Actions and low-dim observations are checked for NaN, inf and absurd values first, naming the demo.
    Returns the opened :class:`~dp_lab.data.replay_buffer.ReplayBuffer`.
    """
    from .replay_buffer import ReplayBuffer

    dataset = Path(dataset)
    target = safety.as_output(out, ("replay_buffer", "training_cache"), overwrite=overwrite,
                              reads=[dataset])
    with _open(dataset) as f:
        names = check_demos(f, need_obs=obs_keys or ())
        if "obs" not in f["data"][names[0]]:
            raise DatasetError(f"{dataset}: data/{names[0]} has no obs group; run states-to-obs on it first")
        env_args = f["data"].attrs.get("env_args", "{}")
        valid = {n.decode() for n in f["mask/valid"][()]} if "mask/valid" in f else set()
        for name in names:   # low-dim only: cheap, and images are uint8
            g = f["data"][name]
            check_values(f"{dataset}: data/{name}", "actions", g["actions"][()])
            for k in (obs_keys if obs_keys is not None else g["obs"].keys()):
                if g["obs"][k].ndim < 4:
                    check_values(f"{dataset}: data/{name}", f"obs/{k}", g["obs"][k][()])
    attrs = {"env_args": str(env_args), "source": str(dataset.resolve()), "source_stamp": source_stamp(dataset),
             "demos": names, "val_episodes": [i for i, n in enumerate(names) if n in valid]}
    safety.ready(target)
    episodes = (ep for _, ep in iter_demos(dataset, obs_keys))
    return ReplayBuffer.write(target, episodes, zarr_format=zarr_format, attrs=attrs)
