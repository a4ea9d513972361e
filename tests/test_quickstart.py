"""The README's main job, in fast mode: every stage of quickstart runs and writes its outputs."""

import json

import pytest

from dp_lab.course.quickstart import run_lift, run_toy


@pytest.mark.full
def test_quickstart_lift_fast(tmp_path):
    out = run_lift(tmp_path, fast=True)
    assert (tmp_path / "lift.mp4").stat().st_size > 0
    assert (tmp_path / "lowdim" / "checkpoint.pt").exists()
    rec = json.loads((tmp_path / "quickstart.json").read_text())
    assert rec["episodes"] == 2 and 0.0 <= rec["success_rate"] <= 1.0
    assert out["ci95"][0] <= out["success_rate"] <= out["ci95"][1]


@pytest.mark.full
def test_quickstart_toy_fast(tmp_path):
    out = run_toy(tmp_path, fast=True, n_samples=50)
    assert (tmp_path / "toy_modes.png").stat().st_size > 0
    assert out["regressor"]["gap"] == 1.0
