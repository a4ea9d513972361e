"""DiffusionPolicy: observations in, action chunks out (Chi et al. 2023; the CNN or the transformer).

    obs {key: (B, T_o, ...)}  --normalise low-dim / encode images-->  cond (B, T_o * D_feat)
    cond --ConditionalDiffusion (U-Net or transformer; DDPM/DDIM or flow)-->  normalised chunk (B, T_p, D_a)  --unnormalise-->
    action_pred (B, T_p, D_a);  action = action_pred[:, T_o - 1 : T_o - 1 + T_a]

The executed actions start at the last observed step (index T_o - 1 of the window), as in the
training windows (see ``dp_lab.data.sampler``). Low-dim obs and actions are min-max normalised to
[-1, 1] with statistics fitted on the training episodes and stored in the checkpoint. Images stay
uint8 until the encoder.

The policy holds no rollout state: the observation history lives in ``dp_lab.sim.rollout``.

A privileged pretraining run (``cfg.privileged.targets``, :mod:`dp_lab.training.privileged`) builds
the same encoders with a linear head on them, and its loss is the state it must read from the cameras::

    images {camera: (B, T_o, H, W, 3)} --encoders--> (B, T_o, cameras * D_img) --state_head--> normalised targets
"""

from __future__ import annotations

import torch
from torch import nn

from ..config import ABSOLUTE_ROT_DIMS, Config
from .diffusion import ConditionalDiffusion
from ..nets.vision import ImageEncoder
from ..core.normalize import MinMaxNormalizer
from ..core.schedulers import randn

__all__ = ["DiffusionPolicy"]


class DiffusionPolicy(nn.Module):
    """Args: cfg, the run's Config; shapes, {"action": D_a, <lowdim key>: D, <image key>: [H, W, 3]}."""

    def __init__(self, cfg: Config, shapes: dict[str, int | list[int]]):
        super().__init__()
        self.cfg = cfg
        self.shapes = {k: (list(v) if isinstance(v, (list, tuple)) else int(v)) for k, v in shapes.items()}
        self.targets = cfg.privileged.targets
        missing = [k for k in ("action",) + cfg.obs.keys + self.targets if k not in self.shapes]
        if missing:
            raise ValueError(f"DiffusionPolicy: no shape for {missing}; shapes has {sorted(self.shapes)}")
        self.n_obs_steps = cfg.horizon.n_obs_steps
        self.n_action_steps = cfg.horizon.n_action_steps
        self.horizon = cfg.horizon.horizon
        self.obs_keys = cfg.obs.keys
        self.action_dim = int(self.shapes["action"])
        self.normalizers = nn.ModuleDict({k: MinMaxNormalizer(int(self.shapes[k]))
                                          for k in ("action",) + cfg.lowdim_read})
        self.image_encoders = nn.ModuleDict({
            k: ImageEncoder(cfg.obs.crop_size, cfg.obs.image_channels, cfg.obs.num_keypoints,
                            cfg.obs.image_feature_dim) for k in cfg.obs.image_keys})
        feat = sum(int(self.shapes[k]) for k in cfg.obs.lowdim_keys) + cfg.obs.image_feature_dim * len(cfg.obs.image_keys)
        self.diffusion = ConditionalDiffusion(self.action_dim, feat * self.n_obs_steps, self.horizon,
                                              cfg.unet, cfg.scheduler, backbone=cfg.model.backbone,
                                              transformer=cfg.transformer, n_obs_steps=self.n_obs_steps,
                                              objective=cfg.model.objective, flow=cfg.flow)
        if self.targets:   # the denoising network stays as built, and out of training (no gradient, no EMA average)
            self.state_head = nn.Linear(cfg.obs.image_feature_dim * len(cfg.obs.image_keys),
                                        sum(int(self.shapes[k]) for k in self.targets))
            self.diffusion.requires_grad_(False)

    def optim_groups(self, weight_decay: float) -> list[dict]:
        """AdamW groups. The U-Net policy: one group, every parameter in module order (as before the
        transformer came, so older checkpoints' optimiser states still resume). The transformer: its
        two groups (ConditionalDiffusion.optim_groups), then the rest, the image encoders, with
        ``weight_decay`` (TrainConfig.weight_decay, the reference's obs-encoder decay)."""
        if self.cfg.model.backbone == "unet":
            return [{"params": list(self.parameters()), "weight_decay": weight_decay}]
        groups = self.diffusion.optim_groups(weight_decay)
        grouped = {id(p) for g in groups for p in g["params"]}
        rest = [p for p in self.parameters() if id(p) not in grouped]
        return groups + ([{"params": rest, "weight_decay": weight_decay}] if rest else [])

    # -- normalisation ---------------------------------------------------------------------
    def fit_normalizers(self, data: dict) -> None:
        """Fit the action and low-dim normalizers from arrays {key: (N, D)} of training data ("action"
        holds the actions of ``cfg.data.action_space``; an absolute action's rotation 6D passes through)."""
        absolute = self.cfg.data.action_space == "absolute"
        for k in self.normalizers:
            if k not in data:
                raise ValueError(f"fit_normalizers: no data for {k!r}")
            fitted = MinMaxNormalizer.fit(data[k], identity_dims=ABSOLUTE_ROT_DIMS if absolute and k == "action"
                                          else None)
            if fitted.dim != self.normalizers[k].dim:
                raise ValueError(f"fit_normalizers: {k!r} has {fitted.dim} dims, the policy expects "
                                 f"{self.normalizers[k].dim}")
            self.normalizers[k].load_state_dict(fitted.state_dict())

    def _check_obs(self, obs: dict) -> None:
        for k in self.obs_keys:
            if k not in obs:
                raise ValueError(f"observation has no {k!r} (it has {sorted(obs)}); the policy was trained on "
                                 f"{list(self.obs_keys)}")
            x = obs[k]
            want = self.shapes[k]
            got = list(x.shape[2:])
            if (isinstance(want, int) and got != [want]) or (isinstance(want, list) and got != want):
                raise ValueError(f"observation {k!r} has per-step shape {got}, the policy was trained on {want}")
            if x.shape[1] != self.n_obs_steps:
                raise ValueError(f"observation {k!r} has {x.shape[1]} steps, the policy needs T_o={self.n_obs_steps}")

    def encode_obs(self, obs: dict, generator: torch.Generator | None = None) -> torch.Tensor:
        """obs {key: (B, T_o, ...)} -> cond (B, T_o * D_feat)."""
        self._check_obs(obs)
        b, t = obs[self.obs_keys[0]].shape[:2]
        parts = [self.normalizers[k].normalize(obs[k].float()) for k in self.cfg.obs.lowdim_keys]
        for k, enc in self.image_encoders.items():
            x = obs[k]
            parts.append(enc(x.reshape(b * t, *x.shape[2:]), generator=generator).reshape(b, t, -1))
        return torch.cat(parts, dim=-1).reshape(b, -1)

    # -- training --------------------------------------------------------------------------
    def compute_loss(self, batch: dict, generator: torch.Generator | None = None,
                     teacher: "DiffusionPolicy | None" = None) -> torch.Tensor:
        """batch = {"obs": {key: (B, T_o, ...)}, "action": (B, T_p, D_a)} -> the denoising loss.

        With a ``teacher`` (reflow, :mod:`dp_lab.training.teacher`) the demo's actions are replaced by
        the teacher's chunk for the same observation from the same noise, so the flow learns the
        teacher's noise-to-chunk map, a coupling whose straight paths cross less than the demos'."""
        if self.targets:
            return self.state_loss(batch["obs"], generator=generator)
        action = batch["action"]
        if action.shape[1:] != (self.horizon, self.action_dim):
            raise ValueError(f"batch action is {tuple(action.shape)}, the policy predicts (B, {self.horizon}, "
                             f"{self.action_dim})")
        cond = self.encode_obs(batch["obs"], generator=generator)
        noise = None
        if teacher is not None:
            noise = randn(action.shape, generator, like=action)
            action = teacher.predict_action(batch["obs"], noise=noise)["action_pred"].to(action.dtype)
        return self.diffusion.compute_loss(self.normalizers["action"].normalize(action), cond, noise=noise,
                                           generator=generator)

    def _read_state(self, obs: dict, generator: torch.Generator | None = None) -> torch.Tensor:
        """The state head on the camera images alone (no low-dim input): normalised targets (B, T_o, D)."""
        self._check_obs(obs)
        b, t = obs[self.obs_keys[0]].shape[:2]
        feats = [enc(obs[k].reshape(b * t, *obs[k].shape[2:]), generator=generator).reshape(b, t, -1)
                 for k, enc in self.image_encoders.items()]
        return self.state_head(torch.cat(feats, dim=-1))

    def state_loss(self, obs: dict, generator: torch.Generator | None = None) -> torch.Tensor:
        """A pretraining run's loss: the MSE of the normalised targets at every observed step."""
        want = torch.cat([self.normalizers[k].normalize(obs[k].float()) for k in self.targets], dim=-1)
        return nn.functional.mse_loss(self._read_state(obs, generator), want)

    @torch.no_grad()
    def predict_state(self, obs: dict) -> dict[str, torch.Tensor]:
        """A pretraining run's reading of the state from the cameras: {target: (B, T_o, d)}, in the
        simulator's units. (A policy built on its encoders never calls this: its head stays behind.)"""
        if not self.targets:
            raise ValueError("predict_state needs a privileged pretraining run (privileged.targets); this is a policy")
        device = next(self.parameters()).device
        pred = self._read_state({k: torch.as_tensor(v).to(device) for k, v in obs.items()})
        out, i = {}, 0
        for k in self.targets:
            d = int(self.shapes[k])
            out[k], i = self.normalizers[k].unnormalize(pred[..., i:i + d]), i + d
        return out

    forward = compute_loss  # DistributedDataParallel wraps forward()

    # -- inference -------------------------------------------------------------------------
    def configure_inference(self, sampler: str | None = None, num_inference_steps: int | None = None,
                            n_action_steps: int | None = None, timestep_spacing: str | None = None) -> "DiffusionPolicy":
        """Change how the policy samples and acts at evaluation (training is unaffected); a setting it
        can't use is refused before any is changed."""
        self.diffusion.inference_settings(sampler, num_inference_steps)   # a sampler of another objective: refused
        spacing = self.diffusion.spacing(timestep_spacing) if timestep_spacing is not None else None
        if n_action_steps is not None:
            limit = self.horizon - self.n_obs_steps + 1
            if not 1 <= n_action_steps <= limit:
                raise ValueError(f"n_action_steps T_a={n_action_steps} must be in [1, T_p - T_o + 1 = {limit}]")
            self.n_action_steps = int(n_action_steps)
        if sampler is not None:
            self._sampler = sampler
        if num_inference_steps is not None:
            self._inference_steps = int(num_inference_steps)
        if spacing is not None:
            self._spacing = spacing
        return self

    def inference_settings(self) -> tuple[str, int]:
        """(sampler, steps) the policy samples with now: configure_inference's, else its config's."""
        return self.diffusion.inference_settings(getattr(self, "_sampler", None), getattr(self, "_inference_steps", None))

    def reset(self) -> None:
        """No state to clear: the rollout keeps the observation history."""

    @torch.no_grad()
    def predict_action(self, obs: dict, generator: torch.Generator | None = None, sampler: str | None = None,
                       num_inference_steps: int | None = None, noise: torch.Tensor | None = None,
                       timestep_spacing: str | None = None) -> dict[str, torch.Tensor]:
        """obs {key: (B, T_o, ...)} -> {"action": (B, T_a, D_a), "action_pred": (B, T_p, D_a)}, env units.
        ``noise`` (B, T_p, D_a): the starting noise, in place of a draw."""
        if self.targets:
            raise ValueError(f"this is a privileged pretraining run (it predicts {list(self.targets)}), not a policy: "
                             "train a policy on its encoders with --set privileged.encoders=<its checkpoint>")
        device = next(self.parameters()).device
        obs = {k: torch.as_tensor(v).to(device) for k, v in obs.items()}
        cond = self.encode_obs(obs)
        chunk = self.diffusion.sample(cond, sampler=sampler or getattr(self, "_sampler", None),
                                      num_inference_steps=num_inference_steps or getattr(self, "_inference_steps", None),
                                      generator=generator, noise=noise,
                                      timestep_spacing=timestep_spacing or getattr(self, "_spacing", None))
        action_pred = self.normalizers["action"].unnormalize(chunk)
        start = self.n_obs_steps - 1
        return {"action": action_pred[:, start:start + self.n_action_steps], "action_pred": action_pred}
