"""A 2D multimodal task: go around an obstacle, on either side.

The agent starts at (x0, -1) with x0 ~ U(-0.2, 0.2) and must reach (0, 1). A round obstacle of
radius ``RADIUS`` sits at the origin. Demonstrations pass it on the left or on the right with
equal probability, whatever x0 is, so one observation has two valid action sequences.

* observation: the start point (2,)
* action:      a path of T_p = 16 waypoints, (16, 2)

An MSE regressor learns the *mean* path, which runs straight through the obstacle. A diffusion
model learns the distribution and samples one side or the other.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from .config import Config, HorizonConfig, SchedulerConfig, TrainConfig, UnetConfig
from .diffusion import ConditionalDiffusion
from .ema import EMA
from .normalize import MinMaxNormalizer
from .train import make_lr_schedule, make_optimizer, seed_everything

__all__ = ["RADIUS", "HORIZON", "make_demos", "classify", "mode_shares", "side_switches",
           "nearest_demo_distance", "MLPRegressor", "ToyResult", "train_diffusion", "train_regressor", "sample_paths",
           "sample_single_steps", "toy_config"]

RADIUS = 0.35      # obstacle radius, centred at the origin
HORIZON = 16       # waypoints per path
BULGE = 0.75       # how far the demos swing sideways at the middle
MIDDLE = slice(4, 12)  # waypoints beside the obstacle


def make_demos(n: int, seed: int = 0, noise: float = 0.02) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """n demos: obs (n, 2), paths (n, 16, 2), side (n,) with -1 = left, +1 = right."""
    rng = np.random.default_rng(seed)
    x0 = rng.uniform(-0.2, 0.2, n)
    side = rng.choice([-1.0, 1.0], n)
    s = np.linspace(0.0, 1.0, HORIZON)
    x = x0[:, None] * (1 - s) + side[:, None] * BULGE * np.sin(np.pi * s) + rng.normal(0, noise, (n, HORIZON))
    y = np.broadcast_to(-1 + 2 * s, (n, HORIZON)) + rng.normal(0, noise, (n, HORIZON))
    obs = np.stack([x0, np.full(n, -1.0)], axis=1)
    return obs.astype(np.float32), np.stack([x, y], axis=-1).astype(np.float32), side


def classify(paths: np.ndarray) -> np.ndarray:
    """Label each path (N, 16, 2): -1 left, +1 right, 0 'gap' (the path, as straight segments, hits the obstacle)."""
    paths = np.asarray(paths)
    # check the segments between waypoints too, at 8 points each: a zig-zag can jump the obstacle
    w = np.linspace(0, 1, 8, endpoint=False)[:, None]
    dense = paths[:, :-1, None] * (1 - w) + paths[:, 1:, None] * w  # (N, 15, 8, 2)
    hits = (np.linalg.norm(dense, axis=-1) < RADIUS).any(axis=(1, 2))
    side = np.sign(paths[:, MIDDLE, 0].mean(axis=1))
    return np.where(hits, 0, side).astype(int)


def mode_shares(paths: np.ndarray) -> dict[str, float]:
    """Share of paths passing left, right, or through the obstacle ('gap')."""
    c = classify(paths)
    return {"left": float((c == -1).mean()), "right": float((c == 1).mean()), "gap": float((c == 0).mean())}


def side_switches(paths: np.ndarray) -> float:
    """Share of paths whose waypoints beside the obstacle are not all on one side (mode mixing)."""
    x = np.asarray(paths)[:, MIDDLE, 0]
    return float(((x > 0).any(axis=1) & (x < 0).any(axis=1)).mean())


def nearest_demo_distance(paths: np.ndarray, demos: np.ndarray) -> float:
    """Mean over paths (N, 16, 2) of the RMS waypoint distance to the closest demo (M, 16, 2)."""
    a = np.asarray(paths).reshape(len(paths), -1)
    b = np.asarray(demos).reshape(len(demos), -1)
    d2 = (a ** 2).sum(1)[:, None] + (b ** 2).sum(1)[None, :] - 2 * a @ b.T
    return float(np.sqrt(np.maximum(d2.min(axis=1), 0) / HORIZON).mean())


def toy_config(fast: bool = False) -> Config:
    """The toy's preset: a small U-Net; ``fast`` shrinks training for CI."""
    return Config(
        unet=UnetConfig(down_dims=(32, 64), diffusion_step_embed_dim=64),
        scheduler=SchedulerConfig(num_train_timesteps=100, sampler="ddim", num_inference_steps=10),
        horizon=HorizonConfig(n_obs_steps=1, horizon=HORIZON, n_action_steps=HORIZON),
        train=TrainConfig(batch_size=128, lr=2e-3, warmup_steps=50, num_steps=400 if fast else 1500),
        name="toy-fast" if fast else "toy")


@dataclass
class ToyResult:
    model: ConditionalDiffusion          # the EMA weights
    obs_norm: MinMaxNormalizer
    act_norm: MinMaxNormalizer
    losses: list[float]
    seconds: float


class MLPRegressor(nn.Module):
    """Explicit policy: obs (B, 2) -> path (B, 16, 2), trained with MSE."""

    def __init__(self, hidden: int = 256):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(2, hidden), nn.Mish(), nn.Linear(hidden, hidden), nn.Mish(),
                                 nn.Linear(hidden, HORIZON * 2))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs).reshape(-1, HORIZON, 2)


def _batches(n: int, batch: int, steps: int, gen: torch.Generator):
    for _ in range(steps):
        yield torch.randint(0, n, (batch,), generator=gen)


def train_diffusion(obs: np.ndarray, paths: np.ndarray, cfg: Config, progress: bool = False) -> ToyResult:
    """Fit a ConditionalDiffusion to (obs, paths); returns the EMA model and the loss curve."""
    gen = seed_everything(cfg.train.seed)
    obs_norm, act_norm = MinMaxNormalizer.fit(obs), MinMaxNormalizer.fit(paths)
    o = obs_norm.normalize(torch.as_tensor(obs))
    a = act_norm.normalize(torch.as_tensor(paths))
    model = ConditionalDiffusion(2, o.shape[1], cfg.horizon.horizon, cfg.unet, cfg.scheduler)
    opt = make_optimizer(model.parameters(), cfg.train)
    sched = make_lr_schedule(opt, cfg.train.warmup_steps, cfg.train.num_steps)
    ema = EMA(model, power=cfg.train.ema_power, max_value=cfg.train.ema_max_decay)
    losses = []
    t0 = time.perf_counter()
    it = _batches(len(o), cfg.train.batch_size, cfg.train.num_steps, gen)
    if progress:
        from tqdm.auto import tqdm
        it = tqdm(it, total=cfg.train.num_steps, desc="toy diffusion")
    for idx in it:
        loss = model.compute_loss(a[idx], o[idx], generator=gen)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sched.step()
        ema.update(model)
        losses.append(loss.item())
    return ToyResult(ema.model, obs_norm, act_norm, losses, time.perf_counter() - t0)


def train_regressor(obs: np.ndarray, paths: np.ndarray, steps: int = 1000, seed: int = 0) -> MLPRegressor:
    """Fit the explicit MSE baseline."""
    gen = seed_everything(seed)
    model = MLPRegressor()
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    o, a = torch.as_tensor(obs), torch.as_tensor(paths)
    for idx in _batches(len(o), 256, steps, gen):
        loss = nn.functional.mse_loss(model(o[idx]), a[idx])
        opt.zero_grad()
        loss.backward()
        opt.step()
    return model.eval()


def sample_paths(result: ToyResult, obs: np.ndarray, seed: int = 0, return_path: bool = False, **kw):
    """Sample one path per row of obs (N, 2) -> (N, 16, 2) in world units (and the denoising path)."""
    gen = torch.Generator().manual_seed(seed)
    cond = result.obs_norm.normalize(torch.as_tensor(obs, dtype=torch.float32))
    out = result.model.sample(cond, generator=gen, return_path=return_path, **kw)
    if return_path:
        x, path = out
        return result.act_norm.unnormalize(x).numpy(), result.act_norm.unnormalize(path).numpy()
    return result.act_norm.unnormalize(out).numpy()


def sample_single_steps(result: ToyResult, obs: np.ndarray, seed: int = 0, **kw) -> np.ndarray:
    """A policy that commits to one waypoint at a time: waypoint i comes from its own fresh sample.

    For each row of obs, draw 16 independent chunks and keep waypoint i of chunk i. At a bimodal
    observation each waypoint picks a side on its own, so the path zig-zags between the modes.
    """
    n = len(obs)
    chunks = sample_paths(result, np.repeat(obs, HORIZON, axis=0), seed=seed, **kw).reshape(n, HORIZON, HORIZON, 2)
    return chunks[:, np.arange(HORIZON), np.arange(HORIZON)]


def plot_paths(ax, paths: np.ndarray, title: str = "", color: str | None = None, alpha: float = 0.3,
               max_paths: int = 100):
    """Draw paths (N, 16, 2) around the obstacle on a matplotlib Axes, coloured by mode unless given."""
    import matplotlib.patches as mpatches
    ax.add_patch(mpatches.Circle((0, 0), RADIUS, color="0.6", zorder=0))
    labels = classify(paths)
    colours = {-1: "tab:blue", 1: "tab:orange", 0: "tab:red"}
    for p, c in zip(paths[:max_paths], labels[:max_paths]):
        ax.plot(p[:, 0], p[:, 1], "-", color=color or colours[int(c)], alpha=alpha, lw=1)
    ax.plot([0], [1], "g*", ms=12)
    ax.set_xlim(-1.2, 1.2)
    ax.set_ylim(-1.15, 1.15)
    ax.set_aspect("equal")
    s = mode_shares(paths)
    ax.set_title(f"{title}\nleft {s['left']:.0%}  right {s['right']:.0%}  hit {s['gap']:.0%}", fontsize=9)
    ax.set_xticks([])
    ax.set_yticks([])
