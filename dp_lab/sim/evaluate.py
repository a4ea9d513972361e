"""Evaluation: a policy on many seeded episodes (:func:`evaluate`), with its success rate and Wilson
interval, in one process or several; and ``python -m dp_lab eval`` (:func:`evaluate_checkpoint`), a
checkpoint on unseen episodes with its JSON and video.

Evaluation seeds start at ``dp_lab.sim.envs.EVAL_SEEDS_START`` (1,000,000), far from the training
demos' seeds (0, 1, 2, ...), so no evaluation episode is a training episode.
"""

from __future__ import annotations

import math
import os
import platform
import time
from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from ..runtime import cpu_kind, torch_threads
from .absolute import check_action_space
from .envs import EVAL_SEEDS_START, make_env
from .rollout import DEFAULT_MAX_STEPS, play_episode
from .interface import Policy, action_space, camera_names_for
from .tasks import TASKS
from .video_camera import OVERVIEW, VIDEO_SIZE

__all__ = ["evaluate", "wilson_interval", "without_videos", "evaluate_checkpoint", "save_video", "video_label"]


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
    max_steps = _check_evaluate(policy, task, n_episodes, max_steps, video_episodes, env, workers)
    if camera_names is None:
        camera_names = camera_names_for(policy.obs_keys)
    own_env = env is None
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
    result = dict(task=task, robot=robot, n_episodes=int(n_episodes), seed_start=int(seed_start),
                  max_steps=int(max_steps), camera_names=list(camera_names), camera_size=int(camera_size),
                  **_summary(task, episodes, elapsed, plan_ms, n_plans))
    result["videos"] = videos
    return result


def _check_evaluate(policy, task: str, n_episodes, max_steps, video_episodes: int, env, workers) -> int:
    """``evaluate``'s arguments checked, one line each; returns max_steps (the task's default if None)."""
    if max_steps is None:
        if task not in DEFAULT_MAX_STEPS:
            raise ValueError(f"evaluate: no default max_steps for task {task!r}; pass max_steps= "
                             f"(defaults exist for {', '.join(DEFAULT_MAX_STEPS)}).")
        max_steps = DEFAULT_MAX_STEPS[task]
    if not isinstance(n_episodes, (int, np.integer)) or n_episodes < 1:
        raise ValueError(f"evaluate: n_episodes must be an int >= 1, got {n_episodes!r}.")
    if not 0 <= video_episodes <= n_episodes:
        raise ValueError(f"evaluate: video_episodes must be in [0, n_episodes={n_episodes}], got {video_episodes}.")
    if env is not None and type(env).__name__ != task:
        raise ValueError(f"evaluate: task={task!r} but the env passed is a {type(env).__name__}; pass task="
                         f"{type(env).__name__!r} or an env made with make_env({task!r}).")
    if not isinstance(workers, (int, np.integer)) or workers < 1:
        raise ValueError(f"evaluate: workers must be an int >= 1, got {workers!r}.")
    if workers > 1 and env is not None:
        raise ValueError("evaluate: workers > 1 makes an env in each process; pass env=None")
    return max_steps


def _summary(task: str, episodes: list[dict], elapsed: float, plan_ms: list, n_plans: int) -> dict:
    """Success rate, its Wilson interval, steps, speed and (for tasks with failure phases) where failures stopped."""
    n = len(episodes)
    successes = sum(e["success"] for e in episodes)
    steps = [e["steps"] for e in episodes]
    ok_steps = [e["steps"] for e in episodes if e["success"]]
    out = dict(success_rate=successes / n, successes=int(successes), episodes=int(n),
               ci95=list(wilson_interval(successes, n)),
               mean_steps=float(np.mean(steps)),
               mean_steps_success=float(np.mean(ok_steps)) if ok_steps else None,
               mean_action_change=float(np.mean([e["action_change"] for e in episodes])),
               episodes_per_minute=60.0 * n / elapsed if elapsed > 0 else float("inf"),
               inference_ms=float(sum(plan_ms) / n_plans) if n_plans else 0.0,
               per_episode=episodes)
    spec = TASKS.get(task)
    if spec is not None and spec.score is not None:   # Push-T: the mean of max coverage
        best = [e[f"max_{spec.score_name}"] for e in episodes]
        out[f"mean_max_{spec.score_name}"] = float(np.mean(best))
        if spec.reward_of_score is not None:            # and the paper's and lerobot's score, on gym-pusht's reward
            out["mean_max_reward"] = float(np.mean([spec.reward_of_score(b) for b in best]))
    if spec is not None and spec.failure_phases:
        failed = [e["failure_phase"] for e in episodes if not e["success"]]
        out["failure_phases"] = {p: failed.count(p) for p in spec.phases[:-1]}
    return out


def _play_serial(env, policy, task: str, jobs, play: dict):
    """(episode, video, plan ms, plans) for each (seed, filmed) job, in this process, in ``env``."""
    with torch_threads(1):  # batch-1 inference: one thread is faster, see dp_lab.runtime
        for seed, filmed in jobs:
            yield play_episode(env, policy, task, seed, filmed, **play)


def video_label(video: dict) -> str:
    """What a filmed episode's overlay says: its seed, then success, or failure and the phase it reached.

    >>> video_label({"seed": 1000003, "success": False, "phase": "transport"})
    'seed 1000003\nfailure in transport'
    """
    outcome = "success" if video["success"] else "failure"
    if not video["success"] and video.get("phase"):
        outcome += f" in {video['phase']}"
    return f"seed {video['seed']}\n{outcome}"


def save_video(result: dict, path, ncols: int | None = None, fps: int = 20, overwrite: bool = False) -> Path:
    """An mp4 grid of ``result["videos"]``, each framed green (success) or red (failure) and labelled
    with :func:`video_label` (a video without ``"phase"`` just says success or failure).

    ``path`` replaces an existing file only with ``overwrite``, and only a video dp_lab wrote."""
    from .video import grid, overlay, write_mp4

    vids = result.get("videos") or []
    if not vids:
        raise ValueError("no episodes were recorded: pass video_episodes > 0")
    framed = [overlay(v["frames"], video_label(v), v["success"]) for v in vids]
    return write_mp4(path, grid(framed, ncols=ncols), fps=fps, overwrite=overwrite)


def evaluate_checkpoint(checkpoint: str | os.PathLike, episodes: int = 50, seed: int | None = None,
                        video: str | None = None, json_path: str | None = None, video_episodes: int = 4,
                        sampler: str | None = None, num_inference_steps: int | None = None,
                        n_action_steps: int | None = None, max_steps: int | None = None,
                        progress: bool = True, overwrite: bool = False, video_size: int | None = None,
                        workers: int = 1, timestep_spacing: str | None = None) -> dict:
    """Evaluate ``checkpoint``'s EMA policy; returns the JSON-ready result (videos written, not returned).

    ``video`` (.mp4) and ``json_path`` are checked before any episode runs; they replace existing
    files only with ``overwrite``, and only ones dp_lab wrote as a video and an evaluation. The video
    films the first ``video_episodes`` from dp_lab's overview camera at ``video_size`` px (default
    :data:`dp_lab.sim.video_camera.VIDEO_SIZE`, 256), tiled 2x2 for four; the policy still sees its
    own cameras at the size it trained on. ``workers`` processes play the episodes
    (:mod:`dp_lab.sim.parallel`), with the serial run's results, seed for seed.
    """
    from .. import safety
    from ..config.checks import check_count
    from ..policy.checkpoint import load_policy
    from .interface import camera_size_of
    from .video import video_output

    check_count("episodes", episodes, 1, 100_000)
    check_count("video_episodes", video_episodes, 0, 100_000)
    check_count("workers", workers, 1, 256)
    if seed is not None:
        check_count("seed", seed, 0, 2**31 - 1 - episodes)
    if max_steps is not None:
        check_count("max_steps", max_steps, 1, 100_000)
    video_size = VIDEO_SIZE if video_size is None else video_size
    check_count("video_size", video_size, 16, 1024)
    if video and video_episodes == 0:   # found only after every episode had run, until checked here
        raise ValueError(f"a video ({video}) needs video_episodes > 0 (--video-episodes): it films the first ones")
    vid_out = video_output(video, overwrite, reads=[checkpoint]) if video else None
    json_out = safety.Output(json_path, "eval", overwrite, reads=[checkpoint]) if json_path else None
    safety.ready(vid_out, json_out)
    policy = load_policy(checkpoint)
    if policy.targets:   # before any episode
        raise ValueError(f"{checkpoint} is a privileged pretraining run (it predicts {list(policy.targets)}), not a "
                         "policy: train one on its encoders (--set privileged.encoders=...) and evaluate that")
    policy.configure_inference(sampler=sampler, num_inference_steps=num_inference_steps,
                               n_action_steps=n_action_steps, timestep_spacing=timestep_spacing)
    cfg = policy.cfg
    seed = EVAL_SEEDS_START if seed is None else seed
    n_video = min(video_episodes, episodes) if video else 0
    with torch.no_grad():
        res = evaluate(policy, task=cfg.data.task, robot=cfg.data.robot, n_episodes=episodes, seed_start=seed, max_steps=max_steps,
                       camera_size=camera_size_of(policy), video_episodes=n_video, video_size=video_size,
                       progress=progress, workers=workers)
    if video:
        save_video(res, vid_out)
    out = without_videos(res)
    sampler, steps = policy.inference_settings()
    out.update(checkpoint=str(checkpoint), config=cfg.name, objective=cfg.model.objective, sampler=sampler,
               num_inference_steps=steps, timestep_spacing=policy.diffusion.spacing(getattr(policy, "_spacing", None)),
               n_action_steps=policy.n_action_steps, workers=workers,
               train_precision=policy.meta.get("precision"),   # what its steps ran in (fp32, bf16)
               machine=f"{cpu_kind()}, {platform.machine()}, {os.cpu_count()} CPUs, torch {torch.__version__}")
    if json_out:
        safety.write_json(json_out, out)
    return out
