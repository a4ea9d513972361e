"""Making robosuite environments: the env, fast render settings, seeded resets, observations.

robosuite and MuJoCo are imported inside the functions that need them, so importing this module is
cheap; importing it picks a headless GL backend and quiets robosuite's logger (:mod:`.setup`).

Episode seeds. Episode ``seed`` is the same episode everywhere: :func:`reset_seeded` reseeds the
generator robosuite draws cube placement and robot init noise from. Training demos use seeds from
``TRAIN_SEEDS_START`` and evaluation uses ``eval_seed(i)``, so the two never overlap::

    0 ............ 999_999 | 1_000_000 ...... 1_999_999 | 2_000_000 ..............
    train_seed(i)          | eval_seed(i)               | the studies' (dp_lab.studies)

Where robosuite 1.5.2 keeps things (read from its source):

- ``env.rng``: a ``np.random.Generator`` made once in ``MujocoEnv.__init__`` from ``seed=``; the
  global ``np.random.seed`` never reaches it. ``Robot.reset(rng=env.rng)`` draws the joint init
  noise (Panda: gaussian, 0.02 rad) from it, and Lift's cube size is drawn from it when the model
  is built (so the build seed matters too: :func:`make_env` passes ``seed=0``).
- ``env.placement_initializer.rng``: the placement sampler keeps its *own reference* to the
  generator it was built with. Assigning a new ``env.rng`` would not reach it, so we reseed the
  generators in place.
- ``env.sim._render_context_offscreen``: the ``MjRenderContextOffscreen`` (``utils/binding_utils.py``)
  with the ``MjvScene`` (``.scn``, whose ``flags`` hold shadows and reflections) and the
  ``MjrContext`` (``.con``, whose offscreen buffer was made with ``model.vis.quality.offsamples``).
  It is created on the first reset and again whenever the sim is rebuilt (hard reset,
  ``reset_from_xml_string``), which drops the fast render settings.
"""

from __future__ import annotations

import re

import numpy as np

from .render import apply_render_settings, without_multisampling
from .seeding import reset_seeded
from .setup import absolute_controller_config, check_make_args, gl_error, import_robosuite, is_gl_failure

__all__ = ["TRAIN_SEEDS_START", "EVAL_SEEDS_START", "train_seed", "eval_seed", "make_env",
           "reset_seeded", "reset_from_xml", "camera_names_of",
           "format_obs"]

TRAIN_SEEDS_START = 0
EVAL_SEEDS_START = 1_000_000


# ---------------------------------------------------------------------------------------------------
# Seeds
# ---------------------------------------------------------------------------------------------------

def train_seed(i: int) -> int:
    """Seed of training demo ``i`` (0-based)."""
    if not 0 <= i < EVAL_SEEDS_START - TRAIN_SEEDS_START:
        raise ValueError(f"train_seed({i}): i must be in [0, {EVAL_SEEDS_START - TRAIN_SEEDS_START}) so "
                         f"training seeds stay below EVAL_SEEDS_START={EVAL_SEEDS_START}.")
    return TRAIN_SEEDS_START + i


def eval_seed(i: int) -> int:
    """Seed of evaluation episode ``i`` (0-based); never a training seed."""
    if i < 0:
        raise ValueError(f"eval_seed({i}): i must be >= 0.")
    return EVAL_SEEDS_START + i


# ---------------------------------------------------------------------------------------------------
# Making envs
# ---------------------------------------------------------------------------------------------------

def make_env(task: str, robot: str = "Panda", camera_names=(), camera_size: int = 84, control_freq: int | None = None,
             horizon: int | None = None, fast_render: bool = True, action_space: str = "delta", **kwargs):
    """Build a robosuite env the way the whole course uses it.

    Args:
        task: a robosuite env name, or a task of :data:`dp_lab.sim.tasks.TASKS` with its own factory
            (``"PushT"``: the arguments it has no use for, such as ``robot``, are ignored there).
        robot: a robosuite robot name.
        camera_names: cameras to render into the observations as ``<name>_image``, (H, W, 3) uint8 with
            H = W = ``camera_size``. Empty (the default) means no renderer at all: fastest.
        control_freq: policy steps per second (Hz), each ``env.step`` 1/control_freq s; default the task's (20; Push-T 10).
        horizon: robosuite's episode horizon; ``None`` keeps robosuite's default. ``ignore_done=True``,
            so it never ends an episode by itself: the caller decides how many steps to run.
        fast_render: apply :func:`~dp_lab.sim.render.apply_render_settings` (no shadows, reflections or multisampling).
        action_space: ``"delta"`` (the default controller) or ``"absolute"``: its arm takes OSC goals,
            (7,) = [x, y, z, axis-angle (3), gripper] in the base frame (:mod:`dp_lab.sim.absolute`).
        **kwargs: passed to ``robosuite.make`` and override the choices below (e.g. ``seed=`` for the
            build seed, ``controller_configs=``).

    The controller is robosuite 1.5's default for the robot (BASIC composite; Panda: OSC_POSE delta,
    action (7,) = [dx, dy, dz, dax, day, daz, gripper] in [-1, 1], gripper -1 open / +1 close).
    ``robot="MyCobot"`` (dp_lab's myCobot 280, :mod:`dp_lab.robots.mycobot`) takes the same action;
    its default is :func:`~dp_lab.sim.setup.default_controller_config`, and a controller config for a number of arm
    joints other than its 6 raises ValueError.
    ``hard_reset=False``: a hard reset rebuilds the model and render context (~2 s a reset), a soft
    one takes milliseconds. ``seed=0`` by default, so what robosuite draws while building (Lift's cube
    size) is the same in every process; per-episode randomness comes from :func:`reset_seeded`.

    Raises:
        ValueError: unknown task, robot or camera (the message lists the valid ones).
        RuntimeError: wrong mujoco/robosuite versions, or no working OpenGL for camera rendering.
    """
    camera_names = (camera_names,) if isinstance(camera_names, str) else tuple(camera_names)
    from .tasks import TASKS
    spec = TASKS.get(task)
    if spec is not None and spec.make_env is not None:   # a task that is not a robosuite env (Push-T) makes its own
        return spec.make_env(robot=robot, camera_names=camera_names, camera_size=camera_size, control_freq=control_freq,
                             action_space=action_space, **kwargs)
    control_freq = _check_make_env(camera_size, control_freq, action_space, kwargs, getattr(spec, "control_freq", 20))
    if action_space == "absolute":
        kwargs["controller_configs"] = absolute_controller_config(robot)

    suite = import_robosuite()
    from robosuite.environments.base import REGISTERED_ENVS
    from robosuite.robots import ROBOT_CLASS_MAPPING

    if task not in REGISTERED_ENVS:
        raise ValueError(f"make_env: unknown task {task!r}. robosuite {suite.__version__} has: "
                         f"{', '.join(sorted(REGISTERED_ENVS))}. dp_lab's experts cover Lift and Stack.")
    if robot not in ROBOT_CLASS_MAPPING:
        raise ValueError(f"make_env: unknown robot {robot!r}. Registered robots: "
                         f"{', '.join(sorted(ROBOT_CLASS_MAPPING))}.")

    use_cameras = bool(camera_names)
    args = dict(robots=robot, has_renderer=False, has_offscreen_renderer=use_cameras, use_camera_obs=use_cameras,
                camera_names=list(camera_names), camera_heights=camera_size, camera_widths=camera_size,
                hard_reset=False, control_freq=control_freq, reward_shaping=False, ignore_done=True, seed=0)
    if horizon is not None:
        args["horizon"] = horizon
    args.update(kwargs)

    check_make_args(task, {k: v for k, v in args.items() if k != "robots"})   # robosuite's own errors are tracebacks
    try:
        env = suite.make(task, **args)
    except ValueError as exc:
        bad = _unknown_camera(exc, camera_names)
        if bad is None:
            raise
        known = camera_names_of(task, robot)
        raise ValueError(f"make_env: camera {bad!r} is not in the {task} model with robot {robot}. "
                         f"Its cameras: {', '.join(known)}.") from None
    except Exception as exc:  # noqa: BLE001 - re-raised below, with a fix when it is GL
        if args["has_offscreen_renderer"] and is_gl_failure(exc):
            raise gl_error(exc, f"make_env({task!r}, camera_names={camera_names})") from exc
        raise

    env._dp_lab_fast_render = bool(fast_render)
    if fast_render:
        apply_render_settings(env)
    return env


def _check_make_env(camera_size, control_freq, action_space: str, kwargs: dict, default_freq: int = 20) -> int:
    """The arguments checked, one line each; returns the control rate (``default_freq`` where None)."""
    control_freq = default_freq if control_freq is None else control_freq
    if not isinstance(camera_size, (int, np.integer)) or camera_size <= 0:
        raise ValueError(f"make_env: camera_size must be a positive int (pixels), got {camera_size!r}.")
    if control_freq <= 0:
        raise ValueError(f"make_env: control_freq must be > 0 Hz, got {control_freq!r}.")
    if action_space not in ("delta", "absolute"):
        raise ValueError(f"make_env: action_space must be 'delta' or 'absolute', got {action_space!r}.")
    if action_space == "absolute" and "controller_configs" in kwargs:
        raise ValueError("make_env: pass action_space='absolute' or controller_configs=, not both.")
    return control_freq


def _unknown_camera(exc: ValueError, camera_names: tuple) -> str | None:
    """The camera behind robosuite's "Current sensor for observable <cam>_image is invalid." or None."""
    m = re.search(r"observable (.+)_(image|depth|segmentation\w*) is invalid", str(exc))
    if m is None:
        return None
    return next((c for c in camera_names if m.group(1) == c), m.group(1))


def camera_names_of(task: str, robot: str = "Panda") -> tuple[str, ...]:
    """Camera names in the ``task`` model with ``robot`` (builds a camera-less env, ~1-2 s)."""
    env = make_env(task, robot=robot)
    try:
        model = env.sim.model._model
        import mujoco
        return tuple(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(model.ncam))
    finally:
        env.close()


# ---------------------------------------------------------------------------------------------------
# Resets
# ---------------------------------------------------------------------------------------------------

def reset_from_xml(env, xml_string: str) -> dict:
    """``env.reset_from_xml_string`` (which rebuilds the sim and render context), then re-apply render
    settings; returns fresh observations (robosuite's own call returns None)."""
    if getattr(env, "_dp_lab_fast_render", False) and env.has_offscreen_renderer:
        xml_string = without_multisampling(xml_string)
    env.reset_from_xml_string(xml_string)
    if getattr(env, "_dp_lab_fast_render", False):
        apply_render_settings(env)
    return env._get_observations(force_update=True)


# ---------------------------------------------------------------------------------------------------
# Observations
# ---------------------------------------------------------------------------------------------------

def format_obs(raw: dict) -> dict[str, np.ndarray]:
    """robosuite's observation dict as the course stores it (datasets) and feeds it (rollouts).

    * ``<camera>_image`` (H, W, 3) uint8, flipped upright (robosuite renders OpenGL-style, bottom row first);
    * robosuite's concatenations (``*-state``) dropped, their parts kept; ``object-state`` also as
      ``object``, robomimic's name for it;
    * everything else as it is.

    One function for both paths, so a policy sees at evaluation exactly what it trained on.
    """
    out = {}
    for k, v in raw.items():
        if k.endswith("-state"):
            continue
        out[k] = np.array(v[::-1]) if k.endswith("_image") else np.array(v)
    if "object-state" in raw:
        out["object"] = np.array(raw["object-state"])
    return out
