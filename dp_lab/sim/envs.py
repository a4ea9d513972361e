"""Making robosuite environments: version and EGL checks, fast render settings, seeded resets.

robosuite and MuJoCo are imported inside the functions that need them, so importing this module is
cheap. Importing it does two things. On a Linux machine with no display and no ``MUJOCO_GL`` set, it
picks the headless GL backend that works here, EGL (GPU or Mesa) or else OSMesa (CPU), sets
``MUJOCO_GL`` to it and says so in one line (see :func:`configure_gl`), because MuJoCo picks its GL
backend when it is first imported. Child processes inherit the choice. And it puts a filter on
robosuite's logger that drops the handful of messages robosuite prints on every import and every
``make`` and that ask nothing of a dp_lab user (see :mod:`dp_lab.sim.quiet`); other robosuite
warnings still show.

Episode seeds. Episode ``seed`` is the same episode everywhere: :func:`reset_seeded` reseeds the
generator robosuite draws cube placement and robot init noise from. Training demos use seeds from
``TRAIN_SEEDS_START`` and evaluation uses ``eval_seed(i)``, so the two never overlap::

    0 ............ 999_999 | 1_000_000 ..............
    train_seed(i)          | eval_seed(i)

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

import importlib.metadata
import os
import re
import subprocess
import sys
import traceback

import numpy as np

from .quiet import import_wrappers_quietly, quiet_robosuite

__all__ = ["TRAIN_SEEDS_START", "EVAL_SEEDS_START", "train_seed", "eval_seed", "version_problem",
           "check_versions", "configure_gl", "make_env", "default_controller_config", "apply_render_settings",
           "reset_seeded", "reset_from_xml", "without_multisampling", "camera_names_of", "format_obs"]

TRAIN_SEEDS_START = 0
EVAL_SEEDS_START = 1_000_000

_MUJOCO_FIX = "pip install mujoco==3.3.7"
_ROBOSUITE_FIX = "pip install robosuite==1.5.2"
_GL_FIX = ("Install EGL and Mesa (Debian/Ubuntu: `apt-get install libegl1 libgl1`), or set MUJOCO_GL=egl "
           "(GPU or Mesa EGL) or MUJOCO_GL=osmesa (CPU; needs libosmesa6) before Python starts.")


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
# Versions and GL
# ---------------------------------------------------------------------------------------------------

def _major_minor(version: str) -> tuple[int, int] | None:
    m = re.match(r"\s*(\d+)\.(\d+)", version)
    return (int(m.group(1)), int(m.group(2))) if m else None


def version_problem(mujoco_version: str, robosuite_version: str) -> str | None:
    """What is wrong with this mujoco / robosuite pair, with the fix; ``None`` if it is fine.

    Versions compare as numbers, so ``"3.14.0"`` is newer than ``"3.4"``.
    """
    problems = []
    mj = _major_minor(mujoco_version)
    if mj is None or mj != (3, 3):
        if mj is not None and mj > (3, 3):
            problems.append(
                f"mujoco {mujoco_version} is too new for robosuite 1.5.2: suite.make fails with an "
                f"AssertionError in binding_utils.get_joint_qpos_addr on mujoco >= 3.4. Fix: {_MUJOCO_FIX}")
        else:
            problems.append(f"mujoco {mujoco_version} is not 3.3.x, the series robosuite 1.5.2 works with. "
                            f"Fix: {_MUJOCO_FIX}")
    if _major_minor(robosuite_version) != (1, 5):
        problems.append(f"robosuite {robosuite_version} is not 1.5.x; dp_lab is written against robosuite "
                        f"1.5.2 (its BASIC composite controller and env.rng seeding). Fix: {_ROBOSUITE_FIX}")
    return " ".join(problems) if problems else None


def check_versions() -> None:
    """Raise RuntimeError, with the pip command that fixes it, if mujoco/robosuite are not 3.3.x/1.5.x.

    Reads package metadata only, so it is safe to call before importing either package.
    """
    versions = {}
    for name, fix in (("mujoco", _MUJOCO_FIX), ("robosuite", _ROBOSUITE_FIX)):
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            raise RuntimeError(f"{name} is not installed. Fix: {fix}") from None
    problem = version_problem(versions["mujoco"], versions["robosuite"])
    if problem:
        raise RuntimeError(problem)


HEADLESS_GL = ("egl", "osmesa")   # tried in this order where there is no display


def gl_works(backend: str) -> bool:
    """Whether MuJoCo can make an offscreen GL context with ``backend``, tried in a fresh process."""
    code = "import mujoco; c = mujoco.GLContext(8, 8); c.make_current(); c.free()"
    env = {**os.environ, "MUJOCO_GL": backend, "PYOPENGL_PLATFORM": backend}
    try:
        return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, timeout=120).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        return False


def configure_gl(environ=os.environ, probe=gl_works, say=lambda msg: print(msg, file=sys.stderr)) -> str | None:
    """On headless Linux with ``MUJOCO_GL`` unset, choose the first of HEADLESS_GL that works and say which.

    Returns the ``MUJOCO_GL`` in effect. Must run before mujoco is first imported (MuJoCo and robosuite
    read the variable at import). An explicit ``MUJOCO_GL`` (egl, osmesa, glfw, ...) is always left
    alone. If none works, EGL is set, so the first render fails with the fix (:data:`_GL_FIX`).
    """
    if "MUJOCO_GL" not in environ and not environ.get("DISPLAY") and sys.platform.startswith("linux"):
        chosen = next((b for b in HEADLESS_GL if probe(b)), None)
        environ["MUJOCO_GL"] = chosen or "egl"
        environ.setdefault("PYOPENGL_PLATFORM", environ["MUJOCO_GL"])
        say(f"dp_lab: no display, so MuJoCo renders offscreen with {chosen.upper()} (MUJOCO_GL={chosen})" if chosen
            else f"dp_lab: no display, and neither EGL nor OSMesa works here; rendering will fail. {_GL_FIX}")
    return environ.get("MUJOCO_GL")


configure_gl()
quiet_robosuite()

_GL_MARKERS = ("/OpenGL/", "/mujoco/egl/", "/mujoco/osmesa/", "/mujoco/glfw/", "/mujoco/gl_context",
               "/robosuite/renderers/context/")


def _is_gl_failure(exc: BaseException) -> bool:
    """True if ``exc`` (or what caused it) was raised by GL setup code or talks about EGL/OpenGL."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        files = [f.filename.replace("\\", "/") for f in traceback.extract_tb(exc.__traceback__)]
        if any(marker in f for f in files for marker in _GL_MARKERS):
            return True
        if re.search(r"\b(EGL|OpenGL|OSMesa|GLFW|libGL|GLError|MUJOCO_GL|PYOPENGL_PLATFORM)\b", str(exc)):
            return True
        exc = exc.__cause__ or exc.__context__
    return False


def _gl_error(exc: BaseException, what: str) -> RuntimeError:
    return RuntimeError(f"{what} failed while setting up OpenGL (MUJOCO_GL={os.environ.get('MUJOCO_GL')!r}, "
                        f"PYOPENGL_PLATFORM={os.environ.get('PYOPENGL_PLATFORM')!r}): "
                        f"{type(exc).__name__}: {exc}. {_GL_FIX}")


def _import_robosuite():
    """Check versions, pick the GL backend, import robosuite quietly; GL failures become a RuntimeError."""
    check_versions()
    configure_gl()
    quiet_robosuite()
    try:
        import robosuite
        import_wrappers_quietly()
    except Exception as exc:  # noqa: BLE001 - re-raised below, with a fix when it is GL
        if _is_gl_failure(exc):
            raise _gl_error(exc, "import robosuite (which imports mujoco)") from exc
        raise
    from ..robots import register
    register()  # MyCobot; usually done already by import dp_lab (see dp_lab.robots), idempotent
    return robosuite


def default_controller_config(robot: str = "Panda") -> dict:
    """The composite controller config dp_lab uses for ``robot``: robosuite's
    ``load_composite_controller_config(robot=...)``, except for robots dp_lab adds, whose defaults
    robosuite cannot find (it looks for ``default_<robot>.json`` in its own folder only and falls back
    to a generic config): MyCobot gets ``dp_lab.robots.mycobot.load_controller_config()``."""
    _import_robosuite()
    if robot == "MyCobot":
        from ..robots.mycobot import load_controller_config
        return load_controller_config()
    from robosuite import load_composite_controller_config
    return load_composite_controller_config(robot=robot)


# ---------------------------------------------------------------------------------------------------
# Making envs
# ---------------------------------------------------------------------------------------------------

def make_env(task: str, robot: str = "Panda", camera_names=(), camera_size: int = 84, control_freq: int = 20,
             horizon: int | None = None, fast_render: bool = True, action_space: str = "delta", **kwargs):
    """Build a robosuite env the way the whole course uses it.

    Args:
        task: a robosuite env name; dp_lab's experts cover ``"Lift"`` and ``"Stack"``.
        robot: a robosuite robot name.
        camera_names: cameras to render into the observations as ``<name>_image``, (H, W, 3) uint8 with
            H = W = ``camera_size``. Empty (the default) means no renderer at all: fastest.
        control_freq: policy steps per second (Hz); each ``env.step`` advances 1/control_freq s.
        horizon: robosuite's episode horizon; ``None`` keeps robosuite's default. ``ignore_done=True``,
            so it never ends an episode by itself: the caller decides how many steps to run.
        fast_render: apply :func:`apply_render_settings` (no shadows, reflections or multisampling).
        action_space: ``"delta"`` (the default controller) or ``"absolute"``: its arm takes OSC goals,
            (7,) = [x, y, z, axis-angle (3), gripper] in the base frame (:mod:`dp_lab.sim.absolute`).
        **kwargs: passed to ``robosuite.make`` and override the choices below (e.g. ``seed=`` for the
            build seed, ``controller_configs=``).

    The controller is robosuite 1.5's default for the robot (BASIC composite; Panda: OSC_POSE delta,
    action (7,) = [dx, dy, dz, dax, day, daz, gripper] in [-1, 1], gripper -1 open / +1 close).
    ``robot="MyCobot"`` (dp_lab's myCobot 280, :mod:`dp_lab.robots.mycobot`) takes the same action;
    its default is :func:`default_controller_config`, and a controller config for a number of arm
    joints other than its 6 raises ValueError.
    ``hard_reset=False``: a hard reset rebuilds the model and render context (~2 s a reset), a soft
    one takes milliseconds. ``seed=0`` by default, so what robosuite draws while building (Lift's cube
    size) is the same in every process; per-episode randomness comes from :func:`reset_seeded`.

    Raises:
        ValueError: unknown task, robot or camera (the message lists the valid ones).
        RuntimeError: wrong mujoco/robosuite versions, or no working OpenGL for camera rendering.
    """
    if isinstance(camera_names, str):
        camera_names = (camera_names,)
    camera_names = tuple(camera_names)
    if not isinstance(camera_size, (int, np.integer)) or camera_size <= 0:
        raise ValueError(f"make_env: camera_size must be a positive int (pixels), got {camera_size!r}.")
    if control_freq <= 0:
        raise ValueError(f"make_env: control_freq must be > 0 Hz, got {control_freq!r}.")
    if action_space not in ("delta", "absolute"):
        raise ValueError(f"make_env: action_space must be 'delta' or 'absolute', got {action_space!r}.")
    if action_space == "absolute":
        if "controller_configs" in kwargs:
            raise ValueError("make_env: pass action_space='absolute' or controller_configs=, not both.")
        from .absolute import absolute_controller_config
        kwargs["controller_configs"] = absolute_controller_config(robot)

    suite = _import_robosuite()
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
        if args["has_offscreen_renderer"] and _is_gl_failure(exc):
            raise _gl_error(exc, f"make_env({task!r}, camera_names={camera_names})") from exc
        raise

    env._dp_lab_fast_render = bool(fast_render)
    if fast_render:
        apply_render_settings(env)
    return env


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
# Render settings
# ---------------------------------------------------------------------------------------------------

def apply_render_settings(env) -> bool:
    """Turn off offscreen shadows, reflections and multisampling, and cull what a camera cannot see;
    cheap and idempotent.

    Measured on Lift's agentview at 84x84 (Mesa llvmpipe EGL, 2 CPU cores, one run): 41-51 ms a
    frame with robosuite's defaults, 18-19 ms with shadows and reflections off, 11-12 ms with
    multisampling off too (3.6-4.3x). Mean absolute pixel difference 1.5/255 (0.5 from shadows and
    reflections, 1.0 from no anti-aliasing), at most 112/255 on a few edge and shadow pixels.

    The settings live on the render context, which robosuite rebuilds on every model reload
    (``reset_from_xml_string``, hard reset), so call this after each reload (:func:`reset_seeded`
    and :func:`reset_from_xml` do).

    Four switches, and where robosuite 1.5.2 keeps them:

    1. ``env.sim._render_context_offscreen.scn.flags[mjRND_SHADOW]`` = 0
    2. ``env.sim._render_context_offscreen.scn.flags[mjRND_REFLECTION]`` = 0
    3. ``model.vis.quality.offsamples`` = 0: MuJoCo reads it only when it allocates the offscreen
       buffer (``mjr_makeContext``), so if the existing ``MjrContext`` was made multisampled we
       remake it (once; afterwards ``con.offSamples == 0`` and this is a no-op).

    4. frustum culling (:mod:`dp_lab.sim.culling`): each fixed camera's frame is drawn without the
       geoms wholly outside its view, which changes no pixel once shadows and reflections are off.
       Measured on Lift's two 84 px cameras (llvmpipe, 2 cores, interleaved): 42.5 ms against 26.0 ms
       for one observation, with 80k of the 168k mesh faces culled for agentview and 102k for the
       wrist camera.

    Returns:
        True if the env has an offscreen render context (settings applied), False if it renders
        nothing (only ``offsamples`` is set, for a context made later).
    """
    import mujoco

    from .culling import install

    sim = env.sim
    sim.model._model.vis.quality.offsamples = 0
    ctx = sim._render_context_offscreen
    if ctx is None:
        return False
    ctx.scn.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
    ctx.scn.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
    if ctx.con.offSamples != 0:
        ctx.gl_ctx.make_current()
        ctx.con.free()
        ctx._set_mujoco_context_and_buffers()  # robosuite's own rebuild, as in update_offscreen_size
    install(ctx)
    return True


# ---------------------------------------------------------------------------------------------------
# Resets
# ---------------------------------------------------------------------------------------------------

def _reseed(generator: np.random.Generator, seed_seq: np.random.SeedSequence) -> None:
    """Reseed ``generator`` in place, so every object holding a reference to it sees the new stream."""
    generator.bit_generator.state = type(generator.bit_generator)(seed_seq).state


def _placement_generators(sampler):
    """Every generator a (possibly composite) placement sampler draws from."""
    if sampler is None:
        return
    if getattr(sampler, "rng", None) is not None:
        yield sampler.rng
    for child in getattr(sampler, "samplers", {}).values():
        yield from _placement_generators(child)


def reset_seeded(env, seed: int) -> dict:
    """Reset ``env`` to episode ``seed``: same seed, same cube placement and robot init noise.

    robosuite 1.5.2 draws both from ``env.rng`` (made once at build; ``np.random.seed`` does not reach
    it), and the placement sampler keeps its own reference to that generator. We reseed ``env.rng``
    in place (which the default sampler shares), and any other generator a custom sampler holds with
    a stream derived from the same seed. Fast render settings are re-applied afterwards.

    Returns:
        the observation dict from ``env.reset()``.
    """
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"reset_seeded: seed must be an int >= 0, got {seed!r}.")
    others = []
    for gen in _placement_generators(getattr(env, "placement_initializer", None)):
        if gen is not env.rng and all(gen is not g for g in others):
            others.append(gen)
    main_seq, *other_seqs = np.random.SeedSequence(int(seed)).spawn(1 + len(others))
    _reseed(env.rng, main_seq)
    for gen, sub in zip(others, other_seqs):
        _reseed(gen, sub)
    obs = env.reset()
    if getattr(env, "_dp_lab_fast_render", False) and apply_render_settings(env) and env.hard_reset:
        obs = env._get_observations(force_update=True)  # the hard reset rendered with a fresh context
    return obs


def without_multisampling(xml_string: str) -> str:
    """The MJCF with ``<visual><quality offsamples="0"/></visual>`` set.

    MuJoCo reads offsamples when the render context is made. With it set in the XML, the context that
    a reload makes is already single-sampled and :func:`apply_render_settings` need not remake it
    (making one takes about 0.6 s under Mesa's software renderer).
    """
    import xml.etree.ElementTree as ET

    root = ET.fromstring(xml_string)
    visual = root.find("visual")
    if visual is None:
        visual = ET.Element("visual")
        root.insert(0, visual)
    quality = visual.find("quality")
    if quality is None:
        quality = ET.SubElement(visual, "quality")
    quality.set("offsamples", "0")
    return ET.tostring(root, encoding="unicode")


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
