"""Typed configs and named presets. One design for the whole course.

A run is described by one :class:`Config` made of these parts:

* :class:`ModelConfig`     which denoising network: the CNN (``"unet"``) or the transformer;
* :class:`UnetConfig`      the ConditionalUnet1D's size;
* :class:`TransformerConfig` the TransformerForDiffusion's size, dropout and weight decay;
* :class:`SchedulerConfig` the noise schedule and how to sample at evaluation;
* :class:`HorizonConfig`   T_o, T_p, T_a (see the timeline below);
* :class:`TrainConfig`     the optimiser, EMA and loop settings;
* :class:`ObsConfig`       which observations the policy sees, and its image encoder;
* :class:`DataConfig`      the task and how the dataset is split and loaded.

Every field has a one-line meaning, every part validates itself in ``__post_init__`` and raises a
``ValueError`` that names the field: first its type, from the annotation (an int field refuses 2.5
and ``true``, a list of keys refuses a bare string), then its range, with a sane cap on every size.
Configs read from ``--set`` and from checkpoints go through the same checks. ``Config.to_dict()`` gives plain data (what checkpoints
store) and ``Config.from_dict`` reads it back. Presets are named, CPU presets first:
``get_preset("cpu")``; ``replace(cfg, train=...)`` adjusts one.

The horizons, at time step t (``o`` observed, ``a`` executed, ``p`` predicted)::

    t:        t-1  t   t+1 ...                        t+14
    obs:      |o|  |o|                                        T_o = 2 observations
    executed:      |a| |a| |a| |a| |a| |a| |a| |a|            T_a = 8 actions, then re-plan
    predicted:|p|  |p| |p| |p| |p| |p| |p| |p| |p| ... |p|    T_p = 16 actions
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import typing
from dataclasses import dataclass, field, fields, replace
from typing import Any

from .schedulers import BETA_SCHEDULES, PREDICTION_TYPES

__all__ = ["ModelConfig", "TransformerConfig", "UnetConfig", "SchedulerConfig", "HorizonConfig", "TrainConfig",
           "ObsConfig", "DataConfig", "Config", "BACKBONES", "ACTION_SPACES", "ABSOLUTE_ROT_DIMS", "PRESETS", "get_preset", "with_overrides", "replace"]


def _require(cond: bool, name: str, msg: str) -> None:
    if not cond:
        raise ValueError(f"{name}: {msg}")


def _typed(value, hint, name: str):
    """``value`` checked against the annotation ``hint`` (bool, int, float, str, tuple[X, ...], tuple[X, Y])."""
    if hint is bool:
        _require(isinstance(value, bool), name, f"must be true or false, got {value!r}")
    elif hint is int:
        _require(isinstance(value, numbers.Integral) and not isinstance(value, bool), name,
                 f"must be a whole number, got {value!r}")
        value = int(value)
    elif hint is float:
        _require(isinstance(value, numbers.Real) and not isinstance(value, bool), name, f"must be a number, got {value!r}")
        value = float(value)
        _require(math.isfinite(value), name, f"must be finite, got {value!r}")
    elif hint is str:
        _require(isinstance(value, str), name, f"must be a string, got {value!r}")
    elif typing.get_origin(hint) is tuple:
        args = typing.get_args(hint)
        _require(isinstance(value, (list, tuple)), name, f"must be a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            args = (args[0],) * len(value)
        _require(len(args) == len(value), name, f"must have {len(args)} values, got {len(value)}")
        value = tuple(_typed(v, a, f"{name}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
    return value


def _check_types(obj) -> None:
    """Check (and normalise: lists to tuples, ints to floats) every field of dataclass ``obj``."""
    hints = typing.get_type_hints(type(obj))
    for f in fields(obj):
        name = f"{type(obj).__name__}.{f.name}"
        object.__setattr__(obj, f.name, _typed(getattr(obj, f.name), hints[f.name], name))


def _at_most(obj, caps: dict) -> None:
    """Refuse sizes over a sane cap: {field: cap}; for a tuple every value is capped."""
    for name, cap in caps.items():
        v = getattr(obj, name)
        for x in (v if isinstance(v, tuple) else (v,)):
            _require(x <= cap, f"{type(obj).__name__}.{name}", f"{x} is over the cap of {cap}")


BACKBONES = ("unet", "transformer")
# What the policy's actions command (DataConfig.action_space), and where a replay buffer keeps them:
#   "delta":    OSC deltas (7,) [dx, dy, dz, dax, day, daz, gripper] in [-1, 1], buffer key "action";
#   "absolute": OSC goals (10,) [x, y, z, rotation 6D (6), gripper] in the robot base frame, buffer key
#               "action_abs" (written by states-to-obs, see dp_lab.sim.absolute). The rotation 6D
#               entries (ABSOLUTE_ROT_DIMS) already lie in [-1, 1] and are left unnormalised, as the
#               reference does: stretching their small range to [-1, 1] would only magnify noise.
ACTION_SPACES = {"delta": "action", "absolute": "action_abs"}
ABSOLUTE_ROT_DIMS = (3, 9)


@dataclass(frozen=True)
class ModelConfig:
    backbone: str = "unet"     # the denoising network: "unet" (ConditionalUnet1D) or "transformer" (DP-T)

    def __post_init__(self):
        _check_types(self)
        _require(self.backbone in BACKBONES, "ModelConfig.backbone", f"{self.backbone!r} is not one of {BACKBONES}")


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
        _check_types(self)
        _at_most(self, {"n_layer": 64, "n_head": 64, "n_emb": 8192, "n_cond_layers": 64, "weight_decay": 10.0})
        for name in ("n_layer", "n_head", "n_emb"):
            _require(getattr(self, name) >= 1, f"TransformerConfig.{name}", "must be >= 1")
        _require(self.n_emb % self.n_head == 0, "TransformerConfig.n_emb",
                 f"{self.n_emb} must be divisible by n_head={self.n_head}")
        for name in ("p_drop_emb", "p_drop_attn"):
            _require(0 <= getattr(self, name) < 1, f"TransformerConfig.{name}", "must be in [0, 1)")
        _require(self.n_cond_layers >= 0, "TransformerConfig.n_cond_layers", "must be >= 0")
        _require(self.weight_decay >= 0, "TransformerConfig.weight_decay", "must be >= 0")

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
        _check_types(self)
        _at_most(self, {"down_dims": 8192, "kernel_size": 63, "n_groups": 1024, "diffusion_step_embed_dim": 8192})
        _require(1 <= len(self.down_dims) <= 8, "UnetConfig.down_dims", "needs 1 to 8 levels")
        _require(self.n_groups >= 1, "UnetConfig.n_groups", "must be >= 1")
        for d in self.down_dims:
            _require(d > 0 and d % self.n_groups == 0, "UnetConfig.down_dims",
                     f"{d} must be positive and divisible by n_groups={self.n_groups}")
        _require(self.kernel_size % 2 == 1, "UnetConfig.kernel_size", f"must be odd, got {self.kernel_size}")
        _require(self.diffusion_step_embed_dim % 2 == 0 and self.diffusion_step_embed_dim > 0,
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

    def __post_init__(self):
        _check_types(self)
        _at_most(self, {"num_train_timesteps": 100_000, "eta": 10.0})
        _require(self.num_train_timesteps >= 1, "SchedulerConfig.num_train_timesteps", "must be >= 1")
        _require(self.clip_sample_range > 0, "SchedulerConfig.clip_sample_range", "must be positive")
        _require(self.beta_schedule in BETA_SCHEDULES, "SchedulerConfig.beta_schedule",
                 f"{self.beta_schedule!r} is not one of {BETA_SCHEDULES}")
        _require(self.prediction_type in PREDICTION_TYPES, "SchedulerConfig.prediction_type",
                 f"{self.prediction_type!r} is not one of {PREDICTION_TYPES}")
        _require(self.sampler in ("ddpm", "ddim"), "SchedulerConfig.sampler", f"{self.sampler!r} is not ddpm or ddim")
        _require(1 <= self.num_inference_steps <= self.num_train_timesteps,
                 "SchedulerConfig.num_inference_steps", f"must be in [1, {self.num_train_timesteps}]")
        _require(self.eta >= 0, "SchedulerConfig.eta", "must be >= 0")

    def scheduler_kwargs(self) -> dict:
        return dict(num_train_timesteps=self.num_train_timesteps, beta_schedule=self.beta_schedule,
                    prediction_type=self.prediction_type, clip_sample=self.clip_sample,
                    clip_sample_range=self.clip_sample_range)


@dataclass(frozen=True)
class HorizonConfig:
    n_obs_steps: int = 2       # T_o, observations the policy conditions on
    horizon: int = 16          # T_p, actions predicted per inference
    n_action_steps: int = 8    # T_a, actions executed before re-planning

    def __post_init__(self):
        _check_types(self)
        _at_most(self, {"n_obs_steps": 256, "horizon": 1024})
        _require(self.n_obs_steps >= 1, "HorizonConfig.n_obs_steps", "T_o must be >= 1")
        _require(self.horizon >= 1, "HorizonConfig.horizon", "T_p must be >= 1")
        _require(1 <= self.n_action_steps <= self.horizon - self.n_obs_steps + 1, "HorizonConfig.n_action_steps",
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
    snapshot_every: int = 0            # learning-curve snapshots (EMA weights) every N steps; 0: none (dp_lab.snapshots)
    snapshot_spacing: str = "linear"   # "linear": N, 2N, 3N, ...; "log": N, 2N, 4N, ...; and at the last step
    seed: int = 0                      # seeds torch, numpy and the data order
    precision: str = "auto"            # "fp32", "bf16" (autocast), "fp16" (CUDA), or "auto": bf16 where it is
                                       # faster (measured at start-up; dp_lab.precision), else fp32

    def __post_init__(self):
        _check_types(self)
        _require(self.precision in ("auto", "fp32", "bf16", "fp16"), "TrainConfig.precision",
                 f"{self.precision!r} is not auto, fp32, bf16 or fp16")
        _require(self.snapshot_spacing in ("linear", "log"), "TrainConfig.snapshot_spacing",
                 f"{self.snapshot_spacing!r} is not linear or log")
        _require(0 <= self.snapshot_every <= 100_000_000, "TrainConfig.snapshot_every", "must be in [0, 1e8] (0: none)")
        steps = 100_000_000
        _at_most(self, {"batch_size": 65_536, "num_steps": steps, "grad_accum": 1024, "val_every": steps,
                        "sample_every": steps, "checkpoint_every": steps, "warmup_steps": steps, "lr": 10.0,
                        "ema_power": 10.0, "seed": 2**32 - 1, "weight_decay": 10.0})
        for name in ("batch_size", "num_steps", "grad_accum", "val_every", "sample_every", "checkpoint_every"):
            _require(getattr(self, name) >= 1, f"TrainConfig.{name}", "must be >= 1")
        _require(self.lr > 0, "TrainConfig.lr", "must be positive")
        _require(self.weight_decay >= 0, "TrainConfig.weight_decay", "must be >= 0")
        _require(all(0 <= b < 1 for b in self.betas), "TrainConfig.betas", f"must be in [0, 1), got {self.betas}")
        _require(self.seed >= 0, "TrainConfig.seed", "must be >= 0")
        _require(self.warmup_steps >= 0, "TrainConfig.warmup_steps", "must be >= 0")
        _require(0 < self.ema_power, "TrainConfig.ema_power", "must be positive")
        _require(0 <= self.ema_max_decay < 1, "TrainConfig.ema_max_decay", "must be in [0, 1)")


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
        _check_types(self)
        _at_most(self, {"crop_size": 1024, "image_channels": 4096, "num_keypoints": 4096, "image_feature_dim": 8192})
        for name in ("crop_size", "num_keypoints", "image_feature_dim"):
            _require(getattr(self, name) >= 1, f"ObsConfig.{name}", "must be >= 1")
        _require(all(c >= 1 for c in self.image_channels), "ObsConfig.image_channels", "must be >= 1")
        _require(bool(self.lowdim_keys or self.image_keys), "ObsConfig", "needs at least one obs key")
        for k in self.image_keys:
            _require(k.endswith("_image"), "ObsConfig.image_keys", f"{k!r} is not a <camera>_image key")
        _require(self.crop_size > 0, "ObsConfig.crop_size", "must be positive")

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
        _check_types(self)
        _require(self.action_space in ACTION_SPACES, "DataConfig.action_space",
                 f"{self.action_space!r} is not one of {tuple(ACTION_SPACES)}")
        _at_most(self, {"num_workers": 64, "image_cache_mib": 1 << 20, "max_episodes": 10_000_000})
        _require(self.max_episodes >= 0, "DataConfig.max_episodes", "must be >= 0 (0 = all episodes)")
        _require(0 <= self.val_ratio < 1, "DataConfig.val_ratio", "must be in [0, 1)")
        _require(self.num_workers >= 0, "DataConfig.num_workers", "must be >= 0")
        _require(self.image_cache_mib >= 0, "DataConfig.image_cache_mib", "must be >= 0")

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
    horizon: HorizonConfig = field(default_factory=HorizonConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    obs: ObsConfig = field(default_factory=ObsConfig)
    data: DataConfig = field(default_factory=DataConfig)
    name: str = "custom"               # the preset it came from, for records

    def __post_init__(self):
        hints = typing.get_type_hints(type(self))
        for f in fields(self):
            if f.name != "name":
                _require(isinstance(getattr(self, f.name), hints[f.name]), f"Config.{f.name}",
                         f"must be a {hints[f.name].__name__}, got {getattr(self, f.name)!r}")
        _check_types(self)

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
                 "scheduler": SchedulerConfig, "horizon": HorizonConfig, "train": TrainConfig,
                 "obs": ObsConfig, "data": DataConfig}
        kwargs = {}
        for key, value in d.items():
            if key in parts:
                _require(isinstance(value, dict), f"Config.{key}", f"must be a mapping of fields, got {value!r}")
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


PRESETS: dict[str, Config] = {
    # The course's default: a low-dim Lift policy that trains in minutes on a 2-core CPU.
    "cpu": Config(name="cpu"),
    # Lift from low-dim obs: a U-Net 4x smaller than "cpu" trains 4x faster per step on 2 cores
    # (2,000 steps in about 4 minutes) and ships as a 2.7 MiB checkpoint.
    "lift_lowdim": Config(unet=UnetConfig(down_dims=(32, 64, 128), diffusion_step_embed_dim=128),
                          train=TrainConfig(num_steps=2000), name="lift_lowdim"),
    # Lift from the two cameras plus proprioception; batch 64, as images cost ~10x more per sample.
    # A smaller U-Net keeps the shipped checkpoint at a few MiB and the step time on the encoders.
    # T_a = 4: re-planning every 4 steps lets the image policy correct a slipping grasp sooner; on
    # selection seeds it beat T_a = 8 (20/20 vs 19/20; 49/50 vs 44/50 later on the evaluation seeds).
    "lift_image": Config(unet=UnetConfig(down_dims=(32, 64, 128), diffusion_step_embed_dim=128),
                         horizon=HorizonConfig(n_action_steps=4),
                         obs=ObsConfig(lowdim_keys=PROPRIO, image_keys=CAMERAS),
                         train=TrainConfig(batch_size=64, num_steps=2000, warmup_steps=100), name="lift_image"),
    # Lift on dp_lab's myCobot 280 (dp_lab.robots): the lift_lowdim recipe on the other robot.
    "mycobot_lowdim": Config(unet=UnetConfig(down_dims=(32, 64, 128), diffusion_step_embed_dim=128),
                             train=TrainConfig(num_steps=2000), data=DataConfig(task="Lift", robot="MyCobot"),
                             name="mycobot_lowdim"),
    # Stack from low-dim obs (both cubes' poses and the gripper): the lift_lowdim network, trained twice
    # as long, since a Stack demo is twice as long and has four stages.
    "stack_lowdim": Config(unet=UnetConfig(down_dims=(32, 64, 128), diffusion_step_embed_dim=128),
                           train=TrainConfig(num_steps=4000), data=DataConfig(task="Stack"), name="stack_lowdim"),
    # Stack from the two cameras plus proprioception: the lift_image network on Stack data. 3,000 steps
    # gave 68% (at T_a = 4); 6,000 gave 90%. T_a = 4 was chosen on study seeds, as for Lift.
    "stack_image": Config(unet=UnetConfig(down_dims=(32, 64, 128), diffusion_step_embed_dim=128),
                          horizon=HorizonConfig(n_action_steps=4),
                          obs=ObsConfig(lowdim_keys=PROPRIO, image_keys=CAMERAS),
                          train=TrainConfig(batch_size=64, num_steps=6000, warmup_steps=100),
                          data=DataConfig(task="Stack"), name="stack_image"),
    # PickPlaceCan (the paper's "Can") from low-dim obs (the can's pose and the gripper): the
    # stack_lowdim network; a demo is 1.7x a Stack demo's length and has as many stages. 4,000 steps
    # gave 60% on the evaluation seeds, 6,000 86%, 9,000 (15 minutes on 2 quiet cores) 98% at T_a = 4.
    "can_lowdim": Config(unet=UnetConfig(down_dims=(32, 64, 128), diffusion_step_embed_dim=128),
                         train=TrainConfig(num_steps=9000), data=DataConfig(task="PickPlaceCan"), name="can_lowdim"),
    # PickPlaceCan from the two cameras plus proprioception: the stack_image network and horizon, with
    # the steps that fit a 30-minute budget on 2 cores in bf16 when the machine is at its slowest
    # (0.18-0.33 s a step measured on the same data on the same day). It took 26.4 minutes and reached
    # 78% on the evaluation seeds at T_a = 4 (the low-dim policy: 98%); the 0.90 target needs more steps.
    "can_image": Config(unet=UnetConfig(down_dims=(32, 64, 128), diffusion_step_embed_dim=128),
                        horizon=HorizonConfig(n_action_steps=4),
                        obs=ObsConfig(lowdim_keys=PROPRIO, image_keys=CAMERAS),
                        train=TrainConfig(batch_size=64, num_steps=5000, warmup_steps=100),
                        data=DataConfig(task="PickPlaceCan"), name="can_image"),
    # NutAssemblySquare (the paper's "Square") from low-dim obs (the nut's pose and the gripper): the
    # same network; 10,000 steps (34 minutes measured on 2 cores, 5 of them shared with an evaluation),
    # inside a 60-minute budget.
    "square_lowdim": Config(unet=UnetConfig(down_dims=(32, 64, 128), diffusion_step_embed_dim=128),
                            train=TrainConfig(num_steps=10000), data=DataConfig(task="NutAssemblySquare"),
                            name="square_lowdim"),
    # NutAssemblySquare from the two cameras plus proprioception: the can_image recipe, and 7,000 steps,
    # about 40 minutes at the slowest rate measured on Can (0.33 s a step), inside the 60-minute budget.
    # The machine ran faster: 27.7 minutes, and 16% on the evaluation seeds (the low-dim policy: 76%).
    "square_image": Config(unet=UnetConfig(down_dims=(32, 64, 128), diffusion_step_embed_dim=128),
                           horizon=HorizonConfig(n_action_steps=4),
                           obs=ObsConfig(lowdim_keys=PROPRIO, image_keys=CAMERAS),
                           train=TrainConfig(batch_size=64, num_steps=7000, warmup_steps=100),
                           data=DataConfig(task="NutAssemblySquare"), name="square_image"),
    # Lift from low-dim obs with the transformer (DP-T) in place of the U-Net: a network of about the
    # lift_lowdim U-Net's size (4 layers of width 128: 1.2M parameters against 1.4M), with the paper's
    # DP-T optimiser (betas 0.9/0.95, weight decay 1e-3 on its Linear and attention weights only, the
    # paper's attention dropout 0.3) and the same 2,000-step CPU budget and peak lr as lift_lowdim.
    "lift_lowdim_transformer": Config(model=ModelConfig(backbone="transformer"),
                                      transformer=TransformerConfig(n_layer=4, n_head=4, n_emb=128),
                                      train=TrainConfig(num_steps=2000, betas=(0.9, 0.95)),
                                      name="lift_lowdim_transformer"),
    # Stack from low-dim obs with the same transformer and DP-T optimiser as lift_lowdim_transformer,
    # and the stack_lowdim step count.
    "stack_lowdim_transformer": Config(model=ModelConfig(backbone="transformer"),
                                       transformer=TransformerConfig(n_layer=4, n_head=4, n_emb=128),
                                       train=TrainConfig(num_steps=4000, betas=(0.9, 0.95)),
                                       data=DataConfig(task="Stack"), name="stack_lowdim_transformer"),
    # Lift from the two cameras plus proprioception with the transformer: lift_image's encoders,
    # horizon and batch, lift_lowdim_transformer's network and DP-T optimiser (the design study's image cell).
    "lift_image_transformer": Config(model=ModelConfig(backbone="transformer"),
                                     transformer=TransformerConfig(n_layer=4, n_head=4, n_emb=128),
                                     horizon=HorizonConfig(n_action_steps=4),
                                     obs=ObsConfig(lowdim_keys=PROPRIO, image_keys=CAMERAS),
                                     train=TrainConfig(batch_size=64, num_steps=2000, warmup_steps=100, betas=(0.9, 0.95)),
                                     name="lift_image_transformer"),
    # The paper's network and learning rate (Chi et al. 2023, CNN-based, 65.8M parameters at D_a = 7).
    "paper": Config(unet=UnetConfig(down_dims=(256, 512, 1024)),
                    train=TrainConfig(lr=1e-4, warmup_steps=500, num_steps=100_000), name="paper"),
}


def with_overrides(cfg: Config, overrides: list[str]) -> Config:
    """Apply ``part.field=value`` strings, e.g. ``["train.lr=3e-4", "unet.down_dims=[32,64,128]"]``.

    Values are read as JSON (numbers, lists, true/false) and fall back to plain strings.
    """
    import json

    d = cfg.to_dict()
    if isinstance(overrides, str):
        raise ValueError(f"overrides must be a list of part.field=value strings, got the string {overrides!r}")
    for item in overrides:
        key, sep, raw = item.partition("=")
        part, dot, fld = key.partition(".")
        if not sep or not dot:
            raise ValueError(f"override {item!r} must look like part.field=value, e.g. train.lr=3e-4")
        if part not in d or not isinstance(d[part], dict):
            raise ValueError(f"override {item!r}: no config part {part!r}; parts are "
                             f"{[k for k, v in d.items() if isinstance(v, dict)]}")
        if fld not in d[part]:
            raise ValueError(f"override {item!r}: {part} has no field {fld!r}; fields are {sorted(d[part])}")
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        d[part][fld] = value
    return Config.from_dict(d)


def get_preset(name: str) -> Config:
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)}")
    return PRESETS[name]
