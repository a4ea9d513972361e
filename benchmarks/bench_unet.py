"""Training throughput and action-chunk latency of ConditionalUnet1D, ours against the obvious build.

    python benchmarks/bench_unet.py            # full: CPU preset and paper size
    python benchmarks/bench_unet.py --quick    # a few steps each, to see that it runs

"Obvious" is the same network run the way it is usually written: every conv through nn.Conv1d
(oneDNN) and a plain AdamW. "Ours" is dp_lab's default: wide convs as one GEMM on the CPU, batch-1
convs as GEMMs too, and fused AdamW. The maths is the same (tests/test_unet.py checks the conv).
Both are timed in this one run, interleaved, so a busy machine slows both alike. Timings on a
shared 2-core machine are noisy: run it on a quiet one and read the ratios.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time

import torch

from dp_lab.config import SchedulerConfig, get_preset
from dp_lab.diffusion import ConditionalDiffusion
from dp_lab.nets.unet1d import Conv1d

D_A, D_COND, T_P = 7, 38, 16


def build(preset: str) -> ConditionalDiffusion:
    torch.manual_seed(0)
    return ConditionalDiffusion(D_A, D_COND, T_P, get_preset(preset).unet, SchedulerConfig())


def set_mode(ours: bool) -> None:
    Conv1d.use_gemm = ours


def train_step_time(model, opt, batch, steps: int) -> float:
    a, c = batch
    times = []
    for _ in range(steps):
        t0 = time.perf_counter()
        loss = model.compute_loss(a, c)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def bench_training(preset: str, batch_size: int, steps: int, rounds: int) -> dict:
    model = build(preset)
    a, c = torch.randn(batch_size, T_P, D_A), torch.randn(batch_size, D_COND)
    opts = {False: torch.optim.AdamW(model.parameters(), lr=1e-4),
            True: torch.optim.AdamW(model.parameters(), lr=1e-4, fused=True)}
    res = {False: [], True: []}
    for ours in (False, True):  # warm-up both paths
        set_mode(ours)
        train_step_time(model, opts[ours], (a, c), 2)
    for _ in range(rounds):
        for ours in (False, True):
            set_mode(ours)
            res[ours].append(train_step_time(model, opts[ours], (a, c), steps))
    set_mode(True)
    base, fast = statistics.median(res[False]), statistics.median(res[True])
    return {"obvious_s": base, "ours_s": fast, "obvious_sps": batch_size / base, "ours_sps": batch_size / fast}


@torch.inference_mode()
def chunk_latency(model, sampler: str, steps: int, reps: int) -> float:
    c = torch.randn(1, D_COND)
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        model.sample(c, sampler=sampler, num_inference_steps=steps)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def bench_inference(preset: str, reps: int, rounds: int) -> dict:
    model = build(preset).eval()
    out = {}
    for sampler, steps, r in [("ddim", 10, reps), ("ddpm", 100, max(2, reps // 5))]:
        res = {False: [], True: []}
        for ours in (False, True):
            set_mode(ours)
            chunk_latency(model, sampler, steps, 2)
        for _ in range(rounds):
            for ours in (False, True):
                set_mode(ours)
                res[ours].append(chunk_latency(model, sampler, steps, r))
        set_mode(True)
        out[f"{sampler}{steps}"] = (statistics.median(res[False]), statistics.median(res[True]))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="a few steps only")
    ap.add_argument("--batch-size", type=int, default=256)
    args = ap.parse_args()
    steps, rounds, reps = (2, 1, 3) if args.quick else (5, 3, 20)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, {platform.processor() or platform.machine()}")
    print(f"\ntraining, batch {args.batch_size}, T_p={T_P}, D_a={D_A}, D_cond={D_COND} (median s/step)")
    for preset in ("cpu", "paper"):
        n = 1 if preset == "paper" and args.quick else steps
        r = bench_training(preset, args.batch_size, n, rounds)
        print(f"  {preset:6s} obvious {r['obvious_s']:.3f} s ({r['obvious_sps']:6.0f} samples/s)   "
              f"ours {r['ours_s']:.3f} s ({r['ours_sps']:6.0f} samples/s)   ratio {r['ours_sps'] / r['obvious_sps']:.2f}x")
    print("\ninference, batch 1, one action chunk (median ms)")
    for preset in ("cpu", "paper"):
        r = bench_inference(preset, reps if preset == "cpu" else max(3, reps // 4), rounds)
        for name, (base, fast) in r.items():
            print(f"  {preset:6s} {name:7s} obvious {base * 1e3:7.1f} ms   ours {fast * 1e3:7.1f} ms   "
                  f"ratio {base / fast:.2f}x")


if __name__ == "__main__":
    main()
