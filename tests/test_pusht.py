"""Push-T (issue 35): the task behind the course's env interface, its scripted expert, its recorder and the
sides measurement, each against the physics it claims to reflect."""

import json
import statistics

import numpy as np
import pytest

from dp_lab.sim.envs import make_env, reset_seeded
from dp_lab.sim.tasks import TASKS, get_task
from dp_lab.sim.tasks.pick import expert_rng
from dp_lab.sim.tasks.pusht import GOAL_POSE, PushT, coverage_of, keypoints, pusht_reward
from dp_lab.sim.tasks.pusht_expert import corner_error
from dp_lab.studies.pusht_sides import side_of, summarise_sides


@pytest.fixture(scope="module")
def env():
    e = make_env("PushT", camera_names=("overhead",), camera_size=96)
    yield e
    e.close()


def test_the_task_table_makes_pusht_through_make_env_with_robosuites_arguments_ignored(env):
    assert isinstance(env, PushT) and type(env).__name__ == "PushT" == TASKS["PushT"].name
    assert env.action_dim == 2 and TASKS["PushT"].control_freq == 10 and TASKS["PushT"].max_steps == 300
    assert isinstance(make_env("PushT", robot="Panda", has_offscreen_renderer=True), PushT)
    with pytest.raises(ValueError, match="no camera 'agentview'; its one camera is 'overhead'"):
        make_env("PushT", camera_names=("agentview",))
    with pytest.raises(ValueError, match="data.action_space=delta"):
        make_env("PushT", action_space="absolute")
    with pytest.raises(ValueError, match="takes no 'reward_shaping'"):
        make_env("PushT", reward_shaping=True)


def test_a_seed_is_the_same_start_and_starts_come_from_gym_pushts_ranges(env):
    a, b = reset_seeded(env, 7), reset_seeded(env, 7)
    assert all(np.array_equal(a[k], b[k]) for k in a)
    starts = np.array([reset_seeded(env, s)["agent_pos"] for s in range(30)])
    assert len({tuple(s) for s in starts}) == 30 and starts.min() >= 50 and starts.max() < 450


def test_observations_by_key_match_the_physics(env):
    obs = reset_seeded(env, 3)
    assert set(obs) == {"agent_pos", "block_pose", "block_keypoints", "overhead_image"}
    assert obs["overhead_image"].shape == (96, 96, 3) and obs["overhead_image"].dtype == np.uint8
    # the corners by key, in gym-pusht's order, are the T's corners at its pose (as a set: pymunk orders them)
    ours = {tuple(np.round(p, 3)) for p in keypoints(obs["block_pose"])}
    assert ours == {tuple(np.round(p, 3)) for p in obs["block_keypoints"].reshape(8, 2)}
    assert 0 <= obs["block_pose"][2] < 2 * np.pi


def test_set_state_puts_the_T_exactly_where_asked_and_coverage_scores_it(env):
    obs = env.set_state([100, 100, *GOAL_POSE])
    assert np.allclose(obs["block_pose"][:2], GOAL_POSE[:2], atol=1e-6) and env.coverage() > 0.999
    assert env._check_success() and get_task("PushT").phase_of(env) == "done"
    env.set_state([100, 100, GOAL_POSE[0] + 20, GOAL_POSE[1], GOAL_POSE[2]])
    assert 0.5 < env.coverage() < 0.95 and not env._check_success()
    assert np.allclose(env.get_state()[2:4], [GOAL_POSE[0] + 20, GOAL_POSE[1]])
    # the image: the format_obs flip turns it upright, so the green target sits at the centre either way
    frame = env.render_view(64)
    assert frame.shape == (64, 64, 3) and frame[32, 32, 1] > frame[32, 32, 0]
    for pose in ([276, 256, GOAL_POSE[2]], [250, 240, 0.6], [100, 400, 2.0]):   # the expert's reading from the pose alone
        env.set_state([100, 100, *pose])
        assert coverage_of(pose) == pytest.approx(env.coverage(), abs=1e-9)


def test_pusht_reward_is_gym_pushts_own_reward_and_evaluations_record_its_best(env):
    """The paper's and lerobot's Push-T score is gym-pusht's reward, min(coverage / 0.95, 1), at its best
    in an episode: ours is read off gym-pusht's own step for the same coverage, and an evaluation's
    mean_max_reward is the mean of the episodes' best reward."""
    from dp_lab.sim.evaluate import evaluate

    gym = env._env
    for pose in ([276, 256, GOAL_POSE[2]], [250, 240, 0.6], [256, 256, GOAL_POSE[2]], [100, 400, 2.0]):
        env.set_state([100, 100, *pose])
        _, reward, _, _, info = gym.step(np.array([100.0, 100.0]))   # the agent stays clear: the T does not move
        assert pusht_reward(info["coverage"]) == pytest.approx(reward, abs=1e-12)
    assert pusht_reward(0.76) == pytest.approx(0.8) and pusht_reward(0.99) == 1.0

    res = evaluate(_ToTheTarget(), task="PushT", n_episodes=4, seed_start=0, max_steps=4, env=env, progress=False)
    best = [e["max_coverage"] for e in res["per_episode"]]
    assert any(b > 0 for b in best)              # not trivially 0 = 0
    assert res["mean_max_reward"] == pytest.approx(np.mean([min(b / 0.95, 1) for b in best]))


def test_a_step_moves_the_agent_towards_its_target_and_refuses_a_bad_action(env):
    env.set_state([100, 100, 300, 300, 0.0])
    for _ in range(10):
        obs, _, done, info = env.step([200, 100])
    assert not done and abs(obs["agent_pos"][0] - 200) < 5 and "coverage" in info
    with pytest.raises(ValueError, match=r"finite \(2,\) target"):
        env.step([np.nan, 1.0])


def test_the_expert_solves_starts_and_its_first_walk_round_is_recorded():
    spec = get_task("PushT")
    env, expert = spec.make_env(), spec.make_expert()
    results = []
    for seed in range(4):
        obs = reset_seeded(env, seed + 10)
        expert.reset(obs, expert_rng(seed + 10))
        for _ in range(spec.demo_max_steps):
            obs, _, _, _ = env.step(expert.act(obs))
            if env._check_success():
                break
        results.append((env._check_success(), expert.first_side))
    assert sum(ok for ok, _ in results) >= 3
    assert all(side in ("left", "right", None) for _, side in results)
    assert corner_error(GOAL_POSE) == 0.0


def _expert_lengths(style, seeds):
    """Actions the expert of ``style`` takes to solve each start (None where it does not)."""
    spec = get_task("PushT")
    env, expert = spec.make_env(), spec.make_expert(style=style)
    lengths = []
    for seed in seeds:
        obs = reset_seeded(env, seed)
        expert.reset(obs, expert_rng(seed))
        for t in range(spec.demo_max_steps):
            obs, _, _, _ = env.step(expert.act(obs))
            if env._check_success():
                break
        lengths.append(t + 1 if env._check_success() else None)
    return lengths


def test_the_steady_expert_solves_the_same_starts_in_fewer_actions_and_collect_records_its_style(tmp_path):
    import h5py

    from dp_lab.data.collect import record_demos

    seeds = range(10, 14)
    replan, steady = _expert_lengths("replan", seeds), _expert_lengths("steady", seeds)
    assert None not in steady and sum(steady) < 0.9 * sum(n for n in replan if n), (replan, steady)
    with pytest.raises(ValueError, match="style must be one of replan, steady"):
        get_task("PushT").make_expert(style="fast")
    with pytest.raises(ValueError, match="not one of the PushT expert's styles"):
        record_demos("PushT", 1, tmp_path / "x.hdf5", style="fast", progress=False)
    out = record_demos("PushT", 1, tmp_path / "demo.hdf5", seed_start=10, style="steady", progress=False)
    assert out["steps"] == [steady[0]]
    with h5py.File(tmp_path / "demo.hdf5") as f:
        assert f["data"].attrs["dp_lab_expert_style"] == "steady"


def test_side_of_reads_the_way_round_from_the_path():
    pose = np.array([256.0, 256.0, 0.0])
    centre = np.array([256.0, 256.0 + 45.0 * 0.9])   # near the T's centroid
    r = 150.0
    # from below, counter-clockwise on the screen (y down): angle measured with -y
    ccw = [centre + r * np.array([np.cos(a), -np.sin(a)]) for a in np.linspace(-np.pi / 2, np.pi / 2, 40)]
    cw = [centre + r * np.array([np.cos(a), -np.sin(a)]) for a in np.linspace(-np.pi / 2, -3 * np.pi / 2, 40)]
    straight = [centre + np.array([0.0, 200.0 - 4 * i]) for i in range(40)]
    # clockwise on the screen: the agent, facing the T, veers left
    assert side_of(np.array(cw), pose)["side"] == "left" and side_of(np.array(ccw), pose)["side"] == "right"
    s = side_of(np.array(straight), pose)
    assert s["side"] == "neither" and s["contact_step"] is not None and not s["switched"]
    dither = ccw[:20] + ccw[:20][::-1] + cw[:20]
    assert side_of(np.array(dither), pose)["switched"]


def test_summarise_sides_counts_with_intervals():
    rows = [{"seed": 1, "side": "left", "switched": False, "success": True},
            {"seed": 1, "side": "right", "switched": False, "success": False},
            {"seed": 2, "side": "neither", "switched": True, "success": False}]
    s = summarise_sides(rows)
    assert s["left"]["count"] == 1 and s["neither"]["rate"] == pytest.approx(1 / 3)
    assert s["starts_with_both_sides"] == 1 and s["starts"] == 2 and s["success"]["ci95"][0] > 0


def test_collect_records_pusht_itself_and_to_zarr_reads_it(tmp_path):
    from dp_lab.data.collect import record_demos
    from dp_lab.data.dataset import hdf5_to_zarr, check_dataset

    out = record_demos("PushT", 2, tmp_path / "demo.hdf5", seed_start=10, progress=False)
    assert out["successes"] == 2 and len(out["steps"]) == 2 and len(out["sides"]) == 2
    buf = hdf5_to_zarr(tmp_path / "demo.hdf5", tmp_path / "pusht.zarr")
    assert {"action", "agent_pos", "block_keypoints", "block_pose"} <= set(buf.keys)
    assert buf["action"].shape[1] == 2 and len(buf.episode_ends) == 2
    check_dataset(tmp_path / "pusht.zarr", ["action", "agent_pos", "block_keypoints"], task="PushT")
    with pytest.raises(ValueError, match="data.task='Lift'"):
        check_dataset(tmp_path / "pusht.zarr", ["action"], task="Lift")
    meta = json.loads(buf.attrs["env_args"])
    assert meta["env_name"] == "PushT"
    with pytest.raises(ValueError, match="records its expert as it is"):
        record_demos("PushT", 1, tmp_path / "noisy.hdf5", action_noise=0.1, progress=False)


def test_the_page_drives_pusht_by_mouse_and_the_saved_demo_replays_to_its_coverage(browser, tmp_path):
    import h5py

    from dp_lab.teleop.server import TeleopServer

    out = tmp_path / "pusht_human.hdf5"
    srv = TeleopServer(port=0, task="PushT", out=out, size=256)
    try:
        page = browser.new_page()
        errors = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(srv.url)
        page.wait_for_function("window.dpTeleop && window.dpTeleop.frames > 0 && window.dpTeleop.pointer", timeout=30000)
        status = lambda: page.evaluate("window.dpTeleop.status")
        box = page.locator(".dp-teleop-view").bounding_box()
        at = lambda p: (box["x"] + p[0] / 512 * box["width"], box["y"] + p[1] / 512 * box["height"])
        agent, block = np.array(status()["eef"]), srv.session.obs["block_pose"][:2]
        page.mouse.move(*at(agent))
        page.mouse.down()
        for f in np.linspace(0, 1, 40):                       # from the agent through the T's origin: it pushes
            page.mouse.move(*at(agent + f * 1.3 * (block - agent)))
            page.wait_for_timeout(60)
        page.wait_for_function("window.dpTeleop.status.steps >= 20", timeout=30000)
        page.mouse.up()
        page.wait_for_function("window.dpTeleop.status.active === false")
        steps = status()["steps"]
        assert "coverage" in page.inner_text(".dp-teleop-status")
        assert page.is_disabled(".dp-teleop-save")               # not a success: not offered
        page.check(".dp-teleop-force")
        page.click(".dp-teleop-save")
        page.wait_for_function("window.dpTeleop.status.saved.human === 1")
        assert "saved demo 1" in page.inner_text(".dp-teleop-message") and errors == []
    finally:
        srv.close()
    with h5py.File(out) as f:
        g = f["data/demo_1"]
        states, actions, cover = g["states"][()], g["actions"][()], float(g.attrs["coverage"])
        assert g.attrs["source"] == "human" and g.attrs["device"] == "mouse" and len(actions) == steps
        assert g["obs/agent_pos"].shape == (steps, 2)
    assert np.abs(states[-1, 2:] - states[0, 2:]).max() > 1.0      # the T was pushed
    env = PushT()
    env.set_state(states[0])
    for a in actions:                                              # the demo replays from its first state
        env.step(a)
    assert env.coverage() == pytest.approx(cover, abs=1e-3)


def test_notebook_09_says_what_its_json_holds():
    """Every number notebook 09 gives a learner, against the shipped JSON it comes from; and a difference
    is called one only where the intervals separate."""
    from pathlib import Path

    from claims import apart, says, text_of

    root = Path(__file__).resolve().parents[1]
    nb = root / "notebooks" / "09_pusht.ipynb"
    rec = json.loads((root / "data" / "pusht" / "record.json").read_text())
    ck = json.loads((root / "data" / "checkpoints" / "pusht_lowdim.json").read_text())
    study = json.loads((root / "data" / "studies" / "pusht_sides.json").read_text())
    curve = json.loads((root / "data" / "studies" / "pusht" / "pusht_lowdim_curve.json").read_text())
    dp, rg = (next(p for p in study["policies"] if p["name"] == n) for n in ("diffusion", "regression"))
    ds, ev, e = rec["demo_sides"], ck["eval"], rec["expert"]
    at = {p["step"]: p for p in curve["points"]}
    reward = lambda r: np.mean([pusht_reward(p["max_coverage"]) for p in r])      # the paper's and lerobot's score
    assert e["successes"] / e["attempts"] >= 0.95 and min(ds["left"], ds["right"]) >= 0.3 * rec["episodes"]
    assert demo_sides_of_shipped() == {k: ds[k] for k in ("left", "right", "neither")}
    said = [f"**{e['successes']} of its {e['attempts']} attempts**", f"clockwise (\"left\") in {ds['left']}",
            f"counter-clockwise (\"right\") in {ds['right']}", f"**{ev['successes']}/50**",
            f"**mean max coverage of {ev['mean_max_coverage']:.3f}**",
            f"that scale ours is **{reward(ck['eval_per_episode']):.3f}**",
            f"left in {dp['left']['count']} and right in "
            f"{dp['right']['count']} of its {dp['rollouts']} rollouts, within noise of each other",
            f"straight at the T** in {rg['neither']['count']} of its {rg['rollouts']}",
            f"solves **{rg['success']['count']}**, against {dp['success']['count']}",
            f"Only {dp['starts_with_both_sides']} of the 10 starts saw both sides",
            f"then {at[4000]['successes']} and {at[6000]['successes']} of 20 at 4,000 and 6,000: the last two within noise",
            f"At 1,000 steps the shipped run's curve read **{at[1000]['successes']}/20**"]
    says(nb, said)
    assert not apart(dp["left"], dp["right"]) and apart(dp["neither"], rg["neither"]) and apart(dp["right"], rg["right"])
    assert apart(dp["success"], rg["success"]) and not apart(at[4000], at[6000])
    assert "the intervals separate" in text_of(nb) and dp["switched"]["count"] == 0 == rg["switched"]["count"]
    assert ck["curve"]["picked_step"] == max(curve["points"], key=lambda p: (p["successes"], p["step"]))["step"]
    assert ck["train"]["wall_seconds"] <= 30 * 60      # the budget for the state policy
    says(nb, [f"this run had {round(ck['train']['final_metrics']['epoch'])}, over the {ck['data']['train_episodes']} training demos"])
    long = {p["step"]: p for p in json.loads((root / "data" / "studies" / "pusht" /
                                              "pusht_lowdim_12k_curve.json").read_text())["points"]}
    says(nb, [f"read {long[4000]['successes']}, {long[8000]['successes']} and {long[12000]['successes']} of 20 at "
              f"4,000, 8,000 and 12,000 steps, within noise of each other",
              f"rose from {long[4000]['mean_max_coverage']:.2f} to {long[8000]['mean_max_coverage']:.2f} and "
              f"{long[12000]['mean_max_coverage']:.2f}"])
    assert not apart(long[4000], long[8000]) and not apart(long[8000], long[12000])
    # the wider U-Net at the same steps: within noise of the shipped policy, on success and on coverage paired by episode
    wide = json.loads((root / "data" / "studies" / "pusht" / "pusht_lowdim_wide_eval.json").read_text())
    wide_curve = json.loads((root / "data" / "studies" / "pusht" / "pusht_lowdim_wide_curve.json").read_text())
    assert wide["seed_start"] == ev["seed_start"] and wide["episodes"] == 50 and wide["train_precision"] == "fp32"
    assert wide["checkpoint"].endswith("snapshots/step_00006000.pt") and wide_curve["best"]["step"] == 6000
    assert [p["successes"] for p in wide_curve["points"]] == [0, 0, 0, 0, 9, 9]
    assert not apart(wide, ev)
    cov = {e["seed"]: e["max_coverage"] for e in ck["eval_per_episode"]}
    diff = [e["max_coverage"] - cov[e["seed"]] for e in wide["per_episode"]]
    half = 1.96 * statistics.stdev(diff) / len(diff) ** 0.5
    assert statistics.mean(diff) - half < 0 < statistics.mean(diff) + half                # "within noise", paired
    says(nb, [f"solved {wide['successes']} of the 50 evaluation episodes", f"mean max coverage of {wide['mean_max_coverage']:.2f}, "
              f"within noise of the shipped policy's {ev['successes']} and {ev['mean_max_coverage']:.2f}"])
    says(root / "docs" / "results.md", [f"50 episodes score {reward(ck['eval_per_episode']):.3f} (the wider U-Net's below, "
                                        f"{reward(wide['per_episode']):.3f})",
                                        f"**{wide['successes']}/50 = 42% (29-56%), mean max coverage {wide['mean_max_coverage']:.3f}**",
                                        "+0.02, -0.05 to +0.09 at 95%"])
    # the baseline trained four times as long still averages; its 3,000-step row is the sides study's own
    reg = {r["steps"]: r for r in json.loads((root / "data" / "studies" / "pusht" /
                                              "pusht_regression_steps.json").read_text())["rows"]}
    straight_starts = sum(all(r["side"] == "neither" for r in rg["rows"] if r["seed"] == s) for s in study["starts"])
    assert reg[3000]["neither"] == straight_starts and reg[3000]["success"] == 0 == rg["success"]["count"]
    says(nb, [f"trained four times as long (12,000 steps, `data/studies/pusht/pusht_regression_steps.json`) it "
              f"still went straight from {reg[12000]['neither']} of the 10 starts and solved {reg[12000]['success']}"])
    # the image policy's miss, as its curve and evaluation hold it
    img = json.loads((root / "data" / "studies" / "pusht" / "pusht_image_curve.json").read_text())
    img_ev = json.loads((root / "data" / "studies" / "pusht" / "pusht_image_eval.json").read_text())
    pts = {p["step"]: p for p in img["points"]}
    last = max(pts)
    assert img_ev["config"] == "pusht_image" and img_ev["camera_size"] == 96 and img_ev["episodes"] == 50
    assert pts[last]["train_seconds"] <= 60 * 60 and all(p["successes"] == 0 for p in pts.values())
    says(nb, [f"for {last:,} steps, {pts[last]['train_seconds'] / 60:.0f} minutes on 2 cores",
              f"It solved {pts[last]['successes']} of 20 study episodes at every",
              f"never above {max(p['mean_max_coverage'] for p in pts.values()):.2f}",
              f"{img_ev['successes']} of the 50 evaluation episodes with a mean max coverage of {img_ev['mean_max_coverage']:.3f}",
              f"{last:,} steps of 64 windows is {last * 64 // 1000} thousand",
              f"2,000 steps of 256 (512 thousand), where its own curve still read {at[2000]['successes']}/20"])
    assert last * 64 < 2000 * 256 and at[2000]["successes"] == 0


def test_the_results_page_measures_the_demos_last_stretch_from_the_shipped_buffer():
    """docs/results.md's Push-T suspect, recomputed: the steps a demo spends after its T first covers 80%
    (and 90%) of the target, the agent's travel there, and where the shipped policy's failures stop."""
    from pathlib import Path

    import zarr
    from claims import says

    root = Path(__file__).resolve().parents[1]
    z = zarr.open(str(root / "data" / "pusht" / "pusht.zarr"), mode="r")
    pose, agent, ends = z["data/block_pose"][:], z["data/agent_pos"][:], z["meta/episode_ends"][:]
    after = {0.8: [], 0.9: []}
    travel = []
    for s, e in zip(np.r_[0, ends[:-1]], ends):
        cov = np.array([coverage_of(p) for p in pose[s:e]])
        for level in after:
            after[level].append(e - s - (int(np.argmax(cov >= level)) if (cov >= level).any() else e - s))
        a = agent[e - after[0.8][-1]:e]
        travel.append(np.linalg.norm(np.diff(a, axis=0), axis=1).sum())
    total = int(ends[-1])
    ck = json.loads((root / "data" / "checkpoints" / "pusht_lowdim.json").read_text())
    failed = [p["max_coverage"] for p in ck["eval_per_episode"] if not p["success"]]
    says(root / "docs" / "results.md", [
        f"the last {np.mean(after[0.8]):.1f} steps of a demo on average (median {np.median(after[0.8]):.1f}; "
        f"{sum(after[0.8]) / total:.0%} of all steps)", f"and {np.mean(after[0.9]):.1f} ({sum(after[0.9]) / total:.0%}) after 90%",
        f"the agent travels {np.mean(travel):.0f} px on average",
        f"of the shipped policy's {len(failed)} failed evaluation episodes, {sum(0.8 <= c < 0.95 for c in failed)} reach",
        f"(the highest {max(failed):.2f}), and {sum(c < 0.8 for c in failed)} stay below 0.80"])


def demo_sides_of_shipped():
    from pathlib import Path

    from dp_lab.studies.pusht_sides import demo_sides

    s = demo_sides(Path(__file__).resolve().parents[1] / "data" / "pusht" / "pusht.zarr")
    return {k: s[k] for k in ("left", "right", "neither")}


def test_the_shipped_buffer_regenerates_from_its_seeds(tmp_path):
    """Seeds mean something: recording seed 0 again gives the shipped buffer's first demo, action for action."""
    from pathlib import Path

    from dp_lab.data.collect import record_demos
    from dp_lab.data.replay_buffer import ReplayBuffer

    record_demos("PushT", 1, tmp_path / "demo.hdf5", seed_start=0, progress=False)
    import h5py
    with h5py.File(tmp_path / "demo.hdf5") as f:
        new = f["data/demo_1/actions"][()]
    buf = ReplayBuffer.open(Path(__file__).resolve().parents[1] / "data" / "pusht" / "pusht.zarr")
    old = buf["action"][: int(buf.episode_ends[0])]
    np.testing.assert_allclose(new, old, atol=1e-9)


class _ToTheTarget:
    """A stand-in policy that reads the camera and the agent and walks the agent to the target's centre."""

    n_obs_steps, n_action_steps, obs_keys = 2, 4, ("agent_pos", "overhead_image")
    shapes = {"agent_pos": 2, "overhead_image": [96, 96, 3]}             # as a DiffusionPolicy records them
    cfg = type("Cfg", (), {"obs": type("Obs", (), {"image_keys": ("overhead_image",)})})
    seen: list = []

    def reset(self):
        pass

    def predict_action(self, obs):
        import torch
        self.seen.append(tuple(obs["overhead_image"].shape))
        goal = torch.tensor(GOAL_POSE[:2], dtype=torch.float32).expand(1, self.n_action_steps, 2)
        return {"action": goal, "action_pred": goal}


def test_the_sides_rollouts_give_a_policy_the_cameras_it_reads():
    """rollout_sides makes each episode's env with the policy's cameras (an image policy sees its frames)."""
    from dp_lab.studies.pusht_sides import rollout_sides

    policy = _ToTheTarget()
    rows = rollout_sides(policy, [2_100_000], rollouts=1, max_steps=8)
    assert policy.seen and set(policy.seen) == {(1, 2, 96, 96, 3)}
    assert rows[0]["steps"] == 8 and rows[0]["side"] in ("left", "right", "neither")
    assert len(rows[0]["path"]) >= 2


def test_the_steady_experts_demos_and_policy_read_as_the_results_page_says():
    """docs/results.md's steadier-expert run: its demos' length, last stretch and sides, its curve, and its pick
    against the shipped policy on the same 50 evaluation episodes (within noise; the pairs and coverage)."""
    import math
    from collections import Counter
    from pathlib import Path

    from claims import apart, says

    root = Path(__file__).resolve().parents[1]
    study = root / "data" / "studies" / "pusht"
    demos = json.loads((study / "pusht_steady_demos.json").read_text())["buffers"]
    curve = json.loads((study / "pusht_steady_curve.json").read_text())
    new = json.loads((study / "pusht_steady_eval.json").read_text())
    old = json.loads((root / "data" / "checkpoints" / "pusht_lowdim.json").read_text())
    steady, replan = demos["steady"], demos["replan"]
    assert steady["demos"] == 200 and steady["mean_len"] < replan["mean_len"] and steady["after80"] < replan["after80"]
    assert min(steady["sides"]["left"], steady["sides"]["right"]) >= 0.3 * steady["demos"]    # "each side over 30% still"
    pts = curve["points"]
    assert [p["successes"] for p in pts] == [0, 0, 0, 4, 10, 9]
    inside = [p for p in pts if p["train_seconds"] <= 1800]
    assert max(inside, key=lambda p: (p["successes"], p["step"]))["step"] == 4000 == curve["best"]["step"]
    assert new["seed_start"] == old["eval"]["seed_start"] and not apart(new, old["eval"])      # "within noise"
    was = {e["seed"]: e for e in old["eval_per_episode"]}
    pairs = Counter((was[e["seed"]]["success"], e["success"]) for e in new["per_episode"])
    n, k = pairs[(False, True)] + pairs[(True, False)], pairs[(True, False)]
    sign_p = 2 * sum(math.comb(n, i) for i in range(k + 1)) / 2 ** n
    diff = np.array([e["max_coverage"] - was[e["seed"]]["max_coverage"] for e in new["per_episode"]])
    half = 1.96 * diff.std(ddof=1) / np.sqrt(len(diff))
    assert diff.mean() - half < 0 < diff.mean() + half                                           # the coverage: within noise
    failed = [e["max_coverage"] for e in new["per_episode"] if not e["success"]]
    coverages = "/".join(f"{p['mean_max_coverage']:.2f}" for p in pts)
    says(root / "docs" / "results.md", [
        f"{steady['demos']} of 200 attempts solved, {steady['mean_len']:.1f} actions a demo (the shipped {replan['mean_len']:.1f}",
        f"left {steady['sides']['left']}, right {steady['sides']['right']} and straight {steady['sides']['neither']}",
        f"{steady['after80']:.1f} steps a demo after 80% coverage ({replan['after80']:.1f} before), with the same "
        f"{steady['travel80']:.0f} px", f"mean max coverage {coverages}, and its pick", "0/0/0/4/10/9 of 20",
        f"**{new['successes']}/50 = {new['success_rate']:.0%} ({new['ci95'][0]:.0%}-{new['ci95'][1]:.0%}), mean max coverage "
        f"{new['mean_max_coverage']:.3f}** (reward {new['mean_max_reward']:.3f})".replace("%-", "-"),
        f"{pairs[(False, True)]} only the new policy solves and {k} only the shipped one (sign test p = {sign_p:.3f})",
        f"the coverage moves {diff.mean():+.2f} ({diff.mean() - half:+.2f} to {diff.mean() + half:+.2f})".replace("moves +", "moves "),
        f"Of its {len(failed)} failures {sum(0.8 <= c < 0.95 for c in failed)} peak between 0.80 and 0.95 and "
        f"{sum(c < 0.8 for c in failed)} stay below"])


def test_the_steady_demos_given_the_30_minutes_read_as_the_results_page_says():
    """The same demos, 11,000 steps inside 30 logged minutes: its curve, its pick by the rule, and the 50
    evaluation episodes against the shipped policy (apart; the pairs; the coverage within noise)."""
    import math
    from collections import Counter
    from pathlib import Path

    from claims import apart, says

    root = Path(__file__).resolve().parents[1]
    curve = json.loads((root / "data/studies/pusht/pusht_steady_11k_curve.json").read_text())
    new = json.loads((root / "data/studies/pusht/pusht_steady_11k_eval.json").read_text())
    old = json.loads((root / "data/checkpoints/pusht_lowdim.json").read_text())
    pts = curve["points"]
    assert [p["successes"] for p in pts] == [0, 0, 0, 3, 6, 13, 13] and pts[-1]["train_seconds"] <= 1800
    assert max(pts, key=lambda p: (p["successes"], p["step"]))["step"] == 11000
    assert curve["status"] == "plateaued" and curve["plateau"]["step"] == 8000                 # "level from step 8,000"
    assert new["success_rate"] >= 0.60 and apart(new, old["eval"]) and new["seed_start"] == old["eval"]["seed_start"]
    was = {e["seed"]: e for e in old["eval_per_episode"]}
    pairs = Counter((was[e["seed"]]["success"], e["success"]) for e in new["per_episode"])
    assert (pairs[(False, True)], pairs[(True, False)]) == (17, 1)
    assert round(2 * sum(math.comb(18, i) for i in range(2)) / 2 ** 18, 4) == 0.0001
    diff = np.array([e["max_coverage"] - was[e["seed"]]["max_coverage"] for e in new["per_episode"]])
    half = 1.96 * diff.std(ddof=1) / np.sqrt(len(diff))
    says(root / "docs" / "results.md", [
        "0/0/0/3/6/13/13 of 20", "level from step 8,000 (plateaued by the curve tool's rule", f"{pts[-1]['train_seconds'] / 60:.1f} logged minutes",
        f"**{new['successes']}/50 = {new['success_rate']:.0%} ({new['ci95'][0]:.0%}-{new['ci95'][1]:.0%}), mean max coverage "
        f"{new['mean_max_coverage']:.3f}** (reward\n  {new['mean_max_reward']:.3f})".replace("%-", "-").replace("\n  ", " "),
        f"the coverage {diff.mean():+.2f} ({diff.mean() - half:+.2f} to {diff.mean() + half:+.2f})"])
