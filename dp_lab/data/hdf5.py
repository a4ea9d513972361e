"""robosuite and robomimic hdf5 files, read and checked: the one place that opens them.

Every demo file and robomimic dataset the course reads goes through :func:`open_hdf5` (a missing,
truncated or foreign file is a one-line :class:`DatasetError`), :func:`demo_keys` (``demo_N`` in
numeric order) and :func:`check_demos`. :func:`write_demo` and :func:`stamp_recording` write robosuite's
``demo.hdf5`` layout (:mod:`.collect`, :mod:`.demo_files`). The data path's steps, and the files
each one writes, are in :mod:`dp_lab.data`.
"""

from __future__ import annotations

import datetime
import json
import os
import re
from pathlib import Path
from typing import Iterator, Sequence

import h5py
import numpy as np

__all__ = ["DatasetError", "CollectionError", "MAX_DEMOS", "MAX_ABS_VALUE", "ROBOSUITE_ENV_TYPE", "open_hdf5", "demo_keys",
           "check_demos", "check_model_file", "read_env_args", "json_attr", "iter_demos", "check_values", "source_stamp", "write_demo",
           "stamp_recording"]

_DEMO = re.compile(r"^demo_(\d+)$")
ROBOSUITE_ENV_TYPE = 1  # robomimic's EnvType.ROBOSUITE_TYPE


class DatasetError(ValueError):
    """A dataset file that can't be used, with the file, demo and key it is about."""


class CollectionError(RuntimeError):
    """Too few scripted demos succeeded; nothing was written (``collect``, :mod:`.collect`)."""


MAX_DEMOS = 100_000   # a sane cap on demo counts and indices




def open_hdf5(path: str | os.PathLike, mode: str = "r") -> h5py.File:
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
    mujoco = f["data"].attrs.get("dp_lab_recorder") != "task"   # a self-recorded task (Push-T) has no MJCF model
    for k in keys:
        g = f["data"][k]
        where = f"{f.filename}: data/{k}"
        if mujoco and "model_file" not in g.attrs:
            raise DatasetError(f"{where}: no 'model_file' attribute (the MJCF XML the demo ran in). "
                               "robosuite's DataCollectionWrapper records it; re-record the demo with it.")
        for key in ("states", "actions"):
            if key not in g:
                raise DatasetError(f"{where}: no '{key}' dataset")
        if mujoco:
            check_model_file(g.attrs["model_file"], where)
        for key in ("states", "actions"):
            _check_claimed(g[key], f"{where}/{key}")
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


def check_model_file(xml, where: str) -> None:
    """A demo's ``model_file``: MJCF that parses, with no ``<include>``, no ``..`` in an asset path, and no
    absolute asset path outside robosuite's or dp_lab's own asset folders (robosuite rewrites a recorded
    ``.../robosuite/models/assets/...`` path to this machine's install; any other absolute path would open
    whatever local file it names)."""
    import xml.etree.ElementTree as ET
    from pathlib import PurePosixPath

    try:
        root = ET.fromstring(xml.decode() if isinstance(xml, bytes) else str(xml))
    except (ET.ParseError, UnicodeDecodeError) as exc:
        raise DatasetError(f"{where}: its model_file is not XML ({exc}); the demo was damaged or not "
                           "recorded by robosuite") from None
    if root.tag != "mujoco":
        raise DatasetError(f"{where}: its model_file is <{root.tag}>, not a MuJoCo model (<mujoco>)")
    for el in root.iter():
        if el.tag == "include":
            raise DatasetError(f"{where}: its model_file includes {el.get('file')!r}; recorded models are "
                               "whole, so an include is refused (it would open another local file)")
        for attr in ("file", "meshdir", "texturedir", "assetdir"):
            path = el.get(attr)
            if path is None:
                continue
            parts = PurePosixPath(path).parts
            ours = any(parts[i:i + 3] == ("dp_lab", "robots", "assets") for i in range(len(parts)))
            theirs = any(p == "robosuite" and "assets" in parts[i:] for i, p in enumerate(parts))
            if (path.startswith("/") and not (ours or theirs)) or ".." in parts:
                raise DatasetError(f"{where}: its model_file names the asset {path!r}, outside robosuite's and "
                                   "dp_lab's assets; it was not opened")


MAX_DEMO_STEPS = 1_000_000   # 14 hours at 20 Hz: a demo that claims more is a damaged or crafted file


def _check_claimed(ds: h5py.Dataset, where: str) -> None:
    """What a dataset claims, against a cap and against the bytes the file holds, before anything is read."""
    if ds.ndim != 2 or not 1 <= ds.shape[1] <= 10_000 or ds.shape[0] > MAX_DEMO_STEPS:
        raise DatasetError(f"{where}: shape {ds.shape} is not a demo's (T, D) with T <= {MAX_DEMO_STEPS:,}")
    if ds.dtype.kind != "f":
        raise DatasetError(f"{where}: stored as {ds.dtype}; robosuite and dp_lab write floats")
    claimed = ds.shape[0] * ds.shape[1] * ds.dtype.itemsize
    stored = ds.id.get_storage_size()
    if ds.compression is None and ds.chunks is None and stored < claimed:
        raise DatasetError(f"{where}: claims {ds.shape[0]:,} rows ({claimed:,} bytes) but the file holds "
                           f"{stored:,} bytes of it; it is truncated or crafted")


def read_env_args(f: h5py.File) -> dict:
    """robomimic's env meta (``data.attrs['env_args']``); tells to run ``convert`` if it is missing."""
    if "env_args" not in f["data"].attrs:
        hint = " (it has robosuite's env_info: run `python -m dp_lab convert --dataset ...` first)" \
            if "env_info" in f["data"].attrs else ""
        raise DatasetError(f"{f.filename}: no data.attrs['env_args']{hint}")
    return json_attr(f, "data", "env_args")


def json_attr(f: h5py.File, group: str, name: str):
    """``f[group].attrs[name]`` parsed as JSON; a DatasetError naming the file and the attribute if it isn't."""
    raw = f[group].attrs[name]
    try:
        return json.loads(raw.decode() if isinstance(raw, bytes) else raw)
    except (ValueError, TypeError, UnicodeDecodeError) as exc:
        raise DatasetError(f"{f.filename}: {group}.attrs[{name!r}] is not valid JSON ({exc}); "
                           "the file was damaged or written by something else") from None


def iter_demos(path: str | os.PathLike, keys: Sequence[str] | None = None) -> Iterator[tuple[str, dict]]:
    """Yield (demo name, {"action": (T, 7), "<obs key>": ...}) from a robomimic image hdf5, in order.

    A file whose demos have ``actions_abs`` (T, 7), the OSC goals states-to-obs writes, adds
    "action_abs" (T, 10) float32: the same goals with rotation 6D (:func:`dp_lab.sim.absolute.to_policy_action`;
    float32 keeps a shipped buffer small and is exact to a fraction of a micrometre here).
    """
    from ..sim.absolute import to_policy_action

    with open_hdf5(path) as f:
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


def write_demo(grp: h5py.Group, n: int, demo: dict, like: h5py.Group | None = None) -> None:
    """``demo`` as ``grp/demo_<n>``; its states and actions compressed as ``like``'s are (merge keeps the
    inputs' compression), else as robosuite writes them (not at all)."""
    g = grp.create_group(f"demo_{n}")
    g.attrs["model_file"] = demo["model_file"]
    for k, v in (demo.get("attrs") or {}).items():
        g.attrs[k] = v
    for key in ("states", "actions"):
        check_values(f"{grp.file.filename}: demo_{n}", key, np.asarray(demo[key]))   # finite, on every write
        src = like[key] if like is not None else None
        kw = {"compression": src.compression, "compression_opts": src.compression_opts, "shuffle": src.shuffle} \
            if src is not None and src.compression else {}
        g.create_dataset(key, data=np.asarray(demo[key]), **kw)


def stamp_recording(grp: h5py.Group, env_name: str, env_info: dict) -> None:
    import robosuite

    now = datetime.datetime.now()
    grp.attrs["date"] = f"{now.month}-{now.day}-{now.year}"
    grp.attrs["time"] = f"{now.hour}:{now.minute}:{now.second}"
    grp.attrs["repository_version"] = robosuite.__version__
    grp.attrs["env"] = env_name
    grp.attrs["env_info"] = json.dumps(env_info)
