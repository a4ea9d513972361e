"""Run-time switches read from the environment, in one place.

``DP_LAB_FAST=1`` shrinks epochs, steps and episodes so every notebook runs in seconds under CI.
The README's numbers come from full runs (the variable unset).
"""

import os

__all__ = ["FAST", "is_fast"]


def is_fast() -> bool:
    return os.environ.get("DP_LAB_FAST", "0").strip().lower() not in ("", "0", "false", "no")


FAST: bool = is_fast()
