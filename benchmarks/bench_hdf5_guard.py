"""What the full-disk guard costs: HDF5 writes through ``safety.hdf5_file`` against h5py's own driver.

    PYTHONPATH=. python benchmarks/bench_hdf5_guard.py            # 40 demos of 400 84x84x3 frames: 340 MB
    PYTHONPATH=. python benchmarks/bench_hdf5_guard.py --quick    # 4 demos

The two writers alternate, each run timed with the other's last run fresh, and the ratio of the medians
is printed with the CPU (measure on a quiet machine: two shared cores make single runs vary by 2x).
The images are written one frame a chunk, as ``states-to-obs`` does, the worst case for a Python-level
driver: the most calls for the bytes.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np

from dp_lab.runtime import cpu_kind
from dp_lab.safety import hdf5_file


def write(opener, path: Path, n_demos: int, frames: np.ndarray) -> float:
    t = time.perf_counter()
    with opener(path) as f:
        for i in range(n_demos):
            g = f.create_group(f"data/demo_{i + 1}")
            g.create_dataset("obs/agentview_image", data=frames, chunks=(1, *frames.shape[1:]))
            g.create_dataset("actions", data=np.zeros((len(frames), 7)))
    return time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args()
    n_demos = 4 if a.quick else 40
    frames = np.random.default_rng(0).integers(0, 256, (400, 84, 84, 3), dtype=np.uint8)
    times = {"h5py": [], "guarded": []}
    with tempfile.TemporaryDirectory() as d:
        for _ in range(a.repeats):
            times["h5py"].append(write(lambda p: h5py.File(p, "w"), Path(d) / "a.h5", n_demos, frames))
            times["guarded"].append(write(lambda p: hdf5_file(p, "w"), Path(d) / "b.h5", n_demos, frames))
        mb = (Path(d) / "b.h5").stat().st_size / 1e6
    med = {k: statistics.median(v) for k, v in times.items()}
    print(f"{cpu_kind()}: {mb:.0f} MB, {a.repeats} runs each, interleaved")
    for k, v in times.items():
        print(f"  {k:8s} median {med[k]:.2f} s  ({', '.join(f'{x:.2f}' for x in v)})")
    print(f"  guarded / h5py = {med['guarded'] / med['h5py']:.2f}")


if __name__ == "__main__":
    main()
