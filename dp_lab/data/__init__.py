"""The data path: robosuite/robomimic files (robosuite_io), the zarr replay buffer, and training windows.

Names load on first use, so the file tools (``collect``, ``states-to-obs``) and their worker processes
don't import torch; only ``sampler`` hands out torch tensors.
"""

from __future__ import annotations

from ..runtime import lazy_attributes

_LAZY = {"ReplayBuffer": "replay_buffer", "open_replay_buffer": "dataset", "SequenceSampler": "sampler",
         "SequenceDataset": "sampler",
         "make_indices": "sampler", "split_episodes": "sampler"}

__all__ = sorted(_LAZY)


__getattr__ = lazy_attributes(__name__, _LAZY, globals())
