"""What a teleop front end may send, checked before the simulator's thread sees it.

One schema for the notebook widget and the local page (both call :meth:`TeleopSession.send`)::

    {"type": "hello"}                                       the page opened: send the config and a frame
    {"type": "frame"}                                       send the view again
    {"type": "input", "seq": n, "keys": [...], "pad": ..., "device": "keyboard" | "gamepad"}
    {"type": "toggle", "seq": n}                            the gripper
    {"type": "reset"} | {"type": "discard"}                 a new seed | this seed again
    {"type": "save", "force": bool}                         append this episode to the demo file
    {"type": "pointer", "seq": n, "x": x, "y": y, "down": bool}   the mouse over the view (x, y in [0, 1]
                                                            from its top left), for Push-T (.pointer)

``keys`` is at most 32 key names of at most 24 characters; ``pad`` is None or {"axes": at most 16
numbers in [-1, 1], "buttons": at most 32 numbers in [0, 1]}, every number finite; ``seq`` a whole
number in [0, 2**53]. Anything else is a :class:`ValueError` of one line, sent back to that client;
the session never sees it, so nothing a client sends can stop the simulator's thread.
"""

from __future__ import annotations

import math
import numbers

__all__ = ["TYPES", "check_message"]

TYPES = ("hello", "frame", "input", "toggle", "reset", "discard", "save", "pointer")
DEVICES = ("keyboard", "gamepad")
MAX_KEYS, MAX_KEY_CHARS, MAX_AXES, MAX_BUTTONS, MAX_SEQ = 32, 24, 16, 32, 2**53


def _numbers(name: str, values, n: int, lo: float, hi: float) -> list[float]:
    if not isinstance(values, list) or len(values) > n:
        raise ValueError(f"teleop: {name} must be a list of at most {n} numbers")
    out = []
    for v in values:
        if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v) or not lo <= v <= hi:
            raise ValueError(f"teleop: {name} holds {v!r}; each must be a finite number in [{lo:g}, {hi:g}]")
        out.append(float(v))
    return out


def _seq(msg: dict) -> int:
    seq = msg.get("seq", 0)
    if isinstance(seq, bool) or not isinstance(seq, int) or not 0 <= seq <= MAX_SEQ:
        raise ValueError(f"teleop: seq must be a whole number in [0, 2**53], got {seq!r}")
    return seq


def check_message(msg) -> dict:
    """``msg`` checked against the schema above, as a new dict holding only its known fields."""
    if not isinstance(msg, dict) or msg.get("type") not in TYPES:
        kind = msg.get("type") if isinstance(msg, dict) else type(msg).__name__
        raise ValueError(f"teleop: unknown message {kind!r}; a message is one of {', '.join(TYPES)}")
    kind = msg["type"]
    if kind in ("hello", "frame", "reset", "discard"):
        return {"type": kind}
    if kind == "save":
        force = msg.get("force", False)
        if not isinstance(force, bool):
            raise ValueError(f"teleop: save's force must be true or false, got {force!r}")
        return {"type": "save", "force": force}
    if kind == "toggle":
        return {"type": "toggle", "seq": _seq(msg)}
    if kind == "pointer":
        x, y = _numbers("pointer's x, y", [msg.get("x"), msg.get("y")], 2, 0.0, 1.0)
        if not isinstance(msg.get("down"), bool):
            raise ValueError(f"teleop: pointer's down must be true or false, got {msg.get('down')!r}")
        return {"type": "pointer", "seq": _seq(msg), "x": x, "y": y, "down": msg["down"]}
    keys, pad, device = msg.get("keys", []), msg.get("pad"), msg.get("device", "keyboard")
    if (not isinstance(keys, list) or len(keys) > MAX_KEYS
            or not all(isinstance(k, str) and 0 < len(k) <= MAX_KEY_CHARS for k in keys)):
        raise ValueError(f"teleop: keys must be a list of at most {MAX_KEYS} key names, got {str(keys)[:80]}")
    if pad is not None:
        if not isinstance(pad, dict) or set(pad) - {"axes", "buttons"}:
            raise ValueError(f"teleop: pad must be null or {{axes, buttons}}, got {str(pad)[:80]}")
        pad = {"axes": _numbers("pad.axes", pad.get("axes", []), MAX_AXES, -1.0, 1.0),
               "buttons": _numbers("pad.buttons", pad.get("buttons", []), MAX_BUTTONS, 0.0, 1.0)}
    if device not in DEVICES:
        raise ValueError(f"teleop: device must be one of {', '.join(DEVICES)}, got {str(device)[:40]!r}")
    return {"type": "input", "seq": _seq(msg), "keys": list(keys), "pad": pad, "device": device}
