"""Notebook 07's controlled comparison of the Square demos, ph-like against mh-like at equal steps (issue 29):
the shipped curves and evaluations (data/studies/square_demos) read as the notebook and the results page say."""

import json
from pathlib import Path

from claims import apart, says
from dp_lab.sim.evaluate import wilson_interval
from dp_lab.studies.curves import read_curve

ROOT = Path(__file__).resolve().parents[1]
RUNS = ROOT / "data" / "studies" / "square_demos"


def test_ph_against_mh_at_equal_steps_reads_as_notebook_07_and_the_results_page_say():
    shipped = json.loads((ROOT / "data" / "checkpoints" / "square_lowdim.json").read_text())
    assert shipped["train"]["steps"] == 10000 and shipped["config"] == "square_lowdim"   # ph seed 0: the same recipe
    finals = {run: json.loads((RUNS / f"{run}_eval.json").read_text()) for run in ("ph_seed1", "mh_seed0", "mh_seed1")}
    for run, ev in finals.items():   # equal steps, the same episodes and T_a as the shipped policy
        assert ev["checkpoint"] == f"outputs/square_runs/{run}/snapshots/step_00010000.pt", ev["checkpoint"]
        assert (ev["config"], ev["episodes"], ev["n_action_steps"]) == ("square_lowdim", 50, 4)
        assert ev["seed_start"] == shipped["eval"]["seed_start"]
    finals["ph_seed0"] = shipped["eval"]
    got = {run: ev["successes"] for run, ev in finals.items()}
    assert got == {"ph_seed0": 38, "ph_seed1": 29, "mh_seed0": 4, "mh_seed1": 6}
    curves = {run: [p["successes"] for p in read_curve(RUNS / f"{run}.json")["points"]] for run in finals if run != "ph_seed0"}
    assert curves == {"ph_seed1": [0, 2, 6, 12], "mh_seed0": [0, 0, 3, 5], "mh_seed1": [1, 1, 3, 3]}
    pooled = {d: {"ci95": wilson_interval(got[f"{d}_seed0"] + got[f"{d}_seed1"], 100)} for d in ("ph", "mh")}
    assert apart(pooled["ph"], pooled["mh"])
    assert not apart({"ci95": wilson_interval(38, 50)}, {"ci95": wilson_interval(29, 50)})   # the ph seeds
    grasp = sum(finals[r]["failure_phases"]["grasp"] for r in ("mh_seed0", "mh_seed1"))
    failed = sum(ev["episodes"] - ev["successes"] for r, ev in finals.items() if r.startswith("mh"))
    assert (grasp, failed) == (71, 90)
    mh_record = json.loads((ROOT / "data" / "checkpoints" / "square_lowdim_mh.json").read_text())
    assert (mh_record["train"]["steps"], mh_record["eval"]["successes"]) == (18000, 24)
    assert (mh_record["data"]["steps"], shipped["data"]["steps"]) == (75760, 39407)
    assert round(shipped["train"]["final_metrics"]["epoch"] * 39407 / 75760) == 35              # the same steps on the mh data
    assert round(shipped["train"]["final_metrics"]["epoch"]) == 68 and round(mh_record["train"]["final_metrics"]["epoch"]) == 63
    pct = lambda k, n: "({:.0%}–{:.0%})".format(*wilson_interval(k, n)).replace("%–", "–")
    says(ROOT / "notebooks" / "07_benchmark.ipynb", (
        f"**10/100** {pct(10, 100)} over the two mh seeds (4/50 and 6/50) against **67/100** {pct(67, 100)} over the "
        "two ph seeds (38/50 shipped, 29/50 for seed 1), apart", "(71 of 90)", "35 epochs of it against 68 of the ph data",
        "reached 24/50", "(0, 2, 6 and 12 of 20)", "mixed-quality demos cost about 57 points", "(one seed each), 28",
        "the mh-like demos give 10/100 against 67/100, apart, but that is 35 epochs against 68"))
    says(ROOT / "docs" / "results.md", (
        "| ph, seed 1 | 68 | 0/20 | 2/20 | 6/20 | 12/20 | 18.8 | 29/50 = 58% (44-71%) |",
        "| mh, seed 0 | 35 | 0/20 | 0/20 | 3/20 | 5/20 | 18.8 | 4/50 = 8% (3-19%) |",
        "| mh, seed 1 | 35 | 1/20 | 1/20 | 3/20 | 3/20 | 17.5 | 6/50 = 12% (6-24%) |",
        "ph 67/100 (57-75%), mh 10/100 (6-17%), apart: 57 points", "71 of the mh runs' 90 failures"))
