"""Where a rendered observation's time goes: one 84 px frame, split into its MuJoCo calls.

    python benchmarks/bench_render.py            # Lift, agentview, 200 frames per measurement
    python benchmarks/bench_render.py --quick    # 20 frames

With dp_lab's fast render settings (no shadows, reflections or multisampling), it times
``mjv_updateScene``, ``mjr_render`` and ``mjr_readPixels`` through robosuite's own offscreen
context, then ``mjr_render`` with one visual geom group shown at a time, which tells geometry cost
from fixed cost. It prints the GL renderer too (headless, Mesa's llvmpipe). Only for reading: the
images of ``states-to-obs`` and of rollouts are robosuite's, unchanged. Timings on a shared 2-core
machine are noisy: run it on a quiet one.
"""

from __future__ import annotations

import argparse
import os
import time


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--task", default="Lift")
    ap.add_argument("--camera", default="agentview")
    args = ap.parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")
    import mujoco
    import numpy as np

    from dp_lab.sim.envs import make_env

    n = 20 if args.quick else 200
    env = make_env(args.task, camera_names=(args.camera,), camera_size=84)
    env.reset()
    sim = env.sim
    sim.render(camera_name=args.camera, height=84, width=84)   # makes robosuite's offscreen context
    ctx = sim._render_context_offscreen
    m, d = sim.model._model, sim.data._data
    ctx.cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
    ctx.cam.fixedcamid = sim.model.camera_name2id(args.camera)
    rect = mujoco.MjrRect(0, 0, 84, 84)
    rgb = np.empty((84, 84, 3), np.uint8)

    def frame() -> tuple[float, float, float]:
        t0 = time.perf_counter()
        mujoco.mjv_updateScene(m, d, ctx.vopt, ctx.pert, ctx.cam, mujoco.mjtCatBit.mjCAT_ALL, ctx.scn)
        t1 = time.perf_counter()
        mujoco.mjr_render(rect, ctx.scn, ctx.con)
        t2 = time.perf_counter()
        mujoco.mjr_readPixels(rgb, None, rect, ctx.con)
        return t1 - t0, t2 - t1, time.perf_counter() - t2

    def mean_ms(k: int) -> np.ndarray:
        for _ in range(5):
            frame()
        return 1e3 * np.mean([frame() for _ in range(k)], axis=0)

    from OpenGL import GL
    print(f"{args.task}, {args.camera}, 84 px, fast render settings; GL: {GL.glGetString(GL.GL_RENDERER).decode()}")
    update, render, read = mean_ms(n)
    print(f"  per frame: mjv_updateScene {update:.2f} ms, mjr_render {render:.2f} ms, mjr_readPixels {read:.2f} ms "
          f"({ctx.scn.ngeom} geoms in the scene; the model's meshes have {int(m.mesh_facenum.sum()):,} faces)")
    shown = np.array(ctx.vopt.geomgroup)
    for group in np.flatnonzero(shown):
        ctx.vopt.geomgroup[:] = 0
        ctx.vopt.geomgroup[group] = 1
        render_g = mean_ms(n // 2)[1]
        print(f"  geom group {group} alone: mjr_render {render_g:.2f} ms ({ctx.scn.ngeom} geoms)")
    ctx.vopt.geomgroup[:] = 0
    print(f"  no geom group: mjr_render {mean_ms(n // 2)[1]:.2f} ms (what a frame costs without geometry)")
    ctx.vopt.geomgroup[:] = shown
    env.close()


if __name__ == "__main__":
    main()
