"""Conditional action diffusion: a denoising network and a scheduler, on plain tensors.

This is the part of Diffusion Policy that knows nothing of robots or cameras. Given a condition
vector (observation features) it learns p(A | cond) over action chunks A of shape (T_p, D_a),
and samples from it by iterative denoising. The toy notebook uses it directly; the robot policy
puts an observation encoder and normalizers in front of it.

Shapes::

    action  (B, T_p, D_a)   normalised to about [-1, 1]
    cond    (B, D_cond)

Training (the loss the summer report quotes, DDPM Eq. 14)::

    k ~ U{0..K-1},  eps ~ N(0, I),  A_k = sqrt(abar_k) A_0 + sqrt(1 - abar_k) eps
    L = || eps - eps_theta(A_k, k, cond) ||^2

Sampling: A_K ~ N(0, I), then ``A_{k-1} = scheduler.step(eps_theta(A_k, k, cond), k, A_k)``.

With ``objective="flow"`` the same network learns a velocity instead (flow matching, :mod:`dp_lab.core.flow`)::

    t ~ U[0, 1),  A_t = t A_0 + (1 - t) eps,  L = || (A_0 - eps) - v_theta(A_t, (1 - t) * time_scale, cond) ||^2

and sampling integrates dA/dt = v_theta from A ~ N(0, I) at t = 0 to t = 1 (Euler or Heun, N steps).

The network eps_theta is the CNN (``backbone="unet"``, :class:`~dp_lab.nets.unet1d.ConditionalUnet1D`,
conditioned through FiLM on the flat cond) or the transformer (``backbone="transformer"``,
:class:`~dp_lab.nets.transformer.TransformerForDiffusion`, which reads cond as T_o tokens of
D_cond / T_o features each). Both take and return the same shapes, so nothing else changes.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from ..config import BACKBONES, OBJECTIVES, FlowConfig, SchedulerConfig, TransformerConfig, UnetConfig
from ..core.flow import FLOW_INTEGRATORS, flow_path, flow_target, flow_times, integrate
from ..nets.transformer import TransformerForDiffusion
from ..nets.unet1d import ConditionalUnet1D
from ..core.schedulers import TIMESTEP_SPACINGS, DDPMScheduler, make_scheduler, randn

__all__ = ["ConditionalDiffusion"]


class ConditionalDiffusion(nn.Module):
    def __init__(self, action_dim: int, cond_dim: int, horizon: int,
                 unet: UnetConfig = UnetConfig(), scheduler: SchedulerConfig = SchedulerConfig(),
                 backbone: str = "unet", transformer: TransformerConfig = TransformerConfig(), n_obs_steps: int = 1,
                 objective: str = "epsilon", flow: FlowConfig = FlowConfig()):
        super().__init__()
        if objective not in OBJECTIVES:
            raise ValueError(f"objective {objective!r} is not one of {OBJECTIVES}")
        self.action_dim, self.cond_dim, self.horizon = action_dim, cond_dim, horizon
        self.scheduler_config, self.objective, self.flow_config = scheduler, objective, flow
        self.backbone, self.transformer_config = backbone, transformer
        if backbone == "unet":
            self.net = ConditionalUnet1D(
                input_dim=action_dim, global_cond_dim=cond_dim,
                diffusion_step_embed_dim=unet.diffusion_step_embed_dim, down_dims=unet.down_dims,
                kernel_size=unet.kernel_size, n_groups=unet.n_groups, cond_predict_scale=unet.cond_predict_scale)
            self.net.check_horizon(horizon)
        elif backbone == "transformer":
            if cond_dim % n_obs_steps:
                raise ValueError(f"transformer backbone: cond of {cond_dim} features is not T_o={n_obs_steps} "
                                 "equal steps")
            self.net = TransformerForDiffusion(action_dim, action_dim, horizon, n_obs_steps, cond_dim // n_obs_steps,
                                               **transformer.net_kwargs())
        else:
            raise ValueError(f"backbone {backbone!r} is not one of {BACKBONES}")
        self.noise_scheduler = DDPMScheduler(**scheduler.scheduler_kwargs())

    def inference_settings(self, sampler: str | None = None, num_inference_steps: int | None = None) -> tuple[str, int]:
        """(sampler, steps) a sample draws with, from the arguments or the config; refused in one line if
        the sampler is not one of this objective's."""
        cfg = self.flow_config if self.objective == "flow" else self.scheduler_config
        sampler = sampler or (cfg.integrator if self.objective == "flow" else cfg.sampler)
        known = FLOW_INTEGRATORS if self.objective == "flow" else ("ddpm", "ddim")
        if sampler not in known:
            raise ValueError(f"sampler {sampler!r} does not sample the {self.objective} objective; choose one of {known}")
        steps = int(num_inference_steps or cfg.num_inference_steps)
        most = 100_000 if self.objective == "flow" else self.scheduler_config.num_train_timesteps
        if not 1 <= steps <= most:
            raise ValueError(f"num_inference_steps must be in [1, {most}] for this policy, got {steps}")
        return sampler, steps

    def spacing(self, timestep_spacing: str | None = None) -> str | None:
        """The DDPM/DDIM step spacing a sample uses (None for a flow policy); refused in one line if unknown."""
        if self.objective == "flow":
            if timestep_spacing is not None:
                raise ValueError("timestep_spacing is DDPM's and DDIM's; a flow policy's steps are always equal")
            return None
        spacing = timestep_spacing or self.scheduler_config.timestep_spacing
        if spacing not in TIMESTEP_SPACINGS:
            raise ValueError(f"timestep_spacing {spacing!r} is not one of {TIMESTEP_SPACINGS}")
        return spacing

    def optim_groups(self, weight_decay: float) -> list[dict]:
        """AdamW parameter groups: the U-Net decays all its weights by ``weight_decay``; the transformer
        uses its own decay on its Linear and attention weights, and none on the rest (the paper's)."""
        if self.backbone == "transformer":
            return self.net.optim_groups(self.transformer_config.weight_decay)
        return [{"params": list(self.parameters()), "weight_decay": weight_decay}]

    def _check(self, action: torch.Tensor | None, cond: torch.Tensor) -> None:
        if cond.ndim != 2 or cond.shape[1] != self.cond_dim:
            raise ValueError(f"cond must be (B, {self.cond_dim}), got {tuple(cond.shape)}")
        if action is not None and (action.shape[1:] != (self.horizon, self.action_dim)
                                   or action.shape[0] != cond.shape[0]):
            raise ValueError(f"action must be (B={cond.shape[0]}, T_p={self.horizon}, D_a={self.action_dim}), "
                             f"got {tuple(action.shape)}")

    def compute_loss(self, action: torch.Tensor, cond: torch.Tensor, noise: torch.Tensor | None = None,
                     timesteps: torch.Tensor | None = None, generator: torch.Generator | None = None) -> torch.Tensor:
        """The denoising loss for a batch; ``noise`` and ``timesteps`` may be injected for tests (for
        ``objective="flow"``, timesteps are the path's t in [0, 1])."""
        self._check(action, cond)
        b = action.shape[0]
        if noise is None:
            noise = randn(action.shape, generator, like=action)
        if self.objective == "flow":
            t = flow_times(b, generator, like=action) if timesteps is None else timesteps.to(action.device)
            pred = self.net(flow_path(action, noise, t), (1 - t) * self.flow_config.time_scale, cond)
            return F.mse_loss(pred.float(), flow_target(action, noise).float())
        if timesteps is None:   # drawn where the generator lives, like the noise (see schedulers.randn)
            timesteps = torch.randint(0, self.noise_scheduler.num_train_timesteps, (b,), generator=generator,
                                      device=generator.device if generator is not None else action.device)
            timesteps = timesteps.to(action.device)
        noisy = self.noise_scheduler.add_noise(action, noise, timesteps)
        pred = self.net(noisy, timesteps, cond)
        target = self.noise_scheduler.training_target(action, noise, timesteps)
        return F.mse_loss(pred.float(), target.float())   # in fp32 even under bf16 autocast

    @torch.no_grad()
    def sample(self, cond: torch.Tensor, sampler: str | None = None, num_inference_steps: int | None = None,
               eta: float | None = None, generator: torch.Generator | None = None,
               noise: torch.Tensor | None = None, return_path: bool = False, timestep_spacing: str | None = None):
        """Draw action chunks (B, T_p, D_a) for cond (B, D_cond).

        ``sampler`` ("ddpm" or "ddim"; for the flow objective "euler" or "heun"), ``num_inference_steps``
        ``eta`` and ``timestep_spacing`` (DDPM's and DDIM's) default to the SchedulerConfig's, or the FlowConfig's.
        With ``return_path=True`` it also returns the (steps + 1, B, T_p, D_a) path of the samples,
        from pure noise to the result.
        """
        self._check(None, cond)
        sampler, steps = self.inference_settings(sampler, num_inference_steps)
        spacing = self.spacing(timestep_spacing)
        shape = (cond.shape[0], self.horizon, self.action_dim)
        x = noise if noise is not None else randn(shape, generator, like=cond)
        if self.objective == "flow":
            scale = self.flow_config.time_scale
            out = integrate(lambda a, t: self.net(a, (1 - t) * scale, cond), x, steps, sampler, return_path)
            if not self.flow_config.clip_sample:
                return out
            return (out[0].clamp(-1, 1), out[1]) if return_path else out.clamp(-1, 1)
        cfg = self.scheduler_config
        eta = cfg.eta if eta is None else eta
        sched = make_scheduler(sampler, **(cfg.scheduler_kwargs() | {"timestep_spacing": spacing}))
        sched.set_timesteps(steps)
        path = [x]
        extra = {"eta": eta} if sampler == "ddim" else {}
        for t in sched.timesteps.tolist():
            eps = self.net(x, torch.full((shape[0],), t, device=cond.device), cond)
            x = sched.step(eps, t, x, generator=generator, **extra).prev_sample
            if return_path:
                path.append(x)
        return (x, torch.stack(path)) if return_path else x
