"""How far each snapshot's planned position goals are from the demos', for a set of learning-curve runs.

    python tools/goal_errors.py --out data/studies/curves/goal_error.json \\
        --run Lift_unet_absolute_seed0=outputs/curves/Lift_unet_absolute_seed0:data/lift_lowdim/low_dim.zarr ...

Each ``--run NAME=RUN_DIR:ZARR`` gives one row per snapshot (``dp_lab.studies.measures.goal_error_over_training``):
the goal error in cm, one unit of the network's normalised action in cm per position axis, and the error
in those units. The JSON keeps the command, the machine and every row; notebook 06 and the results page
read it.
"""

import argparse
import sys

from dp_lab import safety
from dp_lab.runtime import cpu_kind
from dp_lab.studies.measures import goal_error_over_training


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", action="append", required=True, metavar="NAME=RUN_DIR:ZARR")
    ap.add_argument("--out", required=True)
    ap.add_argument("--windows", type=int, default=256)
    ap.add_argument("--overwrite", action="store_true")
    a = ap.parse_args()
    runs = {}
    for item in a.run:
        name, sep, rest = item.partition("=")
        run, sep2, zarr = rest.rpartition(":")
        if not (sep and sep2 and name and run and zarr):
            ap.error(f"--run {item!r}: give NAME=RUN_DIR:ZARR")
        runs[name] = (run, zarr)
    out = safety.Output(a.out, "goal_error", overwrite=a.overwrite, reads=[r for r, _ in runs.values()])
    safety.ready(out)
    rows = {}
    for name, (run, zarr) in runs.items():
        rows[name] = goal_error_over_training(run, zarr, windows=a.windows)
        print(name, " ".join(f"{r['step']}: {r['goal_error_cm']:.2f} cm" for r in rows[name]), flush=True)
    safety.write_json(out, {"command": "python " + " ".join(sys.argv), "machine": cpu_kind(), "windows": a.windows,
                            "runs": {n: {"run": r, "zarr": z} for n, (r, z) in runs.items()}, "rows": rows})


if __name__ == "__main__":
    main()
