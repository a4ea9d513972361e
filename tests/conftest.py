"""The tiers (``pytest`` is the quick one, ``pytest --full`` runs both: see tiers.py), and the fixtures
shared by the tests, each made once a run: one Lift and one Stack env, the shipped sample as a zarr
buffer, a low-dim buffer of the sample demos with absolute actions, each notebook executed, and the
system's Chromium driven by playwright."""

import os
import sys
from pathlib import Path

import pytest

from tiers import over_budget

ROOT = Path(__file__).resolve().parents[1]

if os.environ.get("PYTEST_XDIST_WORKER"):   # pytest -n 2: a core a worker, and a thread for each process it starts
    os.environ.setdefault("OMP_NUM_THREADS", "1")


# -- the tiers --------------------------------------------------------------------------------------

def pytest_addoption(parser):
    parser.addoption("--full", action="store_true",
                     help="run the full tier too (tests marked full: notebooks, the site, signals, every replay)")


def pytest_configure(config):
    config.addinivalue_line("markers", "full: in the full tier only (pytest --full); see tests/tiers.py")
    config.addinivalue_line("markers", "colab_like: needs a Colab-like runtime, a CI stage of its own with its own "
                                       "stage time, outside the quick tier's budget; see tests/tiers.py")


def pytest_collection_modifyitems(config, items):
    if config.getoption("--full"):
        return
    full = [i for i in items if i.get_closest_marker("full")]
    if full:
        config.hook.pytest_deselected(items=full)
        items[:] = [i for i in items if not i.get_closest_marker("full")]


_QUICK_SECONDS: dict[str, float] = {}   # quick-tier test id -> its set-up, call and tear-down seconds
# (not the full tier's, nor the Colab-like run's: .ci/run runs that one alone, in a numpy 2 runtime)


def pytest_runtest_logreport(report):
    if "full" not in report.keywords and "colab_like" not in report.keywords:
        _QUICK_SECONDS[report.nodeid] = _QUICK_SECONDS.get(report.nodeid, 0.0) + report.duration


def pytest_sessionfinish(session, exitstatus):
    message = over_budget(_QUICK_SECONDS)
    if message:
        session.config._budget_message = message
        if session.exitstatus == 0:
            session.exitstatus = pytest.ExitCode.TESTS_FAILED


def pytest_terminal_summary(terminalreporter, config):
    message = getattr(config, "_budget_message", None)
    if message:
        terminalreporter.section("quick tier over its time budget (tests/tiers.py)", red=True)
        terminalreporter.write_line(message)


# -- fixtures ---------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def browser():
    """A headless Chromium (the system's: playwright downloads none here); skips where there is none."""
    from dp_lab.runtime import find_chromium

    exe = find_chromium()
    if exe is None:
        pytest.skip("no Chromium on this machine (looked for $DP_LAB_CHROMIUM, chromium, chromium-browser, "
                    "google-chrome): install Debian's with `apt-get install chromium`; .ci/run does")
    from playwright.sync_api import sync_playwright

    args = ["--no-sandbox"] if os.geteuid() == 0 else []   # Chromium's sandbox refuses root
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=exe, args=args)
        yield b
        b.close()


@pytest.fixture(scope="session")
def lift_env():
    from dp_lab.sim.envs import make_env
    env = make_env("Lift")
    yield env
    env.close()


@pytest.fixture(scope="session")
def stack_env():
    from dp_lab.sim.envs import make_env
    env = make_env("Stack")
    yield env
    env.close()


@pytest.fixture(scope="session")
def sample_zarr(tmp_path_factory):
    """The shipped image sample (data/lift_sample/image.hdf5: 5 Lift demos, two 84 px cameras) as a zarr
    replay buffer, built once a run for every test that only reads it (a clean clone ships the hdf5)."""
    from dp_lab.data.dataset import hdf5_to_zarr

    out = tmp_path_factory.mktemp("sample") / "image.zarr"
    hdf5_to_zarr(ROOT / "data" / "lift_sample" / "image.hdf5", out)
    return out


@pytest.fixture(scope="session")
def lowdim_files(tmp_path_factory):
    """states-to-obs (no cameras) and to-zarr of the shipped sample demos: (hdf5, zarr) paths, the zarr
    with "action" (deltas) and "action_abs" (goals)."""
    import shutil
    from pathlib import Path

    from dp_lab.data.dataset import hdf5_to_zarr
    from dp_lab.data.observations import states_to_obs
    d = tmp_path_factory.mktemp("abs")
    shutil.copy(Path(__file__).resolve().parents[1] / "data" / "lift_sample" / "demo.hdf5", d / "demo.hdf5")
    h5 = states_to_obs(d / "demo.hdf5", "low.hdf5", camera_names=(), exclude_next_obs=True, workers=1,
                       progress=False)
    hdf5_to_zarr(h5, d / "low.zarr")
    return h5, d / "low.zarr"


@pytest.fixture(scope="session")
def executed_notebook(tmp_path_factory):
    """``run(path)`` -> the executed copy of notebook ``path`` (a path), each notebook executed once a run,
    in the mode DP_LAB_FAST says, in a scratch copy (what it writes lands there, never in notebooks/). The
    notebook tests and the site test share these runs; a failed run fails every test that asks for it."""
    sys.path.insert(0, str(ROOT / "tools"))
    import build_site

    from dp_lab.runtime import is_fast

    work = tmp_path_factory.mktemp("executed")
    done: dict[Path, Path | BaseException] = {}

    def run(path: Path) -> Path:
        path = Path(path).resolve()
        if path not in done:
            into = work / path.parent.relative_to(ROOT)   # notebooks/ or notebooks/solutions/
            try:
                build_site.execute(path, into, fast=is_fast(), timeout=1800)
                done[path] = into / "notebooks" / path.name
            except Exception as exc:  # noqa: BLE001 - kept, and raised to each test that asks
                done[path] = exc
        if isinstance(done[path], BaseException):
            raise done[path]
        return done[path]
    return run


@pytest.fixture(autouse=True)
def _sigint_left_as_found(request):
    """A test that leaves SIGINT's handler changed (ignored, say) breaks every later Ctrl-C test, and
    every subprocess started after it inherits an ignored SIGINT: name it, and put the handler back."""
    import signal
    before = signal.getsignal(signal.SIGINT)
    yield
    after = signal.getsignal(signal.SIGINT)
    if after != before:
        signal.signal(signal.SIGINT, before)
        pytest.fail(f"{request.node.nodeid} left SIGINT's handler as {after!r} (it was {before!r})")


@pytest.fixture
def cli(capsys, monkeypatch, tmp_path):
    """``cli(*argv) -> (exit code, stderr)``: ``python -m dp_lab`` run in this process, from ``tmp_path``, as
    cheap as a function call (a subprocess pays torch's import again: 2-3 s a call). Parse errors, which
    argparse ends with SystemExit, come back as their exit code."""
    from dp_lab.__main__ import main

    monkeypatch.chdir(tmp_path)

    def run(*argv) -> tuple[int, str]:
        capsys.readouterr()
        try:
            rc = main([str(a) for a in argv])
        except SystemExit as stop:
            rc = stop.code
        return rc, capsys.readouterr().err
    return run
