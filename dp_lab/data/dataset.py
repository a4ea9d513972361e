"""The dataset a run trains on: a zarr replay buffer, or a robomimic-style image hdf5 cached as one.

An hdf5 given to ``train`` is copied once into ``<name>.zarr`` beside it (the copy records the hdf5's
size and modification time, so a rewritten hdf5 is copied again). The cache goes through
:mod:`dp_lab.safety` like every output: it never replaces a folder that is not a replay buffer dp_lab
wrote, and never the hdf5 itself.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from .. import safety
from .replay_buffer import ReplayBuffer
from .robosuite_io import source_stamp

__all__ = ["cache_plan", "open_replay_buffer", "check_dataset"]


def cache_plan(path: Path):
    """(zarr path, Output to write it or None if it is up to date) for a dataset given as an hdf5.

    The cache sits beside the hdf5 as ``<name>.zarr``. A replay buffer there made from this very file
    (by ``to-zarr`` too) is used as it is. A training cache of an older version of the file is made
    again; nothing else is ever replaced, not even a ``to-zarr`` buffer the user made on purpose.
    """
    cache = path.with_suffix(".zarr")
    if not path.is_file():
        raise FileNotFoundError(f"dataset {path}: no such file")
    kind = safety.mark_of(cache)
    if kind in ("replay_buffer", "training_cache"):
        try:
            attrs = ReplayBuffer.open(cache).attrs
        except (ValueError, FileNotFoundError):
            attrs = {}
        legacy = cache / "dp_lab_source.json"   # dp_lab <= 0.1 kept the stamp in a file
        stamp = attrs.get("source_stamp") or (json.loads(legacy.read_text()) if legacy.is_file() else None)
        if stamp == source_stamp(path):
            return cache, None
    if kind == "replay_buffer":
        raise safety.OutputError(f"{cache}, made with to-zarr, is older than {path}; train on it as it is with "
                                 f"--dataset {cache}, or make it again with to-zarr --overwrite")
    try:
        return cache, safety.Output(cache, "training_cache", overwrite=True, reads=[path])
    except safety.OutputError as exc:
        raise safety.OutputError(f"can't cache {path} as {cache}: {exc}; or train on a .zarr made with "
                                 "`python -m dp_lab to-zarr`") from None


def open_replay_buffer(dataset: str | os.PathLike, progress: bool = True):
    """A zarr replay buffer from a path to one, or to a robomimic-style image hdf5 (cached as .zarr beside it)."""
    from .robosuite_io import hdf5_to_zarr

    path = Path(dataset)
    if path.suffix in (".hdf5", ".h5"):
        cache, out = cache_plan(path)
        if out is not None:
            if progress:
                print(f"caching {path} as {cache} ({'the hdf5 changed' if out.seen else 'first use'})")
            hdf5_to_zarr(path, out)
        path = cache
    return ReplayBuffer.open(path)


def check_dataset(path: str | os.PathLike, keys, task: str | None = None, robot: str | None = None) -> None:
    """Before any work: the dataset has the obs ``keys`` a config wants, and was recorded in its task
    and robot (when the file says). Raises a ValueError in one line; reads no frames."""
    from .robosuite_io import _open, check_demos

    path = Path(path)
    if path.suffix in (".hdf5", ".h5"):
        with _open(path) as f:
            names = check_demos(f, need_obs=[k for k in keys if k not in ("action", "action_abs")])
            if "action_abs" in keys and "actions_abs" not in f["data"][names[0]]:
                raise ValueError(f"dataset {path} has no absolute actions (data/{names[0]}/actions_abs); "
                                 f"make it again with states-to-obs, which writes them, or set data.action_space=delta")
            env_args = f["data"].attrs.get("env_args")
    else:
        buf = ReplayBuffer.open(path)
        missing = [k for k in keys if k not in buf]
        if "action_abs" in missing:
            raise ValueError(f"dataset {path} has no absolute actions ('action_abs'); make it with to-zarr from "
                             f"an hdf5 that states-to-obs wrote, or set data.action_space=delta. It has {list(buf.keys)}")
        if missing:
            raise ValueError(f"dataset {path} has no {missing}; the config wants obs keys {list(keys)[1:]}. "
                             f"It has {list(buf.keys)}")
        env_args = buf.attrs.get("env_args")
    meta = json.loads(env_args) if isinstance(env_args, str) and env_args.strip() else {}
    kwargs = meta.get("env_kwargs", {}) if isinstance(meta, dict) else {}
    recorded = {"data.task": meta.get("env_name") if isinstance(meta, dict) else None,
                "data.robot": kwargs.get("robots") if isinstance(kwargs, dict) else None}
    for name, want in (("data.task", task), ("data.robot", robot)):
        got = recorded[name]
        got = got[0] if isinstance(got, list) and len(got) == 1 else got
        if want is not None and got and got != want:
            raise ValueError(f"{name}={want!r}, but dataset {path} was recorded with {got!r}; set "
                             f"{name}={got} (train --set {name}={got})")
