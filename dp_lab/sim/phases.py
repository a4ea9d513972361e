"""How far an episode got: the stage of the task the scene is in, read from the simulator.

Success says whether an episode solved the task; a phase says where a failed one stopped. Phases
come from robosuite's own checks and the scene's geometry and contacts, never from the policy:

    Stack:  grasp -> transport -> place -> release -> done        (:func:`stack_phase`)
    Lift:   grasp -> lift -> done                                  (:func:`lift_phase`)

``"done"`` is exactly robosuite's ``_check_success()``. A :class:`PhaseTracker`, passed to
:func:`dp_lab.sim.rollout.run_rollout` as ``on_step``, keeps the furthest phase an episode reached.
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

__all__ = ["STACK_PHASES", "LIFT_PHASES", "stack_phase", "lift_phase", "PhaseTracker", "StackPhaseTracker"]

STACK_PHASES = ("grasp", "transport", "place", "release", "done")  # in order; "done" is success
LIFT_PHASES = ("grasp", "lift", "done")                              # likewise


def stack_phase(env) -> str:
    """Which stage of Stack the scene is in now, read from the simulator (not from the policy).

    ``"grasp"``      cubeA not held off the table yet
    ``"transport"``  cubeA grasped and lifted (bottom > 1 cm above the table), not yet over cubeB
    ``"place"``      cubeA grasped, its centre within cubeB's top face in x-y and its bottom above
                     cubeB's top, but not resting on cubeB
    ``"release"``    cubeA touching cubeB and lifted (robosuite's test), but still grasped
    ``"done"``       touching, lifted and not grasped: exactly robosuite's ``_check_success()``

    "Grasped" is robosuite's ``env._check_grasp`` (both finger pads touching cubeA); "lifted" for
    release/done is robosuite's own (cubeA centre > table + 4 cm), so ``"done"`` agrees with success.
    """
    for name in ("cubeA", "cubeB", "table_offset"):
        if not hasattr(env, name):
            raise ValueError(f"stack_phase: env {type(env).__name__} has no {name}; it reads robosuite's Stack.")
    data = env.sim.data
    a = np.asarray(data.body_xpos[env.cubeA_body_id])
    b = np.asarray(data.body_xpos[env.cubeB_body_id])
    half_a, half_b = float(env.cubeA.size[2]), float(env.cubeB.size[2])
    table_z = float(env.table_offset[2])
    grasped = bool(env._check_grasp(gripper=env.robots[0].gripper, object_geoms=env.cubeA))
    on_b = bool(env.check_contact(env.cubeA, env.cubeB)) and a[2] > table_z + 0.04
    if on_b:
        return "release" if grasped else "done"
    if grasped and a[2] - half_a > table_z + 0.01:
        over_b = np.all(np.abs(a[:2] - b[:2]) < half_b) and a[2] - half_a > b[2] + half_b - 0.002
        return "place" if over_b else "transport"
    return "grasp"


def lift_phase(env) -> str:
    """Lift's stage now: ``"grasp"`` (cube not held), ``"lift"`` (held by both finger pads, robosuite's
    ``_check_grasp``), ``"done"`` (robosuite's ``_check_success``: cube 4 cm above the table)."""
    if not hasattr(env, "cube"):
        raise ValueError(f"lift_phase: env {type(env).__name__} has no cube; it reads robosuite's Lift.")
    if env._check_success():
        return "done"
    return "lift" if env._check_grasp(gripper=env.robots[0].gripper, object_geoms=env.cube) else "grasp"


class PhaseTracker:
    """``on_step`` for :func:`~dp_lab.sim.rollout.run_rollout`: the furthest of ``phases`` that ``phase_of(env)`` reached."""

    def __init__(self, phase_of: Callable[[object], str], phases: Sequence[str]):
        self.phase_of, self.phases = phase_of, tuple(phases)
        self.furthest = self.phases[0]

    def reset(self) -> None:
        self.furthest = self.phases[0]

    def __call__(self, env) -> None:
        phase = self.phase_of(env)
        if self.phases.index(phase) > self.phases.index(self.furthest):
            self.furthest = phase


class StackPhaseTracker(PhaseTracker):
    """The furthest Stack phase reached (for Lift: ``PhaseTracker(lift_phase, LIFT_PHASES)``).

    >>> tracker = StackPhaseTracker()
    >>> run_rollout(env, policy, seed, 400, on_step=tracker)
    >>> tracker.furthest            # e.g. "transport": it got cubeA up but never over cubeB
    """

    def __init__(self):
        super().__init__(stack_phase, STACK_PHASES)
