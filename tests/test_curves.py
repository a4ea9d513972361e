"""Learning curves: snapshots kept on a schedule while training (dp_lab.training.snapshots), evaluated on the study
seeds with Wilson intervals (dp_lab.studies.curves, ``python -m dp_lab curve``), resumed, summarised and plotted."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from dp_lab.studies import curves

from dp_lab.training import snapshots
from dp_lab.policy.checkpoint import load_checkpoint, load_policy
from dp_lab.config import TrainConfig, UnetConfig, get_preset, replace
from dp_lab.training.loop import train



def tiny(steps=6, every=2, spacing="log"):
    return replace(get_preset("lift_lowdim"), unet=UnetConfig(down_dims=(16, 32), diffusion_step_embed_dim=16),
                   train=TrainConfig(batch_size=16, num_steps=steps, warmup_steps=2, val_every=3, sample_every=3,
                                     checkpoint_every=3, snapshot_every=every, snapshot_spacing=spacing,
                                     precision="fp32"))   # "auto" times bf16 at start-up: two runs on a busy machine can differ


@pytest.fixture(scope="module")
def run(sample_zarr, tmp_path_factory):
    out = tmp_path_factory.mktemp("curve") / "run"
    train(tiny(), sample_zarr, out, progress=False)
    return out


def test_the_schedules():
    for every in (1, 3, 250):
        for n in (1, 5, 249, 250, 1000, 4001):
            for spacing in snapshots.SPACINGS:
                steps = snapshots.snapshot_steps(every, spacing, n)
                assert steps == [s for s in range(1, n + 1) if snapshots.is_snapshot_step(s, every, spacing, n)]
                assert steps[-1] == n and steps == sorted(set(steps))
    assert snapshots.snapshot_steps(100, "log", 1000) == [100, 200, 400, 800, 1000]
    assert snapshots.snapshot_steps(0, "linear", 1000) == []
    with pytest.raises(ValueError, match="TrainConfig.snapshot_spacing"):
        TrainConfig(snapshot_spacing="cubic")
    with pytest.raises(ValueError, match="TrainConfig.snapshot_every"):
        TrainConfig(snapshot_every=-1)


def test_a_run_keeps_ema_snapshots_at_its_schedule_and_its_last_step(run):
    got = snapshots.list_snapshots(run)
    assert [s for s, _ in got] == [2, 4, 6]
    final = load_checkpoint(run / "checkpoint.pt")
    seconds = []
    for step, path in got:
        snap = load_checkpoint(path)
        assert snap["step"] == step and snap["model"] == {} and "optimizer" not in snap
        assert snap["config"] == final["config"] and snap["shapes"] == final["shapes"]
        seconds.append(snap["meta"]["train_seconds"])
        assert path.stat().st_size < (run / "checkpoint.pt").stat().st_size / 2
    assert seconds == sorted(seconds) and seconds[0] > 0
    last = load_checkpoint(got[-1][1])["ema"]["model"]
    for k, v in final["ema"]["model"].items():   # the last snapshot is the run's EMA policy, exactly
        assert torch.equal(v, last[k]), k
    assert not load_policy(got[0][1]).training


def test_a_resumed_run_drops_the_snapshots_a_killed_run_took_past_its_checkpoint(sample_zarr, run, tmp_path):
    part = tmp_path / "part"
    train(tiny(), sample_zarr, part, progress=False, stop_at=3)   # checkpoint at 3, snapshot at 2
    ghost = load_checkpoint(snapshots.list_snapshots(run)[-1][1])   # as if a killed run had reached step 4
    snapshots.save_snapshot(part, {**ghost, "step": 4})
    assert [s for s, _ in snapshots.list_snapshots(part)] == [2, 4]
    train(tiny(), sample_zarr, part, progress=False)
    assert [s for s, _ in snapshots.list_snapshots(part)] == [2, 4, 6]
    for (_, a), (_, b) in zip(snapshots.list_snapshots(run), snapshots.list_snapshots(part)):   # resume is exact
        wa, wb = load_checkpoint(a)["ema"]["model"], load_checkpoint(b)["ema"]["model"]
        for k in wa:
            torch.testing.assert_close(wa[k], wb[k], atol=1e-5, rtol=1e-5, msg=k)


def test_a_run_stopped_before_its_first_checkpoint_leaves_no_folder_and_runs_again(sample_zarr, tmp_path, monkeypatch):
    from dp_lab.policy import checkpoint as ck
    real = ck.save_checkpoint

    def stopped(path, *args, **kwargs):   # Ctrl-C as the first checkpoint (step 3) is saved, after a snapshot (2)
        if Path(path).name == "checkpoint.pt":
            raise KeyboardInterrupt
        return real(path, *args, **kwargs)

    out = tmp_path / "run"
    monkeypatch.setattr(ck, "save_checkpoint", stopped)
    with pytest.raises(KeyboardInterrupt, match="no checkpoint was written yet"):
        train(tiny(), sample_zarr, out, progress=False)
    assert not out.exists()
    monkeypatch.setattr(ck, "save_checkpoint", real)
    train(tiny(), sample_zarr, out, progress=False)    # the same command runs again
    assert [s for s, _ in snapshots.list_snapshots(out)] == [2, 4, 6]


def test_a_file_put_among_the_snapshots_keeps_the_run_from_being_replaced(sample_zarr, run, tmp_path):
    import shutil

    from dp_lab import safety
    copy = tmp_path / "copy"
    shutil.copytree(run, copy)
    (copy / "snapshots" / "notes.txt").write_text("mine")
    with pytest.raises(safety.OutputError, match="notes.txt"):
        train(tiny(), sample_zarr, copy, progress=False, resume=False, overwrite=True)
    assert (copy / "snapshots" / "notes.txt").read_text() == "mine"


def point(step, successes, n=20, seconds=None):
    from dp_lab.sim.evaluate import wilson_interval
    return {"step": step, "train_seconds": seconds if seconds is not None else step / 10.0,
            "success_rate": successes / n, "ci95": list(wilson_interval(successes, n))}


def test_the_summary_reads_best_plateau_and_first_steps_off_the_points():
    rising = [point(250, 2), point(500, 9), point(1000, 14), point(2000, 19)]
    s = curves.summarise(rising)
    assert s["status"] == "rising" and s["best"]["step"] == 2000 and s["plateau"]["step"] == 2000
    assert s["first_reaching"] == {"0.5": {"step": 1000, "train_seconds": 100.0},
                                   "0.8": {"step": 2000, "train_seconds": 200.0},
                                   "0.9": {"step": 2000, "train_seconds": 200.0}}
    flat = [point(250, 3), point(500, 18), point(1000, 20), point(2000, 19), point(4000, 20)]
    s = curves.summarise(list(reversed(flat)))   # any order
    # 18/20 (70-97%) does not hold 20/20 in its interval; 20/20 (84-100%) holds every later rate
    assert s["status"] == "plateaued" and s["plateau"]["step"] == 1000 and s["best"]["step"] == 4000
    assert curves.summarise([point(100, 0)])["first_reaching"]["0.5"] is None
    with pytest.raises(ValueError, match="at least one point"):
        curves.summarise([])


def test_a_shifted_curve_moves_its_points_and_its_summary_by_the_first_stage_s_seconds():
    pts = [point(250, 2), point(500, 19), point(1000, 20), point(2000, 20)]
    c = {"points": pts, **curves.summarise(pts), "settings": {"episodes": 20}}
    moved = curves.shifted(c, 60.0)
    assert [p["train_seconds"] for p in moved["points"]] == [p["train_seconds"] + 60.0 for p in pts]
    assert [p["success_rate"] for p in moved["points"]] == [p["success_rate"] for p in pts]
    assert moved["status"] == c["status"] == "plateaued" and moved["plateau"]["step"] == c["plateau"]["step"]
    assert moved["plateau"]["train_seconds"] == c["plateau"]["train_seconds"] + 60.0   # the plot's plateau line moves too
    assert moved["first_reaching"]["0.9"]["train_seconds"] == c["first_reaching"]["0.9"]["train_seconds"] + 60.0
    assert moved["settings"] == c["settings"] and c["points"][0]["train_seconds"] == pts[0]["train_seconds"]


def test_a_curve_read_at_a_budget_is_the_snapshot_a_run_stopped_then_would_have():
    c = {"points": [point(1000, 14), point(250, 2), point(500, 9)]}      # 25, 50, 100 s of training
    assert curves.at_minutes(c, 0.3) is None                            # 18 s: no snapshot yet
    assert curves.at_minutes(c, 50 / 60)["step"] == 500                 # exactly at a snapshot: that one
    assert curves.at_minutes(c, 1.5)["step"] == 500                     # 90 s: the 1000-step one is still ahead
    assert curves.at_minutes(c, 60)["step"] == 1000                     # past the run's end: its last point


def test_the_curve_evaluates_each_snapshot_once_on_the_study_seeds_and_resumes(run, tmp_path, monkeypatch):
    import dp_lab.sim.evaluate as evaluate

    calls = []
    real = evaluate.evaluate_checkpoint

    def counting(path, **kw):
        calls.append((Path(path).name, kw["seed"], kw["episodes"]))
        return real(path, **kw)
    monkeypatch.setattr(evaluate, "evaluate_checkpoint", counting)
    out = tmp_path / "curve.json"
    res = curves.learning_curve(run, episodes=2, max_steps=10, json_path=out, plot=tmp_path / "curve.png",
                                progress=False, log=lambda *_: None)
    assert calls == [(f"step_{s:08d}.pt", 2_000_000, 2) for s in (2, 4, 6)]
    assert [p["step"] for p in res["points"]] == [2, 4, 6]
    for p in res["points"]:
        assert p["episodes"] == 2 and len(p["per_episode"]) == 2 and p["ci95"][0] <= p["success_rate"] <= p["ci95"][1]
        assert [e["seed"] for e in p["per_episode"]] == [2_000_000, 2_000_001]
    assert res["status"] in ("rising", "plateaued") and res["best"]["step"] in (2, 4, 6)
    assert json.loads(out.read_text())["points"] == res["points"]
    assert (tmp_path / "curve.png").stat().st_size > 10_000
    calls.clear()
    again = curves.learning_curve(run, episodes=2, max_steps=10, json_path=out, progress=False)
    assert calls == [] and again["points"] == res["points"]   # nothing evaluated twice
    with pytest.raises(Exception, match="pass --overwrite to start it again"):
        curves.learning_curve(run, episodes=3, max_steps=10, json_path=out, progress=False)


def test_the_command(run, tmp_path):
    base = [sys.executable, "-m", "dp_lab", "curve", "--episodes", "1", "--max-steps", "5"]
    r = subprocess.run([*base, "--run", str(run), "--json", str(tmp_path / "c.json"), "--plot", str(tmp_path / "c.png")],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "step       6: " in r.stdout and ("plateaued from step" in r.stdout or "still rising" in r.stdout)
    assert "python -m dp_lab eval --checkpoint" in r.stdout
    assert curves.read_curve(tmp_path / "c.json")["settings"]["episodes"] == 1
    empty = tmp_path / "empty"
    empty.mkdir()
    r = subprocess.run([*base, "--run", str(empty)], capture_output=True, text=True)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "train.snapshot_every=N" in r.stderr


def test_the_shipped_curve_backs_what_the_results_page_says():
    """docs/results.md: the grid's absolute Lift cell, 693 steps there, trained to 4,000 with snapshots."""
    root = Path(__file__).resolve().parents[1] / "data" / "studies" / "curves"
    c = curves.read_curve(root / "Lift_unet_absolute_seed0.json")
    pts = {p["step"]: p for p in c["points"]}
    assert list(pts) == [125, 250, 500, 1000, 2000, 4000] and c["settings"]["episodes"] == 20
    assert c["settings"]["seed"] == 2_000_000                                     # study seeds
    assert [pts[s]["successes"] for s in pts] == [0, 0, 0, 19, 20, 20]            # the table
    assert c["status"] == "plateaued" and c["plateau"]["step"] == 2000            # "plateaued from step 2,000"
    assert curves.summarise(c["points"]) == {k: c[k] for k in ("best", "plateau", "status", "first_reaching",
                                                               "last_step")}
    ev = json.loads((root / "Lift_unet_absolute_seed0_eval.json").read_text())
    assert (ev["successes"], ev["episodes"], ev["per_episode"][0]["seed"]) == (50, 50, 1_000_000)
    assert ev["checkpoint"].endswith("snapshots/step_00004000.pt") and c["best"]["step"] == 4000
    design = json.loads((root.parent / "design.json").read_text())
    cell = next(r for r in design["rows"] if r["run"] == "Lift_unet_absolute_seed0")
    assert (cell["train_steps"], cell["successes"], cell["episodes"]) == (693, 2, 50)   # "693 steps ... 2/50"
    rec = json.loads((root.parents[1] / "checkpoints" / "lift_lowdim_design_absolute.json").read_text())
    assert (rec["design_run"], rec["train"]["steps"], rec["eval"]["successes"]) == (cell["run"], 693, 1)   # "1/50"
    assert 500 <= cell["train_steps"] < 1000                                        # "on the flat start"


def test_the_readme_row_of_the_converged_absolute_cell_is_the_shipped_curve_and_evaluation():
    """The README's results row: 'Lift, U-Net, absolute actions, to convergence | 4,000 steps, 14.1 min |
    50/50 = 100% (93–100%)', read off the curve's last point and its evaluation on the evaluation seeds."""
    root = Path(__file__).resolve().parents[1]
    row = next(line for line in (root / "README.md").read_text().splitlines()
               if line.startswith("| Lift, U-Net, absolute actions, to convergence |"))
    training, success = [cell.strip() for cell in row.strip("| ").split("|")[1:]]
    c = curves.read_curve(root / "data" / "studies" / "curves" / "Lift_unet_absolute_seed0.json")
    ev = json.loads((root / "data" / "studies" / "curves" / "Lift_unet_absolute_seed0_eval.json").read_text())
    last = max(c["points"], key=lambda p: p["step"])
    assert training == f"{last['step']:,} steps, {last['train_seconds'] / 60:.1f} min"
    lo, hi = ev["ci95"]
    assert success == f"{ev['successes']}/{ev['episodes']} = {ev['success_rate']:.0%} ({lo:.0%}–{hi:.0%})".replace(
        "%–", "–")
    assert c["status"] == "plateaued"                                         # "trained to the curve's plateau"
    stack = json.loads((root / "data" / "studies" / "curves" / "Stack_unet_absolute_seed0_eval.json").read_text())
    design = json.loads((root / "data" / "studies" / "design.json").read_text())
    cell = next(x for x in design["cells"] if (x["task"], x["backbone"], x["action_space"]) == ("Stack", "unet", "absolute"))
    said = f"Stack too: {stack['successes']}/{stack['episodes']} at convergence, {cell['success_rate']:.0%} in the grid"
    assert said in " ".join((root / "README.md").read_text().split())


def test_notebook_06_opens_with_the_four_lift_curves_as_they_are():
    """Notebook 06's opening, "four Lift cells on one clock": each figure it states, from the shipped
    curves and evaluations; "apart" and "within noise" from the Wilson intervals."""
    root = Path(__file__).resolve().parents[1] / "data" / "studies" / "curves"
    cells = [(b, s) for b in ("unet", "transformer") for s in ("delta", "absolute")]
    c = {k: curves.read_curve(root / f"Lift_{k[0]}_{k[1]}_seed0.json") for k in cells}
    at = {(k, m): curves.at_minutes(c[k], m) for k in cells for m in (2, 4, 8, 16)}
    n = lambda k, m: at[(k, m)]["successes"]
    apart = lambda a, b: a["ci95"][1] < b["ci95"][0] or b["ci95"][1] < a["ci95"][0]
    ud, ua, td, ta = cells
    assert n(ud, 2) == 11 and all(n(k, 2) <= 1 for k in (ua, td, ta))                # "only the delta U-Net lifts at all"
    assert all(apart(at[(ud, 2)], at[(k, 2)]) for k in (ua, td, ta))
    assert {n(ud, 4), n(ua, 4)} == {19, 20} and n(td, 4) == n(ta, 4) == 2             # "19 or 20 ... 2 each"
    assert n(ud, 8) == n(ua, 8) == 20 and (n(td, 8), n(ta, 8)) == (7, 13)
    assert all(apart(at[(u, 8)], at[(t, 8)]) for u in (ud, ua) for t in (td, ta))     # "still apart"
    assert sorted(n(k, 16) for k in cells)[0] == 17 and max(n(k, 16) for k in cells) == 20
    assert not any(apart(at[(a, 16)], at[(b, 16)]) for a in cells for b in cells)     # "within noise"
    assert not apart(at[(td, 8)], at[(ta, 8)])                                         # "within noise"
    assert all(n(ta, m) >= n(td, m) or not apart(at[(ta, m)], at[(td, m)]) for m in (2, 4, 8, 16))   # "never behind beyond noise"
    assert all(not apart(at[(ud, m)], at[(ua, m)]) for m in (4, 8, 16))                # absolute trails only at 2 min
    assert all(c[k]["status"] == "plateaued" and c[k]["plateau"]["step"] in (1000, 2000) for k in cells)
    for k in cells:                                                                   # "50/50 ... (93–100%)"
        ev = json.loads((root / f"Lift_{k[0]}_{k[1]}_seed0_eval.json").read_text())
        assert (ev["successes"], ev["episodes"], f"{ev['ci95'][0]:.0%}") == (50, 50, "93%")
        assert ev["checkpoint"].endswith(f"step_{c[k]['best']['step']:08d}.pt")       # the curve's pick
    to90 = {k: round(c[k]["first_reaching"]["0.9"]["train_seconds"] / 60, 1) for k in cells}
    assert to90 == {ud: 3.4, ua: 3.8, ta: 8.7, td: 18.1}
    t_per_step = max(p["train_seconds"] for p in c[ta]["points"]) / c[ta]["last_step"]
    u_per_step = max(p["train_seconds"] for p in c[ua]["points"]) / c[ua]["last_step"]
    assert 2.2 < t_per_step / u_per_step < 2.6                                       # "about 2.4 times the U-Net's"
    nb = json.loads((root.parents[2] / "notebooks" / "06_design_choices.ipynb").read_text())
    text = " ".join(" ".join("".join(x["source"]) for x in nb["cells"] if x["cell_type"] == "markdown").split())
    for said in ("After 2 minutes only the delta U-Net lifts at all (11/20, 34–74%)",
                 "both U-Nets lift 19 or 20 of the 20 while the transformers lift 2 each",
                 "the U-Nets' 20/20 (84–100%) is still apart from the transformers' 7/20 and 13/20",
                 "By 16 minutes the four are within noise (17/20 to 20/20)",
                 "never behind beyond noise (13/20 against 7/20 at 8 minutes, within noise)", "**50/50** of the evaluation episodes (93–100%)",
                 "3.4 minutes (delta U-Net), 3.8 (absolute U-Net), 8.7 (absolute DP-T) and 18.1 (delta DP-T)"):
        assert said in text, said


def test_the_results_page_table_of_the_two_lift_curves_is_the_shipped_json():
    root = Path(__file__).resolve().parents[1]
    page = (root / "docs" / "results.md").read_text()
    for s in ("delta", "absolute"):
        c = curves.read_curve(root / "data" / "studies" / "curves" / f"Lift_unet_{s}_seed0.json")
        cells = " | ".join(f"{p['successes']}/{p['episodes']} ({p['ci95'][0]:.0%}-{p['ci95'][1]:.0%})".replace("%-", "-")
                           for p in c["points"])
        assert f"| {s}: study episodes | {cells} |" in page, s
        first = c["first_reaching"]["0.9"]
        assert first["step"] == 1000                                  # "first reaches 90% ... at 1,000 steps"
    delta = curves.read_curve(root / "data" / "studies" / "curves" / "Lift_unet_delta_seed0.json")
    minutes = " | ".join(f"{p['train_seconds'] / 60:.1f}" for p in delta["points"])
    assert f"| delta: minutes | {minutes} |" in page


def test_the_results_page_reads_the_absolute_stack_curve_and_its_evaluation():
    root = Path(__file__).resolve().parents[1]
    page = (root / "docs" / "results.md").read_text()
    c = curves.read_curve(root / "data" / "studies" / "curves" / "Stack_unet_absolute_seed0.json")
    cells = " | ".join(f"{p['successes']}/{p['episodes']} ({p['ci95'][0]:.0%}-{p['ci95'][1]:.0%})".replace("%-", "-")
                       for p in c["points"])
    minutes = " | ".join(f"{p['train_seconds'] / 60:.1f}" for p in c["points"])
    assert f"| study episodes (95% CI) | {cells} |" in page and f"| minutes of training | {minutes} |" in page
    assert c["status"] == "plateaued" and c["plateau"]["step"] == 2000 == c["best"]["step"]
    ev = json.loads((root / "data" / "studies" / "curves" / "Stack_unet_absolute_seed0_eval.json").read_text())
    lo, hi = ev["ci95"]
    assert f"**{ev['successes']}/{ev['episodes']} = {ev['success_rate']:.0%} ({lo:.0%}-{hi:.0%})".replace("%-", "-") \
        in page.replace("%-", "-")
    assert ev["checkpoint"].endswith("step_00002000.pt")
    delta = json.loads((root / "data" / "checkpoints" / "stack_lowdim.json").read_text())["eval"]
    assert delta["ci95"][0] <= hi and lo <= delta["ci95"][1]                       # "the intervals overlap"
    design = json.loads((root / "data" / "studies" / "design.json").read_text())
    row = next(r for r in design["rows"] if r["run"] == "Stack_unet_absolute_seed0")
    assert (row["train_steps"], row["successes"]) == (1476, 13)                    # "1,476 steps and 13/50 there"


def test_the_goal_error_of_every_snapshot_is_in_cm_and_in_the_networks_units(run, sample_zarr):
    from dp_lab.studies.measures import goal_error_cm, goal_error_over_training
    rows = goal_error_over_training(run, sample_zarr, windows=8)
    assert [r["step"] for r in rows] == [s for s, _ in snapshots.list_snapshots(run)]
    last = rows[-1]
    path = snapshots.list_snapshots(run)[-1][1]
    assert last["goal_error_cm"] == pytest.approx(goal_error_cm(path, sample_zarr, windows=8))   # seeded: the same
    scale = load_policy(path).normalizers["action"].scale[:3]
    assert last["cm_per_unit"] == pytest.approx([5.0 / float(s) for s in scale])   # delta: 5 cm an action unit
    assert last["error_units"] == pytest.approx(last["goal_error_cm"] * 3 / sum(last["cm_per_unit"]))
    with pytest.raises(ValueError, match="no snapshots"):
        goal_error_over_training(run / "snapshots", sample_zarr)


def test_the_results_page_table_of_the_four_lift_cells_is_the_shipped_json():
    root = Path(__file__).resolve().parents[1]
    page = (root / "docs" / "results.md").read_text()
    pct = lambda p: f"({p['ci95'][0]:.0%}-{p['ci95'][1]:.0%})".replace("%-", "-")
    names = {"unet": "U-Net", "transformer": "DP-T"}
    shown_ci = {("unet", "delta", 2), ("unet", "absolute", 2), ("transformer", "delta", 8),
                ("transformer", "delta", 16), ("transformer", "absolute", 8)}   # the cells whose interval the row gives
    for b in ("unet", "transformer"):
        for s in ("delta", "absolute"):
            c = curves.read_curve(root / "data" / "studies" / "curves" / f"Lift_{b}_{s}_seed0.json")
            ev = json.loads((root / "data" / "studies" / "curves" / f"Lift_{b}_{s}_seed0_eval.json").read_text())
            cells = []
            for m in (2, 4, 8, 16):
                p = curves.at_minutes(c, m)
                cells.append(f"{p['successes']}/{p['episodes']}" + (f" {pct(p)}" if (b, s, m) in shown_ci else ""))
            first = c["first_reaching"]["0.9"]
            row = (f"| {names[b]}, {s} | " + " | ".join(cells) + f" | {ev['successes']}/{ev['episodes']} {pct(ev)}, "
                   f"step {c['best']['step']:,} | {first['train_seconds'] / 60:.1f} min ({first['step']:,} steps) |")
            assert row in page, row
    dpt = curves.read_curve(root / "data" / "studies" / "curves" / "Lift_transformer_delta_seed0.json")
    cells = " | ".join(f"{p['successes']}/{p['episodes']} {pct(p)}" for p in dpt["points"])
    assert f"| DP-T delta: study episodes | {cells} |" in page


def _nb06_text(root):
    nb = json.loads((root / "notebooks" / "06_design_choices.ipynb").read_text())
    return " ".join(" ".join("".join(x["source"]) for x in nb["cells"] if x["cell_type"] == "markdown").split())


def test_notebook_06_reads_stack_the_goal_errors_and_its_live_cell_as_they_are():
    root = Path(__file__).resolve().parents[1]
    cur = root / "data" / "studies" / "curves"
    text = _nb06_text(root)
    pct = lambda p: f"({p['ci95'][0]:.0%}–{p['ci95'][1]:.0%})".replace("%–", "–")
    apart = lambda a, b: a["ci95"][1] < b["ci95"][0] or b["ci95"][1] < a["ci95"][0]
    # Stack: "at 1,000 steps ... 13 of the 20 (43–82%), the absolute one 1 (1–24%), intervals apart"
    st = {s: {p["step"]: p for p in curves.read_curve(cur / f"Stack_unet_{s}_seed0.json")["points"]} for s in ("delta", "absolute")}
    d, a = st["delta"][1000], st["absolute"][1000]
    assert (d["successes"], a["successes"]) == (13, 1) and apart(d, a)
    assert [round(x["train_seconds"] / 60, 1) for x in (d, a)] == [4.4, 4.7]
    assert (st["delta"][2000]["successes"], st["absolute"][2000]["successes"]) == (18, 20)
    assert not apart(st["delta"][2000], st["absolute"][2000])
    ev = {s: json.loads((cur / f"Stack_unet_{s}_seed0_eval.json").read_text()) for s in ("delta", "absolute")}
    assert ev["delta"]["checkpoint"].endswith("step_00004000.pt") and ev["absolute"]["checkpoint"].endswith("step_00002000.pt")
    assert not apart(ev["delta"], ev["absolute"])                                      # "within noise"
    for said in (f"stacks 13 of the 20 {pct(d)}, the absolute one 1 {pct(a)}, intervals apart", "(18/20 and 20/20)",
                 f"**{ev['delta']['successes']}/50** {pct(ev['delta'])}", f"**{ev['absolute']['successes']}/50** {pct(ev['absolute'])}"):
        assert said in text, said
    # the goal errors: units, "within 40%", "ahead from 2,000", the falls in cm
    g = json.loads((cur / "goal_error.json").read_text())["rows"]
    unit = lambda n: round(sum(g[n][-1]["cm_per_unit"]) / 3, 1)
    assert (unit("Lift_unet_delta_seed0"), unit("Lift_unet_absolute_seed0"), unit("Stack_unet_absolute_seed0")) == (4.1, 9.5, 12.0)
    pairs = [(f"{t}_{b}_delta_seed0", f"{t}_{b}_absolute_seed0") for t, b in (("Lift", "unet"), ("Lift", "transformer"), ("Stack", "unet"))]
    for dn, an in pairs:
        dd, aa = ({r["step"]: r for r in g[n]} for n in (dn, an))
        steps = sorted(set(dd) & set(aa))
        assert all(aa[s]["error_units"] <= 1.4 * dd[s]["error_units"] for s in steps if s <= 1000)   # "at most 40% behind"
        assert all(aa[s]["error_units"] < dd[s]["error_units"] for s in steps if s >= 2000)
        assert all(aa[s]["goal_error_cm"] > dd[s]["goal_error_cm"] for s in steps)   # "stays above ... at every snapshot"
    lu = {r["step"]: r for r in g["Lift_unet_absolute_seed0"]}
    ld = {r["step"]: r for r in g["Lift_unet_delta_seed0"]}
    su = {r["step"]: r for r in g["Stack_unet_absolute_seed0"]}
    assert [round(lu[1000]["error_units"], 2), round(ld[1000]["error_units"], 2)] == [0.38, 0.44]
    assert round(lu[4000]["error_units"], 2) == round(ld[4000]["error_units"], 2) == 0.20
    assert [round(lu[125]["goal_error_cm"], 1), round(lu[4000]["goal_error_cm"], 1)] == [14.0, 1.9]
    assert [round(su[125]["goal_error_cm"], 1), round(su[8000]["goal_error_cm"], 1)] == [16.0, 1.7]
    for said in ("4.1 cm on Lift", "9.5 cm on Lift, 12.0 on Stack", "at most 40% behind in the first 1,000 steps",
                 "0.38 units against 0.44; at 4,000: 0.20 against 0.20", "from 14.0 cm at 125 steps to 1.9 at 4,000",
                 "from 16.0 to 1.7 at 8,000"):
        assert said in text, said
    # the live cell: the curve's step 1,000, the run planned for 1,000, the shipped snapshot's record
    lift = {p["step"]: p for p in curves.read_curve(cur / "Lift_unet_absolute_seed0.json")["points"]}
    short = json.loads((cur / "Lift_unet_absolute_1000steps_eval.json").read_text())
    assert short["per_episode"][0]["seed"] == lift[1000]["per_episode"][0]["seed"] == 2_000_000   # the same episodes
    assert (short["successes"], lift[1000]["successes"]) == (9, 19) and apart(short, lift[1000])
    rec = json.loads((root / "data" / "checkpoints" / "lift_lowdim_absolute_1000.json").read_text())
    assert rec["train"]["steps"] == 1000 and rec["curve"]["picked_step"] == 1000
    final = json.loads((cur / "Lift_unet_absolute_seed0_eval.json").read_text())
    assert apart(rec["eval"], final)                                                  # "not where it ends"
    for said in (f"lifted 9/20 {pct(short)}, apart from the curve's 19/20 {pct(lift[1000])}",
                 f"lifts {rec['eval']['successes']}/50 {pct(rec['eval'])}, the same run at 4,000 steps 50/50 {pct(final)}"):
        assert said in text, said


def test_the_results_page_reads_the_delta_stack_curve_and_the_goal_errors():
    root = Path(__file__).resolve().parents[1]
    page = (root / "docs" / "results.md").read_text()
    cur = root / "data" / "studies" / "curves"
    c = curves.read_curve(cur / "Stack_unet_delta_seed0.json")
    cells = " | ".join(f"{p['successes']}/{p['episodes']} ({p['ci95'][0]:.0%}-{p['ci95'][1]:.0%})".replace("%-", "-")
                       for p in c["points"])
    assert f"| delta: study episodes | {cells} |" in page
    minutes = " | ".join(f"{p['train_seconds'] / 60:.1f}" for p in c["points"])
    assert f"| delta: minutes | {minutes} |" in page
    assert c["status"] == "plateaued" and c["plateau"]["step"] == 2000
    ev = json.loads((cur / "Stack_unet_delta_seed0_eval.json").read_text())
    assert f"**{ev['successes']}/50 = {ev['success_rate']:.0%} ({ev['ci95'][0]:.0%}-{ev['ci95'][1]:.0%})".replace("%-", "-") \
        in page.replace("%-", "-")
    g = json.loads((cur / "goal_error.json").read_text())["rows"]
    for n, rows in g.items():
        by = {r["step"]: r for r in rows}
        steps = (125, 500, 1000, 2000, 4000)
        row = (f"| {n} | {sum(by[max(by)]['cm_per_unit']) / 3:.1f} | " + " / ".join(f"{by[s]['goal_error_cm']:.1f}" for s in steps)
               + " | " + " / ".join(f"{by[s]['error_units']:.2f}" for s in steps) + " |")
        assert row in page, row
