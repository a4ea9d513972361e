"""Flow matching on straight paths (rectified flow: Liu et al. 2022; Lipman et al. 2022), on plain tensors.

The second objective of the course (notebook 08), beside DDPM's noise prediction (:mod:`.schedulers`).
Where DDPM learns to undo a noising chain of K small steps, flow matching learns one velocity field
that carries noise to data along straight lines:

    t ~ U[0, 1),  eps ~ N(0, I),  A_t = t A + (1 - t) eps          (the straight path, noise at t = 0)
    L = || v_theta(A_t, t, cond) - (A - eps) ||^2                   (its velocity, the same at every t)

Sampling integrates dA/dt = v_theta(A, t, cond) from A_0 ~ N(0, I) to t = 1 in N equal steps, by
Euler (one network call a step) or Heun (two a step, second order). If the learned field were exactly
straight, one Euler step would land on the data; the more the paths of different noises cross, the
more they bend, and the more steps they need (notebook 08 measures their straightness).

The networks keep their step embedding: they read ``(1 - t) * time_scale``, which counts down to the
data as DDPM's step k does, over the same 0-100 range with the default 100 (K = 100 steps), so a
student started from an epsilon teacher's weights reads its step the way the teacher did
(:class:`dp_lab.config.FlowConfig`).
"""

from __future__ import annotations

from typing import Callable

import torch

__all__ = ["FLOW_INTEGRATORS", "flow_path", "flow_target", "flow_times", "integrate", "straightness"]

FLOW_INTEGRATORS = ("euler", "heun")


def _per_sample(t: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    return t.to(like.dtype).reshape((-1,) + (1,) * (like.ndim - 1))


def flow_path(action: torch.Tensor, noise: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """A_t = t A + (1 - t) eps for a batch: action, noise (B, ...), t (B,) in [0, 1]."""
    if noise.shape != action.shape:
        raise ValueError(f"noise must have the action's shape {tuple(action.shape)}, got {tuple(noise.shape)}")
    t = _per_sample(t, action)
    return t * action + (1 - t) * noise


def flow_target(action: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
    """d A_t / dt = A - eps: what the network learns to output."""
    return action - noise


def flow_times(batch: int, generator: torch.Generator | None, like: torch.Tensor) -> torch.Tensor:
    """t ~ U[0, 1) for each sample, drawn on ``generator``'s device (as :func:`.schedulers.randn`)."""
    device = generator.device if generator is not None else like.device
    return torch.rand(batch, generator=generator, device=device).to(like.device)


def integrate(velocity: Callable[[torch.Tensor, torch.Tensor], torch.Tensor], x: torch.Tensor, steps: int,
              method: str = "euler", return_path: bool = False):
    """Integrate dx/dt = velocity(x, t) from t = 0 (``x``, the noise) to t = 1 in ``steps`` equal steps.

    ``velocity`` takes x (B, ...) and t (B,) and returns a tensor like x. Euler calls it ``steps``
    times; Heun (the explicit trapezoid rule) ``2 * steps`` times. With ``return_path`` it also
    returns the (steps + 1, B, ...) states, from the noise to the result.
    """
    if method not in FLOW_INTEGRATORS:
        raise ValueError(f"unknown flow integrator {method!r}; choose one of {FLOW_INTEGRATORS}")
    if not isinstance(steps, int) or steps < 1:
        raise ValueError(f"steps must be a whole number >= 1, got {steps!r}")
    dt = 1.0 / steps
    path = [x]
    for i in range(steps):
        t = torch.full((x.shape[0],), i * dt, device=x.device)
        v = velocity(x, t)
        if method == "euler":
            x = x + dt * v
        else:
            guess = x + dt * v
            x = x + dt / 2 * (v + velocity(guess, t + dt))
        if return_path:
            path.append(x)
    return (x, torch.stack(path)) if return_path else x


def straightness(path: torch.Tensor) -> torch.Tensor:
    """Length over chord of each sample's path (steps + 1, B, ...) -> (B,): 1 for a straight line, more
    the more it bends. Any sampler's path (``return_path=True``) can be measured, DDPM's and DDIM's too."""
    if path.ndim < 2 or path.shape[0] < 2:
        raise ValueError(f"a path needs (steps + 1 >= 2, B, ...) states, got {tuple(path.shape)}")
    flat = path.reshape(path.shape[0], path.shape[1], -1).double()
    length = (flat[1:] - flat[:-1]).norm(dim=-1).sum(0)
    return length / (flat[-1] - flat[0]).norm(dim=-1).clamp_min(1e-12)
