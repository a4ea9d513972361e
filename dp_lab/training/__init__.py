"""Training: the one loop (:mod:`.loop`), its optimiser and schedule (:mod:`.optim`), what a run folder
may hold and how it resumes (:mod:`.runs`), bf16 on CPUs that have it (:mod:`.precision`), the
learning-curve snapshots (:mod:`.snapshots`), what a run reads (:mod:`.run_data`), a reflow student's
teacher (:mod:`.teacher`) and privileged pretraining's encoders (:mod:`.privileged`).

Owns: turning a replay buffer and a config into a checkpoint, resumably and nothing-lost.
May import: policy, data, config, core, nets, safety, runtime.
"""

from ..runtime import lazy_attributes

_LAZY = {"train": "loop", "prepare_run": "runs", "make_optimizer": "optim", "make_lr_schedule": "optim",
         "seed_everything": "optim"}

__all__ = sorted(_LAZY)

__getattr__ = lazy_attributes(__name__, _LAZY, globals())
