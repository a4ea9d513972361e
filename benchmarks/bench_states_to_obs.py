"""states-to-obs speed: transitions per second, start-up included, ours against robosuite's defaults.

    python benchmarks/bench_states_to_obs.py            # a 2-demo file (~120 transitions) and a 20-demo file
    python benchmarks/bench_states_to_obs.py --quick    # the small file only

Each configuration runs as its own ``python -m dp_lab states-to-obs`` process and is timed from the
outside, so interpreter start-up, imports and env creation count, as they do for a user. All runs use
the same files, two 84 px cameras (agentview, robot0_eye_in_hand), in one run of this script:

* defaults, 1 process   robosuite's render settings (shadows, reflections, multisampling)
* fast, 1 process       shadows, reflections and multisampling off (dp_lab's default)
* fast, N processes     and one worker process per CPU (dp_lab's default)

For scale: robomimic's own dataset_states_to_obs was measured on this kind of machine at about 3
transitions/s (117 transitions in 43 s, start-up included). That figure comes from the issue that
set the target (>= 10x); robomimic is not installed here, so it is not re-measured by this script.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import h5py

ROBOMIMIC_REPORTED = 117 / 43


def run(demo: Path, extra: list[str]) -> tuple[float, int]:
    out = demo.parent / "bench_image.hdf5"
    if out.exists():
        out.unlink()
    cmd = [sys.executable, "-m", "dp_lab", "states-to-obs", "--dataset", str(demo), "--output-name", out.name,
           "--camera-names", "agentview", "robot0_eye_in_hand", "--camera-height", "84", "--camera-width", "84",
           "--exclude-next-obs", *extra]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                   env={**os.environ, "TQDM_DISABLE": "1"})
    dt = time.perf_counter() - t0
    with h5py.File(out) as f:
        n = int(f["data"].attrs["total"])
    return dt, n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")
    from dp_lab.data.robosuite_io import convert, record_demos

    cpus = os.cpu_count() or 1
    with tempfile.TemporaryDirectory() as tmp:
        sizes = [2] if args.quick else [2, 20]
        for n_demos in sizes:
            demo = Path(tmp) / f"n{n_demos}" / "demo.hdf5"
            record_demos("Lift", n_demos, demo, seed_start=0, progress=False)
            convert(demo)
            configs = [("defaults, 1 process", ["--default-render", "--workers", "1"]),
                       ("fast, 1 process", ["--workers", "1"]),
                       (f"fast, {cpus} processes", ["--workers", str(cpus)])]
            results = {}
            for name, extra in configs:
                results[name] = run(demo, extra)
            base = results[configs[0][0]]
            print(f"\n{n_demos} demos, two 84 px cameras, start-up included")
            for name, (dt, n) in results.items():
                rate = n / dt
                print(f"  {name:22s} {n:5d} transitions in {dt:6.1f} s = {rate:6.1f} /s   "
                      f"{rate / (base[1] / base[0]):4.1f}x the defaults   {rate / ROBOMIMIC_REPORTED:5.1f}x robomimic's reported 2.7/s")


if __name__ == "__main__":
    main()
