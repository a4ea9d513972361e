"""A JupyterLab or Notebook 7 server on 127.0.0.1 for a browser to open, started and stopped by the caller.

    with jupyter_server("lab", folder) as base:          # base: "http://127.0.0.1:<port>"
        page.goto(notebook_url(base, "lab", "t.ipynb"))
        run_first_cell(page, base, "t.ipynb")

Used by tests/test_teleop.py (the widget in a real notebook front end) and benchmarks/bench_teleop.py.
The server gets its own config and runtime folders, a fixed token, no update checks and no news, so it
neither reads nor changes the user's Jupyter settings.
"""

from __future__ import annotations

import contextlib
import os
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path
from typing import Iterator

TOKEN = "dp-lab-test"


@contextlib.contextmanager
def jupyter_server(app: str, root: Path, timeout: float = 60.0) -> Iterator[str]:
    """Run ``jupyter lab`` or ``jupyter notebook`` serving ``root``; yields its base URL."""
    if app not in ("lab", "notebook"):
        raise ValueError(f"app must be 'lab' or 'notebook', got {app!r}")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with tempfile.TemporaryDirectory(prefix="dp_lab-jupyter-") as home:
        env = {**os.environ, "JUPYTER_CONFIG_DIR": f"{home}/config", "JUPYTER_RUNTIME_DIR": f"{home}/runtime"}
        log = open(f"{home}/server.log", "w")
        cmd = [sys.executable, "-m", "jupyter", app, "--no-browser", f"--port={port}", "--ip=127.0.0.1",
               f"--IdentityProvider.token={TOKEN}", "--ServerApp.allow_root=True", f"--ServerApp.root_dir={root}",
               "--LabApp.news_url=", "--LabServerApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate"]
        proc = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT)
        base = f"http://127.0.0.1:{port}"
        try:
            t0 = time.monotonic()
            while True:
                try:
                    urllib.request.urlopen(f"{base}/api/status?token={TOKEN}", timeout=2)
                    break
                except OSError:
                    if proc.poll() is not None or time.monotonic() - t0 > timeout:
                        raise RuntimeError(f"jupyter {app} did not start: {Path(log.name).read_text()[-2000:]}")
                    time.sleep(0.3)
            yield base
        finally:
            proc.terminate()
            try:
                proc.wait(15)
            except subprocess.TimeoutExpired:
                proc.kill()
            log.close()


def notebook_url(base: str, app: str, name: str) -> str:
    return f"{base}/{'lab/tree' if app == 'lab' else 'notebooks'}/{name}?token={TOKEN}"


def kernel_idle(base: str, name: str) -> bool:
    """Whether notebook ``name`` has a session on the server whose kernel has started and is idle."""
    import json

    with urllib.request.urlopen(f"{base}/api/sessions?token={TOKEN}", timeout=5) as r:
        sessions = json.load(r)
    return any(s.get("path") == name and s.get("kernel", {}).get("execution_state") == "idle" for s in sessions)


def run_first_cell(page, base: str, name: str, timeout: float = 60.0) -> None:
    """Wait for notebook ``name`` (the page shows it) and its kernel, then run its first cell."""
    editor = ".jp-Notebook .jp-Cell .jp-InputArea-editor"      # one notebook open: one server per notebook
    page.wait_for_selector(editor, timeout=timeout * 1000)
    t0 = time.monotonic()
    while not kernel_idle(base, name):
        if time.monotonic() - t0 > timeout:
            raise RuntimeError("the notebook's kernel did not start")
        time.sleep(0.3)
    page.wait_for_timeout(1000)                  # the page connects to the kernel it was told of
    page.click(editor)
    page.keyboard.press("Shift+Enter")
