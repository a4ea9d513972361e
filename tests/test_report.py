"""The summer report's failure taken apart (dp_lab.studies.report, ``python -m dp_lab study report``): the report's
budget and the course's, keyboard-like demos and scripted ones, one cell each, and the refusals."""

import subprocess
import sys
from pathlib import Path

import pytest

from dp_lab.config import get_preset
from dp_lab.data.replay_buffer import ReplayBuffer
from dp_lab.studies import report

ROOT = Path(__file__).resolve().parents[1]
TINY = ["unet.down_dims=[16,32]", "unet.diffusion_step_embed_dim=16", "train.batch_size=16", "train.warmup_steps=2",
        "train.num_steps=4", "train.val_every=2", "train.sample_every=2", "train.checkpoint_every=2"]


def test_the_reports_budget_is_the_reference_colabs_100_epochs_of_64():
    buf = ReplayBuffer.open(ROOT / "data" / "lift_lowdim" / "low_dim.zarr")
    base = get_preset("lift_lowdim")
    course = report.budget_config(base, buf, 6, "course")
    ours = report.budget_config(base, buf, 6, "report")
    windows = report._windows(buf, course, 6)
    assert (course.train.lr, course.train.num_steps, course.train.batch_size) == (base.train.lr, 2000, 256)
    assert (ours.train.lr, ours.train.warmup_steps, ours.train.batch_size) == (1e-4, 500, 64)
    assert ours.train.num_steps == 100 * -(-windows // 64) and ours.data.max_episodes == 6 and ours.data.val_ratio == 0
    with pytest.raises(ValueError, match="expected one of report, course"):
        report.budget_config(base, buf, 6, "paper")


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


def test_the_command_refuses_what_it_cannot_run_in_one_line(tmp_path):
    base = [sys.executable, "-m", "dp_lab", "study", "report", "--json", str(tmp_path / "r.json"),
            "--plot", str(tmp_path / "r.png")]
    r = subprocess.run([*base, "--demos", "5", "6"], capture_output=True, text=True)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "takes one count" in r.stderr
    with pytest.raises(ValueError, match="demo source 'human'"):
        report.report_study(1, sources=("human",), work=tmp_path)
    assert not (tmp_path / "r.json").exists()
