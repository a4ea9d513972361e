"""``study``: the course's studies, each a JSON and a plot (:mod:`dp_lab.studies`).

Over 300 lines: every study's handler beside the one parser they share, so each flag's help and the
code that reads it are on one page.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .args import SEED, add_command, add_overwrite, number, whole


def cmd_study(a: argparse.Namespace) -> int:
    import matplotlib
    matplotlib.use("Agg")

    from .. import safety, studies
    from ..studies import viz
    from ..policy.checkpoint import load_policy
    if not a.plot.lower().endswith(".png"):
        raise ValueError(f"--plot {a.plot}: the plot is written as a .png")
    own = {"data": _study_data, "film": _study_film, "toy-steps": _study_toy_steps, "design": _study_design,
           "converged": _study_converged,
           "regression": _study_regression, "report": _study_report, "tuning": _study_tuning,
           "pusht-sides": _study_pusht_sides}   # the studies with a handler of their own
    if a.samplers and a.which != "steps":
        raise ValueError(f"--samplers is for study steps, not study {a.which}")
    if a.which in own:
        return own[a.which](a)
    if not a.checkpoint:
        raise ValueError(f"study {a.which} needs --checkpoint: the policy it studies")
    if a.which == "steps" and a.samplers:
        if a.values:
            raise ValueError("study steps takes --samplers (SAMPLER:STEPS) or --values (DDIM step counts), not both")
        return _study_samplers(a)
    if len(a.checkpoint) != 1:
        raise ValueError(f"study {a.which} takes one --checkpoint (study steps --samplers takes several)")
    a.checkpoint = a.checkpoint[0]
    if a.which == "modes" and not a.dataset:
        raise ValueError("study modes needs --dataset: the data the regression baseline trains on")
    reads = [a.checkpoint, a.dataset]
    json_out = safety.Output(a.json, "study", a.overwrite, reads=reads)
    plot_out = safety.Output(a.plot, "plot", a.overwrite, reads=reads)
    safety.ready(json_out, plot_out)
    policy = load_policy(a.checkpoint)
    task, robot = policy.cfg.data.task, policy.cfg.data.robot
    a.seed = studies.STUDY_SEEDS_START if a.seed is None else a.seed
    if a.which == "horizon":
        values = a.values or [1, 2, 4, 8, policy.horizon - policy.n_obs_steps + 1]
        out = studies.horizon_study(policy, task, values, episodes=a.episodes, seed_start=a.seed, robot=robot,
                                    workers=a.workers)
        fig = viz.plot_study(out, "n_action_steps", "action horizon T_a", "mean_action_change",
                             "action change per step (lower: smoother)")
    elif a.which == "steps":
        out = studies.inference_steps_study(policy, task, a.values or [1, 2, 5, 10, 100], episodes=a.episodes,
                                            seed_start=a.seed, robot=robot, workers=a.workers)
        fig = viz.plot_study(out, "num_inference_steps", "DDIM denoising steps", "inference_ms",
                             "ms per action chunk", log_x=True)
    else:
        from ..studies.regression import train_regression
        baseline = train_regression(policy.cfg, a.dataset, steps=a.baseline_steps)
        out = studies.modes_study(policy, baseline, task, robot=robot)
        out["baseline"] = {"steps": a.baseline_steps, "train_seconds": baseline.train_seconds, "dataset": a.dataset}
        fig = viz.plot_modes(out)
    rows = out if isinstance(out, list) else [out]
    import shlex
    record = {"study": a.which, "command": "python -m dp_lab " + shlex.join(sys.argv[1:]),
              "checkpoint": a.checkpoint, "task": task, "rows": rows}
    safety.write_json(json_out, record)
    safety.save_figure(plot_out, fig, dpi=120, bbox_inches="tight")
    for r in rows:
        print({k: (round(v, 3) if isinstance(v, float) else v) for k, v in r.items()
               if not isinstance(v, list) or k in ("ci95", "demo_turns", "rollout_turns")})
    print(f"json: {a.json}\nplot: {a.plot}")
    return 0


def _study_samplers(a: argparse.Namespace) -> int:
    from .. import safety
    from ..studies.fewer_steps import parse_sampler, plot_steps, steps_study
    for s in a.samplers:
        parse_sampler(s)   # a bad sampler fails here, before work
    json_out = safety.Output(a.json, "study", a.overwrite, reads=a.checkpoint)
    plot_out = safety.Output(a.plot, "plot", a.overwrite, reads=a.checkpoint)
    safety.ready(json_out, plot_out)
    out = steps_study(a.checkpoint, a.samplers, episodes=a.episodes, seed=a.seed, workers=a.workers,
                      work=a.work or "outputs/steps", max_steps=a.max_steps)
    return _write_study(a, json_out, plot_out, "steps", out, plot_steps, lambda r: (
        f"{Path(r['checkpoint']).stem:>28} {r['sampler']}-{r['num_inference_steps']:<4} {r['timestep_spacing'] or '':8}: {_rate(r)}, "
        f"{r['latency_ms']:.1f} ms a chunk, {r['episodes_per_minute']:.1f} episodes/min"), rows="rows")


def _study_toy_steps(a: argparse.Namespace) -> int:
    from .. import FAST, safety
    from ..studies.toy_steps import plot_toy_steps, toy_steps_study
    if len(a.seeds) != 1:
        raise ValueError(f"study toy-steps --seeds {' '.join(map(str, a.seeds))}: it trains with one seed")
    json_out = safety.Output(a.json, "study", a.overwrite)
    plot_out = safety.Output(a.plot, "plot", a.overwrite)
    safety.ready(json_out, plot_out)
    return _write_study(a, json_out, plot_out, "toy-steps", toy_steps_study(fast=FAST, seed=a.seeds[0]), plot_toy_steps,
                        lambda r: f"{r['model']:>8} {r['sampler']}-{r['steps']:<4}: left {r['left']:.0%}, right "
                        f"{r['right']:.0%}, hit {r['hit']:.0%}; straightness {r['straightness']:.2f}", rows="rows")


def _study_film(a: argparse.Namespace) -> int:
    from .. import FAST, safety
    from ..studies import toy_film
    from ..studies.toy_film import film_study
    json_out = safety.Output(a.json, "study", a.overwrite)
    plot_out = safety.Output(a.plot, "plot", a.overwrite)
    safety.ready(json_out, plot_out)
    return _write_study(a, json_out, plot_out, "film", film_study(a.seeds, fast=FAST), toy_film.plot_film_study)


def _given_data_and_outputs(a: argparse.Namespace, overwrite: bool | None = None):
    """``--data TASK=ZARR`` checked to exist, and the study's JSON and plot outputs, ready: before any work.
    ``overwrite`` (default ``--overwrite``) True for a summary the study redraws from what it holds."""
    from .. import safety
    from ..studies.design_grid import parse_pairs
    overwrite = a.overwrite if overwrite is None else overwrite
    datasets = parse_pairs(a.data, "--data")
    for path in datasets.values():
        if not Path(path).exists():
            raise FileNotFoundError(f"--data: {path}: no such dataset")
    json_out = safety.Output(a.json, "study", overwrite, reads=list(datasets.values()))
    plot_out = safety.Output(a.plot, "plot", overwrite, reads=list(datasets.values()))
    safety.ready(json_out, plot_out)
    return datasets, json_out, plot_out


def _study_design(a: argparse.Namespace) -> int:
    from ..studies.design_grid import design_study, parse_pairs, plot_design
    budget = parse_pairs(a.budget, "--budget", float)
    datasets, json_out, plot_out = _given_data_and_outputs(a)
    out = design_study(a.tasks, budget, a.seeds, episodes=a.episodes, study_episodes=a.study_episodes,
                       work=a.work or "outputs/design",
                       datasets=datasets, workers=a.workers, overrides=a.set or [], seed_start=a.seed,
                       max_steps=a.max_steps, obs=a.obs, backbones=a.backbones, spaces=a.spaces)
    return _write_study(a, json_out, plot_out, "design", out, plot_design, lambda c: (
        f"{c['task']:>5} {c['backbone']:>11} {c['action_space']:>8}: {_rate(c)}, {c['train_steps']} steps, "
        f"train {c['train_seconds']} s"))


def _study_converged(a: argparse.Namespace) -> int:
    from ..studies.converged import dataset_of, grid_table, parse_cell, plot_converged, run_cell
    cells = [parse_cell(name) for name in a.cells]   # a bad name fails here, before any work
    if cells and a.train_steps is None:
        raise ValueError("study converged --cells needs --train-steps: how long each cell trains")
    if cells and a.study_episodes < 1:
        raise ValueError("study converged --cells needs --study-episodes of at least 1: its curve's episodes")
    given, json_out, plot_out = _given_data_and_outputs(a, overwrite=True)   # the summary, redrawn from the cells
    datasets = [dataset_of(name, given) for name in a.cells]   # an image cell without its buffer fails here
    curves = a.curves or "data/studies/curves"
    for name, dataset in zip(a.cells, datasets):
        run_cell(name, a.train_steps, dataset, work=a.work or "outputs/curves", curves=curves,
                 episodes=a.study_episodes, eval_episodes=a.episodes, workers=a.workers)
    table = grid_table(curves)
    return _write_study(a, json_out, plot_out, "converged", table, lambda t: plot_converged(t, curves),
                        lambda c: f"{c['cell']:>32}: {_rate(c)} at step {c['picked_step']} ({c['status']})")


def _study_tuning(a: argparse.Namespace) -> int:
    from ..studies.converged import DATASETS
    from ..studies.tuning import plot_tuning, run_setting, settings, tuning_table
    unknown = [t for t in a.tasks if t not in DATASETS]
    if unknown:
        raise ValueError(f"study tuning --tasks {' '.join(unknown)}: the grid's tasks are {', '.join(DATASETS)}")
    if a.train_steps is None:
        raise ValueError("study tuning needs --train-steps: how long each setting trains")
    if a.study_episodes < 1:
        raise ValueError("study tuning needs --study-episodes of at least 1: each setting's curve's episodes")
    if len(a.seeds) != 1:
        raise ValueError(f"study tuning --seeds {' '.join(map(str, a.seeds))}: the sweep takes one training seed")
    curves = a.curves or "data/studies/tuning"
    datasets, json_out, plot_out = _given_data_and_outputs(a, overwrite=True)   # the summary, redrawn each time
    for task in a.tasks:
        for backbone in a.backbones:
            for setting in settings(task, backbone):
                run_setting(task, backbone, setting, a.train_steps, datasets.get(task), seed=a.seeds[0],
                            work=a.work or "outputs/tuning", curves=curves, episodes=a.study_episodes,
                            workers=a.workers)
    return _write_study(a, json_out, plot_out, "tuning", tuning_table(curves), plot_tuning, lambda b: (
        f"{b['task']:>5} {b['backbone']:>11}: {b['reaching_0.9']} of {b['settings']} settings reach 90%; best "
        f"{b['best']} ({b['best_last']['successes']}/{b['best_last']['episodes']}); preset within noise of it: "
        f"{b['preset_within_noise_of_best']}"), rows="backbones")


def _study_regression(a: argparse.Namespace) -> int:
    from ..studies.converged import DATASETS, grid_table
    from ..studies.regression import plot_spaces, spaces_study
    unknown = [t for t in a.tasks if t not in DATASETS]
    if unknown:
        raise ValueError(f"study regression --tasks {' '.join(unknown)}: the grid's tasks are {', '.join(DATASETS)}")
    datasets, json_out, plot_out = _given_data_and_outputs(a)
    out = spaces_study(a.tasks, a.spaces, a.seeds, steps=a.baseline_steps, episodes=a.episodes, workers=a.workers,
                       datasets=datasets)
    curves = a.curves or "data/studies/curves"
    recipes = grid_table(curves)["recipes"] if Path(curves).is_dir() else []
    return _write_study(a, json_out, plot_out, "regression", out, lambda o: plot_spaces(o, recipes), lambda c: (
        f"{c['task']:>5} {c['action_space']:>8} seed {c['seed']}: {_rate(c)}, train {c['train_seconds']} s"))


def _study_report(a: argparse.Namespace) -> int:
    from .. import safety
    from ..studies.report import BUDGETS, REPORT_CAMERA_SIZE, SOURCES, plot_report, report_study
    demos = a.demos or [6]
    if len(demos) != 1:
        raise ValueError(f"study report --demos {' '.join(map(str, demos))}: the report study takes one count "
                         "(the report's: 6)")
    if a.camera_size and a.obs != "image":
        raise ValueError(f"study report --camera-size {a.camera_size}: cameras need --obs image")
    json_out = safety.Output(a.json, "study", a.overwrite)
    plot_out = safety.Output(a.plot, "plot", a.overwrite)
    safety.ready(json_out, plot_out)
    out = report_study(demos[0], seeds=a.seeds, episodes=a.episodes, max_steps=a.max_steps or 400,
                       work=a.work or "outputs/report", workers=a.workers, obs=a.obs,
                       sources=a.sources or SOURCES, budgets=a.budgets or BUDGETS, camera_size=a.camera_size or REPORT_CAMERA_SIZE)
    return _write_study(a, json_out, plot_out, "report", out, plot_report, lambda c: (
        f"{c.get('obs', 'lowdim')} {c['source']:>8} demos, {c['budget']:>6} budget, seed {c['train_seed']}: {_rate(c)}, "
        f"{c['successes_within_200']} within 200 actions"), rows="rows")


def _study_pusht_sides(a: argparse.Namespace) -> int:
    from .. import safety
    from ..policy.checkpoint import load_policy
    from ..studies.pusht_sides import plot_sides, sides_study
    from ..studies.regression import train_regression
    if not a.checkpoint or len(a.checkpoint) != 1:
        raise ValueError("study pusht-sides takes one --checkpoint: the Push-T diffusion policy")
    reads = [a.checkpoint[0], a.dataset]
    json_out, plot_out = (safety.Output(a.json, "study", a.overwrite, reads=reads),
                          safety.Output(a.plot, "plot", a.overwrite, reads=reads))
    safety.ready(json_out, plot_out)
    policy = load_policy(a.checkpoint[0])
    if policy.cfg.data.task != "PushT":
        raise ValueError(f"study pusht-sides: {a.checkpoint[0]} is a {policy.cfg.data.task} policy, not Push-T")
    policies = {"diffusion": policy}
    if a.dataset:   # the MSE baseline on the same data, config and horizons
        policies["regression"] = train_regression(policy.cfg, a.dataset, steps=a.baseline_steps, seed=a.seeds[0])
    out = sides_study(policies, starts=a.episodes, rollouts=a.rollouts, workers=a.workers)
    return _write_study(a, json_out, plot_out, "pusht-sides", out, plot_sides, lambda p: (
        f"{p['name']:>10}: left {p['left']['count']}, right {p['right']['count']}, neither {p['neither']['count']}, "
        f"switched {p['switched']['count']}, success {p['success']['count']} of {p['rollouts']}"), rows="policies")


def _rate(c: dict) -> str:
    return f"{c['successes']}/{c['episodes']} = {c['success_rate']:.0%} (95% CI {c['ci95'][0]:.0%}-{c['ci95'][1]:.0%})"


def _write_study(a: argparse.Namespace, json_out, plot_out, name: str, result: dict, plot, line=None,
                 rows: str = "cells") -> int:
    """Write a study's record (with the command that made it) and its plot; print a line per cell
    (per item of ``result[rows]``)."""
    import shlex

    from .. import safety
    out = {"study": name, "command": "python -m dp_lab " + shlex.join(sys.argv[1:]), **result}
    safety.write_json(json_out, out)
    safety.save_figure(plot_out, plot(out), dpi=120, bbox_inches="tight")
    for c in out.get(rows, []) if line else []:
        print(line(c))
    print(f"json: {a.json}\nplot: {a.plot}")
    return 0


def _study_data(a: argparse.Namespace) -> int:
    from .. import safety
    from ..studies import viz
    from ..config import get_preset, with_overrides
    from ..studies.data_scaling import data_study
    with_overrides(get_preset(a.config), a.set or [])   # a bad preset or override fails here, before work
    json_out = safety.Output(a.json, "study", a.overwrite)
    plot_out = safety.Output(a.plot, "plot", a.overwrite)
    safety.ready(json_out, plot_out)
    out = data_study(a.config, a.demos or [5, 10, 25, 50, 100], a.noise, a.seeds, episodes=a.episodes, work=a.work or "outputs/data_study",
                     seed_start=a.seed, overrides=a.set or [], workers=a.workers)
    return _write_study(a, json_out, plot_out, "data", out, lambda o: viz.plot_data_study([o]), lambda c: (
        f"N={c['n_demos']:>3} noise={c['action_noise']:g}: {_rate(c)}, train {c['train_minutes']} min"))


def register(sub) -> None:
    """Add this group's commands to the ``python -m dp_lab`` parser."""
    c = add_command(sub, "study", "studies: T_a, DDIM steps, multimodality (notebook 04); demos and noise (03)",
                    "horizon: success and smoothness against T_a; steps: success and latency against DDIM steps; "
                    "modes: sampled chunks at a start where the demos disagree, next to an MSE-regression baseline; "
                    "data: train --config on the first N demos for each --demos, --noise and --seeds, and evaluate "
                    "each policy on the evaluation seeds (dp_lab.studies.data_scaling). horizon, steps and modes use the study "
                    "seeds (from 2,000,000), apart from training and evaluation seeds. film: notebook 01's toy with "
                    "FiLM and with the bias alone, for each --seeds (dp_lab.studies.toy_film; DP_LAB_FAST=1 shortens it). "
                    "toy-steps: the toy's DDPM, DDIM, flow and reflow samplers, their sides and straightness, with the "
                    "one --seeds (dp_lab.studies.toy_steps). steps --samplers: each --checkpoint with each sampler of "
                    "its objective on the evaluation seeds, and its latency (dp_lab.studies.fewer_steps). "
                    "design: unet and transformer x delta and absolute actions, each cell trained for the same "
                    "--budget seconds of one core, for each --seeds (dp_lab.studies.design_grid). converged: each "
                    "--cells trained --train-steps with snapshots, its learning curve on --study-episodes, its pick "
                    "on --episodes evaluation episodes; cells held in --curves are skipped (dp_lab.studies.converged). "
                    "regression: the MSE baseline for each --tasks, --spaces and --seeds, trained --baseline-steps "
                    "and evaluated on --episodes, beside the converged U-Net cells in --curves "
                    "(dp_lab.studies.regression). report: the summer report's 6 demos recorded by keyboard or by the "
                    "expert, trained on the report's budget or the course's (dp_lab.studies.report). tuning: the "
                    "same lr x warm-up sweep (and DP-T's attention dropout) for each --backbones on each --tasks, "
                    "--train-steps a setting, read on --study-episodes; held settings skipped (dp_lab.studies.tuning). "
                    "pusht-sides: which way round the T a Push-T --checkpoint goes from --episodes both-sides starts, "
                    "--rollouts each, beside the MSE baseline trained on --dataset (dp_lab.studies.pusht_sides).")
    c.add_argument("which", choices=["horizon", "steps", "modes", "data", "film", "toy-steps", "design", "converged",
                                     "regression", "report", "tuning", "pusht-sides"])
    c.add_argument("--checkpoint", nargs="+", default=None, help="horizon, steps, modes: the policy studied; "
                   "steps --samplers: each policy compared")
    c.add_argument("--samplers", nargs="+", metavar="SAMPLER:STEPS", default=None,
                   help="steps: compare each --checkpoint with each of these that samples its objective, e.g. "
                   "ddpm:100 ddim:10 euler:1, on --episodes from --seed (default: the evaluation seeds), kept in "
                   "--work (default outputs/steps) (dp_lab.studies.fewer_steps)")
    c.add_argument("--episodes", type=whole(1, 100_000), default=20, help="episodes per setting")
    c.add_argument("--seed", type=SEED, default=None, help="first episode seed (default: the study seeds "
                   "from 2,000,000; data, steps --samplers: the "
                   "evaluation seeds, from 1,000,000)")
    c.add_argument("--config", default="lift_lowdim", help="data: the preset trained in every cell")
    c.add_argument("--demos", type=whole(1, 100_000), nargs="+", default=None,
                   help="data: numbers of demos (default 5 10 25 50 100); report: the one count (default 6)")
    c.add_argument("--noise", type=number(0, 1), nargs="+", default=[0.0, 0.2],
                   help="data: DART-style action noise (std in normalised action units) of the recorded demos")
    c.add_argument("--seeds", type=SEED, nargs="+", default=[0], help="data, regression, report: training seeds per cell; film: training seeds; tuning: the one seed")
    c.add_argument("--set", nargs="*", metavar="PART.FIELD=VALUE", help="data: config overrides for every cell")
    c.add_argument("--work", default=None, help="data, design, report, converged, tuning: where the demos, buffers and "
                   "runs go (default outputs/data_study, outputs/design, outputs/report, outputs/curves, outputs/tuning) "
                   "(a rerun reads back the cells that finished)")
    c.add_argument("--values", type=whole(1, 100_000), nargs="*", default=None,
                   help="T_a values (horizon; default 1 2 4 8 15) or DDIM step counts (steps; default 1 2 5 10 100)")
    c.add_argument("--dataset", default=None, help="modes, pusht-sides: the regression baseline's data")
    c.add_argument("--tasks", nargs="+", default=["Stack", "Lift"], help="design, regression, tuning: the tasks")
    c.add_argument("--budget", nargs="+", metavar="TASK=SECONDS", default=[],
                   help="design: seconds of one core each cell trains for, per task, e.g. Stack=360 Lift=180")
    c.add_argument("--data", nargs="*", metavar="TASK=ZARR", default=[],
                   help="design: a task's replay buffer (with action_abs); default: recorded under --work/<task>")
    c.add_argument("--study-episodes", type=whole(0, 100_000), default=20,
                   help="design: study-seed episodes per run, on which the runs to ship are picked; converged, "
                   "tuning: each learning curve's episodes")
    c.add_argument("--workers", type=whole(1, 64), default=2, help="design: cells trained at once, a core each; "
                   "the other studies: processes playing episodes (the same results as one)")
    _observation_args(c)
    c.add_argument("--backbones", nargs="+", choices=["unet", "transformer"], default=["unet", "transformer"],
                   help="design, tuning: the backbones of the grid")
    c.add_argument("--spaces", nargs="+", choices=["delta", "absolute"], default=["delta", "absolute"],
                   help="design, regression: the action spaces of the grid")
    c.add_argument("--max-steps", type=whole(1, 100_000), default=None, help="design, report: actions per episode "
                   "(default: the task's, Lift 200, Stack 400; report 400)")
    c.add_argument("--baseline-steps", type=whole(1, 10_000_000), default=3000,
                   help="modes, regression: regression training steps")
    c.add_argument("--cells", nargs="*", default=[], metavar="CELL", help="converged: cells to train and measure, "
                   "e.g. Lift_unet_delta_seed1 (none: summarise the held ones)")
    c.add_argument("--train-steps", type=whole(1, 100_000_000), default=None, help="converged, tuning: steps each cell or setting trains")
    c.add_argument("--curves", default=None, help="converged, regression: where each cell's curve and "
                   "evaluation are kept, and read back (default data/studies/curves); tuning: each setting's "
                   "curve (default data/studies/tuning)")
    c.add_argument("--rollouts", type=whole(1, 10_000), default=10, help="pusht-sides: rollouts from each start")
    c.add_argument("--json", required=True)
    c.add_argument("--plot", required=True, help="a .png")
    add_overwrite(c)
    c.set_defaults(func=cmd_study)


def _observation_args(c) -> None:
    """What the policies see (design, report), and the report study's own choices: the cameras' size and which
    demo sources and budgets it trains."""
    c.add_argument("--obs", choices=["lowdim", "image"], default="lowdim",
                   help="design: low-dim observations, or both cameras at 84 px plus proprioception (Lift only); "
                   "report: the same, the cameras at --camera-size")
    c.add_argument("--camera-size", type=whole(16, 512), default=None,
                   help="report --obs image: the cameras' pixels (default 96, the report's)")
    c.add_argument("--sources", nargs="+", choices=["keyboard", "scripted"], default=None,
                   help="report: the demo sources (default both)")
    c.add_argument("--budgets", nargs="+", choices=["report", "course"], default=None,
                   help="report: the training budgets, in this order (default both)")
