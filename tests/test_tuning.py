"""The equal-tuning sweep (dp_lab.studies.tuning, ``python -m dp_lab study tuning``): the same settings for both
backbones, named and read back, a setting trained and curved once then skipped, the table's spread, and the
command's one-line refusals before any work."""

import json

import pytest

from dp_lab import safety
from dp_lab.sim.evaluate import wilson_interval
from dp_lab.studies import curves as curves_mod
from dp_lab.studies import tuning
from dp_lab.studies.design_grid import grid_config

TINY = ["unet.down_dims=[16,32]", "unet.diffusion_step_embed_dim=16", "train.batch_size=16", "train.val_every=3",
        "train.sample_every=3", "train.checkpoint_every=3", "train.snapshot_every=2"]


def test_both_backbones_get_the_same_lr_and_warmup_grid_and_dpt_its_dropouts_too():
    unet, dpt = tuning.settings("Lift", "unet"), tuning.settings("Lift", "transformer")
    grid = {(s["lr"], s["warmup_steps"]) for s in unet}
    assert len(unet) == len(grid) == len(tuning.LRS) * len(tuning.WARMUPS)
    assert {(s["lr"], s["warmup_steps"]) for s in dpt} == grid
    preset = grid_config("Lift", "transformer", "delta", 0)
    assert {s["p_drop_attn"] for s in dpt if (s["lr"], s["warmup_steps"]) != (preset.train.lr, preset.train.warmup_steps)} \
        == {preset.transformer.p_drop_attn}   # the grid at the preset's dropout
    at_preset = [s["p_drop_attn"] for s in dpt if (s["lr"], s["warmup_steps"]) == (preset.train.lr, preset.train.warmup_steps)]
    assert sorted(at_preset) == sorted(tuning.DROPOUTS) and len(dpt) == len(grid) + len(tuning.DROPOUTS) - 1
    u = grid_config("Lift", "unet", "delta", 0).train
    assert {"lr": u.lr, "warmup_steps": u.warmup_steps} in unet   # each preset is one of its settings


def test_a_name_reads_back_to_its_setting_and_its_config():
    for backbone in ("unet", "transformer"):
        for s in tuning.settings("Stack", backbone):
            name = tuning.setting_name("Stack", backbone, 4, s)
            assert tuning.parse_setting(name) == {"task": "Stack", "backbone": backbone, "seed": 4, "setting": s}
            cfg = grid_config("Stack", backbone, "delta", 4, 10, tuning._overrides(s))
            assert (cfg.train.lr, cfg.train.warmup_steps) == (s["lr"], s["warmup_steps"])
            if backbone == "transformer":
                assert cfg.transformer.p_drop_attn == s["p_drop_attn"]
    assert tuning.setting_name("Lift", "unet", 0, {"lr": 3e-4, "warmup_steps": 500}) == "Lift_unet_seed0_lr0.0003_wu500"
    for other in ("Lift_unet_delta_seed0", "Lift_unet_seed0_lr0.001", "goal_error", "Can_unet_seed0_lr0.001_wu100"):
        assert tuning.parse_setting(other) is None


def test_a_setting_trains_and_curves_once_then_is_skipped(tmp_path, monkeypatch):
    setting = {"lr": 3e-4, "warmup_steps": 2}
    kw = dict(seed=1, work=tmp_path / "runs", curves=tmp_path / "tuning", episodes=1, workers=1, max_steps=5,
              overrides=TINY, progress=False, log=lambda *_: None)
    assert tuning.run_setting("Lift", "unet", setting, 6, **kw) == {"setting": "Lift_unet_seed1_lr0.0003_wu2",
                                                                    "skipped": False}
    curve = curves_mod.read_curve(tmp_path / "tuning" / "Lift_unet_seed1_lr0.0003_wu2.json")
    assert [p["step"] for p in curve["points"]] == [2, 4, 6] and curve["settings"]["seed"] == 2_000_000
    from dp_lab.policy.checkpoint import load_checkpoint
    cfg = load_checkpoint(tmp_path / "runs" / "Lift_unet_seed1_lr0.0003_wu2" / "checkpoint.pt")["config"]
    assert (cfg["train"]["lr"], cfg["train"]["warmup_steps"], cfg["train"]["seed"]) == (3e-4, 2, 1)
    assert cfg["data"]["action_space"] == "delta" and cfg["train"]["num_steps"] == 6

    import dp_lab.training.loop as loop
    monkeypatch.setattr(loop, "train", lambda *a, **k: pytest.fail("a held setting was trained again"))
    assert tuning.run_setting("Lift", "unet", setting, 6, **kw)["skipped"] is True
    (row,) = tuning.tuning_table(tmp_path / "tuning")["settings"]
    assert row["setting"] == setting and row["last"]["step"] == 6 and row["preset"] is False


def _curve(path, successes, episodes=20, steps=(125, 250, 500, 1000)):
    points = [{"step": s, "train_seconds": 30.0 * s / 125, "successes": k, "episodes": episodes,
               "success_rate": k / episodes, "ci95": list(wilson_interval(k, episodes))} for s, k in zip(steps, successes)]
    safety.write_json(safety.Output(path, "curve", overwrite=True),
                      {"run": str(path), "settings": {"episodes": episodes}, "points": points,
                       **curves_mod.summarise(points)})


def test_the_table_says_how_many_settings_reach_90_and_whether_the_preset_is_within_noise_of_the_best(tmp_path):
    name = lambda **s: tuning.setting_name("Lift", "unet", 0, s)
    _curve(tmp_path / f"{name(lr=1e-3, warmup_steps=100)}.json", (0, 5, 12, 17))   # the preset
    _curve(tmp_path / f"{name(lr=3e-4, warmup_steps=100)}.json", (0, 8, 18, 20))   # the best: 20/20, 90% at 500
    _curve(tmp_path / f"{name(lr=1e-4, warmup_steps=500)}.json", (0, 0, 1, 4))
    _curve(tmp_path / f"{name(lr=1e-3, warmup_steps=500)}.json", (0, 2, 12, 20))   # 20/20 too, but 90% at 1000
    _curve(tmp_path / "Lift_unet_delta_seed0.json", (0, 0, 0, 0))                  # another study's: not read
    table = tuning.tuning_table(tmp_path)
    assert len(table["settings"]) == 4
    (b,) = table["backbones"]
    assert (b["settings"], b["reaching_0.9"], b["last_successes"]) == (4, 2, [4, 17, 20, 20])
    assert b["best"] == name(lr=3e-4, warmup_steps=100)   # tied at 20/20: the one at 90% sooner
    assert b["best_reaches_0.9"]["step"] == 500
    assert b["preset"] == name(lr=1e-3, warmup_steps=100)
    assert b["preset_within_noise_of_best"] is True       # 17/20 (64-95%) against 20/20 (84-100%)
    _curve(tmp_path / f"{name(lr=1e-3, warmup_steps=100)}.json", (0, 1, 3, 9))
    assert tuning.tuning_table(tmp_path)["backbones"][0]["preset_within_noise_of_best"] is False   # 9/20: apart
    assert tuning.plot_tuning(table).axes


def test_the_command_refuses_bad_input_in_one_line_before_any_work(tmp_path, cli):
    base = ["study", "tuning", "--json", str(tmp_path / "t.json"),
            "--plot", str(tmp_path / "t.png")]
    for extra, message in ((["--tasks", "Can", "--train-steps", "10"], "the grid's tasks are"),
                           ([], "needs --train-steps"),
                           (["--train-steps", "10", "--seeds", "0", "1"], "one training seed"),
                           (["--train-steps", "10", "--study-episodes", "0"], "--study-episodes of at least 1"),
                           (["--train-steps", "9", "--data", f"Lift={tmp_path / 'none.zarr'}"], "no such dataset")):
        rc, err = cli(*base, *extra)
        assert rc == 2 and err.count("\n") == 1 and message in err, err
    assert not (tmp_path / "t.json").exists() and not (tmp_path / "outputs").exists()


def test_the_shipped_sweep_reads_as_the_results_page_and_notebook_06_say():
    from pathlib import Path
    root = Path(__file__).resolve().parents[1]
    table = tuning.tuning_table(root / "data" / "studies" / "tuning")
    got = {(r["backbone"], r["setting"]["lr"], r["setting"]["warmup_steps"], r["setting"].get("p_drop_attn")):
           [p["successes"] for p in r["points"]] for r in table["settings"] if r["task"] == "Lift"}
    assert got == {("unet", 1e-4, 100, None): [0, 0, 0, 0], ("unet", 1e-4, 500, None): [0, 0, 0, 0],
                   ("unet", 3e-4, 100, None): [0, 0, 1, 9], ("unet", 3e-4, 500, None): [0, 0, 0, 4],
                   ("unet", 1e-3, 100, None): [0, 0, 12, 19], ("unet", 1e-3, 500, None): [0, 0, 1, 20],
                   ("transformer", 1e-4, 100, 0.3): [0, 1, 1, 1], ("transformer", 1e-4, 500, 0.3): [0, 0, 1, 1],
                   ("transformer", 3e-4, 100, 0.3): [1, 0, 3, 4], ("transformer", 3e-4, 500, 0.3): [0, 0, 1, 4],
                   ("transformer", 1e-3, 100, 0.3): [1, 2, 7, 12], ("transformer", 1e-3, 500, 0.3): [0, 1, 2, 12],
                   ("transformer", 1e-3, 100, 0.1): [0, 3, 8, 14], ("transformer", 1e-3, 100, 0.0): [1, 4, 11, 15]}
    rows = {(r["backbone"], r["setting"]["lr"], r["setting"]["warmup_steps"], r["setting"].get("p_drop_attn")): r
            for r in table["settings"]}
    assert all(r["last"]["step"] == 1000 and r["last"]["episodes"] == 20 for r in rows.values())
    assert rows["unet", 1e-3, 100, None]["preset"] and rows["transformer", 1e-3, 100, 0.3]["preset"]
    assert sum(r["preset"] for r in rows.values()) == 2
    ci = {k: r["last"]["ci95"] for k, r in rows.items()}
    apart = lambda a, b: ci[a][1] < ci[b][0] or ci[b][1] < ci[a][0]
    u_pre, t_pre = ("unet", 1e-3, 100, None), ("transformer", 1e-3, 100, 0.3)
    assert apart(("unet", 3e-4, 100, None), u_pre)                       # "3e-4 is apart from the U-Net's preset"
    assert apart(("transformer", 1e-4, 100, 0.3), t_pre) and apart(("transformer", 1e-4, 500, 0.3), t_pre)
    assert not apart(("transformer", 3e-4, 100, 0.3), t_pre) and not apart(("transformer", 3e-4, 500, 0.3), t_pre)
    spread = {b["backbone"]: b for b in table["backbones"]}
    assert spread["unet"]["reaching_0.9"] == 2 and spread["transformer"]["reaching_0.9"] == 0
    assert spread["unet"]["best"].endswith("lr0.001_wu500") and spread["transformer"]["best"].endswith("_drop0")
    assert spread["unet"]["preset_within_noise_of_best"] and spread["transformer"]["preset_within_noise_of_best"]
    assert not apart(("unet", 1e-3, 500, None), ("transformer", 1e-3, 100, 0.0))   # the two bests: within noise
    raw = {r["name"]: max(json.loads((root / "data" / "studies" / "tuning" / f"{r['name']}.json").read_text())["points"],
                          key=lambda p: p["step"])["train_seconds"] for r in table["settings"]}
    minutes = {k: round(raw[r["name"]] / 60, 1) for k, r in rows.items()}   # as the log prints them
    u = [m for k, m in minutes.items() if k[0] == "unet"]
    t = [m for k, m in minutes.items() if k[0] == "transformer"]
    assert (min(u), max(u), min(t), max(t)) == (3.7, 4.6, 5.9, 9.8) and minutes["transformer", 1e-3, 100, 0.0] == 5.9
    assert sorted(m for k, m in minutes.items() if k[0] == "transformer" and k[3] != 0.0)[0] == 7.9
    page = " ".join((root / "docs" / "results.md").read_text().split())
    for said in ("| U-Net | 3e-4 | 100 | | 0 / 0 / 1 / 9 (26-66%) | 4.2 |",
                 "| U-Net | 1e-3 (the preset) | 100 | | 0 / 0 / 12 / 19 (76-99%) | 4.4 |",
                 "| U-Net | 1e-3 | 500 | | 0 / 0 / 1 / 20 (84-100%) | 3.7 |",
                 "| DP-T | 1e-3 (the preset) | 100 | 0.3 | 1 / 2 / 7 / 12 (39-78%) | 9.1 |",
                 "| DP-T | 1e-3 | 100 | 0.0 | 1 / 4 / 11 / 15 (53-89%) | 5.9 |",
                 "3e-4 is apart from the U-Net's preset (9/20 against 19/20)",
                 "1e-4 is apart from its preset (1/20 against 12/20) and 3e-4 (4/20, 8-42%) just within noise of it",
                 "each preset is within noise of its backbone's best setting (U-Net 19/20 against 20/20; DP-T 12/20 "
                 "against 15/20, dropout 0)",
                 "the best of each are within noise of each other (20/20, 84-100%, against 15/20, 53-89%)",
                 "5.9 to 9.8 minutes for 1,000 against 3.7 to 4.6"):
        assert said in page, said
    nb = json.loads((root / "notebooks" / "06_design_choices.ipynb").read_text())
    text = " ".join(" ".join("".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "markdown").split())
    for said in ("lifts the cube in 19/20 and 20/20 of the study episodes at 1,000 steps with lr 1e-3",
                 "9/20 and 4/20 with 3e-4, and never with the paper's 1e-4",
                 "lifts 12/20 with either warm-up at the preset's attention dropout (0.3), 14/20 at dropout 0.1 and "
                 "15/20 (53–89%) with none, its best; with 3e-4 it lifts 4/20 and with 1e-4 1/20, apart from the "
                 "preset's 12/20 (39–78%) only at 1e-4",
                 "Two U-Net settings reach 90% of the study episodes within 1,000 steps, and no DP-T setting does",
                 "the best DP-T setting is within noise of the best U-Net setting (15/20, 53–89%, against 20/20, 84–100%)",
                 "(12, 14 and 15 of 20)", "took 5.9 to 9.8 minutes for the 1,000 steps, the U-Net's 3.7 to 4.6",
                 "(5.9 minutes against 7.9 to 9.8)"):
        assert said in text, said


def test_the_shipped_sweep_summary_is_the_table_of_the_held_settings():
    from pathlib import Path
    studies = Path(__file__).resolve().parents[1] / "data" / "studies"
    shipped = json.loads((studies / "tuning.json").read_text())
    table = tuning.tuning_table(studies / "tuning")
    assert shipped["settings"] == table["settings"] and shipped["backbones"] == table["backbones"]
    assert shipped["command"].startswith("python -m dp_lab study tuning --tasks Lift --backbones unet transformer "
                                         "--train-steps 1000 --study-episodes 20")
    assert (studies / "tuning.png").stat().st_size > 20_000
