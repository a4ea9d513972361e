"""Typed configs: one design for the whole course, checked when parsed.

A run is described by one :class:`Config` made of these parts:

* :class:`ModelConfig`     which denoising network (the CNN ``"unet"`` or the transformer) and objective;
* :class:`UnetConfig`      the ConditionalUnet1D's size;
* :class:`TransformerConfig` the TransformerForDiffusion's size, dropout and weight decay;
* :class:`SchedulerConfig` the noise schedule and how to sample at evaluation (objective "epsilon");
* :class:`FlowConfig`      flow matching's time scale and integrator (objective "flow");
* :class:`TeacherConfig`   a trained policy whose noise-to-chunk map a flow student learns (reflow);
* :class:`PrivilegedConfig` the image encoders taught the simulator's state first, then the policy on them;
* :class:`HorizonConfig`   T_o, T_p, T_a (see the timeline below);
* :class:`TrainConfig`     the optimiser, EMA and loop settings;
* :class:`ObsConfig`       which observations the policy sees, and its image encoder;
* :class:`DataConfig`      the task and how the dataset is split and loaded.

Every field has a one-line meaning, every part validates itself in ``__post_init__`` and raises a
``ValueError`` that names the field: first its type, from the annotation (an int field refuses 2.5
and ``true``, a list of keys refuses a bare string), then its range, with a sane cap on every size.
Configs read from ``--set`` (:func:`~dp_lab.config.overrides.with_overrides`) and from checkpoints go through the same checks.
``Config.to_dict()`` gives plain data (what checkpoints store) and ``Config.from_dict`` reads it back;
``replace(cfg, train=...)`` adjusts one. The named recipes are in :mod:`dp_lab.config.presets`.
Over 300 lines: the eleven parts of a run, each field with its meaning and its range, on one page.

The horizons, at time step t (``o`` observed, ``a`` executed, ``p`` predicted)::

    t:        t-1  t   t+1 ...                        t+14
    obs:      |o|  |o|                                        T_o = 2 observations
    executed:      |a| |a| |a| |a| |a| |a| |a| |a|            T_a = 8 actions, then re-plan
    predicted:|p|  |p| |p| |p| |p| |p| |p| |p| |p| ... |p|    T_p = 16 actions
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass, field, fields, replace
from typing import Any

from ..core.flow import FLOW_INTEGRATORS
from ..core.schedulers import BETA_SCHEDULES, PREDICTION_TYPES, TIMESTEP_SPACINGS
from .checks import at_most, check_types, require

__all__ = ["ModelConfig", "TransformerConfig", "UnetConfig", "SchedulerConfig", "FlowConfig", "TeacherConfig",
           "HorizonConfig", "TrainConfig", "ObsConfig", "DataConfig", "Config", "BACKBONES", "OBJECTIVES",
           "ACTION_SPACES", "ABSOLUTE_ROT_DIMS", "replace"]


BACKBONES = ("unet", "transformer")
# What the network learns: "epsilon", DDPM's noising chain (SchedulerConfig; its prediction_type may
# also be "sample" or "v_prediction"), or "flow", a velocity on straight paths (FlowConfig, dp_lab.core.flow).
OBJECTIVES = ("epsilon", "flow")
# What the policy's actions command (DataConfig.action_space), and where a replay buffer keeps them:
#   "delta":    the env's own recorded action, buffer key "action": robosuite's OSC deltas (7,) [dx, dy,
#               dz, dax, day, daz, gripper] in [-1, 1]; Push-T's target position (2,) in px;
#   "absolute": OSC goals (10,) [x, y, z, rotation 6D (6), gripper] in the robot base frame, buffer key
#               "action_abs" (written by states-to-obs, see dp_lab.sim.absolute). The rotation 6D
#               entries (ABSOLUTE_ROT_DIMS) already lie in [-1, 1] and are left unnormalised, as the
#               reference does: stretching their small range to [-1, 1] would only magnify noise.
ACTION_SPACES = {"delta": "action", "absolute": "action_abs"}
ABSOLUTE_ROT_DIMS = (3, 9)


@dataclass(frozen=True)
class ModelConfig:
    backbone: str = "unet"     # the denoising network: "unet" (ConditionalUnet1D) or "transformer" (DP-T)
    objective: str = "epsilon"  # "epsilon" (DDPM, SchedulerConfig) or "flow" (flow matching, FlowConfig);
                                # checkpoints from before it read as "epsilon"

    def __post_init__(self):
        check_types(self)
        require(self.backbone in BACKBONES, "ModelConfig.backbone", f"{self.backbone!r} is not one of {BACKBONES}")
        require(self.objective in OBJECTIVES, "ModelConfig.objective", f"{self.objective!r} is not one of {OBJECTIVES}")


@dataclass(frozen=True)
class TransformerConfig:
    """TransformerForDiffusion (DP-T). Defaults are the paper's network (8,972,295 parameters at D_a = 7,
    T_p = 16, T_o = 2, 38 obs features a step)."""
    n_layer: int = 8               # decoder layers
    n_head: int = 4                # attention heads
    n_emb: int = 256               # token width
    p_drop_emb: float = 0.0        # dropout on the token embeddings
    p_drop_attn: float = 0.3       # dropout in attention and the MLPs
    causal_attn: bool = True       # action token t sees tokens <= t, and observations up to t
    n_cond_layers: int = 0         # 0: an MLP over the condition tokens; > 0: a transformer encoder
    weight_decay: float = 1e-3     # AdamW decay of its Linear and attention weights (the paper's);
                                   # its biases, LayerNorms and position embeddings never decay

    def __post_init__(self):
        check_types(self)
        at_most(self, {"n_layer": 64, "n_head": 64, "n_emb": 8192, "n_cond_layers": 64, "weight_decay": 10.0})
        for name in ("n_layer", "n_head", "n_emb"):
            require(getattr(self, name) >= 1, f"TransformerConfig.{name}", "must be >= 1")
        require(self.n_emb % self.n_head == 0, "TransformerConfig.n_emb",
                 f"{self.n_emb} must be divisible by n_head={self.n_head}")
        for name in ("p_drop_emb", "p_drop_attn"):
            require(0 <= getattr(self, name) < 1, f"TransformerConfig.{name}", "must be in [0, 1)")
        require(self.n_cond_layers >= 0, "TransformerConfig.n_cond_layers", "must be >= 0")
        require(self.weight_decay >= 0, "TransformerConfig.weight_decay", "must be >= 0")

    def net_kwargs(self) -> dict:
        return dict(n_layer=self.n_layer, n_head=self.n_head, n_emb=self.n_emb, p_drop_emb=self.p_drop_emb,
                    p_drop_attn=self.p_drop_attn, causal_attn=self.causal_attn, n_cond_layers=self.n_cond_layers)


@dataclass(frozen=True)
class UnetConfig:
    down_dims: tuple[int, ...] = (64, 128, 256)  # channels per U-Net level (the paper: 256, 512, 1024)
    kernel_size: int = 5                          # temporal kernel of every conv block
    n_groups: int = 8                             # GroupNorm groups
    diffusion_step_embed_dim: int = 256           # size of the sinusoidal step embedding
    cond_predict_scale: bool = True               # FiLM with scale and bias (True) or bias only

    def __post_init__(self):
        check_types(self)
        at_most(self, {"down_dims": 8192, "kernel_size": 63, "n_groups": 1024, "diffusion_step_embed_dim": 8192})
        require(1 <= len(self.down_dims) <= 8, "UnetConfig.down_dims", "needs 1 to 8 levels")
        require(self.n_groups >= 1, "UnetConfig.n_groups", "must be >= 1")
        for d in self.down_dims:
            require(d > 0 and d % self.n_groups == 0, "UnetConfig.down_dims",
                     f"{d} must be positive and divisible by n_groups={self.n_groups}")
        require(self.kernel_size % 2 == 1, "UnetConfig.kernel_size", f"must be odd, got {self.kernel_size}")
        require(self.diffusion_step_embed_dim % 2 == 0 and self.diffusion_step_embed_dim > 0,
                 "UnetConfig.diffusion_step_embed_dim", "must be a positive even number")


@dataclass(frozen=True)
class SchedulerConfig:
    num_train_timesteps: int = 100             # K, diffusion steps in training
    beta_schedule: str = "squaredcos_cap_v2"   # "linear" or "squaredcos_cap_v2"
    prediction_type: str = "epsilon"           # what the network predicts: "epsilon", "sample", "v_prediction"
    clip_sample: bool = True                   # clip the x_0 estimate to +-clip_sample_range
    clip_sample_range: float = 1.0             # data are normalised to [-1, 1]
    sampler: str = "ddim"                      # "ddpm" or "ddim" at evaluation
    num_inference_steps: int = 10              # reverse steps at evaluation
    eta: float = 0.0                           # DDIM noise (0 = deterministic)
    timestep_spacing: str = "leading"          # the steps n < K take: "leading" 0, r, 2r, ... (the reference's)
                                               # or "trailing" K-1, K-1-r, ... (dp_lab.core.schedulers)

    def __post_init__(self):
        check_types(self)
        at_most(self, {"num_train_timesteps": 100_000, "eta": 10.0})
        require(self.num_train_timesteps >= 1, "SchedulerConfig.num_train_timesteps", "must be >= 1")
        require(self.clip_sample_range > 0, "SchedulerConfig.clip_sample_range", "must be positive")
        require(self.beta_schedule in BETA_SCHEDULES, "SchedulerConfig.beta_schedule",
                 f"{self.beta_schedule!r} is not one of {BETA_SCHEDULES}")
        require(self.prediction_type in PREDICTION_TYPES, "SchedulerConfig.prediction_type",
                 f"{self.prediction_type!r} is not one of {PREDICTION_TYPES}")
        require(self.sampler in ("ddpm", "ddim"), "SchedulerConfig.sampler", f"{self.sampler!r} is not ddpm or ddim")
        require(1 <= self.num_inference_steps <= self.num_train_timesteps,
                 "SchedulerConfig.num_inference_steps", f"must be in [1, {self.num_train_timesteps}]")
        require(self.eta >= 0, "SchedulerConfig.eta", "must be >= 0")
        require(self.timestep_spacing in TIMESTEP_SPACINGS, "SchedulerConfig.timestep_spacing",
                f"{self.timestep_spacing!r} is not one of {TIMESTEP_SPACINGS}")

    def scheduler_kwargs(self) -> dict:
        return dict(num_train_timesteps=self.num_train_timesteps, beta_schedule=self.beta_schedule,
                    prediction_type=self.prediction_type, clip_sample=self.clip_sample,
                    clip_sample_range=self.clip_sample_range, timestep_spacing=self.timestep_spacing)


@dataclass(frozen=True)
class FlowConfig:
    time_scale: float = 100.0     # the network's step input is (1 - t) * time_scale: DDPM's k, 100 at noise, 0 at data
    integrator: str = "euler"     # "euler" (one network call a step) or "heun" (two) at evaluation
    num_inference_steps: int = 10  # integration steps at evaluation
    clip_sample: bool = True      # clip the sampled chunk to [-1, 1], the normalised data range

    def __post_init__(self):
        check_types(self)
        at_most(self, {"time_scale": 1e6, "num_inference_steps": 100_000})
        require(self.time_scale > 0, "FlowConfig.time_scale", "must be positive")
        require(self.integrator in FLOW_INTEGRATORS, "FlowConfig.integrator",
                f"{self.integrator!r} is not one of {FLOW_INTEGRATORS}")
        require(self.num_inference_steps >= 1, "FlowConfig.num_inference_steps", "must be >= 1")


@dataclass(frozen=True)
class TeacherConfig:
    checkpoint: str = ""          # a trained policy: the run (objective "flow") learns its couplings, reflow; "": none
    sampler: str = "ddim"         # how the teacher turns each noise into its chunk, deterministically:
                                  # "ddim" (at eta 0) for an epsilon teacher, "euler" or "heun" for a flow one
    num_inference_steps: int = 10  # the teacher's steps for each chunk
    init_from_teacher: bool = True  # start the student from the teacher's network weights (the same backbone)

    def __post_init__(self):
        check_types(self)
        at_most(self, {"num_inference_steps": 100_000})
        require(self.sampler in ("ddim", *FLOW_INTEGRATORS), "TeacherConfig.sampler",
                f"{self.sampler!r} is not a deterministic sampler: ddim, {', '.join(FLOW_INTEGRATORS)}")
        require(self.num_inference_steps >= 1, "TeacherConfig.num_inference_steps", "must be >= 1")


@dataclass(frozen=True)
class PrivilegedConfig:
    targets: tuple[str, ...] = ()  # low-dim keys the image encoders learn to predict from the cameras alone: a
                                   # pretraining run (its loss is their MSE), not a policy; (): a policy run
    encoders: str = ""             # a run's checkpoint (a pretraining run's, or any image policy's): this policy's
                                   # image encoders start from its EMA weights; "": from scratch
    freeze: bool = False           # keep those encoders fixed (cheaper steps); false: fine-tune them

    def __post_init__(self):
        check_types(self)
        require(not (self.targets and self.encoders), "PrivilegedConfig",
                "a pretraining run (targets) starts its encoders from scratch: set targets or encoders, not both")
        require(not self.freeze or bool(self.encoders), "PrivilegedConfig.freeze",
                "freezes encoders taken from a checkpoint: set privileged.encoders too")


@dataclass(frozen=True)
class HorizonConfig:
    n_obs_steps: int = 2       # T_o, observations the policy conditions on
    horizon: int = 16          # T_p, actions predicted per inference
    n_action_steps: int = 8    # T_a, actions executed before re-planning

    def __post_init__(self):
        check_types(self)
        at_most(self, {"n_obs_steps": 256, "horizon": 1024})
        require(self.n_obs_steps >= 1, "HorizonConfig.n_obs_steps", "T_o must be >= 1")
        require(self.horizon >= 1, "HorizonConfig.horizon", "T_p must be >= 1")
        require(1 <= self.n_action_steps <= self.horizon - self.n_obs_steps + 1, "HorizonConfig.n_action_steps",
                 f"T_a={self.n_action_steps} must be in [1, T_p - T_o + 1 = {self.horizon - self.n_obs_steps + 1}]")


@dataclass(frozen=True)
class TrainConfig:
    batch_size: int = 256              # samples per optimiser step (before accumulation)
    lr: float = 1e-3                   # peak AdamW learning rate (the paper's 1e-4 assumes thousands of epochs)
    weight_decay: float = 1e-6         # AdamW weight decay
    betas: tuple[float, float] = (0.95, 0.999)  # AdamW betas, as the reference
    warmup_steps: int = 100            # linear warm-up before the cosine decay
    num_steps: int = 1500              # optimiser steps in total
    grad_accum: int = 1                # micro-batches per optimiser step
    ema_power: float = 0.75            # EMA warm-up power
    ema_max_decay: float = 0.9999      # EMA decay cap
    val_every: int = 100               # steps between validation losses
    sample_every: int = 250            # steps between sampled-action MSE on a fixed training batch
    checkpoint_every: int = 500        # steps between checkpoints (and one at the end)
    snapshot_every: int = 0            # learning-curve snapshots (EMA weights) every N steps; 0: none (dp_lab.training.snapshots)
    snapshot_spacing: str = "linear"   # "linear": N, 2N, 3N, ...; "log": N, 2N, 4N, ...; and at the last step
    seed: int = 0                      # seeds torch, numpy and the data order
    precision: str = "auto"            # "fp32", "bf16" (autocast), "fp16" (CUDA), or "auto": bf16 where it is
                                       # faster (measured at start-up; dp_lab.training.precision), else fp32

    def __post_init__(self):
        check_types(self)
        require(self.precision in ("auto", "fp32", "bf16", "fp16"), "TrainConfig.precision",
                 f"{self.precision!r} is not auto, fp32, bf16 or fp16")
        require(self.snapshot_spacing in ("linear", "log"), "TrainConfig.snapshot_spacing",
                 f"{self.snapshot_spacing!r} is not linear or log")
        require(0 <= self.snapshot_every <= 100_000_000, "TrainConfig.snapshot_every", "must be in [0, 1e8] (0: none)")
        steps = 100_000_000
        at_most(self, {"batch_size": 65_536, "num_steps": steps, "grad_accum": 1024, "val_every": steps,
                        "sample_every": steps, "checkpoint_every": steps, "warmup_steps": steps, "lr": 10.0,
                        "ema_power": 10.0, "seed": 2**32 - 1, "weight_decay": 10.0})
        for name in ("batch_size", "num_steps", "grad_accum", "val_every", "sample_every", "checkpoint_every"):
            require(getattr(self, name) >= 1, f"TrainConfig.{name}", "must be >= 1")
        require(self.lr > 0, "TrainConfig.lr", "must be positive")
        require(self.weight_decay >= 0, "TrainConfig.weight_decay", "must be >= 0")
        require(all(0 <= b < 1 for b in self.betas), "TrainConfig.betas", f"must be in [0, 1), got {self.betas}")
        require(self.seed >= 0, "TrainConfig.seed", "must be >= 0")
        require(self.warmup_steps >= 0, "TrainConfig.warmup_steps", "must be >= 0")
        require(0 < self.ema_power, "TrainConfig.ema_power", "must be positive")
        require(0 <= self.ema_max_decay < 1, "TrainConfig.ema_max_decay", "must be in [0, 1)")


LIFT_LOWDIM = ("object", "robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos")
PROPRIO = ("robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos")
CAMERAS = ("agentview_image", "robot0_eye_in_hand_image")


@dataclass(frozen=True)
class ObsConfig:
    lowdim_keys: tuple[str, ...] = LIFT_LOWDIM  # low-dim obs keys, normalised and concatenated
    image_keys: tuple[str, ...] = ()            # camera keys (<camera>_image), one encoder each
    crop_size: int = 76                          # random crop in training, centre crop at evaluation
    image_channels: tuple[int, ...] = (16, 32, 64)  # encoder stem/stage channels
    num_keypoints: int = 32                      # spatial-softmax keypoints per camera
    image_feature_dim: int = 64                  # features per camera

    def __post_init__(self):
        check_types(self)
        at_most(self, {"crop_size": 1024, "image_channels": 4096, "num_keypoints": 4096, "image_feature_dim": 8192})
        for name in ("crop_size", "num_keypoints", "image_feature_dim"):
            require(getattr(self, name) >= 1, f"ObsConfig.{name}", "must be >= 1")
        require(all(c >= 1 for c in self.image_channels), "ObsConfig.image_channels", "must be >= 1")
        require(bool(self.lowdim_keys or self.image_keys), "ObsConfig", "needs at least one obs key")
        for k in self.image_keys:
            require(k.endswith("_image"), "ObsConfig.image_keys", f"{k!r} is not a <camera>_image key")
        require(self.crop_size > 0, "ObsConfig.crop_size", "must be positive")

    @property
    def keys(self) -> tuple[str, ...]:
        return self.lowdim_keys + self.image_keys


@dataclass(frozen=True)
class DataConfig:
    task: str = "Lift"           # robosuite task the data and evaluation use
    robot: str = "Panda"         # robosuite robot the data and evaluation use
    val_ratio: float = 0.1       # share of episodes held out for val_loss (the dataset's mask if it has one; 0: none)
    num_workers: int = 0         # DataLoader worker processes (spawned; zarr does not survive fork)
    # Training loads the image keys into RAM when their raw size, times one copy per process (each
    # torchrun rank on this machine and each DataLoader worker), is at most this many MiB (Lift's 100
    # demos with two 84 px cameras: 252 MiB). Larger datasets are read lazily from the zarr, frame by
    # frame. 0 always reads lazily. The results are the same.
    image_cache_mib: int = 2048
    max_episodes: int = 0        # train (and validate) on the buffer's first N episodes only; 0 = all
    action_space: str = "delta"  # "delta" (OSC deltas) or "absolute" (OSC goals): see ACTION_SPACES

    def __post_init__(self):
        check_types(self)
        require(self.action_space in ACTION_SPACES, "DataConfig.action_space",
                 f"{self.action_space!r} is not one of {tuple(ACTION_SPACES)}")
        at_most(self, {"num_workers": 64, "image_cache_mib": 1 << 20, "max_episodes": 10_000_000})
        require(self.max_episodes >= 0, "DataConfig.max_episodes", "must be >= 0 (0 = all episodes)")
        require(0 <= self.val_ratio < 1, "DataConfig.val_ratio", "must be in [0, 1)")
        require(self.num_workers >= 0, "DataConfig.num_workers", "must be >= 0")
        require(self.image_cache_mib >= 0, "DataConfig.image_cache_mib", "must be >= 0")

    @property
    def action_key(self) -> str:
        """The replay-buffer key the actions are read from: "action" or "action_abs"."""
        return ACTION_SPACES[self.action_space]


@dataclass(frozen=True)
class Config:
    model: ModelConfig = field(default_factory=ModelConfig)
    unet: UnetConfig = field(default_factory=UnetConfig)
    transformer: TransformerConfig = field(default_factory=TransformerConfig)
    scheduler: SchedulerConfig = field(default_factory=SchedulerConfig)
    flow: FlowConfig = field(default_factory=FlowConfig)
    teacher: TeacherConfig = field(default_factory=TeacherConfig)
    privileged: PrivilegedConfig = field(default_factory=PrivilegedConfig)
    horizon: HorizonConfig = field(default_factory=HorizonConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    obs: ObsConfig = field(default_factory=ObsConfig)
    data: DataConfig = field(default_factory=DataConfig)
    name: str = "custom"               # the preset it came from, for records

    def __post_init__(self):
        hints = typing.get_type_hints(type(self))
        for f in fields(self):
            if f.name != "name":
                require(isinstance(getattr(self, f.name), hints[f.name]), f"Config.{f.name}",
                         f"must be a {hints[f.name].__name__}, got {getattr(self, f.name)!r}")
        check_types(self)
        require(not self.teacher.checkpoint or self.model.objective == "flow", "Config.teacher",
                "a student learns its teacher's couplings as a flow: set model.objective=flow")
        pc = self.privileged
        require(not (pc.targets or pc.encoders) or bool(self.obs.image_keys), "Config.privileged",
                "needs image encoders: set obs.image_keys")
        require(not (pc.targets and self.teacher.checkpoint), "Config.privileged",
                "a pretraining run (privileged.targets) has no teacher")
        require(not (pc.encoders and self.teacher.checkpoint and self.teacher.init_from_teacher), "Config.privileged",
                "teacher.init_from_teacher would load the teacher's encoders over privileged.encoders: set it false")
        bad = [k for k in pc.targets if k in self.obs.image_keys or k in ACTION_SPACES.values()]
        require(not bad, "PrivilegedConfig.targets", f"{bad} are not low-dim state keys (images or actions)")

    @property
    def lowdim_read(self) -> tuple[str, ...]:
        """The low-dim keys a run reads and normalises: the observations' and a pretraining run's targets, once each."""
        return tuple(dict.fromkeys(self.obs.lowdim_keys + self.privileged.targets))

    @property
    def keys_read(self) -> tuple[str, ...]:
        """Every observation key a run reads from its buffer: ``obs.keys`` and a pretraining run's targets."""
        return tuple(dict.fromkeys(self.obs.keys + self.privileged.targets))

    def to_dict(self) -> dict[str, Any]:
        """Plain nested dict of str/int/float/bool/list, safe for ``torch.load(weights_only=True)``."""
        def plain(v):
            if isinstance(v, tuple):
                return [plain(x) for x in v]
            return v
        return {f.name: ({k: plain(v) for k, v in dataclasses.asdict(getattr(self, f.name)).items()}
                         if dataclasses.is_dataclass(getattr(self, f.name)) else getattr(self, f.name))
                for f in fields(self)}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "Config":
        parts = {"model": ModelConfig, "unet": UnetConfig, "transformer": TransformerConfig,
                 "scheduler": SchedulerConfig, "flow": FlowConfig, "teacher": TeacherConfig,
                 "privileged": PrivilegedConfig, "horizon": HorizonConfig, "train": TrainConfig,
                 "obs": ObsConfig, "data": DataConfig}
        kwargs = {}
        for key, value in d.items():
            if key in parts:
                require(isinstance(value, dict), f"Config.{key}", f"must be a mapping of fields, got {value!r}")
                known = {f.name for f in fields(parts[key])}
                unknown = set(value) - known
                if unknown:
                    raise ValueError(f"Config.{key}: unknown fields {sorted(unknown)}")
                kwargs[key] = parts[key](**value)
            elif key == "name":
                kwargs[key] = value
            else:
                raise ValueError(f"Config: unknown part {key!r}")
        return cls(**kwargs)
