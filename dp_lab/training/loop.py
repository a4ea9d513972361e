"""The one training loop: a replay buffer and a config in, a checkpoint (and its metrics) out.

    for step in 1..num_steps:
        grad_accum x: batch -> policy.compute_loss (a reflow student's with its teacher) -> backward()
        optimizer.step(); lr_schedule.step(); ema.update(policy)
        every val_every:     val_loss over the held-out episodes
        every sample_every:  train_action_mse_error = MSE(EMA policy's sampled chunk, demo chunk)
                             on one fixed training batch (as in the reference loop)
        every checkpoint_every (and at the end): checkpoint.pt, written atomically
        at the snapshot steps (train.snapshot_every, :mod:`.snapshots`): the EMA weights, for the curve

:func:`train` checks the run folder and the dataset first (:mod:`.runs`); then the data
(:mod:`.run_data`), the model resumed where a checkpoint left it (:func:`_build`), and :func:`_loop`.
Under torchrun each process takes its share of every batch and DDP averages the gradients.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path

import torch

from ..data.dataset import episode_rows, fingerprint as buffer_fingerprint
from . import batches as batching
from .measures import append_metrics, sampled_mse, validation_loss
from .optim import make_lr_schedule, make_optimizer, seed_everything
from .precision import autocast, choose_precision, grad_scaler, resolve_precision
from .run_data import RunData, load_run_data
from .runs import RUN_ENTRIES, RUN_FILES, prepare_run, truncate_metrics
from .snapshots import drop_snapshots_after, is_snapshot_step, save_snapshot
from .privileged import check_encoders_file, start_from_encoders
from .teacher import check_same_teacher, check_teacher_file, load_teacher, start_from_teacher

__all__ = ["train"]


def train(cfg, dataset: str | os.PathLike, out_dir: str | os.PathLike, resume: bool | str = True,
          progress: bool = True, stop_at: int | None = None, log=print, overwrite: bool = False) -> dict:
    """Train a DiffusionPolicy on ``dataset`` (zarr, or image hdf5) into ``out_dir``.

    Writes ``out_dir/checkpoint.pt`` and ``out_dir/metrics.jsonl`` (one JSON object per logged step),
    and nothing else. ``resume`` and ``overwrite`` are as in :func:`prepare_run`, which checks
    ``out_dir`` before any work: by default a checkpoint of the same config there is resumed.
    ``stop_at`` ends this call after that many steps (with a checkpoint), as an interruption would;
    calling again resumes. Returns a summary dict (steps, wall time, last metrics, checkpoint).
    """
    from contextlib import ExitStack

    from .. import safety
    from ..data.dataset import cache_plan, check_dataset
    from .runs import discard_unstarted

    rank, world = batching.rank_and_world()
    resolve_precision(cfg.train.precision, batching.pick_device())   # fp16 on a CPU is refused before any work
    if cfg.train.batch_size % world:
        raise ValueError(f"TrainConfig.batch_size={cfg.train.batch_size} must be divisible by the {world} processes")
    dataset = Path(dataset)
    check_dataset(dataset, (cfg.data.action_key, *cfg.keys_read), task=cfg.data.task, robot=cfg.data.robot)
    cache = cache_plan(dataset) if dataset.suffix in (".hdf5", ".h5") else (None, None)
    reads = [dataset, cache[0], *([check_teacher_file(cfg)] if cfg.teacher.checkpoint else []),
             *([check_encoders_file(cfg)] if cfg.privileged.encoders else [])]
    ckpt, fresh = prepare_run(out_dir, cfg, reads=reads, resume=resume, overwrite=overwrite, rank=rank,
                              dataset=dataset)
    if rank == 0:
        safety.ready(fresh or safety.Output(Path(out_dir) / RUN_FILES[0], "checkpoint", overwrite=True), cache[1])
    created = not Path(out_dir).exists()
    with ExitStack() as stack:
        run_dir = Path(out_dir)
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
    summary["checkpoint"] = str(Path(out_dir) / RUN_FILES[0])
    return summary


@dataclass
class _Model:
    """The policy, its optimiser, schedule and EMA, and where a resumed run left off."""
    policy: object
    opt: object
    sched: object
    ema: object
    step: int = 0
    elapsed: float = 0.0
    noise_state: object = None     # the resumed checkpoint's noise generator state
    torch_rng: object = None       # and global RNG state
    teacher: object = None         # the frozen policy a reflow student learns from (dp_lab.training.teacher)
    encoders_sha256: str | None = None   # the file its pretrained image encoders came from (.privileged)


def _build(cfg, data: RunData, device, ckpt: dict | None, ckpt_path: Path, fingerprint: str, other_data_ok: bool,
           log, rank: int) -> _Model:
    from ..core.ema import EMA
    from ..policy.diffusion_policy import DiffusionPolicy

    tc, act = cfg.train, data.act
    policy = DiffusionPolicy(cfg, data.shapes)
    rows = episode_rows(data.buf, (act,) + cfg.lowdim_read, data.train_ids)
    policy.fit_normalizers({"action" if k == act else k: v for k, v in rows.items()})
    if data.val_ids:   # checked too, though not fitted on
        episode_rows(data.buf, (act,) + cfg.lowdim_read, data.val_ids)
    policy.to(device)
    encoders = start_from_encoders(policy, cfg, ckpt)   # after the normalizers: a fresh run copies, a resumed one checks
    if (teacher := load_teacher(cfg, data.shapes, device)) and ckpt is None and cfg.teacher.init_from_teacher:
        start_from_teacher(policy, teacher)
    opt = make_optimizer(policy.optim_groups(tc.weight_decay), tc)
    m = _Model(policy, opt, make_lr_schedule(opt, tc.warmup_steps, tc.num_steps),
               EMA(policy, power=tc.ema_power, max_value=tc.ema_max_decay), teacher=teacher, encoders_sha256=encoders)
    if ckpt is None:
        return m
    was = ckpt.get("meta", {}).get("dataset_fingerprint")
    if was and was != fingerprint and not other_data_ok:
        raise ValueError(f"{ckpt_path} was trained on other data than {data.buf.path} holds now (its episodes "
                         "differ): pass --resume (resume='must') to go on training on it, or use a new --out")
    if ckpt["shapes"] != data.shapes:
        raise ValueError(f"{ckpt_path} was trained on data of shapes {ckpt['shapes']}, this dataset has {data.shapes}")
    check_same_teacher(ckpt, teacher)
    for part, key in ((policy, "model"), (m.ema, "ema"), (opt, "optimizer"), (m.sched, "lr_scheduler")):
        part.load_state_dict(ckpt[key])
    m.step, m.elapsed = int(ckpt["step"]), float(ckpt["meta"]["train_seconds"])
    m.noise_state, m.torch_rng = ckpt["noise_rng"], ckpt["torch_rng"]
    if rank == 0:
        log(f"resuming from step {m.step} of {tc.num_steps} ({ckpt_path})")
    return m


def _train(cfg, dataset: Path, out_dir: Path, ckpt: dict | None, progress: bool, stop_at: int | None, log,
           rank: int, world: int, other_data_ok: bool = False) -> dict:
    from ..policy.checkpoint import save_checkpoint

    device = batching.pick_device()
    tc = cfg.train
    ckpt_path = out_dir / RUN_FILES[0]
    seed_everything(tc.seed + rank)
    data = load_run_data(cfg, dataset, progress, log, rank, world)
    fingerprint = buffer_fingerprint(data.buf)
    m = _build(cfg, data, device, ckpt, ckpt_path, fingerprint, other_data_ok, log, rank)
    model = m.policy
    if world > 1:
        model = torch.nn.parallel.DistributedDataParallel(m.policy, device_ids=[device.index] if device.type == "cuda"
                                                          else None)
    train_ds = data.train_ds   # a fixed training batch for the sampled-action MSE
    fixed = batching.collate_windows(train_ds, list(range(0, len(train_ds), max(1, len(train_ds) // 64)))[:64], device)
    first = lambda: batching.collate_windows(train_ds, range(tc.batch_size // world), device)
    precision = choose_precision(tc.precision, m.policy, first, device, rank, world,
                                 earlier=ckpt.get("meta", {}).get("precision") if ckpt else None, log=log)

    def meta(metrics):
        return {"dataset": str(Path(dataset)), "dataset_fingerprint": fingerprint, "train_seconds": m.elapsed,
                "device": str(device), "world_size": world, "train_episodes": len(data.train_ids),
                "val_episodes": len(data.val_ids), "precision": precision, "metrics": metrics,
                "torch": str(torch.__version__), "teacher_sha256": getattr(m.teacher, "sha256", None),
                "encoders_sha256": m.encoders_sha256}

    def save(metrics, gen):
        if rank == 0:
            save_checkpoint(ckpt_path, {
                "config": cfg.to_dict(), "shapes": data.shapes, "model": m.policy.state_dict(),
                "ema": m.ema.state_dict(), "optimizer": m.opt.state_dict(), "lr_scheduler": m.sched.state_dict(),
                "step": m.step, "torch_rng": torch.get_rng_state(), "noise_rng": gen.get_state(),
                "meta": meta(metrics)})

    def snapshot(metrics):
        save_snapshot(out_dir, {"config": cfg.to_dict(), "shapes": data.shapes, "step": m.step,
                                "ema": m.ema.state_dict(), "meta": meta(metrics)})

    last = _loop(cfg, data, m, model, device, out_dir, progress, stop_at, rank, world, precision, fixed, save, snapshot)
    if world > 1:
        batching.check_ranks_agree(m.policy, world)
    return {"checkpoint": str(ckpt_path), "steps": m.step, "train_seconds": m.elapsed, "metrics": last,
            "world_size": world, "shapes": data.shapes, "precision": precision}


def _loop(cfg, data: RunData, m: _Model, model, device, out_dir: Path, progress: bool, stop_at: int | None,
          rank: int, world: int, precision: str, fixed: dict, save, snapshot) -> dict:
    """The optimiser steps from ``m.step`` to ``stop_at`` (or the end); returns the last metrics row."""
    from tqdm.auto import tqdm

    tc, train_ds = cfg.train, data.train_ds
    scaler = grad_scaler(precision, device)
    if rank == 0:
        out_dir.mkdir(parents=True, exist_ok=True)
    metrics_path = out_dir / "metrics.jsonl"
    per_epoch = len(train_ds) // tc.batch_size
    bar = tqdm(total=tc.num_steps, initial=m.step, desc=f"train {cfg.name}", disable=not progress or rank != 0,
               mininterval=2)
    m.policy.train()
    gen = torch.Generator().manual_seed(tc.seed * 7 + rank)  # diffusion noise and steps, crops
    if m.noise_state is not None:
        gen.set_state(m.noise_state)
        # the global RNG (dropout: the transformer's) goes on from where the checkpoint left it, set here,
        # after the set-up above has drawn what it draws in every run
        torch.set_rng_state(m.torch_rng)
    recent: list[float] = []
    last: dict = {}
    t0 = time.perf_counter() - m.elapsed
    micro = m.step * tc.grad_accum
    end = tc.num_steps if stop_at is None else min(stop_at, tc.num_steps)
    try:   # the bar closes (and ends its line) however the loop ends
        while m.step < end:
            epoch, skip = divmod(micro, per_epoch)
            batches = batching.index_batches(len(train_ds), tc.batch_size, tc.seed, epoch, rank, world, skip)
            for batch in batching.make_loader(train_ds, batches, cfg.data.num_workers):
                batch = batching.to_device(batch, device)
                batching.check_finite(batch, m.step + 1)
                with autocast(precision, device):   # weights, optimiser, EMA and the loss stay fp32
                    loss = model(batch, generator=gen, teacher=m.teacher)
                if not torch.isfinite(loss):
                    raise FloatingPointError(f"step {m.step + 1}: the loss is {loss.item()}; lower TrainConfig.lr?")
                scaler.scale(loss / tc.grad_accum).backward()
                micro += 1
                recent.append(loss.item())
                if micro % tc.grad_accum:
                    continue
                scaler.step(m.opt)
                scaler.update()
                m.opt.zero_grad(set_to_none=True)
                m.sched.step()
                m.ema.update(m.policy)
                m.step += 1
                bar.update(1)
                step = m.step
                if rank == 0 and (step % tc.val_every == 0 or step % tc.sample_every == 0 or step == tc.num_steps):
                    m.elapsed = time.perf_counter() - t0
                    last = {"step": step, "epoch": micro / per_epoch, "loss": sum(recent) / len(recent),
                            "lr": m.sched.get_last_lr()[0], "seconds": round(m.elapsed, 2), "world_size": world}
                    recent = []
                    if step % tc.val_every == 0 or step == tc.num_steps:
                        last["val_loss"] = validation_loss(m.policy, data.val_ds, tc, device)
                    if step % tc.sample_every == 0 or step == tc.num_steps:
                        last["train_action_mse_error"] = sampled_mse(m.ema, fixed, tc, device)
                    append_metrics(metrics_path, last)
                    bar.set_postfix(loss=f"{last['loss']:.4f}", val=last.get("val_loss"))
                if rank == 0 and is_snapshot_step(step, tc.snapshot_every, tc.snapshot_spacing, tc.num_steps):
                    m.elapsed = time.perf_counter() - t0
                    snapshot(last)
                if step % tc.checkpoint_every == 0 or step == end:
                    m.elapsed = time.perf_counter() - t0
                    save(last, gen)
                if step >= end:
                    break
    finally:
        bar.close()
    m.elapsed = time.perf_counter() - t0
    return last


