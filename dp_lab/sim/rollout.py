"""One closed-loop episode: a policy in robosuite with a receding horizon, its success, its video.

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

Many episodes, with their success rate and its interval, are :func:`dp_lab.sim.evaluate.evaluate`.
Success is robosuite's own ``env._check_success()``; an episode stops at its first success (plus a
few steps of tail when recording video) or at ``max_steps``. How far a failed episode got (Stack:
grasp, transport, place, release) is read from the simulator's contacts and geometry, not from the
policy (:mod:`dp_lab.sim.phases`; its names are importable from here too). Videos are filmed from
their own camera (:mod:`dp_lab.sim.video_camera`, 256 px), apart from the policy's 84 px cameras, and
only in the episodes that are filmed.
"""

from __future__ import annotations

import time
from typing import Callable

import numpy as np
import torch

from .absolute import check_action_space, to_env_action
from .envs import format_obs, reset_seeded
from .interface import ObsHistory, Policy, action_space, camera_names_for
from .phases import LIFT_PHASES, STACK_PHASES, PhaseTracker, StackPhaseTracker, lift_phase, stack_phase
from .tasks import TASKS
from .video_camera import OVERVIEW, VIDEO_SIZE, render_view, resolve_view

__all__ = ["run_rollout", "play_episode", "action_change", "DEFAULT_MAX_STEPS", "stack_phase", "StackPhaseTracker",
           "STACK_PHASES", "lift_phase", "LIFT_PHASES", "PhaseTracker"]

DEFAULT_MAX_STEPS = {name: t.max_steps for name, t in TASKS.items()}  # the task table's (Lift 200, Stack 400)
POLICY_ACTION_DIM = {"absolute": 10}   # an absolute plan's rows: [x, y, z, rotation 6D, gripper]
# what action_change measures: a delta action's six arm numbers; an absolute goal's position only (m),
# since its axis-angle part flips by 2 pi where the rotation passes pi (a down-pointing gripper does)
CHANGE_DIMS = {"delta": slice(0, 6), "absolute": slice(0, 3)}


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
            eef_pos: (steps + tail + 1, 3) float, row 0 at the reset (Push-T: the agent's (x, y), env.eef_key),
            actions: (steps + tail, D_a) float, the actions executed,
            action_change (float): :func:`action_change` of the first ``steps`` actions (an absolute
                policy's: of its position goals, in m; see CHANGE_DIMS),
            frames: list of (S, S, 3) uint8 upright, one at the reset and one after each action (only
            with ``video_camera``), chunks: list of (t, (T_p, D_a) array) (only with ``record_chunks``),
            n_plans (int: predict_action calls, ceil(steps / T_a) plus any in the tail),
            inference_ms (float: mean wall time of one predict_action).
    """
    n_act = _check_rollout(policy, max_steps)
    view = resolve_view(env, video_camera, video_size) if video_camera is not None else None
    if tail_steps is None:
        tail_steps = 10 if video_camera is not None else 0
    keys = tuple(policy.obs_keys)
    obs, history, space = _start(env, policy, seed, keys, noise_seed)
    frames = [render_view(env, view, video_size)] if view is not None else None
    eef_key = getattr(env, "eef_key", "robot0_eef_pos")   # Push-T's agent: "agent_pos"
    eef = [np.array(obs[eef_key], dtype=np.float64)]
    chunks, plan_times, executed = [], [], []
    plan: np.ndarray | None = None
    if on_step is not None:
        on_step(env)

    t, first_success, tail = 0, None, 0  # t: actions before the first success; tail: actions after it
    while (t < max_steps) if first_success is None else (tail < tail_steps):
        if plan is None or len(plan) == 0:
            plan = _plan(policy, history, keys, n_act, space, env, plan_times, chunks if record_chunks else None,
                         t + tail)
        action, plan = plan[0], plan[1:]
        executed.append(action)
        raw, _, _, _ = env.step(action)
        obs = format_obs(raw)
        history.push(obs)
        eef.append(np.array(obs[eef_key], dtype=np.float64))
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
                  tail_steps=int(tail), eef_pos=np.asarray(eef), actions=np.asarray(executed).reshape(-1, env.action_dim),
                  action_change=action_change(np.asarray(executed[:t]), CHANGE_DIMS[space]), n_plans=len(plan_times),
                  inference_ms=1000.0 * float(np.mean(plan_times)) if plan_times else 0.0)
    return {**result, **({"frames": frames} if frames is not None else {}), **({"chunks": chunks} if record_chunks else {})}


def _check_rollout(policy, max_steps) -> int:
    """The policy's T_a, once ``max_steps`` and T_a are checked."""
    if not isinstance(max_steps, (int, np.integer)) or max_steps <= 0:
        raise ValueError(f"run_rollout: max_steps must be an int > 0, got {max_steps!r}.")
    n_act = policy.n_action_steps
    if not isinstance(n_act, (int, np.integer)) or n_act < 1:
        raise ValueError(f"run_rollout: policy.n_action_steps (T_a) must be an int >= 1, got {n_act!r}.")
    return int(n_act)


def _start(env, policy, seed: int, keys: tuple, noise_seed: int | None):
    """Reset ``env`` to episode ``seed`` and ``policy``: (first obs, its history, the action space)."""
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
    return obs, history, space


def _plan(policy, history, keys, n_act: int, space: str, env, plan_times: list, chunks: list | None, t: int):
    """The next T_a actions the env takes, planned from ``history`` (timed; the chunk kept if asked)."""
    start = time.perf_counter()
    with torch.no_grad():
        out = policy.predict_action(history.stacked(keys))
    plan_times.append(time.perf_counter() - start)
    plan = _check_plan(out, n_act, POLICY_ACTION_DIM.get(space, env.action_dim))
    if space == "absolute":   # rotation 6D -> axis-angle: the (T_a, 7) goals the env takes
        plan = to_env_action(plan)
    if chunks is not None:
        pred = out.get("action_pred", out["action"])[0].detach().cpu().numpy().astype(np.float64)
        chunks.append((t, to_env_action(pred) if space == "absolute" else pred))
    return plan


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


def play_episode(env, policy, task: str, seed: int, filmed: bool, max_steps: int, video_camera=OVERVIEW,
                 video_size: int = VIDEO_SIZE) -> tuple[dict, dict | None, float, int]:
    """One evaluation episode: (its per_episode row, its video or None, total plan ms, plans made).

    The row is {seed, success, steps, action_change}, plus failure_phase for a task with failure
    phases (Stack) and max_<score> for a scored one (Push-T: max_coverage); the video {seed, success, phase, frames} when ``filmed``. Everything an episode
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
    best = []   # the task's score (Push-T: coverage) after the reset and every action
    score = getattr(spec, "score", None)

    def on_step(e):
        if tracker is not None:
            tracker(e)
        if score is not None:
            best.append(float(score(e)))

    r = run_rollout(env, policy, seed, max_steps, video_camera=video_camera if filmed else None,
                    video_size=video_size, on_step=on_step if tracker is not None or score is not None else None)
    ep = dict(seed=int(seed), success=bool(r["success"]), steps=int(r["steps"]), action_change=r["action_change"])
    if score is not None:
        ep[f"max_{spec.score_name}"] = max(best)
    if spec is not None and spec.failure_phases:
        ep["failure_phase"] = None if r["success"] else tracker.furthest
    video = None
    if "frames" in r:
        video = dict(seed=int(seed), success=ep["success"], frames=r["frames"],
                     phase=tracker.furthest if tracker is not None else None)
    return ep, video, r["inference_ms"] * r["n_plans"], r["n_plans"]
