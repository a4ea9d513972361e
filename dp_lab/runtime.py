"""Run-time switches read from the environment, in one place.

``DP_LAB_FAST=1`` shrinks epochs, steps and episodes so every notebook runs in seconds under CI.
The README's numbers come from full runs (the variable unset).
"""

import os

__all__ = ["FAST", "is_fast"]


def is_fast() -> bool:
    return os.environ.get("DP_LAB_FAST", "0").strip().lower() not in ("", "0", "false", "no")


FAST: bool = is_fast()


import contextlib


@contextlib.contextmanager
def torch_threads(n: int):
    """Run a block with ``n`` intra-op threads. Batch-1 inference (a rollout's action chunks) is a
    stream of tiny ops: one thread avoids the thread pool's hand-offs, and does not stall when
    another process holds the second core (measured: 4 ms against 33 ms per U-Net forward then)."""
    import torch

    old = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(old)


def lazy_attributes(package: str, table: dict[str, str], namespace: dict):
    """A module ``__getattr__`` that imports ``name`` from ``package.<table[name]>`` on first use."""
    import importlib

    def __getattr__(name: str):
        if name in table:
            value = getattr(importlib.import_module(f"{package}.{table[name]}"), name)
            namespace[name] = value
            return value
        raise AttributeError(f"module {package!r} has no attribute {name!r}")
    return __getattr__
