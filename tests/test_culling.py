"""dp_lab.sim.culling: the frames a camera renders without the geoms it cannot see are robosuite's,
byte for byte, and culling really leaves geoms out."""

import os

import numpy as np
import pytest

from dp_lab.sim.culling import outside_view
from dp_lab.sim.envs import make_env, reset_seeded
from dp_lab.sim.tasks import TASKS

needs_gl = pytest.mark.skipif(
    os.environ.get("MUJOCO_GL", "").lower() in ("disable", "disabled", "off", "false", "0"),
    reason="rendering switched off (MUJOCO_GL=disable); run with MUJOCO_GL=egl")

SCENE = """
<mujoco>
  <worldbody>
    <geom name="floor" type="plane" size="5 5 0.1" pos="0 0 -3"/>
    <camera name="eye" pos="0 0 0" xyaxes="1 0 0 0 1 0" fovy="90"/>
    <geom name="ahead" type="sphere" size="0.2" pos="0 0 -2"/>
    <geom name="behind" type="sphere" size="0.2" pos="0 0 2"/>
    <geom name="far_left" type="sphere" size="0.2" pos="-3 0 -1"/>
    <geom name="on_the_edge" type="sphere" size="0.2" pos="1.1 0 -1"/>
    <geom name="above" type="box" size="0.1 0.1 0.1" pos="0 2.5 -1"/>
  </worldbody>
</mujoco>
"""


def test_outside_view_culls_only_geoms_wholly_out_of_the_pyramid():
    import mujoco

    model = mujoco.MjModel.from_xml_string(SCENE)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    cam = model.camera("eye").id
    culled = {model.geom(int(g)).name for g in outside_view(model, data, cam, aspect=1.0)}
    assert culled == {"behind", "far_left", "above"}   # the floor plane is unbounded: never culled
    # a wider viewport widens the pyramid sideways only: x = -3 at depth 1 is inside at aspect 4
    culled = {model.geom(int(g)).name for g in outside_view(model, data, cam, aspect=4.0)}
    assert culled == {"behind", "above"}


@needs_gl
@pytest.mark.parametrize("task", [n for n, t in TASKS.items() if t.make_env is None])   # MuJoCo's renders
def test_culled_frames_equal_robosuites_byte_for_byte(task):
    t = TASKS[task]
    env = make_env(task, camera_names=t.cameras, camera_size=84)
    try:
        ctx = env.sim._render_context_offscreen
        assert ctx._dp_lab_culling
        model, data = env.sim.model._model, env.sim.data._data
        rng = np.random.default_rng(0)
        n_culled = {cam: 0 for cam in t.cameras}
        for seed in (0, 1):
            reset_seeded(env, seed)
            for step in range(8):
                env.step(rng.uniform(-1, 1, env.action_dim))
                for cam in t.cameras:
                    cam_id = model.camera(cam).id
                    for width, height in ((84, 84), (96, 64)):
                        ctx.render(width, height, camera_id=cam_id)
                        culled = ctx.read_pixels(width, height)
                        ctx._dp_lab_plain_render(width, height, camera_id=cam_id)
                        plain = ctx.read_pixels(width, height)
                        assert np.array_equal(culled, plain), (task, cam, seed, step, width, height)
                    n_culled[cam] += len(outside_view(model, data, cam_id, 1.0))
        assert all(n > 0 for n in n_culled.values()), n_culled   # it does leave geoms out
        obs = env._get_observations(force_update=True)
        assert all(obs[f"{cam}_image"].std() > 0 for cam in t.cameras)
    finally:
        env.close()
