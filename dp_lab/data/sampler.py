"""Cutting training windows out of a replay buffer: ``SequenceSampler`` and the torch ``SequenceDataset``.

Diffusion Policy trains on windows of ``horizon`` = T_p consecutive steps. The policy sees the first
T_o observations and predicts all T_p actions; at run time it executes T_a of them, starting at the
last observed step, then re-plans. For T_o = 2, T_p = 16, T_a = 8 (the paper's setting)::

    step in window    0   1   2   3   4   5   6   7   8   9  10  11  12  13  14  15
    observations     |o0  o1|                                                          T_o = 2 frames
    actions          |a0  a1  a2  a3  a4  a5  a6  a7  a8  a9  a10 a11 a12 a13 a14 a15|  T_p = 16 predicted
    executed              |a1  a2  a3  a4  a5  a6  a7  a8|                              T_a = 8 executed

Windows may hang off the ends of an episode; the missing steps repeat the edge frame. With
pad_before = T_o - 1 the first window's observations are (s0, ..., s0), exactly what a rollout's obs
queue holds at its first step, so the policy also learns what to do from the very first step.
pad_after = T_a - 1 lets the last windows run past the end, their tail actions copying
the final one. For T = 6, T_o = 2, T_p = 4, T_a = 2 (pad_before = pad_after = 1)::

    step in episode   -1   0   1   2   3   4   5   6
    episode                s0  s1  s2  s3  s4  s5
    window 0          s0*  s0  s1  s2
    window 1               s0  s1  s2  s3
    window 2                   s1  s2  s3  s4
    window 3                       s2  s3  s4  s5
    window 4                           s3  s4  s5  s5*      * padding: a copy of the edge frame

An episode of T steps gives T + pad_before + pad_after - horizon + 1 windows (here 5; none if <= 0).

Windows never cross episodes. A window is stored as four indices (``make_indices``)::

    buffer_start, buffer_end     rows [buffer_start, buffer_end) of data/<key> that the window uses
    sample_start, sample_end     where those rows land in the window; [0, sample_start) repeats the first
                                 row and [sample_end, horizon) repeats the last

Obs keys are read for the first T_o steps only, so an image key costs T_o frame reads per sample, not
T_p. Low-dim keys are small and are loaded into memory once (``cache_lowdim``). Images are read from
zarr at each sample, so memory stays bounded however large the buffer is, unless the caller hands
them in already loaded (``in_memory``): a zarr read costs about 1 ms per frame, which is a third of
an image-policy training step on 2 CPU cores. ``train`` does that when the images fit its budget
(``DataConfig.image_cache_mib``).
"""

from __future__ import annotations

import warnings
from typing import Sequence

import numpy as np
import torch

from .replay_buffer import ReplayBuffer, is_image

__all__ = ["make_indices", "split_episodes", "SequenceSampler", "SequenceDataset"]


def make_indices(episode_ends: np.ndarray, episode_mask: np.ndarray, horizon: int, pad_before: int = 0,
                 pad_after: int = 0) -> np.ndarray:
    """All windows of the masked episodes: (M, 4) int64 of (buffer_start, buffer_end, sample_start, sample_end).

    ``episode_ends`` (n_episodes,) exclusive ends; ``episode_mask`` (n_episodes,) bool, which episodes
    to use. A window starts from ``pad_before`` steps before its episode's start to ``pad_after`` steps
    past the point where it would end exactly at the episode's end.
    """
    episode_ends = np.asarray(episode_ends, dtype=np.int64)
    episode_mask = np.asarray(episode_mask, dtype=bool)
    if episode_mask.shape != episode_ends.shape:
        raise ValueError(f"episode_mask has shape {episode_mask.shape}, episode_ends {episode_ends.shape}; "
                         "give one mask entry per episode")
    if horizon < 1:
        raise ValueError(f"horizon must be >= 1, got {horizon}")
    for name, pad in (("pad_before", pad_before), ("pad_after", pad_after)):
        if not 0 <= pad <= horizon - 1:   # a larger pad would make windows with no real step at all
            raise ValueError(f"{name}={pad} must be in [0, horizon - 1 = {horizon - 1}]")
    starts = np.concatenate([[0], episode_ends[:-1]])
    out = []
    for start, end in zip(starts[episode_mask], episode_ends[episode_mask]):
        length = end - start
        # offset of each window's first step from the episode's first step; may be negative (padding)
        offset = np.arange(-pad_before, length - horizon + pad_after + 1, dtype=np.int64)
        buffer_start = start + np.maximum(offset, 0)
        buffer_end = start + np.minimum(offset + horizon, length)
        sample_start = buffer_start - (start + offset)
        sample_end = sample_start + (buffer_end - buffer_start)
        out.append(np.stack([buffer_start, buffer_end, sample_start, sample_end], axis=1))
    return np.concatenate(out) if out else np.zeros((0, 4), dtype=np.int64)


def split_episodes(n_episodes: int, val_ratio: float = 0.1, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Split episode ids 0..n_episodes-1 into sorted (train_ids, val_ids), deterministically from ``seed``.

    Splitting by episode (not by window) keeps the overlapping windows of one demo on one side.
    With n_episodes > 1 and val_ratio > 0 there is at least one val and one train episode.
    """
    if n_episodes < 1:
        raise ValueError(f"n_episodes must be >= 1, got {n_episodes}")
    if not 0.0 <= val_ratio < 1.0:
        raise ValueError(f"val_ratio must be in [0, 1), got {val_ratio}")
    n_val = round(n_episodes * val_ratio)
    if val_ratio > 0 and n_episodes > 1:
        n_val = min(max(n_val, 1), n_episodes - 1)
    perm = np.random.default_rng(seed).permutation(n_episodes)
    return np.sort(perm[n_val:]), np.sort(perm[:n_val])


def _window(rows: np.ndarray, sample_start: int, n: int) -> np.ndarray:
    """(n, ...) window from the real ``rows`` (R, ...) that start at position ``sample_start``; edges repeat."""
    out = np.empty((n, *rows.shape[1:]), dtype=rows.dtype)
    lo = min(sample_start, n)
    hi = lo + min(len(rows), n - lo)
    out[:lo] = rows[0]
    out[lo:hi] = rows[: hi - lo]
    out[hi:] = rows[hi - lo - 1] if hi > lo else rows[0]
    return out


class SequenceSampler:
    """Windows over a replay buffer: ``sample(i)`` -> {key: (horizon, ...) or, for obs keys, (T_o, ...)}."""

    def __init__(self, buffer: ReplayBuffer, horizon: int, n_obs_steps: int, n_action_steps: int,
                 episode_ids: Sequence[int] | None = None, keys: Sequence[str] | None = None,
                 obs_keys: Sequence[str] | None = None, pad_before: int | None = None,
                 pad_after: int | None = None, cache_lowdim: bool = True,
                 in_memory: dict[str, np.ndarray] | None = None):
        """
        buffer          the replay buffer to read
        horizon         T_p, steps per window (actions)
        n_obs_steps     T_o, leading steps of each window read for obs keys
        n_action_steps  T_a, executed actions; sets the default pad_after = T_a - 1
        episode_ids     episodes to cut windows from (default all), e.g. the train half of split_episodes
        keys            keys to return (default all of the buffer's)
        obs_keys        keys cut to T_o steps (default every key but "action"); added to ``keys``
        pad_before      default T_o - 1; pad_after default T_a - 1
        cache_lowdim    load non-image keys into memory once (small)
        in_memory       {key: (N_total, ...) array}: keys already loaded (all rows of the buffer), used
                        instead of reading zarr; e.g. images, shared by the train and val samplers
        """
        if not 1 <= n_obs_steps <= horizon:
            raise ValueError(f"n_obs_steps T_o={n_obs_steps} must be in [1, horizon T_p={horizon}]")
        if not 1 <= n_action_steps <= horizon - n_obs_steps + 1:
            raise ValueError(f"n_action_steps T_a={n_action_steps} must be in [1, T_p - T_o + 1 = "
                             f"{horizon - n_obs_steps + 1}]")
        available = list(buffer.keys)
        keys = list(available if keys is None else keys)
        obs_keys = [k for k in keys if k != "action"] if obs_keys is None else list(obs_keys)
        for kind, names in (("key", keys), ("obs key", obs_keys)):
            for k in names:
                if k not in buffer:
                    raise KeyError(f"unknown {kind} {k!r}; the buffer '{buffer.path}' has {available}")
        keys += [k for k in obs_keys if k not in keys]

        n = buffer.n_episodes
        ids = np.arange(n) if episode_ids is None else np.asarray(episode_ids, dtype=np.int64).reshape(-1)
        if len(np.unique(ids)) != len(ids) or ((ids < 0) | (ids >= n)).any():
            raise ValueError(f"episode_ids must be distinct ids in [0, {n}); got {ids.tolist()}")
        mask = np.zeros(n, dtype=bool)
        mask[ids] = True

        self.buffer = buffer
        self.horizon, self.n_obs_steps, self.n_action_steps = horizon, n_obs_steps, n_action_steps
        self.pad_before = n_obs_steps - 1 if pad_before is None else pad_before
        self.pad_after = n_action_steps - 1 if pad_after is None else pad_after
        self.keys, self.obs_keys = tuple(keys), tuple(obs_keys)
        self.episode_ids = np.sort(ids)
        self.indices = make_indices(buffer.episode_ends, mask, horizon, self.pad_before, self.pad_after)

        lengths = np.diff(buffer.episode_ends, prepend=0)[mask]
        too_short = int((lengths + self.pad_before + self.pad_after < horizon).sum())
        if len(self.indices) == 0:
            raise ValueError(f"no window of horizon {horizon} fits in the {len(ids)} chosen episodes of "
                             f"'{buffer.path}' (lengths {lengths.tolist()[:10]}...); shorten the horizon")
        if too_short:
            warnings.warn(f"{too_short} of {len(ids)} episodes are shorter than horizon - pad_before - "
                          f"pad_after = {horizon - self.pad_before - self.pad_after} steps and give no windows")

        self._cache: dict[str, np.ndarray] = {}
        for k, arr in (in_memory or {}).items():
            if k not in buffer or arr.shape != buffer[k].shape:
                raise ValueError(f"in_memory[{k!r}] has shape {arr.shape}, but the buffer '{buffer.path}' has "
                                 f"{tuple(buffer[k].shape) if k in buffer else 'no such key'}")
            self._cache[k] = arr
        if cache_lowdim:
            for k in self.keys:
                if k in self._cache:
                    continue
                arr = buffer[k]
                if not is_image(arr.dtype, arr.shape):
                    self._cache[k] = arr[:]

    def __len__(self) -> int:
        return len(self.indices)

    def sample(self, i: int) -> dict[str, np.ndarray]:
        """Window ``i``: {key: (horizon, ...)}, but (n_obs_steps, ...) for obs keys. Fresh, writable arrays."""
        if not -len(self) <= i < len(self):
            raise IndexError(f"window {i} out of range: the sampler has {len(self)} windows")
        buffer_start, buffer_end, sample_start, _ = (int(x) for x in self.indices[i])
        out = {}
        for key in self.keys:
            n = self.n_obs_steps if key in self.obs_keys else self.horizon
            # only the real rows among the first n window positions; at least one (the edge frame)
            n_real = max(1, min(buffer_end - buffer_start, n - sample_start))
            src = self._cache.get(key)
            if src is None:
                src = self.buffer[key]
            rows = np.asarray(src[buffer_start: buffer_start + n_real])
            out[key] = _window(rows, sample_start, n)
        return out


class SequenceDataset(torch.utils.data.Dataset):
    """Torch view of a sampler: item -> {"obs": {key: (T_o, ...)}, "action": (T_p, D_a) float32}.

    Floating obs become float32; images stay uint8 (T_o, H, W, C), the encoder converts them. Keys the
    sampler reads that are neither obs nor the action are not returned.
    Safe with DataLoader(num_workers > 0): each worker re-opens the zarr buffer from its path.
    """

    def __init__(self, sampler: SequenceSampler, action_key: str = "action"):
        if action_key not in sampler.keys:
            raise KeyError(f"action key {action_key!r} is not among the sampler's keys {list(sampler.keys)}")
        if action_key in sampler.obs_keys:
            raise ValueError(f"action key {action_key!r} is also an obs key; give obs_keys without it")
        self.sampler, self.action_key = sampler, action_key

    def __len__(self) -> int:
        return len(self.sampler)

    def __getitem__(self, i: int) -> dict:
        window = self.sampler.sample(i)
        obs = {}
        for key in self.sampler.obs_keys:
            x = torch.from_numpy(window[key])
            obs[key] = x.float() if x.is_floating_point() else x
        return {"obs": obs, "action": torch.from_numpy(window[self.action_key]).float()}
