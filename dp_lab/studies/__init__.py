"""The course's studies, each a JSON and a plot with the command that made it (``python -m dp_lab study``,
``python -m dp_lab curve``): the toy and its FiLM ablation (notebook 01, :mod:`.toy`, :mod:`.toy_film`),
the MSE-regression baseline (:mod:`.regression`), data scaling and the report's failure (03,
:mod:`.data_scaling`, :mod:`.report`), T_a, DDIM steps and modes (04, :mod:`.inference`), the design
grid, its measures, the grid at convergence and its equal-tuning sweep (06, :mod:`.design_grid`,
:mod:`.measures`, :mod:`.converged`, :mod:`.tuning`), the samplers side by side (08, :mod:`.toy_steps`,
:mod:`.fewer_steps`), learning curves (:mod:`.curves`), and the plots the notebooks share (:mod:`.viz`).

Owns: every comparison the course states, and the plot it is read from.
May import: every part below it (training, data, sim, robots, policy, nets, config, core, safety, runtime).
"""

from ..runtime import lazy_attributes

_LAZY = {name: "inference" for name in ("STUDY_SEEDS_START", "horizon_study", "inference_steps_study", "grasp_ambiguity",
                                        "find_ambiguous_start", "first_yaw_commands", "modes_study")}

__all__ = sorted(_LAZY)

__getattr__ = lazy_attributes(__name__, _LAZY, globals())
