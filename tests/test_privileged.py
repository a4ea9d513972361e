"""Privileged pretraining (dp_lab.training.privileged): the encoders learn the state from the cameras, a
policy starts from them (frozen or fine-tuned), and both stages resume and refuse what they cannot use."""

import json
from pathlib import Path

import pytest
import torch

from dp_lab.config import get_preset, with_overrides
from dp_lab.policy.checkpoint import load_checkpoint, load_policy
from dp_lab.training.loop import train

from test_train import tiny

TARGETS = '["object","robot0_gripper_qpos"]'


def camera(steps=6, *sets):
    cfg = tiny(steps, lowdim_keys=("robot0_eef_pos",), image_keys=("agentview_image",), crop_size=76,
               image_channels=(8, 8, 16), num_keypoints=8, image_feature_dim=16)
    return with_overrides(cfg, list(sets))


@pytest.fixture(scope="module")
def pretrained(sample_zarr, tmp_path_factory):
    out = tmp_path_factory.mktemp("privileged") / "encoders"
    train(camera(6, f"privileged.targets={TARGETS}"), sample_zarr, out, progress=False)
    return out / "checkpoint.pt"


def encoder_state(policy):
    return {k: v.clone() for k, v in policy.image_encoders.state_dict().items()}


def test_the_config_refuses_what_privileged_pretraining_cannot_do():
    with pytest.raises(ValueError, match="needs image encoders"):
        with_overrides(get_preset("lift_lowdim"), [f"privileged.targets={TARGETS}"])
    with pytest.raises(ValueError, match="set privileged.encoders too"):
        with_overrides(get_preset("lift_image"), ["privileged.freeze=true"])
    with pytest.raises(ValueError, match="not both"):
        with_overrides(get_preset("lift_image"), [f"privileged.targets={TARGETS}", "privileged.encoders=x.pt"])
    with pytest.raises(ValueError, match="PrivilegedConfig.targets"):   # a list of keys, not a bare string
        with_overrides(get_preset("lift_image"), ["privileged.targets=object"])
    for key in ("agentview_image", "action", "action_abs"):              # state keys, not images or actions
        with pytest.raises(ValueError, match="not low-dim state keys"):
            with_overrides(get_preset("lift_image"), [f'privileged.targets=["{key}"]'])
    with pytest.raises(ValueError, match="init_from_teacher would load the teacher's encoders"):
        with_overrides(get_preset("lift_image"), ["privileged.encoders=x.pt", "teacher.checkpoint=t.pt",
                                                  "model.objective=flow"])


def test_a_pretraining_run_learns_the_state_from_the_cameras_alone(sample_zarr, pretrained):
    ckpt = load_checkpoint(pretrained)
    assert ckpt["config"]["privileged"]["targets"] == ["object", "robot0_gripper_qpos"]
    assert ckpt["shapes"]["object"] == 10 and ckpt["shapes"]["robot0_gripper_qpos"] == 2
    rows = [json.loads(line) for line in (pretrained.parent / "metrics.jsonl").read_text().splitlines()]
    assert all(r["train_action_mse_error"] is None for r in rows)   # it samples no actions
    assert all(r["loss"] > 0 and r["val_loss"] > 0 for r in rows)
    policy = load_policy(pretrained)
    from dp_lab.data.replay_buffer import ReplayBuffer
    buf = ReplayBuffer.open(sample_zarr)
    obs = {k: torch.as_tensor(buf[k][:6]).reshape(3, 2, *buf[k].shape[1:]) for k in
           ("robot0_eef_pos", "agentview_image", "object", "robot0_gripper_qpos")}
    # the loss is the MSE of the normalised targets predicted from the image features, and nothing else
    feats = policy.image_encoders["agentview_image"](obs["agentview_image"].reshape(6, 84, 84, 3)).reshape(3, 2, -1)
    want = torch.cat([policy.normalizers[k].normalize(obs[k].float()) for k in ("object", "robot0_gripper_qpos")], -1)
    expected = torch.nn.functional.mse_loss(policy.state_head(feats), want)
    torch.testing.assert_close(policy.compute_loss({"obs": obs, "action": torch.zeros(3, 16, 7)}), expected)
    changed = {**obs, "robot0_eef_pos": obs["robot0_eef_pos"] + 5.0}   # the proprioception is no input
    torch.testing.assert_close(policy.state_loss(changed), expected)
    with pytest.raises(ValueError, match="not a policy"):
        policy.predict_action(obs)
    # predict_state: the same head's reading, each target in the simulator's units
    read = policy.predict_state(obs)
    assert list(read) == ["object", "robot0_gripper_qpos"] and read["object"].shape == (3, 2, 10)
    head = policy.state_head(feats)
    torch.testing.assert_close(read["robot0_gripper_qpos"], policy.normalizers["robot0_gripper_qpos"].unnormalize(head[..., 10:]))
    torch.testing.assert_close(policy.normalizers["object"].normalize(read["object"]), head[..., :10], atol=1e-5, rtol=1e-4)


def test_eval_refuses_a_pretraining_run_before_any_episode(pretrained, monkeypatch):
    import dp_lab.sim.evaluate as ev

    def no_episode(*a, **k):
        raise AssertionError("an episode started")
    monkeypatch.setattr(ev, "evaluate", no_episode)
    with pytest.raises(ValueError, match="privileged pretraining run .* not a policy: train one on its encoders"):
        ev.evaluate_checkpoint(pretrained, episodes=1)


def test_a_pretraining_run_resumes_exactly_and_trains_only_its_encoders_and_head(sample_zarr, tmp_path):
    sets = (f"privileged.targets={TARGETS}", "train.precision=fp32")   # one precision for both, whatever auto measures
    train(camera(6, *sets), sample_zarr, tmp_path / "full", progress=False)
    train(camera(6, *sets), sample_zarr, tmp_path / "part", progress=False, stop_at=3)
    train(camera(6, *sets), sample_zarr, tmp_path / "part", progress=False)
    full, part = load_checkpoint(tmp_path / "full" / "checkpoint.pt"), load_checkpoint(tmp_path / "part" / "checkpoint.pt")
    for key in ("model", "ema"):
        flat = full[key] if key == "model" else full[key]["model"]
        for k, v in flat.items():
            got = part[key][k] if key == "model" else part[key]["model"][k]
            torch.testing.assert_close(got, v, rtol=0, atol=0, msg=f"{key} {k}")
    # the denoising network is left as built: the same seed's fresh policy holds the same weights
    fresh = load_checkpoint(tmp_path / "part" / "checkpoint.pt")["model"]
    built = {k: v for k, v in fresh.items() if k.startswith("diffusion.")}
    train(camera(1, *sets), sample_zarr, tmp_path / "one", progress=False)
    one = load_checkpoint(tmp_path / "one" / "checkpoint.pt")["model"]
    assert built and all(torch.equal(one[k], v) for k, v in built.items())
    assert not all(torch.equal(one[k], fresh[k]) for k in fresh if k.startswith("image_encoders."))


def test_a_frozen_policy_keeps_the_pretrained_encoders_and_a_fine_tuned_one_moves_them(sample_zarr, pretrained,
                                                                                      tmp_path):
    source = encoder_state(load_policy(pretrained))
    for freeze in (True, False):
        out = tmp_path / f"freeze_{freeze}"
        train(camera(4, f"privileged.encoders={pretrained}", f"privileged.freeze={str(freeze).lower()}"),
              sample_zarr, out, progress=False)
        ckpt = load_checkpoint(out / "checkpoint.pt")
        from dp_lab.training.teacher import file_digest
        assert ckpt["meta"]["encoders_sha256"] == file_digest(pretrained)
        got = encoder_state(load_policy(out / "checkpoint.pt"))
        same = all(torch.equal(got[k], source[k]) for k in source)
        assert same is freeze, f"freeze={freeze}: the encoders {'moved' if freeze else 'never moved'}"
    with pytest.raises(ValueError, match="needs a privileged pretraining run"):   # a policy left the head behind
        load_policy(out / "checkpoint.pt").predict_state({})


def test_a_policy_on_pretrained_encoders_resumes_exactly_and_refuses_another_file(sample_zarr, pretrained, tmp_path):
    import shutil
    sets = (f"privileged.encoders={pretrained}", "privileged.freeze=true", "train.precision=fp32")
    train(camera(6, *sets), sample_zarr, tmp_path / "full", progress=False)
    train(camera(6, *sets), sample_zarr, tmp_path / "part", progress=False, stop_at=3)
    train(camera(6, *sets), sample_zarr, tmp_path / "part", progress=False)
    full, part = load_checkpoint(tmp_path / "full" / "checkpoint.pt"), load_checkpoint(tmp_path / "part" / "checkpoint.pt")
    for k, v in full["model"].items():
        torch.testing.assert_close(part["model"][k], v, rtol=0, atol=0, msg=k)
    # the encoders' file changed under a half-trained run: its resume is refused
    other = tmp_path / "other.pt"
    shutil.copy(pretrained, other)
    train(camera(6, f"privileged.encoders={other}", "privileged.freeze=true"), sample_zarr, tmp_path / "half",
          progress=False, stop_at=3)
    train(camera(6, f"privileged.targets={TARGETS}", "train.seed=1"), sample_zarr, tmp_path / "again", progress=False,
          stop_at=1)
    shutil.copy(tmp_path / "again" / "checkpoint.pt", other)
    with pytest.raises(ValueError, match="not the file this run started from"):
        train(camera(6, f"privileged.encoders={other}", "privileged.freeze=true"), sample_zarr, tmp_path / "half",
              progress=False)


def test_a_policy_refuses_encoders_it_cannot_use(sample_zarr, pretrained, tmp_path):
    with pytest.raises(FileNotFoundError, match="is not a file"):
        train(camera(2, f"privileged.encoders={tmp_path / 'none.pt'}"), sample_zarr, tmp_path / "a", progress=False)
    wider = camera(2, f"privileged.encoders={pretrained}", "obs.image_feature_dim=32")
    with pytest.raises(ValueError, match="other sizes"):
        train(wider, sample_zarr, tmp_path / "b", progress=False)
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_the_first_lift_measurement_reads_as_the_results_page_says():
    """Issue 30: pretrained encoders, frozen or fine-tuned, against the end-to-end delta U-Net image cell, on
    the same buffer, seed and curve episodes; the minutes count the pretraining in."""
    from claims import apart, says
    from dp_lab.sim.evaluate import wilson_interval
    from dp_lab.studies.curves import read_curve

    root = Path(__file__).resolve().parents[1] / "data" / "studies"
    rows = [json.loads(line) for line in (root / "privileged" / "encoders_metrics.jsonl").read_text().splitlines()]
    pre = rows[-1]["seconds"] / 60
    assert rows[-1]["step"] == 1000 and round(pre, 1) == 3.7
    assert round(rows[0]["val_loss"], 3) == 0.127 and round(rows[-1]["val_loss"], 3) == 0.081
    curves = {"end": read_curve(root / "curves" / "Lift_image_unet_delta_seed0.json"),
              "frozen": read_curve(root / "privileged" / "frozen.json"),
              "finetuned": read_curve(root / "privileged" / "finetuned.json")}
    offset = {"end": 0.0, "frozen": pre, "finetuned": pre}
    got = {k: [(p["successes"], round(p["train_seconds"] / 60 + offset[k], 1)) for p in c["points"]] for k, c in curves.items()}
    assert got == {"end": [(0, 0.6), (0, 1.4), (4, 2.9), (16, 5.7), (20, 11.3)],
                   "frozen": [(0, 4.1), (0, 4.5), (7, 5.1), (16, 6.5), (20, 9.0)],
                   "finetuned": [(0, 4.5), (0, 5.1), (2, 6.6), (13, 9.6), (18, 15.0)]}
    for i in range(5):   # step for step, within noise at every point
        cis = [{"ci95": wilson_interval(got[k][i][0], 20)} for k in got]
        assert not any(apart(a, b) for a in cis for b in cis)
    evals = {"end": json.loads((root / "curves" / "Lift_image_unet_delta_seed0_eval.json").read_text()),
             "frozen": json.loads((root / "privileged" / "frozen_eval.json").read_text()),
             "finetuned": json.loads((root / "privileged" / "finetuned_eval.json").read_text())}
    assert {k: (e["successes"], e["episodes"], e["seed_start"]) for k, e in evals.items()} == {
        "end": (49, 50, 1_000_000), "frozen": (48, 50, 1_000_000), "finetuned": (47, 50, 1_000_000)}
    assert not any(apart(a, b) for a in evals.values() for b in evals.values())
    assert evals["frozen"]["checkpoint"] == "outputs/priv/frozen/snapshots/step_00002000.pt"
    assert evals["finetuned"]["checkpoint"] == "outputs/priv/finetuned/snapshots/step_00002000.pt"
    assert all(e["config"] == "lift_image" and e["train_precision"] == "bf16" for e in evals.values())
    says(root.parents[1] / "docs" / "results.md", (
        "| pretrained encoders, frozen | 0/20 (4.1) | 0/20 (4.5) | 7/20 (5.1) | 16/20 (6.5) | 20/20 (9.0) | 48/50 = 96% (87-99%) |",
        "| pretrained encoders, fine-tuned | 0/20 (4.5) | 0/20 (5.1) | 2/20 (6.6) | 13/20 (9.6) | 18/20 (15.0) | 47/50 = 94% (84-98%) |",
        "2,000 policy steps in 5.3 minutes against the end-to-end 11.3",
        "**Success: within noise everywhere.**"))
    frozen_steps = [p for p in curves["frozen"]["points"] if p["step"] == 2000][0]["train_seconds"] / 60
    assert (round(frozen_steps, 1), round(curves["end"]["points"][-1]["train_seconds"] / 60, 1)) == (5.3, 11.3)
    square_image = json.loads((root.parent / "checkpoints" / "square_image.json").read_text())["eval"]
    says(root.parents[1] / "notebooks" / "07_benchmark.ipynb", (
        "On Lift the three recipes are **within noise** at every point and at their picks (48/50 frozen, 47/50 fine-tuned, "
        "49/50 end to end)", "2,000 policy steps took 5.3 minutes against 11.3",
        "reached 20/20 of the study episodes in 9.0 minutes", f"Square from the cameras ({square_image['success_rate']:.0%} end to end, given the hour)"))
