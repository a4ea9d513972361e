"""The summer report's failure taken apart (dp_lab.studies.report, ``python -m dp_lab study report``): the report's
budget and the course's, keyboard-like demos and scripted ones, one cell each, and the refusals."""

import subprocess
import sys
from pathlib import Path

import pytest

from dp_lab.config import get_preset
from dp_lab.data.replay_buffer import ReplayBuffer
from dp_lab.studies import data_scaling, report
from claims import apart, says

ROOT = Path(__file__).resolve().parents[1]
TINY = ["unet.down_dims=[16,32]", "unet.diffusion_step_embed_dim=16", "train.batch_size=16", "train.warmup_steps=2",
        "train.num_steps=4", "train.val_every=2", "train.sample_every=2", "train.checkpoint_every=2"]


def test_the_reports_budget_is_the_reference_colabs_100_epochs_of_64():
    buf = ReplayBuffer.open(ROOT / "data" / "lift_lowdim" / "low_dim.zarr")
    base = get_preset("lift_lowdim")
    course = report.budget_config(base, buf, 6, "course")
    ours = report.budget_config(base, buf, 6, "report")
    windows = data_scaling.window_count(buf, course, 6)
    assert (course.train.lr, course.train.num_steps, course.train.batch_size) == (base.train.lr, 2000, 256)
    assert (ours.train.lr, ours.train.warmup_steps, ours.train.batch_size) == (1e-4, 500, 64)
    assert ours.train.num_steps == 100 * -(-windows // 64) and ours.data.max_episodes == 6 and ours.data.val_ratio == 0
    with pytest.raises(ValueError, match="expected one of report, course"):
        report.budget_config(base, buf, 6, "paper")


@pytest.mark.full
def test_each_cell_records_its_demos_trains_and_counts_the_successes_within_200(tmp_path):
    out = report.report_study(1, budgets=("course",), episodes=1, max_steps=12, work=tmp_path, overrides=TINY,
                              progress=False, log=lambda *_: None)
    rows = out["rows"]
    assert [(r["source"], r["budget"], r["n_demos"]) for r in rows] == [("keyboard", "course", 1),
                                                                        ("scripted", "course", 1)]
    keyboard, scripted = rows
    assert keyboard["demo_steps"][0] > 2 * scripted["demo_steps"][0]   # the keyboard's slow demos
    for r in rows:
        assert r["episodes"] == 1 and r["max_steps"] == 12 and r["train_steps"] == 4
        assert 0 <= r["successes_within_200"] <= r["successes"]
    assert (tmp_path / "keyboard_noise0" / "demo.hdf5").exists() and (tmp_path / "noise0" / "demo.hdf5").exists()
    again = report.report_study(1, budgets=("course",), episodes=1, max_steps=12, work=tmp_path, overrides=TINY,
                                progress=False, log=lambda *_: None)
    assert [r["train_seconds"] for r in again["rows"]] == [r["train_seconds"] for r in rows]   # read back, not redone
    assert report.plot_report(out).axes


def test_an_image_cell_trains_lift_image_on_its_cameras_with_the_papers_crop_ratio():
    assert report.base_config("lowdim") == get_preset("lift_lowdim")
    cams = report.base_config("image", 96)
    assert cams.obs.crop_size == 87 and cams.obs.image_keys == get_preset("lift_image").obs.image_keys
    assert report.base_config("image", 84).obs.crop_size == get_preset("lift_image").obs.crop_size == 76
    with pytest.raises(ValueError, match="expected one of lowdim, image"):
        report.base_config("depth")


@pytest.mark.full
def test_an_image_cell_renders_its_demos_at_its_size_and_keeps_a_folder_of_its_own(tmp_path):
    out = report.report_study(1, sources=("scripted",), budgets=("course",), episodes=1, max_steps=4, work=tmp_path,
                              overrides=[*TINY, "obs.crop_size=28"], progress=False, log=lambda *_: None,
                              obs="image", camera_size=32)
    (row,) = out["rows"]
    assert (row["obs"], row["camera_size"], row["train_steps"]) == ("image", 32, 4)
    assert (tmp_path / "runs" / "scripted_course_n1_seed0_image32px" / "eval.json").exists()
    buf = ReplayBuffer.open(tmp_path / "noise0_agentview_robot0_eye_in_hand_32px" / "buffer.zarr")
    assert buf["agentview_image"].shape[1:] == (32, 32, 3)
    assert "32 px cameras" in report.plot_report(out).axes[0].get_title()


def test_the_command_refuses_what_it_cannot_run_in_one_line(tmp_path):
    base = [sys.executable, "-m", "dp_lab", "study", "report", "--json", str(tmp_path / "r.json"),
            "--plot", str(tmp_path / "r.png")]
    r = subprocess.run([*base, "--demos", "5", "6"], capture_output=True, text=True)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "takes one count" in r.stderr
    r = subprocess.run([*base, "--camera-size", "96"], capture_output=True, text=True)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "cameras need --obs image" in r.stderr
    with pytest.raises(ValueError, match="demo source 'human'"):
        report.report_study(1, sources=("human",), work=tmp_path)
    assert not (tmp_path / "r.json").exists()


def test_notebook_03_and_the_shipped_policy_read_the_report_study_as_it_is():
    """Notebook 03, section 1: the budget explains the report's failure, the demos do not."""
    import json
    study = json.loads((ROOT / "data" / "studies" / "report.json").read_text())
    rows = {(r["source"], r["budget"]): r for r in study["rows"]}
    assert study["study"] == "report" and study["n_demos"] == 6 and len(rows) == 4
    assert all(r["episodes"] == 50 and r["seed_start"] == 1_000_000 and r["max_steps"] == 400 for r in rows.values())
    for source in ("keyboard", "scripted"):                       # the Colab's budget fails with either demos ...
        assert rows[source, "report"]["successes"] == 0
        assert apart(rows[source, "report"], rows[source, "course"])   # ... and the course's does not
        assert rows[source, "report"]["train_config"]["train"]["lr"] == 1e-4
    kb, sm = rows["keyboard", "report"], rows["scripted", "report"]
    assert sum(kb["demo_steps"]) > 3 * sum(sm["demo_steps"]) and kb["train_steps"] > 3 * sm["train_steps"]
    rec = json.loads((ROOT / "data" / "checkpoints" / "lift_lowdim_report.json").read_text())
    assert rec["eval"]["successes"] == 0 and rec["train"]["steps"] == kb["train_steps"]
    nb = json.loads((ROOT / "notebooks" / "03_train_lift.ipynb").read_text())
    text = " ".join(" ".join("".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "markdown").split())
    pct = lambda r: f"({r['ci95'][0]:.0%}–{r['ci95'][1]:.0%})".replace("%–", "–")
    kc, sc = rows["keyboard", "course"], rows["scripted", "course"]
    for said in ("**The budget explains the failure; the demos do not.**",
                 f"{kb['successes']}/50 {pct(kb)} from the keyboard demos, {sm['successes']}/50 from the smooth ones",
                 f"the same 6 keyboard demos give {kc['successes']}/50 {pct(kc)}, and the smooth ones {sc['successes']}/50 {pct(sc)}",
                 f"within Lift's 200 actions it lifts the cube in {kc['successes_within_200']} of the 50 episodes",
                 f"apart from the smooth demos' {sc['successes_within_200']}; given 400 actions, in {kc['successes']}, within noise",
                 f"On 6 keyboard demos that is {kb['train_steps']:,} steps", f"only {sm['train_steps']}."):
        assert said in text, said
    from dp_lab.sim.evaluate import wilson_interval
    k200 = {"ci95": wilson_interval(kc["successes_within_200"], 50)}
    s200 = {"ci95": wilson_interval(sc["successes_within_200"], 50)}
    assert apart(k200, s200) and not apart(kc, sc)   # the keyboard's cost: in time, not in skill
    assert "(the report had 6)" not in text   # the 6-against-5 of before
    page = " ".join((ROOT / "docs" / "results.md").read_text().split())
    for where in (text, page):   # 5 demos are one fewer than the report's, never "the report's budget"
        assert "report's budget of 5" not in where and "Five demos are the report's budget" not in where
    assert "Five demos, one fewer than the report's six, are enough for a working policy" in text
    assert "On 5 demos, one fewer than the summer report's 6" in page
    for (source, budget), r in rows.items():
        lo, hi = r["ci95"]
        said = (f"| {budget}: {r['train_steps']:,} steps of {r['batch_size']}, {r['train_seconds'] / 60:.1f} min | "
                f"{r['successes']}/50 ({lo:.0%}-{hi:.0%})".replace("%-", "-"))
        assert said in page, said
    assert f"({kc['mean_steps']:.0f} actions an episode on average, against {sc['mean_steps']:.0f})" in page


def test_notebook_03_and_the_results_page_read_the_camera_cells_as_they_are():
    """Notebook 03, section 1: from the cameras the budget decides first, then six demos cost, whatever their kind
    or size (one row a command, three shipped studies)."""
    import json
    shipped = lambda name: json.loads((ROOT / "data" / "studies" / name).read_text())["rows"]
    cams = {(r["source"], r["budget"], r["camera_size"]): r
            for name in ("report_image.json", "report_image_84px.json", "report_image_scripted.json") for r in shipped(name)}
    states = {(r["source"], r["budget"]): r for r in shipped("report.json")}
    assert set(cams) == {("keyboard", "report", 96), ("keyboard", "course", 96), ("keyboard", "course", 84),
                         ("scripted", "course", 96)}
    for r in cams.values():
        assert r["obs"] == "image" and r["episodes"] == 50 and r["seed_start"] == 1_000_000 and r["max_steps"] == 400
        assert r["train_config"]["obs"]["crop_size"] == {96: 87, 84: 76}[r["camera_size"]]
        assert r["train_config"]["obs"]["image_keys"] == ["agentview_image", "robot0_eye_in_hand_image"]
    assert cams["keyboard", "report", 96]["successes"] == 0 and cams["keyboard", "report", 96]["train_config"]["train"]["lr"] == 1e-4
    course = [cams["keyboard", "course", 96], cams["keyboard", "course", 84], cams["scripted", "course", 96]]
    assert [r["successes"] for r in course] == [14, 22, 26]
    assert not any(apart(a, b) for a in course for b in course)                 # within noise of one another
    assert apart(cams["keyboard", "course", 96], states["keyboard", "course"])   # each apart from its low-dim twin
    assert apart(cams["keyboard", "course", 84], states["keyboard", "course"])
    assert apart(cams["scripted", "course", 96], states["scripted", "course"])
    says(ROOT / "notebooks" / "03_train_lift.ipynb", (
        "the 6 keyboard demos on the Colab's budget lift nothing again: 0/50 (0–7%)",
        "they lift 14/50 (17–42%), apart from the 45/50 the same demos give from states",
        "the same cell lifts 22/50 (31–58%), within noise of 96 px", "The smooth demos at 96 px lift 26/50 (39–65%), "
        "within noise of the keyboard ones and apart from their own 49/50", "in 14 to 26 of 50 episodes",
        "and 38/50 (62–86%) trained again here in bf16"))
    noisy = json.loads((ROOT / "data" / "studies" / "lift_data_image_5_bf16.json").read_text())["rows"][0]
    fp32 = next(r for r in json.loads((ROOT / "data" / "studies" / "lift_data_image.json").read_text())["rows"]
                if r["n_demos"] == 5)
    assert (noisy["successes"], noisy["precision"], noisy["action_noise"], fp32["successes"]) == (38, "bf16", 0.2, 44)
    assert not apart(noisy, fp32) and not apart(noisy, cams["scripted", "course", 96])
    assert apart(noisy, cams["keyboard", "course", 96]) and apart(noisy, cams["keyboard", "course", 84])
    says(ROOT / "docs" / "results.md", (
        "| keyboard | 96 px | report: 1,800 steps of 64, 10.9 min | 0/50 (0-7%) | 0/50 |",
        "| keyboard | 96 px | course: 2,000 steps of 64, 10.2 min | 14/50 (17-42%) | 14/50 |",
        "| keyboard | 84 px | course: 2,000 steps of 64, 7.9 min | 22/50 (31-58%) | 12/50 |",
        "| scripted | 96 px | course: 2,000 steps of 64, 10.9 min | 26/50 (39-65%) | 25/50 |"))
