"""The task table: one record per task, everything the course knows about it in one place.

    >>> from dp_lab.sim.tasks import get_task
    >>> stack = get_task("Stack")
    >>> stack.max_steps                    # an evaluation episode: 400 actions at 20 Hz (20 s)
    >>> stack.make_expert()                # the scripted expert (make_expert("MyCobot") on the myCobot)
    >>> stack.tracker()                    # a PhaseTracker over stack.phases; "done" is success

A task is a robosuite env (``name``, plus ``env_kwargs`` for :func:`dp_lab.sim.envs.make_env`) or an
env with its own factory (``make_env``: Push-T, a 2D pymunk scene), a
scripted expert per robot, how far an episode got (``phase_of`` over ``phases``, read from the
simulator; :mod:`dp_lab.sim.phases`), the episode lengths for evaluation and for recording demos,
and the observations its presets read. Adding a task is one entry in :data:`TASKS`, with its expert
and its phase function beside the others.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Mapping

from ..phases import LIFT_PHASES, STACK_PHASES, PhaseTracker, lift_phase, stack_phase
from .can import CAN_PHASES, CanExpert, can_phase
from .lift import LiftExpert, MyCobotLiftExpert
from .pusht import CAMERA as PUSHT_CAMERA, PUSHT_PHASES, make_pusht, pusht_phase, pusht_reward
from .pusht_expert import PushTExpert
from .square import SQUARE_PHASES, SquareExpert, square_phase
from .stack import StackExpert

__all__ = ["Task", "TASKS", "get_task", "make_expert"]

LOWDIM = ("object", "robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos")   # dp_lab.config.schema.LIFT_LOWDIM
CAMERAS = ("agentview", "robot0_eye_in_hand")                                      # dp_lab.config.schema.CAMERAS


@dataclass(frozen=True)
class Task:
    name: str                                 # the robosuite env name
    experts: Mapping[str | None, type]        # robot -> scripted expert class; None: any other robot
    phase_of: Callable[[object], str]         # the stage the scene is in now (env -> one of phases)
    phases: tuple[str, ...]                   # in order; the last, "done", is robosuite's success
    max_steps: int                            # actions of an evaluation episode, at 20 Hz
    demo_max_steps: int                       # actions an expert's attempt gets when recording demos
    failure_phases: bool = False              # evaluations say where each failed episode stopped
    lowdim_keys: tuple[str, ...] = LOWDIM     # the low-dim presets' observation keys
    cameras: tuple[str, ...] = CAMERAS        # the image presets' cameras
    env_kwargs: Mapping = field(default_factory=dict)   # extra robosuite.make arguments
    make_env: Callable | None = None          # the env's own factory for a task not built on robosuite (Push-T):
                                              # make_env(task) calls it, and collect records through the env itself
    score: Callable[[object], float] | None = None   # a graded outcome read after every step (env -> float);
    score_name: str = ""                      # evaluations record its maximum per episode as max_<score_name>
    reward_of_score: Callable[[float], float] | None = None   # the benchmark's reward for a score (Push-T:
                                              # gym-pusht's min(coverage / 0.95, 1)); evaluations add mean_max_reward
    control_freq: int = 20                    # actions a second

    def make_expert(self, robot: str | None = None, **kwargs):
        """The scripted expert on ``robot``: its own where it has one (the myCobot's Lift), else the
        Panda-tuned one; a robot with experts for other tasks only is refused."""
        own = [t.name for t in TASKS.values() if robot is not None and robot in t.experts]
        if robot not in self.experts and (own or None not in self.experts):
            raise ValueError(f"make_expert: no scripted {self.name!r} expert for robot {robot!r}; "
                             f"it has: {', '.join(own) or 'none'}.")
        return self.experts[robot if robot in self.experts else None](**kwargs)

    def tracker(self) -> PhaseTracker:
        """A fresh tracker of the furthest phase an episode reaches (``on_step`` for run_rollout)."""
        return PhaseTracker(self.phase_of, self.phases)


TASKS: dict[str, Task] = {t.name: t for t in (
    # ~50 expert steps; a policy gets 10 s
    Task("Lift", {None: LiftExpert, "MyCobot": MyCobotLiftExpert}, lift_phase, LIFT_PHASES,
         max_steps=200, demo_max_steps=150),
    # ~100 expert steps (112 with action noise); 20 s, and failures by phase (grasp ... release)
    Task("Stack", {None: StackExpert}, stack_phase, STACK_PHASES, max_steps=400, demo_max_steps=300,
         failure_phases=True),
    # the paper's "Can" (dp_lab.sim.tasks.can): ~120 expert steps; 20 s, as robomimic's 400-step horizon
    Task("PickPlaceCan", {None: CanExpert}, can_phase, CAN_PHASES, max_steps=400, demo_max_steps=300,
         failure_phases=True),
    # the paper's "Square" (dp_lab.sim.tasks.square): ~170 expert steps; 20 s, as Can
    Task("NutAssemblySquare", {None: SquareExpert}, square_phase, SQUARE_PHASES, max_steps=400,
         demo_max_steps=300, failure_phases=True),
    # the paper's Push-T (dp_lab.sim.tasks.pusht, gym-pusht): ~190 expert actions at 10 Hz; 300 (30 s), as
    # gym-pusht and lerobot evaluate it; scored by the T's coverage of its target
    Task("PushT", {None: PushTExpert}, pusht_phase, PUSHT_PHASES, max_steps=300, demo_max_steps=300,
         lowdim_keys=("agent_pos", "block_keypoints"), cameras=(PUSHT_CAMERA,), make_env=make_pusht,
         score=lambda env: env.coverage(), score_name="coverage", reward_of_score=pusht_reward, control_freq=10),
)}


def get_task(name: str, who: str = "get_task") -> Task:
    """The record of task ``name``; one line naming the known tasks otherwise."""
    if name not in TASKS:
        raise ValueError(f"{who}: no scripted expert or task record for task {name!r}; there are: "
                         f"{', '.join(TASKS)}.")
    return TASKS[name]


def make_expert(task: str, robot: str | None = None, **kwargs):
    """The scripted expert for ``task`` on ``robot``, from the task table.

    ``robot=None`` or "Panda" (or any robot without an expert of its own) gives the Panda-tuned
    expert (:class:`~.lift.LiftExpert`, :class:`~.stack.StackExpert`, ...); ``robot="MyCobot"`` gives
    :class:`~.lift.MyCobotLiftExpert`.
    """
    return get_task(task, "make_expert").make_expert(robot, **kwargs)
