"""Configs: the typed parts of a run (:mod:`.schema`) and the course's named recipes (:mod:`.presets`).

Owns: every field a run can set, its type and range checks, ``--set`` parsing, and the presets.
May import: :mod:`dp_lab.core` (the schedulers' and flow integrators' names), nothing else of dp_lab.
"""

from .presets import PRESETS, get_preset
from .overrides import with_overrides
from .schema import (ABSOLUTE_ROT_DIMS, ACTION_SPACES, BACKBONES, CAMERAS, LIFT_LOWDIM, OBJECTIVES, PROPRIO, Config,
                     DataConfig, FlowConfig, HorizonConfig, ModelConfig, ObsConfig, PrivilegedConfig, SchedulerConfig,
                     TeacherConfig,
                     TrainConfig, TransformerConfig, UnetConfig, replace)

__all__ = ["ModelConfig", "TransformerConfig", "UnetConfig", "SchedulerConfig", "FlowConfig", "TeacherConfig",
           "PrivilegedConfig", "HorizonConfig", "TrainConfig", "ObsConfig", "DataConfig", "Config", "BACKBONES", "OBJECTIVES",
           "ACTION_SPACES", "ABSOLUTE_ROT_DIMS", "LIFT_LOWDIM", "PROPRIO", "CAMERAS", "PRESETS", "get_preset", "with_overrides", "replace"]
