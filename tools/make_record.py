"""Write a shipped checkpoint's JSON record from its training run and its measured evaluation.

    python tools/make_record.py --name stack_lowdim --run outputs/runs/stack_lowdim \
        --eval outputs/runs/stack_lowdim/eval.json --demo outputs/stack200/demo.hdf5 \
        --data-commands "python -m dp_lab collect ..." "..." --train-command "..." --export-command "..." \
        --note "..."

Every number in the record is read from the run (checkpoint meta, metrics) or from the eval JSON that
``python -m dp_lab eval --json`` wrote; nothing is typed in by hand. A policy picked off a learning curve
is one of the run's snapshots: ``--snapshot`` reads its step and training time instead of the run's last
checkpoint, and ``--curve`` names the curve that picked it. ``--data-from`` takes the data summary from
the record of a policy trained on the same buffer, where the demo file is not at hand.
"""

import argparse
import json
import platform
from pathlib import Path

import h5py
import torch

from dp_lab.sim.tasks import get_task

HARDWARE = "{cpu}, 24 GB, no GPU; torch {torch}, mujoco {mujoco}, robosuite {robosuite}"
INTEL = "2-core Intel Xeon CPU (AVX-512)"   # the machine the first records were made on


def cpu_name() -> str:
    """"2-core Intel Xeon CPU (AVX-512)" or "2-core AMD EPYC CPU", for people. The replay test tells
    the kind of CPU from ``eval_machine`` (``runtime.cpu_kind``, as ``evaluate_checkpoint`` writes it)."""
    import os
    text = Path("/proc/cpuinfo").read_text() if Path("/proc/cpuinfo").exists() else ""
    n = os.cpu_count()
    if "GenuineIntel" in text:
        return INTEL if n == 2 and "avx512" in text else f"{n}-core Intel CPU"
    if "AuthenticAMD" in text:
        return f"{n}-core AMD EPYC CPU" if "EPYC" in text else f"{n}-core AMD CPU"
    return f"{n}-core {platform.processor() or platform.machine()} CPU"
EVAL_KEYS = ("success_rate", "successes", "episodes", "ci95", "seed_start", "mean_steps", "mean_steps_success",
             "mean_action_change", "sampler", "num_inference_steps", "n_action_steps", "episodes_per_minute",
             "inference_ms", "failure_phases", "mean_max_coverage", "mean_max_reward")


def data_summary(demo_hdf5: Path) -> dict:
    with h5py.File(demo_hdf5) as f:
        demos = [f["data"][k] for k in f["data"]]
        seeds = sorted(int(d.attrs["seed"]) for d in demos)
        out = {"demos": len(demos), "demo_seeds": f"{seeds[0]}-{seeds[-1]} ({len(seeds)} successful attempts)",
               "steps": int(sum(d["actions"].shape[0] for d in demos)),
               "action_noise": float(f["data"].attrs.get("dp_lab_action_noise", 0.0))}
        if "env" in f["data"].attrs:   # robosuite's demo.hdf5
            out.update(env=str(f["data"].attrs["env"]), robot=json.loads(f["data"].attrs["env_info"])["robots"])
        else:                          # a self-recorded task's (Push-T): no robot
            out.update(env=json.loads(f["data"].attrs["env_args"])["env_name"], robot=None)
        style = str(f["data"].attrs.get("dp_lab_expert_style", "default"))
        expert = type(get_task(out["env"]).make_expert())
        if style != "default" and hasattr(expert, "operator_of"):   # the operators' mix, read back from the seeds
            by: dict[str, list[int]] = {}
            for d in demos:
                by.setdefault(expert.operator_of(int(d.attrs["seed"]), style), []).append(d["actions"].shape[0])
            out["style"] = style
            out["operators"] = {o: {"demos": len(n), "mean_steps": round(sum(n) / len(n), 1)}
                                for o, n in sorted(by.items())}
        return out


def main() -> None:
    import mujoco
    import robosuite

    p = argparse.ArgumentParser()
    p.add_argument("--name", required=True)
    p.add_argument("--run", required=True, type=Path)
    p.add_argument("--eval", required=True, type=Path)
    p.add_argument("--demo", type=Path, help="the demo.hdf5 the data came from")
    p.add_argument("--data-from", type=Path, help="or: a record of a policy trained on the same buffer")
    p.add_argument("--snapshot", type=Path, help="the run's snapshot that was shipped (picked off its curve)")
    p.add_argument("--curve", type=Path, help="the learning-curve JSON that picked it")
    p.add_argument("--data-commands", nargs="+", required=True)
    p.add_argument("--train-command", required=True)
    p.add_argument("--export-command", required=True)
    p.add_argument("--note", default="")
    a = p.parse_args()

    if (a.demo is None) == (a.data_from is None):
        raise SystemExit("make_record: give --demo or --data-from")
    ckpt = torch.load(a.snapshot or a.run / "checkpoint.pt", weights_only=True, map_location="cpu")
    meta = ckpt["meta"]
    data = data_summary(a.demo) if a.demo else {k: v for k, v in json.loads(a.data_from.read_text())["data"].items()
                                                 if k not in ("train_episodes", "val_episodes", "commands")}
    ev = json.loads(a.eval.read_text())
    shipped = Path("data/checkpoints") / f"{a.name}.pt"
    exported = torch.load(shipped, weights_only=True)
    rec = {
        "checkpoint": str(shipped), "config": ckpt["config"]["name"],
        "weights": "EMA, fp16 (python -m dp_lab export)",
        "data": {**data, "train_episodes": meta.get("train_episodes"),
                 "val_episodes": meta.get("val_episodes"), "commands": a.data_commands},
        "train_command": a.train_command, "export_command": a.export_command,
        "train": {"steps": int(ckpt["step"]), "wall_seconds": round(float(meta["train_seconds"]), 1),
                  "hardware": HARDWARE.format(cpu=cpu_name(), torch=torch.__version__, mujoco=mujoco.__version__,
                                              robosuite=robosuite.__version__),
                  "note": a.note, "final_metrics": meta.get("metrics")},
        "eval_command": f"python -m dp_lab eval --checkpoint {shipped} --episodes {ev['episodes']} "
                        f"--json {a.name}_eval.json",
        "eval": {k: ev[k] for k in EVAL_KEYS if k in ev},
        "eval_machine": ev["machine"],
        "eval_per_episode": ev["per_episode"],
    }
    if a.curve is not None:
        curve = json.loads(a.curve.read_text())
        rec["curve"] = {"json": str(a.curve), "picked_step": int(ckpt["step"]), "status": curve["status"],
                        "last_step": curve["last_step"]}
    if exported["config"]["horizon"] != ckpt["config"]["horizon"]:
        rec["weights"] += f"; runs with T_a = {exported['config']['horizon']['n_action_steps']} by default"
    if ev["n_action_steps"] != exported["config"]["horizon"]["n_action_steps"]:
        raise SystemExit(f"{a.eval} was measured at T_a={ev['n_action_steps']}, the shipped copy runs "
                         f"T_a={exported['config']['horizon']['n_action_steps']}")
    out = shipped.with_suffix(".json")
    out.write_text(json.dumps(rec, indent=2) + "\n")
    print(f"{out}: {ev['successes']}/{ev['episodes']}")


if __name__ == "__main__":
    main()
