"""The data path after recording: the zarr replay buffer and the windows the trainer samples from it."""

from .replay_buffer import ReplayBuffer
from .sampler import SequenceDataset, SequenceSampler, make_indices, split_episodes

__all__ = ["ReplayBuffer", "SequenceSampler", "SequenceDataset", "make_indices", "split_episodes"]
