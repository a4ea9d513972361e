"""The baseline diffusion policy is compared against: an MLP that regresses the action chunk with MSE.

Same inputs, outputs and data as a low-dim :class:`~dp_lab.policy.DiffusionPolicy`::

    obs {key: (B, T_o, D_k)} --normalise, flatten--> (B, T_o * sum D_k) --MLP--> (B, T_p * D_a)
    --reshape, unnormalise--> action_pred (B, T_p, D_a);  action = action_pred[:, T_o - 1 : T_o - 1 + T_a]

Trained to minimise the mean squared error to the demo's chunk, it predicts the *average* of the
actions the demos took from similar observations. Where demos disagree (turn the hand left or right
to reach one of a cube's faces) the average is neither, which is what notebook 04's multimodality
study shows. It satisfies :class:`dp_lab.sim.interface.Policy`, so it runs in the same rollouts.

The paper's first reason for position (absolute) actions is that they are the more multimodal of the two,
which diffusion copes with and regression does not. :func:`spaces_study` puts that to the test: the
baseline trained in both action spaces on the converged grid's buffers, evaluated on the same 50
evaluation episodes as the grid's diffusion cells (notebook 06)::

    python -m dp_lab study regression --tasks Lift Stack --spaces delta absolute --seeds 0 1 \
        --baseline-steps 4000 --episodes 50 --json data/studies/regression_spaces.json \
        --plot data/studies/regression_spaces.png
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import torch
from torch import nn

from ..config import Config
from ..core.normalize import MinMaxNormalizer

__all__ = ["RegressionPolicy", "train_regression", "spaces_study"]


class RegressionPolicy(nn.Module):
    """Args: cfg (its horizon and low-dim obs keys are used), shapes {"action": D_a, <key>: D}, hidden width."""

    def __init__(self, cfg: Config, shapes: dict[str, int], hidden: int = 512, depth: int = 3):
        super().__init__()
        if cfg.obs.image_keys:
            raise ValueError(f"RegressionPolicy takes low-dim obs only; the config has images {cfg.obs.image_keys}")
        self.cfg, self.shapes = cfg, {k: int(v) for k, v in shapes.items()}
        self.obs_keys = cfg.obs.lowdim_keys
        self.n_obs_steps, self.horizon = cfg.horizon.n_obs_steps, cfg.horizon.horizon
        self.n_action_steps = cfg.horizon.n_action_steps
        self.action_dim = self.shapes["action"]
        self.normalizers = nn.ModuleDict({k: MinMaxNormalizer(self.shapes[k]) for k in ("action",) + self.obs_keys})
        width = self.n_obs_steps * sum(self.shapes[k] for k in self.obs_keys)
        layers: list[nn.Module] = []
        for _ in range(depth):
            layers += [nn.Linear(width, hidden), nn.Mish()]
            width = hidden
        layers.append(nn.Linear(width, self.horizon * self.action_dim))
        self.net = nn.Sequential(*layers)

    def _features(self, obs: dict) -> torch.Tensor:
        missing = [k for k in self.obs_keys if k not in obs]
        if missing:
            raise ValueError(f"observation has no {missing} (it has {sorted(obs)})")
        parts = [self.normalizers[k].normalize(torch.as_tensor(obs[k]).float()) for k in self.obs_keys]
        x = torch.cat(parts, dim=-1)
        if x.shape[1] != self.n_obs_steps:
            raise ValueError(f"observation has {x.shape[1]} steps, the policy needs T_o={self.n_obs_steps}")
        return x.reshape(x.shape[0], -1)

    def forward(self, obs: dict) -> torch.Tensor:
        """obs {key: (B, T_o, D)} -> normalised chunk (B, T_p, D_a)."""
        return self.net(self._features(obs)).reshape(-1, self.horizon, self.action_dim)

    def compute_loss(self, batch: dict) -> torch.Tensor:
        target = self.normalizers["action"].normalize(batch["action"].float())
        return nn.functional.mse_loss(self(batch["obs"]), target)

    def reset(self) -> None:
        """No state: the rollout keeps the observation history."""

    @torch.no_grad()
    def predict_action(self, obs: dict, **_) -> dict[str, torch.Tensor]:
        """obs {key: (B, T_o, D)} -> {"action": (B, T_a, D_a), "action_pred": (B, T_p, D_a)}, env units."""
        pred = self.normalizers["action"].unnormalize(self(obs))
        start = self.n_obs_steps - 1
        return {"action": pred[:, start:start + self.n_action_steps], "action_pred": pred}


def train_regression(cfg: Config, dataset: str | os.PathLike, steps: int = 2000, batch_size: int = 256,
                     lr: float = 1e-3, seed: int = 0, progress: bool = True) -> RegressionPolicy:
    """Fit a :class:`RegressionPolicy` on ``dataset``'s training episodes (the split ``train`` uses).

    It regresses the actions of ``cfg.data.action_space``, as the diffusion policy of ``cfg`` would
    (the ``action`` deltas, or the ``action_abs`` goals in rotation 6D, which the rollout turns into
    the controller's goals). AdamW with a cosine decay, ``steps`` batches of ``batch_size`` windows; a
    few seconds per thousand steps on a CPU. Returns the policy in eval mode (it is small, so it is not
    checkpointed).
    """
    from tqdm.auto import tqdm

    from ..data.sampler import SequenceDataset, SequenceSampler
    from ..data.dataset import episode_rows, open_replay_buffer, split_ids
    from ..training.optim import seed_everything

    gen = seed_everything(seed)
    buf = open_replay_buffer(dataset, progress=progress)
    act = cfg.data.action_key   # "action" (deltas) or "action_abs" (absolute goals); the policy calls it "action"
    keys = [act, *cfg.obs.lowdim_keys]
    missing = [k for k in keys if k not in buf]
    if missing:
        raise ValueError(f"dataset {buf.path} has no {missing}; it has {list(buf.keys)}")
    train_ids, _ = split_ids(buf, cfg)
    hc = cfg.horizon
    sampler = SequenceSampler(buf, hc.horizon, hc.n_obs_steps, hc.n_action_steps, episode_ids=train_ids, keys=keys,
                              obs_keys=list(cfg.obs.lowdim_keys))
    named = lambda k: "action" if k == act else k
    shapes = {named(k): int(buf[k].shape[1]) for k in keys}
    policy = RegressionPolicy(cfg, shapes)
    for k, data in episode_rows(buf, keys, train_ids).items():
        policy.normalizers[named(k)].load_state_dict(MinMaxNormalizer.fit(data).state_dict())
    # every window once, in memory: low-dim windows are small
    all_windows = torch.utils.data.default_collate(list(SequenceDataset(sampler, action_key=act)))
    obs = {k: v.float() for k, v in all_windows["obs"].items()}
    action = all_windows["action"]
    opt = torch.optim.AdamW(policy.parameters(), lr=lr, weight_decay=1e-6)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps)
    start = time.perf_counter()
    bar = tqdm(range(steps), desc="train regression", disable=not progress)
    for _ in bar:
        idx = torch.randint(len(action), (batch_size,), generator=gen)
        loss = policy.compute_loss({"obs": {k: v[idx] for k, v in obs.items()}, "action": action[idx]})
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sched.step()
        bar.set_postfix(loss=f"{loss.item():.4f}")
    policy.train_seconds = time.perf_counter() - start
    policy.dataset = str(Path(dataset))
    return policy.eval()


def spaces_study(tasks=("Lift", "Stack"), spaces=("delta", "absolute"), seeds=(0, 1), steps: int = 4000,
                 episodes: int = 50, workers: int = 2, datasets: dict | None = None, max_steps: int | None = None,
                 progress: bool = True, log=print) -> dict:
    """The regression baseline for each task x action space x training seed: trained ``steps`` on the
    task's converged-grid buffer (the U-Net preset's horizons and inputs) and evaluated on ``episodes``
    evaluation episodes. Returns {"cells": [...]}, one row a run, JSON-ready."""
    from ..config import get_preset, with_overrides
    from ..runtime import shipped
    from ..sim.evaluate import evaluate
    from .converged import DATASETS
    from .design_grid import PRESETS

    rows = []
    for task in tasks:
        data = (datasets or {}).get(task) or shipped(*DATASETS[task])
        for space in spaces:
            for seed in seeds:
                cfg = with_overrides(get_preset(PRESETS[(task, "lowdim", "unet")]),
                                     [f"data.action_space={space}", f"train.seed={seed}"])
                policy = train_regression(cfg, data, steps=steps, seed=seed, progress=progress)
                ev = evaluate(policy, task=task, n_episodes=episodes, workers=workers, max_steps=max_steps,
                              progress=progress)
                rows.append({"task": task, "action_space": space, "seed": seed, "steps": steps,
                             "train_seconds": round(policy.train_seconds, 1), "dataset": str(data),
                             **{k: ev[k] for k in ("successes", "episodes", "success_rate", "ci95", "mean_steps",
                                                   "seed_start")},
                             "failure_phases": ev.get("failure_phases")})
                log(f"regression {task} {space} seed {seed}: {ev['successes']}/{ev['episodes']}")
    return {"cells": rows}


def plot_spaces(study: dict, recipes: list[dict] = ()):
    """Success with its Wilson interval for each task and action space: the regression baseline's seeds
    pooled, beside the converged grid's diffusion U-Net (``recipes`` of :func:`.converged.grid_table`)."""
    import matplotlib.pyplot as plt

    from ..sim.evaluate import wilson_interval

    tasks = sorted({r["task"] for r in study["cells"]})
    spaces = [s for s in ("delta", "absolute") if any(r["action_space"] == s for r in study["cells"])]
    fig, axes = plt.subplots(1, len(tasks), figsize=(4.2 * len(tasks), 3.4), sharey=True, squeeze=False)
    for ax, task in zip(axes[0], tasks):
        for j, (label, rows) in enumerate((
                ("MSE regression", [r for r in study["cells"] if r["task"] == task]),
                ("diffusion (U-Net)", [r for r in recipes if r["task"] == task and r["backbone"] == "unet"
                                       and r.get("objective", "epsilon") == "epsilon"
                                       and r.get("obs", "lowdim") == "lowdim"]))):
            for i, space in enumerate(spaces):
                got = [r for r in rows if r["action_space"] == space]
                if not got:
                    continue
                k, n = sum(r["successes"] for r in got), sum(r["episodes"] for r in got)
                lo, hi = wilson_interval(k, n)
                x = i + (j - 0.5) * 0.36
                ax.bar(x, k / n, 0.34, color=f"C{j}", label=label if i == 0 else None)
                ax.errorbar(x, k / n, [[k / n - lo], [hi - k / n]], color="k", capsize=3, lw=1)
        ax.set_xticks(range(len(spaces)), [f"{s} actions" for s in spaces])
        ax.set(title=task, ylim=(0, 1.05), ylabel="success, evaluation episodes")
    axes[0][0].legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    return fig
