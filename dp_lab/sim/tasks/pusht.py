"""Push-T: the paper's first task, a 2D pymunk scene from ``gym-pusht``, behind the course's env interface.

A blue disc (the agent, 15 px radius) pushes a grey T into the green target (256, 256, pi/4) on a
512 x 512 px table. The action is where the agent should be: a target (x, y) in px that a PD
controller drives it to, 10 times a second. Success, as in the paper and in gym-pusht, is the T
covering more than 95% of the target's area; the coverage itself is recorded too. The paper's and
lerobot's score is gym-pusht's reward at its best in an episode: the coverage over 0.95, capped at 1
(:func:`pusht_reward`), so a T at 0.76 coverage scores 0.80 and every solved episode 1.

:class:`PushT` wraps gym-pusht's ``PushTEnv`` with what dp_lab's rollouts ask of a robosuite env, so
evaluation, parallel workers, videos and curves take it as they are (the task record in
:mod:`dp_lab.sim.tasks` makes it through ``make_env("PushT")``):

* ``reset()`` draws the start from ``env.rng`` (which :func:`~dp_lab.sim.envs.reset_seeded` reseeds),
  from gym-pusht's own ranges: agent anywhere in [50, 450) px, T at [100, 400) px, any angle;
* ``step(action)`` returns (obs, reward, done, info) with ``done`` always False, as robosuite's
  ``ignore_done=True``: the caller decides when an episode ends;
* ``_check_success()`` and ``coverage()``; ``render_view(size)`` films the scene upright.

Observations (``format_obs`` passes them through): ``agent_pos`` (2,), ``block_pose`` (3,) [x, y,
angle in [0, 2 pi)], ``block_keypoints`` (16,) the T's eight corners (x0, y0, x1, ...), the course's
state input, and ``overhead_image`` (S, S, 3) uint8 when ``camera_names=("overhead",)``, stored
bottom row first as robosuite hands its images, so ``format_obs``'s one flip serves both.
"""

from __future__ import annotations

import os

import numpy as np

__all__ = ["PushT", "make_pusht", "pusht_phase", "PUSHT_PHASES", "SUCCESS_COVERAGE", "GOAL_POSE", "T_CORNERS",
           "rotation", "keypoints", "coverage_of", "pusht_reward", "CAMERA", "AGENT_RADIUS"]

SUCCESS_COVERAGE = 0.95                    # gym-pusht's success_threshold (coverage > it)
GOAL_POSE = np.array([256.0, 256.0, np.pi / 4])
AGENT_RADIUS = 15.0
CAMERA = "overhead"                        # the only camera: the whole table from above
PUSHT_PHASES = ("push", "done")
# The T in its body frame (px), as gym-pusht builds it (scale 30): the bar's 4 corners, then the stem's
T_CORNERS = np.array([[-60, 30], [60, 30], [60, 0], [-60, 0], [-15, 30], [-15, 120], [15, 120], [15, 30]], float)


def rotation(a: float) -> np.ndarray:
    """(2, 2) for row vectors: ``v @ rotation(a)`` turns ``v`` by ``a``, as pymunk's ``Vec2d.rotated``."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, s], [-s, c]])


def keypoints(pose) -> np.ndarray:
    """(8, 2) world corners of a T at ``pose`` (x, y, angle): the bar's four, then the stem's."""
    x, y, a = (float(v) for v in pose)
    return T_CORNERS @ rotation(a) + (x, y)


def coverage_of(pose) -> float:
    """Share of the target's area a T at ``pose`` covers: gym-pusht's coverage, from the pose alone."""
    from shapely.geometry import Polygon

    def tee(p):
        k = keypoints(p)
        return Polygon(k[:4]).union(Polygon(k[4:]))
    goal = tee(GOAL_POSE)
    return float(goal.intersection(tee(pose)).area / goal.area)


def pusht_reward(coverage: float) -> float:
    """gym-pusht's reward for a coverage, ``min(coverage / 0.95, 1)``: its best in an episode is the score
    the paper ("mean score") and lerobot ("avg_max_reward") report, on a scale above the raw coverage."""
    return float(min(coverage / SUCCESS_COVERAGE, 1.0))


def pusht_phase(env) -> str:
    """The stage of a Push-T episode: "done" once the T covers the target, else "push"."""
    return "done" if env._check_success() else "push"


def _import_pusht():
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")    # pygame's greeting on import
    try:
        from gym_pusht.envs.pusht import PushTEnv
    except ImportError as exc:
        raise RuntimeError(f"Push-T needs gym-pusht ({exc}); pip install gym-pusht==0.1.8 pymunk==6.11.1") from None
    return PushTEnv


class PushT:
    """gym-pusht's Push-T with the interface :func:`~dp_lab.sim.rollout.run_rollout` drives."""

    action_dim = 2
    eef_key = "agent_pos"            # what a rollout records as the end effector's path
    has_offscreen_renderer = True    # pygame draws without a display
    control_freq = 10

    def __init__(self, camera_names=(), camera_size: int = 96):
        unknown = [c for c in camera_names if c != CAMERA]
        if unknown:
            raise ValueError(f"make_env: Push-T has no camera {unknown[0]!r}; its one camera is {CAMERA!r}")
        self.camera_names, self.camera_size = tuple(camera_names), int(camera_size)
        self._env = _import_pusht()(obs_type="state", observation_width=self.camera_size,
                                    observation_height=self.camera_size)
        self.rng = np.random.default_rng(0)
        self._coverage = 0.0
        self._env.reset(options={"reset_to_state": [256, 400, 256, 300, 0.0]})

    def reset(self) -> dict:
        r = self.rng
        state = [r.integers(50, 450), r.integers(50, 450), r.integers(100, 400), r.integers(100, 400),
                 r.uniform(-np.pi, np.pi)]
        self._env.reset(options={"reset_to_state": np.asarray(state, dtype=np.float64)})   # gym-pusht's own start
        self._coverage = float(self._env._get_coverage())
        return self.observations()

    def set_state(self, state) -> dict:
        """Put the scene in ``state`` (5,) = [agent x, y, T x, y, angle], at rest; returns its observations.

        Exactly there: gym-pusht's own ``reset_to_state`` sets the T's position before its angle, and
        turning a body turns it about its centre of gravity, so its T lands up to 40 px away."""
        s = np.asarray(state, dtype=np.float64)
        e = self._env
        e.reset(options={"reset_to_state": s})
        e.block.angle = float(s[4])
        e.block.position = (float(s[2]), float(s[3]))
        e.space.step(e.dt)
        self._coverage = float(e._get_coverage())
        return self.observations()

    def get_state(self) -> np.ndarray:
        """(5,) [agent x, y, T x, y, angle]: what :meth:`set_state` takes (the T at rest, the agent stopped)."""
        e = self._env
        return np.array([*e.agent.position, *e.block.position, e.block.angle], dtype=np.float64)

    def step(self, action):
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (2,) or not np.all(np.isfinite(a)):
            raise ValueError(f"Push-T takes a finite (2,) target position in px, got {np.asarray(action).shape}")
        _, reward, _, _, info = self._env.step(np.clip(a, 0.0, 512.0))
        self._coverage = float(info["coverage"])
        return self.observations(), float(reward), False, info

    def _check_success(self) -> bool:
        return self._coverage > SUCCESS_COVERAGE

    def coverage(self) -> float:
        """Share of the target's area the T covers now."""
        return self._coverage

    def observations(self) -> dict:
        e = self._env
        obs = {"agent_pos": np.array(e.agent.position, dtype=np.float64),
               "block_pose": np.array([*e.block.position, e.block.angle % (2 * np.pi)], dtype=np.float64),
               "block_keypoints": e.get_keypoints(e._block_shapes).reshape(-1).astype(np.float64)}
        for cam in self.camera_names:
            img = e._get_img(e._draw(), width=self.camera_size, height=self.camera_size)
            obs[f"{cam}_image"] = np.ascontiguousarray(img[::-1])
        return obs

    def render_view(self, size: int) -> np.ndarray:
        """(size, size, 3) uint8, upright: the table with the last target marked, for videos."""
        e = self._env
        return np.ascontiguousarray(e._get_img(e._draw(), width=size, height=size, render_action=True))

    def close(self) -> None:
        self._env.close()


def make_pusht(robot: str | None = None, camera_names=(), camera_size: int = 96, control_freq: int | None = None,
               action_space: str = "delta", has_offscreen_renderer: bool | None = None, **kwargs) -> PushT:
    """``make_env("PushT", ...)``: the robosuite arguments that mean nothing here are accepted and ignored
    (``robot``: there is no robot; ``has_offscreen_renderer``: it always renders); the rest is refused."""
    camera_names = (camera_names,) if isinstance(camera_names, str) else tuple(camera_names)
    if kwargs:
        raise ValueError(f"make_env: Push-T takes no {', '.join(map(repr, sorted(kwargs)))}")
    if control_freq not in (None, PushT.control_freq):
        raise ValueError(f"make_env: Push-T runs at {PushT.control_freq} Hz, got control_freq={control_freq}")
    if action_space != "delta":
        raise ValueError("make_env: Push-T's actions are target positions (px) in the buffer's 'action' key: "
                         "use data.action_space=delta")
    if not isinstance(camera_size, (int, np.integer)) or camera_size <= 0:
        raise ValueError(f"make_env: camera_size must be a positive int (pixels), got {camera_size!r}.")
    return PushT(camera_names, camera_size)
