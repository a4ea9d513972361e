"""``python -m dp_lab <command>``: the command line lives in :mod:`dp_lab.cli`."""

import signal
import sys

from .cli.main import build_parser, main

__all__ = ["build_parser", "main"]


def _forget_handled_interrupt() -> None:
    """main() handles every Ctrl-C itself. But CPython 3.11 also remembers one that passed through C
    code during an import (``_Py_UnhandledKeyboardInterrupt``), even once Python code has handled it,
    and then ends the process with SIGINT at exit: an "interrupted: nothing written" run exited -2 in
    3 of 24 timed interrupts, not 2. Clear that note where this Python keeps it; elsewhere, no-op."""
    try:
        import ctypes
        ctypes.c_int.in_dll(ctypes.pythonapi, "_Py_UnhandledKeyboardInterrupt").value = 0
    except (AttributeError, ValueError, OSError):
        pass


if __name__ == "__main__":
    code = main()
    signal.signal(signal.SIGINT, signal.SIG_IGN)   # done: a Ctrl-C while Python shuts down changes nothing
    _forget_handled_interrupt()
    sys.exit(code)
