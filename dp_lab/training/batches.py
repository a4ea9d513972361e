"""Where a run's batches come from and go: the device, torchrun's ranks, each epoch's shuffled index
batches (resumable mid-epoch), the DataLoader, and the checks on every batch.
"""

from __future__ import annotations

import os

import torch

__all__ = ["rank_and_world", "pick_device", "index_batches", "make_loader", "to_device", "collate_windows",
           "check_finite", "check_ranks_agree"]


def rank_and_world():
    """(rank, world_size), initialising torch.distributed when launched by torchrun."""
    import torch.distributed as dist
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
    return (dist.get_rank(), world) if world > 1 else (0, 1)


def pick_device() -> torch.device:
    if torch.cuda.is_available():
        return torch.device("cuda", int(os.environ.get("LOCAL_RANK", "0")))
    return torch.device("cpu")


def index_batches(n: int, batch: int, seed: int, epoch: int, rank: int, world: int, skip: int = 0):
    """Epoch ``epoch``'s shuffled index batches (drop_last), this rank's share of each, from batch ``skip``."""
    g = torch.Generator().manual_seed(seed * 100_003 + epoch)
    perm = torch.randperm(n, generator=g)
    per_rank = batch // world
    for b in range(skip, n // batch):
        idx = perm[b * batch: (b + 1) * batch]
        yield idx[rank * per_rank: (rank + 1) * per_rank].tolist()


def make_loader(dataset, batches, num_workers: int):
    from torch.utils.data import DataLoader
    # its own generator: a DataLoader otherwise draws its workers' base seed from the global RNG, once
    # per epoch, so a resumed run (a new loader mid-epoch) would shift the transformer's dropout masks
    return DataLoader(dataset, batch_sampler=list(batches), num_workers=num_workers,
                      multiprocessing_context="spawn" if num_workers else None,
                      generator=torch.Generator().manual_seed(0))


def to_device(batch: dict, device) -> dict:
    return {"obs": {k: v.to(device, non_blocking=True) for k, v in batch["obs"].items()},
            "action": batch["action"].to(device, non_blocking=True)}


def collate_windows(dataset, ids, device) -> dict:
    """One batch of ``dataset``'s windows ``ids``, on ``device``."""
    return to_device(torch.utils.data.default_collate([dataset[int(i)] for i in ids]), device)


def check_finite(batch: dict, step: int) -> None:
    bad = [k for k, v in batch["obs"].items() if v.is_floating_point() and not torch.isfinite(v).all()]
    if not torch.isfinite(batch["action"]).all():
        bad.append("action")
    if bad:
        raise FloatingPointError(f"step {step}: the batch has NaN or inf in {bad}; check the dataset")


def check_ranks_agree(policy, world: int) -> None:
    import torch.distributed as dist
    check = torch.stack([p.detach().double().sum() for p in policy.parameters()]).sum().reshape(1)
    all_checks = [torch.zeros_like(check) for _ in range(world)]
    dist.all_gather(all_checks, check)
    if not all(torch.allclose(c, all_checks[0]) for c in all_checks):
        raise RuntimeError(f"DDP ranks ended with different weights: {[c.item() for c in all_checks]}")
    dist.barrier()
