"""The way out to lerobot and back (issue 35): demos written as a LeRobotDataset v3.0 and read back, and,
in the full tier, read by lerobot's own LeRobotDataset in lerobot's own environment (it pins an older
torch than the course: ``.ci/run`` builds it and names its python in ``DP_LAB_LEROBOT_PYTHON``)."""

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

import dp_lab
from dp_lab.data.hdf5 import DatasetError
from dp_lab.data.lerobot import lerobot_name, read_lerobot, write_lerobot
from dp_lab.data.replay_buffer import ReplayBuffer

pytest.importorskip("pyarrow", reason="the LeRobotDataset format is parquet: environment.txt pins pyarrow")
CHECK = Path(__file__).with_name("lerobot_check.py")
LEROBOT_PYTHON = os.environ.get("DP_LAB_LEROBOT_PYTHON")


def small_buffer(path, lengths=(6, 9, 4), seed=0) -> ReplayBuffer:
    """Episodes like Push-T's with a camera: action (T, 2), agent_pos (T, 2), keypoints (T, 16), frames."""
    rng = np.random.default_rng(seed)
    eps = [{"action": rng.uniform(0, 512, (n, 2)), "agent_pos": rng.uniform(0, 512, (n, 2)),
            "block_keypoints": rng.uniform(0, 512, (n, 16)),
            "overhead_image": rng.integers(0, 256, (n, 12, 16, 3), dtype=np.uint8)} for n in lengths]
    env_args = json.dumps({"env_name": "PushT", "type": "task", "env_kwargs": {}, "control_freq": 10})
    return ReplayBuffer.write(path, eps, attrs={"env_args": env_args})


def test_names_follow_lerobots_convention():
    assert lerobot_name("action") == "action" and lerobot_name("action_abs") == "action_abs"
    assert lerobot_name("overhead_image") == "observation.images.overhead"
    assert lerobot_name("agent_pos") == "observation.agent_pos"
    assert lerobot_name("agent_pos", {"agent_pos": "observation.state"}) == "observation.state"


def test_a_buffer_goes_out_as_lerobot_v3_and_comes_back_the_same(tmp_path):
    import pyarrow.parquet as pq

    src = small_buffer(tmp_path / "src.zarr")
    out = write_lerobot(tmp_path / "src.zarr", tmp_path / "ds")
    info = json.loads((out / "meta" / "info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] == 10 and info["total_frames"] == 19
    assert info["total_episodes"] == 3 and info["splits"] == {"train": "0:3"}
    assert info["features"]["observation.images.overhead"] == {"dtype": "image", "shape": [12, 16, 3],
                                                               "names": ["height", "width", "channels"]}
    assert info["features"]["observation.block_keypoints"]["shape"] == [16]
    data = pq.read_table(out / "data" / "chunk-000" / "file-000.parquet")
    assert data.column("index").to_pylist() == list(range(19))
    assert data.column("episode_index").to_pylist() == [0] * 6 + [1] * 9 + [2] * 4
    assert data.column("frame_index").to_pylist()[6:9] == [0, 1, 2]
    np.testing.assert_allclose(data.column("timestamp").to_numpy()[6:9], [0.0, 0.1, 0.2], rtol=1e-6)
    eps = pq.read_table(out / "meta" / "episodes" / "chunk-000" / "file-000.parquet").to_pylist()
    assert [(e["dataset_from_index"], e["dataset_to_index"], e["length"]) for e in eps] == [(0, 6, 6), (6, 15, 9), (15, 19, 4)]
    assert eps[0]["tasks"] == ["PushT"]
    stats = json.loads((out / "meta" / "stats.json").read_text())
    np.testing.assert_allclose(stats["action"]["mean"], src["action"][:].mean(0), rtol=1e-5)
    np.testing.assert_allclose(stats["action"]["q50"], np.median(src["action"][:], 0), rtol=1e-4)
    assert np.array(stats["observation.images.overhead"]["mean"]).shape == (3, 1, 1)

    back = read_lerobot(out, tmp_path / "back.zarr")
    assert back.keys == src.keys and back.episode_ends.tolist() == src.episode_ends.tolist() == [6, 15, 19]
    for k in src.keys:
        if k == "overhead_image":
            assert np.array_equal(back[k][:], src[k][:])                        # PNG is lossless
        else:
            np.testing.assert_allclose(back[k][:], src[k][:], rtol=1e-6)        # float32, as lerobot keeps numbers
    assert json.loads(back.attrs["env_args"])["env_name"] == "PushT"          # train's task check still works


def test_data_files_split_at_episodes_past_their_size_and_read_back_in_order(tmp_path):
    small_buffer(tmp_path / "src.zarr", lengths=(5,) * 7)
    out = write_lerobot(tmp_path / "src.zarr", tmp_path / "ds", file_mb=1500 / 2**20)
    files = sorted((out / "data").rglob("*.parquet"))
    assert len(files) > 2
    import pyarrow.parquet as pq
    eps = pq.read_table(out / "meta" / "episodes" / "chunk-000" / "file-000.parquet").to_pylist()
    assert sorted({e["data/file_index"] for e in eps}) == list(range(len(files)))
    assert read_lerobot(out, tmp_path / "back.zarr").episode_ends.tolist() == list(range(5, 36, 5))


def test_the_shipped_pusht_demos_export_with_lerobots_names_by_the_command(cli, tmp_path):
    code, err = cli("to-lerobot", "--dataset", str(dp_lab.shipped("pusht", "pusht.zarr")), "--out", "pusht_lr",
                    "--rename", "agent_pos=observation.state", "block_keypoints=observation.environment_state")
    assert code == 0, err
    info = json.loads((tmp_path / "pusht_lr" / "meta" / "info.json").read_text())
    assert info["total_episodes"] == 200 and info["total_frames"] == 37157 and info["fps"] == 10
    assert {"observation.state", "observation.environment_state", "action"} <= set(info["features"])
    code, err = cli("from-lerobot", "--root", "pusht_lr", "--out", "back.zarr", "--keys", "action", "observation.state")
    assert code == 0, err
    back, src = ReplayBuffer.open(tmp_path / "back.zarr"), ReplayBuffer.open(dp_lab.shipped("pusht", "pusht.zarr"))
    assert back.keys == ("action", "agent_pos")                 # named back as dp_lab wrote them
    np.testing.assert_allclose(back["agent_pos"][:], src["agent_pos"][:], rtol=1e-6)


def test_bad_inputs_fail_in_one_line_before_work(cli, tmp_path):
    src = small_buffer(tmp_path / "src.zarr")
    assert src.n_episodes == 3
    code, err = cli("to-lerobot", "--dataset", "nothing.zarr", "--out", "ds")
    assert code == 2 and "nothing.zarr does not exist" in err and not (tmp_path / "ds").exists()
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("keep")
    code, err = cli("to-lerobot", "--dataset", "src.zarr", "--out", "mine", "--overwrite")
    assert code == 2 and "left alone" in err and (tmp_path / "mine" / "notes.txt").read_text() == "keep"
    code, err = cli("to-lerobot", "--dataset", "src.zarr", "--out", "ds", "--rename", "agent_pos")
    assert code == 2 and "KEY=LEROBOT_NAME" in err
    code, err = cli("to-lerobot", "--dataset", "src.zarr", "--out", "ds", "--rename", "agent_pos=action")
    assert code == 2 and "['action'] to two keys" in err and not (tmp_path / "ds").exists()
    code, err = cli("from-lerobot", "--root", "src.zarr", "--out", "b.zarr")
    assert code == 2 and "not a LeRobotDataset" in err
    out = write_lerobot(tmp_path / "src.zarr", tmp_path / "ds")
    info = json.loads((out / "meta" / "info.json").read_text())
    info["features"]["observation.images.wrist"] = {"dtype": "video", "shape": [3, 8, 8], "names": None}
    (out / "meta" / "info.json").write_text(json.dumps(info))
    with pytest.raises(DatasetError, match="stored as mp4 video"):
        read_lerobot(out, tmp_path / "b.zarr", keys=["action", "observation.images.wrist"])
    assert read_lerobot(out, tmp_path / "b.zarr").keys == src.keys    # video left out by default


needs_lerobot = pytest.mark.skipif(not LEROBOT_PYTHON, reason="needs lerobot's own environment: set "
                                   "DP_LAB_LEROBOT_PYTHON to its python (.ci/run builds one)")


@pytest.mark.full
@needs_lerobot
def test_lerobots_own_reader_opens_the_export_and_sees_the_same_steps(tmp_path):
    src = small_buffer(tmp_path / "src.zarr", lengths=(20, 30, 25))
    out = write_lerobot(tmp_path / "src.zarr", tmp_path / "ds", task="push the T")
    r = subprocess.run([LEROBOT_PYTHON, str(CHECK), "read", str(out), str(tmp_path / "seen.npz")],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    seen = np.load(tmp_path / "seen.npz")
    assert int(seen["len"]) == 75 and int(seen["num_episodes"]) == 3 and int(seen["fps"]) == 10
    ends = [0, 20, 50, 75]
    for i in seen["picks"]:
        e = int(np.searchsorted(ends, i, side="right") - 1)
        assert int(seen[f"{i}/episode_index"]) == e and int(seen[f"{i}/frame_index"]) == i - ends[e]
        np.testing.assert_allclose(seen[f"{i}/action"], src["action"][i], rtol=1e-6)
        np.testing.assert_allclose(seen[f"{i}/observation.block_keypoints"], src["block_keypoints"][i], rtol=1e-6)
        frame = seen[f"{i}/observation.images.overhead"]                     # lerobot's (C, H, W) on [0, 1]
        assert frame.shape == (3, 12, 16)
        assert np.array_equal(np.round(frame.transpose(1, 2, 0) * 255).astype(np.uint8), src["overhead_image"][i])
        assert str(seen[f"{i}/task"]) == "push the T"
    mid = int(seen["picks"][2])                        # frame 37: 13 steps left in its episode of 50, then padding
    np.testing.assert_allclose(seen["chunk"][:13], src["action"][mid:50], rtol=1e-6)
    assert seen["chunk_pad"].tolist() == [False] * 13 + [True] * 3
    np.testing.assert_allclose(seen["stats_action_mean"], src["action"][:].mean(0), rtol=1e-5)


@pytest.mark.full
@needs_lerobot
def test_a_dataset_lerobots_own_writer_made_reads_into_a_replay_buffer(tmp_path):
    r = subprocess.run([LEROBOT_PYTHON, str(CHECK), "write", str(tmp_path / "theirs")],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    buf = read_lerobot(tmp_path / "theirs", tmp_path / "ours.zarr", rename={"observation.state": "agent_pos"},
                       env_name="PushT")
    assert buf.keys == ("action", "agent_pos", "top_image") and buf.episode_ends.tolist() == [5, 12, 15]
    ep = buf.get_episode(1)
    assert ep["agent_pos"].tolist() == [[1.0, t] for t in range(7)]
    assert ep["action"][:, 1].tolist() == [t + 0.25 for t in range(7)]
    assert ep["top_image"].shape == (7, 24, 32, 3) and ep["top_image"][3].max() == ep["top_image"][3].min() == 13
    assert json.loads(buf.attrs["env_args"]) == {"env_name": "PushT", "control_freq": 10}
