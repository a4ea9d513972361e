"""dp_lab.studies, the regression baseline and their plots: the measures are right on known input,
the sweeps run the settings they say, and the ambiguous start really is ambiguous."""

from pathlib import Path

import matplotlib
import numpy as np
import pytest
import torch

matplotlib.use("Agg")

from dp_lab import studies

from dp_lab.studies import viz  # noqa: E402
from dp_lab.config import TrainConfig, UnetConfig, get_preset, replace  # noqa: E402
from dp_lab.policy import DiffusionPolicy  # noqa: E402
from dp_lab.studies.regression import RegressionPolicy, train_regression  # noqa: E402
from dp_lab.sim.envs import format_obs, reset_seeded  # noqa: E402
from dp_lab.sim.tasks.pick import ROT_SCALE, down_frame  # noqa: E402
from dp_lab.sim.rollout import action_change, run_rollout  # noqa: E402

SAMPLE = Path(__file__).resolve().parents[1] / "data" / "lift_sample" / "image.hdf5"
TINY = dict(unet=UnetConfig(down_dims=(16, 32), diffusion_step_embed_dim=16))
LIFT_SHAPES = {"action": 7, "object": 10, "robot0_eef_pos": 3, "robot0_eef_quat": 4, "robot0_gripper_qpos": 2}


def tiny_lift_policy():
    torch.manual_seed(0)
    return DiffusionPolicy(replace(get_preset("lift_lowdim"), **TINY), LIFT_SHAPES).eval()


def mat_to_quat_xyzw(R):
    from robosuite.utils.transform_utils import mat2quat
    return mat2quat(R)


# --- measures --------------------------------------------------------------------------------------

def test_action_change_measures_arm_jumps_and_ignores_the_gripper():
    still = np.zeros((10, 7))
    assert action_change(still) == 0.0
    flip = np.zeros((5, 7))
    flip[::2, 0] = 1.0       # dx alternates 1, 0, 1, 0, 1: every step changes by 1
    flip[:, 6] = [-1, 1, -1, 1, -1]  # gripper jumps: not counted
    assert action_change(flip) == pytest.approx(1.0)
    assert action_change(np.zeros((1, 7))) == 0.0
    with pytest.raises(ValueError, match=r"\(T, D_a\)"):
        action_change(np.zeros(7))


def test_first_yaw_commands_reads_the_first_executed_action():
    a = np.zeros((2, 16, 7))
    a[0, 1, 5], a[1, 1, 5], a[:, 0, 5] = 0.7, -1.0, 0.3  # index 0 is the past step: not executed
    np.testing.assert_allclose(studies.first_yaw_commands(a, n_obs_steps=2), [0.7, -1.0])
    with pytest.raises(ValueError, match="N, T_p"):
        studies.first_yaw_commands(np.zeros((16, 7)), 2)


def stack_obs(cube_yaw, heading, hand_yaw=0.0):
    cube_q = mat_to_quat_xyzw(np.array([[np.cos(cube_yaw), -np.sin(cube_yaw), 0],
                                        [np.sin(cube_yaw), np.cos(cube_yaw), 0], [0, 0, 1]]))
    return {"robot0_eef_quat": mat_to_quat_xyzw(down_frame(hand_yaw)), "cubeA_quat": cube_q,
            "cubeA_pos": np.zeros(3), "cubeB_pos": 0.1 * np.array([np.cos(heading), np.sin(heading), 0.0])}


def test_grasp_ambiguity_is_a_tie_at_45_degrees_and_clear_along_a_face():
    # cubeA turned 45 deg, cubeB straight ahead: turning the hand 45 deg left or right is equally good
    tie = studies.grasp_ambiguity(stack_obs(cube_yaw=np.pi / 4, heading=0.0))
    assert tie["gap"] == pytest.approx(0.0, abs=1e-6)
    assert sorted(np.rad2deg(tie["turns"])) == pytest.approx([-45.0, 45.0], abs=1e-4)
    # cubeA square to the hand, cubeB straight ahead: no turn is best, by the full score
    clear = studies.grasp_ambiguity(stack_obs(cube_yaw=0.0, heading=0.0))
    assert clear["gap"] == pytest.approx(1.0, abs=1e-6)
    assert clear["turns"][0] == pytest.approx(0.0, abs=1e-6)


def test_find_ambiguous_start_returns_a_real_near_tie(stack_env):
    seed, amb = studies.find_ambiguous_start(stack_env)
    again = studies.grasp_ambiguity(format_obs(reset_seeded(stack_env, seed)))
    assert again == amb
    a, b = amb["turns"]
    assert amb["gap"] <= 0.02 and a * b < 0 and min(abs(a), abs(b)) >= np.deg2rad(25)
    with pytest.raises(ValueError, match="widen max_gap"):
        studies.find_ambiguous_start(stack_env, seeds=range(5), max_gap=0.0)


# --- rollouts and sweeps ---------------------------------------------------------------------------

def test_rollout_records_executed_actions_and_noise_seed_changes_the_samples(lift_env):
    policy = tiny_lift_policy()
    a = run_rollout(lift_env, policy, seed=5, max_steps=10)
    b = run_rollout(lift_env, policy, seed=5, max_steps=10)
    c = run_rollout(lift_env, policy, seed=5, max_steps=10, noise_seed=123)
    assert a["actions"].shape == (10, 7)
    np.testing.assert_array_equal(a["actions"], b["actions"])  # an episode replays exactly
    assert not np.allclose(a["actions"], c["actions"])          # other noise, other samples
    assert a["action_change"] == pytest.approx(action_change(a["actions"]))


def test_sweeps_run_each_setting_on_the_same_seeds():
    policy = tiny_lift_policy()
    rows = studies.horizon_study(policy, "Lift", action_steps=(1, 15), episodes=2, seed_start=7, max_steps=15,
                                 progress=False)
    assert [r["n_action_steps"] for r in rows] == [1, 15]
    assert [[e["seed"] for e in r["per_episode"]] for r in rows] == [[7, 8], [7, 8]]
    assert policy.n_action_steps == 8  # the sweep puts the policy back as it was
    with pytest.raises(ValueError, match=r"must be in \[1, 15\]"):
        studies.horizon_study(policy, "Lift", action_steps=(16,), episodes=1)
    rows = studies.inference_steps_study(policy, "Lift", steps=(1, 100), episodes=1, max_steps=8, progress=False)
    assert [r["num_inference_steps"] for r in rows] == [1, 100]
    assert rows[1]["inference_ms"] > 10 * rows[0]["inference_ms"]  # 100 U-Net passes against 1
    fig = viz.plot_study(rows, "num_inference_steps", "DDIM steps", "inference_ms", "ms per chunk", log_x=True)
    assert fig.axes[0].get_ylabel() == "success rate" and fig.axes[1].get_ylabel() == "ms per chunk"


# --- the regression baseline -----------------------------------------------------------------------

def test_regression_baseline_fits_the_demos(tmp_path):
    import shutil
    data = tmp_path / "image.hdf5"
    shutil.copy(SAMPLE, data)
    cfg = replace(get_preset("lift_lowdim"), train=TrainConfig(seed=0))
    policy = train_regression(cfg, data, steps=300, progress=False)
    from dp_lab.data.sampler import SequenceDataset, SequenceSampler
    from dp_lab.data.dataset import open_replay_buffer
    buf = open_replay_buffer(tmp_path / "image.zarr")
    batch = torch.utils.data.default_collate(list(SequenceDataset(SequenceSampler(
        buf, 16, 2, 8, keys=["action", *cfg.obs.lowdim_keys], obs_keys=list(cfg.obs.lowdim_keys)))))
    with torch.no_grad():
        mse = policy.compute_loss(batch).item()
        target = policy.normalizers["action"].normalize(batch["action"])
        zero_mse = (target - target.mean(dim=(0, 1))).pow(2).mean().item()
    assert mse < 0.5 * zero_mse  # it learned more than the mean action
    out = policy.predict_action({k: v[:3] for k, v in batch["obs"].items()})
    assert out["action_pred"].shape == (3, 16, 7) and out["action"].shape == (3, 8, 7)
    with pytest.raises(ValueError, match="low-dim obs only"):
        RegressionPolicy(get_preset("lift_image"), {"action": 7})


def test_modes_study_and_its_plot(stack_env):
    seed, _ = studies.find_ambiguous_start(stack_env)
    shapes = {"action": 7, "object": 23, "robot0_eef_pos": 3, "robot0_eef_quat": 4, "robot0_gripper_qpos": 2}
    cfg = replace(get_preset("stack_lowdim"), **TINY)
    torch.manual_seed(0)
    policy, baseline = DiffusionPolicy(cfg, shapes).eval(), RegressionPolicy(cfg, shapes).eval()
    res = studies.modes_study(policy, baseline, n_samples=16, n_rollouts=2, rollout_steps=4, seed=seed)
    assert res["seed"] == seed and len(res["sample_commands"]) == 16 and len(res["rollout_turns"]) == 2
    assert len(set(np.round(res["sample_commands"], 9))) > 1  # independent noise per sample
    assert res["demo_commands"] == [float(np.clip(t / ROT_SCALE, -1, 1)) for t in res["demo_turns"]]
    fig = viz.plot_modes(res)
    assert "yaw command" in fig.axes[0].get_xlabel() and "yaw turn" in fig.axes[1].get_xlabel()


def test_notebook_04_reads_the_t_a_study_within_its_intervals():
    """Notebook 04, section 6: success separates no two T_a settings on 20 episodes; smoothness does."""
    import json
    import statistics
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    rows = {r["n_action_steps"]: r for r in json.loads((root / "data" / "studies" / "stack_horizon.json").read_text())["rows"]}
    assert [round(100 * rows[k]["success_rate"]) for k in (1, 2, 4, 8, 15)] == [95, 85, 95, 90, 75]
    assert all(a["ci95"][0] <= b["ci95"][1] and b["ci95"][0] <= a["ci95"][1]          # "all overlap"
               for a in rows.values() for b in rows.values())

    def change(k):
        ac = [e["action_change"] for e in rows[k]["per_episode"]]
        m, h = statistics.mean(ac), 1.96 * statistics.stdev(ac) / len(ac) ** 0.5
        return m, m - h, m + h

    one, eight, fifteen = change(1), change(8), change(15)
    assert one[1] > eight[2]                                                          # separated
    assert fifteen[1] <= eight[2] and eight[1] <= fifteen[2]                          # "within noise of 8"
    nb = json.loads((root / "notebooks" / "04_evaluate_stack.ipynb").read_text())
    text = " ".join(" ".join("".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "markdown").split())
    said = (f"falls from {one[0]:.2f} ({one[1]:.2f}–{one[2]:.2f}) at $T_a = 1$ to {eight[0]:.2f} "
            f"({eight[1]:.2f}–{eight[2]:.2f}) at $T_a = 8$")
    assert said in text and "success does not separate any two settings" in text, said


@pytest.mark.full
def test_the_regression_baseline_regresses_the_actions_of_its_action_space():
    from dp_lab.data.dataset import episode_rows, open_replay_buffer, split_ids
    from dp_lab.studies.regression import spaces_study
    data = SAMPLE.parents[1] / "lift_lowdim" / "low_dim.zarr"
    cfg = replace(get_preset("lift_lowdim"), train=TrainConfig(seed=0))
    absolute = train_regression(replace(cfg, data=replace(cfg.data, action_space="absolute")), data, steps=200,
                                progress=False)
    buf = open_replay_buffer(data)
    assert absolute.action_dim == buf["action_abs"].shape[1] == 10 and train_regression(
        cfg, data, steps=2, progress=False).action_dim == buf["action"].shape[1] == 7
    lo, hi = absolute.normalizers["action"].unnormalize(torch.tensor([[-1.0] * 10, [1.0] * 10])).numpy()
    rows = episode_rows(buf, ["action_abs"], split_ids(buf, absolute.cfg)[0])["action_abs"]
    assert np.allclose(lo, rows.min(0), atol=1e-4) and np.allclose(hi, rows.max(0), atol=1e-4)   # fitted on the goals
    out = spaces_study(["Lift"], ["delta", "absolute"], [0], steps=20, episodes=2, workers=1, max_steps=12,
                       progress=False, log=lambda *_: None)
    assert [(c["action_space"], c["episodes"], c["seed_start"]) for c in out["cells"]] == [
        ("delta", 2, 1_000_000), ("absolute", 2, 1_000_000)]
    assert all(c["mean_steps"] == 12 and c["successes"] == 0 for c in out["cells"])   # 12 steps lift nothing
