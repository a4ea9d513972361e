"""dp_lab.sim.parallel: evaluation episodes over N processes give the serial run's results, seed for
seed, videos included."""

import os

import numpy as np
import pytest

from dp_lab.policy.checkpoint import load_policy
from dp_lab.runtime import shipped
from dp_lab.sim.evaluate import evaluate

needs_gl = pytest.mark.skipif(
    os.environ.get("MUJOCO_GL", "").lower() in ("disable", "disabled", "off", "false", "0"),
    reason="rendering switched off (MUJOCO_GL=disable); run with MUJOCO_GL=egl")


@pytest.mark.full
def test_two_short_episodes_on_two_workers_are_the_serial_runs():
    """The quick tier's check of the same: two 10-step episodes, no video."""
    policy = load_policy(shipped("checkpoints", "lift_lowdim.pt"))
    kwargs = dict(task="Lift", n_episodes=2, seed_start=1_000_030, max_steps=10, progress=False)
    assert evaluate(policy, workers=2, **kwargs)["per_episode"] == evaluate(policy, **kwargs)["per_episode"]


@pytest.mark.full
@needs_gl
def test_two_workers_match_the_serial_run_seed_for_seed():
    policy = load_policy(shipped("checkpoints", "lift_lowdim.pt"))
    # the seeds are not the evaluation's first: 5 episodes over 2 workers hand one worker 3
    kwargs = dict(task="Lift", n_episodes=5, seed_start=1_000_020, video_episodes=2, video_size=64, progress=False)
    serial = evaluate(policy, **kwargs)
    parallel = evaluate(policy, workers=2, **kwargs)

    assert parallel["per_episode"] == serial["per_episode"]
    assert [e["seed"] for e in parallel["per_episode"]] == list(range(1_000_020, 1_000_025))
    for k in ("successes", "success_rate", "ci95", "mean_steps", "mean_action_change"):
        assert parallel[k] == serial[k], k
    assert len(parallel["videos"]) == len(serial["videos"]) == 2
    for a, b in zip(serial["videos"], parallel["videos"]):
        assert (a["seed"], a["success"], a["phase"]) == (b["seed"], b["success"], b["phase"])
        assert len(a["frames"]) == len(b["frames"]) > 1
        assert np.array_equal(np.stack(a["frames"]), np.stack(b["frames"]))


def test_workers_are_checked_before_any_episode(lift_env):
    policy = load_policy(shipped("checkpoints", "lift_lowdim.pt"))
    with pytest.raises(ValueError, match="workers must be an int >= 1"):
        evaluate(policy, task="Lift", n_episodes=2, workers=0, progress=False)
    with pytest.raises(ValueError, match="workers > 1 makes an env in each process"):
        evaluate(policy, task="Lift", n_episodes=2, workers=2, env=lift_env, progress=False)
