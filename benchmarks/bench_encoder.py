"""Where an image-policy training step goes: the camera encoders by memory layout and precision.

    python benchmarks/bench_encoder.py            # lift_image's encoders, 2 cameras x 128 images
    python benchmarks/bench_encoder.py --quick    # 8 images, to see that it runs

Times a forward and backward pass of the two camera encoders (``dp_lab.nets.vision.ImageEncoder``,
the ``lift_image`` sizes) on random uint8 frames, in fp32 and bf16 autocast, with the tensors and
weights contiguous (NCHW, as dp_lab trains) and channels-last (NHWC), interleaved in one run, median
of several. Then it profiles one layout under bf16 and prints the operators that take the most
time, so the next lever can be read off. The encoders' maths is the same in every configuration.
Timings on a shared 2-core machine are noisy: run it on a quiet one and read the ratios.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import torch

from dp_lab.config import get_preset
from dp_lab.nets.vision import ImageEncoder, crop
from dp_lab.precision import autocast, cpu_has_bf16

FORMATS = {"contiguous": torch.contiguous_format, "channels-last": torch.channels_last}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--preset", default="lift_image")
    args = ap.parse_args()
    preset = get_preset(args.preset)
    cfg = preset.obs
    n_images = 8 if args.quick else preset.train.batch_size * preset.horizon.n_obs_steps   # one camera's batch
    rounds = 2 if args.quick else 6
    torch.manual_seed(0)
    encoders = [ImageEncoder(cfg.crop_size, cfg.image_channels, cfg.num_keypoints, cfg.image_feature_dim)
                for _ in cfg.image_keys]
    frames = [torch.randint(0, 256, (n_images, 84, 84, 3), dtype=torch.uint8) for _ in cfg.image_keys]

    def step(layout, precision):
        with autocast(precision, "cpu"):
            total = 0.0
            for enc, im in zip(encoders, frames):
                x = crop(im.permute(0, 3, 1, 2).float() / 127.5 - 1.0, cfg.crop_size, random=False)
                x = x.contiguous(memory_format=FORMATS[layout])
                total = total + enc.out(enc.keypoints(enc.stages(enc.stem(x)))).float().sum()
        total.backward()

    configs = [(layout, prec) for layout in FORMATS for prec in ("fp32", "bf16")]
    times: dict[tuple, list[float]] = {c: [] for c in configs}
    for r in range(rounds + 1):
        for layout, prec in configs:
            for enc in encoders:
                enc.to(memory_format=FORMATS[layout])
            t0 = time.perf_counter()
            step(layout, prec)
            if r:   # round 0 warms up every configuration
                times[(layout, prec)].append(time.perf_counter() - t0)
    print(f"torch {torch.__version__}, {os.cpu_count()} CPUs, native bf16: {cpu_has_bf16()}; {len(encoders)} encoders "
          f"x {n_images} images of {cfg.crop_size} px, forward + backward")
    base = statistics.median(times[("contiguous", "fp32")])
    for c in configs:
        t = statistics.median(times[c])
        print(f"  {c[0]:14s} {c[1]}  {t * 1e3:7.1f} ms   {base / t:4.2f}x contiguous fp32")

    from torch.profiler import ProfilerActivity, profile
    for layout in FORMATS:
        for enc in encoders:
            enc.to(memory_format=FORMATS[layout])
        step(layout, "bf16")
        with profile(activities=[ProfilerActivity.CPU]) as prof:
            step(layout, "bf16")
        rows = sorted(prof.key_averages(), key=lambda e: -e.self_cpu_time_total)[:6]
        print(f"  {layout}, bf16, most time: " + ", ".join(f"{e.key.removeprefix('aten::')} {e.self_cpu_time_total / 1e3:.0f} ms"
                                                           for e in rows))


if __name__ == "__main__":
    main()
