"""What a run reads: the buffer, its training and held-out episodes, their (T_o, T_p) windows, and the
shapes the policy is built for. A privileged pretraining run (``privileged.targets``) reads its target
state keys as observations too, with their shapes and normalizer rows.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from ..data.dataset import images_in_memory, open_replay_buffer, split_ids
from ..data.sampler import SequenceDataset, SequenceSampler

__all__ = ["RunData", "load_run_data"]


@dataclass
class RunData:
    """What a run reads: the buffer, its train and held-out episodes, their windows, and the shapes."""
    buf: object
    train_ids: list
    val_ids: list
    act: str            # "action" (deltas) or "action_abs" (absolute goals); the policy calls it "action"
    train_ds: object
    val_ds: object
    shapes: dict


def load_run_data(cfg, dataset: Path, progress: bool, log, rank: int, world: int) -> RunData:
    hc, tc = cfg.horizon, cfg.train
    buf = open_replay_buffer(dataset, progress=progress and rank == 0)
    train_ids, val_ids = split_ids(buf, cfg)
    act = cfg.data.action_key
    obs_keys = list(cfg.keys_read)   # a pretraining run's targets too
    # every process on this machine (torchrun ranks, each with its DataLoader workers) holds its own copy
    local_procs = int(os.environ.get("LOCAL_WORLD_SIZE", world))
    images = images_in_memory(buf, cfg.obs.image_keys, cfg.data.image_cache_mib,
                              copies=local_procs * (1 + cfg.data.num_workers),
                              log=log if rank == 0 else (lambda *_: None))

    def sampler(ids):
        return SequenceSampler(buf, hc.horizon, hc.n_obs_steps, hc.n_action_steps, episode_ids=ids,
                               keys=[act, *obs_keys], obs_keys=obs_keys, in_memory=images)
    train_ds = SequenceDataset(sampler(train_ids), action_key=act)
    val_ds = SequenceDataset(sampler(val_ids), action_key=act) if val_ids else None
    if len(train_ds) < tc.batch_size:
        raise ValueError(f"dataset {buf.path}: {len(train_ds)} training windows, fewer than one batch of "
                         f"{tc.batch_size}; lower TrainConfig.batch_size or add demos")
    shapes = {"action": int(buf[act].shape[1]), **{k: int(buf[k].shape[1]) for k in cfg.lowdim_read},
              **{k: list(buf[k].shape[1:]) for k in cfg.obs.image_keys}}
    return RunData(buf, train_ids, val_ids, act, train_ds, val_ds, shapes)
