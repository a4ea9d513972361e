"""What the training loop measures and logs: the held-out loss, the EMA policy's sampled-action MSE
on a fixed training batch (as in the reference loop), and the ``metrics.jsonl`` rows.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import torch

from .batches import to_device

__all__ = ["validation_loss", "sampled_mse", "append_metrics"]


@torch.no_grad()
def validation_loss(policy, val_ds, tc, device) -> float | None:
    """The mean loss over up to 8 batches of held-out windows, spread over them, with fixed noise."""
    if val_ds is None:
        return None
    policy.eval()
    g = torch.Generator().manual_seed(tc.seed)
    losses = []
    n = min(len(val_ds), 8 * tc.batch_size)
    idx = torch.linspace(0, len(val_ds) - 1, n).long().tolist()
    for b in range(0, n, tc.batch_size):
        batch = to_device(torch.utils.data.default_collate([val_ds[i] for i in idx[b:b + tc.batch_size]]), device)
        losses.append(policy.compute_loss(batch, generator=g).item())
    policy.train()
    return float(sum(losses) / len(losses))


@torch.no_grad()
def sampled_mse(ema, fixed: dict, tc, device) -> float | None:
    """MSE of the EMA policy's sampled chunk against the demo's, on the fixed training batch (None for
    a privileged pretraining run, which samples no actions)."""
    if ema.model.targets:
        return None
    g = torch.Generator(device=device).manual_seed(tc.seed)
    pred = ema.model.predict_action(fixed["obs"], generator=g)["action_pred"]
    return float(torch.nn.functional.mse_loss(pred, fixed["action"]).item())


def append_metrics(path: Path, row: dict) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_NOFOLLOW, 0o666)
    with open(fd, "a") as f:   # never through a link (prepare_run refuses one, too)
        f.write(json.dumps(row) + "\n")
