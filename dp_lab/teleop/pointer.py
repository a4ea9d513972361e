"""Mouse teleop for a task that steps itself (Push-T): the agent follows the pointer, as the paper's
operators' did.

    session = PointerSession("PushT", out="demos/pusht_human.hdf5", size=256, on_frame=show)
    session.send({"type": "pointer", "seq": 1, "x": 0.5, "y": 0.6, "down": True})   # pressed over the view
    session.send({"type": "save", "force": False})                                  # demo_N appended

While the button is held over the view, the env's thread steps at the task's rate (Push-T: 10 Hz)
with the pointer's place as the action (the view's x and y in [0, 1], times the table's 512 px);
let go, it pauses, so an episode records no idle time while you think. Each step's state, action
and observations are kept in memory; save appends the episode to ``out`` through
:func:`dp_lab.data.self_recorded.append_self_recorded` (the file rewritten beside itself and renamed
over whole, so an interrupted save leaves it as it was). The same front end (``static/teleop.js``)
and messages (:mod:`.messages`) as the keyboard session; the server and the widget pick this
session for a task with its own env factory.
"""

from __future__ import annotations

import queue
import threading
import time
from pathlib import Path
from typing import Callable

import numpy as np

from .messages import check_message
from .session import HUMAN_SEEDS_START, jpeg

__all__ = ["PointerSession", "POINTER_HELP", "TABLE_PX", "open_session", "config_message"]

TABLE_PX = 512.0
POINTER_HELP = [["press and drag", "the agent (blue disc) follows the pointer"],
                ["let go", "the scene waits for you"]]


class PointerSession:
    """Drive ``task`` (one with its own factory, as Push-T) with the mouse; see the module docstring."""

    pointer = True                       # the front end sends pointer messages, not keys

    def __init__(self, task: str = "PushT", robot: str | None = None, out: str | Path = "demos/pusht_human.hdf5",
                 size: int = 256, on_frame: Callable[[bytes, dict], None] | None = None, max_steps: int = 1200,
                 **_ignored):
        from ..config.checks import check_count
        from ..data.demo_files import count_demos
        from ..data.self_recorded import check_self_appendable
        from ..sim.tasks import get_task

        self.task = get_task(task, "PointerSession")
        if self.task.make_env is None:
            raise ValueError(f"PointerSession: {task} is a robosuite task; drive it with keys (TeleopSession)")
        check_count("size", size, 32, 1024)
        check_count("max_steps", max_steps, 1, 100_000)
        self.size, self.max_steps, self.out = size, max_steps, Path(out)
        check_self_appendable(self.out, self.task)            # a foreign file is refused before anything runs
        self.saved = count_demos(self.out)
        self.saved_now = 0
        self.seed = HUMAN_SEEDS_START + sum(self.saved.values())
        self.on_frame = on_frame or (lambda frame, status: None)
        self.seq, self.down, self.target, self.message = 0, False, None, ""
        self._inbox: queue.Queue = queue.Queue(maxsize=256)
        self.env = self.task.make_env()
        self._lock = threading.Lock()
        self._reset(self.seed)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="dp_lab-pointer", daemon=True)
        self._thread.start()

    # -- the front end's side ------------------------------------------------------------------
    def send(self, msg: dict) -> None:
        """Queue a message of :mod:`.messages`' schema (a bad one is a one-line ValueError)."""
        msg = check_message(msg)
        try:
            self._inbox.put_nowait(msg)
        except queue.Full:
            raise ValueError("teleop: 256 messages are waiting for the simulator; send fewer") from None

    def release(self) -> None:
        """Let go (a client went away: the agent stops)."""
        self._inbox.put({"type": "pointer", "seq": self.seq, "x": 0.0, "y": 0.0, "down": False})

    def close(self, timeout: float = 10.0) -> None:
        self._stop.set()
        self._thread.join(timeout)
        self.env.close()

    # -- the env's thread ------------------------------------------------------------------------
    def _run(self) -> None:
        period, next_step = 1.0 / self.task.control_freq, 0.0
        while not self._stop.is_set():
            try:
                msg = self._inbox.get(timeout=max(0.0, next_step - time.perf_counter()) if self.down else 0.1)
            except queue.Empty:
                msg = None
            if msg is not None:
                self._handle(msg)
                continue
            if self.down and time.perf_counter() >= next_step:
                next_step = max(next_step + period, time.perf_counter())
                self._step()

    def _handle(self, msg: dict) -> None:
        kind = msg["type"]
        try:
            if kind == "pointer":
                self.seq, self.down = msg["seq"], msg["down"]
                self.target = np.array([msg["x"], msg["y"]]) * TABLE_PX
                if self.down:
                    return            # the next step takes it
            elif kind == "reset":
                self.message = f"new episode, seed {self.seed + 1}"
                self._reset(self.seed + 1)
            elif kind == "discard":
                self.message = f"discarded; seed {self.seed} again"
                self._reset(self.seed)
            elif kind == "save":
                self._save(msg["force"])
        except Exception as exc:  # noqa: BLE001 - shown to the learner; the session goes on
            self.message = f"error: {exc}"
        self._show()

    def _reset(self, seed: int) -> None:
        from ..sim.envs import reset_seeded

        self.seed = seed
        self.obs = reset_seeded(self.env, seed)
        self.states, self.actions, self.frames = [], [], []
        self.started, self.down = None, False
        self._show()

    def _step(self) -> None:
        if len(self.actions) >= self.max_steps:
            self.down = False
            self.message = f"this episode is at its {self.max_steps}-step limit: save it or reset"
            return self._show()
        if self.started is None:
            self.started = time.perf_counter()
        self.states.append(self.env.get_state())
        self.actions.append(self.target.copy())
        self.frames.append(self.obs)
        self.obs, _, _, _ = self.env.step(self.target)
        self._show()

    def _save(self, force: bool) -> None:
        from ..data.self_recorded import append_self_recorded

        if not self.actions:
            self.message = "nothing to save yet: press and drag the agent first"
        elif not self.env._check_success() and not force:
            self.message = "not a success yet: push the T onto the green target, or save anyway to keep a failure"
        else:
            demo = {"states": np.asarray(self.states), "actions": np.asarray(self.actions),
                    "obs": {k: np.stack([f[k] for f in self.frames]) for k in self.frames[0]},
                    "attrs": {"seed": int(self.seed), "source": "human", "device": "mouse",
                              "success": bool(self.env._check_success()), "coverage": float(self.env.coverage())}}
            append_self_recorded(self.out, [demo], self.task)
            self.saved["human"] = self.saved.get("human", 0) + 1
            self.saved_now += 1
            self.message = f"saved demo {sum(self.saved.values())} ({len(self.actions)} steps) to {self.out}"
            self._reset(self.seed + 1)

    def status(self) -> dict:
        return {"task": self.task.name, "robot": None, "device": "mouse", "seed": self.seed, "steps": len(self.actions),
                "elapsed_s": 0.0 if self.started is None else round(time.perf_counter() - self.started, 1),
                "success": bool(self.env._check_success()), "coverage": round(self.env.coverage(), 4),
                "saved": dict(self.saved), "out": str(self.out), "seq": self.seq, "message": self.message,
                "active": bool(self.down), "eef": [round(float(v), 2) for v in self.obs["agent_pos"]],
                "size": self.size}

    def _show(self) -> None:
        self.on_frame(jpeg(self.env.render_view(self.size)), self.status())


def open_session(task: str = "Lift", **kwargs):
    """The session for ``task``: by mouse (:class:`PointerSession`) for a task with its own env factory
    (Push-T), else by keys and gamepad (:class:`~dp_lab.teleop.session.TeleopSession`)."""
    from ..sim.tasks import get_task
    from .session import TeleopSession

    return (PointerSession if get_task(task, "teleop").make_env is not None else TeleopSession)(task=task, **kwargs)


def config_message(session) -> dict:
    """What the front end is told first: its help table, its view's size, and whether it is driven by the pointer."""
    from .controls import HELP

    pointer = getattr(session, "pointer", False)
    return {"type": "config", "help": POINTER_HELP if pointer else HELP, "size": session.size, "pointer": pointer}
