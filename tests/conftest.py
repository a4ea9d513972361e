"""Fixtures shared by the tests: one Lift and one Stack env per test module, a low-dim buffer of the
shipped sample demos with absolute actions, and the system's Chromium driven by playwright."""

import os

import pytest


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


@pytest.fixture(scope="module")
def lift_env():
    from dp_lab.sim.envs import make_env
    env = make_env("Lift")
    yield env
    env.close()


@pytest.fixture(scope="module")
def stack_env():
    from dp_lab.sim.envs import make_env
    env = make_env("Stack")
    yield env
    env.close()


@pytest.fixture(scope="session")
def lowdim_files(tmp_path_factory):
    """states-to-obs (no cameras) and to-zarr of the shipped sample demos: (hdf5, zarr) paths, the zarr
    with "action" (deltas) and "action_abs" (goals)."""
    import shutil
    from pathlib import Path

    from dp_lab.data.robosuite_io import hdf5_to_zarr, states_to_obs
    d = tmp_path_factory.mktemp("abs")
    shutil.copy(Path(__file__).resolve().parents[1] / "data" / "lift_sample" / "demo.hdf5", d / "demo.hdf5")
    h5 = states_to_obs(d / "demo.hdf5", "low.hdf5", camera_names=(), exclude_next_obs=True, workers=1,
                       progress=False)
    hdf5_to_zarr(h5, d / "low.zarr")
    return h5, d / "low.zarr"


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
