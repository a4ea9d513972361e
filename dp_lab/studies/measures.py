"""What a trained policy is measured by beside its success: how far its planned goals are from the
demos' (:func:`goal_error_cm`, and :func:`goal_error_over_training` for each snapshot of a run), and how
long it takes to plan a chunk (:func:`latency_ms`). The design study (:mod:`dp_lab.studies.design_grid`,
notebook 06) reports both for every run.
"""

from __future__ import annotations

import time
from pathlib import Path

__all__ = ["ten_steps", "blank_obs", "goal_error_cm", "goal_error_over_training", "latency_ms"]


def blank_obs(policy) -> dict:
    """One all-zero observation history (batch 1) of ``policy``'s keys and shapes: a chunk's cost ignores
    the values, so latency is timed on it."""
    import torch

    shapes = {k: tuple(s) if isinstance(s, (list, tuple)) else (s,) for k, s in policy.shapes.items()}  # (D,), (H, W, C)
    return {k: torch.zeros(1, policy.n_obs_steps, *shapes[k]) for k in policy.obs_keys}


def ten_steps(policy) -> dict:
    """The grid's sampler for ``policy``: DDIM-10, or for a flow policy 10 steps of its integrator."""
    if policy.cfg.model.objective == "flow":
        return {"sampler": policy.cfg.flow.integrator, "num_inference_steps": 10}
    return {"sampler": "ddim", "num_inference_steps": 10}


def goal_error_cm(checkpoint: Path, zarr_path: Path, windows: int = 256) -> float:
    """How far, in cm, the position goals a policy plans are from the demos' own, over ``windows``
    training windows spread along the buffer: the mean over the T_a executed actions of |goal - demo
    goal|, DDIM-10, seeded. Both kinds of action name a goal in the same units: an absolute action is
    one; a delta action's goal is the hand plus 5 cm a unit (the OSC scale), so its error is 5 cm times
    the delta's. It says how precisely each policy says where to go next, on the data it learnt from."""
    from ..policy.checkpoint import load_policy

    return _goal_error(load_policy(checkpoint), zarr_path, windows)


def _m_per_unit(policy) -> float:
    """Metres one unit of the env's action moves the goal: 1 for an absolute action, the OSC's 5 cm for a delta."""
    return 1.0 if policy.cfg.data.action_space == "absolute" else 0.05


def _goal_error(policy, zarr_path: Path, windows: int) -> float:
    import numpy as np
    import torch

    from ..data.replay_buffer import ReplayBuffer
    from ..data.sampler import SequenceDataset, SequenceSampler

    cfg = policy.cfg
    key = cfg.data.action_key
    buf = ReplayBuffer.open(zarr_path)
    ds = SequenceDataset(SequenceSampler(buf, policy.horizon, policy.n_obs_steps, policy.n_action_steps,
                                         keys=[key, *cfg.obs.keys], obs_keys=list(cfg.obs.keys)), action_key=key)
    batch = torch.utils.data.default_collate([ds[int(i)] for i in np.linspace(0, len(ds) - 1, windows)])
    with torch.no_grad():
        out = policy.predict_action(batch["obs"], generator=torch.Generator().manual_seed(0), **ten_steps(policy))
    start = policy.n_obs_steps - 1
    want = batch["action"][:, start:start + policy.n_action_steps, :3]
    err = (out["action"][..., :3] - want).norm(dim=-1)
    return float(100 * _m_per_unit(policy) * err.mean())


def goal_error_over_training(run: str | Path, zarr_path: Path, windows: int = 256) -> list[dict]:
    """:func:`goal_error_cm` of each snapshot of training run ``run``, with what one unit of the
    network's normalised action is in cm on each position axis (``cm_per_unit``: the min-max
    normaliser maps the demos' range onto [-1, 1], so an absolute action spends its unit on where the
    hand is, a delta action on the step's 5 cm scale), and the error in those units
    (``error_units``: the cm error over the axes' mean cm per unit). Does a short run's imprecision
    close with training, and is it the network or the units?"""
    from ..policy.checkpoint import load_policy
    from ..training.snapshots import list_snapshots

    rows = []
    for step, path in list_snapshots(Path(run)):
        policy = load_policy(path)   # once: the error and the units both read it
        cm_per_unit = [float(100 * _m_per_unit(policy) / s) for s in policy.normalizers["action"].scale[:3]]
        err = _goal_error(policy, zarr_path, windows)
        rows.append({"step": step, "goal_error_cm": err, "cm_per_unit": cm_per_unit,
                     "error_units": err / (sum(cm_per_unit) / 3)})
    if not rows:
        raise ValueError(f"{run} holds no snapshots: train it with --set train.snapshot_every=N")
    return rows


def latency_ms(checkpoint: Path, calls: int = 30) -> float:
    """Mean ms of one DDIM-10 action chunk (batch 1, one thread) of ``checkpoint``'s policy (a flow
    policy's: 10 steps of its integrator, :func:`ten_steps`)."""
    import torch

    from ..policy.checkpoint import load_policy
    from ..runtime import torch_threads

    policy = load_policy(checkpoint)
    policy.configure_inference(**ten_steps(policy))
    obs = blank_obs(policy)
    with torch_threads(1), torch.no_grad():
        for _ in range(3):
            policy.predict_action(obs)
        t0 = time.perf_counter()
        for _ in range(calls):
            policy.predict_action(obs)
    return 1000 * (time.perf_counter() - t0) / calls
