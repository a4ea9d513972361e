"""The pick-and-place expert that the Lift, Stack, Can and Square experts share, and how one runs.

Each expert is a small state machine over named phases, driven by the low-dimensional observations.
It speaks robosuite 1.5's default Panda controller (OSC_POSE, delta input)::

    action (7,) = [dx, dy, dz, dax, day, daz, gripper]      each in [-1, 1]
                   |  x 0.05 m  |  | x 0.5 rad |   -1 open, +1 close
                   position goal  axis-angle rotation of the goal, in the robot base frame
                   (Panda's base frame is the world's orientation)

So a position error ``e`` (m) becomes ``e / 0.05`` and a rotation error ``r`` (rad, axis-angle)
``r / 0.5``, clipped. Quaternions in robosuite observations are (x, y, z, w).

Phases (``expert.phase``), in order:

    Lift:   approach -> descend -> grasp -> lift                                   (~50 steps at 20 Hz)
    Stack:  approach -> descend -> grasp -> lift -> transport -> place -> release -> retreat  (~100; 112 with action noise)

A failed grasp (the cube stays on the table while the hand rises) goes back to ``approach``.
:class:`MyCobotLiftExpert` is Lift on dp_lab's myCobot 280 (``make_expert("Lift", robot="MyCobot")``):
the same phases and action, fitted to a 6-joint arm with a 280 mm reach.
``expert.done`` turns True when the last phase is complete.

Demos should not all look the same, so each episode draws from its ``rng``: the approach speed and
height, which of the cube's four yaw-symmetric grasps to use (among those the wrist reaches without a
large rotation), the lift height, and short pauses at phase changes. Given the seed, everything is
deterministic.

Geometry of the Panda gripper (measured): ``robot0_eef_pos`` is the grip site between the fingertips;
the fingers close along the hand's y axis; pointing straight down, the hand frame is
``Rz(yaw) @ diag(1, -1, -1)``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["PickExpert", "run_episode", "expert_rng", "PHASES", "POS_SCALE", "ROT_SCALE", "OPEN", "CLOSE",
           "quat_to_mat", "mat_to_rotvec", "yaw_of", "wrap", "down_frame", "cube_grasp_yaws"]

PHASES = ("approach", "descend", "grasp", "lift", "transport", "place", "release", "retreat")

POS_SCALE = 0.05   # m per unit action: the default OSC_POSE output limit
ROT_SCALE = 0.5    # rad per unit action
OPEN, CLOSE = -1.0, 1.0
_EXPERT_STREAM = 0x5EED  # separates the expert's random stream from the env's for the same seed


# ---------------------------------------------------------------------------------------------------
# Small rotation helpers (numpy only)
# ---------------------------------------------------------------------------------------------------

def quat_to_mat(q_xyzw: np.ndarray) -> np.ndarray:
    """(4,) quaternion (x, y, z, w) -> (3, 3) rotation matrix."""
    x, y, z, w = np.asarray(q_xyzw, dtype=float) / np.linalg.norm(q_xyzw)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def mat_to_rotvec(R: np.ndarray) -> np.ndarray:
    """(3, 3) rotation matrix -> (3,) axis * angle, angle in [0, pi]."""
    # Rotation matrix -> unit quaternion (w, v) by the largest-diagonal (Shepperd) method, then
    # axis-angle = 2 * atan2(|v|, w) * v / |v|.
    t = np.trace(R)
    if t > 0:
        s = 2.0 * np.sqrt(t + 1.0)
        w, v = 0.25 * s, np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / s
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        v = np.empty(3)
        v[i] = 0.25 * s
        v[j] = (R[j, i] + R[i, j]) / s
        v[k] = (R[k, i] + R[i, k]) / s
        w = (R[k, j] - R[j, k]) / s
    if w < 0:
        w, v = -w, -v
    n = np.linalg.norm(v)
    return np.zeros(3) if n < 1e-12 else 2.0 * np.arctan2(n, w) * v / n


def yaw_of(R: np.ndarray) -> float:
    """Heading of a frame's x axis in the world xy plane (rad)."""
    return float(np.arctan2(R[1, 0], R[0, 0]))


def wrap(angle: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return float((angle + np.pi) % (2 * np.pi) - np.pi)


def down_frame(yaw: float) -> np.ndarray:
    """(3, 3) hand frame pointing straight down, its x axis at heading ``yaw``."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ np.diag([1.0, -1.0, -1.0])


def cube_grasp_yaws(cube_yaw: float, hand_yaw: float, max_turn: float) -> list[float]:
    """The cube's four yaw-symmetric grasp headings (90 deg apart) that are within ``max_turn`` rad of
    the hand's current heading, nearest first (the nearest is always within 45 deg)."""
    options = [hand_yaw + wrap(cube_yaw + k * np.pi / 2 - hand_yaw) for k in range(4)]
    options.sort(key=lambda a: abs(a - hand_yaw))
    return [a for i, a in enumerate(options) if i == 0 or abs(a - hand_yaw) <= max_turn]


# ---------------------------------------------------------------------------------------------------
# Experts
# ---------------------------------------------------------------------------------------------------

class PickExpert:
    """Shared machinery: per-episode style, phase bookkeeping, pauses, and the action law."""

    phases: tuple[str, ...] = ()
    cube_key = "cube"

    def __init__(self, pause_prob: float = 0.3, max_pause: int = 4):
        if not 0.0 <= pause_prob <= 1.0:
            raise ValueError(f"{type(self).__name__}: pause_prob must be in [0, 1], got {pause_prob}.")
        if max_pause < 0:
            raise ValueError(f"{type(self).__name__}: max_pause must be >= 0, got {max_pause}.")
        self.pause_prob, self.max_pause = pause_prob, max_pause
        self.phase, self.done, self.retries, self.t = "approach", False, 0, 0
        self._rng = None

    # -- per-episode set-up -------------------------------------------------------------------------
    def reset(self, obs: dict, rng: np.random.Generator) -> None:
        """Start a new episode from its first observation; ``rng`` draws this demo's style."""
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"{type(self).__name__}.reset: rng must be a np.random.Generator, "
                             f"e.g. np.random.default_rng(seed); got {type(rng).__name__}.")
        self._rng = rng
        self.speed = rng.uniform(0.6, 1.0)             # max translation per step, in action units
        self.approach_height = rng.uniform(0.06, 0.12)  # m above the grasp point
        self.lift_height = rng.uniform(0.08, 0.14)      # m the cube rises before Lift is done
        self.grasp_steps = int(rng.integers(6, 10))     # steps to close the fingers, holding still
        self.table_z = float(obs[f"{self.cube_key}_pos"][2])  # cube centre at rest
        self.retries, self.t, self.done = 0, 0, False
        self.grasp_yaw = self._choose_yaw(obs, rng)
        self._enter("approach")

    def _choose_yaw(self, obs: dict, rng: np.random.Generator) -> float:
        raise NotImplementedError

    def _enter(self, phase: str) -> None:
        self.phase, self._phase_t = phase, 0
        self._pause = int(self._rng.integers(1, self.max_pause + 1)) \
            if self.max_pause and self._rng.random() < self.pause_prob else 0

    # -- action law ---------------------------------------------------------------------------------
    def _action(self, obs: dict, target_pos: np.ndarray, gripper: float, speed: float | None = None) -> np.ndarray:
        """Move toward ``target_pos`` (3,) with the hand pointing down at ``self.grasp_yaw``."""
        R = quat_to_mat(obs["robot0_eef_quat"])
        rot = mat_to_rotvec(down_frame(self.grasp_yaw) @ R.T) / ROT_SCALE
        move = (np.asarray(target_pos) - obs["robot0_eef_pos"]) / POS_SCALE
        limit = self.speed if speed is None else speed
        n = np.linalg.norm(move)
        if n > limit:
            move *= limit / n
        if self._pause:  # hold still for a moment: demos with hesitations
            self._pause -= 1
            move = np.zeros(3)
        return np.concatenate([move, np.clip(rot, -1, 1), [gripper]]).astype(np.float64)

    @staticmethod
    def _yaw_error(obs: dict, yaw: float) -> float:
        return abs(wrap(yaw_of(quat_to_mat(obs["robot0_eef_quat"])) - yaw))

    @staticmethod
    def _grip_width(obs: dict) -> float:
        """Finger opening (m): about 0.08 open, 0.04 on a 4 cm cube, 0.002 closed on nothing."""
        q = obs["robot0_gripper_qpos"]
        return float(q[0] - q[1])

    def act(self, obs: dict) -> np.ndarray:
        """(7,) action for this observation; advances the phase machine."""
        if self._rng is None:
            raise RuntimeError(f"{type(self).__name__}.act called before reset(obs, rng).")
        self.t += 1
        self._phase_t += 1
        return self._step(obs)

    # -- the pick part both tasks share -------------------------------------------------------------
    def _pick(self, obs: dict) -> np.ndarray | None:
        """approach, descend, grasp, lift: the action, or None once the cube is up (lift done)."""
        cube = obs[f"{self.cube_key}_pos"]
        eef = obs["robot0_eef_pos"]
        grasp_point = cube + np.array([0.0, 0.0, self.grasp_dz])
        if self.phase == "approach":
            above = grasp_point + np.array([0.0, 0.0, self.approach_height])
            if (np.linalg.norm((above - eef)[:2]) < 0.01 and abs(above[2] - eef[2]) < 0.03
                    and self._yaw_error(obs, self.grasp_yaw) < 0.1):
                self._enter("descend")
            else:
                return self._action(obs, above, OPEN)
        if self.phase == "descend":
            if abs(grasp_point[2] - eef[2]) < 0.008 and np.linalg.norm((grasp_point - eef)[:2]) < 0.008:
                self._enter("grasp")
            else:
                # slow down near the cube: a fast descent knocks it
                slow = min(self.speed, 0.3 + 10 * abs(grasp_point[2] - eef[2]))
                return self._action(obs, grasp_point, OPEN, speed=slow)
        if self.phase == "grasp":
            if self._phase_t > self.grasp_steps:
                self._enter("lift")
                self._lift_start_z = float(eef[2])
            else:
                return self._action(obs, grasp_point, CLOSE, speed=0.2)
        if self.phase == "lift":
            if eef[2] - self._lift_start_z > 0.04 and cube[2] - self.table_z < 0.01:
                self.retries += 1  # the cube stayed behind: open and try again
                self._enter("approach")
                return self._action(obs, eef + np.array([0.0, 0.0, 0.05]), OPEN)
            if cube[2] - self.table_z >= self.lift_height - 0.01:
                return None
            target = np.array([eef[0], eef[1], self.table_z + self.grasp_dz + self.lift_height + 0.02])
            return self._action(obs, target, CLOSE)
        raise AssertionError(f"_pick called in phase {self.phase!r}")  # pragma: no cover


def expert_rng(seed: int) -> np.random.Generator:
    """The generator an expert draws episode ``seed``'s style from (independent of the env's)."""
    return np.random.default_rng([_EXPERT_STREAM, int(seed)])


def run_episode(env, expert, seed: int, max_steps: int = 300, extra_steps: int = 0) -> dict:
    """Run ``expert`` for one seeded episode of ``env``.

    Stops when the expert is done (then runs ``extra_steps`` more of holding still) or at ``max_steps``.

    Returns:
        dict with
            success (bool): ``env._check_success()`` at the last step
            steps (int): T, the number of actions taken
            actions: (T, 7) float array
            phases: list of T phase names, the phase each action was chosen in
            first_success (int | None): first step (1-based) after which the task was solved
            failure_phase (str | None): the phase the expert was in when a failed episode ended
            retries (int): failed grasps the expert recovered from
            seed (int)
    """
    if max_steps <= 0:
        raise ValueError(f"run_episode: max_steps must be > 0, got {max_steps}.")
    from ..seeding import reset_seeded   # here: the experts (and the task table) import without robosuite's GL set-up

    obs = reset_seeded(env, seed)
    expert.reset(obs, expert_rng(seed))
    actions, phases, first_success, tail = [], [], None, None
    for t in range(max_steps):
        a = expert.act(obs)
        actions.append(a)
        phases.append(expert.phase)
        obs, _, _, _ = env.step(a)
        if first_success is None and env._check_success():
            first_success = t + 1
        if expert.done:
            tail = extra_steps if tail is None else tail - 1
            if tail <= 0:
                break
    success = bool(env._check_success())
    return dict(success=success, steps=len(actions), actions=np.asarray(actions, dtype=np.float64).reshape(-1, 7),
                phases=phases, first_success=first_success, failure_phase=None if success else expert.phase,
                retries=expert.retries, seed=int(seed))
