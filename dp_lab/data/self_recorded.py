"""``collect`` for a task that is not a robosuite env (Push-T): the env records itself.

robosuite's demos need three steps to become training data (collect, states-to-obs, to-zarr), since
their images are rendered later from MuJoCo states. A task with its own factory
(:attr:`dp_lab.sim.tasks.Task.make_env`) hands its observations on every step, so one pass writes
the robomimic-style file that ``to-zarr`` and ``train`` read::

    data                attrs: env_args (JSON: env_name, env_kwargs), dp_lab_recorder = "task", total,
                        dp_lab_expert_style (the expert's style, "default" when none was asked for)
    data/demo_1         attrs: seed, source, device, num_samples
        states          (T, D_state) the env's get_state() before each action (Push-T: agent x, y, T x, y, angle)
        actions         (T, D_a)
        obs/<key>       (T, ...) every observation the env gives (the camera too, when asked for)

It keeps successful episodes only, in seed order, and writes through :mod:`dp_lab.safety` like
every output (nothing partial is ever left). :func:`append_self_recorded` adds demos recorded by hand
(the mouse teleop of :mod:`dp_lab.teleop.pointer`) the same way robosuite's are appended.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Sequence

import numpy as np

from .. import safety
from .hdf5 import check_values

__all__ = ["record_self", "check_self_appendable", "append_self_recorded", "SELF_RECORDED"]

SELF_RECORDED = "task"   # data.attrs["dp_lab_recorder"] of such a file: its demos carry no MuJoCo model_file


def record_self(spec, n_demos: int, out: "safety.Output", seed_start: int = 0, max_steps: int | None = None,
                max_attempts: int | None = None, camera_names: Sequence[str] = (), camera_size: int = 96,
                progress: bool = True, style: str | None = None) -> dict:
    """Record ``n_demos`` successful demos of the scripted expert of task ``spec`` into ``out``.

    Attempt ``i`` is episode ``seed_start + i``; ``camera_names`` are rendered into ``obs`` too;
    ``style`` is the expert's (its default when None).
    Returns {"path", "seeds", "attempts", "successes", "steps", "sides"} (``sides``: the expert's first
    way round the block per demo, where it keeps one, as Push-T's does).
    """
    from tqdm.auto import tqdm

    from ..sim.envs import make_env, reset_seeded
    from ..sim.tasks.pick import expert_rng
    from .hdf5 import CollectionError

    max_steps = max_steps or spec.demo_max_steps
    max_attempts = max_attempts or 2 * n_demos + 10
    env = make_env(spec.name, camera_names=tuple(camera_names), camera_size=camera_size)
    expert = spec.make_expert(**({} if style is None else {"style": style}))
    demos, tried = [], 0
    bar = tqdm(total=n_demos, desc=f"collect {spec.name}", disable=not progress)
    try:
        while len(demos) < n_demos and tried < max_attempts:
            seed = seed_start + tried
            tried += 1
            obs = reset_seeded(env, seed)
            expert.reset(obs, expert_rng(seed))
            states, actions, frames = [], [], []
            for _ in range(max_steps):
                a = np.asarray(expert.act(obs), dtype=np.float64)
                if expert.done:
                    break
                states.append(env.get_state())
                actions.append(a)
                frames.append(obs)
                obs, _, _, _ = env.step(a)
                if env._check_success():
                    break
            if env._check_success() and actions:
                demos.append(dict(seed=seed, states=np.asarray(states), actions=np.asarray(actions),
                                  obs={k: np.stack([f[k] for f in frames]) for k in frames[0]},
                                  side=getattr(expert, "first_side", None)))
                bar.update(1)
    finally:
        bar.close()
        env.close()
    if len(demos) < n_demos:
        raise CollectionError(f"only {len(demos)} of {n_demos} {spec.name} demos succeeded in {tried} attempts; "
                              f"nothing was written to {out.shown}")
    with out.write() as tmp:
        _write(tmp, spec, demos, style)
    return {"path": out.shown, "seeds": [d["seed"] for d in demos], "attempts": tried, "successes": len(demos),
            "steps": [len(d["actions"]) for d in demos], "sides": [d["side"] for d in demos]}


def check_self_appendable(out_path: str | os.PathLike, spec) -> "safety.Output":
    """The output to append ``spec``'s self-recorded demos to; raises (one line) unless ``out_path`` is
    absent or a dp_lab demo file of the same task recorded this way."""
    from .hdf5 import DatasetError, open_hdf5

    path = Path(out_path)
    out = safety.Output(path, "demo", overwrite=path.exists())   # ours, a .hdf5, writable, not a link
    if path.exists():
        with open_hdf5(path) as f:
            grp = f["data"] if "data" in f else None
            task = json.loads(grp.attrs.get("env_args", "{}")).get("env_name") if grp is not None else None
            if grp is None or grp.attrs.get("dp_lab_recorder") != SELF_RECORDED or task != spec.name:
                raise DatasetError(f"{path} holds {task or 'robosuite'} demos, not {spec.name}'s; save to another file")
    return out


def append_self_recorded(out_path: str | os.PathLike, demos: Sequence[dict], spec) -> Path:
    """Append ``demos`` (each {"states", "actions", "obs": {key: (T, ...)}, "attrs"}) to a self-recorded
    file of task ``spec``, or start one (the mouse teleop's save). An existing file must be one dp_lab
    made, of the same task; it is copied, extended and renamed over the old one whole."""
    from .hdf5 import demo_keys

    path = Path(out_path)
    out = check_self_appendable(path, spec)
    with out.write() as tmp:
        if path.exists():
            shutil.copyfile(path, tmp)
        with safety.hdf5_file(tmp, "a" if path.exists() else "w") as f:
            if "data" in f:
                grp = f["data"]
                n = int(demo_keys(f)[-1].split("_")[1])
            else:
                grp, n = _start(f, spec), 0
            for d in demos:
                n += 1
                f.room()
                _write_demo(grp, n, d)
            grp.attrs["total"] = int(sum(grp[k].attrs["num_samples"] for k in demo_keys(f)))
    return out.shown


def _write(tmp: os.PathLike, spec, demos: list[dict], style: str | None = None) -> None:
    with safety.hdf5_file(tmp, "w") as f:
        grp = _start(f, spec)
        grp.attrs["dp_lab_expert_style"] = style or "default"
        grp.attrs["total"] = int(sum(len(d["actions"]) for d in demos))
        for n, d in enumerate(demos, start=1):
            f.room()
            _write_demo(grp, n, {**d, "attrs": {"seed": int(d["seed"]), "source": "scripted", "device": "expert"}})


def _start(f, spec):
    grp = f.create_group("data")
    grp.attrs["env_args"] = json.dumps({"env_name": spec.name, "type": SELF_RECORDED, "env_kwargs": {},
                                        "control_freq": spec.control_freq})
    grp.attrs["dp_lab_recorder"] = SELF_RECORDED
    return grp


def _write_demo(grp, n: int, d: dict) -> None:
    g = grp.create_group(f"demo_{n}")
    g.attrs.update({**d.get("attrs", {}), "num_samples": len(d["actions"])})
    for key in ("states", "actions"):
        check_values(f"{grp.file.filename}: demo_{n}", key, np.asarray(d[key]))
        g.create_dataset(key, data=np.asarray(d[key]))
    for k, v in d["obs"].items():
        v = np.asarray(v)
        image = v.dtype == np.uint8 and v.ndim == 4
        g.create_dataset(f"obs/{k}", data=v, **({"compression": "gzip", "compression_opts": 4} if image else {}))
