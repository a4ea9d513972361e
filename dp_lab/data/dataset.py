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

__all__ = ["cache_plan", "open_replay_buffer"]


def cache_plan(path: Path):
    """(zarr path, Output to write it or None if it is up to date) for a dataset given as an hdf5.

    The cache sits beside the hdf5 as ``<name>.zarr``. It is made again when the hdf5 changed (its
    ``source_stamp`` differs), and never replaces a folder that is not a replay buffer dp_lab wrote.
    """
    cache = path.with_suffix(".zarr")
    if not path.is_file():
        raise FileNotFoundError(f"dataset {path}: no such file")
    if safety.mark_of(cache) == "replay_buffer":
        try:
            attrs = ReplayBuffer.open(cache).attrs
        except (ValueError, FileNotFoundError):
            attrs = {}
        legacy = cache / "dp_lab_source.json"   # dp_lab <= 0.1 kept the stamp in a file
        stamp = attrs.get("source_stamp") or (json.loads(legacy.read_text()) if legacy.is_file() else None)
        if stamp == source_stamp(path):
            return cache, None
    try:
        return cache, safety.Output(cache, "replay_buffer", overwrite=True, reads=[path])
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
