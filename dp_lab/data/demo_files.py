"""robosuite ``demo.hdf5`` files as a course keeps them: episodes in, demos appended, files merged.

Three writers share this module, and all of them write robosuite's own layout (see
:mod:`dp_lab.data.collect`):

* ``collect`` gathers a scripted expert's episodes (``source = "scripted"``);
* the teleop widget (:mod:`dp_lab.teleop`) appends one demo each time you press *save*
  (``source = "human"``);
* ``merge`` (:func:`merge_demos`) puts several files into one, renumbering the demos::

      python -m dp_lab merge --inputs demos/human.hdf5 runs/demo.hdf5 --out demos/all.hdf5

Every demo keeps its ``model_file``, its ``seed`` where it has one, and says where it came from::

    data/demo_N   attrs: model_file, seed, source ("human" | "scripted"), device ("keyboard", "gamepad",
                         "expert", "keyboard-like"), origin (the file and demo it was merged from, for merged files)

A demo without ``source`` is "scripted" if it has a ``seed`` (older ``collect`` files) and "human"
otherwise (robosuite's own ``collect_human_demonstrations`` records no seed). Appending and merging never change a file in place: the new file is written beside it and
renamed over it whole (:mod:`dp_lab.safety`), so a save that is interrupted leaves the file as it was.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Sequence

import h5py

from .. import safety
from .hdf5 import check_demos, demo_keys, json_attr, open_hdf5, stamp_recording, write_demo

__all__ = ["read_episode", "env_info", "check_appendable", "append_demos", "merge_demos", "demo_source", "count_demos", "SOURCES"]

SOURCES = ("human", "scripted")




def demo_source(f: h5py.File, name: str) -> str:
    """Where demo ``name`` came from: its ``source`` attribute; else "scripted" if it has a ``seed``
    (``collect`` writes one per demo; robosuite's own teleop recorder writes none); else "human"."""
    g = f["data"][name]
    if "source" in g.attrs:
        return str(g.attrs["source"])
    return "scripted" if "seed" in g.attrs or "dp_lab_action_noise" in f["data"].attrs else "human"


def count_demos(path: str | os.PathLike) -> dict[str, int]:
    """{"human": n, "scripted": m} for a demo file; zeros if it does not exist yet."""

    counts = dict.fromkeys(SOURCES, 0)
    if not Path(path).exists():
        return counts
    with open_hdf5(path) as f:
        for k in demo_keys(f):
            s = demo_source(f, k)
            counts[s] = counts.get(s, 0) + 1
    return counts


def _header(f: h5py.File) -> tuple[str, dict]:
    grp = f["data"]
    if "env" not in grp.attrs or "env_info" not in grp.attrs:
        raise ValueError(f"{f.filename}: not a robosuite demo.hdf5 (data has no 'env' and 'env_info' attributes)")
    env, info = str(grp.attrs["env"]), json_attr(f, "data", "env_info")
    if isinstance(info, dict) and info.get("env_name", env) != env:
        raise ValueError(f"{f.filename}: data.attrs['env'] is {env!r} but its env_info says {info['env_name']!r}; "
                         "the file was changed after it was recorded")
    return env, info


def _same_setup(a: tuple[str, dict], b: tuple[str, dict], where: str) -> None:
    """Demos go into one file only if they ran the same env, robot, controller and control rate."""
    (env_a, info_a), (env_b, info_b) = a, b
    for key, x, y in [("env", env_a, env_b)] + [(k, info_a.get(k), info_b.get(k))
                                                 for k in ("robots", "controller_configs", "control_freq")]:
        if x != y:
            field, x, y = _first_difference(key, x, y)
            show = (lambda v: json.dumps(v)[:80])
            raise ValueError(f"{where}: {field} {show(y)} there, {show(x)} in the file; the demos of one "
                             "file share env, robot, controller and control rate")


def _first_difference(path: str, a, b):
    """(the dotted path of the first field where ``a`` and ``b`` differ, its two values)."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b), key=str):
            if a.get(k) != b.get(k):
                return _first_difference(f"{path}.{k}", a.get(k), b.get(k))
    return path, a, b




def env_info(task: str, robot: str, control_freq: int = 20) -> dict:
    """robosuite's ``env_info`` for a recording: what ``convert`` rebuilds the env from."""
    from ..sim.setup import default_controller_config

    return {"env_name": task, "robots": robot, "controller_configs": default_controller_config(robot),
            "control_freq": control_freq}


def check_appendable(path: str | os.PathLike, env_name: str, info: dict) -> "safety.Output":
    """The output to append demos of ``env_name`` / ``info`` to; raises (one line) unless ``path`` is
    absent or a dp_lab demo file recorded with the same env, robot, controller and rate."""

    path = Path(path)
    out = safety.Output(path, "demo", overwrite=path.exists())   # ours, a .hdf5, writable, not a link
    if path.exists():
        with open_hdf5(path) as f:
            _same_setup(_header(f), (env_name, info), f"{path} can't take these demos")
    return out


def append_demos(out_path: str | os.PathLike, demos: Sequence[dict], env_name: str, env_info: dict) -> Path:
    """Append ``demos`` (each {"states", "actions", "model_file", "attrs"}) to a demo.hdf5, or start one.

    An existing file must be one dp_lab made (a ``demo`` output) with the same env, robot, controller
    and rate; the new demos are numbered after its last one. The file is copied, extended and renamed
    over the old one whole. Returns the path.
    """
    from .hdf5 import demo_keys

    path = Path(out_path)
    out = safety.Output(path, "demo", overwrite=path.exists())
    with out.write() as tmp:
        if path.exists():
            shutil.copyfile(path, tmp)
        with safety.hdf5_file(tmp, "a" if path.exists() else "w") as f:
            if "data" in f:
                _same_setup(_header(f), (env_name, env_info), "the new demos")
                grp = f["data"]
                n = int(demo_keys(f)[-1].split("_")[1])
            else:
                grp, n = f.create_group("data"), 0
                stamp_recording(grp, env_name, env_info)
            for demo in demos:
                n += 1
                write_demo(grp, n, demo)
    return out.shown


def merge_demos(inputs: Sequence[str | os.PathLike], out_path: str | os.PathLike, overwrite: bool = False) -> dict:
    """Merge demo files into one new robosuite demo.hdf5, renumbered ``demo_1 ... demo_N`` in input order.

    Each demo keeps its attributes and gains ``source`` (see :func:`demo_source`) and ``origin``
    ("<file>:<demo>"). The inputs must share env, robot, controller and rate, and are only read.
    Returns {"path", "demos", "human", "scripted"}.
    """

    if len(inputs) < 1:
        raise ValueError("merge: give at least one input file")
    seen: dict[tuple[int, int], str] = {}
    for p in inputs:                           # the same file twice would double its demos without a word
        st = Path(p).stat() if Path(p).exists() else None
        if st is not None and (st.st_dev, st.st_ino) in seen:
            raise ValueError(f"merge: {p} is the same file as {seen[(st.st_dev, st.st_ino)]}; give each input once")
        if st is not None:
            seen[(st.st_dev, st.st_ino)] = str(p)
    out = safety.as_output(out_path, "demo", overwrite=overwrite, reads=inputs)
    headers = []
    for p in inputs:                           # every input checked before anything is written
        with open_hdf5(p) as f:
            check_demos(f)
            headers.append(_header(f))
            if headers[0] != headers[-1]:
                _same_setup(headers[0], headers[-1], str(p))
    safety.ready(out)
    counts = dict.fromkeys(SOURCES, 0)
    n = 0
    with out.write() as tmp, safety.hdf5_file(tmp, "w") as dst:
        grp = dst.create_group("data")
        stamp_recording(grp, *headers[0])
        grp.attrs["dp_lab_merged_from"] = json.dumps([str(p) for p in inputs])
        for p in inputs:
            with open_hdf5(p) as f:
                for k in check_demos(f):
                    g = f["data"][k]
                    attrs = {a: g.attrs[a] for a in g.attrs if a != "model_file"}
                    attrs["source"] = demo_source(f, k)
                    attrs.setdefault("origin", f"{p}:{k}")
                    counts[attrs["source"]] = counts.get(attrs["source"], 0) + 1
                    n += 1
                    dst.room()
                    write_demo(grp, n, {"states": g["states"][()], "actions": g["actions"][()],
                                         "model_file": g.attrs["model_file"], "attrs": attrs}, like=g)
    return {"path": out.shown, "demos": n, **counts}
