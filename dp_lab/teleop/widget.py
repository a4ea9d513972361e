"""The teleop widget for Jupyter, JupyterLab, VS Code and Colab, on anywidget.

    from dp_lab.teleop import TeleopWidget
    w = TeleopWidget(task="Lift", out="demos/human.hdf5", size=128)
    w                                   # click the view, hold W, A, S, D, R, F; space closes the gripper
    w.close()                           # stops the simulator thread
    TeleopWidget(task="PushT", out="demos/pusht_human.hdf5", size=256)   # press and drag: the agent follows

On Colab, custom widgets need Colab's custom widget manager; the widget turns it on itself. Frames travel over the kernel's comm channel as JPEG
buffers; ``benchmarks/bench_teleop.py`` measures what that costs.
"""

from __future__ import annotations

import sys
from pathlib import Path

import anywidget
import traitlets

from .pointer import config_message, open_session

__all__ = ["TeleopWidget"]

STATIC = Path(__file__).parent / "static"


def _colab_widgets_on() -> bool:
    """On Colab, turn on its custom widget manager, without which third-party widgets do not show."""
    colab = sys.modules.get("google.colab")
    output = getattr(colab, "output", None) if colab is not None else None
    if output is None:
        try:
            from google.colab import output      # Colab's own, imported on first use
        except ImportError:                      # not Colab (or a stand-in module, as in the tests)
            return False
    output.enable_custom_widget_manager()
    return True


class TeleopWidget(anywidget.AnyWidget):
    """A live camera view you drive with the keyboard or a gamepad (Push-T: with the mouse); saved
    episodes go to ``out``.

    Takes :class:`~dp_lab.teleop.session.TeleopSession`'s arguments (task, robot, out, size, camera,
    controls, max_steps). ``status`` holds the last episode status the view showed.
    """

    _esm = STATIC / "teleop.js"
    _css = STATIC / "teleop.css"
    status = traitlets.Dict().tag(sync=False)

    def __init__(self, task: str = "Lift", robot: str = "Panda", out: str | Path = "demos/human.hdf5",
                 size: int = 128, **session_kwargs):
        _colab_widgets_on()
        super().__init__()
        self.session = open_session(task, robot=robot, out=out, size=size, on_frame=self._frame, **session_kwargs)
        self.on_msg(self._on_msg)

    def _on_msg(self, _widget, content: dict, _buffers) -> None:
        try:
            if isinstance(content, dict) and content.get("type") == "hello":
                self.send(config_message(self.session))
                content = {"type": "frame"}
            self.session.send(content)
        except ValueError as exc:   # a message off the schema (dp_lab.teleop.messages): the front end is told
            self.send({"type": "error", "message": str(exc)[:300]})

    def _frame(self, jpeg: bytes, status: dict) -> None:
        self.status = status
        self.send({"type": "frame", "status": status}, buffers=[jpeg])

    def close(self) -> None:
        self.session.close()
        super().close()
