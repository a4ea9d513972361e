"""The task table (dp_lab.sim.tasks): one record per task, read by collect, evaluate and the CLI."""

import numpy as np
import pytest

from dp_lab.sim.envs import format_obs, make_env
from dp_lab.sim.tasks.lift import LiftExpert, MyCobotLiftExpert
from dp_lab.sim.tasks.stack import StackExpert
from dp_lab.sim.tasks.pick import run_episode
from dp_lab.sim.rollout import DEFAULT_MAX_STEPS
from dp_lab.sim.tasks import TASKS, get_task

ROBOSUITE = [t for t in TASKS.values() if t.make_env is None]   # every task but Push-T


def test_the_table_holds_what_the_course_used_before_it():
    """The values Lift and Stack had before the table (the shipped checkpoints' replay tests show the
    behaviour is unchanged too)."""
    assert {n: (t.max_steps, t.demo_max_steps, t.failure_phases) for n, t in TASKS.items()} == {
        "Lift": (200, 150, False), "Stack": (400, 300, True), "PickPlaceCan": (400, 300, True),
        "NutAssemblySquare": (400, 300, True), "PushT": (300, 300, False)}
    assert DEFAULT_MAX_STEPS == {"Lift": 200, "Stack": 400, "PickPlaceCan": 400, "NutAssemblySquare": 400, "PushT": 300}
    assert type(get_task("Lift").make_expert()) is LiftExpert
    assert type(get_task("Lift").make_expert("MyCobot")) is MyCobotLiftExpert
    assert type(get_task("Stack").make_expert("Panda")) is StackExpert
    from dp_lab.config import CAMERAS, LIFT_LOWDIM
    for t in ROBOSUITE:
        assert t.lowdim_keys == LIFT_LOWDIM and tuple(f"{c}_image" for c in t.cameras) == CAMERAS
        assert t.phases[-1] == "done" and len(set(t.phases)) == len(t.phases)
        assert t.max_steps > t.demo_max_steps   # a policy gets more time than an expert's attempt
    # Push-T (tests/test_pusht.py): 300 actions at 10 Hz for both, as gym-pusht and lerobot evaluate it
    assert get_task("PushT").make_env is not None and get_task("PushT").phases[-1] == "done"
    with pytest.raises(ValueError, match="no scripted 'Stack' expert for robot 'MyCobot'; it has: Lift"):
        get_task("Stack").make_expert("MyCobot")
    with pytest.raises(ValueError, match="task 'Door'; there are: Lift, Stack, PickPlaceCan, NutAssemblySquare, PushT"):
        get_task("Door")


@pytest.mark.parametrize("name", sorted(t.name for t in ROBOSUITE))   # Push-T's: tests/test_pusht.py
def test_each_tasks_expert_solves_it_and_its_tracker_sees_done(name):
    task = get_task(name)
    env = make_env(task.name, **task.env_kwargs)
    try:
        tracker = task.tracker()
        out = run_episode(env, task.make_expert(), seed=3, max_steps=task.demo_max_steps)
        tracker(env)
        assert out["success"] and out["steps"] < task.demo_max_steps
        assert tracker.furthest == "done" == task.phase_of(env)
        obs = format_obs(env._get_observations())   # the keys the datasets store
        assert all(k in obs for k in task.lowdim_keys)
    finally:
        env.close()


def test_the_cli_offers_the_tables_tasks():
    from dp_lab.__main__ import build_parser
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    collect = sub.choices["collect"]
    task_arg = next(a for a in collect._actions if a.dest == "task")
    assert sorted(task_arg.choices) == sorted(TASKS)


@pytest.mark.parametrize("name,seed", [("PickPlaceCan", 11), ("NutAssemblySquare", 11)])
def test_benchmark_phases_come_in_order_along_the_expert_and_read_only_their_task(lift_env, name, seed):
    from dp_lab.sim.envs import reset_seeded
    from dp_lab.sim.tasks.pick import expert_rng

    task = get_task(name)
    env = make_env(task.name)
    try:
        obs = reset_seeded(env, seed)
        expert = task.make_expert()
        expert.reset(obs, expert_rng(seed))
        seen = [task.phase_of(env)]
        for _ in range(task.demo_max_steps):
            obs, *_ = env.step(expert.act(obs))
            seen.append(task.phase_of(env))
            if expert.done:
                break
        firsts = [seen.index(p) for p in task.phases]       # every phase is reached, in order
        assert firsts == sorted(firsts) and seen[-1] == "done" and seen[0] == "grasp"
        if name == "PickPlaceCan":
            assert expert.goal[0] > 0.1 and expert.goal[1] > 0.28   # it aims inside the can's quadrant
    finally:
        env.close()
    with pytest.raises(ValueError, match=f"not robosuite's {name}"):
        task.phase_of(lift_env)


def test_the_square_expert_turns_the_nut_square_to_the_peg():
    """The hole leaves 6.75 mm a side only when the nut is square to the peg: the expert turns it to
    the nearest of its three reachable headings before it lowers it."""
    from dp_lab.sim.envs import reset_seeded
    from dp_lab.sim.tasks.pick import expert_rng, quat_to_mat, wrap, yaw_of
    from dp_lab.sim.tasks.square import SquareExpert

    env = make_env("NutAssemblySquare")
    try:
        for seed in (0, 5):
            obs = reset_seeded(env, seed)
            expert = SquareExpert()
            expert.reset(obs, expert_rng(seed))
            while expert.phase != "place":
                obs, *_ = env.step(expert.act(obs))
            yaw = yaw_of(quat_to_mat(obs["SquareNut_quat"]))
            assert min(abs(wrap(yaw - h)) for h in SquareExpert.HEADINGS) < np.deg2rad(4)
            assert np.linalg.norm(obs["SquareNut_pos"][:2] - [0.23, 0.10]) < 0.005
    finally:
        env.close()


def test_square_mh_style_mixes_three_operators_and_the_worse_one_recovers():
    """mh-like demos: per demo one of three operators; "worse" lands the nut on the peg's top first,
    sees it stall, lifts and lines it up again, and still succeeds."""
    from dp_lab.sim.tasks.pick import expert_rng
    from dp_lab.sim.tasks.square import SquareExpert

    operators = {}
    for seed in range(30):
        e = SquareExpert(style="mh")
        e.reset({"SquareNut_pos": np.array([0.0, 0.0, 0.83]), "SquareNut_quat": np.array([0, 0, 0, 1.0]),
                 "robot0_eef_quat": np.array([1.0, 0, 0, 0]), "robot0_eef_pos": np.zeros(3)}, expert_rng(seed))
        operators.setdefault(e.operator, seed)
        assert SquareExpert.operator_of(seed) == e.operator   # a file's mix reads back from its seeds
        assert SquareExpert.operator_of(seed, style="ph") == "better"
    assert sorted(operators) == ["better", "okay", "worse"]
    with pytest.raises(ValueError, match="style must be one of ph, mh"):
        SquareExpert(style="expert")
    env = make_env("NutAssemblySquare")
    try:
        seed = operators["worse"]
        out = run_episode(env, SquareExpert(style="mh"), seed, max_steps=600)
        assert out["success"] and out["retries"] >= 1
    finally:
        env.close()


def test_collect_refuses_a_style_the_expert_does_not_have(tmp_path):
    from dp_lab.data.collect import record_demos

    with pytest.raises(ValueError, match="style 'mh' is not one of the Lift expert's styles \\(it has none\\)"):
        record_demos("Lift", 1, tmp_path / "d.hdf5", style="mh")
    assert not (tmp_path / "d.hdf5").exists()


def test_collect_records_keyboard_like_demos_one_key_at_a_time(tmp_path):
    """The summer report's demos came from robosuite's keyboard teleop: ``keyboard=True`` records the
    expert through KeyboardLikeExpert, and the file says so."""
    import h5py

    from dp_lab.data.collect import record_demos
    from dp_lab.sim.tasks.keyboard import KEYBOARD_STEPS

    out = record_demos("Lift", 1, tmp_path / "kb.hdf5", max_steps=400, keyboard=True, progress=False)
    smooth = record_demos("Lift", 1, tmp_path / "smooth.hdf5", progress=False)
    assert out["seeds"] == smooth["seeds"] == [0] and out["steps"][0] > 2 * smooth["steps"][0]
    with h5py.File(tmp_path / "kb.hdf5") as f:
        demo = f["data/demo_1"]
        assert demo.attrs["device"] == "keyboard-like" and demo.attrs["source"] == "scripted"
        arm = demo["actions"][:, :6]
    pressed = np.abs(arm[:, :3]) > 0
    assert pressed.sum(1).max() == 1 and pressed.any(1).mean() > 0.5   # one translation key at most, and often one
    assert set(np.round(np.abs(arm[:, :3][pressed]), 6)) == {KEYBOARD_STEPS["pos_step"]}
    assert not (pressed.any(1) & (arm[:, 5] != 0)).any()   # the yaw key only when no translation key is down
