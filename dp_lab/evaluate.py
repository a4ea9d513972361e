"""``python -m dp_lab eval``: a checkpoint in closed loop on unseen seeded episodes, with JSON and video.

Evaluation seeds start at ``dp_lab.sim.envs.EVAL_SEEDS_START`` (1,000,000), far from the training
demos' seeds (0, 1, 2, ...), so no evaluation episode is a training episode.
"""

from __future__ import annotations

import os
import platform
from pathlib import Path

import torch

from .runtime import cpu_kind

__all__ = ["evaluate_checkpoint", "save_video", "video_label"]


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
                        workers: int = 1) -> dict:
    """Evaluate ``checkpoint``'s EMA policy; returns the JSON-ready result (videos written, not returned).

    ``video`` (.mp4) and ``json_path`` are checked before any episode runs; they replace existing
    files only with ``overwrite``, and only ones dp_lab wrote as a video and an evaluation. The video
    films the first ``video_episodes`` from dp_lab's overview camera at ``video_size`` px (default
    :data:`dp_lab.sim.video_camera.VIDEO_SIZE`, 256), tiled 2x2 for four; the policy still sees its
    own cameras at the size it trained on. ``workers`` processes play the episodes
    (:mod:`dp_lab.sim.parallel`), with the serial run's results, seed for seed.
    """
    from . import safety
    from .checkpoint import load_policy
    from .data.robosuite_io import check_count
    from .sim.envs import EVAL_SEEDS_START
    from .sim.rollout import camera_size_of, evaluate, without_videos
    from .sim.video_camera import VIDEO_SIZE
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
    vid_out = video_output(video, overwrite, reads=[checkpoint]) if video else None
    json_out = safety.Output(json_path, "eval", overwrite, reads=[checkpoint]) if json_path else None
    safety.ready(vid_out, json_out)
    policy = load_policy(checkpoint)
    policy.configure_inference(sampler=sampler, num_inference_steps=num_inference_steps,
                               n_action_steps=n_action_steps)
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
    out.update(checkpoint=str(checkpoint), config=cfg.name,
               sampler=getattr(policy, "_sampler", None) or cfg.scheduler.sampler,
               num_inference_steps=getattr(policy, "_inference_steps", None) or cfg.scheduler.num_inference_steps,
               n_action_steps=policy.n_action_steps, workers=workers, machine=f"{cpu_kind()}, {platform.machine()}, "
               f"{os.cpu_count()} CPUs, torch {torch.__version__}")
    if json_out:
        safety.write_json(json_out, out)
    return out
