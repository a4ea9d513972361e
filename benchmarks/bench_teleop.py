"""Teleop latency: from a key going down in the browser to the frame that shows its effect, and what a
notebook's comm channel carries.

    python benchmarks/bench_teleop.py                  # 84, 128 and 256 px, 20 presses each, and the comm channel
    python benchmarks/bench_teleop.py --presses 5      # quicker

1. **Key to frame.** In the system's Chromium, headless, through playwright: ``python -m dp_lab
   teleop``'s page (the widget's own front end over a WebSocket), and the widget itself in a
   notebook in JupyterLab (over the kernel's comm channel and the server). Each press goes from rest (nothing held) and is
   timed in the page, from the keydown to the moment the first frame rendered *after* an env step
   with that key applied is decoded in the page (``window.dpTeleop.latencies``). That includes
   waiting for the env thread, one env step with its camera render, the JPEG, the WebSocket and the
   decode, all on one machine. The session also reports its step (physics + render) and JPEG times.
2. **The comm channel.** A Jupyter kernel (jupyter_client, as a notebook server runs one) opens a comm
   and sends frames of each size's JPEG bytes as fast as it can; the client times their arrival on
   the iopub channel. This is the kernel-to-server leg of a notebook widget's path, local, without
   the server's WebSocket to the browser. On Colab that path crosses the internet: add a round trip.

A target was set: <= 100 ms key to frame at 128 px on a 2-core CPU. Timings vary with what else
runs; measure on a quiet machine and compare sizes within one run.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path


def chromium() -> str:
    from dp_lab.runtime import find_chromium

    exe = find_chromium()
    if exe is None:
        raise SystemExit("no Chromium found: apt-get install chromium (or set DP_LAB_CHROMIUM)")
    return exe


def presses_timed(page, presses: int) -> dict:
    """Press W and S in turn from rest, ``presses`` times, in a page showing the teleop view."""
    page.wait_for_function("window.dpTeleop && window.dpTeleop.frames > 0", timeout=90000)
    page.click(".dp-teleop-stage")
    page.keyboard.down("s")                        # one untimed press first: the first frames warm things up
    page.wait_for_timeout(300)
    page.keyboard.up("s")
    page.wait_for_timeout(500)
    page.evaluate("window.dpTeleop.latencies.length = 0")
    steps, encode, sizes = [], [], []
    for i in range(presses):
        key = "w" if i % 2 == 0 else "s"           # back and forth, so the arm stays in reach
        page.keyboard.down(key)
        page.wait_for_timeout(300)
        page.keyboard.up(key)
        page.wait_for_timeout(500)                 # the settle steps end; the next press starts from rest
        s = page.evaluate("window.dpTeleop.status")
        steps.append(s["step_ms"]), encode.append(s["encode_ms"]), sizes.append(s["frame_bytes"])
    lat = page.evaluate("window.dpTeleop.latencies")
    if len(lat) < presses:
        raise RuntimeError(f"only {len(lat)} of {presses} presses were timed")
    return {"presses": len(lat), "median_ms": statistics.median(lat), "p90_ms": statistics.quantiles(lat, n=10, method="inclusive")[-1],
            "max_ms": max(lat), "step_ms": statistics.median(steps), "encode_ms": statistics.median(encode),
            "frame_bytes": int(statistics.median(sizes))}


def on_the_page(size: int, presses: int, browser, work: Path) -> dict:
    from dp_lab.teleop.server import TeleopServer

    srv = TeleopServer(port=0, task="Lift", out=work / f"page_{size}.hdf5", size=size)
    try:
        page = browser.new_page()
        page.goto(srv.url)
        r = presses_timed(page, presses)
        page.close()
    finally:
        srv.close()
    return {"size": size, "via": "page (WebSocket)", **r}


def in_jupyterlab(size: int, presses: int, browser, work: Path, base: str) -> dict:
    from jupyter_server import notebook_url, run_first_cell

    name = f"bench_{size}.ipynb"
    cell = (f"from dp_lab.teleop import TeleopWidget\nw = TeleopWidget(out={str(work / f'lab_{size}.hdf5')!r}, "
            f"size={size})\nw")
    (work / name).write_text(json.dumps({"cells": [{"cell_type": "code", "execution_count": None, "id": "w",
                                                    "metadata": {}, "outputs": [], "source": cell}],
                                         "metadata": {"kernelspec": {"name": "python3", "display_name": "Python 3",
                                                                     "language": "python"}},
                                         "nbformat": 4, "nbformat_minor": 5}))
    page = browser.new_page()
    page.goto(notebook_url(base, "lab", name))
    run_first_cell(page, base, name)
    r = presses_timed(page, presses)
    page.close()
    return {"size": size, "via": "JupyterLab (comm)", **r}


KERNEL_SENDER = """
import time
from comm import create_comm
c = create_comm(target_name="dp_lab_bench")
payload = b"\\xff" * {n_bytes}
for i in range({n}):
    c.send({{"i": i}}, buffers=[payload])
c.close()
"""


def comm_channel(n_bytes: int, n: int = 300) -> dict:
    """Frames of ``n_bytes`` from a kernel's comm to a client: frames/s and MB/s on arrival."""
    from jupyter_client.manager import start_new_kernel

    km, kc = start_new_kernel(kernel_name="python3")
    try:
        kc.execute_interactive("pass", timeout=60)
        msg_id = kc.execute(KERNEL_SENDER.format(n_bytes=n_bytes, n=n))
        times = []
        while True:
            msg = kc.get_iopub_msg(timeout=60)
            kind = msg["msg_type"]
            if kind == "comm_msg":
                times.append(time.perf_counter())
            elif kind == "error":
                raise RuntimeError(msg["content"]["evalue"])
            elif kind == "status" and msg["parent_header"].get("msg_id") == msg_id \
                    and msg["content"]["execution_state"] == "idle":
                break
    finally:
        kc.stop_channels()
        km.shutdown_kernel(now=True)
    dt = times[-1] - times[0]
    rate = (len(times) - 1) / dt
    return {"frame_bytes": n_bytes, "frames": len(times), "frames_per_s": rate, "MB_per_s": rate * n_bytes / 1e6}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[84, 128, 256])
    ap.add_argument("--presses", type=int, default=20)
    ap.add_argument("--json", type=Path, default=None, help="also write the results here")
    a = ap.parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")
    from playwright.sync_api import sync_playwright

    results = {"cpus": os.cpu_count(), "key_to_frame": [], "comm": []}
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
    from jupyter_server import jupyter_server

    def say(r):
        results["key_to_frame"].append(r)
        print(f"{r['size']:4d} px  {r['via']:18s} key to frame: median {r['median_ms']:5.1f} ms, p90 "
              f"{r['p90_ms']:5.1f} ms, max {r['max_ms']:5.1f} ms over {r['presses']} presses | server: env step "
              f"+ render {r['step_ms']:.1f} ms, JPEG {r['encode_ms']:.1f} ms, {r['frame_bytes'] / 1000:.1f} kB a frame",
              flush=True)

    with tempfile.TemporaryDirectory() as work, sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium(), args=["--no-sandbox"] if os.geteuid() == 0 else [])
        for size in a.sizes:
            say(on_the_page(size, a.presses, browser, Path(work)))
        for size in a.sizes:
            with jupyter_server("lab", Path(work)) as base:    # a fresh Lab each, with one notebook open
                say(in_jupyterlab(size, a.presses, browser, Path(work), base))
        browser.close()
    for r in results["key_to_frame"][:len(a.sizes)]:
        c = comm_channel(r["frame_bytes"])
        c["size"] = r["size"]
        results["comm"].append(c)
        print(f"{r['size']:4d} px  comm channel (kernel -> client, local): {c['frames_per_s']:6.0f} frames/s, "
              f"{c['MB_per_s']:5.1f} MB/s, for frames of {c['frame_bytes'] / 1000:.1f} kB (20 Hz needs "
              f"{20 * c['frame_bytes'] / 1e6:.2f} MB/s)", flush=True)
    if a.json:
        a.json.write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
