"""Teleop: the key and stick mapping, the session behind the widget, the widget's messages, the CLI, and
the standalone page driven in a real browser (Debian's chromium through playwright) by keys and by a
Gamepad API object, down to a saved demo that goes through convert and replays."""

import json
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from dp_lab.__main__ import main
from dp_lab.data.dataset import hdf5_to_zarr
from dp_lab.sim.tasks import TASKS
from dp_lab.teleop import Controls, command
from dp_lab.teleop.controls import dead_zone

SAMPLE = Path(__file__).resolve().parents[1] / "data" / "lift_sample" / "demo.hdf5"


# -- the mapping --------------------------------------------------------------------------------

def test_held_keys_move_the_hand_the_way_the_help_says():
    c = Controls()
    assert command(["w"], None, False, c)[:3].tolist() == [-c.pos_speed, 0, 0]     # away from the viewer: -x
    assert command(["S", "d"], None, False, c)[:3].tolist() == [c.pos_speed, c.pos_speed, 0]
    assert command(["r"], None, True, c)[2] == c.pos_speed and command(["r"], None, True, c)[6] == 1.0
    assert command(["w", "s"], None, False, c)[0] == 0                              # opposite keys cancel
    slow = command(["a", "shift"], None, False, c)
    assert slow[1] == pytest.approx(-c.pos_speed * c.slow)
    assert command(["c"], None, False, c)[5] == c.rot_speed
    assert command(["q", "enter"], None, False, c).tolist() == [0, 0, 0, 0, 0, 0, -1.0]   # unknown: ignored


def test_sticks_have_a_dead_zone_and_reach_full_speed():
    c = Controls(dead_zone=0.2)
    assert dead_zone(0.1, -0.1, 0.2) == (0.0, 0.0)
    assert np.hypot(*dead_zone(0.0, -1.0, 0.2)) == pytest.approx(1.0)
    assert np.hypot(*dead_zone(0.6, 0.0, 0.2)) == pytest.approx(0.5)
    rest = {"axes": [0.05, -0.1, 0.12, 0.0], "buttons": [0.0] * 17}
    assert not command([], rest, False, c)[:6].any()                                  # a resting stick: no drift
    up = {"axes": [0.0, -1.0, 0.0, -1.0], "buttons": [0.0] * 17}
    assert command([], up, False, c)[[0, 2]].tolist() == [-c.pos_speed, c.pos_speed]   # away, and up
    trig = {"axes": [0.0, -1.0, 0.0, 0.0], "buttons": [0.0] * 6 + [1.0]}
    assert command([], trig, False, c)[0] == pytest.approx(-c.pos_speed * c.slow)


@pytest.mark.parametrize("bad", [{"pos_speed": 0}, {"rot_speed": 1.5}, {"dead_zone": 1.0}, {"slow": "x"}])
def test_controls_are_checked(bad):
    with pytest.raises(ValueError, match="Controls"):
        Controls(**bad)


# -- the session --------------------------------------------------------------------------------

class Frames:
    """What a front end would see: every (jpeg, status) the session sends."""

    def __init__(self):
        self.all = []

    def __call__(self, jpeg, status):
        self.all.append((jpeg, status))

    def last(self):
        return self.all[-1][1]

    def wait(self, until, timeout=30.0):
        t0 = time.monotonic()
        while not until(self.last()):
            if time.monotonic() - t0 > timeout:
                raise AssertionError(f"timed out; last status {self.last()}")
            time.sleep(0.02)
        return self.last()


def hold(session, frames, keys, steps, seq):
    """Hold ``keys`` for ``steps`` env steps, release, and wait for the settle to end."""
    start = frames.last()["steps"]
    session.send({"type": "input", "seq": seq, "keys": keys})
    frames.wait(lambda s: s["steps"] >= start + steps)
    session.send({"type": "input", "seq": seq + 1, "keys": []})
    n = len(frames.all)
    frames.wait(lambda s: not s["active"])
    return frames.last(), len(frames.all) - n


def test_a_session_drives_records_and_saves_a_robosuite_demo(tmp_path):
    from dp_lab.data.robomimic import convert
    from dp_lab.data.observations import states_to_obs
    from dp_lab.sim.envs import make_env, reset_from_xml
    from dp_lab.teleop import HUMAN_SEEDS_START, TeleopSession

    frames = Frames()
    out = tmp_path / "demos" / "human.hdf5"
    s = TeleopSession("Lift", out=out, size=64, on_frame=frames)
    try:
        first = frames.wait(lambda st: True)
        assert first["seed"] == HUMAN_SEEDS_START and first["steps"] == 0 and first["saved"]["human"] == 0
        jpeg = frames.all[-1][0]
        assert jpeg[:2] == b"\xff\xd8"                                              # a JPEG
        e0 = np.array(first["eef"])
        after_w, _ = hold(s, frames, ["w"], 15, 1)
        dx = np.array(after_w["eef"]) - e0
        assert dx[0] < -0.03 and abs(dx[1]) < 0.01 and abs(dx[2]) < 0.01, dx
        after_r, _ = hold(s, frames, ["r"], 10, 3)
        assert after_r["eef"][2] - after_w["eef"][2] > 0.02
        n_still = after_r["steps"]
        time.sleep(0.5)
        assert frames.last()["steps"] == n_still                                    # nothing held: paused
        s.send({"type": "toggle", "seq": 5})
        frames.wait(lambda st: st["gripper"] == "closed" and st["steps"] > n_still)
        frames.wait(lambda st: not st["active"])                                    # the settle has run
        s.send({"type": "save"})
        assert "not a success" in frames.wait(lambda st: st["message"] != "")["message"]
        assert not out.exists()
        steps = frames.last()["steps"]
        s.send({"type": "save", "force": True})
        saved = frames.wait(lambda st: st["saved"]["human"] == 1)
        assert saved["steps"] == 0 and saved["seed"] == HUMAN_SEEDS_START + 1      # a new episode, new seed
    finally:
        s.close()

    with h5py.File(out) as f:
        g = f["data/demo_1"]
        assert list(f["data"].keys()) == ["demo_1"] and f["data"].attrs["env"] == "Lift"
        assert dict(g.attrs) | {"model_file": ""} == {"model_file": "", "seed": HUMAN_SEEDS_START,
                                                      "source": "human", "device": "keyboard", "success": False}
        states, actions, xml = g["states"][()], g["actions"][()], g.attrs["model_file"]
    assert len(states) == len(actions) == steps
    assert actions[0][0] < 0 and actions[-1][6] == 1.0                              # W first; gripper closed last
    env = make_env("Lift")                                                          # the demo replays
    try:
        reset_from_xml(env, xml)
        env.sim.set_state_from_flattened(states[0])
        env.sim.forward()
        errs = []
        for t in range(len(actions) - 1):
            env.step(actions[t])
            errs.append(np.abs(env.sim.get_state().flatten()[1:] - states[t + 1][1:]).max())
    finally:
        env.close()
    assert max(errs) < 1e-3
    convert(out)                                                                    # and goes down the data path
    low = states_to_obs(out, "low.hdf5", camera_names=(), workers=1, progress=False)
    with h5py.File(low) as f:
        assert f["data/demo_1/obs/robot0_eef_pos"].shape == (steps, 3)
    buf = hdf5_to_zarr(low, tmp_path / "low.zarr")
    assert buf.n_episodes == 1 and buf["action"].shape == (steps, 7)


@pytest.mark.full
def test_a_tap_is_never_lost_and_your_own_demos_train(tmp_path):
    """A press and its release queued together (a tap while the env resets) still step the arm once;
    two saved demos go through convert, states-to-obs and to-zarr into a training run."""
    from dp_lab.config import get_preset, with_overrides
    from dp_lab.data.robomimic import convert
    from dp_lab.data.observations import states_to_obs
    from dp_lab.teleop import TeleopSession
    from dp_lab.training.loop import train

    frames = Frames()
    out = tmp_path / "human.hdf5"
    s = TeleopSession("Lift", out=out, size=32, on_frame=frames)
    try:
        frames.wait(lambda st: True)
        s.send({"type": "input", "seq": 1, "keys": ["w"]})
        s.send({"type": "input", "seq": 2, "keys": []})
        frames.wait(lambda st: st["steps"] >= 1)
        for i, key in enumerate(["r", "d"]):
            hold(s, frames, [key], 8, 10 + 2 * i)
            s.send({"type": "save", "force": True})
            frames.wait(lambda st, n=i + 1: st["saved"]["human"] == n)
        seed = frames.last()["seed"]
        hold(s, frames, ["f"], 4, 20)
        s.send({"type": "discard"})                                                  # the same scene, afresh
        after = frames.wait(lambda st: st["steps"] == 0)
        assert after["seed"] == seed and after["saved"]["human"] == 2 and "again" in after["message"]
        s.send({"type": "reset"})                                                    # a new scene
        assert frames.wait(lambda st: st["seed"] == seed + 1)["saved"]["human"] == 2
    finally:
        s.close()
    convert(out)
    low = states_to_obs(out, "low.hdf5", camera_names=(), exclude_next_obs=True, workers=1, progress=False)
    hdf5_to_zarr(low, tmp_path / "low.zarr")
    tiny = ["train.batch_size=4", "train.num_steps=4", "train.warmup_steps=1", "train.val_every=2",
            "train.sample_every=2", "train.checkpoint_every=2", "unet.down_dims=[16,32]", "unet.n_groups=4",
            "unet.diffusion_step_embed_dim=16"]
    run = train(with_overrides(get_preset("lift_lowdim"), tiny), tmp_path / "low.zarr", tmp_path / "run",
                progress=False)
    assert run["steps"] == 4 and Path(run["checkpoint"]).exists()


@pytest.mark.parametrize("task,robot", [(t, "Panda") for t in sorted(TASKS) if TASKS[t].make_env is None]
                         + [("Lift", "MyCobot")])   # Push-T goes by mouse: test_the_page_drives_pusht_by_mouse
def test_every_task_in_the_table_and_both_robots_can_be_driven(tmp_path, task, robot):
    from dp_lab.teleop import TeleopSession

    frames = Frames()
    s = TeleopSession(task, robot=robot, out=tmp_path / "h.hdf5", size=32, on_frame=frames)
    try:
        e0 = np.array(frames.wait(lambda st: True)["eef"])
        moved, _ = hold(s, frames, ["r"], 8, 1)                                      # up: in reach for every arm
        assert moved["eef"][2] - e0[2] > 0.01 and moved["task"] == task and moved["robot"] == robot
    finally:
        s.close()


@pytest.mark.full
def test_the_teleop_command_serves_the_page_and_stops_on_ctrl_c(tmp_path):
    import os
    import re
    import signal
    import subprocess
    import sys
    import urllib.request

    out = tmp_path / "human.hdf5"
    proc = subprocess.Popen([sys.executable, "-m", "dp_lab", "teleop", "--port", "0", "--no-browser", "--size", "32",
                             "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")})
    try:
        line = proc.stdout.readline()
        base, token = re.search(r"open (http://127\.0\.0\.1:\d+/)\?token=([\w-]+)", line).groups()
        page = urllib.request.urlopen(f"{base}?token={token}", timeout=10).read().decode()
        assert "/teleop.js" in page and "WebSocket" in page
        js = urllib.request.urlopen(base + "teleop.js", timeout=10)
        assert js.headers["Content-Type"].startswith("text/javascript") and b"export default" in js.read()
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == 0, stderr
    assert "teleop stopped: 0 demos saved this session" in stdout and not out.exists()


def test_the_server_serves_the_page_its_script_and_a_websocket(tmp_path):
    """The quick tier's share of the command's test above: the same server in this process, no signal."""
    import json
    import urllib.error
    import urllib.request

    from websockets.sync.client import connect

    from dp_lab.teleop.server import TeleopServer

    srv = TeleopServer(port=0, task="Lift", out=tmp_path / "human.hdf5", size=32)
    try:
        page = urllib.request.urlopen(srv.url, timeout=10).read().decode()
        assert "/teleop.js" in page and "WebSocket" in page and "location.search" in page
        js = urllib.request.urlopen(srv.base + "teleop.js", timeout=10)
        assert js.headers["Content-Type"].startswith("text/javascript") and b"export default" in js.read()
        with pytest.raises(urllib.error.HTTPError, match="404"):
            urllib.request.urlopen(srv.base + "nope.html", timeout=10)
        with connect(srv.ws_url, origin=srv.base.rstrip("/"), open_timeout=10) as ws:
            ws.send(json.dumps({"type": "hello"}))
            config = json.loads(ws.recv(timeout=30))
            assert config["type"] == "config" and config["size"] == 32 and config["help"]
    finally:
        srv.close()
    assert not (tmp_path / "human.hdf5").exists()


def test_the_server_refuses_other_pages_and_bad_messages_and_lets_go_when_a_page_leaves(tmp_path):
    """Issue 34's teleop cases: a foreign Origin or Host, a missing or wrong token are refused before anything
    is sent; a malformed, non-finite or oversized message gets an error and the simulator goes on; keys
    held by a page that disconnects are released; a burst of resets is one reset."""
    import json
    import urllib.error
    import urllib.request

    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    from dp_lab.teleop.server import TeleopServer

    srv = TeleopServer(port=0, task="Lift", out=tmp_path / "human.hdf5", size=32)
    origin = srv.base.rstrip("/")
    try:
        with pytest.raises(urllib.error.HTTPError, match="403"):
            urllib.request.urlopen(srv.base, timeout=10)                                   # the page needs its token
        for url, org in ((srv.ws_url, "https://evil.example.com"), (srv.ws_url.split("?")[0], origin),
                         (srv.ws_url.replace(srv.token, "wrong" + srv.token[5:]), origin), (srv.ws_url, None)):
            with pytest.raises(InvalidStatus, match="403"):
                connect(url, origin=org, open_timeout=10)
        rebound = urllib.request.Request(srv.url, headers={"Host": f"evil.example.com:{srv.port}"})
        with pytest.raises(urllib.error.HTTPError, match="403"):
            urllib.request.urlopen(rebound, timeout=10)                                    # DNS rebinding
        with connect(srv.ws_url, origin=origin, open_timeout=10) as ws:
            for bad in ('{"type":"input","seq":1,"keys":[1,2]}', '{"type":"input","seq":1,"pad":[1,2]}',
                        '{"type":"input","seq":1,"keys":[],"pad":{"axes":[NaN],"buttons":[]}}',
                        '{"type":"input","seq":1,"keys":[],"pad":{"axes":[1e9],"buttons":[]}}',
                        json.dumps({"type": "input", "seq": 1, "keys": ["w"] * 100}), '{"type":"launch"}',
                        '{"type":"save","force":"yes"}', "not json", '[1, 2]'):
                ws.send(bad)
                reply = json.loads(ws.recv(timeout=30))
                while reply["type"] != "error":
                    reply = json.loads(ws.recv(timeout=30))
                assert reply["message"] and "\n" not in reply["message"], bad
            ws.send(json.dumps({"type": "input", "seq": 7, "keys": ["w"]}))             # the arm still answers
            deadline = time.monotonic() + 30
            while srv.session.status()["steps"] == 0 and time.monotonic() < deadline:
                time.sleep(0.05)
            assert srv.session.status()["steps"] > 0 and srv.session.status()["active"]
        deadline = time.monotonic() + 30                                                   # the page went away
        while srv.session.status()["active"] and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not srv.session.status()["active"] and srv.session.keys == []
        before = srv.session.seed
        for _ in range(20):
            srv.session.send({"type": "reset"})
        deadline = time.monotonic() + 30
        while srv.session._pending.get("reset") and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.5)
        assert 1 <= srv.session.seed - before <= 2                                         # a burst is one (or two)
    finally:
        srv.close()
    assert not (tmp_path / "human.hdf5").exists()


def test_a_save_that_fails_to_write_keeps_the_episode_for_the_next(tmp_path, monkeypatch):
    """Issue 34: the recording leaves the recorder only once the demo file holds it."""
    from dp_lab.data import demo_files

    out = tmp_path / "human.hdf5"
    real = demo_files.append_demos
    calls = []

    def full_disk(*args, **kwargs):
        calls.append(1)
        if len(calls) == 1:
            raise OSError(28, "No space left on device")
        return real(*args, **kwargs)

    monkeypatch.setattr(demo_files, "append_demos", full_disk)
    from dp_lab.teleop import TeleopSession

    frames = Frames()
    s = TeleopSession("Lift", out=out, size=32, on_frame=frames)
    try:
        frames.wait(lambda st: st["steps"] == 0)
        last, _ = hold(s, frames, ["w"], 4, seq=1)
        steps = last["steps"]
        s.send({"type": "save", "force": True})
        failed = frames.wait(lambda st: "kept" in st["message"])
        assert "No space left on device" in failed["message"] and not out.exists() and failed["steps"] == steps
        s.send({"type": "save", "force": True})                                      # space freed: save again
        frames.wait(lambda st: st["saved"]["human"] == 1)
    finally:
        s.close()
    with h5py.File(out) as f:
        assert f["data/demo_1/actions"].shape[0] == steps


def test_the_widget_answers_its_front_end(tmp_path):
    from dp_lab.teleop import TeleopWidget

    w = TeleopWidget("Lift", out=tmp_path / "h.hdf5", size=48)
    sent = []
    w.send = lambda content, buffers=None: sent.append((content, buffers))
    try:
        w._on_msg(w, {"type": "hello"}, [])
        t0 = time.monotonic()
        while not any(c["type"] == "frame" for c, _ in sent) and time.monotonic() - t0 < 20:
            time.sleep(0.02)
        config = sent[0][0]
        assert config["type"] == "config" and config["size"] == 48 and any("gripper" in h for _, h in config["help"])
        frame, buffers = next((c, b) for c, b in sent if c["type"] == "frame")
        assert frame["status"]["task"] == "Lift" and buffers[0][:2] == b"\xff\xd8"
        assert w.status["seed"] == frame["status"]["seed"]
    finally:
        w.close()


def test_on_colab_the_widget_turns_on_colabs_widget_manager(monkeypatch):
    import sys
    import types

    from dp_lab.teleop.widget import _colab_widgets_on

    monkeypatch.delitem(sys.modules, "google.colab", raising=False)
    monkeypatch.delitem(sys.modules, "google", raising=False)
    assert _colab_widgets_on() is False                                            # not Colab: nothing done
    monkeypatch.setitem(sys.modules, "google.colab", types.ModuleType("google.colab"))
    assert _colab_widgets_on() is False                                            # a stand-in without output
    calls = []
    colab = types.ModuleType("google.colab")
    colab.output = types.SimpleNamespace(enable_custom_widget_manager=lambda: calls.append(1))
    monkeypatch.setitem(sys.modules, "google.colab", colab)
    assert _colab_widgets_on() is True and calls == [1]


def test_teleop_refuses_a_foreign_or_mismatched_file_in_one_line(tmp_path, capsys):
    theirs = tmp_path / "theirs.hdf5"
    with h5py.File(theirs, "w") as f:
        f.create_group("data")
    assert main(["teleop", "--out", str(theirs), "--no-browser"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not made by dp_lab" in err
    assert main(["teleop", "--out", str(tmp_path / "new.hdf5"), "--dry-run"]) == 0
    assert "would write" in capsys.readouterr().out and not (tmp_path / "new.hdf5").exists()


# -- in a real browser -------------------------------------------------------------------------

FAKE_PAD = """
window.__pad = {axes: [0, 0, 0, 0], buttons: Array.from({length: 17}, () => ({value: 0, pressed: false}))};
navigator.getGamepads = () => [{id: "scripted pad", index: 0, connected: true, mapping: "standard",
                                axes: window.__pad.axes, buttons: window.__pad.buttons}];
"""


def status(page):
    return page.evaluate("window.dpTeleop.status")


def wait_idle(page, timeout=20000):
    """Until the session has stopped stepping (input released and its settle steps run)."""
    page.wait_for_function("window.dpTeleop.status && !window.dpTeleop.status.active", timeout=timeout)


def wait_steps(page, n, timeout=20000):
    page.wait_for_function(f"window.dpTeleop.status && window.dpTeleop.status.steps >= {n}", timeout=timeout)


@pytest.mark.full
def test_the_page_in_chromium_drives_the_arm_by_keys_and_gamepad_and_saves_a_demo(browser, tmp_path):
    from dp_lab.data.robomimic import convert
    from dp_lab.teleop.server import TeleopServer

    out = tmp_path / "human.hdf5"
    srv = TeleopServer(port=0, task="Lift", out=out, size=96)
    try:
        page = browser.new_page()
        page.add_init_script(FAKE_PAD)
        errors = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(srv.url)
        page.wait_for_function("window.dpTeleop && window.dpTeleop.frames > 0", timeout=30000)
        s0 = status(page)
        first_frame = page.evaluate("document.querySelector('.dp-teleop-view').src")
        page.click(".dp-teleop-stage")
        page.keyboard.down("w")
        wait_steps(page, 12)
        page.keyboard.up("w")
        wait_idle(page)
        s1 = status(page)
        d = np.array(s1["eef"]) - s0["eef"]
        assert d[0] < -0.03 and abs(d[1]) < 0.01, d                                   # W: away from the viewer
        assert page.evaluate("document.querySelector('.dp-teleop-view').src") != first_frame
        page.keyboard.down("d")
        wait_steps(page, s1["steps"] + 10)
        page.keyboard.up("d")
        wait_idle(page)
        s2 = status(page)
        assert s2["eef"][1] - s1["eef"][1] > 0.02                                     # D: to the right (+y)
        page.keyboard.press(" ")
        page.wait_for_function("window.dpTeleop.status.gripper === 'closed'")
        assert page.evaluate("window.dpTeleop.latencies.length") >= 2
        # the gamepad: the left stick pushed away, then A opens the gripper again
        page.evaluate("window.__pad.axes[1] = -1")
        page.wait_for_function("window.dpTeleop.device === 'gamepad'")
        wait_steps(page, status(page)["steps"] + 10)
        page.evaluate("window.__pad.axes[1] = 0.04")                                  # inside the dead zone
        wait_idle(page)
        s3 = status(page)
        assert s3["eef"][0] - s2["eef"][0] < -0.02
        page.evaluate("window.__pad.buttons[0] = {value: 1, pressed: true}")
        page.wait_for_function("window.dpTeleop.status.gripper === 'open'")
        page.evaluate("window.__pad.buttons[0] = {value: 0, pressed: false}")
        wait_idle(page)
        steps = status(page)["steps"]
        assert page.is_disabled(".dp-teleop-save")                                   # not a success: not offered
        page.check(".dp-teleop-force")
        page.click(".dp-teleop-save")
        page.wait_for_function("window.dpTeleop.status.saved.human === 1")
        assert "saved demo 1" in page.inner_text(".dp-teleop-message")
        assert errors == []
    finally:
        srv.close()
    with h5py.File(out) as f:
        g = f["data/demo_1"]
        assert g["actions"].shape == (steps, 7) and g["states"].shape[0] == steps
        assert g.attrs["source"] == "human" and g.attrs["device"] == "gamepad" and "<mujoco" in g.attrs["model_file"]
        a = g["actions"][()]
    assert (a[:, 0] < 0).any() and (a[:, 1] > 0).any() and (a[:, 6] == 1).any() and a[-1, 6] == -1
    convert(out)
    with h5py.File(out) as f:
        assert json.loads(f["data"].attrs["env_args"])["env_name"] == "Lift" and "mask/train" in f


@pytest.mark.full
@pytest.mark.parametrize("app", ["lab", "notebook"])
def test_the_widget_in_jupyterlab_and_notebook_7_drives_the_arm(browser, tmp_path, app):
    """The anywidget path end to end: a real Jupyter server and kernel, the widget's frames sent from
    the env's thread over the comm channel, keys from the page back to the kernel."""
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
    from jupyter_server import jupyter_server, notebook_url, run_first_cell

    out = tmp_path / "human.hdf5"
    cell = f"from dp_lab.teleop import TeleopWidget\nw = TeleopWidget(out={str(out)!r}, size=64)\nw"
    nb = {"cells": [{"cell_type": "code", "execution_count": None, "id": "teleop", "metadata": {}, "outputs": [],
                     "source": cell}], "nbformat": 4, "nbformat_minor": 5,
          "metadata": {"kernelspec": {"name": "python3", "display_name": "Python 3", "language": "python"}}}
    (tmp_path / "t.ipynb").write_text(json.dumps(nb))
    with jupyter_server(app, tmp_path) as base:
        page = browser.new_page()
        page.goto(notebook_url(base, app, "t.ipynb"))
        run_first_cell(page, base, "t.ipynb")
        page.wait_for_function("window.dpTeleop && window.dpTeleop.frames > 0", timeout=90000)
        s0 = status(page)
        page.click(".dp-teleop-stage")
        page.keyboard.down("w")
        wait_steps(page, 12)
        page.keyboard.up("w")
        wait_idle(page)
        d = np.array(status(page)["eef"]) - s0["eef"]
        assert d[0] < -0.03 and abs(d[1]) < 0.01, d
        page.keyboard.press(" ")
        page.wait_for_function("window.dpTeleop.status.gripper === 'closed'")
        page.check(".dp-teleop-force")
        page.click(".dp-teleop-save")
        page.wait_for_function("window.dpTeleop.status.saved.human === 1")
        page.close()
    with h5py.File(out) as f:
        assert f["data/demo_1"].attrs["source"] == "human" and f["data/demo_1/actions"][0][0] < 0


@pytest.mark.full
def test_a_session_cut_short_by_ctrl_c_leaves_no_recording_folder(tmp_path):
    """Issue 34: once, a SIGINT to the teleop server after a save left a dp_lab-teleop-* folder in the
    temporary directory: the Ctrl-C cut the session's join short, so its thread never cleaned up."""
    import os
    import subprocess
    import sys

    code = ("from dp_lab.teleop import TeleopSession\n"
            f"s = TeleopSession('Lift', out={str(tmp_path / 'human.hdf5')!r}, size=32)\n"
            "import glob, tempfile; print(glob.glob(tempfile.gettempdir() + '/dp_lab-teleop-*'), flush=True)\n"
            "raise KeyboardInterrupt   # as if Ctrl-C landed before s.close() could join the thread\n")
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                       env={**os.environ, "TMPDIR": str(tmp), "PYTHONPATH": os.getcwd()})
    assert "dp_lab-teleop-" in r.stdout, r.stderr[-2000:]                 # it had made its folder
    assert not list(tmp.glob("dp_lab-teleop-*")), list(tmp.iterdir())
