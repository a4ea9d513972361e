"""The data path's file formats: robosuite demo.hdf5 -> convert -> states-to-obs -> zarr, and bad input."""

import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from dp_lab.data import DatasetError, convert, demo_keys, gather_demos, hdf5_to_zarr, record_demos, states_to_obs
from dp_lab.data import observations
from dp_lab.data.observations import _render_demo
from dp_lab.safety import OutputError

CAMS = ("agentview", "robot0_eye_in_hand")


@pytest.fixture(scope="module")
def pipeline(tmp_path_factory):
    """Two scripted Lift demos recorded through DataCollectionWrapper, converted and rendered."""
    d = tmp_path_factory.mktemp("lift")
    rec = record_demos("Lift", 2, d / "demo.hdf5", seed_start=0, progress=False)
    convert(rec["path"])
    image = states_to_obs(rec["path"], "image.hdf5", camera_names=CAMS, workers=1, progress=False)
    return {"dir": d, "rec": rec, "demo": rec["path"], "image": image}


def test_demo_file_has_robosuites_layout(pipeline):
    with h5py.File(pipeline["demo"]) as f:
        data = f["data"]
        for attr in ("date", "time", "repository_version", "env", "env_info"):
            assert attr in data.attrs
        assert data.attrs["env"] == "Lift"
        assert json.loads(data.attrs["env_info"])["robots"] == "Panda"
        assert demo_keys(f) == ["demo_1", "demo_2"]
        for k, seed in zip(demo_keys(f), pipeline["rec"]["seeds"]):
            g = data[k]
            assert "<mujoco" in g.attrs["model_file"]
            assert g["states"].shape[0] == g["actions"].shape[0] > 20
            assert g["actions"].shape[1] == 7
            assert g.attrs["seed"] == seed


def test_replaying_actions_from_the_model_file_reproduces_the_states(pipeline):
    """states[t] is the state before actions[t]: replaying the actions from states[0] in the demo's
    own model (reloaded from model_file) walks through the recorded states."""
    from dp_lab.sim.envs import make_env, reset_from_xml

    with h5py.File(pipeline["demo"]) as f:
        g = f["data/demo_1"]
        xml, states, actions = g.attrs["model_file"], g["states"][()], g["actions"][()]
    env = make_env("Lift")
    try:
        reset_from_xml(env, xml)
        env.sim.set_state_from_flattened(states[0])
        env.sim.forward()
        errs = []
        for t in range(10):
            env.step(actions[t])
            errs.append(np.abs(env.sim.get_state().flatten()[1:] - states[t + 1][1:]).max())
    finally:
        env.close()
    assert max(errs) < 1e-3, errs


def test_convert_adds_robomimic_metadata(pipeline):
    with h5py.File(pipeline["demo"]) as f:
        meta = json.loads(f["data"].attrs["env_args"])
        assert meta["type"] == 1 and meta["env_name"] == "Lift" and meta["env_kwargs"]["robots"] == "Panda"
        n = [f["data"][k].attrs["num_samples"] for k in demo_keys(f)]
        assert f["data"].attrs["total"] == sum(n)
        train = {x.decode() for x in f["mask/train"][()]}
        valid = {x.decode() for x in f["mask/valid"][()]}
        assert train | valid == {"demo_1", "demo_2"} and not train & valid and valid


def test_states_to_obs_writes_upright_images_and_robomimic_keys(pipeline):
    with h5py.File(pipeline["image"]) as f:
        meta = json.loads(f["data"].attrs["env_args"])
        assert meta["env_kwargs"]["camera_names"] == list(CAMS)
        g = f["data/demo_1"]
        T = g["actions"].shape[0]
        for cam in CAMS:
            im = g[f"obs/{cam}_image"]
            assert im.shape == (T, 84, 84, 3) and im.dtype == np.uint8
            assert im.chunks == (1, 84, 84, 3)
        for key in ("robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos", "object"):
            assert g[f"obs/{key}"].shape[0] == T
        # upright: in agentview the bright table is at the bottom, the dark backdrop at the top
        frame = g["obs/agentview_image"][0].astype(float).mean(-1)
        assert frame[-20:].mean() > frame[:20].mean() + 50
        # next_obs is obs shifted by one step
        np.testing.assert_array_equal(g["next_obs/robot0_eef_pos"][:-1], g["obs/robot0_eef_pos"][1:])
        # the rendered low-dim obs follow the recorded states: the cube ends lifted
        assert g["obs/cube_pos"][-1, 2] > g["obs/cube_pos"][0, 2] + 0.03
        assert g["rewards"][-1] == 1.0 and g["dones"][-1] == 1


@pytest.mark.full
def test_states_to_obs_frames_are_the_ones_a_rollout_renders(pipeline, tmp_path):
    """What a policy trains on is what it sees at evaluation: the frames states-to-obs wrote (in a
    worker that makes its env plainly and takes the fast settings at the demo's reload) equal, byte for
    byte, those of a fast-render env set to the same states, and two processes write the same file."""
    from dp_lab.sim.envs import format_obs, make_env, reset_from_xml

    two = states_to_obs(pipeline["demo"], tmp_path / "two.hdf5", camera_names=CAMS, workers=2, progress=False)
    env = make_env("Lift", camera_names=CAMS, camera_size=84)
    try:
        with h5py.File(pipeline["image"]) as one, h5py.File(two) as other, h5py.File(pipeline["demo"]) as demo:
            for k in ("demo_1", "demo_2"):
                g = demo["data"][k]
                reset_from_xml(env, g.attrs["model_file"])
                for t in (0, len(g["states"]) // 2, len(g["states"]) - 1):
                    env.sim.set_state_from_flattened(g["states"][t])
                    env.sim.forward()
                    obs = format_obs(env._get_observations(force_update=True))
                    for cam in CAMS:
                        np.testing.assert_array_equal(one[f"data/{k}/obs/{cam}_image"][t], obs[f"{cam}_image"])
                for cam in CAMS:
                    np.testing.assert_array_equal(one[f"data/{k}/obs/{cam}_image"][()],
                                                  other[f"data/{k}/obs/{cam}_image"][()])
    finally:
        env.close()


@pytest.mark.parametrize("mode", [0, 1, 2])
def test_done_modes(pipeline, mode, tmp_path):
    out = states_to_obs(pipeline["demo"], tmp_path / f"d{mode}.hdf5", done_mode=mode, camera_names=(),
                            workers=1, n_demos=1, progress=False)
    with h5py.File(out) as f:
        g = f["data/demo_1"]
        dones, success = g["dones"][()], g["rewards"][()] > 0
        T = len(dones)
        if mode == 1:
            assert dones.tolist() == [0] * (T - 1) + [1]
        elif mode == 0:
            assert (dones == success).all() and dones.any()
        else:
            assert (dones == (success | (np.arange(T) == T - 1))).all()


def test_to_zarr_round_trip(pipeline, tmp_path):
    buf = hdf5_to_zarr(pipeline["image"], tmp_path / "lift.zarr")
    with h5py.File(pipeline["image"]) as f:
        names = demo_keys(f)
        lengths = [f["data"][k].attrs["num_samples"] for k in names]
        np.testing.assert_array_equal(buf.episode_ends, np.cumsum(lengths))
        ep = buf.get_episode(1)
        np.testing.assert_array_equal(ep["action"], f["data/demo_2/actions"][()])
        np.testing.assert_array_equal(ep["agentview_image"], f["data/demo_2/obs/agentview_image"][()])
        valid = {x.decode() for x in f["mask/valid"][()]}
    assert buf.attrs["val_episodes"] == [i for i, n in enumerate(names) if n in valid]
    assert json.loads(buf.attrs["env_args"])["env_name"] == "Lift"
    only = hdf5_to_zarr(pipeline["image"], tmp_path / "low.zarr", obs_keys=["robot0_eef_pos"])
    # the actions come in both spaces: states-to-obs wrote each demo's OSC goals (dp_lab.sim.absolute)
    assert set(only.keys) == {"action", "action_abs", "robot0_eef_pos"}
    assert only["action_abs"].shape == (only["action"].shape[0], 10)


def test_a_file_gathered_by_robosuites_own_script_goes_through(tmp_path):
    """What robosuite's keyboard-teleop script writes (its own gather function) works unchanged."""
    from robosuite.scripts.collect_human_demonstrations import gather_demonstrations_as_hdf5
    from robosuite.wrappers import DataCollectionWrapper

    from dp_lab.sim.envs import make_env
    from dp_lab.sim.tasks import make_expert
    from dp_lab.sim.tasks.pick import run_episode

    env = make_env("Lift")
    raw = tmp_path / "raw"
    wrapped = DataCollectionWrapper(env, str(raw))
    assert run_episode(wrapped, make_expert("Lift"), seed=7, max_steps=150)["success"]
    wrapped.close()
    out = tmp_path / "teleop"
    out.mkdir()
    gather_demonstrations_as_hdf5(str(raw), str(out), json.dumps({"env_name": "Lift", "robots": "Panda"}))
    theirs = out / "demo.hdf5"
    before = theirs.read_bytes()
    with pytest.raises(OutputError, match="not recorded by dp_lab.*pass --out"):
        convert(theirs)                      # robosuite's file is never changed in place ...
    path = convert(theirs, out=tmp_path / "demo.hdf5")   # ... but converted into a copy
    assert theirs.read_bytes() == before
    image = states_to_obs(path, "image.hdf5", camera_names=("agentview",), camera_height=32, camera_width=32,
                              workers=1, progress=False)
    with h5py.File(image) as f:
        assert f["data/demo_1/obs/agentview_image"].shape[1:] == (32, 32, 3)
        assert f["data/demo_1/dones"][-1] == 1


# ------------------------------------------------------------------------------------------------
# bad input: a clear error naming the file, demo and key; nothing partial left behind
# ------------------------------------------------------------------------------------------------

def make_file(path: Path, demos: dict, env_info=True) -> Path:
    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        if env_info:
            data.attrs["env"] = "Lift"
            data.attrs["env_info"] = json.dumps({"env_name": "Lift", "robots": "Panda"})
            data.attrs["repository_version"] = "1.5.2"
        for name, parts in demos.items():
            g = data.create_group(name)
            if "model_file" in parts:
                g.attrs["model_file"] = parts["model_file"]
            for key in ("states", "actions"):
                if key in parts:
                    g.create_dataset(key, data=parts[key])
    return path


GOOD = {"model_file": "<mujoco/>", "states": np.zeros((5, 32)), "actions": np.zeros((5, 7))}


def test_demos_are_read_in_numeric_order(tmp_path):
    p = make_file(tmp_path / "d.hdf5", {"demo_10": GOOD, "demo_2": GOOD, "demo_0": GOOD, "other": GOOD})
    with h5py.File(p) as f:
        assert demo_keys(f) == ["demo_0", "demo_2", "demo_10"]


@pytest.mark.parametrize("demos,match", [
    ({"demo_1": {k: v for k, v in GOOD.items() if k != "model_file"}}, "demo_1: no 'model_file'"),
    ({"demo_1": {k: v for k, v in GOOD.items() if k != "states"}}, "demo_1: no 'states'"),
    ({"demo_1": GOOD, "demo_2": {**GOOD, "actions": np.zeros((4, 7))}}, "demo_2: 5 states but 4 actions"),
    ({}, "empty dataset"),
])
def test_bad_demo_files(tmp_path, demos, match):
    p = make_file(tmp_path / "bad.hdf5", demos)
    with pytest.raises(DatasetError, match=match) as err:
        convert(p)
    assert str(p) in str(err.value)
    assert sorted(x.name for x in tmp_path.iterdir()) == ["bad.hdf5"]  # nothing else written


def test_not_a_dataset(tmp_path):
    txt = tmp_path / "notes.hdf5"
    txt.write_text("hello")
    with pytest.raises(DatasetError, match="not an HDF5 file"):
        convert(txt)
    other = tmp_path / "other.hdf5"
    with h5py.File(other, "w") as f:
        f.create_dataset("x", data=[1])
    with pytest.raises(DatasetError, match="no 'data' group"):
        states_to_obs(other)
    with pytest.raises(DatasetError, match="no such file"):
        convert(tmp_path / "missing.hdf5")


def test_unconverted_file_says_run_convert(tmp_path):
    p = make_file(tmp_path / "raw.hdf5", {"demo_1": GOOD})
    with pytest.raises(DatasetError, match="run `python -m dp_lab convert"):
        states_to_obs(p)


def test_unknown_camera_and_obs_key(pipeline, tmp_path):
    with pytest.raises(DatasetError, match="unknown camera 'frontcam'.*agentview"):
        states_to_obs(pipeline["demo"], tmp_path / "x.hdf5", camera_names=("frontcam",), workers=1)
    with pytest.raises(DatasetError, match="demo_1: unknown obs key 'gripper_pos'"):
        hdf5_to_zarr(pipeline["image"], tmp_path / "x.zarr", obs_keys=["gripper_pos"])
    assert list(tmp_path.iterdir()) == []


def test_interrupted_run_leaves_nothing(pipeline, tmp_path, monkeypatch):
    calls = []

    def flaky(job):
        calls.append(job[0])
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(job)

    real = _render_demo
    monkeypatch.setattr(observations, "_render_demo", flaky)
    with pytest.raises(KeyboardInterrupt):
        states_to_obs(pipeline["demo"], tmp_path / "half.hdf5", camera_names=(), workers=1, progress=False)
    assert calls == ["demo_1", "demo_2"]
    assert list(tmp_path.iterdir()) == []


def test_existing_output_is_not_overwritten(pipeline):
    with pytest.raises(OutputError, match="overwrite"):
        states_to_obs(pipeline["demo"], pipeline["image"], workers=1)


def test_stack_demo_goes_through_the_whole_pipeline(tmp_path):
    """Stack's reward() needs the action (Lift's does not): its states render, score and convert too."""
    rec = record_demos("Stack", 1, tmp_path / "demo.hdf5", seed_start=0, progress=False)
    convert(rec["path"])
    out = states_to_obs(rec["path"], "low_dim.hdf5", camera_names=(), workers=1, progress=False)
    with h5py.File(out) as f:
        g = f["data/demo_1"]
        T = g["actions"].shape[0]
        assert g["obs/object"].shape[0] == T
        # the recorded states end with cubeA resting on cubeB: robosuite's own reward says success
        assert g["rewards"][-1] == 1.0 and g["dones"][-1] == 1
        assert g["obs/cubeA_pos"][-1, 2] > g["obs/cubeA_pos"][0, 2] + 0.03  # up on cubeB (~4 cm higher)
    buf = hdf5_to_zarr(out, tmp_path / "stack.zarr")
    assert buf.n_episodes == 1 and buf.n_steps == T


def fake_raw_episode(raw: Path, stamp: str, successful: bool, n: int = 4) -> None:
    """One DataCollectionWrapper folder: n + 1 states, n actions, and its flag "a success at some step"."""
    ep = raw / f"ep_{stamp}"
    ep.mkdir(parents=True)
    (ep / "model.xml").write_text("<mujoco/>")
    np.savez(ep / "state_1.npz", env="Stack", states=np.zeros((n + 1, 8)),
             action_infos=np.array([{"actions": np.zeros(7)} for _ in range(n)]), successful=successful)


def test_gather_keeps_what_the_recorder_says_not_any_step_success(tmp_path):
    """A Stack episode that was a success for a moment (cubeA then fell off) is not a demo."""
    raw = tmp_path / "raw"
    fake_raw_episode(raw, "100_1", True)  # a success in the middle only: the recorder says no
    fake_raw_episode(raw, "100_2", True)  # solved at the end
    info = {"env_name": "Stack", "robots": "Panda"}
    robosuite_rule = gather_demos(raw, tmp_path / "any.hdf5", info, seeds=[0, 1])
    ours = gather_demos(raw, tmp_path / "last.hdf5", info, seeds=[0, 1], keep=[False, True])
    with h5py.File(robosuite_rule) as f:
        assert [f[f"data/{k}"].attrs["seed"] for k in f["data"]] == [0, 1]
    with h5py.File(ours) as f:
        assert list(f["data"]) == ["demo_1"] and f["data/demo_1"].attrs["seed"] == 1
        assert f["data/demo_1/states"].shape == (4, 8)  # the state after the last action is dropped
    with pytest.raises(ValueError, match="2 episode folders but 1 keep flags"):
        gather_demos(raw, tmp_path / "x.hdf5", info, keep=[True])
