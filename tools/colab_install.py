"""Install the course into a Colab runtime (or any Python that already has numpy 2 and torch).

    python tools/colab_install.py          # run by every notebook's first cell on Colab, from the clone

Colab's numpy 2 and torch stay as they are. robosuite 1.5.2 pins ``mink==0.0.5``, which pins numpy < 2,
but mink serves only robosuite's whole-body IK (the GR1 humanoid), which the course never uses: robosuite
imports it in a ``try`` and carries on without it. So robosuite is installed without its dependencies,
and the ones the course does use are installed beside it. The course's tests pass on numpy 2 this way
(.ci/run runs them in such an environment).

Rendering: a CPU runtime has no GPU driver behind EGL. The script tries EGL (Mesa's or a GPU's) and
then OSMesa; if neither works it installs OSMesa (``apt-get install libosmesa6``) and tries again.
``dp_lab.sim.envs`` then picks the backend that works in the notebook, and says which.

Exit codes: 0 installed; 1 a step failed (its output is shown, and the step named); 3 installed, but a
package the running notebook had already imported changed version, so the runtime must restart.
"""

from __future__ import annotations

import importlib.metadata as md
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# What the course needs beside what Colab has (torch, numpy, matplotlib, Pillow, scipy, opencv): the
# pins of environment.txt, and robosuite's own run-time needs without mink.
SKIP = {"torch", "numpy", "matplotlib", "jupyter", "pytest", "pytest-xdist", "coverage", "hypothesis", "sortedcontainers",
        "diffusers", "robosuite", "playwright", "nbclient", "nbconvert",
        "latex2mathml",   # the tests' tools, and the last four build and test the site: not the course
        "pyarrow"}        # Colab has its own (pandas needs it); the notebooks never write lerobot's format
ROBOSUITE_NEEDS = ["numba", "scipy", "termcolor", "Pillow", "opencv-python"]
WATCH = ["numpy", "torch", "scipy", "matplotlib"]   # already imported in a notebook: must not change


def pins() -> list[str]:
    out = []
    for line in (ROOT / "environment.txt").read_text().splitlines():
        line = line.split("#")[0].strip()
        if line and not line.startswith("-") and line.split("==")[0].lower() not in SKIP:
            out.append(line)
    return out


def versions() -> dict:
    found = {}
    for name in WATCH:
        try:
            found[name] = md.version(name)
        except md.PackageNotFoundError:
            found[name] = None
    return found


# pip's closing note on robosuite's own pins, which are left out on purpose (mink and its solver, and
# pynput, for robosuite's keyboard device): expected, so not shown as an ERROR to a learner
EXPECTED = ("pip's dependency resolver does not currently take into account", "robosuite 1.5.2 requires mink",
            "robosuite 1.5.2 requires pynput", "robosuite 1.5.2 requires qpsolvers")


def pip(*args: str, what: str) -> None:
    cmd = [sys.executable, "-m", "pip", "install", "-q", *args]
    print(f"installing {what} ...", flush=True)
    r = subprocess.run(cmd, capture_output=True, text=True)
    lines = [ln for ln in (r.stdout + r.stderr).splitlines()
             if not any(e in ln for e in EXPECTED) and not ln.startswith("WARNING: Location ")]
    if r.returncode:
        print("\n".join(lines[-40:]), file=sys.stderr)
        print(f"dp_lab install failed while installing {what}: `{' '.join(cmd)}` exited with {r.returncode}",
              file=sys.stderr)
        sys.exit(1)
    if any(e in r.stdout + r.stderr for e in EXPECTED[1:]):
        print("  (pip notes that robosuite wants mink, qpsolvers and pynput: left out on purpose, see above)")


def main() -> int:
    before = versions()
    pip("--no-deps", "robosuite==1.5.2", what="robosuite 1.5.2 (without mink, which would pin numpy < 2)")
    pip(*ROBOSUITE_NEEDS, *pins(), what="the course's dependencies")
    pip("--no-deps", "-e", str(ROOT), what="dp_lab")
    check = subprocess.run([sys.executable, "-c", "import dp_lab, robosuite, zarr, h5py, mujoco; "
                            "print('dp_lab', dp_lab.__version__, 'robosuite', robosuite.__version__, "
                            "'mujoco', mujoco.__version__)"], capture_output=True, text=True)
    if check.returncode:
        print(f"dp_lab install failed: the course does not import:\n{check.stderr[-2000:]}", file=sys.stderr)
        return 1
    print(check.stdout.strip())
    gl = "import sys; from dp_lab.sim import setup; print(next((b for b in setup.HEADLESS_GL if setup.gl_works(b)), ''))"
    found = subprocess.run([sys.executable, "-c", gl], capture_output=True, text=True).stdout.strip()
    if not found and os.environ.get("DISPLAY") is None:
        print("neither EGL nor OSMesa renders here: installing OSMesa (apt-get install libosmesa6) ...", flush=True)
        subprocess.run(["apt-get", "update", "-qq"], capture_output=True)
        subprocess.run(["apt-get", "install", "-y", "-qq", "libosmesa6"], capture_output=True)
        found = subprocess.run([sys.executable, "-c", gl], capture_output=True, text=True).stdout.strip()
    print(f"rendering: {found.upper() or 'NONE WORKS (see dp_lab.sim.setup._GL_FIX)'}")
    changed = {k: (v, versions()[k]) for k, v in before.items() if versions()[k] != v}
    if changed:
        print("these packages changed version, so the runtime must restart: " +
              ", ".join(f"{k} {a} -> {b}" for k, (a, b) in changed.items()), file=sys.stderr)
        return 3
    return 0


if __name__ == "__main__":
    os.environ.setdefault("PIP_DISABLE_PIP_VERSION_CHECK", "1")
    sys.exit(main())
