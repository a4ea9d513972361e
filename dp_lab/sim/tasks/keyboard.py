"""An expert through a keyboard: the scripted expert's commands squeezed into key presses.

A keyboard sends one fixed-size step per key and usually one key at a time, as robosuite's keyboard
teleop does (the summer report recorded its demos so). :class:`KeyboardLikeExpert` wraps any scripted
expert that way. Its intentions are perfect, so whatever it loses is the keyboard's fault: notebook
05 measures it on two arms, and ``collect --keyboard`` (``record_demos(keyboard=True)``) records demos
with it, at :data:`KEYBOARD_STEPS`, for the report study (notebook 03, :mod:`dp_lab.studies.report`).
"""

from __future__ import annotations

import numpy as np

__all__ = ["KeyboardLikeExpert", "KEYBOARD_STEPS"]

# a keyboard-like operator's key: 0.2 action units of translation (1 cm of OSC goal), 0.2 of yaw (0.1 rad),
# as notebook 05 drives the arms
KEYBOARD_STEPS = {"pos_step": 0.2, "rot_step": 0.2}


class KeyboardLikeExpert:
    """Wraps a scripted expert; each action keeps one key's worth of motion.

    Per step, the largest of the expert's translation commands becomes one key press of
    ``pos_step`` (action units; 1 unit moves the OSC goal 0.05 m, and the hand, released, covers about a quarter of it) in its direction, or nothing if it is under
    half a step; the yaw command likewise becomes ``rot_step`` (1 unit is 0.5 rad) or nothing, and
    only when no translation key is pressed. The other rotations and the gripper pass through.
    """

    def __init__(self, expert, pos_step: float = 0.5, rot_step: float = 0.5):
        if pos_step <= 0 or rot_step <= 0:
            raise ValueError(f"KeyboardLikeExpert: steps must be > 0, got pos_step={pos_step}, rot_step={rot_step}")
        self.expert, self.pos_step, self.rot_step = expert, float(pos_step), float(rot_step)

    def __getattr__(self, name):  # phase, done, ... are the expert's
        return getattr(self.expert, name)

    def reset(self, obs: dict, rng: np.random.Generator) -> None:
        self.expert.reset(obs, rng)

    def act(self, obs: dict) -> np.ndarray:
        a = np.array(self.expert.act(obs), dtype=np.float64)
        out = a.copy()
        out[:3] = 0.0
        i = int(np.argmax(np.abs(a[:3])))
        if abs(a[i]) >= self.pos_step / 2:
            out[i] = np.sign(a[i]) * self.pos_step
            out[5] = 0.0
        else:
            out[5] = np.sign(a[5]) * self.rot_step if abs(a[5]) >= self.rot_step / 2 else 0.0
        return out
