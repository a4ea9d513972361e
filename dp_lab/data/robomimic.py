"""``convert``: robomimic's ``convert_robosuite`` step, in place, giving the robomimic layout.

It adds ``data.attrs["env_args"]`` (JSON: type 1 = robosuite, env_name, env_version, env_kwargs),
``num_samples`` per demo, ``total``, and a train/valid split as ``mask/train`` and ``mask/valid``
(demo names as bytes). A demo recorded by hand with robosuite's keyboard teleop goes through
unchanged::

    python -m robosuite.scripts.collect_human_demonstrations --environment Lift --robots Panda \\
        --device keyboard --directory demos/
    python -m dp_lab convert --dataset demos/<timestamp>/demo.hdf5 --out demos/demo.hdf5
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np

from .. import safety
from .hdf5 import ROBOSUITE_ENV_TYPE, DatasetError, check_demos, json_attr, open_hdf5

__all__ = ["convert"]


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
    with open_hdf5(dataset) as f:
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
        with safety.hdf5_file(tmp, "a") as f:
            data = f["data"]
            if "env_info" in data.attrs:
                meta = {"type": ROBOSUITE_ENV_TYPE, "env_name": str(data.attrs["env"]),
                        "env_version": str(data.attrs.get("repository_version", "")),
                        "env_kwargs": json_attr(f, "data", "env_info")}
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



_WORKER: dict = {}
