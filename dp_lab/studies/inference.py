"""Studies of a trained policy: why diffusion policy is built the way it is (notebook 04).

Each study returns plain data (JSON-ready) and has a plot in :mod:`dp_lab.studies.viz` and a command::

    python -m dp_lab study horizon --checkpoint data/checkpoints/stack_lowdim.pt --episodes 20
    python -m dp_lab study steps   --checkpoint data/checkpoints/stack_lowdim.pt --episodes 20
    python -m dp_lab study modes   --checkpoint data/checkpoints/stack_lowdim.pt --dataset outputs/stack200/low_dim.zarr

- :func:`horizon_study`: success and smoothness against the action horizon T_a (how many of the
  T_p planned actions run before re-planning). Short T_a reacts fast but hands over between chunks
  often; long T_a runs open loop for longer.
- :func:`inference_steps_study`: success and latency against the number of DDIM denoising steps.
- :func:`modes_study`: at a start where the demos disagree (two grasp headings equally good), sample
  many action chunks and roll out several times, and compare with an MSE-regression baseline.

Seeds. The studies use their own seeds from :data:`STUDY_SEEDS_START` (2,000,000), apart from the
training demos (0, 1, ...) and the evaluation seeds (1,000,000, ...), so a setting picked from a study
is then measured on episodes that played no part in picking it.
"""

from __future__ import annotations

import time
from typing import Sequence

import numpy as np
import torch

__all__ = ["STUDY_SEEDS_START", "horizon_study", "inference_steps_study", "grasp_ambiguity",
           "find_ambiguous_start", "first_yaw_commands", "modes_study"]

STUDY_SEEDS_START = 2_000_000
AMBIGUOUS_SEEDS_START = 3_000_000  # where modes_study looks for a start the demos disagree on


def _sweep(policy, task: str, settings: list[dict], episodes: int, seed_start: int, max_steps: int | None,
           robot: str, progress: bool, workers: int = 1) -> list[dict]:
    """Evaluate ``policy`` once per setting (configure_inference kwargs) on the same seeds, in one env
    or (``workers`` > 1) in that many processes, with the same results."""
    from ..sim.envs import make_env
    from ..sim.interface import action_space, camera_names_for, camera_size_of
    from ..sim.evaluate import evaluate, without_videos

    cams = camera_names_for(policy.obs_keys)
    size = camera_size_of(policy)
    env = None if workers > 1 else make_env(task, robot=robot, camera_names=cams, camera_size=size,
                                            action_space=action_space(policy))
    saved = (policy.n_action_steps, getattr(policy, "_sampler", None), getattr(policy, "_inference_steps", None),
             getattr(policy, "_spacing", None))
    rows = []
    try:
        for setting in settings:
            policy.configure_inference(**setting)
            res = without_videos(evaluate(policy, task=task, n_episodes=episodes, seed_start=seed_start,
                                          max_steps=max_steps, robot=robot, camera_size=size, progress=progress,
                                          env=env, workers=workers))
            rows.append({**setting, **{k: res[k] for k in ("success_rate", "successes", "episodes", "ci95",
                                                          "mean_steps", "mean_action_change", "inference_ms",
                                                          "episodes_per_minute")},
                         "per_episode": res["per_episode"]})
    finally:
        if env is not None:
            env.close()
        policy.n_action_steps, policy._sampler, policy._inference_steps, policy._spacing = saved
    return rows


def horizon_study(policy, task: str = "Stack", action_steps: Sequence[int] = (1, 2, 4, 8, 15), episodes: int = 20,
                  seed_start: int = STUDY_SEEDS_START, max_steps: int | None = None, robot: str = "Panda",
                  progress: bool = True, workers: int = 1) -> list[dict]:
    """Success and smoothness for each T_a in ``action_steps``, on the same ``episodes`` seeds.

    T_a can be at most T_p - T_o + 1 (15 for T_p = 16, T_o = 2): the executed actions start at the
    current step, index T_o - 1 of the chunk, so a 16-step chunk holds 15 from now on.

    Returns one row per T_a: n_action_steps, success_rate, successes, episodes, ci95, mean_steps,
    mean_action_change (smoothness: mean |a_t - a_{t-1}| of the arm commands, lower is smoother),
    inference_ms, episodes_per_minute, per_episode.
    """
    limit = policy.horizon - policy.n_obs_steps + 1
    bad = [k for k in action_steps if not 1 <= int(k) <= limit]
    if bad:
        raise ValueError(f"horizon_study: T_a {bad} out of range; with T_p={policy.horizon} and "
                         f"T_o={policy.n_obs_steps} it must be in [1, {limit}]")
    return _sweep(policy, task, [{"n_action_steps": int(k)} for k in action_steps], episodes, seed_start,
                  max_steps, robot, progress, workers)


def inference_steps_study(policy, task: str = "Stack", steps: Sequence[int] = (1, 2, 5, 10, 100),
                          episodes: int = 20, seed_start: int = STUDY_SEEDS_START, max_steps: int | None = None,
                          robot: str = "Panda", progress: bool = True, workers: int = 1) -> list[dict]:
    """Success and latency (ms per action chunk, batch 1, one thread) for DDIM with each step count.

    Returns one row per count: sampler, num_inference_steps, and the fields of :func:`horizon_study`.
    """
    if policy.cfg.model.objective != "epsilon":
        raise ValueError("inference_steps_study counts the DDIM steps of an epsilon policy; compare a flow policy's "
                         "steps with study steps --samplers euler:1 euler:4 ... (dp_lab.studies.fewer_steps)")
    train_steps = policy.cfg.scheduler.num_train_timesteps
    bad = [k for k in steps if not 1 <= int(k) <= train_steps]
    if bad:
        raise ValueError(f"inference_steps_study: step counts {bad} out of range [1, {train_steps}] "
                         f"(the training schedule's num_train_timesteps)")
    return _sweep(policy, task, [{"sampler": "ddim", "num_inference_steps": int(k)} for k in steps], episodes,
                  seed_start, max_steps, robot, progress, workers)


# ---------------------------------------------------------------------------------------------------
# Multimodality
# ---------------------------------------------------------------------------------------------------

def _hand_yaw(obs: dict) -> float:
    from ..sim.tasks.pick import quat_to_mat, yaw_of
    return yaw_of(quat_to_mat(np.asarray(obs["robot0_eef_quat"])))


def grasp_ambiguity(obs: dict) -> dict:
    """How equally good the two best grasp headings for Stack's cubeA are, from one observation.

    The fingers close along the hand's y axis, and a grasp is best when that axis is across the
    cubeA -> cubeB direction (the fingers then hang beside cubeB's faces while placing); this is the
    rule the scripted demos follow. cubeA's faces allow four headings 90 deg apart. When the
    direction to cubeB is 45 deg from cubeA's faces, two headings score the same, and demos from
    nearby starts take either one. Like the demos, only headings within 100 deg of the hand's count.

    Returns dict with ``gap`` (score difference of the two best headings; 0 means a tie) and
    ``turns`` (the two headings' yaw turns from the hand's current heading, radians, best first).
    """
    from ..sim.tasks.pick import cube_grasp_yaws, quat_to_mat, yaw_of

    hand = _hand_yaw(obs)
    cube = yaw_of(quat_to_mat(np.asarray(obs["cubeA_quat"])))
    d = (np.asarray(obs["cubeB_pos"]) - np.asarray(obs["cubeA_pos"]))[:2]
    heading = float(np.arctan2(d[1], d[0]))
    options = cube_grasp_yaws(cube, hand, max_turn=np.deg2rad(100))
    if len(options) < 2:
        return {"gap": 1.0, "turns": [float(options[0] - hand), float("nan")]}
    scored = sorted(options, key=lambda a: -abs(np.cos(a - heading)))[:2]
    gap = abs(np.cos(scored[0] - heading)) - abs(np.cos(scored[1] - heading))
    return {"gap": float(gap), "turns": [float(a - hand) for a in scored]}


def find_ambiguous_start(env, seeds: Sequence[int] | None = None, max_gap: float = 0.02,
                         min_turn_deg: float = 25.0) -> tuple[int, dict]:
    """The first seed whose start is a near-tie between a left turn and a right turn of the hand.

    Looks through ``seeds`` (default 3,000,000 to 3,000,999) for a start whose two best grasp
    headings score within ``max_gap`` of each other and turn the hand in opposite directions, each by
    at least ``min_turn_deg``. Returns (seed, :func:`grasp_ambiguity` of its first observation).
    """
    from ..sim.envs import format_obs, reset_seeded

    seeds = range(AMBIGUOUS_SEEDS_START, AMBIGUOUS_SEEDS_START + 1000) if seeds is None else seeds
    for seed in seeds:
        amb = grasp_ambiguity(format_obs(reset_seeded(env, int(seed))))
        a, b = amb["turns"]
        if amb["gap"] <= max_gap and a * b < 0 and min(abs(a), abs(b)) >= np.deg2rad(min_turn_deg):
            return int(seed), amb
    raise ValueError(f"find_ambiguous_start: no start among {len(seeds)} seeds has two grasp headings within "
                     f"{max_gap} of each other turning opposite ways by >= {min_turn_deg} deg; widen max_gap")


def first_yaw_commands(action_pred: np.ndarray, n_obs_steps: int) -> np.ndarray:
    """The yaw command of each chunk's first executed action, ``action_pred`` (N, T_p, D_a) -> (N,).

    OSC_POSE's action dim 5 turns the hand about the vertical, +1 (left) to -1 (right) at full rate
    (0.5 rad a step, :data:`dp_lab.sim.tasks.pick.ROT_SCALE`). The demos command the remaining turn,
    clipped: ``clip(turn / 0.5, -1, 1)``, so the sign says which way a chunk sets off and a command
    near +-1 says it means it. The first executed action is index T_o - 1 of the chunk.
    """
    a = np.asarray(action_pred, dtype=np.float64)
    if a.ndim != 3 or a.shape[2] < 6 or not 1 <= n_obs_steps <= a.shape[1]:
        raise ValueError(f"first_yaw_commands: action_pred must be (N, T_p >= T_o, D_a >= 6), got {a.shape} "
                         f"with T_o={n_obs_steps}")
    return a[:, n_obs_steps - 1, 5].copy()


def modes_study(policy, baseline, task: str = "Stack", n_samples: int = 200, n_rollouts: int = 10,
                rollout_steps: int = 40, seed: int | None = None, robot: str = "Panda") -> dict:
    """Sample ``policy`` at a start where the demos disagree, next to a regression ``baseline``.

    1. Finds a start (:func:`find_ambiguous_start`) where turning the hand left or right to grasp
       cubeA are equally good, unless ``seed`` is given.
    2. Open loop: ``n_samples`` chunks from that first observation (the history is two copies of it, as
       in a rollout), each summarised by :func:`first_yaw_commands`; the baseline gives one chunk.
    3. Closed loop: ``n_rollouts`` rollouts of ``rollout_steps`` steps from that start, each with its own
       diffusion noise, and the hand's yaw turn at the end; the baseline's rollout is deterministic.

    Returns dict: seed, gap, demo_turns (the two good turns, rad), demo_commands (the yaw command the
    demos start each with, in [-1, 1]), sample_commands (n_samples,), baseline_command, rollout_turns
    (n_rollouts,) rad, baseline_rollout_turn (rad), sample_seconds (wall time of the batched
    sampling); all JSON-ready.
    """
    from ..runtime import torch_threads
    from ..sim.envs import format_obs, make_env, reset_seeded
    from ..sim.tasks.pick import ROT_SCALE, wrap
    from ..sim.interface import ObsHistory, action_space
    from ..sim.rollout import run_rollout

    if task != "Stack":
        raise ValueError(f"modes_study: the grasp-heading ambiguity is defined for Stack, not {task!r}")
    if policy.cfg.obs.image_keys:
        raise ValueError("modes_study: pass a low-dim policy (the study renders no cameras)")
    env = make_env(task, robot=robot, action_space=action_space(policy))
    try:
        if seed is None:
            seed, amb = find_ambiguous_start(env)
        first = format_obs(reset_seeded(env, int(seed)))
        amb = grasp_ambiguity(first)
        start_yaw = _hand_yaw(first)
        history = ObsHistory(policy.n_obs_steps)
        history.reset(first)
        obs = history.stacked(policy.obs_keys)
        batch = {k: v.expand(n_samples, *v.shape[1:]) for k, v in obs.items()}
        with torch_threads(1), torch.no_grad():
            gen = torch.Generator().manual_seed(0)
            t0 = time.perf_counter()
            samples = policy.predict_action(batch, generator=gen)["action_pred"].numpy()
            sample_s = time.perf_counter() - t0
            base = baseline.predict_action(obs)["action_pred"].numpy()
            turns = []
            for i in range(n_rollouts):
                run_rollout(env, policy, int(seed), rollout_steps, noise_seed=i)
                turns.append(wrap(_hand_yaw(format_obs(env._get_observations(force_update=True))) - start_yaw))
            run_rollout(env, baseline, int(seed), rollout_steps)
            base_turn = wrap(_hand_yaw(format_obs(env._get_observations(force_update=True))) - start_yaw)
    finally:
        env.close()
    t_o = policy.n_obs_steps
    return dict(seed=int(seed), gap=amb["gap"], demo_turns=amb["turns"],
                demo_commands=[float(np.clip(t / ROT_SCALE, -1, 1)) for t in amb["turns"]],
                sample_commands=first_yaw_commands(samples, t_o).tolist(),
                baseline_command=float(first_yaw_commands(base, t_o)[0]),
                rollout_turns=[float(t) for t in turns], baseline_rollout_turn=float(base_turn),
                n_samples=int(n_samples), sample_seconds=sample_s, rollout_steps=int(rollout_steps))
