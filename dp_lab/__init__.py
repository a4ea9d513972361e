"""dp_lab: Diffusion Policy for robot manipulation, small enough to read and to train on a laptop CPU.

The data path, top to bottom (see the README for the picture)::

    robosuite demo.hdf5 -> image hdf5 (robomimic layout) -> zarr replay buffer -> SequenceSampler
    -> normalizer -> obs encoder -> ConditionalUnet1D + DDPM/DDIM -> trainer (EMA) -> rollouts, video

The package is that path, a part a folder (``docs/library.md`` draws the tree and the table of which
part may import which, and ``tests/test_layout.py`` holds the code to it): ``core`` (schedulers,
normalizer, EMA), ``config``, ``nets``, ``policy``, ``robots``, ``sim``, ``data``, ``training``,
``teleop``, ``studies``, ``course`` and ``cli``, over ``runtime`` and ``safety``. The core, the nets and
the policy work on tensors and import no simulator. Names below load on first use, so ``python -m
dp_lab states-to-obs`` and its workers don't pay for importing torch.
"""

from __future__ import annotations

from .runtime import FAST, REPO_URL, lazy_attributes, output_dir, shipped
from . import robots as _robots  # noqa: F401  registers MyCobot with robosuite, now or when it loads

__version__ = "0.1.0"

_LAZY = {
    "Config": "config", "HorizonConfig": "config", "SchedulerConfig": "config", "TrainConfig": "config",
    "UnetConfig": "config", "ModelConfig": "config", "TransformerConfig": "config", "FlowConfig": "config",
    "TeacherConfig": "config", "PrivilegedConfig": "config", "get_preset": "config",
    "ConditionalDiffusion": "policy.diffusion", "EMA": "core.ema", "ConditionalUnet1D": "nets.unet1d",
    "TransformerForDiffusion": "nets.transformer",
    "MinMaxNormalizer": "core.normalize", "DDIMScheduler": "core.schedulers", "DDPMScheduler": "core.schedulers",
}

__all__ = sorted(_LAZY) + ["FAST", "REPO_URL", "output_dir", "shipped", "__version__"]


__getattr__ = lazy_attributes(__name__, _LAZY, globals())


def __dir__():
    return __all__
