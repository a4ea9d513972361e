"""From keys held and gamepad sticks to one OSC action: the whole mapping, in one place.

The browser sends what is held (key names, the gamepad's axes and buttons); this module turns it into
robosuite's delta action, (7,) = [dx, dy, dz, dax, day, daz, gripper] in [-1, 1], the action every
course policy is trained on. Held keys move the hand for as long as they are held, at a speed, not
by one fixed step per press (robosuite's keyboard device), so holding W glides the hand.

Keys, as seen in the default view (robosuite's ``agentview``, facing the robot)::

    W / S  or  up / down       away from you / towards you      (-x / +x)
    A / D  or  left / right    left / right                     (-y / +y)
    R / F                      up / down                        (+z / -z)
    Z / X,  T / G,  C / V      turn about x, y, z               (the hand's roll, pitch, yaw)
    space                      close / open the gripper (a toggle)
    shift (held)               slow: a third of the speed, for the last centimetres

A gamepad (the browser's Gamepad API, "standard" mapping): the left stick moves the hand in the
table's plane, the right stick's vertical axis raises and lowers it and its horizontal axis turns it,
A (button 0) toggles the gripper, the left trigger (button 6) held slows it down. Stick readings under
the dead zone are zero, and the rest of the range is rescaled, so a stick at rest never drifts.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

__all__ = ["Controls", "KEYS", "HELP", "command", "dead_zone"]

# key name (the browser's KeyboardEvent.key, lower-cased) -> (action index, sign)
KEYS: dict[str, tuple[int, int]] = {
    "w": (0, -1), "s": (0, +1), "a": (1, -1), "d": (1, +1), "r": (2, +1), "f": (2, -1),
    "arrowup": (0, -1), "arrowdown": (0, +1), "arrowleft": (1, -1), "arrowright": (1, +1),
    "z": (3, +1), "x": (3, -1), "t": (4, +1), "g": (4, -1), "c": (5, +1), "v": (5, -1),
}
TOGGLE_KEY, SLOW_KEY = " ", "shift"
PAD_TOGGLE, PAD_SLOW = 0, 6            # standard mapping: A, left trigger

HELP = [("W S / ↑ ↓", "away / towards you"), ("A D / ← →", "left / right"), ("R F", "up / down"),
        ("Z X · T G · C V", "turn the hand"), ("space", "close / open the gripper"), ("shift", "slow (hold)"),
        ("gamepad", "left stick: move · right stick: up/down, turn · A: gripper · LT: slow")]


@dataclass(frozen=True)
class Controls:
    """How fast held inputs move the hand. One action unit moves the OSC goal 5 cm (0.5 rad) per step."""
    pos_speed: float = 0.6      # action units on x, y, z while a key is held (the hand ~ 10 cm/s at 20 Hz)
    rot_speed: float = 0.4      # action units on the rotation axes
    slow: float = 1 / 3         # speed factor while shift or the left trigger is held
    dead_zone: float = 0.15     # stick deflection (0..1) read as zero

    def __post_init__(self):
        for name in ("pos_speed", "rot_speed", "slow"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0 < v <= 1):
                raise ValueError(f"Controls.{name} must be in (0, 1], got {v!r}")
        if not (isinstance(self.dead_zone, (int, float)) and 0 <= self.dead_zone < 1):
            raise ValueError(f"Controls.dead_zone must be in [0, 1), got {self.dead_zone!r}")


def dead_zone(x: float, y: float, zone: float) -> tuple[float, float]:
    """A stick's (x, y) with a radial dead zone: 0 inside ``zone``, rescaled to reach 1 at full tilt."""
    m = float(np.hypot(x, y))
    if m <= zone:
        return 0.0, 0.0
    scale = min(1.0, (m - zone) / (1 - zone)) / m
    return x * scale, y * scale


def command(keys: Sequence[str], pad: Mapping | None, gripper_closed: bool,
            controls: Controls = Controls()) -> np.ndarray:
    """The action for what is held now.

    Args:
        keys: names of the keys held (KeyboardEvent.key; case is ignored; unknown keys are ignored).
        pad: None, or {"axes": [lx, ly, rx, ry, ...] in [-1, 1] (y down is +), "buttons": [values 0..1]}.
        gripper_closed: the gripper toggle's state.

    Returns:
        (7,) float64 in [-1, 1]: arm deltas, then +1 (close) or -1 (open).
    """
    held = {k.lower() for k in keys}
    a = np.zeros(7)
    for k in held:
        if k in KEYS:
            i, sign = KEYS[k]
            a[i] += sign
    a[:6] = np.clip(a[:6], -1, 1)
    slow = SLOW_KEY in held
    if pad:
        axes = [float(v) for v in pad.get("axes", [])] + [0.0] * 4
        buttons = [float(v) for v in pad.get("buttons", [])]
        lx, ly = dead_zone(axes[0], axes[1], controls.dead_zone)
        rx, ry = dead_zone(axes[2], axes[3], controls.dead_zone)
        a[0] += ly                  # stick down (towards you) is +y in the API and +x on the table
        a[1] += lx
        a[2] += -ry                 # right stick up raises the hand
        a[5] += -rx                 # right stick right turns the hand clockwise, seen from above
        slow = slow or (len(buttons) > PAD_SLOW and buttons[PAD_SLOW] > 0.5)
    speed = controls.slow if slow else 1.0
    a[:3] = np.clip(a[:3], -1, 1) * controls.pos_speed * speed
    a[3:6] = np.clip(a[3:6], -1, 1) * controls.rot_speed * speed
    a[6] = 1.0 if gripper_closed else -1.0
    return a
