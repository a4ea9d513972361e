"""``python -m dp_lab study design``: the backbone x action-space grid on one CPU budget, in miniature."""

import json
import subprocess
import sys

import pytest

from dp_lab.studies import design_grid

TINY = ["train.batch_size=16", "train.warmup_steps=1", "train.val_every=5", "train.sample_every=1000",
        "train.checkpoint_every=1000", "unet.down_dims=[16,32]", "unet.n_groups=4", "unet.diffusion_step_embed_dim=16",
        "transformer.n_layer=1", "transformer.n_head=2", "transformer.n_emb=32"]


@pytest.mark.full
def test_the_command_runs_the_grid_at_its_smallest(lowdim_files, tmp_path):
    """The quick tier's run of ``study design``: one seed, one episode a cell, no study episodes."""
    _, zarr_path = lowdim_files
    r = subprocess.run([sys.executable, "-m", "dp_lab", "study", "design", "--tasks", "Lift", "--budget", "Lift=0.3",
                        "--seeds", "0", "--episodes", "1", "--study-episodes", "0", "--max-steps", "8",
                        "--data", f"Lift={zarr_path}", "--workers", "1", "--work", str(tmp_path / "work"),
                        "--set", *TINY, "--json", str(tmp_path / "d.json"), "--plot", str(tmp_path / "d.png")],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-3000:]
    res = json.loads((tmp_path / "d.json").read_text())
    assert {(c["backbone"], c["action_space"]) for c in res["cells"]} == {
        (b, s) for b in design_grid.BACKBONES for s in design_grid.SPACES}
    assert all(c["episodes"] == 1 and len(c["seed_rates"]) == 1 for c in res["cells"])


@pytest.mark.full
def test_the_grid_gives_every_cell_the_same_seconds_and_reports_each_seed(lowdim_files, tmp_path):
    _, zarr_path = lowdim_files
    out_json, out_png = tmp_path / "design.json", tmp_path / "design.png"
    r = subprocess.run([sys.executable, "-m", "dp_lab", "study", "design", "--tasks", "Lift", "--budget", "Lift=1.5",
                        "--seeds", "0", "1", "--episodes", "1", "--study-episodes", "1", "--max-steps", "16",
                        "--data", f"Lift={zarr_path}", "--workers", "2", "--work", str(tmp_path / "work"),
                        "--set", *TINY, "--json", str(out_json), "--plot", str(out_png)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-3000:]
    res = json.loads(out_json.read_text())
    assert len(res["rows"]) == 8 and len(res["cells"]) == 4 and out_png.stat().st_size > 10_000
    for backbone in design_grid.BACKBONES:
        step = res["step_seconds"][f"Lift/{backbone}"]
        rows = [row for row in res["rows"] if row["backbone"] == backbone]
        # one step count per backbone, bought by the budget at the probed step time
        assert {row["train_steps"] for row in rows} == {max(1, round(1.5 / step))}
        assert {(row["action_space"], row["train_seed"]) for row in rows} == {
            (s, seed) for s in design_grid.SPACES for seed in (0, 1)}
        assert all(row["train_config"]["data"]["action_space"] == row["action_space"] for row in rows)
        assert res["latency_ms"][f"Lift/{backbone}"] > 0
    assert set(res["goal_error_cm"]) == {row["run"] for row in res["rows"]}
    assert all(0 < e < 100 for e in res["goal_error_cm"].values())   # cm: a tiny policy is far off, not absurd
    for row in res["rows"]:   # each run's logged curve ends at its last step
        curve = res["curves"][row["run"]]
        assert curve["step"][-1] == row["train_steps"] and curve["step"] == sorted(curve["step"])
        assert len(curve["loss"]) == len(curve["step"]) and all(x > 0 for x in curve["loss"])
    for cell in res["cells"]:
        assert len(cell["seed_rates"]) == 2 and cell["episodes"] == 2
        assert cell["ci95"][0] <= cell["success_rate"] <= cell["ci95"][1]
    best = design_grid.pick(res, "Lift", backbone="transformer")
    assert best["backbone"] == "transformer" and best["study_episodes"] == 1
    # run again: every cell is read back from its eval.json, nothing is trained
    again = subprocess.run(r.args[:-4] + ["--json", str(tmp_path / "again.json"), "--plot", str(tmp_path / "a.png")],
                           capture_output=True, text=True)
    assert again.returncode == 0, again.stderr[-3000:]
    assert json.loads((tmp_path / "again.json").read_text())["rows"] == res["rows"]
    # notebook 06 retrains cells with rerun: from the row's recorded config, the study's own run again
    names = ["Lift_unet_absolute_seed1", "Lift_unet_delta_seed0"]
    again = design_grid.rerun(res, names, {"Lift": zarr_path}, tmp_path / "re", episodes=1, max_steps=16)
    for name, row in zip(names, again):
        old = next(r for r in res["rows"] if r["run"] == name)
        assert row["run"] == name and (tmp_path / "re" / "runs" / name / "checkpoint.pt").exists()
        # "auto" precision is timed at start-up: the rerun pins the one the cell trained in
        pinned = {**old["train_config"], "train": {**old["train_config"]["train"], "precision": old["precision"]}}
        assert old["precision"] in ("fp32", "bf16") and row["precision"] == old["precision"]
        assert (row["train_steps"], row["train_config"], row["val_loss"]) == (
            old["train_steps"], pinned, old["val_loss"])
        assert [(e["seed"], e["success"], e["steps"]) for e in row["per_episode"]] == [
            (e["seed"], e["success"], e["steps"]) for e in old["per_episode"][:1]]
    with pytest.raises(ValueError, match="no run named \\['Lift_unet_delta_seed7'\\]"):
        design_grid.rerun(res, ["Lift_unet_delta_seed7"], {"Lift": zarr_path}, tmp_path / "x", episodes=1)
    with pytest.raises(ValueError, match="needs a dataset for Lift"):
        design_grid.rerun(res, names, {}, tmp_path / "x", episodes=1)


def test_bad_budgets_and_tasks_are_refused_in_one_line():
    with pytest.raises(ValueError, match="TASK=VALUE"):
        design_grid.parse_pairs(["Stack:300"], "--budget", float)
    with pytest.raises(ValueError, match="not a float"):
        design_grid.parse_pairs(["Stack=fast"], "--budget", float)
    with pytest.raises(ValueError, match="missing budgets for \\['Lift'\\]"):
        design_grid.design_study(["Stack", "Lift"], {"Stack": 10})
    with pytest.raises(ValueError, match="must be in"):
        design_grid.design_study(["Lift"], {"Lift": -1})


def test_the_shipped_grid_backs_notebook_06_and_the_readme():
    """What notebook 06 and the README say of data/studies/design.json, and the two checkpoints it ships."""
    from pathlib import Path
    root = Path(__file__).resolve().parents[1]
    res = json.loads((root / "data" / "studies" / "design.json").read_text())
    assert res["tasks"] == ["Stack", "Lift"] and res["seeds"] == [0, 1] and res["episodes"] == 50
    for task in res["tasks"]:
        cells = {(c["backbone"], c["action_space"]): c for c in res["cells"] if c["task"] == task}
        assert len(cells) == 4 and all(c["episodes"] == 100 and len(c["seed_rates"]) == 2 for c in cells.values())
        steps = {b: cells[(b, "delta")]["train_steps"] for b in design_grid.BACKBONES}
        assert 0.35 <= steps["transformer"] / steps["unet"] <= 0.6            # "less than half the steps"
        budget = res["budget_seconds"][task]
        assert all(0.9 * budget <= s <= 1.25 * budget for c in cells.values() for s in c["train_seconds"])
        # "on this budget both of the paper's choices lose, on both tasks"
        best = cells[("unet", "delta")]["success_rate"]
        assert all(c["success_rate"] < best for k, c in cells.items() if k != ("unet", "delta"))
        # "the absolute policies' planned goals are 4-7 cm from the demos' against 2-3 cm for delta"
        for r in (r for r in res["rows"] if r["task"] == task):
            e = res["goal_error_cm"][r["run"]]
            assert (4 <= e <= 7) if r["action_space"] == "absolute" else (1.5 <= e <= 3), (r["run"], e)
    # the grid's two Lift U-Net runs, and their shipped exports
    for space in design_grid.SPACES:
        row = next(r for r in res["rows"] if r["run"] == f"Lift_unet_{space}_seed0")
        rec = json.loads((root / "data" / "checkpoints" / f"lift_lowdim_design_{space}.json").read_text())
        assert rec["design_run"] == row["run"] and rec["train"]["steps"] == row["train_steps"]
    # the transformer and absolute Stack exports are no longer the grid's under-trained runs: each is a
    # cell of the grid trained on (the transformer's: the delta cell, to 4,000 steps; the absolute: to its plateau)
    for name, cell in (("stack_lowdim_transformer", "Stack_transformer_delta_seed0"),
                       ("stack_lowdim_absolute", "Stack_unet_absolute_seed0")):
        rec = json.loads((root / "data" / "checkpoints" / f"{name}.json").read_text())
        assert rec["curve"]["json"] == f"data/studies/curves/{cell}.json"
        curve = json.loads((root / rec["curve"]["json"]).read_text())
        assert rec["train"]["steps"] == rec["curve"]["picked_step"] == curve["best"]["step"]
        assert rec["eval"]["success_rate"] >= 0.9


@pytest.mark.full
def test_an_image_cell_per_backbone_trains_from_both_cameras(tmp_path):
    """``--obs image``: the Lift image presets (lift_image, lift_image_transformer) on rendered cameras,
    one action space and one seed, each cell with the same seconds; the run names say image."""
    import shutil
    from pathlib import Path

    from dp_lab.data.dataset import hdf5_to_zarr
    from dp_lab.data.observations import states_to_obs
    shutil.copy(Path(__file__).resolve().parents[1] / "data" / "lift_sample" / "demo.hdf5", tmp_path / "demo.hdf5")
    h5 = states_to_obs(tmp_path / "demo.hdf5", "img.hdf5", n_demos=3, exclude_next_obs=True, workers=1, progress=False)
    zarr_path = hdf5_to_zarr(h5, tmp_path / "img.zarr").path
    small = [*TINY, "obs.image_channels=[8,8,8]", "obs.num_keypoints=4", "obs.image_feature_dim=8", "train.batch_size=4"]
    res = design_grid.design_study(["Lift"], {"Lift": 2.0}, seeds=[0], episodes=1, study_episodes=0,
                                    work=tmp_path / "work", datasets={"Lift": zarr_path}, workers=2, overrides=small,
                                    max_steps=8, obs="image", spaces=["delta"])
    assert [(r["run"], r["config"]) for r in sorted(res["rows"], key=lambda r: r["run"])] == [
        ("Lift_image_transformer_delta_seed0", "lift_image_transformer"), ("Lift_image_unet_delta_seed0", "lift_image")]
    assert set(res["step_seconds"]) == {"Lift/image/unet", "Lift/image/transformer"} == set(res["latency_ms"])
    for r in res["rows"]:
        assert r["train_config"]["obs"]["image_keys"] == ["agentview_image", "robot0_eye_in_hand_image"]
        assert r["train_steps"] == max(1, round(2.0 / res["step_seconds"][f"Lift/image/{r['backbone']}"]))
    assert len(res["cells"]) == 2 and res["obs"] == "image"
    with pytest.raises(ValueError, match="no preset for \\[\\('Stack', 'image', 'unet'\\)\\]"):
        design_grid.design_study(["Stack"], {"Stack": 1.0}, obs="image", backbones=["unet"])
    with pytest.raises(ValueError, match="obs must be one of"):
        design_grid.design_study(["Lift"], {"Lift": 1.0}, obs="depth")


def test_the_shipped_image_cells_back_notebook_06():
    """What notebook 06 says of data/studies/design_image.json (one Lift image cell per backbone)."""
    from pathlib import Path
    root = Path(__file__).resolve().parents[1] / "data" / "studies"
    img = json.loads((root / "design_image.json").read_text())
    assert (img["obs"], img["tasks"], img["spaces"], img["seeds"], img["episodes"]) == ("image", ["Lift"], ["delta"], [0], 50)
    cells = {c["backbone"]: c for c in img["cells"]}
    assert set(cells) == set(design_grid.BACKBONES)
    assert all(r["train_config"]["obs"]["image_keys"] for r in img["rows"])
    step = img["step_seconds"]
    assert 1.0 < step["Lift/image/transformer"] / step["Lift/image/unet"] < 1.2             # "1.09 times"
    assert cells["transformer"]["train_steps"] / cells["unet"]["train_steps"] > 0.85         # "nearly the same steps"
    (lo_u, hi_u), (lo_t, hi_t) = cells["unet"]["ci95"], cells["transformer"]["ci95"]
    assert lo_u <= hi_t and lo_t <= hi_u                                                     # "their intervals overlap"
    low = json.loads((root / "design.json").read_text())
    low_step = low["step_seconds"]
    assert low_step["Lift/transformer"] / low_step["Lift/unet"] > 2.2                        # "instead of 2.4 times"
    lift = {c["backbone"]: c["success_rate"] for c in low["cells"] if c["task"] == "Lift" and c["action_space"] == "delta"}
    assert lift["unet"] - lift["transformer"] > 0.3                                          # "53% to 12%"
