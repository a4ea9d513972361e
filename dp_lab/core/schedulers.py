"""Noise schedulers for diffusion: DDPM (Ho et al. 2020) and DDIM (Song et al. 2021).

A scheduler knows nothing of the network. It holds the noise schedule and does three things:

* ``add_noise(x0, noise, k)``   forward process q(x_k | x_0), used in training;
* ``set_timesteps(n)``          pick the n steps of the reverse process;
* ``step(model_output, k, x_k)`` one reverse step x_k -> x_{k-1} (or to the previous chosen step).

The denoising loop is written where it is used (``DiffusionPolicy.predict_action``, the toy), as in
diffusers. Argument names and defaults follow diffusers' ``DDPMScheduler`` and ``DDIMScheduler``
("leading" timestep spacing by default, as the reference uses, or "trailing"; ``steps_offset=0``),
and the tests check every trajectory against them.

Spacing matters at few steps. "Leading" picks k = 0, r, 2r, ... (r = K // n): its one step of
DDIM-1 is taken at k = 0, where the network reads its input as a nearly clean chunk, so from pure
noise it returns that noise, clipped. "Trailing" picks K - 1, K - 1 - r, ... (rounded, for r = K / n): DDIM-1
starts at k = K - 1 and returns the network's estimate of the chunk from noise alone (Lin et al.
2024, "Common diffusion noise schedules and sample steps are flawed"), though with the cosine
schedule abar_{K-1} is near 0 and that estimate divides the network's error by sqrt(abar_{K-1}).
As in diffusers, DDIM steps from k to k - K // n even where the trailing steps are not K // n apart
(n not dividing K); DDPM steps to the next chosen step.

Notation: beta_k the noise schedule, alpha_k = 1 - beta_k, abar_k = prod_{s<=k} alpha_s.
Equation numbers refer to the DDPM paper (arXiv 2006.11239) unless marked DDIM (arXiv 2010.02502).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch

__all__ = ["DDPMScheduler", "DDIMScheduler", "SchedulerOutput", "make_betas", "make_scheduler"]

BETA_SCHEDULES = ("linear", "squaredcos_cap_v2")
PREDICTION_TYPES = ("epsilon", "sample", "v_prediction")
TIMESTEP_SPACINGS = ("leading", "trailing")


class SchedulerOutput(NamedTuple):
    prev_sample: torch.Tensor           # x_{k-1}, same shape as the sample
    pred_original_sample: torch.Tensor  # the model's current estimate of x_0


def make_betas(num_train_timesteps: int, beta_schedule: str = "squaredcos_cap_v2",
               beta_start: float = 1e-4, beta_end: float = 2e-2) -> torch.Tensor:
    """beta_1..beta_K as a float32 tensor of shape (K,)."""
    if num_train_timesteps < 1:
        raise ValueError(f"num_train_timesteps must be >= 1, got {num_train_timesteps}")
    if beta_schedule == "linear":
        # DDPM Sec. 4: betas rise linearly from beta_start to beta_end.
        return torch.linspace(beta_start, beta_end, num_train_timesteps, dtype=torch.float32)
    if beta_schedule == "squaredcos_cap_v2":
        # Improved DDPM (Nichol & Dhariwal 2021), Eq. 17: abar(t) = cos^2(((t/K + s)/(1 + s)) * pi/2),
        # s = 0.008, and beta_k = 1 - abar(k/K) / abar((k-1)/K), capped at 0.999.
        def abar(t: float) -> float:
            return math.cos((t + 0.008) / 1.008 * math.pi / 2) ** 2
        n = num_train_timesteps
        betas = [min(1 - abar((i + 1) / n) / abar(i / n), 0.999) for i in range(n)]
        return torch.tensor(betas, dtype=torch.float32)
    raise ValueError(f"unknown beta_schedule {beta_schedule!r}; choose one of {BETA_SCHEDULES}")


def randn(shape, generator: torch.Generator | None, like: torch.Tensor) -> torch.Tensor:
    """Gaussian noise of ``shape`` with ``like``'s dtype and device, drawn on ``generator``'s device.

    A seeded CPU generator then gives the same noise whether the model runs on the CPU or a GPU
    (torch refuses a CPU generator for a CUDA draw); on the CPU this is plain ``torch.randn``.
    """
    device = generator.device if generator is not None else like.device
    return torch.randn(shape, generator=generator, dtype=like.dtype, device=device).to(like.device)


class _Scheduler:
    def __init__(self, num_train_timesteps: int = 100, beta_start: float = 1e-4, beta_end: float = 2e-2,
                 beta_schedule: str = "squaredcos_cap_v2", prediction_type: str = "epsilon",
                 clip_sample: bool = True, clip_sample_range: float = 1.0, timestep_spacing: str = "leading"):
        if prediction_type not in PREDICTION_TYPES:
            raise ValueError(f"unknown prediction_type {prediction_type!r}; choose one of {PREDICTION_TYPES}")
        if timestep_spacing not in TIMESTEP_SPACINGS:
            raise ValueError(f"unknown timestep_spacing {timestep_spacing!r}; choose one of {TIMESTEP_SPACINGS}")
        self.timestep_spacing = timestep_spacing
        if clip_sample_range <= 0:
            raise ValueError(f"clip_sample_range must be positive, got {clip_sample_range}")
        self.num_train_timesteps = num_train_timesteps
        self.prediction_type = prediction_type
        self.clip_sample = clip_sample
        self.clip_sample_range = clip_sample_range
        self.betas = make_betas(num_train_timesteps, beta_schedule, beta_start, beta_end)
        self.alphas = 1.0 - self.betas
        self.alphas_cumprod = torch.cumprod(self.alphas, dim=0)  # abar_k, (K,)
        self.num_inference_steps = num_train_timesteps
        self.timesteps = torch.arange(num_train_timesteps - 1, -1, -1)

    # -- forward process -------------------------------------------------------------------
    def add_noise(self, original_samples: torch.Tensor, noise: torch.Tensor,
                  timesteps: torch.Tensor) -> torch.Tensor:
        """Eq. 4: x_k = sqrt(abar_k) x_0 + sqrt(1 - abar_k) eps.  x_0, eps: (B, ...), k: (B,)."""
        abar = self.alphas_cumprod.to(original_samples.device, original_samples.dtype)[timesteps]
        shape = (-1,) + (1,) * (original_samples.ndim - 1)
        return abar.sqrt().reshape(shape) * original_samples + (1 - abar).sqrt().reshape(shape) * noise

    def get_velocity(self, sample: torch.Tensor, noise: torch.Tensor, timesteps: torch.Tensor) -> torch.Tensor:
        """v = sqrt(abar_k) eps - sqrt(1 - abar_k) x_0 (Salimans & Ho 2022), the v_prediction target."""
        abar = self.alphas_cumprod.to(sample.device, sample.dtype)[timesteps]
        shape = (-1,) + (1,) * (sample.ndim - 1)
        return abar.sqrt().reshape(shape) * noise - (1 - abar).sqrt().reshape(shape) * sample

    def training_target(self, original_samples: torch.Tensor, noise: torch.Tensor,
                        timesteps: torch.Tensor) -> torch.Tensor:
        """What the network learns to output for this prediction_type (Eq. 14 for epsilon)."""
        if self.prediction_type == "epsilon":
            return noise
        if self.prediction_type == "sample":
            return original_samples
        return self.get_velocity(original_samples, noise, timesteps)

    # -- reverse process -------------------------------------------------------------------
    def set_timesteps(self, num_inference_steps: int) -> None:
        """Choose ``num_inference_steps`` evenly spaced steps, high to low, with the scheduler's spacing."""
        if not 1 <= num_inference_steps <= self.num_train_timesteps:
            raise ValueError(f"num_inference_steps must be in [1, {self.num_train_timesteps}], "
                             f"got {num_inference_steps}")
        self.num_inference_steps = num_inference_steps
        if self.timestep_spacing == "trailing":   # K - 1 down, by K / n, rounded (as diffusers)
            import numpy as np
            ratio = self.num_train_timesteps / num_inference_steps
            steps = np.round(np.arange(self.num_train_timesteps, 0, -ratio)).astype(np.int64) - 1
            # where K / n rounds down in floating point, arange gives one more, a step at -1 (diffusers
            # takes it: n = 29, 31, 58, 62, 97 at K = 100); n steps are n steps
            self.timesteps = torch.from_numpy(steps[:num_inference_steps])
            return
        ratio = self.num_train_timesteps // num_inference_steps
        self.timesteps = torch.arange(num_inference_steps - 1, -1, -1) * ratio

    def previous_timestep(self, t: int) -> int:
        return t - self.num_train_timesteps // self.num_inference_steps

    def _pred_x0_eps(self, model_output: torch.Tensor, sample: torch.Tensor, abar_t: torch.Tensor):
        """Estimate x_0 and eps from the model output (inverting Eq. 4)."""
        beta_t = 1 - abar_t
        if self.prediction_type == "epsilon":
            x0 = (sample - beta_t ** 0.5 * model_output) / abar_t ** 0.5  # Eq. 15
            eps = model_output
        elif self.prediction_type == "sample":
            x0 = model_output
            eps = (sample - abar_t ** 0.5 * x0) / beta_t ** 0.5
        else:  # v_prediction
            x0 = abar_t ** 0.5 * sample - beta_t ** 0.5 * model_output
            eps = abar_t ** 0.5 * model_output + beta_t ** 0.5 * sample
        return x0, eps

    def _noise_like(self, x: torch.Tensor, generator: torch.Generator | None,
                    noise: torch.Tensor | None) -> torch.Tensor:
        if noise is not None:
            if noise.shape != x.shape:
                raise ValueError(f"noise must have the sample's shape {tuple(x.shape)}, got {tuple(noise.shape)}")
            return noise
        return randn(x.shape, generator, like=x)

    def _abar(self, t: int, final: torch.Tensor) -> torch.Tensor:
        return self.alphas_cumprod[t] if t >= 0 else final


class DDPMScheduler(_Scheduler):
    """Ancestral DDPM sampling with the ``fixed_small`` variance sigma_k^2 = beta~_k (Eq. 7).

    ``step`` takes an optional ``generator`` or explicit ``noise`` for the ancestral noise z.
    With fewer inference steps than training steps it jumps between the chosen steps, using the
    same posterior with abar of the two steps (as diffusers does).
    """

    def __init__(self, *args, variance_type: str = "fixed_small", **kwargs):
        super().__init__(*args, **kwargs)
        if variance_type not in ("fixed_small", "fixed_small_log", "fixed_large"):
            raise ValueError(f"unknown variance_type {variance_type!r}")
        self.variance_type = variance_type

    def previous_timestep(self, t: int) -> int:
        """The next chosen step below ``t`` (-1 after the last), as diffusers' DDPM: with "trailing"
        spacing the chosen steps are not always K // n apart (DDIM still steps by K // n, as diffusers')."""
        chosen = self.timesteps.tolist()
        if t not in chosen:
            return super().previous_timestep(t)
        i = chosen.index(t)
        return chosen[i + 1] if i + 1 < len(chosen) else -1

    def step(self, model_output: torch.Tensor, timestep: int | torch.Tensor, sample: torch.Tensor,
             generator: torch.Generator | None = None, noise: torch.Tensor | None = None) -> SchedulerOutput:
        t = int(timestep)
        prev_t = self.previous_timestep(t)
        one = torch.tensor(1.0)
        # 1. abar_t, abar_{t-1}, and the step's own alpha and beta
        abar_t = self.alphas_cumprod[t]
        abar_prev = self._abar(prev_t, one)
        beta_prod_t, beta_prod_prev = 1 - abar_t, 1 - abar_prev
        alpha_t = abar_t / abar_prev
        beta_t = 1 - alpha_t
        # 2. x_0 from the model output (Eq. 15)
        x0, _ = self._pred_x0_eps(model_output, sample, abar_t)
        # 3. keep x_0 inside the data range
        if self.clip_sample:
            x0 = x0.clamp(-self.clip_sample_range, self.clip_sample_range)
        # 4. posterior mean of q(x_{t-1} | x_t, x_0), Eq. 7:
        #    mu~ = sqrt(abar_{t-1}) beta_t / (1 - abar_t) x_0 + sqrt(alpha_t) (1 - abar_{t-1}) / (1 - abar_t) x_t
        x0_coeff = abar_prev ** 0.5 * beta_t / beta_prod_t
        xt_coeff = alpha_t ** 0.5 * beta_prod_prev / beta_prod_t
        prev = x0_coeff * x0 + xt_coeff * sample
        # 5. add sigma_t z, with sigma_t^2 = beta~_t = (1 - abar_{t-1}) / (1 - abar_t) beta_t (Eq. 7), not at t = 0
        if t > 0:
            z = self._noise_like(model_output, generator, noise)
            var = (beta_prod_prev / beta_prod_t * beta_t).clamp(min=1e-20)
            if self.variance_type == "fixed_small":
                prev = prev + var ** 0.5 * z
            elif self.variance_type == "fixed_small_log":
                prev = prev + torch.exp(0.5 * torch.log(var)) * z
            else:  # fixed_large: sigma_t^2 = beta_t
                prev = prev + beta_t ** 0.5 * z
        return SchedulerOutput(prev, x0)


class DDIMScheduler(_Scheduler):
    """DDIM sampling (DDIM Eq. 12), deterministic at ``eta=0``, DDPM-like at ``eta=1``.

    ``set_alpha_to_one`` uses abar = 1 for the step after the last, as diffusion_policy does.
    """

    def __init__(self, *args, set_alpha_to_one: bool = True, **kwargs):
        super().__init__(*args, **kwargs)
        self.final_alpha_cumprod = torch.tensor(1.0) if set_alpha_to_one else self.alphas_cumprod[0]

    def step(self, model_output: torch.Tensor, timestep: int | torch.Tensor, sample: torch.Tensor,
             eta: float = 0.0, generator: torch.Generator | None = None,
             noise: torch.Tensor | None = None, use_clipped_model_output: bool = False) -> SchedulerOutput:
        t = int(timestep)
        prev_t = self.previous_timestep(t)
        # 1. abar at this step and the previous chosen step
        abar_t = self.alphas_cumprod[t]
        abar_prev = self._abar(prev_t, self.final_alpha_cumprod)
        beta_prod_t = 1 - abar_t
        # 2. predicted x_0 and eps ("predicted x_0" term of DDIM Eq. 12)
        x0, eps = self._pred_x0_eps(model_output, sample, abar_t)
        # 3. clip x_0
        if self.clip_sample:
            x0 = x0.clamp(-self.clip_sample_range, self.clip_sample_range)
        # 4. sigma_t(eta) = eta * sqrt((1 - abar_prev) / (1 - abar_t)) * sqrt(1 - abar_t / abar_prev)  (DDIM Eq. 16)
        variance = (1 - abar_prev) / beta_prod_t * (1 - abar_t / abar_prev)
        std = eta * variance ** 0.5
        if use_clipped_model_output:  # re-derive eps from the clipped x_0
            eps = (sample - abar_t ** 0.5 * x0) / beta_prod_t ** 0.5
        # 5. "direction pointing to x_t": sqrt(1 - abar_prev - sigma_t^2) eps   (DDIM Eq. 12)
        direction = (1 - abar_prev - std ** 2) ** 0.5 * eps
        # 6. x_prev = sqrt(abar_prev) x_0 + direction (+ sigma_t z)
        prev = abar_prev ** 0.5 * x0 + direction
        if eta > 0:
            prev = prev + std * self._noise_like(model_output, generator, noise)
        return SchedulerOutput(prev, x0)


def make_scheduler(kind: str, **kwargs) -> DDPMScheduler | DDIMScheduler:
    """``make_scheduler("ddim", num_train_timesteps=100)``; kind is "ddpm" or "ddim"."""
    kinds = {"ddpm": DDPMScheduler, "ddim": DDIMScheduler}
    if kind not in kinds:
        raise ValueError(f"unknown scheduler {kind!r}; choose 'ddpm' or 'ddim'")
    return kinds[kind](**kwargs)
