"""Absolute actions: the rotation 6D maps, and the replay check of the delta-to-absolute conversion."""

from pathlib import Path

import h5py
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dp_lab.sim import absolute
from dp_lab.sim.setup import absolute_controller_config

SAMPLE = Path(__file__).resolve().parents[1] / "data" / "lift_sample" / "image.hdf5"


def test_rotation_6d_round_trips_and_repairs_an_imperfect_prediction():
    mats = Rotation.random(200, random_state=0).as_matrix()
    six = absolute.rot6d_from_matrix(mats)
    assert six.shape == (200, 6) and np.abs(six).max() <= 1 + 1e-12
    np.testing.assert_allclose(absolute.matrix_from_rot6d(six), mats, atol=1e-12)
    noisy = absolute.matrix_from_rot6d(six + np.random.default_rng(0).normal(0, 0.05, six.shape))
    np.testing.assert_allclose(noisy @ np.swapaxes(noisy, -1, -2), np.broadcast_to(np.eye(3), noisy.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(noisy), 1, atol=1e-12)
    env_actions = np.concatenate([np.random.default_rng(1).normal(size=(5, 8, 3)),
                                  Rotation.random(40, random_state=1).as_rotvec().reshape(5, 8, 3),
                                  np.ones((5, 8, 1))], axis=-1)
    policy = absolute.to_policy_action(env_actions)
    assert policy.shape == (5, 8, 10)
    back = absolute.to_env_action(policy)
    np.testing.assert_allclose(back[..., :3], env_actions[..., :3])
    np.testing.assert_allclose(Rotation.from_rotvec(back[..., 3:6].reshape(-1, 3)).as_matrix(),
                               Rotation.from_rotvec(env_actions[..., 3:6].reshape(-1, 3)).as_matrix(), atol=1e-9)


@pytest.fixture(scope="module")
def envs():
    from dp_lab.sim.envs import make_env
    delta, abs_env = make_env("Lift"), make_env("Lift", controller_configs=absolute_controller_config())
    yield delta, abs_env
    delta.close()
    abs_env.close()


def test_each_converted_action_moves_the_arm_as_its_delta_did(envs):
    """From every recorded state, one step of the absolute action and one of the recorded delta land
    the grip site in the same place: the conversion is the controller's own goal. (Both envs start
    from a fresh reset and step through the same states in the same order, so their gripper
    controllers, which keep state outside the sim's, agree too.)"""
    delta_env, abs_env = envs
    with h5py.File(SAMPLE, "r") as f:
        g = f["data"]["demo_2"]
        states, actions, xml = g["states"][()], g["actions"][()], g.attrs["model_file"]
    from dp_lab.sim.envs import reset_from_xml

    abs_actions = absolute.delta_to_absolute(delta_env, xml, states, actions)   # loads the demo's model
    reset_from_xml(abs_env, xml)
    gaps = []
    for t in range(len(actions)):
        ends = []
        for env, action in ((delta_env, actions[t]), (abs_env, abs_actions[t])):
            absolute.set_state(env, states[t])
            ends.append(env.step(action)[0]["robot0_eef_pos"])
        gaps.append(np.linalg.norm(ends[0] - ends[1]))
    assert max(gaps) < 1e-6, (int(np.argmax(gaps)), max(gaps))


def test_replaying_the_converted_actions_reproduces_the_recorded_demos(envs):
    """Each shipped Lift demo, converted and replayed open loop in an absolute-mode env from its first
    state, lifts the cube as the recording did, along the recorded grip-site path: within 1 cm at
    every step and 2 mm on average. (The recording aimed its first step from a stale pose, see
    absolute.set_state, so the replay starts a few millimetres apart and closes in.)"""
    delta_env, abs_env = envs
    with h5py.File(SAMPLE, "r") as f:
        for name in sorted(f["data"], key=lambda k: int(k.split("_")[1])):
            g = f["data"][name]
            states, actions = g["states"][()], g["actions"][()]
            recorded = g["obs"]["robot0_eef_pos"][()]
            abs_actions = absolute.delta_to_absolute(delta_env, g.attrs["model_file"], states, actions)
            assert abs_actions.shape == actions.shape
            np.testing.assert_array_equal(abs_actions[:, 6], actions[:, 6])
            out = absolute.replay_absolute(abs_env, g.attrs["model_file"], states[0], abs_actions)
            gap = np.linalg.norm(out["eef_pos"][:len(recorded)] - recorded, axis=-1)
            assert gap.max() < 0.01 and gap.mean() < 0.002, (name, gap.max(), gap.mean())
            assert out["success"], name          # every shipped demo lifted its cube
            # the naive integral of the deltas (5 cm a unit, from the first goal) is not the controller's
            # goal: each delta starts from where the hand got to, not from the last goal, so it drifts
            naive = abs_actions[0, :3] + np.cumsum(np.clip(actions[:, :3], -1, 1) * 0.05, axis=0) \
                - np.clip(actions[0, :3], -1, 1) * 0.05
            assert np.linalg.norm(naive - abs_actions[:, :3], axis=-1).max() > 0.02, name


def test_conversion_and_replay_refuse_the_wrong_mode(envs):
    delta_env, abs_env = envs
    with h5py.File(SAMPLE, "r") as f:
        g = f["data"]["demo_1"]
        states, actions, xml = g["states"][()], g["actions"][()], g.attrs["model_file"]
    with pytest.raises(ValueError, match="delta-mode OSC_POSE env"):
        absolute.delta_to_absolute(abs_env, xml, states, actions)
    with pytest.raises(ValueError, match="absolute_controller_config"):
        absolute.replay_absolute(delta_env, xml, states[0], actions)
    with pytest.raises(ValueError, match="actions"):
        absolute.delta_to_absolute(delta_env, xml, states, actions[:, :6])


# -- absolute actions through the data path, training and evaluation --------------------------------

TINY = ["train.batch_size=16", "train.num_steps=4", "train.warmup_steps=1", "train.val_every=2",
        "train.sample_every=2", "train.checkpoint_every=2", "unet.down_dims=[16,32]", "unet.n_groups=4",
        "unet.diffusion_step_embed_dim=16"]


def test_states_to_obs_writes_the_goals_and_to_zarr_their_rotation_6d(lowdim_files, envs):
    from dp_lab.data.replay_buffer import ReplayBuffer
    h5, zarr_path = lowdim_files
    buf = ReplayBuffer.open(zarr_path)
    assert buf["action"].shape[1] == 7 and buf["action_abs"].shape == (buf["action"].shape[0], 10)
    with h5py.File(h5, "r") as f:
        names = sorted(f["data"], key=lambda k: int(k.split("_")[1]))
        g = f["data"][names[-1]]
        want = absolute.delta_to_absolute(envs[0], g.attrs["model_file"], g["states"][()], g["actions"][()])
        np.testing.assert_allclose(g["actions_abs"][()], want, atol=1e-9)
    last = buf["action_abs"][buf.episode_ends[-2]:]
    np.testing.assert_allclose(last, absolute.to_policy_action(want), atol=1e-6)   # stored as float32


def test_an_absolute_policy_trains_leaves_rotation_6d_unnormalised_and_evaluates_in_its_mode(lowdim_files, tmp_path,
                                                                                           envs):
    import json
    import subprocess
    import sys

    import torch

    from dp_lab.policy.checkpoint import load_policy
    from dp_lab.config import get_preset, with_overrides
    from dp_lab.sim.evaluate import evaluate
    from dp_lab.sim.rollout import run_rollout
    from dp_lab.training.loop import train
    _, zarr_path = lowdim_files
    cfg = with_overrides(get_preset("lift_lowdim"), TINY + ["data.action_space=absolute"])
    train(cfg, zarr_path, tmp_path / "abs", progress=False)
    policy = load_policy(tmp_path / "abs" / "checkpoint.pt")
    assert policy.action_dim == 10 and policy.cfg.data.action_space == "absolute"
    norm = policy.normalizers["action"]
    assert torch.equal(norm.scale[3:9], torch.ones(6)) and torch.equal(norm.offset[3:9], torch.zeros(6))
    assert not torch.allclose(norm.scale[:3], torch.ones(3))       # the position is min-max normalised
    # a rollout in a delta-mode env is refused before any step, and so is a passed env of the wrong kind
    delta_env, abs_env = envs
    with pytest.raises(ValueError, match="absolute actions .* takes delta ones"):
        run_rollout(delta_env, policy, 0, 4)
    with pytest.raises(ValueError, match="action_space='absolute'"):
        evaluate(policy, "Lift", n_episodes=1, max_steps=4, env=delta_env, progress=False)
    r = run_rollout(abs_env, policy, 0, 16, record_chunks=True)
    assert r["actions"].shape == (16, 7) and r["chunks"][0][1].shape == (policy.horizon, 7)
    # the command line: eval builds the absolute-mode env from the checkpoint's config
    out = subprocess.run([sys.executable, "-m", "dp_lab", "eval", "--checkpoint", str(tmp_path / "abs" / "checkpoint.pt"),
                          "--episodes", "1", "--max-steps", "8", "--json", str(tmp_path / "e.json")],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
    assert json.loads((tmp_path / "e.json").read_text())["episodes"] == 1
    # export keeps the action space, so the small copy is evaluated in the same mode
    from dp_lab.policy.checkpoint import export_checkpoint
    small = load_policy(export_checkpoint(tmp_path / "abs" / "checkpoint.pt", tmp_path / "small.pt"))
    assert small.cfg.data.action_space == "absolute" and small.action_dim == 10
    assert run_rollout(abs_env, small, 0, 8)["actions"].shape == (8, 7)


def test_a_delta_policy_is_refused_by_an_absolute_env_and_absolute_training_by_data_without_goals(envs, tmp_path):
    from dp_lab.policy.checkpoint import load_policy
    from dp_lab.config import get_preset, with_overrides
    from dp_lab.sim.rollout import run_rollout
    from dp_lab.training.loop import train
    shipped = Path(__file__).resolve().parents[1] / "data" / "checkpoints" / "lift_lowdim.pt"
    with pytest.raises(ValueError, match="delta actions .* takes absolute ones"):
        run_rollout(envs[1], load_policy(shipped), 0, 4)
    from dp_lab.data.dataset import hdf5_to_zarr
    old = tmp_path / "old.zarr"                        # the sample was recorded before absolute actions
    hdf5_to_zarr(SAMPLE, old, obs_keys=["robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos", "object"])
    cfg = with_overrides(get_preset("lift_lowdim"), TINY + ["data.action_space=absolute"])
    with pytest.raises(ValueError, match="no absolute actions"):
        train(cfg, old, tmp_path / "run", progress=False)
    assert not (tmp_path / "run").exists()
    with pytest.raises(ValueError, match="DataConfig.action_space"):
        with_overrides(cfg, ["data.action_space=velocity"])


def test_the_shipped_buffers_absolute_actions_read_as_the_results_page_says():
    """Issue 29, "check the normalisation of the absolute position and of rotation 6D": the position spans
    tens of centimetres (mapped onto [-1, 1]); rotation 6D passes through, its numbers in [-1, 1] by
    construction, two of them spanning nearly all of it (the turn about the vertical)."""
    import torch

    from claims import says
    from dp_lab.config import ABSOLUTE_ROT_DIMS
    from dp_lab.core.normalize import MinMaxNormalizer
    from dp_lab.data.replay_buffer import ReplayBuffer

    root = Path(__file__).resolve().parents[1]
    spans = {}
    for task in ("lift", "stack"):
        x = np.asarray(ReplayBuffer.open(root / "data" / f"{task}_lowdim" / "low_dim.zarr")["action_abs"][:])
        assert x.shape[1] == 10 and np.abs(x[:, 3:9]).max() <= 1.0 + 1e-6
        spans[task] = x.max(0) - x.min(0)
        norm = MinMaxNormalizer.fit(x, identity_dims=ABSOLUTE_ROT_DIMS)
        t = torch.as_tensor(x[:50])
        torch.testing.assert_close(norm.normalize(t)[:, 3:9], t[:, 3:9])        # passes through
        assert norm.normalize(t)[:, :3].abs().max() <= 1.0 + 1e-5                # the position onto [-1, 1]
    cm = {t: " ".join(f"{100 * v:.1f}" for v in spans[t][:3]) for t in spans}
    assert cm == {"lift": "19.2 15.6 22.0", "stack": "24.5 26.0 22.2"}
    rot = {t: " ".join(f"{v:.2f}" for v in spans[t][3:9]) for t in spans}
    assert rot == {"lift": "1.94 0.79 0.14 0.79 1.94 0.03", "stack": "2.00 1.17 0.20 1.17 2.00 0.08"}
    says(root / "docs" / "results.md", (
        "the three position numbers span 19.2, 15.6 and 22.0 cm on Lift and 24.5, 26.0 and 22.2 on Stack",
        "spans 1.94, 0.79, 0.14, 0.79, 1.94 and 0.03 on Lift, 2.00, 1.17, 0.20, 1.17, 2.00 and 0.08 on Stack"))
