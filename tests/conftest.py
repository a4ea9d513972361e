"""Fixtures shared by the simulator tests: one Lift and one Stack env per test module."""

import pytest


@pytest.fixture(scope="module")
def lift_env():
    from dp_lab.sim.envs import make_env
    env = make_env("Lift")
    yield env
    env.close()


@pytest.fixture(scope="module")
def stack_env():
    from dp_lab.sim.envs import make_env
    env = make_env("Stack")
    yield env
    env.close()
