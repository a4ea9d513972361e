"""Training pieces shared by every model in the course: the optimiser and its learning-rate schedule.

AdamW as in diffusion_policy (betas 0.95/0.999, weight decay 1e-6), with a linear warm-up and a
cosine decay to zero over the run.
"""

from __future__ import annotations

import math

import torch

from .config import TrainConfig
from .precision import autocast, choose_precision, grad_scaler

__all__ = ["make_optimizer", "make_lr_schedule", "seed_everything"]


def make_optimizer(params, cfg: TrainConfig) -> torch.optim.AdamW:
    """AdamW over ``params``: tensors, or parameter groups ({"params": [...], "weight_decay": ...}, as
    ``DiffusionPolicy.optim_groups`` gives) whose own weight decay overrides ``cfg.weight_decay``."""
    params = list(params)
    tensors = [p for g in params for p in (g["params"] if isinstance(g, dict) else [g])]
    # fused=True runs the whole AdamW update as one kernel per dtype (same maths, fewer passes).
    fused = all(p.device.type in ("cpu", "cuda") for p in tensors)
    return torch.optim.AdamW(params, lr=cfg.lr, betas=cfg.betas, weight_decay=cfg.weight_decay, fused=fused)


def make_lr_schedule(optimizer: torch.optim.Optimizer, warmup_steps: int,
                     total_steps: int) -> torch.optim.lr_scheduler.LambdaLR:
    """lr(step) = peak * step / warmup during warm-up, then peak * 0.5 (1 + cos(pi * progress))."""
    def factor(step: int) -> float:
        if step < warmup_steps:
            return (step + 1) / max(1, warmup_steps)
        progress = (step - warmup_steps) / max(1, total_steps - warmup_steps)
        return 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress)))
    return torch.optim.lr_scheduler.LambdaLR(optimizer, factor)


def seed_everything(seed: int) -> torch.Generator:
    """Seed python, numpy and torch; return a torch Generator seeded the same for data order."""
    import random

    import numpy as np
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)
    return torch.Generator().manual_seed(seed)


# ================================================================================================
# The training loop
# ================================================================================================
#
#   for step in 1..num_steps:
#       grad_accum x: batch -> policy.compute_loss -> (loss / grad_accum).backward()
#       optimizer.step(); lr_schedule.step(); ema.update(policy)
#       every val_every:     val_loss over the held-out episodes
#       every sample_every:  train_action_mse_error = MSE(EMA policy's sampled chunk, demo chunk)
#                            on one fixed training batch (as in the reference loop)
#       every checkpoint_every (and at the end): checkpoint.pt, written atomically
#       at the snapshot steps (train.snapshot_every, dp_lab.snapshots): the EMA weights, for the curve
#
# Under torchrun each process takes its share of every batch and DDP averages the gradients.

import json as _json
import os as _os
import time as _time
from pathlib import Path as _Path

from .data.dataset import open_replay_buffer  # noqa: E402 - the dataset a run trains on, cached if an hdf5
from .runs import RUN_ENTRIES, RUN_FILES, prepare_run, truncate_metrics  # noqa: E402 - what train may do with --out
from .snapshots import drop_snapshots_after, is_snapshot_step, save_snapshot  # noqa: E402 - the curve's points

__all__ += ["open_replay_buffer", "images_in_memory", "train", "prepare_run"]


def split_ids(buf, cfg) -> tuple[list[int], list[int]]:
    """(train, val) episode ids of ``buf``.

    ``cfg.data.val_ratio = 0`` holds out nothing. Otherwise the buffer's own ``val_episodes`` (from
    the hdf5's mask) are held out if it has them, else a seeded split. With ``cfg.data.max_episodes
    = N`` only the first N episodes take part (demo s is seed s, so these are the same demos whatever
    N is, and a larger N adds demos to a smaller one's).
    """
    from .data.sampler import split_episodes

    n = buf.n_episodes if not cfg.data.max_episodes else min(cfg.data.max_episodes, buf.n_episodes)
    if cfg.data.val_ratio == 0:
        return list(range(n)), []
    val_ids = [int(i) for i in buf.attrs.get("val_episodes", []) if int(i) < n]
    if not val_ids:
        val_ids = list(split_episodes(n, cfg.data.val_ratio, seed=cfg.train.seed)[1])
    held_out = set(val_ids)
    train_ids = [i for i in range(n) if i not in held_out]
    if not train_ids:
        raise ValueError(f"dataset {buf.path}: no training episodes left after holding out {val_ids}")
    return train_ids, val_ids


def episode_rows(buf, keys, ids) -> dict:
    """{key: (N, D) float tensor} of every step of episodes ``ids``: what the normalizers are fitted on.

    Raises a DatasetError naming the episode (and its demo) if a value is NaN, inf or absurd.
    """
    from .data.robosuite_io import check_values

    ends = buf.episode_ends
    starts = [0] + ends[:-1].tolist()
    demos = buf.attrs.get("demos") or []
    out = {}
    for k in keys:
        rows = []
        for i in ids:
            x = buf[k][starts[i]:ends[i]]
            check_values(f"{buf.path}: episode {i}" + (f" ({demos[i]})" if i < len(demos) else ""), k, x)
            rows.append(torch.as_tensor(x))
        out[k] = torch.cat(rows).float()
    return out


def images_in_memory(buf, keys, budget_mib: float, copies: int = 1, log=print) -> dict:
    """{key: (N_total, H, W, C) uint8} for the image ``keys`` of ``buf``, loaded whole, if they fit.

    They fit when their raw size times ``copies`` (one per process that will hold them) is at most
    ``budget_mib``; otherwise returns {} and the sampler reads frames from the zarr as it goes.
    """
    if not keys:
        return {}
    mib = sum(buf[k].nbytes for k in keys) / 2**20
    if mib * copies > budget_mib:
        log(f"images: {mib:.0f} MiB x {copies} copies is over DataConfig.image_cache_mib={budget_mib}; "
            "reading frames from the zarr as needed (slower)")
        return {}
    t0 = _time.perf_counter()
    loaded = {k: buf[k][:] for k in keys}
    log(f"images: loaded {mib:.0f} MiB into memory in {_time.perf_counter() - t0:.1f} s")
    return loaded


def _dist():
    """(rank, world_size), initialising torch.distributed when launched by torchrun."""
    import torch.distributed as dist
    world = int(_os.environ.get("WORLD_SIZE", "1"))
    if world > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
    return (dist.get_rank(), world) if world > 1 else (0, 1)


def _device() -> torch.device:
    if torch.cuda.is_available():
        return torch.device("cuda", int(_os.environ.get("LOCAL_RANK", "0")))
    return torch.device("cpu")


def _index_batches(n: int, batch: int, seed: int, epoch: int, rank: int, world: int, skip: int = 0):
    """Epoch ``epoch``'s shuffled index batches (drop_last), this rank's share of each, from batch ``skip``."""
    g = torch.Generator().manual_seed(seed * 100_003 + epoch)
    perm = torch.randperm(n, generator=g)
    per_rank = batch // world
    for b in range(skip, n // batch):
        idx = perm[b * batch: (b + 1) * batch]
        yield idx[rank * per_rank: (rank + 1) * per_rank].tolist()


def _loader(dataset, batches, num_workers: int):
    from torch.utils.data import DataLoader
    # its own generator: a DataLoader otherwise draws its workers' base seed from the global RNG, once
    # per epoch, so a resumed run (a new loader mid-epoch) would shift the transformer's dropout masks
    return DataLoader(dataset, batch_sampler=list(batches), num_workers=num_workers,
                      multiprocessing_context="spawn" if num_workers else None,
                      generator=torch.Generator().manual_seed(0))


def _to(batch: dict, device) -> dict:
    return {"obs": {k: v.to(device, non_blocking=True) for k, v in batch["obs"].items()},
            "action": batch["action"].to(device, non_blocking=True)}


def _check_finite(batch: dict, step: int) -> None:
    bad = [k for k, v in batch["obs"].items() if v.is_floating_point() and not torch.isfinite(v).all()]
    if not torch.isfinite(batch["action"]).all():
        bad.append("action")
    if bad:
        raise FloatingPointError(f"step {step}: the batch has NaN or inf in {bad}; check the dataset")


def train(cfg, dataset: str | _os.PathLike, out_dir: str | _os.PathLike, resume: bool | str = True,
          progress: bool = True, stop_at: int | None = None, log=print, overwrite: bool = False) -> dict:
    """Train a DiffusionPolicy on ``dataset`` (zarr, or image hdf5) into ``out_dir``.

    Writes ``out_dir/checkpoint.pt`` and ``out_dir/metrics.jsonl`` (one JSON object per logged step),
    and nothing else. ``resume`` and ``overwrite`` are as in :func:`prepare_run`, which checks
    ``out_dir`` before any work: by default a checkpoint of the same config there is resumed.
    ``stop_at`` ends this call after that many steps (with a checkpoint), as an interruption would;
    calling again resumes. Returns a summary dict (steps, wall time, last metrics, checkpoint).
    """
    from contextlib import ExitStack

    from . import safety
    from .data.dataset import cache_plan, check_dataset
    from .runs import discard_unstarted

    rank, world = _dist()
    if cfg.train.batch_size % world:
        raise ValueError(f"TrainConfig.batch_size={cfg.train.batch_size} must be divisible by the {world} processes")
    dataset = _Path(dataset)
    check_dataset(dataset, (cfg.data.action_key, *cfg.obs.keys), task=cfg.data.task, robot=cfg.data.robot)
    cache = cache_plan(dataset) if dataset.suffix in (".hdf5", ".h5") else (None, None)
    reads = [dataset, cache[0]]
    ckpt, fresh = prepare_run(out_dir, cfg, reads=reads, resume=resume, overwrite=overwrite, rank=rank,
                              dataset=dataset)
    if rank == 0:
        safety.ready(fresh or safety.Output(_Path(out_dir) / RUN_FILES[0], "checkpoint", overwrite=True), cache[1])
    created = not _Path(out_dir).exists()
    with ExitStack() as stack:
        run_dir = _Path(out_dir)
        if rank == 0 and fresh is None and created:   # a failure before the first checkpoint leaves no folder
            stack.callback(discard_unstarted, run_dir)
        if fresh is not None:   # a new run in place of an old one: trained aside, swapped in at the end
            run_dir = stack.enter_context(fresh.write()) if rank == 0 else run_dir
        if rank == 0:
            run_dir.mkdir(parents=True, exist_ok=True)
            stack.enter_context(safety.lock_dir(run_dir, wait=False, what="trained"))
            safety.stamp_dir(run_dir, "train_run", entries=list(RUN_ENTRIES))   # a stamp of before snapshots, too
            truncate_metrics(run_dir / "metrics.jsonl", int(ckpt["step"]) if ckpt else 0)
            drop_snapshots_after(run_dir, int(ckpt["step"]) if ckpt else 0)
        try:
            summary = _train(cfg, dataset, run_dir, ckpt, progress, stop_at, log, rank, world,
                             other_data_ok=resume == "must")
        except KeyboardInterrupt:
            if fresh is not None:
                raise KeyboardInterrupt(f"nothing of the new run was kept; {out_dir} is as it was") from None
            done = [p for p in safety.committed() if p.parent == run_dir.absolute()]
            raise KeyboardInterrupt(f"the checkpoint in {run_dir} is kept: run the same command to resume" if done
                                    else "no checkpoint was written yet") from None
    summary["checkpoint"] = str(_Path(out_dir) / RUN_FILES[0])
    return summary


def _fingerprint(buf) -> str:
    """What a run was trained on, in a few bytes: the keys, step shapes and episode lengths of ``buf``."""
    import hashlib
    h = hashlib.sha256(buf.episode_ends.tobytes())
    for k in buf.keys:
        h.update(f"{k}{tuple(buf[k].shape[1:])}{buf[k].dtype}".encode())
    return h.hexdigest()[:16]


def _train(cfg, dataset: _Path, out_dir: _Path, ckpt: dict | None, progress: bool, stop_at: int | None, log,
           rank: int, world: int, other_data_ok: bool = False) -> dict:
    from tqdm.auto import tqdm

    from .checkpoint import save_checkpoint
    from .data.sampler import SequenceDataset, SequenceSampler
    from .ema import EMA
    from .policy import DiffusionPolicy

    device = _device()
    tc, hc = cfg.train, cfg.horizon
    ckpt_path = out_dir / RUN_FILES[0]
    seed_everything(tc.seed + rank)

    # -- data -------------------------------------------------------------------------------
    buf = open_replay_buffer(dataset, progress=progress and rank == 0)
    train_ids, val_ids = split_ids(buf, cfg)
    act = cfg.data.action_key   # "action" (deltas) or "action_abs" (absolute goals); the policy calls it "action"
    keys = [act, *cfg.obs.keys]
    # every process on this machine (torchrun ranks, each with its DataLoader workers) holds its own copy
    local_procs = int(_os.environ.get("LOCAL_WORLD_SIZE", world))
    images = images_in_memory(buf, cfg.obs.image_keys, cfg.data.image_cache_mib,
                              copies=local_procs * (1 + cfg.data.num_workers),
                              log=log if rank == 0 else (lambda *_: None))

    def sampler(ids):
        return SequenceSampler(buf, hc.horizon, hc.n_obs_steps, hc.n_action_steps, episode_ids=ids, keys=keys,
                               obs_keys=list(cfg.obs.keys), in_memory=images)
    train_ds = SequenceDataset(sampler(train_ids), action_key=act)
    val_ds = SequenceDataset(sampler(val_ids), action_key=act) if val_ids else None
    if len(train_ds) < tc.batch_size:
        raise ValueError(f"dataset {buf.path}: {len(train_ds)} training windows, fewer than one batch of "
                         f"{tc.batch_size}; lower TrainConfig.batch_size or add demos")

    shapes = {"action": int(buf[act].shape[1])}
    for k in cfg.obs.lowdim_keys:
        shapes[k] = int(buf[k].shape[1])
    for k in cfg.obs.image_keys:
        shapes[k] = list(buf[k].shape[1:])

    # -- model, optimiser, EMA ---------------------------------------------------------------
    policy = DiffusionPolicy(cfg, shapes)
    rows = episode_rows(buf, (act,) + cfg.obs.lowdim_keys, train_ids)
    policy.fit_normalizers({"action" if k == act else k: v for k, v in rows.items()})
    if val_ids:   # checked too, though not fitted on
        episode_rows(buf, (act,) + cfg.obs.lowdim_keys, val_ids)
    policy.to(device)
    opt = make_optimizer(policy.optim_groups(tc.weight_decay), tc)
    sched = make_lr_schedule(opt, tc.warmup_steps, tc.num_steps)
    ema = EMA(policy, power=tc.ema_power, max_value=tc.ema_max_decay)
    step, elapsed = 0, 0.0
    resumed_noise = resumed_torch_rng = None

    fingerprint = _fingerprint(buf)
    if ckpt is not None:
        was = ckpt.get("meta", {}).get("dataset_fingerprint")
        if was and was != fingerprint and not other_data_ok:
            raise ValueError(f"{ckpt_path} was trained on other data than {buf.path} holds now (its episodes "
                             "differ): pass --resume (resume='must') to go on training on it, or use a new --out")
        if ckpt["shapes"] != shapes:
            raise ValueError(f"{ckpt_path} was trained on data of shapes {ckpt['shapes']}, this dataset has {shapes}")
        policy.load_state_dict(ckpt["model"])
        ema.load_state_dict(ckpt["ema"])
        opt.load_state_dict(ckpt["optimizer"])
        sched.load_state_dict(ckpt["lr_scheduler"])
        step, elapsed = int(ckpt["step"]), float(ckpt["meta"]["train_seconds"])
        resumed_noise, resumed_torch_rng = ckpt["noise_rng"], ckpt["torch_rng"]
        if rank == 0:
            log(f"resuming from step {step} of {tc.num_steps} ({ckpt_path})")

    model = policy
    if world > 1:
        model = torch.nn.parallel.DistributedDataParallel(policy, device_ids=[device.index] if device.type == "cuda" else None)

    # a fixed training batch for the sampled-action MSE
    fixed_idx = list(range(0, len(train_ds), max(1, len(train_ds) // 64)))[:64]
    fixed = _to(torch.utils.data.default_collate([train_ds[i] for i in fixed_idx]), device)
    first = lambda: _to(torch.utils.data.default_collate([train_ds[i] for i in range(tc.batch_size // world)]), device)
    precision = choose_precision(tc.precision, policy, first, device, rank, world,
                                 earlier=ckpt.get("meta", {}).get("precision") if ckpt else None, log=log)
    scaler = grad_scaler(precision, device)

    def meta(metrics):
        return {"dataset": str(_Path(dataset)), "dataset_fingerprint": fingerprint, "train_seconds": elapsed,
                "device": str(device), "world_size": world, "train_episodes": len(train_ids),
                "val_episodes": len(val_ids), "precision": precision, "metrics": metrics,
                "torch": str(torch.__version__)}

    def save(metrics):
        if rank != 0:
            return
        save_checkpoint(ckpt_path, {
            "config": cfg.to_dict(), "shapes": shapes, "model": policy.state_dict(), "ema": ema.state_dict(),
            "optimizer": opt.state_dict(), "lr_scheduler": sched.state_dict(), "step": step,
            "torch_rng": torch.get_rng_state(), "noise_rng": gen.get_state(), "meta": meta(metrics)})

    @torch.no_grad()
    def validate() -> float | None:
        if val_ds is None:
            return None
        policy.eval()
        g = torch.Generator().manual_seed(tc.seed)
        losses = []
        n = min(len(val_ds), 8 * tc.batch_size)
        idx = torch.linspace(0, len(val_ds) - 1, n).long().tolist()
        for b in range(0, n, tc.batch_size):
            batch = _to(torch.utils.data.default_collate([val_ds[i] for i in idx[b:b + tc.batch_size]]), device)
            losses.append(policy.compute_loss(batch, generator=g).item())
        policy.train()
        return float(sum(losses) / len(losses))

    @torch.no_grad()
    def sampled_mse() -> float:
        g = torch.Generator(device=device).manual_seed(tc.seed)
        pred = ema.model.predict_action(fixed["obs"], generator=g)["action_pred"]
        return float(torch.nn.functional.mse_loss(pred, fixed["action"]).item())

    # -- the loop ----------------------------------------------------------------------------
    if rank == 0:
        out_dir.mkdir(parents=True, exist_ok=True)
    metrics_path = out_dir / "metrics.jsonl"
    per_epoch = len(train_ds) // tc.batch_size
    bar = tqdm(total=tc.num_steps, initial=step, desc=f"train {cfg.name}", disable=not progress or rank != 0,
               mininterval=2)
    policy.train()
    gen = torch.Generator().manual_seed(tc.seed * 7 + rank)  # diffusion noise and steps, crops
    if resumed_noise is not None:
        gen.set_state(resumed_noise)
        # the global RNG (dropout: the transformer's) goes on from where the checkpoint left it, set here,
        # after the set-up above has drawn what it draws in every run
        torch.set_rng_state(resumed_torch_rng)
    recent: list[float] = []
    last: dict = {}
    t0 = _time.perf_counter() - elapsed
    micro = step * tc.grad_accum
    end = tc.num_steps if stop_at is None else min(stop_at, tc.num_steps)
    try:   # the bar closes (and ends its line) however the loop ends
        while step < end:
            epoch, skip = divmod(micro, per_epoch)
            batches = _index_batches(len(train_ds), tc.batch_size, tc.seed, epoch, rank, world, skip)
            for batch in _loader(train_ds, batches, cfg.data.num_workers):
                batch = _to(batch, device)
                _check_finite(batch, step + 1)
                with autocast(precision, device):   # weights, optimiser, EMA and the loss stay fp32
                    loss = model(batch, generator=gen)
                if not torch.isfinite(loss):
                    raise FloatingPointError(f"step {step + 1}: the loss is {loss.item()}; lower TrainConfig.lr?")
                scaler.scale(loss / tc.grad_accum).backward()
                micro += 1
                recent.append(loss.item())
                if micro % tc.grad_accum:
                    continue
                scaler.step(opt)
                scaler.update()
                opt.zero_grad(set_to_none=True)
                sched.step()
                ema.update(policy)
                step += 1
                bar.update(1)
                log_now = step % tc.val_every == 0 or step % tc.sample_every == 0 or step == tc.num_steps
                if log_now and rank == 0:
                    elapsed = _time.perf_counter() - t0
                    row = {"step": step, "epoch": micro / per_epoch, "loss": sum(recent) / len(recent),
                           "lr": sched.get_last_lr()[0], "seconds": round(elapsed, 2), "world_size": world}
                    recent = []
                    if step % tc.val_every == 0 or step == tc.num_steps:
                        row["val_loss"] = validate()
                    if step % tc.sample_every == 0 or step == tc.num_steps:
                        row["train_action_mse_error"] = sampled_mse()
                    last = row
                    fd = _os.open(metrics_path, _os.O_WRONLY | _os.O_APPEND | _os.O_CREAT | _os.O_NOFOLLOW, 0o666)
                    with open(fd, "a") as f:   # never through a link (prepare_run refuses one, too)
                        f.write(_json.dumps(row) + "\n")
                    bar.set_postfix(loss=f"{row['loss']:.4f}", val=row.get("val_loss"))
                if rank == 0 and is_snapshot_step(step, tc.snapshot_every, tc.snapshot_spacing, tc.num_steps):
                    elapsed = _time.perf_counter() - t0
                    save_snapshot(out_dir, {"config": cfg.to_dict(), "shapes": shapes, "step": step,
                                            "ema": ema.state_dict(), "meta": meta(last)})
                if step % tc.checkpoint_every == 0 or step == end:
                    elapsed = _time.perf_counter() - t0
                    save(last)
                if step >= end:
                    break
    finally:
        bar.close()
    elapsed = _time.perf_counter() - t0
    if world > 1:
        import torch.distributed as dist
        check = torch.stack([p.detach().double().sum() for p in policy.parameters()]).sum().reshape(1)
        all_checks = [torch.zeros_like(check) for _ in range(world)]
        dist.all_gather(all_checks, check)
        if not all(torch.allclose(c, all_checks[0]) for c in all_checks):
            raise RuntimeError(f"DDP ranks ended with different weights: {[c.item() for c in all_checks]}")
        dist.barrier()
    return {"checkpoint": str(ckpt_path), "steps": step, "train_seconds": elapsed, "metrics": last,
            "world_size": world, "shapes": shapes, "precision": precision}

