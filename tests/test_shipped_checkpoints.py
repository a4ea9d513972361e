"""The checkpoints in data/checkpoints: small, plain data, and they replay their recorded episodes.

Evaluation is seeded per episode (placement, robot noise and the policy's sampling noise), so the
first recorded episodes come out the same again; the full 50-episode figures are reproduced with the
``eval_command`` in each JSON record.
"""

import json
from pathlib import Path

import pytest
import torch

from dp_lab.policy.checkpoint import load_policy
from dp_lab.sim.evaluate import evaluate_checkpoint
from dp_lab.runtime import cpu_kind

ROOT = Path(__file__).resolve().parents[1]
CKPTS = ROOT / "data" / "checkpoints"
NAMES = ["lift_lowdim", "lift_image", "stack_lowdim", "stack_image", "mycobot_lowdim", "lift_lowdim_5demos",
         "stack_lowdim_transformer", "stack_lowdim_absolute", "lift_lowdim_design_delta", "lift_lowdim_design_absolute",
         "lift_lowdim_absolute_1000", "lift_lowdim_report", "can_lowdim", "square_lowdim", "square_lowdim_mh", "can_image", "square_image", "square_image_mh",
         "lift_lowdim_flow", "lift_lowdim_reflow", "lift_lowdim_reflow_250", "stack_lowdim_flow", "stack_lowdim_reflow",
         "lift_image_flow", "lift_image_reflow", "pusht_lowdim"]


@pytest.mark.parametrize("name", NAMES)
def test_record_and_file_agree(name):
    rec = json.loads((CKPTS / f"{name}.json").read_text())
    path = CKPTS / f"{name}.pt"
    assert path.stat().st_size < 6 * 2**20
    ckpt = torch.load(path, weights_only=True)
    assert ckpt["config"]["name"] == rec["config"] and name.startswith(rec["config"])   # lift_lowdim_5demos: lift_lowdim
    assert ckpt["step"] == rec["train"]["steps"]
    ev = rec["eval"]
    assert ev["episodes"] == len(rec["eval_per_episode"]) == 50
    assert ev["successes"] == sum(e["success"] for e in rec["eval_per_episode"])
    lo, hi = ev["ci95"]
    assert lo <= ev["success_rate"] <= hi
    policy = load_policy(path)
    assert policy.cfg.name == rec["config"] and not policy.training


REPLAYS = [("lift_lowdim", 3), ("lift_image", 1), ("stack_lowdim", 2), ("stack_image", 1), ("mycobot_lowdim", 3),
           ("lift_lowdim_5demos", 2), ("stack_lowdim_transformer", 1), ("stack_lowdim_absolute", 2),
           ("lift_lowdim_design_delta", 2), ("lift_lowdim_design_absolute", 1), ("lift_lowdim_absolute_1000", 1),
           ("lift_lowdim_report", 1), ("can_lowdim", 2), ("square_lowdim", 1),
           ("square_lowdim_mh", 1), ("can_image", 1), ("square_image", 1), ("square_image_mh", 1),
           ("lift_lowdim_flow", 2), ("lift_lowdim_reflow", 2), ("lift_lowdim_reflow_250", 2), ("stack_lowdim_flow", 2),
           ("stack_lowdim_reflow", 2), ("lift_image_flow", 1), ("lift_image_reflow", 1), ("pusht_lowdim", 2)]


# the quick tier replays the first policy (4 s); the full tier every one
@pytest.mark.parametrize("name,n", [r if r[0] == "lift_lowdim" else pytest.param(*r, marks=pytest.mark.full)
                                    for r in REPLAYS])
def test_first_recorded_episodes_replay(name, n):
    """On the kind of CPU the records were made on (vendor and vector ISA, ``runtime.cpu_kind``), the
    first episodes replay step for step. On another (oneDNN picks other kernels, so the last bits of a
    float differ, and a closed loop amplifies them; seen on AMD EPYCs: a Stack image episode of 146
    steps took 170 on one, 108 on another, and a Can image episode of 174 took 158 on an AVX2 one)
    they end the same way and take a similar time: within half the recorded length."""
    rec = json.loads((CKPTS / f"{name}.json").read_text())
    res = evaluate_checkpoint(CKPTS / f"{name}.pt", episodes=n, progress=False)
    got = [{k: e[k] for k in ("seed", "success", "steps")} for e in res["per_episode"]]
    want = [{k: e[k] for k in ("seed", "success", "steps")} for e in rec["eval_per_episode"][:n]]
    if rec["eval_machine"].startswith(cpu_kind() + ","):
        assert got == want
    else:
        assert [(g["seed"], g["success"]) for g in got] == [(w["seed"], w["success"]) for w in want]
        assert all(abs(g["steps"] - w["steps"]) <= 0.5 * w["steps"] for g, w in zip(got, want)), (got, want)


def test_an_evaluation_names_the_precision_its_checkpoint_trained_in():
    """``train_precision``: what the training steps ran in, from the checkpoint's meta (``auto`` picks bf16
    where it measures faster, so a run's record must say which it got); None for a checkpoint older than that."""
    res = evaluate_checkpoint(CKPTS / "stack_lowdim_transformer.pt", episodes=1, max_steps=2, progress=False)
    assert res["train_precision"] == "fp32"
    assert evaluate_checkpoint(CKPTS / "lift_lowdim.pt", episodes=1, max_steps=2, progress=False)["train_precision"] is None


def test_every_record_names_the_kind_of_cpu_it_was_evaluated_on():
    """What the replay test compares: "<vendor> <ISA>, ..." as ``evaluate_checkpoint`` writes it."""
    import re

    pattern = re.compile(r"(Intel|AMD|other) [A-Z0-9_]+, ")
    assert pattern.match(cpu_kind() + ", ")
    for name in NAMES:
        assert pattern.match(json.loads((CKPTS / f"{name}.json").read_text())["eval_machine"]), name


def test_the_5_demo_policy_is_the_data_studys_5_demo_cell():
    """The data study's 5-demo cell, which notebook 03 sets beside the report's 6 keyboard demos: trained on
    the first 5 demos only, and it fails often."""
    rec = json.loads((CKPTS / "lift_lowdim_5demos.json").read_text())
    cfg = torch.load(CKPTS / "lift_lowdim_5demos.pt", weights_only=True)["config"]
    assert (cfg["data"]["max_episodes"], cfg["data"]["val_ratio"]) == (5, 0.0)
    study = json.loads((CKPTS.parent / "studies" / "lift_data_lowdim.json").read_text())
    cell = [c for c in study["cells"] if (c["n_demos"], c["action_noise"]) == (5, 0.2)][0]
    assert rec["study_cell_eval"]["successes"] == cell["successes"]
    assert rec["eval"]["success_rate"] < 0.8   # what notebook 03 shows: the report's budget is not enough
    # ... and what it says of the study's cell: "lifts the cube in 30 of the 50 evaluation episodes (60%, 46–72%)"
    lo, hi = cell["ci95"]
    assert (cell["successes"], cell["episodes"], round(lo * 100), round(hi * 100)) == (30, 50, 46, 72)
    nb = json.loads((CKPTS.parents[1] / "notebooks" / "03_train_lift.ipynb").read_text())
    text = " ".join(" ".join("".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "markdown").split())
    assert "lifts the cube in 30 of the 50 evaluation episodes (60%, 46–72%" in text and "watch it fail" not in text
    assert rec["data"]["overrides"][-1] == "train.batch_size=256"   # five noisy demos hold 265 windows, a batch of 256


def test_the_square_records_back_what_notebook_07_says_of_mixed_quality_demos():
    """Notebook 07, section 5, and the README: the ph-like against the mh-like Square policy, each its
    30,000-step run's snapshot where the curve levels off."""
    from collections import Counter

    from claims import apart, says
    from dp_lab.studies.curves import read_curve

    ph, mh = (json.loads((CKPTS / f"{n}.json").read_text()) for n in ("square_lowdim", "square_lowdim_mh"))
    assert ph["eval"]["seed_start"] == mh["eval"]["seed_start"]   # the same 50 episodes
    assert (ph["eval"]["successes"], mh["eval"]["successes"]) == (47, 46)
    assert not apart(ph["eval"], mh["eval"])                       # "within noise"
    assert mh["eval"]["failure_phases"] == {"grasp": 0, "transport": 1, "place": 0, "release": 3}
    assert ph["eval"]["failure_phases"] == {"grasp": 1, "transport": 1, "place": 0, "release": 1}
    assert all(e["steps"] == 400 for e in mh["eval_per_episode"] if not e["success"])
    assert (round(mh["eval"]["mean_steps_success"]), round(ph["eval"]["mean_steps_success"])) == (262, 187)
    import statistics
    def mean_ci(rec):   # "slower, like its teachers": the steps of the successes, a normal 95% interval of their mean
        x = [e["steps"] for e in rec["eval_per_episode"] if e["success"]]
        half = 1.96 * statistics.stdev(x) / len(x) ** 0.5
        return statistics.mean(x) - half, statistics.mean(x) + half
    assert mean_ci(ph)[1] < mean_ci(mh)[0]                        # apart (about 178-196 against 247-276)
    pairs = Counter((a["success"], b["success"]) for a, b in zip(ph["eval_per_episode"], mh["eval_per_episode"]))
    assert pairs == {(True, True): 43, (True, False): 4, (False, True): 3}
    assert (ph["train"]["steps"], mh["train"]["steps"]) == (20000, 25000)   # each run's plateau
    assert (round(ph["train"]["final_metrics"]["epoch"]), round(mh["train"]["final_metrics"]["epoch"])) == (136, 87)
    for rec, run in ((ph, "ph_seed0"), (mh, "mh_seed0")):                     # picked off the 30,000-step curves
        curve = read_curve(ROOT / rec["curve"]["json"])
        assert rec["curve"]["json"] == f"data/studies/square_hour/{run}.json" and rec["curve"]["last_step"] == 30000
        assert curve["status"] == "plateaued" and curve["plateau"]["step"] == rec["train"]["steps"]
    pts = {r: {p["step"]: p for p in read_curve(ROOT / f"data/studies/square_hour/{r}_seed0.json")["points"]} for r in ("ph", "mh")}
    assert apart(pts["mh"][10000], pts["ph"][10000])                          # "apart at 10,000"
    assert all(pts["mh"][k]["successes"] < pts["ph"][k]["successes"] and not apart(pts["mh"][k], pts["ph"][k])
               for k in (15000, 20000, 30000))                                  # "below ... within noise after"
    assert pts["mh"][25000]["successes"] == pts["ph"][25000]["successes"]
    assert pts["mh"][20000]["successes"] == pts["ph"][10000]["successes"] == 16   # "level by the epoch"
    epochs = lambda rec, step: round(rec["train"]["final_metrics"]["epoch"] * step / rec["train"]["steps"])
    assert (epochs(mh, 20000), epochs(ph, 10000)) == (70, 68)
    assert round(pts["mh"][25000]["train_seconds"] / 60, 1) == 70.7 and round(pts["mh"][20000]["train_seconds"] / 60, 1) == 59.4
    within = json.loads((ROOT / "data/studies/square_hour/mh_seed0_step20000_eval.json").read_text())
    assert within["checkpoint"].endswith("mh_seed0_30k/snapshots/step_00020000.pt") and within["seed_start"] == 1_000_000
    assert within["successes"] == 41 and within["success_rate"] >= 0.75                # met "on its point estimate"
    assert round(within["ci95"][0] * 100) == 69 < 75                                  # "the interval reaches down to 69%"
    late = json.loads((ROOT / "data/studies/square_hour/mh_shipped_600steps_study_eval.json").read_text())   # exercise 07.4
    assert (late["checkpoint"], late["seed_start"], late["episodes"], late["max_steps"]) == (
        "data/checkpoints/square_lowdim_mh.pt", 2_000_000, 20, 600)
    over = [(e["seed"], e["steps"]) for e in late["per_episode"] if e["success"] and e["steps"] > 400]
    assert (late["successes"], over) == (19, [(2_000_015, 423)])
    from dp_lab.course.exercises import EXERCISES
    ex = EXERCISES["07.4"]
    assert ex.lo <= len(over) <= ex.hi and all(not ex.lo <= w <= ex.hi for w in ex.wrong)
    stretch = lambda r: [round((b["train_seconds"] - a["train_seconds"]) / 60, 1)
                         for a, b in zip([{"train_seconds": 0}] + list(pts[r].values()), pts[r].values())]
    assert stretch("mh") == [15.3, 21.7, 10.8, 11.5, 11.3, 11.1] and stretch("ph") == [11.6, 12.3, 12.3, 12.9, 11.5, 12.9]
    says(ROOT / "docs" / "results.md", ("its first 5,000 steps 15.3 against 11.6", "its last four 5,000-step stretches "
         "10.8-11.5 minutes against 11.5-12.9", "took 21.7 minutes against the ph run's 12.3", "ours are 93 better, 98 okay and "
         "109 worse (31/33/36%)", "normal 95% intervals of the mean 247-276 against 178-196, apart",
         "**46/50 = 92% (81-97%)**, 1 failure in transport", "it solves 19, one of them (seed 2,000,015) in 423 steps"))
    says(ROOT / "README.md", (f"{mh['eval']['successes']}/50 from mixed-quality demos",))
    first = json.loads((ROOT / "data/studies/square_demos/mh_18k_record.json").read_text())
    assert (first["train"]["steps"], first["eval"]["successes"], round(first["train"]["final_metrics"]["epoch"])) == (18000, 24, 63)
    ops = mh["data"]["operators"]
    assert sorted(ops) == ["better", "okay", "worse"] and [ops[o]["demos"] for o in ("better", "okay", "worse")] == [93, 98, 109]
    assert sum(v["demos"] for v in ops.values()) == mh["data"]["demos"] == 300
    assert ops["better"]["mean_steps"] < ops["okay"]["mean_steps"] < ops["worse"]["mean_steps"]
    says(ROOT / "notebooks" / "07_benchmark.ipynb", (
        "46/50 = 92% (81-97%) from mh-like demos against 47/50 = 94% (84-98%) from ph-like ones**, within noise",
        "25,000 steps on 300 demos against 20,000 on 200 (87 and 136 epochs)", "(apart at 10,000, 7/20 against 16/20 of the study episodes; within noise after)",
        "(16/20 each, at 70 and 68 epochs)", "a success takes 262 steps on average against 187, apart",
        "43 are solved by both, 4 only by the ph policy, 3 only by the mh one", "step 20,000 (59.4 minutes), solves 41/50 = 82% (69-90%)",
        "93 better, 98 okay and 109 worse"))


def test_the_image_records_back_what_notebook_07_says_of_the_cameras():
    """Notebook 07, section 2, and the README: Can from the cameras given the hour holds its ground against
    the state policy; Square from the cameras, given the hour too but on far fewer samples than its state policy, does not."""
    from claims import apart, says

    can, sq, can_low, sq_low = (json.loads((CKPTS / f"{n}.json").read_text())
                                for n in ("can_image", "square_image", "can_lowdim", "square_lowdim"))
    for image, low in ((can, can_low), (sq, sq_low)):
        assert image["eval"]["seed_start"] == low["eval"]["seed_start"]       # the same 50 episodes
        assert image["train"]["wall_seconds"] <= 60 * 60                      # "at most an hour of training"
        assert image["data"]["demos"] == low["data"]["demos"] == 200           # the same demos
    assert not apart(can["eval"], can_low["eval"]) and apart(sq["eval"], sq_low["eval"])   # "holds its ground", "does not"
    assert can["eval"]["success_rate"] >= 0.90 > can["eval"]["ci95"][0]       # "over its 0.90 target on the point estimate"
    assert sq["eval"]["success_rate"] < 0.60                                   # Square image, below issue 30's target
    assert (round(can["train"]["wall_seconds"] / 60), round(sq["train"]["wall_seconds"] / 60)) == (59, 60)
    cfg = torch.load(CKPTS / "can_image.pt", weights_only=True)["config"]
    low_cfg = torch.load(CKPTS / "can_lowdim.pt", weights_only=True)["config"]
    assert (cfg["train"]["batch_size"], low_cfg["train"]["batch_size"]) == (64, 256)
    assert (can["train"]["steps"], can_low["train"]["steps"]) == (11000, 9000)   # "11,000 steps of 64 ... 9,000 of 256"
    assert can["eval"]["failure_phases"] == {"grasp": 1, "transport": 1, "place": 0, "release": 0}
    says(ROOT / "notebooks" / "07_benchmark.ipynb", ["Can 96% (87-99%) against the state policy's 98% (90-100%), within noise",
                                                     "Can 1 grasp, 1 transport; Square 15 grasp, 11 transport, 2 place, 8 release",
                                                     "Square 28% (17-42%) against 94% (84-98%)"])
    assert sq["eval"]["failure_phases"] == {"grasp": 15, "transport": 11, "place": 2, "release": 8}


def _hour_pick(name: str, first_record: str, successes: list, picked: int):
    """An image policy given the hour: its record, the first policy's kept record, its curve's points, the
    episode pairs (first, new) and their two-sided sign-test p; checks the curve's successes, its settings and
    that the shipped step is the rule's (the best snapshot inside 60 logged minutes, ties to the later)."""
    import math
    from collections import Counter

    from dp_lab.studies.curves import read_curve

    rec = json.loads((CKPTS / f"{name}.json").read_text())
    first = json.loads((ROOT / first_record).read_text())
    curve = read_curve(ROOT / rec["curve"]["json"])
    pts = curve["points"]
    assert [p["successes"] for p in pts] == successes and all(p["episodes"] == 20 for p in pts)
    assert curve["settings"]["seed"] == 2_000_000 and curve["settings"]["n_action_steps"] == 4
    inside = [p for p in pts if p["train_seconds"] <= 3600]
    assert max(inside, key=lambda p: (p["successes"], p["step"]))["step"] == rec["train"]["steps"] == picked
    assert first["eval"]["seed_start"] == rec["eval"]["seed_start"]
    was = {e["seed"]: e["success"] for e in first["eval_per_episode"]}
    pairs = Counter((was[e["seed"]], e["success"]) for e in rec["eval_per_episode"])
    n, k = pairs[(False, True)] + pairs[(True, False)], min(pairs[(False, True)], pairs[(True, False)])
    return rec, first, curve, pairs, 2 * sum(math.comb(n, i) for i in range(k + 1)) / 2 ** n


def test_can_from_the_cameras_is_picked_off_its_hour_curve_and_beats_its_first_policy_episode_by_episode():
    """Notebook 07's Can image curve and results page: planned for 11,000 steps inside the hour, level from
    8,000 (plateaued, not starved); the pick is the rule's (the best snapshot inside 60 minutes, ties to the
    later); against the first image policy (5,000 steps, kept record) the intervals just overlap, the pairs differ."""
    from claims import apart, says

    rec, first, curve, pairs, sign_p = _hour_pick("can_image", "data/studies/can_hour/can_image_5k_record.json",
                                                  [5, 13, 17, 20, 20, 20], 11000)
    assert rec["curve"] == {"json": "data/studies/can_hour/image_seed0.json", "picked_step": 11000,
                            "status": "plateaued", "last_step": 11000}
    pts = curve["points"]
    assert curve["plateau"]["step"] == 8000 and round(curve["plateau"]["train_seconds"] / 60) == 43
    assert round(rec["train"]["final_metrics"]["epoch"]) == 20 and round(first["train"]["final_metrics"]["epoch"]) == 9
    assert (first["train"]["steps"], first["eval"]["successes"], rec["eval"]["successes"]) == (5000, 39, 48)
    assert first["eval"]["ci95"][1] > rec["eval"]["ci95"][0] and not apart(first["eval"], rec["eval"])   # "just overlap"
    assert round(first["eval"]["ci95"][1] * 100) == round(rec["eval"]["ci95"][0] * 100) == 87
    assert (pairs[(False, True)], pairs[(True, False)]) == (10, 1) and round(sign_p, 3) == 0.012
    says(ROOT / "notebooks" / "07_benchmark.ipynb", [
        "rises from 5/20 at 2,000 steps to 20/20 at 8,000 (43 minutes)",
        "the new policy solves 10 that it did not and fails 1 that it solved",
        "only just overlap (87-99% against 65-87%), while the pairs favour the new one 10 to 1", "stopped after 5,000 steps (26 minutes, 9 epochs), had solved 78% (65-87%)"])
    minutes = " | ".join(f"{p['train_seconds'] / 60:.1f}" for p in pts)
    grasp = " | ".join(str(p["failure_phases"]["grasp"]) for p in pts)
    ev = rec["eval"]
    says(ROOT / "docs" / "results.md", ["**48/50 = 96% (87–99%)**", "p = 0.012", "| solved of 20 study episodes | 5 | 13 | 17 | 20 | 20 | 20 |",
                                        f"| minutes of training | {minutes} |", f"| failures at the grasp | {grasp} |",
                                        f"{round(ev['mean_steps_success'])} steps a success", f"{ev['episodes_per_minute']:.1f} episodes a minute",
                                        f"just overlap ({rec['eval']['ci95'][0]:.1%} against {first['eval']['ci95'][1]:.1%})"])
    says(ROOT / "README.md", [f"Can from cameras: {ev['successes']}/50 ({ev['ci95'][0]:.0%}–{ev['ci95'][1]:.0%}), "
                              f"{rec['train']['wall_seconds'] / 60:.0f} minutes".replace("%–", "–")])


def test_square_from_the_cameras_is_picked_off_its_hour_curve_and_is_within_noise_of_its_first_policy():
    """Notebook 07's Square image curve and the results page: planned for 11,000 steps, the pick the rule's
    (the best snapshot inside 60 logged minutes, ties to the later: step 10,000, as step 11,000 passed the hour);
    against the first image policy (7,000 steps, kept record) within noise, and the pairs do not decide it."""
    from claims import apart, says

    rec, first, curve, pairs, sign_p = _hour_pick("square_image", "data/studies/square_hour/square_image_7k_record.json",
                                                  [0, 1, 2, 5, 5, 5], 10000)
    assert rec["curve"] == {"json": "data/studies/square_hour/image_seed0.json", "picked_step": 10000,
                            "status": "plateaued", "last_step": 11000}
    pts = curve["points"]
    inside = [p for p in pts if p["train_seconds"] <= 3600]
    assert pts[-1]["train_seconds"] > 3600 and inside[-1]["step"] == 10000                     # "11,000 passed the hour"
    assert curve["plateau"]["step"] == 6000
    assert round(rec["train"]["final_metrics"]["epoch"]) == 17 and round(first["train"]["final_metrics"]["epoch"]) == 12
    assert (first["train"]["steps"], first["eval"]["successes"], rec["eval"]["successes"]) == (7000, 8, 14)
    assert not apart(first["eval"], rec["eval"]) and rec["eval"]["success_rate"] < 0.60          # "within noise"; target missed
    assert (pairs[(False, True)], pairs[(True, False)]) == (9, 3) and round(sign_p, 2) == 0.15
    says(ROOT / "notebooks" / "07_benchmark.ipynb", [
        "holds at 5/20 from 8,000 (50 minutes)", "solves 28% (17-42%) of the evaluation episodes",
        "against 16% (8-29%) for the first Square image policy (7,000 steps, 28 minutes, 12 epochs): within noise",
        "9 episodes only the new one solves against 3 only the old", "(sign test p = 0.15)"])
    minutes = " | ".join(f"{p['train_seconds'] / 60:.1f}" for p in pts)
    grasp = " | ".join(str(p["failure_phases"]["grasp"]) for p in pts)
    ev = rec["eval"]
    says(ROOT / "docs" / "results.md", ["**14/50 = 28% (17–42%)**", "(sign test p = 0.15)",
                                        "| solved of 20 study episodes | 0 | 1 | 2 | 5 | 5 | 5 |",
                                        f"| minutes of training | {minutes} |", f"| failures at the grasp | {grasp} |",
                                        f"{round(ev['mean_steps_success'])} steps a success", f"{ev['episodes_per_minute']:.1f} episodes a minute",
                                        "| 10,000 steps, 59.7 min (the best snapshot of its curve inside the hour; 7,000 steps of a shorter plan gave 8/50) | 14/50 = 28% (17–42%) at T_a = 4 |"])


def test_the_mh_image_record_backs_what_notebook_07_says_of_mixed_quality_demos_from_the_cameras():
    """Notebook 07, section 5: the Square image policies from ph-like (the first one, 7,000 steps, its record
    kept) and from mh-like demos, one recipe and one step count, so only the demos differ; both far below the
    states' policies."""
    from collections import Counter

    ph = json.loads((ROOT / "data/studies/square_hour/square_image_7k_record.json").read_text())
    mh, mh_low = (json.loads((CKPTS / f"{n}.json").read_text()) for n in ("square_image_mh", "square_lowdim_mh"))
    recipe = lambda cmd: cmd.split("--config ")[1].split()[0]                      # "the same recipe": the preset,
    assert recipe(ph["train_command"]) == recipe(mh["train_command"]) == "square_image"   # with precision and RAM only
    assert [s for s in mh["train_command"].split("--set ")[1].split(" --out")[0].split()] == [
        "train.precision=bf16", "data.image_cache_mib=4096"]
    assert ph["train_command"].split("--set ")[1].split(" --out")[0] == "train.precision=bf16"
    assert ph["train"]["steps"] == mh["train"]["steps"] == 7000                  # "the same 7,000 steps"
    assert mh["train"]["wall_seconds"] <= 60 * 60                               # inside Square's budget
    assert mh["data"] == {**mh_low["data"], "commands": mh["data"]["commands"]}  # the mh-like demos of section 5
    assert ph["eval"]["seed_start"] == mh["eval"]["seed_start"]                 # the same 50 episodes
    assert (ph["eval"]["successes"], mh["eval"]["successes"]) == (8, 9)
    assert ph["eval"]["ci95"][0] < mh["eval"]["ci95"][0] < ph["eval"]["ci95"][1]  # "the intervals overlap"
    assert mh["eval"]["ci95"][1] < mh_low["eval"]["ci95"][0]                    # below the states' mh policy
    assert (mh["eval"]["failure_phases"]["grasp"], ph["eval"]["failure_phases"]["grasp"]) == (22, 19)
    assert mh["eval"]["failure_phases"]["transport"] == ph["eval"]["failure_phases"]["transport"] == 13
    epochs = [round(r["train"]["final_metrics"]["epoch"]) for r in (mh, ph)]
    assert epochs == [6, 12]                                                     # "6 epochs of the mh data and 12 of the ph"
    assert (round(mh["eval"]["mean_steps_success"]), round(ph["eval"]["mean_steps_success"])) == (281, 246)
    pairs = Counter((a["success"], b["success"]) for a, b in zip(ph["eval_per_episode"], mh["eval_per_episode"]))
    assert pairs == {(True, True): 3, (True, False): 5, (False, True): 6, (False, False): 36}


def test_notebook_07_calls_its_t_a_choice_within_noise():
    """Notebook 07's take-away: 14/20 against 11/20 (and 11 against 7) on 20 study episodes overlap."""
    from dp_lab.sim.evaluate import wilson_interval

    pct = lambda k: "{:.0%}–{:.0%}".format(*wilson_interval(k, 20)).replace("%–", "–")
    assert wilson_interval(11, 20)[1] >= wilson_interval(14, 20)[0] and wilson_interval(7, 20)[1] >= wilson_interval(11, 20)[0]
    nb = json.loads((CKPTS.parents[1] / "notebooks" / "07_benchmark.ipynb").read_text())
    text = " ".join(" ".join("".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "markdown").split())
    assert f"within noise both times (14/20 is {pct(14)}, 11/20 is {pct(11)})" in text
    for name in ("square_lowdim", "square_lowdim_mh"):
        rec = json.loads((CKPTS / f"{name}.json").read_text())
        assert rec["eval"]["n_action_steps"] == 4                                   # "run T_a = 4"


def test_notebook_07_labels_the_image_policies_under_trained_with_their_epochs():
    """Issue 29: the image policies' numbers come with their epochs wherever they appear; the ph/mh
    gap is called two recipes, with both step counts and epochs."""
    ep = {n: round(json.loads((CKPTS / f"{n}.json").read_text())["train"]["final_metrics"]["epoch"])
          for n in ("can_image", "square_image", "can_lowdim", "square_lowdim", "square_lowdim_mh")}
    steps = {n: json.loads((CKPTS / f"{n}.json").read_text())["train"]["steps"] for n in ("square_lowdim", "square_lowdim_mh")}
    nb = json.loads((CKPTS.parents[1] / "notebooks" / "07_benchmark.ipynb").read_text())
    text = " ".join(" ".join("".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "markdown").split())
    for said in (f"**under-trained**: {ep['square_image']} epochs of Square's demos, against the low-dim policy's "
                 f"{ep['square_lowdim']}", f"Can's image policy saw {ep['can_image']} epochs of its demos",
                 f"**under-trained** ({ep['square_image']} epochs, against {ep['square_lowdim']} for the state policy)",
                 f"after 59 minutes of training ({ep['can_image']} epochs;",
                 f"{steps['square_lowdim_mh']:,} steps on 300 demos against {steps['square_lowdim']:,} on 200 "
                 f"({ep['square_lowdim_mh']} and {ep['square_lowdim']} epochs)"):
        assert said in text, said
    assert "cost the course's Square policy 28 points" not in text




def test_the_first_mh_policy_s_kept_record_reads_as_the_results_page_says():
    """The 18,000-step mh policy (shipped until 2026-12-25, its record kept in data/studies/square_demos):
    against the shipped ph policy on the same 50 episodes, 24 against 47, apart; its grasp failures, 14 of
    50 against 1 of 50, apart over the episodes but not as shares of the failures (14 of 26, 1 of 3)."""
    from collections import Counter

    from claims import says
    from dp_lab.sim.evaluate import wilson_interval

    ph = json.loads((CKPTS / "square_lowdim.json").read_text())
    mh = json.loads((ROOT / "data" / "studies" / "square_demos" / "mh_18k_record.json").read_text())
    assert ph["eval"]["seed_start"] == mh["eval"]["seed_start"]
    assert (ph["eval"]["successes"], mh["eval"]["successes"]) == (47, 24)
    assert mh["eval"]["ci95"][1] < ph["eval"]["ci95"][0]                 # "the two intervals do not overlap"
    rec = {"square_lowdim": ph["eval"], "square_lowdim_mh": mh["eval"]}
    grasp = {n: r["failure_phases"]["grasp"] for n, r in rec.items()}
    fails = {n: r["episodes"] - r["successes"] for n, r in rec.items()}
    assert (grasp, fails) == ({"square_lowdim": 1, "square_lowdim_mh": 14}, {"square_lowdim": 3, "square_lowdim_mh": 26})
    assert wilson_interval(1, 50)[1] < wilson_interval(14, 50)[0]        # apart over the 50 episodes
    assert wilson_interval(1, 3)[1] >= wilson_interval(14, 26)[0]        # and not as shares of the failures
    assert all(e["steps"] == 400 for e in mh["eval_per_episode"] if not e["success"])
    pairs = Counter((a["success"], b["success"]) for a, b in zip(ph["eval_per_episode"], mh["eval_per_episode"]))
    assert pairs == {(True, True): 22, (True, False): 25, (False, True): 2, (False, False): 1}
    assert (mh["train"]["steps"], round(mh["train"]["final_metrics"]["epoch"])) == (18000, 63)
    says(ROOT / "docs" / "results.md", ("14 never held the nut (grasp)", "(against the shipped 20,000-step ph policy, 47: 22, 25 and 2)"))
    nb = json.loads((ROOT / "notebooks" / "07_benchmark.ipynb").read_text())
    text = " ".join(" ".join("".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "markdown").split())
    assert "The failures move to the grasp" not in text
