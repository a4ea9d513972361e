"""Driving a robot by keyboard, and what a keyboard's coarse commands do to a grasp.

With a screen, robosuite's own keyboard demo drives the myCobot once dp_lab has registered it::

    python -m dp_lab.teleop.keyboard --robot MyCobot          # robosuite's demo_device_control, Lift

(W/S/A/D/R/F move the hand, Z/X, T/G, C/V turn it, space toggles the gripper; robosuite prints the
keys.) A keyboard sends one fixed-size step per key and usually one key at a time. The summer report
found the myCobot hard to drive this way. :class:`KeyboardLikeExpert` puts a number on it: the
scripted expert, but with its commands squeezed through a keyboard (one axis at a time, fixed step
sizes). Its intentions are perfect, so whatever it loses is the keyboard's fault.
"""

from __future__ import annotations

import sys


from ..sim.tasks.keyboard import KeyboardLikeExpert

__all__ = ["KeyboardLikeExpert", "key_press_cm", "main"]   # KeyboardLikeExpert lives in sim.tasks.keyboard


def key_press_cm(env, pos_step: float, axis: int = 0, seed: int = 0) -> float:
    """How far one key press moves the grip site, in cm (notebook 05).

    Rests 10 steps with the gripper open, presses one translation key once (``pos_step`` on ``axis``
    0, 1 or 2: one step), releases it and lets the hand settle for 20 steps. The controller's goal
    moves ``pos_step`` x 5 cm; the hand covers only part of that before the released key's next goal
    (where the hand is then) stops it.
    """
    import numpy as np

    from ..sim.envs import reset_seeded

    if axis not in (0, 1, 2):
        raise ValueError(f"key_press_cm: axis must be 0, 1 or 2 (x, y, z), got {axis!r}")
    obs = reset_seeded(env, seed)
    rest = np.zeros(env.action_dim)
    rest[-1] = -1                      # no motion, gripper open
    for _ in range(10):
        obs, *_ = env.step(rest)
    start = obs["robot0_eef_pos"].copy()
    press = rest.copy()
    press[axis] = pos_step
    env.step(press)
    for _ in range(20):                # released: each step's goal is where the hand is then
        obs, *_ = env.step(rest)
    return 100 * float(np.linalg.norm(obs["robot0_eef_pos"] - start))


def main(argv: list[str] | None = None) -> int:
    """``python -m dp_lab.teleop.keyboard [--robot MyCobot] [robosuite demo_device_control args]``."""
    import argparse
    import runpy

    p = argparse.ArgumentParser(description="keyboard teleoperation (needs a screen): robosuite's "
                                "demo_device_control with dp_lab's robots registered")
    p.add_argument("--robot", default="MyCobot")
    p.add_argument("--environment", default="Lift")
    args, rest = p.parse_known_args(argv)
    import robosuite  # noqa: F401  (import dp_lab's hook registers MyCobot as robosuite loads)

    from ..robots import register
    register()
    controller = []
    if args.robot == "MyCobot" and "--controller" not in rest:  # robosuite cannot find our default itself
        from ..robots.mycobot import ASSETS
        controller = ["--controller", str(ASSETS / "default_mycobot.json")]
    sys.argv = ["demo_device_control", "--environment", args.environment, "--robots", args.robot,
                "--device", "keyboard", *controller, *rest]
    runpy.run_module("robosuite.demos.demo_device_control", run_name="__main__")
    return 0


if __name__ == "__main__":
    sys.exit(main())
