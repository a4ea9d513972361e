"""A 2D multimodal task: go around an obstacle, on either side.

The agent starts at (x0, -1) with x0 ~ U(-0.2, 0.2) and must reach (0, 1). A round obstacle of
radius ``RADIUS`` sits at the origin. Demonstrations pass it on the left or on the right with
equal probability, whatever x0 is, so one observation has two valid action sequences.

* observation: the start point (2,)
* action:      a path of T_p = 16 waypoints, (16, 2)

An MSE regressor learns the *mean* path, which runs straight through the obstacle. A diffusion
model learns the distribution and samples one side or the other.

A second, closed-loop variant (:func:`replan_demos`, :func:`closed_loop`) observes the *current*
position instead of the start, predicts the next 16 waypoints from there, executes a few and
re-plans, as a receding-horizon robot policy does.

Over 300 lines: notebook 01's whole task (demos, the two models, their training, sampling and
plots) on one page, so a reader of the notebook can follow every call into it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from ..config import Config, HorizonConfig, SchedulerConfig, TrainConfig, UnetConfig
from ..policy.diffusion import ConditionalDiffusion
from ..core.ema import EMA
from ..core.normalize import MinMaxNormalizer
from ..training.optim import make_lr_schedule, make_optimizer, seed_everything

__all__ = ["RADIUS", "HORIZON", "make_demos", "classify", "mode_shares", "side_switches",
           "nearest_demo_distance", "ideal_path_error", "MLPRegressor", "ToyResult", "train_diffusion",
           "train_regressor", "sample_paths", "sample_single_steps", "fixed_noise_sides", "replan_demos",
           "closed_loop", "toy_config", "plot_paths", "draw_unet"]

RADIUS = 0.35      # obstacle radius, centred at the origin
HORIZON = 16       # waypoints per path
BULGE = 0.75       # how far the demos swing sideways at the middle
MIDDLE = slice(4, 12)  # waypoints beside the obstacle


def make_demos(n: int, seed: int = 0, noise: float = 0.02,
               left_share: float = 0.5) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """n demos: obs (n, 2), paths (n, 16, 2), side (n,) with -1 = left, +1 = right.

    Each demo goes left with probability ``left_share`` (0.5: the balanced task of the notebook).
    """
    if not 0.0 <= left_share <= 1.0:
        raise ValueError(f"left_share is a probability, got {left_share}")
    rng = np.random.default_rng(seed)
    x0 = rng.uniform(-0.2, 0.2, n)
    # the balanced draw is kept as it was, so seed 0 gives the same demos as before left_share existed
    side = rng.choice([-1.0, 1.0], n) if left_share == 0.5 else \
        rng.choice([-1.0, 1.0], n, p=[left_share, 1 - left_share])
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


def ideal_path_error(paths: np.ndarray, obs: np.ndarray) -> float:
    """Mean RMS distance from each path (N, 16, 2) to the noise-free demo from its start obs (N, 2),
    on the side the path chose. Unlike :func:`nearest_demo_distance` it checks the start too, so it
    measures how well the model follows its condition."""
    paths, s = np.asarray(paths), np.linspace(0.0, 1.0, HORIZON)
    side = np.sign(paths[:, MIDDLE, 0].mean(axis=1))
    x = np.asarray(obs)[:, :1] * (1 - s) + side[:, None] * BULGE * np.sin(np.pi * s)
    ideal = np.stack([x, np.broadcast_to(-1 + 2 * s, x.shape)], axis=-1)
    return float(np.sqrt(((paths - ideal) ** 2).sum(-1).mean(1)).mean())


def toy_config(fast: bool = False, horizon: int = HORIZON) -> Config:
    """The toy's preset: a small U-Net; ``fast`` shrinks training for CI. ``horizon`` is T_p (16 for
    whole paths; the notebook's closed-loop variant predicts 4 waypoints ahead)."""
    return Config(
        unet=UnetConfig(down_dims=(32, 64), diffusion_step_embed_dim=64),
        scheduler=SchedulerConfig(num_train_timesteps=100, sampler="ddim", num_inference_steps=10),
        horizon=HorizonConfig(n_obs_steps=1, horizon=horizon, n_action_steps=horizon),
        train=TrainConfig(batch_size=128, lr=2e-3, warmup_steps=50, num_steps=400 if fast else 1000),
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


def train_diffusion(obs: np.ndarray, paths: np.ndarray, cfg: Config, progress: bool = False,
                    teacher: ToyResult | None = None, teacher_steps: dict | None = None, pairs: int = 4096) -> ToyResult:
    """Fit a ConditionalDiffusion to (obs, paths), with ``cfg.model.objective`` (DDPM's noise or flow
    matching's velocity); returns the EMA model and the loss curve. With a ``teacher`` (reflow, notebook
    08) the model learns the teacher's couplings instead: one draw of noise for each of ``pairs``
    starts (the demos' starts, cycled), the teacher's path from each (``teacher_steps``, sample kwargs,
    default DDIM-10), made once before training as Liu et al.'s reflow does; it starts from the
    teacher's weights."""
    gen = seed_everything(cfg.train.seed)
    obs_norm, act_norm = MinMaxNormalizer.fit(obs), MinMaxNormalizer.fit(paths)
    if teacher is not None:
        obs_norm, act_norm = teacher.obs_norm, teacher.act_norm
    o = obs_norm.normalize(torch.as_tensor(obs))
    a = act_norm.normalize(torch.as_tensor(paths))
    model = ConditionalDiffusion(2, o.shape[1], cfg.horizon.horizon, cfg.unet, cfg.scheduler,
                                 backbone=cfg.model.backbone, transformer=cfg.transformer,
                                 n_obs_steps=cfg.horizon.n_obs_steps, objective=cfg.model.objective, flow=cfg.flow)
    noise, t0 = None, time.perf_counter()   # a student's seconds count the making of its couplings
    if teacher is not None:   # the couplings, made once: (start, noise) -> the teacher's path
        if cfg.model.objective != "flow" or teacher.model.horizon != model.horizon:
            raise ValueError("a reflow student is a flow (model.objective=flow) of its teacher's horizon")
        steps = teacher_steps or {"sampler": "ddim" if teacher.model.objective == "epsilon" else "euler",
                                  "num_inference_steps": 10, "eta": 0.0}
        model.net.load_state_dict(teacher.model.net.state_dict())
        o = o[torch.arange(pairs) % len(o)]
        noise = torch.randn(pairs, *a.shape[1:], generator=gen)
        a = torch.cat([teacher.model.sample(o[i:i + 1024], noise=noise[i:i + 1024], **steps)
                       for i in range(0, pairs, 1024)])
    opt = make_optimizer(model.optim_groups(cfg.train.weight_decay), cfg.train)
    sched = make_lr_schedule(opt, cfg.train.warmup_steps, cfg.train.num_steps)
    ema = EMA(model, power=cfg.train.ema_power, max_value=cfg.train.ema_max_decay)
    losses = []
    it = _batches(len(o), cfg.train.batch_size, cfg.train.num_steps, gen)
    if progress:
        from tqdm.auto import tqdm
        it = tqdm(it, total=cfg.train.num_steps, desc="toy diffusion")
    for idx in it:
        loss = model.compute_loss(a[idx], o[idx], noise=None if noise is None else noise[idx], generator=gen)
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
    """The open-loop worst case for single steps: waypoint i comes from its own independent sample.

    For each row of obs, draw 16 independent chunks, all for the start observation, and keep waypoint
    i of chunk i. Nothing is observed on the way (for a policy that re-plans, see :func:`closed_loop`).
    At a bimodal observation each waypoint picks a side on its own, so the path zig-zags between the modes.
    """
    n = len(obs)
    chunks = sample_paths(result, np.repeat(obs, HORIZON, axis=0), seed=seed, **kw).reshape(n, HORIZON, HORIZON, 2)
    return chunks[:, np.arange(HORIZON), np.arange(HORIZON)]


def fixed_noise_sides(result: ToyResult, obs: np.ndarray, n_starts: int = 10, n_runs: int = 20,
                      seed: int = 0, **kw) -> np.ndarray:
    """Where samples that share their starting noise A^K land: (n_starts, n_runs) of -1 / 0 / +1.

    Draws ``n_starts`` A^K and runs the sampler ``n_runs`` times from each, at one observation
    ``obs`` (2,). Each run gets its own noise for the steps (DDPM, or DDIM with eta > 0); DDIM with
    eta = 0 uses none, so every row is constant.
    """
    gen = torch.Generator().manual_seed(seed)
    a_k = torch.randn(n_starts, HORIZON, 2, generator=gen).repeat_interleave(n_runs, dim=0)
    cond = result.obs_norm.normalize(torch.as_tensor(np.tile(obs, (len(a_k), 1)), dtype=torch.float32))
    x = result.model.sample(cond, noise=a_k, generator=gen, **kw)
    return classify(result.act_norm.unnormalize(x).numpy()).reshape(n_starts, n_runs)


def replan_demos(paths: np.ndarray, horizon: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """The closed-loop variant's training pairs: obs = the position at waypoint i (N * 15, 2), action =
    the next ``horizon`` waypoints i+1 .. i+horizon (N * 15, horizon, 2), padded past the goal by
    repeating it (as the sequence sampler pads at an episode's end)."""
    padded = np.concatenate([paths, np.repeat(paths[:, -1:], horizon, axis=1)], axis=1)
    obs = paths[:, :-1].reshape(-1, 2)
    chunks = np.stack([padded[:, i + 1:i + 1 + horizon] for i in range(HORIZON - 1)], axis=1)
    return obs, chunks.reshape(-1, horizon, 2)


def closed_loop(result: ToyResult, starts: np.ndarray, n_action_steps: int = 1, seed: int = 0,
                **kw) -> np.ndarray:
    """Drive a :func:`replan_demos` model from starts (N, 2): sample a chunk at the current position,
    execute its first ``n_action_steps`` waypoints, re-plan; returns the executed paths (N, 16, 2)."""
    if not 1 <= n_action_steps <= result.model.horizon:
        raise ValueError(f"n_action_steps must be in [1, T_p={result.model.horizon}], got {n_action_steps}")
    executed = [np.asarray(starts, dtype=np.float32)]
    while len(executed) < HORIZON:
        chunk = sample_paths(result, executed[-1], seed=seed + len(executed), **kw)
        executed.extend(chunk[:, i] for i in range(min(n_action_steps, HORIZON - len(executed))))
    return np.stack(executed, axis=1)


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


def draw_unet(ax, net, horizon: int = HORIZON):
    """Draw a ConditionalUnet1D as a U on a matplotlib Axes: down path, mid, up path, skips, FiLM.

    Channels and lengths are read from ``net``, so the figure is of the network that was built.
    """
    from matplotlib.patches import FancyBboxPatch

    def box(x, y, text, fc, w=2.3):
        ax.add_patch(FancyBboxPatch((x - w / 2, y - 0.32), w, 0.64, boxstyle="round,pad=0.04", fc=fc, ec="0.3"))
        ax.text(x, y, text, ha="center", va="center", fontsize=7)

    def arrow(a, b, **kw):
        ax.annotate("", b, a, arrowprops=dict(arrowstyle="->", color=kw.pop("color", "0.2"), **kw))

    def chans(level):  # (in, out) channels of a level's first residual block
        conv = level[0].blocks[0].block[0]
        return conv.in_channels, conv.out_channels

    n, film = len(net.down_modules), []
    box(0, 1.3, f"noisy $A^k$ (B, {horizon}, {net.input_dim})", "white")
    arrow((0, 0.95), (0, 0.4))
    for i, level in enumerate(net.down_modules):          # down path: left column, one row per level
        c_in, c_out = chans(level)
        box(0, -1.4 * i, f"2 ResBlocks {c_in}->{c_out}\nlength {horizon >> i}", "#cfe2f3")
        film.append((0, -1.4 * i))
        if i < n - 1:
            arrow((0, -1.4 * i - 0.36), (0, -1.4 * (i + 1) + 0.36))
            ax.text(0.1, -1.4 * i - 0.7, "conv, stride 2", fontsize=6)
    mid_y, mid_c = -1.4 * n, net.mid_modules[0].out_channels
    box(2.5, mid_y, f"mid: 2 ResBlocks {mid_c}->{mid_c}\nlength {horizon >> (n - 1)}", "#d9ead3")
    film.append((2.5, mid_y))
    arrow((0, -1.4 * (n - 1) - 0.36), (1.3, mid_y))
    prev = (2.5 + 1.2, mid_y)
    for j, level in enumerate(net.up_modules):            # up path: right column, skip from the same row
        row = n - 1 - j
        c_in, c_out = chans(level)
        box(5, -1.4 * row, f"concat skip, 2 ResBlocks\n{c_in}->{c_out}, length {horizon >> row}", "#fce5cd")
        film.append((5, -1.4 * row))
        arrow(prev, (5, -1.4 * row - 0.36))
        arrow((1.15, -1.4 * row), (3.85, -1.4 * row), color="tab:purple", ls="--")
        ax.text(2.5, -1.4 * row + 0.08, "skip", color="tab:purple", fontsize=6, ha="center")
        prev = (5, -1.4 * row + 0.36)
        ax.text(5.1, -1.4 * row + 0.62, "transposed conv, x2", fontsize=6)
    ax.plot([1.15, 3.85], [0, 0], ":", color="0.6")
    ax.text(2.5, 0.08, "first skip: not used (as in the reference)", color="0.5", fontsize=6, ha="center")
    box(5, 0, "final conv block\n+ 1x1 conv", "#fce5cd")
    arrow(prev, (5, -0.36))
    box(5, 1.3, f"predicted noise (B, {horizon}, {net.input_dim})", "white")
    arrow((5, 0.36), (5, 0.95))
    cond_dim = net.mid_modules[0].cond_encoder[1].in_features
    box(2.5, 2.6, f"condition [step embedding of k, obs] ({cond_dim})\nper block: Linear -> FiLM "
        + ("scale and bias" if net.mid_modules[0].cond_predict_scale else "bias only"), "#fff2cc", w=4.4)
    for x, y in film:  # the condition enters every residual block
        dx = 0.4 if x < 2.5 else -0.4 if x > 2.5 else 0
        arrow((2.5, 2.25), (x + dx, y + 0.34), color="goldenrod", lw=0.6, alpha=0.7)
    ax.set_xlim(-1.5, 6.5)
    ax.set_ylim(-1.4 * n - 0.7, 3.1)
    ax.axis("off")
