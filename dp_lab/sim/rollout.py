"""Closed-loop evaluation: run a policy in robosuite with a receding horizon, count successes, keep video.

The policy sees the last T_o observations and plans T_p actions; the first T_a of them are executed
one by one, then it plans again from the newest observations (receding horizon)::

    step t:      t-1   t  | t+1  ...  t+T_a-1 | ...  t+T_p-T_o
    obs:   [ o    o    o ]                              T_o = 3 observed (the history)
    plan:  [ a    a    a    a    ...   a      ...   a ] T_p planned    ("action_pred")
    run:             [ a    a    ...   a ]              T_a executed   ("action"), then re-plan

At the first step of an episode the history is T_o copies of the first observation, as the training
windows are padded at an episode start (``pad_before = T_o - 1``). Every observation a policy sees
goes through :func:`dp_lab.sim.envs.format_obs`, the format the datasets store.

Seeds: episode ``i`` of an evaluation is ``seed_start + i``, from ``EVAL_SEEDS_START`` (1_000_000) by
default, so evaluation never replays a training demo's cube placement (see :mod:`dp_lab.sim.envs`).

Success is robosuite's own ``env._check_success()``; an episode stops at its first success (plus a
few steps of tail when recording video) or at ``max_steps``. How far a failed episode got (Stack:
grasp, transport, place, release) is read from the simulator's contacts and geometry, not from the
policy (:mod:`dp_lab.sim.phases`; its names are importable from here too). Videos are filmed from
their own camera (:mod:`dp_lab.sim.video_camera`, 256 px), apart from the policy's 84 px cameras, and
only in the episodes that are filmed.
"""

from __future__ import annotations

import collections
import math
import time
from typing import Callable, Protocol, Sequence, runtime_checkable

import numpy as np
import torch

from ..runtime import torch_threads
from .absolute import check_action_space, to_env_action
from .envs import EVAL_SEEDS_START, format_obs, make_env, reset_seeded
from .phases import LIFT_PHASES, STACK_PHASES, PhaseTracker, StackPhaseTracker, lift_phase, stack_phase
from .tasks import TASKS
from .video_camera import OVERVIEW, VIDEO_SIZE, render_view, resolve_view

__all__ = ["Policy", "ObsHistory", "run_rollout", "evaluate", "wilson_interval", "without_videos", "stack_phase",
           "StackPhaseTracker", "STACK_PHASES", "lift_phase", "LIFT_PHASES", "PhaseTracker", "DEFAULT_MAX_STEPS",
           "camera_names_for", "camera_size_of", "action_change", "action_space"]

DEFAULT_MAX_STEPS = {name: t.max_steps for name, t in TASKS.items()}  # the task table's (Lift 200, Stack 400)
POLICY_ACTION_DIM = {"absolute": 10}   # an absolute plan's rows: [x, y, z, rotation 6D, gripper]
# what action_change measures: a delta action's six arm numbers; an absolute goal's position only (m),
# since its axis-angle part flips by 2 pi where the rotation passes pi (a down-pointing gripper does)
CHANGE_DIMS = {"delta": slice(0, 6), "absolute": slice(0, 3)}


def action_space(policy) -> str:
    """What ``policy``'s plans command: its config's ``data.action_space``; ``"delta"`` for a policy
    without one (a scripted or hand-written policy)."""
    return getattr(getattr(getattr(policy, "cfg", None), "data", None), "action_space", "delta")


@runtime_checkable
class Policy(Protocol):
    """What :func:`run_rollout` drives. ``dp_lab``'s DiffusionPolicy implements it.

    Attributes:
        n_obs_steps: T_o, observations per plan.
        n_action_steps: T_a, actions executed per plan before planning again.
        obs_keys: keys of :func:`format_obs` the policy reads, e.g. ``("robot0_eef_pos", "agentview_image")``;
            the cameras to render are the ``*_image`` keys.
    """

    n_obs_steps: int
    n_action_steps: int
    obs_keys: tuple[str, ...]

    def reset(self) -> None:
        """Forget any per-episode state; called once before each episode."""

    def predict_action(self, obs: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Plan from the observation history.

        Args:
            obs: ``obs[key]`` is (B, T_o, ...): images uint8 (B, T_o, H, W, 3), low-dim float32 (B, T_o, D).
        Returns:
            ``{"action": (B, T_a, D_a), "action_pred": (B, T_p, D_a)}``, float, unnormalized env actions.
        """


def camera_size_of(policy, default: int = 84) -> int:
    """The square image size (pixels) ``policy`` was trained on; ``default`` for a low-dim policy."""
    sizes = {policy.shapes[k][0] for k in getattr(policy.cfg.obs, "image_keys", ())}
    if len(sizes) > 1:
        raise ValueError(f"cameras of different sizes {sizes} are not supported by evaluation")
    return sizes.pop() if sizes else default


def camera_names_for(obs_keys: Sequence[str]) -> tuple[str, ...]:
    """Cameras behind the image keys: ``("agentview_image", "robot0_eef_pos")`` -> ``("agentview",)``."""
    return tuple(k[: -len("_image")] for k in obs_keys if k.endswith("_image"))


# ---------------------------------------------------------------------------------------------------
# Observation history
# ---------------------------------------------------------------------------------------------------

class ObsHistory:
    """The last T_o formatted observations, oldest first.

    >>> h = ObsHistory(2); h.reset(obs0)      # [obs0, obs0]   (padded like the training windows)
    >>> h.push(obs1)                          # [obs0, obs1]
    >>> h.stacked(("robot0_eef_pos",))["robot0_eef_pos"].shape   # (1, 2, 3)
    """

    def __init__(self, n_obs_steps: int):
        if not isinstance(n_obs_steps, (int, np.integer)) or n_obs_steps < 1:
            raise ValueError(f"ObsHistory: n_obs_steps (T_o) must be an int >= 1, got {n_obs_steps!r}.")
        self.n_obs_steps = int(n_obs_steps)
        self._obs: collections.deque = collections.deque(maxlen=self.n_obs_steps)

    def reset(self, obs: dict) -> None:
        """Start an episode: T_o copies of its first observation."""
        self._obs.clear()
        for _ in range(self.n_obs_steps):
            self._obs.append(obs)

    def push(self, obs: dict) -> None:
        """Append the newest observation; the oldest drops out."""
        if not self._obs:
            raise RuntimeError("ObsHistory.push before reset(first_obs): the history has nothing to pad with.")
        self._obs.append(obs)

    def __len__(self) -> int:
        return len(self._obs)

    def stacked(self, keys: Sequence[str]) -> dict[str, torch.Tensor]:
        """``{key: (1, T_o, ...)}``: images stay uint8, everything else becomes float32."""
        if not self._obs:
            raise RuntimeError("ObsHistory.stacked before reset(first_obs).")
        missing = [k for k in keys if k not in self._obs[-1]]
        if missing:
            raise KeyError(f"ObsHistory.stacked: the observations have no {missing}; they have "
                           f"{sorted(self._obs[-1])}. An image key needs its camera in make_env(camera_names=...).")
        out = {}
        for k in keys:
            arr = np.stack([np.asarray(o[k]) for o in self._obs])[None]
            out[k] = torch.from_numpy(arr if arr.dtype == np.uint8 else arr.astype(np.float32))
        return out


# ---------------------------------------------------------------------------------------------------
# One episode
# ---------------------------------------------------------------------------------------------------

def run_rollout(env, policy: Policy, seed: int, max_steps: int, video_camera=None,
                video_size: int = VIDEO_SIZE, record_chunks: bool = False, tail_steps: int | None = None,
                on_step: Callable | None = None, noise_seed: int | None = None) -> dict:
    """One closed-loop, receding-horizon episode of ``policy`` in ``env`` from episode ``seed``.

    Every T_a steps the policy plans from the history (:class:`ObsHistory`), and its T_a actions run
    one by one. The episode stops at the first ``env._check_success()`` or after ``max_steps`` actions;
    after a success ``tail_steps`` more actions run (default: 10 with video, else 0) so the video shows
    the result. They do not count in ``steps``.

    Args:
        env: a robosuite env from :func:`make_env`, with the cameras ``policy.obs_keys`` needs.
        policy: a :class:`Policy`.
        seed: episode seed (:func:`reset_seeded`).
        max_steps: most actions to run.
        video_camera: what to film, at ``video_size`` (needs an offscreen renderer), apart from the
            policy's cameras: ``"overview"`` (dp_lab's view of arm and cube), a camera of the model
            (``"agentview"``), a :class:`~dp_lab.sim.video_camera.FreeView`; None films nothing.
        record_chunks: keep every plan as ``(t, action_pred (T_p, D_a))``, t the step it was made at.
        tail_steps: actions to keep running after the first success (for the video); default 10 with
            ``video_camera``, else 0.
        on_step: ``on_step(env)`` after the reset and after every action (e.g. :class:`StackPhaseTracker`).
        noise_seed: seeds torch for the policy's sampling noise; default ``seed``, so an episode replays
            exactly. Different values run the same start with different diffusion noise.

    Returns:
        dict with
            seed (int), success (bool: solved within ``max_steps``), steps (int: actions to the first
            success, or all of them), first_success_step (int | None: 1-based), tail_steps (int run),
            eef_pos: (steps + tail + 1, 3) float, row 0 at the reset,
            actions: (steps + tail, D_a) float, the actions executed,
            action_change (float): :func:`action_change` of the first ``steps`` actions (an absolute
                policy's: of its position goals, in m; see CHANGE_DIMS),
            frames: list of (S, S, 3) uint8 upright, one at the reset and one after each action (only
            with ``video_camera``), chunks: list of (t, (T_p, D_a) array) (only with ``record_chunks``),
            n_plans (int: predict_action calls, ceil(steps / T_a) plus any in the tail),
            inference_ms (float: mean wall time of one predict_action).
    """
    if not isinstance(max_steps, (int, np.integer)) or max_steps <= 0:
        raise ValueError(f"run_rollout: max_steps must be an int > 0, got {max_steps!r}.")
    n_act = policy.n_action_steps
    if not isinstance(n_act, (int, np.integer)) or n_act < 1:
        raise ValueError(f"run_rollout: policy.n_action_steps (T_a) must be an int >= 1, got {n_act!r}.")
    view = resolve_view(env, video_camera, video_size) if video_camera is not None else None
    if tail_steps is None:
        tail_steps = 10 if video_camera is not None else 0
    keys = tuple(policy.obs_keys)

    obs = format_obs(reset_seeded(env, seed))
    torch.manual_seed(seed if noise_seed is None else noise_seed)  # so episode `seed` replays exactly
    missing = [k for k in keys if k not in obs]
    if missing:
        cams = camera_names_for(missing)
        hint = (f" Make the env with make_env(..., camera_names={cams}) for the images." if cams else "")
        raise ValueError(f"run_rollout: policy.obs_keys asks for {missing}, which this env's observations lack. "
                         f"They have: {', '.join(sorted(obs))}.{hint}")
    space = action_space(policy)
    check_action_space(space, env)
    policy.reset()
    history = ObsHistory(policy.n_obs_steps)
    history.reset(obs)
    frames = [render_view(env, view, video_size)] if view is not None else None
    eef = [np.array(obs["robot0_eef_pos"], dtype=np.float64)]
    chunks, plan_times, executed = [], [], []
    plan: np.ndarray | None = None
    if on_step is not None:
        on_step(env)

    t, first_success, tail = 0, None, 0  # t: actions before the first success; tail: actions after it
    while (t < max_steps) if first_success is None else (tail < tail_steps):
        if plan is None or len(plan) == 0:
            start = time.perf_counter()
            with torch.no_grad():
                out = policy.predict_action(history.stacked(keys))
            plan_times.append(time.perf_counter() - start)
            plan = _check_plan(out, n_act, POLICY_ACTION_DIM.get(space, env.action_dim))
            if space == "absolute":   # rotation 6D -> axis-angle: the (T_a, 7) goals the env takes
                plan = to_env_action(plan)
            if record_chunks:
                pred = out.get("action_pred", out["action"])[0].detach().cpu().numpy().astype(np.float64)
                chunks.append((t + tail, to_env_action(pred) if space == "absolute" else pred))
        action, plan = plan[0], plan[1:]
        executed.append(action)
        raw, _, _, _ = env.step(action)
        obs = format_obs(raw)
        history.push(obs)
        eef.append(np.array(obs["robot0_eef_pos"], dtype=np.float64))
        if frames is not None:
            frames.append(render_view(env, view, video_size))
        if on_step is not None:
            on_step(env)
        if first_success is None:
            t += 1
            if env._check_success():
                first_success = t
        else:
            tail += 1

    result = dict(seed=int(seed), success=first_success is not None, steps=int(t), first_success_step=first_success,
                  tail_steps=int(tail),
                  eef_pos=np.asarray(eef), actions=np.asarray(executed).reshape(-1, env.action_dim),
                  action_change=action_change(np.asarray(executed[:t]), CHANGE_DIMS[space]), n_plans=len(plan_times),
                  inference_ms=1000.0 * float(np.mean(plan_times)) if plan_times else 0.0)
    if frames is not None:
        result["frames"] = frames
    if record_chunks:
        result["chunks"] = chunks
    return result


def action_change(actions: np.ndarray, dims: slice = slice(0, 6)) -> float:
    """Mean step-to-step change of the arm commands, ``mean_t |a_t - a_{t-1}|_2`` over ``dims``.

    ``actions`` (T, D_a); the default dims are OSC_POSE's six arm dimensions (the gripper's open/close
    jumps are meant). Lower is smoother; a jump where one chunk hands over to the next shows up here.
    0.0 for fewer than two actions.
    """
    a = np.asarray(actions, dtype=np.float64)
    if a.ndim != 2:
        raise ValueError(f"action_change: actions must be (T, D_a), got shape {a.shape}")
    if len(a) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(a[:, dims], axis=0), axis=1).mean())


def _check_plan(out, n_act: int, action_dim: int) -> np.ndarray:
    """The first T_a actions of ``out["action"]`` (1, >=T_a, D_a) as a (T_a, D_a) float64 array."""
    if not isinstance(out, dict) or "action" not in out:
        raise TypeError(f"predict_action must return a dict with 'action' (B, T_a, D_a) (and 'action_pred'); "
                        f"got {type(out).__name__}{' with keys ' + str(sorted(out)) if isinstance(out, dict) else ''}.")
    a = out["action"]
    a = a.detach().cpu().numpy() if isinstance(a, torch.Tensor) else np.asarray(a)
    if a.ndim != 3 or a.shape[0] != 1 or a.shape[1] < n_act or a.shape[2] != action_dim:
        raise ValueError(f"predict_action returned 'action' of shape {tuple(a.shape)}; expected (1, T_a={n_act}, "
                         f"D_a={action_dim}) for one env (B=1) with this robot's action size.")
    if not np.all(np.isfinite(a)):
        raise ValueError("predict_action returned non-finite actions (NaN or inf); check the normalizer and "
                         "the checkpoint.")
    return a[0, :n_act].astype(np.float64)


# ---------------------------------------------------------------------------------------------------
# Many episodes
# ---------------------------------------------------------------------------------------------------

def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval for a success rate (95% for z = 1.96).

    Better than p +/- z sqrt(p(1-p)/n) at the ends: 10/10 gives (0.72, 1.0), not (1.0, 1.0)::

        centre = (p + z^2 / 2n) / (1 + z^2 / n)
        half   = z / (1 + z^2 / n) * sqrt(p (1 - p) / n + z^2 / 4n^2)
    """
    if n <= 0:
        raise ValueError(f"wilson_interval: n must be > 0 episodes, got {n}.")
    if not 0 <= successes <= n:
        raise ValueError(f"wilson_interval: successes must be in [0, n={n}], got {successes}.")
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z / denom * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    lo, hi = max(0.0, centre - half), min(1.0, centre + half)
    if successes == 0:
        lo = 0.0
    if successes == n:
        hi = 1.0
    return lo, hi


def without_videos(result: dict) -> dict:
    """``evaluate``'s result without ``"videos"``: what ``json.dumps`` takes."""
    return {k: v for k, v in result.items() if k != "videos"}


def evaluate(policy: Policy, task: str = "Lift", n_episodes: int = 50, seed_start: int = EVAL_SEEDS_START,
             max_steps: int | None = None, robot: str = "Panda", camera_names: Sequence[str] | None = None,
             camera_size: int = 84, video_episodes: int = 0, video_camera=OVERVIEW, video_size: int = VIDEO_SIZE,
             progress: bool = True, env=None, workers: int = 1) -> dict:
    """Success rate of ``policy`` on ``n_episodes`` seeded episodes, seeds ``seed_start + i``.

    Args:
        camera_names: cameras to render into the observations; default the policy's ``*_image`` keys.
        camera_size: their size (pixels), as in training.
        max_steps: actions per episode; default :data:`DEFAULT_MAX_STEPS` (Lift 200, Stack 400 at 20 Hz).
        video_episodes: film the first this many episodes from ``video_camera`` (see :func:`run_rollout`)
            at ``video_size``; the policy's cameras stay at ``camera_size``; other episodes film nothing.
        env: an env to reuse (its cameras must cover the policy's, its controller take the policy's
            action space); by default one is made and closed.
        workers: processes to run the episodes in (:mod:`dp_lab.sim.parallel`), each with its own env
            and a copy of ``policy``; the results (and videos) are the serial run's, seed for seed.

    Returns:
        a dict; everything in it but ``"videos"`` is JSON-serialisable (:func:`without_videos`):
            task, n_episodes, seed_start, max_steps, success_rate, successes, episodes, ci95 [lo, hi]
            (Wilson), mean_steps (all episodes), mean_steps_success (None if none succeeded),
            episodes_per_minute (wall clock of the episodes; the env build excluded, but with
            workers > 1 their start-up counts), inference_ms (mean per
            plan), mean_action_change (:func:`action_change`, mean over episodes),
            per_episode [{seed, success, steps, action_change}] (Stack adds failure_phase: the furthest
            of STACK_PHASES a failed episode reached, None on success), failure_phases (Stack: counts);
            videos: [{seed, success, phase, frames: list of (S, S, 3) uint8}] for the first video_episodes;
            phase is the furthest of STACK_PHASES / LIFT_PHASES reached (None for other tasks).
    """
    if max_steps is None:
        if task not in DEFAULT_MAX_STEPS:
            raise ValueError(f"evaluate: no default max_steps for task {task!r}; pass max_steps= "
                             f"(defaults exist for {', '.join(DEFAULT_MAX_STEPS)}).")
        max_steps = DEFAULT_MAX_STEPS[task]
    if not isinstance(n_episodes, (int, np.integer)) or n_episodes < 1:
        raise ValueError(f"evaluate: n_episodes must be an int >= 1, got {n_episodes!r}.")
    if not 0 <= video_episodes <= n_episodes:
        raise ValueError(f"evaluate: video_episodes must be in [0, n_episodes={n_episodes}], got {video_episodes}.")
    if camera_names is None:
        camera_names = camera_names_for(policy.obs_keys)
    own_env = env is None
    if not own_env and type(env).__name__ != task:
        raise ValueError(f"evaluate: task={task!r} but the env passed is a {type(env).__name__}; pass task="
                         f"{type(env).__name__!r} or an env made with make_env({task!r}).")
    if not isinstance(workers, (int, np.integer)) or workers < 1:
        raise ValueError(f"evaluate: workers must be an int >= 1, got {workers!r}.")
    if workers > 1 and not own_env:
        raise ValueError("evaluate: workers > 1 makes an env in each process; pass env=None")
    spec = TASKS.get(task)
    env_kwargs = dict(robot=robot, camera_names=tuple(camera_names), camera_size=camera_size,
                      action_space=action_space(policy))
    if video_episodes and not camera_names:
        env_kwargs["has_offscreen_renderer"] = True
    jobs = [(int(seed_start) + i, i < video_episodes) for i in range(n_episodes)]
    play = dict(max_steps=max_steps, video_camera=video_camera, video_size=video_size)

    from tqdm.auto import tqdm

    if workers == 1 and own_env:
        env = make_env(task, **env_kwargs)
    elif workers == 1:
        check_action_space(action_space(policy), env)
    bar = tqdm(total=n_episodes, desc=f"eval {task}", disable=not progress)
    episodes, videos, plan_ms, n_plans = [], [], [], 0
    start = time.perf_counter()
    try:
        if workers > 1:
            from .parallel import play_in_workers
            played = play_in_workers(policy, task, env_kwargs, jobs, play, min(workers, n_episodes))
        else:
            played = _play_serial(env, policy, task, jobs, play)
        for ep, video, ms, plans in played:   # in seed order, whichever way they were played
            episodes.append(ep)
            if video is not None:
                videos.append(video)
            plan_ms.append(ms)
            n_plans += plans
            bar.update(1)
            bar.set_postfix(success=f"{sum(e['success'] for e in episodes)}/{len(episodes)}")
    finally:
        bar.close()
        if own_env and env is not None:
            env.close()
    elapsed = time.perf_counter() - start

    successes = sum(e["success"] for e in episodes)
    steps = [e["steps"] for e in episodes]
    ok_steps = [e["steps"] for e in episodes if e["success"]]
    result = dict(task=task, robot=robot, n_episodes=int(n_episodes), seed_start=int(seed_start),
                  max_steps=int(max_steps), camera_names=list(camera_names), camera_size=int(camera_size),
                  success_rate=successes / n_episodes, successes=int(successes), episodes=int(n_episodes),
                  ci95=list(wilson_interval(successes, n_episodes)),
                  mean_steps=float(np.mean(steps)),
                  mean_steps_success=float(np.mean(ok_steps)) if ok_steps else None,
                  mean_action_change=float(np.mean([e["action_change"] for e in episodes])),
                  episodes_per_minute=60.0 * n_episodes / elapsed if elapsed > 0 else float("inf"),
                  inference_ms=float(sum(plan_ms) / n_plans) if n_plans else 0.0,
                  per_episode=episodes)
    if spec is not None and spec.failure_phases:
        failed = [e["failure_phase"] for e in episodes if not e["success"]]
        result["failure_phases"] = {p: failed.count(p) for p in spec.phases[:-1]}
    result["videos"] = videos
    return result


def _play_serial(env, policy, task: str, jobs, play: dict):
    """(episode, video, plan ms, plans) for each (seed, filmed) job, in this process, in ``env``."""
    with torch_threads(1):  # batch-1 inference: one thread is faster, see dp_lab.runtime
        for seed, filmed in jobs:
            yield play_episode(env, policy, task, seed, filmed, **play)


def play_episode(env, policy, task: str, seed: int, filmed: bool, max_steps: int, video_camera=OVERVIEW,
                 video_size: int = VIDEO_SIZE) -> tuple[dict, dict | None, float, int]:
    """One evaluation episode: (its per_episode row, its video or None, total plan ms, plans made).

    The row is {seed, success, steps, action_change}, plus failure_phase for a task with failure
    phases (Stack); the video {seed, success, phase, frames} when ``filmed``. Everything an episode
    gives depends on ``seed`` alone (:func:`run_rollout` reseeds the env and torch), not on which
    episodes the env played before, so episodes may run in any process in any order.
    """
    spec = TASKS.get(task)
    tracker = spec.tracker() if spec is not None and spec.failure_phases else None
    # otherwise (Lift) the phase is only for the video's label, so only the filmed episodes pay for it
    if tracker is None and filmed and spec is not None:
        tracker = spec.tracker()
    if tracker is not None:
        tracker.reset()
    r = run_rollout(env, policy, seed, max_steps, video_camera=video_camera if filmed else None,
                    video_size=video_size, on_step=tracker)
    ep = dict(seed=int(seed), success=bool(r["success"]), steps=int(r["steps"]), action_change=r["action_change"])
    if spec is not None and spec.failure_phases:
        ep["failure_phase"] = None if r["success"] else tracker.furthest
    video = None
    if "frames" in r:
        video = dict(seed=int(seed), success=ep["success"], frames=r["frames"],
                     phase=tracker.furthest if tracker is not None else None)
    return ep, video, r["inference_ms"] * r["n_plans"], r["n_plans"]
