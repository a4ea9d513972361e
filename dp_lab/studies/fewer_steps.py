"""Fewer steps: each sampler's success, latency and evaluation speed, side by side (notebook 08).

One study puts the samplers the course teaches on the same footing::

    python -m dp_lab study steps --checkpoint data/checkpoints/lift_lowdim.pt data/checkpoints/lift_lowdim_flow.pt \\
        data/checkpoints/lift_lowdim_reflow.pt --samplers ddpm:100 ddim:10 ddim:1 ddim:1:trailing euler:1 euler:2 \\
        euler:4 euler:10 --episodes 50 --workers 2 --json data/studies/steps_lift.json --plot data/studies/steps_lift.png

Each checkpoint plays the 50 evaluation episodes (from 1,000,000, the seeds its number is reported on)
with each sampler of ``--samplers`` that samples its objective: DDPM and DDIM an epsilon policy,
Euler and Heun a flow one (a reflow student is a flow). Each evaluation is kept in ``--work`` and
read back when the study runs again (keyed by the checkpoint's path and time: a retrained one plays again). The latency of one chunk (batch 1, one thread) is measured for
every row in one process, interleaved and repeated, so the rows are compared on the same machine in
the same minutes; the median of the repeats is reported, with its spread.
"""

from __future__ import annotations

import json
import re
import time
from pathlib import Path
from typing import Sequence

__all__ = ["DEFAULT_SAMPLERS", "parse_sampler", "network_calls", "chunk_latency", "steps_study", "plot_steps"]

DEFAULT_SAMPLERS = ("ddpm:100", "ddim:10", "ddim:1", "ddim:1:trailing", "euler:1", "euler:2", "euler:4", "euler:10")
_SAMPLER = re.compile(r"(ddpm|ddim|euler|heun):(\d{1,6})(?::(leading|trailing))?")
_OBJECTIVE = {"ddpm": "epsilon", "ddim": "epsilon", "euler": "flow", "heun": "flow"}


def parse_sampler(text: str) -> dict:
    """``"ddim:10"`` -> {"sampler": "ddim", "num_inference_steps": 10}; ``"ddim:1:trailing"`` adds the DDPM/DDIM
    step spacing (:mod:`dp_lab.core.schedulers`; without it, the checkpoint's). Refused in one line otherwise."""
    m = _SAMPLER.fullmatch(text)
    if m is None or not 1 <= int(m.group(2)) <= 100_000:
        raise ValueError(f"sampler {text!r} is not SAMPLER:STEPS[:SPACING] with SAMPLER ddpm, ddim, euler or heun, "
                         "STEPS in [1, 100000] and SPACING leading or trailing, e.g. ddim:10")
    out = {"sampler": m.group(1), "num_inference_steps": int(m.group(2))}
    return out | ({"timestep_spacing": m.group(3)} if m.group(3) else {})


def network_calls(setting: dict) -> int:
    """Network evaluations a chunk costs: one a step, two for Heun."""
    return setting["num_inference_steps"] * (2 if setting["sampler"] == "heun" else 1)


def chunk_latency(entries: Sequence[tuple], calls: int = 10, repeats: int = 5) -> list[dict]:
    """ms per chunk of each (policy, setting) in ``entries``, batch 1, one thread: ``repeats`` rounds,
    each timing ``calls`` chunks of every entry in turn (interleaved, so a slower minute of the
    machine hits every entry alike). Returns [{"ms": median, "ms_range": [min, max]}] in order."""
    import torch

    from ..runtime import torch_threads
    from .measures import blank_obs

    times: list[list[float]] = [[] for _ in entries]
    with torch_threads(1), torch.no_grad():
        obs = []
        for policy, setting in entries:
            obs.append(blank_obs(policy))
            for _ in range(2):   # warm-up
                policy.predict_action(obs[-1], **setting)
        for _ in range(repeats):
            for i, (policy, setting) in enumerate(entries):
                t0 = time.perf_counter()
                for _ in range(calls):
                    policy.predict_action(obs[i], **setting)
                times[i].append(1000 * (time.perf_counter() - t0) / calls)
    out = []
    for t in times:
        t = sorted(t)
        out.append({"ms": t[len(t) // 2], "ms_range": [t[0], t[-1]]})
    return out


def _key(ckpt) -> str:
    """The checkpoint's name, and a digest of where it is and when it was written: a retrained or another
    checkpoint.pt is never read back as this one."""
    import hashlib

    path = Path(ckpt).resolve()
    digest = hashlib.sha1(f"{path}:{path.stat().st_mtime_ns}".encode()).hexdigest()[:10]
    return f"{path.stem}-{digest}"


def _kind(policy) -> str:
    cfg = policy.cfg
    return "reflow student" if cfg.teacher.checkpoint else cfg.model.objective


def steps_study(checkpoints: Sequence[str | Path], samplers: Sequence[str] = DEFAULT_SAMPLERS, episodes: int = 50,
                seed: int | None = None, workers: int = 2, work: str | Path = "outputs/steps",
                max_steps: int | None = None, calls: int = 10, repeats: int = 5, progress: bool = True,
                log=print) -> dict:
    """Every checkpoint with every sampler of its objective: {"rows": [...]} with success, interval,
    episodes per minute, network calls and latency per chunk (see the module's docstring)."""
    from ..policy.checkpoint import load_policy
    from ..sim.envs import EVAL_SEEDS_START
    from ..sim.evaluate import evaluate_checkpoint

    settings = [parse_sampler(s) for s in samplers]
    seed = EVAL_SEEDS_START if seed is None else seed
    plan = []
    for ckpt in checkpoints:   # every checkpoint and sampler checked before the first episode
        policy = load_policy(ckpt)
        mine = [s for s in settings if _OBJECTIVE[s["sampler"]] == policy.cfg.model.objective]
        if not mine:
            raise ValueError(f"{ckpt} is a {policy.cfg.model.objective} policy and none of --samplers "
                             f"{' '.join(samplers)} samples it")
        for s in mine:
            policy.diffusion.inference_settings(s["sampler"], s["num_inference_steps"])
            policy.diffusion.spacing(s.get("timestep_spacing"))
        plan.append((ckpt, policy, mine))
    rows, entries = [], []
    for ckpt, policy, mine in plan:
        for s in mine:
            spacing = policy.diffusion.spacing(s.get("timestep_spacing"))
            held = Path(work) / f"{_key(ckpt)}_{s['sampler']}{s['num_inference_steps']}{spacing or ''}_seed{seed}_n{episodes}" \
                f"{'' if max_steps is None else f'_max{max_steps}'}_eval.json"
            name = held.name
            if held.exists():
                res = json.loads(held.read_text())
                log(f"{name}: held in {work}, read back")
            else:
                Path(work).mkdir(parents=True, exist_ok=True)
                res = evaluate_checkpoint(ckpt, episodes=episodes, seed=seed, json_path=str(held), max_steps=max_steps,
                                          progress=progress, workers=workers, **s)
            rows.append({"checkpoint": str(ckpt), "task": policy.cfg.data.task, "kind": _kind(policy), **s,
                         "timestep_spacing": spacing, "network_calls": network_calls(s),
                         **{k: res[k] for k in ("successes", "episodes", "success_rate", "ci95", "episodes_per_minute",
                                                "mean_steps")}})
            entries.append((policy, s))
    for row, lat in zip(rows, chunk_latency(entries, calls, repeats)):
        row.update(latency_ms=lat["ms"], latency_ms_range=lat["ms_range"])
    return {"episodes": episodes, "seed": seed, "rows": rows}


def plot_steps(study: dict):
    """Success (95% interval) against ms per chunk, a panel per task, a colour per policy kind."""
    import matplotlib.pyplot as plt

    tasks = sorted({r["task"] for r in study["rows"]})
    fig, axes = plt.subplots(1, len(tasks), figsize=(5.5 * len(tasks), 3.6), squeeze=False, sharey=True)
    colours = {"epsilon": "tab:blue", "flow": "tab:orange", "reflow student": "tab:green"}
    for ax, task in zip(axes[0], tasks):
        for r in (r for r in study["rows"] if r["task"] == task):
            p, (lo, hi) = r["success_rate"], r["ci95"]
            ax.errorbar([r["latency_ms"]], [p], yerr=[[p - lo], [hi - p]], fmt="o", capsize=3,
                        color=colours.get(r["kind"], "k"))
            label = f"{r['sampler']}-{r['num_inference_steps']}" + (" trailing" if r.get("timestep_spacing") == "trailing" else "")
            ax.annotate(label, (r["latency_ms"], p), fontsize=7,
                        xytext=(4, -10), textcoords="offset points")
        ax.set(title=task, xscale="log", xlabel="ms per action chunk (batch 1, one thread)", ylim=(-0.03, 1.05))
        for kind, c in colours.items():
            ax.plot([], [], "o", color=c, label=kind)
        ax.legend(fontsize=7, loc="lower right")
    axes[0][0].set_ylabel(f"success ({study['episodes']} evaluation episodes)")
    fig.tight_layout()
    return fig
