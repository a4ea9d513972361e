"""The camera a rollout video is filmed from, apart from the cameras the policy sees.

A policy's cameras render into its observations at the size it trained on (84 px). A video is for a
person, so it is filmed from its own view, larger (``VIDEO_SIZE``, 256 px), and only in the episodes
that are filmed: each filmed step renders one more frame. Under Mesa's software EGL on a shared
2-core machine a 256 px overview frame took 1.8-1.9x as long as an 84 px policy frame (which takes
about 11.5 ms on an idle one), and 1.7x the 128 px agentview frame dp_lab filmed before.

The default view, ``"overview"`` (:data:`OVERVIEW`), is a MuJoCo *free* camera placed for the robot
(:data:`VIEWS`): three-quarters from the front, a little above the table, close enough that the Lift
cube is about 15 px wide (Panda; 28 px with the myCobot) and the gripper's fingers show. None of
robosuite's own cameras does that for both robots: ``frontview`` sees the whole table from 1.6 m (the
cube is a few pixels), ``agentview`` looks down over the robot's shoulder (the hand hides the cube
once it grasps), and ``sideview`` leaves the myCobot a small figure in a corner. Any camera in the
model can still be named instead (``video_camera="agentview"``), or a :class:`FreeView` of your own
passed.

How the free camera renders, in robosuite 1.5.2's terms: ``env.sim._render_context_offscreen`` is
one ``MjRenderContextOffscreen``; its ``cam`` is an ``MjvCamera``, and ``render(w, h, camera_id=-1)``
draws from it as a free camera (``lookat``, ``distance``, ``azimuth``, ``elevation``). The
observation cameras set ``camera_id`` to their own fixed camera on every render, so the two never
mix. The offscreen buffer is 640x480 already (robosuite's default), so a 256 px frame needs no
reallocation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["VIDEO_SIZE", "OVERVIEW", "FreeView", "VIEWS", "resolve_view", "render_view"]

VIDEO_SIZE = 256     # px, square: what evaluate and run_rollout film at by default
OVERVIEW = "overview"  # the view name that means VIEWS[robot]


@dataclass(frozen=True)
class FreeView:
    """A free camera that looks at ``lookat``.

    Attributes:
        lookat: (x, y, z) world point at the centre of the picture, m.
        distance: from the camera to ``lookat``, m.
        azimuth: degrees around the vertical; 180 looks along -x, back at the robot from in front of it.
        elevation: degrees; negative looks down.
    """

    lookat: tuple[float, float, float]
    distance: float
    azimuth: float = 150.0
    elevation: float = -20.0

    def __post_init__(self):
        if len(self.lookat) != 3 or not np.all(np.isfinite(self.lookat)):
            raise ValueError(f"FreeView: lookat must be three finite numbers (x, y, z in m), got {self.lookat!r}.")
        if not self.distance > 0:
            raise ValueError(f"FreeView: distance must be > 0 m, got {self.distance!r}.")


# Placed by eye on Lift and Stack renders. robosuite's table top is at z = 0.8 m, the cube starts near
# (0, 0); the Panda stands 0.56 m behind it, the myCobot 0.2 m behind it on the table.
VIEWS = {
    "Panda": FreeView(lookat=(-0.1, 0.0, 0.92), distance=1.05),
    "MyCobot": FreeView(lookat=(-0.08, 0.0, 0.88), distance=0.6, azimuth=145.0, elevation=-25.0),
}


def resolve_view(env, camera, size: int, where: str = "run_rollout"):
    """``camera`` checked against ``env``: a model camera's name, or a :class:`FreeView`.

    ``"overview"`` becomes ``VIEWS[robot]`` (the Panda's view for a robot not in VIEWS). Raises
    ValueError for a bad size or an unknown camera name, RuntimeError if ``env`` renders nothing.
    """
    if not isinstance(size, (int, np.integer)) or size <= 0:
        raise ValueError(f"{where}: video_size must be a positive int (pixels), got {size!r}.")
    if hasattr(env, "render_view"):   # a task that films itself (Push-T's one view of the table)
        return env.render_view
    if not getattr(env, "has_offscreen_renderer", False) or env.sim._render_context_offscreen is None:
        raise RuntimeError(f"{where}: video_camera={camera!r} needs an env with an offscreen renderer; this "
                           f"one renders nothing. Make it with make_env(task, camera_names=(...)) or "
                           f"make_env(task, has_offscreen_renderer=True).")
    if isinstance(camera, FreeView):
        return camera
    model = env.sim.model
    names = [model.camera_id2name(i) for i in range(model.ncam)]
    if camera in names:
        return camera
    if camera == OVERVIEW:
        return VIEWS.get(env.robots[0].name, VIEWS["Panda"])
    raise ValueError(f"{where}: video_camera {camera!r} is not in this model; its cameras: {', '.join(names)}, "
                     f"or {OVERVIEW!r} (dp_lab's view of arm and cube), or a dp_lab.sim.video_camera.FreeView.")


def render_view(env, view, size: int) -> np.ndarray:
    """(size, size, 3) uint8, upright, from ``view`` (from :func:`resolve_view`)."""
    if callable(view):
        return view(size)
    if isinstance(view, str):
        return np.ascontiguousarray(env.sim.render(width=size, height=size, camera_name=view)[::-1])
    from robosuite.utils import binding_utils

    ctx = env.sim._render_context_offscreen
    with binding_utils._MjSim_render_lock:  # as robosuite's own MjSim.render
        ctx.cam.lookat[:] = view.lookat
        ctx.cam.distance, ctx.cam.azimuth, ctx.cam.elevation = view.distance, view.azimuth, view.elevation
        ctx.render(width=size, height=size, camera_id=-1)
        rgb = ctx.read_pixels(size, size)
    return np.ascontiguousarray(rgb[::-1])
