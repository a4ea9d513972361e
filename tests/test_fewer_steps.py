"""What notebook 08 and the results page say of the shipped fewer-steps studies, held to their JSON.

Every number the notebook tells a learner about the toy (``data/studies/toy_steps.json``), the Lift
samplers (``data/studies/steps_lift.json``) and the learning curves (``data/studies/flow/``) is read
here from the file it came from and looked for in the notebook's text (whitespace normalised), so a
rerun of a study that changes a number fails until the text says what the file does.
"""

import json
from pathlib import Path

import pytest

from claims import apart, says, text_of

ROOT = Path(__file__).resolve().parents[1]
STUDIES = ROOT / "data" / "studies"
NB = ROOT / "notebooks" / "08_fewer_steps.ipynb"
RESULTS = ROOT / "docs" / "results.md"


def _pct(x: float) -> str:
    return f"{x:.0%}"


def _sides(r: dict) -> str:
    return f"{r['left'] * 100:.0f}/{r['right'] * 100:.0f}"


@pytest.fixture(scope="module")
def toy():
    study = json.loads((STUDIES / "toy_steps.json").read_text())
    assert study["fast"] is False and study["starts"] == 200 and study["demos"] == 400
    return {(r["model"], r["sampler"], r["steps"]): r for r in study["rows"]}


def test_the_toy_keeps_both_modes_with_enough_steps_and_only_the_student_at_one(toy):
    ddpm, ddim, ddim1 = toy["epsilon", "ddpm", 100], toy["epsilon", "ddim", 10], toy["epsilon", "ddim", 1]
    f10, f2, f1 = (toy["flow", "euler", n] for n in (10, 2, 1))
    r10, r2, r1 = (toy["reflow", "euler", n] for n in (10, 2, 1))
    for r in (ddpm, ddim, f10, r10):
        assert r["hit"] <= 0.01 and min(r["left"], r["right"]) >= 0.45   # "each with at most 1% ... through"
    assert f1["hit"] == 1.0 and ddim1["hit"] >= 0.95                    # flow's one step: the mean, every time
    assert min(r1["left"], r1["right"]) >= 0.35 and r1["hit"] < 0.2      # the student keeps both
    assert f2["hit"] > r2["hit"]
    says(NB, [f"DDPM-100 {_pct(ddpm['left'])} left and {_pct(ddpm['right'])} right",
               f"DDIM-10 {_sides(ddim)}", f"flow Euler-10 {_sides(f10)}", f"the reflow student's Euler-10 {_sides(r10)}",
               f"DDPM-100's path is {ddpm['straightness']:.1f} times its chord",
               f"DDIM-10's {ddim['straightness']:.2f}", f"Euler-10 {f10['straightness']:.2f}, the reflow student's "
               f"{r10['straightness']:.2f}",
               f"loses {_pct(f2['hit'])} of its paths into the obstacle ({_sides(f2)}/{f2['hit'] * 100:.0f}); the "
               f"student {_pct(r2['hit'])} ({_sides(r2)}/{r2['hit'] * 100:.0f})",
               f"with **{_pct(f1['hit'])}** of its paths",
               f"DDIM-1 returns its clipped noise ({round(ddim1['hit'] * 200)} of the 200 \"through\")",
               f"**{_pct(r1['left'])} left, {_pct(r1['right'])} right**, {_pct(r1['hit'])} through",
               f"{r1['ideal_path']:.2f} from the noise-free demo path on their side", f"DDIM-10's {ddim['ideal_path']:.2f}, flow's "
               f"Euler-1 {f1['ideal_path']:.2f}"])
    one_model = {m: toy[m, s, n]["train_seconds"] for (m, s, n) in toy}   # each model trained once
    minutes = (sum(one_model.values()) + sum(r["sample_seconds"] for r in toy.values())) / 60
    says(NB, [f"{minutes:.1f} minutes on a 2-core AMD EPYC"])


def _steps(name: str) -> dict:
    """A shipped `study steps` run's rows by (kind, sampler, steps, spacing), once its episodes are checked."""
    study = json.loads((STUDIES / name).read_text())
    assert study["episodes"] == 50 and study["seed"] == 1_000_000   # the evaluation episodes
    return {(r["kind"], r["sampler"], r["num_inference_steps"], r["timestep_spacing"]): r for r in study["rows"]}


@pytest.fixture(scope="module")
def lift():
    return _steps("steps_lift.json")


def _ci(r: dict) -> str:
    return f"({r['ci95'][0]:.0%}–{r['ci95'][1]:.0%})".replace("%–", "–")


def test_the_lift_study_meets_the_issues_targets_and_the_notebook_says_so(lift):
    teacher = lift["epsilon", "ddim", 10, "leading"]
    student = lift["reflow student", "euler", 1, None]
    flow = {n: lift["flow", "euler", n, None] for n in (1, 2, 4, 10)}
    overlap = lambda a, b: not apart(a, b)
    assert student["success_rate"] >= 0.9 and overlap(student, teacher)                # the issue's targets
    assert teacher["latency_ms"] / student["latency_ms"] >= 5
    assert all(overlap(flow[n], teacher) for n in (1, 2, 4))
    ten_or_more = [r for k, r in lift.items() if k[2] >= 10]
    assert len(ten_or_more) == 4 and all(r["successes"] == 50 for r in ten_or_more)   # "50/50 ... with ten or more"
    lead, trail = lift["epsilon", "ddim", 1, "leading"], lift["epsilon", "ddim", 1, "trailing"]
    says(NB, [f"**{teacher['successes']}/50** evaluation episodes {_ci(teacher)} with ten or more steps",
               f"{lead['successes']}/50 with the reference's spacing",
               f"{trail['successes']}/50 {_ci(trail)} with `trailing` spacing",
               f"**Flow, one Euler step**: **{flow[1]['successes']}/50** {_ci(flow[1])}, and {flow[2]['successes']}/50 at two "
               f"steps, {flow[4]['successes']}/50 {_ci(flow[4])} at four",
               f"**{student['successes']}/50** {_ci(student)}, within noise of its teacher's DDIM-10 ({teacher['successes']}/50)",
               f"at **{student['latency_ms']:.1f} ms** a chunk against the teacher's {teacher['latency_ms']:.1f}: "
               f"{teacher['latency_ms'] / student['latency_ms']:.1f} times less",
               f"It plays {student['episodes_per_minute']:.0f} evaluation episodes a minute, where the teacher plays "
               f"{teacher['episodes_per_minute']:.0f} with DDIM-10 and {lift['epsilon', 'ddpm', 100, 'leading']['episodes_per_minute']:.0f} "
               "with DDPM-100"])
    by_calls = {}
    for r in lift.values():
        by_calls.setdefault(r["network_calls"], []).append(r["latency_ms"])
    span = lambda c, f=lambda v: f"{v:.1f}": (f(min(by_calls[c])), f(max(by_calls[c])))
    assert span(1) == ("5.4", "6.2") and span(2, lambda v: f"{v:.0f}") == ("11", "12")
    assert span(4, lambda v: f"{v:.0f}") == ("23", "23") and span(10, lambda v: f"{v:.0f}") == ("53", "57")
    says(NB, ["5.4–6.2 ms for every one-step row, 11–12 for two, 23 for four, 53–57 for ten"])
    ddpm = lift["epsilon", "ddpm", 100, "leading"]
    says(NB, [f"(DDIM-10): {teacher['latency_ms']:.0f} ms for the low-dim Lift policy",
               f"DDPM's 100 steps {ddpm['latency_ms']:.0f} ms"])


@pytest.fixture(scope="module")
def stack():
    return _steps("steps_stack.json")


def test_the_stack_study_meets_the_issues_targets_and_the_notebook_says_so(stack):
    teacher, ddpm = stack["epsilon", "ddim", 10, "leading"], stack["epsilon", "ddpm", 100, "leading"]
    student = stack["reflow student", "euler", 1, None]
    flow = {n: stack["flow", "euler", n, None] for n in (1, 2, 4, 10)}
    ddim1, trailing = stack["epsilon", "ddim", 1, "leading"], stack["epsilon", "ddim", 1, "trailing"]
    assert student["success_rate"] >= 0.9 and not apart(student, teacher)               # the issue's targets
    ratio = teacher["latency_ms"] / student["latency_ms"]
    assert ratio >= 5
    assert all(not apart(flow[n], teacher) for n in (1, 2, 4)) and not apart(ddpm, teacher)
    assert apart(ddim1, teacher) and apart(trailing, teacher)
    pace = student["episodes_per_minute"] / teacher["episodes_per_minute"]
    rec = json.loads((ROOT / "data" / "checkpoints" / "stack_lowdim_reflow.json").read_text())
    assert rec["eval"]["successes"] == student["successes"]      # the record is the study's own evaluation
    assert rec["eval"]["failure_phases"] == {"grasp": 3, "transport": 1, "place": 0, "release": 0}
    assert teacher["successes"] == 50                            # so the student's failures are its own
    says(NB, [f"The teacher's DDIM-10 stacks **{teacher['successes']}/50** {_ci(teacher)}, its DDPM-100 "
               f"{ddpm['successes']}/50 {_ci(ddpm)}: within noise",
               f"**DDIM-1**: {ddim1['successes']}/50 with the reference's spacing; {trailing['successes']}/50 {_ci(trailing)}",
               f"**{flow[1]['successes']}/50** {_ci(flow[1])}; {flow[2]['successes']}/50 at two steps and "
               f"{flow[4]['successes']}/50 {_ci(flow[4])} at four",
               f"**{student['successes']}/50** {_ci(student)}, within noise of its teacher's {teacher['successes']}/50",
               f"**{student['latency_ms']:.1f} ms** a chunk against {teacher['latency_ms']:.1f}: {ratio:.1f} times less",
               f"plays {student['episodes_per_minute']:.0f} evaluation episodes a minute against its teacher's "
               f"{teacher['episodes_per_minute']:.0f} with DDIM-10: a {ratio:.1f}-fold saving per chunk is {pace:.1f}-fold",
               f"one Euler step lifts 50/50 and stacks {flow[1]['successes']}/50",
               f"(50/50 and {student['successes']}/50), at 10.4 and {ratio:.1f} times less per chunk"])


def test_the_stack_curves_read_as_notebook_08_says():
    flow = [_curve(f"Stack_unet_delta_flow_seed{s}") for s in (0, 1)]
    eps = [_curve(f"Stack_unet_delta_seed{s}") for s in (0, 1)]
    student = _curve("stack_lowdim_reflow_curve")
    n = lambda cs, s: [c[s]["successes"] for c in cs]
    assert n(flow, 500) == [16, 19] and n(eps, 500) == [0, 2] and n(flow, 1000) == [19, 20] and n(eps, 1000) == [13, 8]
    assert n(flow, 250) == [5, 9] and n(eps, 250) == [0, 0]
    assert [student[s]["successes"] for s in (125, 250, 500, 1000, 2000)] == [0, 10, 18, 19, 20]
    ev = [json.loads((STUDIES / "flow" / f"Stack_unet_delta_flow_seed{s}_eval.json").read_text())["successes"]
          for s in (0, 1)]
    ev_eps = [json.loads((STUDIES / "curves" / f"Stack_unet_delta_seed{s}_eval.json").read_text())["successes"]
              for s in (0, 1)]
    assert ev == [48, 49] and ev_eps == [49, 49]
    data = json.loads((ROOT / "data" / "stack_lowdim" / "record.json").read_text())
    assert data["episodes"] == 200 and f"{data['steps'] / data['episodes']:.0f}" == "112"
    from dp_lab.sim.tasks import get_task
    assert get_task("Stack").max_steps == 400
    says(NB, ["its 200 demos average 112 actions, of a 400-action episode",
               "At 500 steps the two flow seeds stack 16 and 19 of the 20 study episodes, the epsilon seeds 0 and 2",
               "At 1,000 steps flow's 19 and 20 against epsilon's 13 and 8",
               "they stack 48 and 49 (flow) against 49 and 49 (epsilon) of the 50 evaluation episodes",
               f"stacks 0, 10, 18, 19 and 20 of the 20 study episodes at 125, 250, 500, 1,000 and 2,000 steps "
               f"({student[2000]['train_seconds'] / 60:.1f} minutes of training",
               "at 500 steps 16 and 19 against 0 and 2 on Stack"])


def test_the_lift_image_study_reads_as_notebook_08_says():
    t = _steps("steps_lift_image.json")
    assert {r["checkpoint"] for r in t.values()} == {f"data/checkpoints/lift_image{s}.pt" for s in ("", "_flow", "_reflow")}
    te, dd = t["epsilon", "ddim", 10, "leading"], t["epsilon", "ddpm", 100, "leading"]
    d1, tr = t["epsilon", "ddim", 1, "leading"], t["epsilon", "ddim", 1, "trailing"]
    fl = {n: t["flow", "euler", n, None] for n in (1, 2, 4, 10)}
    st = {n: t["reflow student", "euler", n, None] for n in (1, 2, 4, 10)}
    step = (fl[10]["latency_ms"] - fl[1]["latency_ms"]) / 9           # ms = encoder + steps x network, on the flow rows
    flow_pts, st_pts = (list(_curve(n).values()) for n in ("lift_image_flow_curve", "lift_image_reflow_curve"))
    said = lambda ps: "/".join(str(p["successes"]) for p in ps)
    at = ", ".join(f"{p['step']:,}" for p in st_pts)
    rec = json.loads((ROOT / "data" / "checkpoints" / "lift_image_reflow.json").read_text())
    assert rec["eval"]["successes"] == st[1]["successes"] and rec["eval"]["n_action_steps"] == 4
    says(NB, [f"The teacher's DDIM-10 lifts **{te['successes']}/50** {_ci(te)}, its DDPM-100 {dd['successes']}/50 {_ci(dd)}",
               f"With one step DDIM lifts {d1['successes']}/50 with the reference's spacing and {tr['successes']}/50 {_ci(tr)}",
               f"Flow lifts **{fl[1]['successes']}/50** {_ci(fl[1])} with one Euler step, and {fl[2]['successes']}, "
               f"{fl[4]['successes']} and {fl[10]['successes']} of 50 with two, four and ten",
               f"student lifts **{st[1]['successes']}/50** {_ci(st[1])} with one step ({st[2]['successes']}, "
               f"{st[4]['successes']} and {st[10]['successes']} with two, four and ten), at **{st[1]['latency_ms']:.1f} ms** "
               f"a chunk against the teacher's {te['latency_ms']:.1f} with DDIM-10: {te['latency_ms'] / st[1]['latency_ms']:.1f} "
               "times less, in the same run",
               f"costs about {fl[1]['latency_ms'] - step:.0f} ms a chunk and each denoising step {step:.1f} ms",
               f"the flow cell lifts {said(flow_pts)} at 125/250/500/1,000/2,000 steps; the student, with one Euler step, "
               f"{said(st_pts)} at {at} steps "
               f"({st_pts[-1]['train_seconds'] / 60:.1f} minutes of training"])
    assert not apart(fl[1], te) and not apart(st[1], te) and not apart(st[1], fl[1])   # "within noise of both"
    says(RESULTS, [f"({te['latency_ms'] / st[1]['latency_ms']:.1f}x for the student, in the same run)",
                    f"about {fl[1]['latency_ms'] - step:.1f} ms of every chunk and each denoising step {step:.1f} ms",
                    f"A one-step chunk costs {fl[1]['latency_ms']:.1f}-{st[1]['latency_ms']:.1f} ms against the teacher's "
                    f"{te['latency_ms']:.1f}"])


def _curve(name: str) -> dict:
    from dp_lab.studies.curves import read_curve

    folder = "flow" if "_flow" in name or "reflow" in name else "curves"
    return {p["step"]: p for p in read_curve(STUDIES / folder / f"{name}.json")["points"]}


def test_the_curves_read_as_notebook_08_and_the_results_page_say():
    from dp_lab.training.optim import make_lr_schedule
    import torch

    eps = [_curve(f"Lift_unet_delta_seed{s}") for s in (0, 1)]
    flow = [_curve(f"Lift_unet_delta_flow_seed{s}") for s in (0, 1)]
    for step in (250, 500):
        assert all(apart(f[step], e[step]) for f in flow for e in eps), step
    assert not any(apart(f[s], e[s]) for f in flow for e in eps for s in (1000, 2000))
    n = lambda cs, s: [c[s]["successes"] for c in cs]
    assert n(flow, 250) == [18, 16] and n(eps, 250) == [0, 0] and n(flow, 500) == [20, 19] and n(eps, 500) == [11, 6]
    assert n(flow, 1000) == [20, 20] and n(eps, 1000) == [20, 18]
    for name in ("Lift_unet_delta_seed0", "Lift_unet_delta_seed1"):
        assert json.loads((STUDIES / "curves" / f"{name}_eval.json").read_text())["successes"] == 50
    for name in ("Lift_unet_delta_flow_seed0", "Lift_unet_delta_flow_seed1"):
        assert json.loads((STUDIES / "flow" / f"{name}_eval.json").read_text())["successes"] == 50

    def lr(planned: int, step: int) -> float:   # the share of the peak learning rate at a step, as trained
        opt = torch.optim.SGD([torch.zeros(1, requires_grad=True)], lr=1.0)
        sched = make_lr_schedule(opt, 100, planned)
        for _ in range(step):
            opt.step()
            sched.step()
        return opt.param_groups[0]["lr"]
    assert (f"{lr(2000, 500):.2f}", f"{lr(4000, 500):.2f}") == ("0.89", "0.97")
    says(NB, ["two flow seeds lift the cube in 18 and 16 of the 20 study episodes, the two epsilon seeds in none",
               "At 500 steps 20 and 19 against 11 and 6, apart again", "(20 and 20 against 20 and 18)",
               "(at step 500, 0.89 of the peak against 0.97)", "at 250 steps 18 and 16 of 20 against 0 and 0 on Lift"])

    own, fresh, of_flow = (_curve(c) for c in ("lift_lowdim_reflow_curve", "lift_lowdim_reflow_fresh_curve",
                                                "lift_lowdim_flow_reflow_curve"))
    assert [own[s]["successes"] for s in (125, 250, 500, 1000, 2000)] == [0, 0, 16, 20, 20]
    assert f"{own[1000]['train_seconds'] / 60:.1f}" == "14.6" and f"{own[2000]['train_seconds'] / 60:.1f}" == "28.3"
    assert [fresh[s]["successes"] for s in (125, 250)] == [1, 16] and apart(fresh[250], own[250])
    assert all(p["successes"] == 20 for p in of_flow.values()) and min(of_flow) == 125
    says(NB, ["lifts 1/20 at 125 steps and **16/20** at 250, where the other has 0/20 (apart; the first training seed)",
               "16/20 at 500 and 20/20 from 1,000 (14.6 minutes of training"])
    live = json.loads((ROOT / "data" / "checkpoints" / "lift_lowdim_reflow_250.json").read_text())
    assert live["train"]["steps"] == 250 and live["curve"]["json"].endswith("lift_lowdim_reflow_fresh_curve.json")
    says(NB, [f"lifted the cube in {fresh[250]['successes']} of the 20 study episodes {_ci(fresh[250])}",
               f"**{live['eval']['successes']}/50** {_ci(live['eval'])}, apart from the finished student's 50/50"])


@pytest.mark.parametrize("name", ["steps_lift.json", "steps_stack.json", "steps_lift_image.json"])
def test_the_results_page_holds_every_row_of_the_steps_studies(name):
    study = json.loads((STUDIES / name).read_text())
    _steps(name)   # its episodes checked
    text = text_of(RESULTS)
    assert study["command"] in text.replace(" \\ ", " ")   # the command as run, its wrapped lines joined
    for r in study["rows"]:
        sampler = r["sampler"].upper() if r["sampler"] in ("ddpm", "ddim") else r["sampler"].capitalize()
        name = f"{sampler}-{r['num_inference_steps']}" + (" trailing" if r["timestep_spacing"] == "trailing" else "")
        lo, hi = r["ci95"]
        row = (f"| {r['kind']} | {name} | {r['network_calls']} | {r['successes']}/50 ({lo * 100:.0f}-{hi * 100:.0f}%) | "
               f"{r['latency_ms']:.1f} ({r['latency_ms_range'][0]:.1f}-{r['latency_ms_range'][1]:.1f}) | "
               f"{r['episodes_per_minute']:.0f} |")
        assert row in text, row


def test_the_readme_holds_the_students_as_shipped(lift, stack):
    recs, ratios = [], []
    for name, study in (("lift_lowdim_reflow", lift), ("stack_lowdim_reflow", stack)):
        rec = json.loads((ROOT / "data" / "checkpoints" / f"{name}.json").read_text())
        teacher, student = study["epsilon", "ddim", 10, "leading"], study["reflow student", "euler", 1, None]
        assert rec["eval"]["successes"] == student["successes"]   # the record is the study's own evaluation
        recs.append(rec)
        ratios.append(teacher["latency_ms"] / student["latency_ms"])
    (a, b), (ea, eb) = recs, (r["eval"] for r in recs)
    row = (f"| one-step students of `lift_lowdim`, `stack_lowdim` | {a['train']['wall_seconds'] / 60:.1f}, "
           f"{b['train']['wall_seconds'] / 60:.1f} min | {ea['successes']}/50, {eb['successes']}/50 {_ci(eb)}; "
           f"{ratios[0]:.1f}x, {ratios[1]:.1f}x faster |")
    assert row in (ROOT / "README.md").read_text().splitlines()


def test_the_results_page_holds_the_toy_as_shipped(toy):
    text = text_of(RESULTS)
    names = {"epsilon": "epsilon", "flow": "flow", "reflow": "reflow student"}
    note = {("epsilon", "ddim", 1): f" ({round(toy['epsilon', 'ddim', 1]['hit'] * 200)} of the 200: its clipped noise)",
            ("flow", "euler", 1): " (the mean)"}
    for k, r in toy.items():
        sampler = f"{r['sampler'].upper() if r['sampler'] in ('ddpm', 'ddim') else r['sampler'].capitalize()}-{r['steps']}"
        st = "1 (one step)" if r["steps"] == 1 else f"{r['straightness']:.1f}" if r["straightness"] >= 10 else \
            f"{r['straightness']:.2f}"
        row = (f"| {names[r['model']]} | {sampler} | {r['left'] * 100:.0f} / {r['right'] * 100:.0f} / {r['hit'] * 100:.0f} %"
               f"{note.get(k, '')} | {st} |")
        assert row in text, row


def test_the_stack_flow_cells_read_as_the_results_page_says():
    flow = [_curve(f"Stack_unet_delta_flow_seed{s}") for s in (0, 1)]
    eps = [_curve(f"Stack_unet_delta_seed{s}") for s in (0, 1)]
    steps = (125, 250, 500, 1000, 2000, 4000)
    said = lambda c: "/".join(str(c[s]["successes"]) for s in steps)
    assert all(apart(f[500], e[500]) for f in flow for e in eps)                      # "apart from both"
    assert all(apart(flow[1][1000], e[1000]) for e in eps)
    assert not apart(flow[0][1000], eps[0][1000]) and apart(flow[0][1000], eps[1][1000])
    assert not any(apart(f[s], e[s]) for f in flow for e in eps for s in (2000, 4000))  # "within noise"
    ev = [json.loads((STUDIES / "flow" / f"Stack_unet_delta_flow_seed{s}_eval.json").read_text()) for s in (0, 1)]
    ev_eps = [json.loads((STUDIES / "curves" / f"Stack_unet_delta_seed{s}_eval.json").read_text()) for s in (0, 1)]
    assert all(not apart(a, b) for a in ev for b in ev_eps)
    says(RESULTS, [f"stack {said(flow[0])} and {said(flow[1])} of the 20 study episodes",
                    f"epsilon cells' {said(eps[0])} and {said(eps[1])}",
                    f"{flow[0][4000]['train_seconds'] / 60:.1f} and {flow[1][4000]['train_seconds'] / 60:.1f} min of training",
                    f"stack {ev[0]['successes']}/50 ({ev[0]['ci95'][0] * 100:.0f}-{ev[0]['ci95'][1] * 100:.0f}%) and "
                    f"{ev[1]['successes']}/50 ({ev[1]['ci95'][0] * 100:.0f}-{ev[1]['ci95'][1] * 100:.0f}%) of the evaluation",
                    f"epsilon cells' {ev_eps[0]['successes']}/50 and {ev_eps[1]['successes']}/50"])


def test_the_second_seeds_of_the_students_read_as_the_results_page_says():
    fresh = [_curve("lift_lowdim_reflow_fresh_curve"), _curve("lift_lowdim_reflow_fresh_seed1_curve")]
    own = [_curve("lift_lowdim_reflow_curve"), _curve("lift_lowdim_reflow_seed1_curve")]
    said = lambda c: "/".join(str(c[s]["successes"]) for s in (125, 250, 500))
    at = lambda cs, s: sum(c[s]["successes"] for c in cs)
    assert at(fresh, 250) > at(own, 250)
    assert not apart(fresh[1][500], own[1][500])                               # "within noise" at 500
    says(RESULTS, [f"from fresh weights {said(fresh[1])} of 20 at 125/250/500 steps, from the teacher's {said(own[1])}",
                    f"fresh weights lift {at(fresh, 250)} of 40 study episodes and the teacher's {at(own, 250)} of 40",
                    f"two students are within noise ({fresh[1][500]['successes']}/20 and {own[1][500]['successes']}/20; the first "
                    f"seed's teacher-initialised student had {own[0][500]['successes']}/20 there)"])
    says(NB, [f"from fresh weights {said(fresh[1])} of the 20 study episodes at 125/250/500 steps, from the teacher's "
               f"{said(own[1])}", f"fresh weights lift **{at(fresh, 250)} of 40** study episodes and the teacher's "
               f"**{at(own, 250)} of 40**", f"within noise ({fresh[1][500]['successes']}/20 and {own[1][500]['successes']}/20)",
               f"{at(fresh, 250)} of 40 study episodes at 250 steps against {at(own, 250)} of 40, over two seeds"])
