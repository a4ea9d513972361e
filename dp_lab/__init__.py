"""dp_lab: Diffusion Policy for robot manipulation, small enough to read and to train on a laptop CPU.

The data path, top to bottom (see the README for the picture)::

    robosuite demo.hdf5 -> image hdf5 (robomimic layout) -> zarr replay buffer -> SequenceSampler
    -> normalizer -> obs encoder -> ConditionalUnet1D + DDPM/DDIM -> trainer (EMA) -> rollouts, video

This package's core (schedulers, network, EMA, normalizer, diffusion) works on tensors and imports
no simulator; the robosuite parts live under ``dp_lab.sim`` and ``dp_lab.data``.
"""

from .config import Config, HorizonConfig, SchedulerConfig, TrainConfig, UnetConfig, get_preset
from .diffusion import ConditionalDiffusion
from .ema import EMA
from .nets.unet1d import ConditionalUnet1D
from .normalize import MinMaxNormalizer
from .runtime import FAST
from .schedulers import DDIMScheduler, DDPMScheduler

__version__ = "0.1.0"

__all__ = ["Config", "HorizonConfig", "SchedulerConfig", "TrainConfig", "UnetConfig", "get_preset",
           "ConditionalDiffusion", "EMA", "ConditionalUnet1D", "MinMaxNormalizer", "DDIMScheduler",
           "DDPMScheduler", "FAST", "__version__"]
