"""The data path: robosuite/robomimic files (robosuite_io), the zarr replay buffer, and training windows.

Names load on first use, so the file tools (``collect``, ``states-to-obs``) and their worker processes
don't import torch; only ``sampler`` hands out torch tensors.
"""

from __future__ import annotations

import importlib

_LAZY = {"ReplayBuffer": "replay_buffer", "SequenceSampler": "sampler", "SequenceDataset": "sampler",
         "make_indices": "sampler", "split_episodes": "sampler"}

__all__ = sorted(_LAZY)


def __getattr__(name: str):
    if name in _LAZY:
        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'dp_lab.data' has no attribute {name!r}")
