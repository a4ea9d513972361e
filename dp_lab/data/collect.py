"""``collect``: scripted experts recorded through robosuite's ``DataCollectionWrapper``.

The data path's first step (:func:`record_demos`, ``python -m dp_lab collect``) writes the
``demo.hdf5`` layout robosuite's ``collect_human_demonstrations`` writes::

    data                attrs: date, time, repository_version, env, env_info (JSON)
    data/demo_1         attrs: model_file (the MJCF XML the episode ran in), seed, source, device
        states          (T, D_state) flattened MuJoCo states, states[t] is the state before actions[t]
        actions         (T, D_a)

Only successful episodes are kept, in recording order; the output goes through :mod:`dp_lab.safety`
(nothing partial is ever left). A run whose scripted demos fail raises :class:`CollectionError`.
"""

from __future__ import annotations

import contextlib
import io
import os
from pathlib import Path
from typing import Sequence

import numpy as np

from .. import safety
from ..config.checks import check_count
from .demo_files import env_info
from .hdf5 import MAX_DEMOS, CollectionError, DatasetError, stamp_recording, write_demo

__all__ = ["CollectionError", "read_episode", "gather_demos", "record_demos"]


def read_episode(ep_dir: str | os.PathLike) -> dict | None:
    """One of DataCollectionWrapper's episode folders, as a demo; None if it recorded no step.

    Returns {"states": (T, D_state), "actions": (T, D_a), "success": bool (a success at any step, as
    robosuite counts it), "env": the env name, "model_file": the MJCF XML}. The last state, recorded
    after the last action, is dropped, so ``states[t]`` is the state before ``actions[t]``.
    """
    ep = Path(ep_dir)
    states, actions, success, env_name = [], [], False, None
    # the wrapper flushes every flush_freq steps into state_<seconds>_<fraction>.npz (time.time()): in that order
    for part in sorted(ep.glob("state_*.npz"), key=lambda p: float(".".join(p.stem.split("_")[1:3]))):
        d = np.load(part, allow_pickle=True)
        env_name = str(d["env"])
        states.extend(d["states"])
        actions.extend(a["actions"] for a in d["action_infos"])
        success = success or bool(d["successful"])
    if not states:
        return None
    del states[-1]
    if len(states) != len(actions):
        raise ValueError(f"{ep}: {len(states)} states but {len(actions)} actions")
    return {"states": np.asarray(states), "actions": np.asarray(actions), "success": success,
            "env": env_name, "model_file": (ep / "model.xml").read_text()}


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
    # the wrapper names folders ep_<seconds>_<fraction> from time.time(): sort by that time
    eps = sorted((p for p in raw_dir.iterdir() if p.is_dir() and p.name.startswith("ep_")),
                 key=lambda p: float(".".join(p.name.split("_")[1:3])))
    if seeds is not None and len(seeds) != len(eps):
        raise ValueError(f"{raw_dir}: {len(eps)} episode folders but {len(seeds)} seeds")
    if keep is not None and len(keep) != len(eps):
        raise ValueError(f"{raw_dir}: {len(eps)} episode folders but {len(keep)} keep flags")

    with safety.hdf5_file(tmp, "w") as f:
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
            f.room()
            demo["attrs"] = dict(demo_attrs or {})
            if seeds is not None:
                demo["attrs"]["seed"] = int(seeds[i])
            write_demo(grp, n, demo)
        if n == 0:
            raise DatasetError(f"{raw_dir}: no successful episodes to gather")
        stamp_recording(grp, env_name, env_info)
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


def _expert(task: str, robot: str, kwargs: dict, keyboard: bool):
    """The task's scripted expert for ``robot``; through a keyboard if ``keyboard``."""
    from ..sim.tasks import make_expert
    expert = make_expert(task, robot=robot, **kwargs)
    if keyboard:
        from ..sim.tasks.keyboard import KEYBOARD_STEPS, KeyboardLikeExpert
        expert = KeyboardLikeExpert(expert, **KEYBOARD_STEPS)
    return expert


def _check_record(spec, n_demos, seed_start, max_steps, action_noise, style, keyboard, camera_names, robot) -> None:
    """``record_demos``'s arguments, each refused in one line before any work."""
    check_count("n_demos", n_demos, 1, MAX_DEMOS)
    check_count("seed_start", seed_start, 0, 2**31 - 1)
    if max_steps is not None:
        check_count("max_steps", max_steps, 1, 100_000)
    if not (np.isfinite(action_noise) and 0 <= action_noise <= 1):
        raise ValueError(f"action_noise must be in [0, 1] (a std in action units), got {action_noise}")
    if style is not None:
        styles = getattr(type(spec.make_expert(robot)), "STYLES", ())
        if style not in styles:
            raise ValueError(f"record_demos: style {style!r} is not one of the {spec.name} expert's styles "
                             f"({', '.join(styles) or 'it has none'})")
    if camera_names and spec.make_env is None:
        raise ValueError(f"record_demos: {spec.name}'s cameras are rendered from the recorded states by states-to-obs")
    if spec.make_env is not None and (action_noise or keyboard):
        raise ValueError(f"record_demos: {spec.name} records its expert as it is: no action_noise or keyboard")


def record_demos(task: str, n_demos: int, out_path: str | os.PathLike, seed_start: int = 0,
                 robot: str = "Panda", max_steps: int | None = None, max_attempts: int | None = None,
                 action_noise: float = 0.0, overwrite: bool = False, progress: bool = True,
                 style: str | None = None, keyboard: bool = False, camera_names=(), camera_size: int = 96) -> dict:
    """Record ``n_demos`` successful scripted demos of ``task`` into a robosuite ``demo.hdf5``.

    Episode ``seed_start + i`` is attempt ``i``; a failed attempt is skipped (robosuite keeps only
    successes), so the file records each demo's seed in ``attrs['seed']``. ``action_noise`` (std, in
    action units, arm dims only) perturbs the executed actions while the file keeps the expert's
    clean actions as labels; then ``states`` no longer follow from replaying ``actions``. ``style``
    picks one of the expert's demo styles, for experts that have them (NutAssemblySquare: "ph", "mh";
    PushT: "replan", "steady").
    ``keyboard`` records the way robosuite's keyboard teleop does (the summer report's demos): the
    expert's commands squeezed through a keyboard, one key at a time, fixed steps
    (:class:`dp_lab.sim.tasks.keyboard.KeyboardLikeExpert` at its ``KEYBOARD_STEPS``); its demos are about
    four times as long, so give ``max_steps`` room (Lift: 400). A task that records itself (Push-T,
    :mod:`.self_recorded`) writes its observations as it goes, ``camera_names`` at ``camera_size`` px too;
    a robosuite task's cameras are rendered afterwards, by states-to-obs.
    Returns {"path", "seeds", "attempts", "successes", "steps"}.
    """
    from tqdm.auto import tqdm

    from ..sim.envs import make_env
    from ..sim.tasks.pick import run_episode
    from ..sim.tasks import get_task

    spec = get_task(task, "record_demos")
    _check_record(spec, n_demos, seed_start, max_steps, action_noise, style, keyboard, camera_names, robot)
    expert_kwargs = {} if style is None else {"style": style}
    if spec.make_env is not None:   # not a robosuite env (Push-T): it records itself, observations included
        from .self_recorded import record_self
        out = safety.as_output(out_path, "demo", overwrite=overwrite)
        safety.ready(out)
        return record_self(spec, n_demos, out, seed_start=seed_start, max_steps=max_steps, max_attempts=max_attempts,
                           camera_names=camera_names, camera_size=camera_size, progress=progress, style=style)
    from ..sim.setup import check_robot
    check_robot(robot, "record_demos")              # an unknown --robot is refused before --dry-run's plan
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
            with contextlib.redirect_stdout(io.StringIO()):   # its "making new directory" names our temporary
                wrapped = _collection_wrapper(env, str(raw), action_noise)
            while len(seeds) < n_demos and len(tried) < max_attempts:
                seed = seed_start + len(tried)
                tried.append(seed)
                if action_noise > 0:
                    wrapped.noise_rng = np.random.default_rng([0xD1A7, seed])
                with contextlib.redirect_stdout(io.StringIO()):  # the wrapper prints a line per episode
                    ep = run_episode(wrapped, _expert(task, robot, expert_kwargs, keyboard), seed,
                                     max_steps=max_steps)
                kept.append(bool(ep["success"]))  # solved at the last step, not just at some step
                if ep["success"]:
                    seeds.append(seed)
                    lengths.append(ep["steps"])
                    bar.update(1)
            wrapped.close()  # flushes the last episode
            if len(seeds) < n_demos:
                raise CollectionError(f"only {len(seeds)} of {n_demos} {task} demos succeeded in {len(tried)} "
                                      f"attempts; nothing was written to {out.shown}")
            _gather_into(tmp, raw, info, tried, kept, attrs={"dp_lab_action_noise": float(action_noise),
                                                           "dp_lab_expert_style": style or "default",
                                                           "dp_lab_keyboard": bool(keyboard)},
                         demo_attrs={"source": "scripted", "device": "keyboard-like" if keyboard else "expert"})
    finally:
        bar.close()   # however it ends: an error message then starts on its own line
        env.close()
    path = out.shown
    return {"path": path, "seeds": seeds, "attempts": len(tried), "successes": len(seeds),
            "steps": lengths}
