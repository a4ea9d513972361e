"""Policy, trainer and checkpoints on the shipped Lift sample: shapes, resume, seeds, bad input, DDP."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from dp_lab.policy.checkpoint import CheckpointError, load_checkpoint, load_policy
from dp_lab.config import ObsConfig, TrainConfig, UnetConfig, get_preset, replace, with_overrides
from dp_lab.data.replay_buffer import ReplayBuffer
from dp_lab.data.dataset import images_in_memory, open_replay_buffer
from dp_lab.training.loop import train

SAMPLE = Path(__file__).resolve().parents[1] / "data" / "lift_sample" / "image.hdf5"
TINY = dict(unet=UnetConfig(down_dims=(16, 32), diffusion_step_embed_dim=16))


def tiny(steps=6, **obs):
    cfg = replace(get_preset("lift_lowdim"), **TINY,
                  train=TrainConfig(batch_size=16, num_steps=steps, warmup_steps=2, val_every=3, sample_every=3,
                                    checkpoint_every=3))
    return replace(cfg, obs=ObsConfig(**obs)) if obs else cfg


@pytest.fixture
def buffer_path(sample_zarr):   # the shipped sample as a zarr, built once a run (conftest.py)
    return sample_zarr


def weights(path):
    return load_checkpoint(path)["model"]


def test_train_writes_checkpoint_and_metrics(buffer_path, tmp_path):
    out = train(tiny(), buffer_path, tmp_path / "run", progress=False)
    assert out["steps"] == 6
    rows = [json.loads(l) for l in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows] == [3, 6]
    assert all(np.isfinite(r["loss"]) and np.isfinite(r["val_loss"]) for r in rows)
    assert all("train_action_mse_error" in r for r in rows)
    # a checkpoint is plain data: torch.load(weights_only=True) reads it
    ckpt = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=True)
    assert ckpt["step"] == 6 and ckpt["shapes"]["action"] == 7
    assert set(ckpt) >= {"config", "model", "ema", "optimizer", "lr_scheduler", "meta"}


def test_policy_predicts_chunks_from_a_checkpoint(buffer_path, tmp_path):
    train(tiny(), buffer_path, tmp_path / "run", progress=False)
    policy = load_policy(tmp_path / "run" / "checkpoint.pt")
    buf = ReplayBuffer.open(buffer_path)
    obs = {k: torch.as_tensor(buf[k][:2]).float()[None].repeat(3, 1, 1) for k in policy.obs_keys}
    out = policy.predict_action(obs, generator=torch.Generator().manual_seed(0))
    assert out["action_pred"].shape == (3, 16, 7) and out["action"].shape == (3, 8, 7)
    torch.testing.assert_close(out["action"], out["action_pred"][:, 1:9])
    # normalizer statistics came with it: predictions are in the data's range, roughly
    lo, hi = buf["action"][:].min(0), buf["action"][:].max(0)
    assert (out["action_pred"].numpy() > lo - 2 * (hi - lo)).all()


def test_resume_continues_exactly(buffer_path, tmp_path):
    train(tiny(steps=6), buffer_path, tmp_path / "full", progress=False)
    cfg3 = tiny(steps=6)
    # a run interrupted after 3 steps (its checkpoint at step 3), then resumed to 6
    train(cfg3, buffer_path, tmp_path / "part", progress=False, stop_at=3)
    assert load_checkpoint(tmp_path / "part" / "checkpoint.pt")["step"] == 3
    out = train(cfg3, buffer_path, tmp_path / "part", progress=False)
    assert out["steps"] == 6
    a, b = weights(tmp_path / "full" / "checkpoint.pt"), weights(tmp_path / "part" / "checkpoint.pt")
    for k in a:
        torch.testing.assert_close(a[k], b[k], atol=1e-5, rtol=1e-5, msg=k)


def test_seeded_runs_are_reproducible(buffer_path, tmp_path):
    train(tiny(), buffer_path, tmp_path / "a", progress=False)
    train(tiny(), buffer_path, tmp_path / "b", progress=False)
    a, b = weights(tmp_path / "a" / "checkpoint.pt"), weights(tmp_path / "b" / "checkpoint.pt")
    assert all(torch.equal(a[k], b[k]) for k in a)
    cfg = tiny()
    train(replace(cfg, train=replace(cfg.train, seed=1)), buffer_path, tmp_path / "c", progress=False)
    c = weights(tmp_path / "c" / "checkpoint.pt")
    assert not all(torch.equal(a[k], c[k]) for k in a)


def test_image_policy_trains(buffer_path, tmp_path):
    cfg = tiny(steps=2, lowdim_keys=("robot0_eef_pos",), image_keys=("agentview_image",), crop_size=76,
               image_channels=(8, 8, 16), num_keypoints=8, image_feature_dim=16)
    out = train(cfg, buffer_path, tmp_path / "img", progress=False)
    assert out["shapes"]["agentview_image"] == [84, 84, 3]
    policy = load_policy(out["checkpoint"])
    obs = {"robot0_eef_pos": torch.zeros(1, 2, 3), "agentview_image": torch.zeros(1, 2, 84, 84, 3, dtype=torch.uint8)}
    assert policy.predict_action(obs)["action"].shape == (1, 8, 7)
    with pytest.raises(ValueError, match="per-step shape"):
        policy.predict_action({**obs, "agentview_image": torch.zeros(1, 2, 64, 64, 3, dtype=torch.uint8)})


def test_images_in_memory_train_exactly_as_read_from_zarr(buffer_path, tmp_path):
    """Loading the images into RAM (DataConfig.image_cache_mib) is only faster: the same weights."""
    cfg = tiny(steps=2, lowdim_keys=("robot0_eef_pos",), image_keys=("agentview_image",), crop_size=76,
               image_channels=(8, 8, 16), num_keypoints=8, image_feature_dim=16)
    said = {}
    for name, mib in (("ram", 2048), ("zarr", 0)):
        said[name] = []
        train(replace(cfg, data=replace(cfg.data, image_cache_mib=mib)), buffer_path, tmp_path / name,
              progress=False, log=said[name].append)
    assert any("loaded" in m for m in said["ram"]) and any("reading frames" in m for m in said["zarr"])
    a, b = weights(tmp_path / "ram" / "checkpoint.pt"), weights(tmp_path / "zarr" / "checkpoint.pt")
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_image_budget_counts_every_copy(buffer_path):
    buf = ReplayBuffer.open(buffer_path)
    mib = buf["agentview_image"].nbytes / 2**20
    said = []
    loaded = images_in_memory(buf, ("agentview_image",), budget_mib=2 * mib, log=said.append)
    np.testing.assert_array_equal(loaded["agentview_image"], buf["agentview_image"][:])
    # three processes (a rank and two DataLoader workers) would each hold a copy: over the budget
    assert images_in_memory(buf, ("agentview_image",), budget_mib=2 * mib, copies=3, log=said.append) == {}
    assert "x 3 copies is over DataConfig.image_cache_mib" in said[-1]
    assert images_in_memory(buf, (), budget_mib=0) == {}


# -- bad input ---------------------------------------------------------------------------------

def test_dataset_missing_an_obs_key(buffer_path, tmp_path):
    cfg = tiny(lowdim_keys=("robot0_eef_pos", "cube_velocity"))
    with pytest.raises(ValueError, match=r"has no \['cube_velocity'\]"):
        train(cfg, buffer_path, tmp_path / "x", progress=False)


def test_resume_with_another_config_is_refused(buffer_path, tmp_path):
    train(tiny(), buffer_path, tmp_path / "run", progress=False)
    other = with_overrides(tiny(), ["unet.down_dims=[8,16]"])
    with pytest.raises(ValueError, match="another config.*unet"):
        train(other, buffer_path, tmp_path / "run", progress=False)


def test_a_checkpoint_older_than_a_config_field_resumes_at_its_default(buffer_path, tmp_path):
    """A run saved before a field existed (data.max_episodes came later) resumes when the field is at its
    default, which is the old behaviour; set to anything else it is another config."""
    train(tiny(), buffer_path, tmp_path / "run", progress=False, stop_at=3)
    path = tmp_path / "run" / "checkpoint.pt"
    ckpt = torch.load(path, weights_only=True)
    del ckpt["config"]["data"]["max_episodes"]
    torch.save(ckpt, path)
    assert train(tiny(), buffer_path, tmp_path / "run", progress=False)["steps"] == 6
    torch.save(ckpt, path)
    with pytest.raises(ValueError, match="data.max_episodes was 0, now 2"):
        train(with_overrides(tiny(), ["data.max_episodes=2"]), buffer_path, tmp_path / "run", progress=False)


def test_checkpoint_on_data_of_other_shapes_is_refused(buffer_path, tmp_path):
    train(tiny(), buffer_path, tmp_path / "run", progress=False)
    policy = load_policy(tmp_path / "run" / "checkpoint.pt")
    obs = {k: torch.zeros(1, 2, 5) for k in policy.obs_keys}  # 5-D where it trained on 10/3/4/2
    with pytest.raises(ValueError, match="per-step shape"):
        policy.predict_action(obs)


def test_nan_in_a_batch_stops_with_the_step_number(buffer_path, tmp_path):
    buf = ReplayBuffer.open(buffer_path)
    eps = [buf.get_episode(i, keys=["action", *get_preset("lift_lowdim").obs.lowdim_keys]) for i in range(buf.n_episodes)]
    for e in eps:
        e["robot0_eef_pos"] = e["robot0_eef_pos"].copy()
        e["robot0_eef_pos"][5:] = np.nan
    bad = ReplayBuffer.write(tmp_path / "nan.zarr", eps)
    cfg = tiny()
    with pytest.raises(ValueError, match="non-finite"):  # caught already when fitting the normalizer
        train(cfg, bad.path, tmp_path / "x", progress=False)


def test_corrupt_and_foreign_checkpoints(tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint at all")
    with pytest.raises(CheckpointError, match="corrupt"):
        load_policy(bad)
    torch.save({"state_dict": {}}, tmp_path / "foreign.pt")
    with pytest.raises(CheckpointError, match="not a dp_lab checkpoint"):
        load_policy(tmp_path / "foreign.pt")
    with pytest.raises(CheckpointError, match="no such"):
        load_policy(tmp_path / "missing.pt")


def test_a_damaged_or_outlandish_checkpoint_is_refused_before_use(tmp_path):
    """Issue 34: 4 KiB zeroed in the middle (the zip's CRCs flag it), shapes.action = 1e9 or -3, an image
    of 40,000 px: each a one-line CheckpointError, before any policy is built."""
    import shutil

    shipped = Path(__file__).resolve().parents[1] / "data" / "checkpoints" / "lift_lowdim.pt"
    damaged = tmp_path / "damaged.pt"
    shutil.copy(shipped, damaged)
    data = bytearray(damaged.read_bytes())
    middle = len(data) // 2
    data[middle:middle + 4096] = bytes(4096)
    damaged.write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match="fails its CRC check"):
        load_policy(damaged)
    assert load_policy(shipped) is not None                                   # the intact file still loads
    ckpt = torch.load(shipped, weights_only=True)
    for key, bad in (("action", 10**9), ("action", -3), ("object", 2.5), ("agentview_image", [40_000, 40_000, 3])):
        crafted = tmp_path / f"{key}.pt"
        torch.save({**ckpt, "shapes": {**ckpt["shapes"], key: bad}}, crafted)
        with pytest.raises(CheckpointError, match="out of range"):
            load_policy(crafted)


def test_hdf5_dataset_is_cached_as_zarr(tmp_path):
    import shutil
    src = tmp_path / "image.hdf5"
    shutil.copy(SAMPLE, src)
    buf = open_replay_buffer(src, progress=False)
    assert Path(buf.path) == tmp_path / "image.zarr" and buf.n_episodes == 5


def test_overrides():
    cfg = with_overrides(get_preset("cpu"), ["train.lr=3e-4", "unet.down_dims=[32,64]", "data.task=Stack"])
    assert cfg.train.lr == 3e-4 and cfg.unet.down_dims == (32, 64) and cfg.data.task == "Stack"
    with pytest.raises(ValueError, match="no field"):
        with_overrides(cfg, ["train.learning_rate=1"])
    with pytest.raises(ValueError, match="part.field=value"):
        with_overrides(cfg, ["lr=1"])


@pytest.mark.full
def test_ddp_two_cpu_processes(buffer_path, tmp_path):
    """The same entry point under torchrun: 2 processes, gloo, gradients averaged, one checkpoint."""
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_port", "29531",
           "-m", "dp_lab", "train", "--dataset", str(buffer_path), "--config", "lift_lowdim", "--out",
           str(tmp_path / "ddp"), "--set", "unet.down_dims=[16,32]", "unet.diffusion_step_embed_dim=16",
           "train.batch_size=16", "train.num_steps=4", "train.val_every=2", "train.sample_every=2",
           "train.warmup_steps=1"]
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    rows = [json.loads(l) for l in (tmp_path / "ddp" / "metrics.jsonl").read_text().splitlines()]
    assert rows[-1]["step"] == 4 and rows[-1]["world_size"] == 2
    assert load_checkpoint(tmp_path / "ddp" / "checkpoint.pt")["meta"]["world_size"] == 2


def test_hdf5_cache_is_rebuilt_when_the_hdf5_changes(tmp_path):
    """A notebook run in fast mode, then at full size, writes the same image.hdf5 twice: the cached
    zarr must follow the file, not the first run."""
    import shutil
    import h5py

    data = tmp_path / "image.hdf5"
    shutil.copy(SAMPLE, data)
    assert open_replay_buffer(data, progress=False).n_episodes == 5
    with h5py.File(data, "a") as f:  # the "new run": fewer demos in the same file
        del f["data/demo_5"]
    assert open_replay_buffer(data, progress=False).n_episodes == 4
    assert open_replay_buffer(data, progress=False).n_episodes == 4  # and it is cached again
