"""dp_lab.runtime.pool_map, the process pool states-to-obs renders through: results come back in
order, a worker that dies is survived once (its jobs run again), a second death raises, and a job's
own exception is not retried."""

import os
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

import pytest

from dp_lab.runtime import pool_map


def _square_dying(job):
    """Square i; the worker that gets i == 2 dies, the first time only (or every time with always)."""
    i, marks, always = job
    Path(marks, f"ran_{i}_{os.getpid()}").touch()
    died = Path(marks, "died")
    if i == 2 and (always or not died.exists()):
        died.touch()
        os._exit(1)  # no exception, no cleanup: what a segfault in a renderer looks like to the pool
    if i == 3 and always == "raise":
        raise ValueError("job 3 is bad")
    return i * i


def test_results_come_back_in_order_and_a_dead_worker_is_survived_once(tmp_path):
    with pytest.warns(RuntimeWarning, match="worker process died"):
        out = list(pool_map(_square_dying, [(i, tmp_path, False) for i in range(8)], workers=2))
    assert out == [i * i for i in range(8)]
    assert (tmp_path / "died").exists()
    assert len(list(tmp_path.glob("ran_2_*"))) == 2   # job 2 ran in the pool that died, and again


def test_a_second_death_raises(tmp_path):
    with pytest.warns(RuntimeWarning), pytest.raises(BrokenProcessPool):
        list(pool_map(_square_dying, [(i, tmp_path, True) for i in range(6)], workers=2))


def test_a_jobs_own_error_is_raised_and_not_retried(tmp_path):
    with pytest.raises(ValueError, match="job 3 is bad"):
        list(pool_map(_square_dying, [(i, tmp_path, "raise") for i in (0, 1, 3, 4)], workers=2))
    assert len(list(tmp_path.glob("ran_3_*"))) == 1
