"""Evaluation episodes over N processes: ``evaluate(..., workers=N)`` and ``eval --workers N``.

Each worker is a fresh (spawned) process holding its own env and its own copy of the policy, and it
plays whole episodes, one job per seed::

    parent: policy --pickle--> worker 1: env, policy  <- seeds 1000000, 1000002, ... (as they free up)
                               worker 2: env, policy  <- seeds 1000001, 1000003, ...
            results, back in seed order  ->  the same dict the serial run returns

An episode's outcome depends on its seed alone: :func:`~dp_lab.sim.rollout.run_rollout` reseeds the
env's generators and torch at every episode, and every process runs batch-1 inference on one
thread, as the serial loop does. So N workers give the serial run's results, seed for seed, videos
included (``tests/test_parallel_eval.py`` checks it). What changes is the wall clock: each worker
costs a start-up (imports, env, GL context: a few seconds) before it plays, so it pays for itself
from a few episodes on.
"""

from __future__ import annotations

import pickle

__all__ = ["play_in_workers"]

_WORKER: dict = {}


def _init(policy_bytes: bytes, task: str, env_kwargs: dict) -> None:
    import signal

    import torch

    from .envs import make_env

    signal.signal(signal.SIGINT, signal.SIG_IGN)   # the parent handles Ctrl-C and shuts the pool down
    torch.set_num_threads(1)
    _WORKER["policy"] = pickle.loads(policy_bytes)
    _WORKER["task"] = task
    _WORKER["env"] = make_env(task, **env_kwargs)


def _play(job: tuple) -> tuple:
    import torch

    from .rollout import play_episode

    (seed, filmed), play = job
    with torch.no_grad():
        return play_episode(_WORKER["env"], _WORKER["policy"], _WORKER["task"], seed, filmed, **play)


def play_in_workers(policy, task: str, env_kwargs: dict, jobs: list[tuple[int, bool]], play: dict, workers: int):
    """Yield :func:`~dp_lab.sim.rollout.play_episode`'s tuple for each (seed, filmed) job, in job order,
    played by ``workers`` processes; ``env_kwargs`` make each one's env, ``play`` goes to every episode."""
    from ..runtime import pool_map

    policy_bytes = pickle.dumps(policy.cpu() if hasattr(policy, "cpu") else policy)
    yield from pool_map(_play, ((job, play) for job in jobs), workers, initializer=_init,
                        initargs=(policy_bytes, task, env_kwargs))
