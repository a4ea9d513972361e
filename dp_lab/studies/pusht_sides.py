"""Push-T's two modes, measured: which way round the T each rollout goes, and whether it commits.

From a start where the first push is on the far side of the T, and the walls leave both ways round
open with neither clearly shorter (the starts where the scripted expert tosses a coin,
:meth:`~dp_lab.sim.tasks.pusht_expert.PushTExpert.ways_round`), the agent must go round the T on
the left or on the right. A policy that averages the two modes goes straight at the T instead.

Each rollout is read from the agent's path up to its first touch of the T (the T does not move
before it)::

    swept = the angle the agent turns through about the T's centre, counter-clockwise on the screen > 0
    side  = "left" if swept < -45 deg (clockwise: the agent, facing the T, veers left), "right" if
            swept > +45 deg, else "neither" (straight in)
    switched = it turned more than 30 deg one way, then more than 30 deg back: no commitment

Rollouts differ only in the policy's sampling noise (``noise_seed``) from the same start, so a
diffusion policy may take both sides across rollouts; a deterministic regression policy always
gives the same rollout from the same start, so its rollouts differ only across starts.

    python -m dp_lab study pusht-sides --checkpoint data/checkpoints/pusht_lowdim.pt --dataset data/pusht/pusht.zarr \\
        --episodes 10 --rollouts 10 --json data/studies/pusht_sides.json --plot data/studies/pusht_sides.png
"""

from __future__ import annotations

import numpy as np

__all__ = ["both_sides_starts", "side_of", "demo_sides", "rollout_sides", "summarise_sides", "draw_scene", "plot_paths",
           "sides_study", "plot_sides", "SIDE_DEG", "SWITCH_DEG", "STARTS_FROM"]

SIDE_DEG, SWITCH_DEG = 45.0, 30.0
STARTS_FROM = 2_100_000        # study seeds (dp_lab.sim.envs): never a demo's or an evaluation episode's


def both_sides_starts(n: int, seed_start: int = STARTS_FROM, max_tries: int = 2000) -> list[int]:
    """The first ``n`` seeds from ``seed_start`` whose start leaves both ways round the T valid."""
    from ..sim.envs import reset_seeded
    from ..sim.tasks import get_task
    from ..sim.tasks.pick import expert_rng

    spec = get_task("PushT")
    env, expert = spec.make_env(), spec.make_expert()
    found = []
    for seed in range(seed_start, seed_start + max_tries):
        obs = reset_seeded(env, seed)
        expert.reset(obs, expert_rng(seed))
        if expert.ways_round(obs)["coin"]:
            found.append(seed)
            if len(found) == n:
                return found
    raise RuntimeError(f"only {len(found)} both-sides starts in {max_tries} seeds from {seed_start}")


def _turns(path, centre) -> np.ndarray:
    rel = np.asarray(path, float)[:, :2] - np.asarray(centre, float)
    ang = np.arctan2(-rel[:, 1], rel[:, 0])     # screen y points down: counter-clockwise on the screen > 0
    return np.concatenate([[0.0], np.cumsum((np.diff(ang) + np.pi) % (2 * np.pi) - np.pi)])


def side_of(path, block_pose) -> dict:
    """{"side", "swept_deg", "switched", "contact_step"} of an agent ``path`` (N, 2) about a T at rest at
    ``block_pose``, up to the first step the agent touches it (the whole path if it never does)."""
    from shapely.geometry import Point, Polygon

    from ..sim.tasks.pusht import AGENT_RADIUS, keypoints
    from ..sim.tasks.pusht_expert import OUTLINE

    t = Polygon(keypoints(block_pose)[OUTLINE])
    touch = next((i for i, p in enumerate(path) if t.distance(Point(p[:2])) <= AGENT_RADIUS + 1.0), None)
    turns = np.degrees(_turns(path[: (touch if touch is not None else len(path)) + 1], t.centroid.coords[0]))
    swept = float(turns[-1])
    side = "right" if swept > SIDE_DEG else "left" if swept < -SIDE_DEG else "neither"
    # switched: the running turn went past +SWITCH_DEG and past -SWITCH_DEG relative to an earlier extreme
    hi, lo = np.maximum.accumulate(turns), np.minimum.accumulate(turns)
    switched = bool(np.any((hi - turns > SWITCH_DEG) & (hi > SWITCH_DEG)) or
                    np.any((turns - lo > SWITCH_DEG) & (lo < -SWITCH_DEG)))
    return {"side": side, "swept_deg": swept, "switched": switched, "contact_step": touch}


def demo_sides(dataset) -> dict:
    """The sides the demos in a Push-T replay buffer (or image hdf5) take, read by :func:`side_of` as a
    policy's rollouts are: {"demos", "left", "right", "neither" (each a count), "per_demo": [side]}."""
    from ..data.dataset import open_replay_buffer

    buf = open_replay_buffer(dataset, progress=False)
    ends = np.asarray(buf.episode_ends)
    agent, pose = np.asarray(buf["agent_pos"]), np.asarray(buf["block_pose"])
    sides = [side_of(agent[a:b], pose[a])["side"] for a, b in zip(np.r_[0, ends[:-1]], ends)]
    return {"demos": len(sides), **{k: sides.count(k) for k in ("left", "right", "neither")}, "per_demo": sides}


def _play(job):
    policy, seed, noise_seed, max_steps, cameras, camera_size = job
    from ..runtime import torch_threads
    from ..sim.envs import make_env, reset_seeded
    from ..sim.rollout import run_rollout

    env = make_env("PushT", camera_names=cameras, camera_size=camera_size)   # the cameras the policy reads
    pose = reset_seeded(env, seed)["block_pose"]
    with torch_threads(1):
        r = run_rollout(env, policy, seed, max_steps, noise_seed=noise_seed, on_step=None)
    cover = env.coverage()
    env.close()
    side = side_of(r["eef_pos"], pose)
    touch = side["contact_step"]
    path = r["eef_pos"][: len(r["eef_pos"]) if touch is None else touch + 1, :2]   # what the side was read from
    return {"seed": int(seed), "noise_seed": int(noise_seed), "success": bool(r["success"]), "steps": int(r["steps"]),
            "final_coverage": float(cover), "path": path.round().astype(int).tolist(), **side}   # in whole px


def rollout_sides(policy, seeds, rollouts: int, max_steps: int = 300, workers: int = 1) -> list[dict]:
    """Every (start, noise seed) rollout of ``policy``: its side, whether it switched, success, and its
    agent's path up to the first touch of the T (whole px), the part the side is read from."""
    from ..runtime import pool_map
    from ..sim.interface import camera_names_for, camera_size_of

    cameras = camera_names_for(policy.obs_keys)
    size = camera_size_of(policy, default=96) if cameras else 96
    jobs = [(policy, s, 1000 * k + s % 1000, max_steps, cameras, size) for s in seeds for k in range(rollouts)]
    if workers == 1:
        return [_play(j) for j in jobs]
    return list(pool_map(_play, jobs, workers))


def summarise_sides(rows: list[dict]) -> dict:
    """Counts and Wilson intervals of each side, of switching and of success; and how many starts saw both sides."""
    from ..sim.evaluate import wilson_interval

    n = len(rows)
    out = {"rollouts": n, "starts": len({r["seed"] for r in rows})}
    for name, hits in (("left", [r["side"] == "left" for r in rows]), ("right", [r["side"] == "right" for r in rows]),
                       ("neither", [r["side"] == "neither" for r in rows]), ("switched", [r["switched"] for r in rows]),
                       ("success", [r["success"] for r in rows])):
        k = int(sum(hits))
        out[name] = {"count": k, "rate": k / n, "ci95": list(wilson_interval(k, n))}
    by_start: dict[int, set] = {}
    for r in rows:
        by_start.setdefault(r["seed"], set()).add(r["side"])
    out["starts_with_both_sides"] = sum({"left", "right"} <= s for s in by_start.values())
    return out


def draw_scene(ax, block_pose, rows: list[dict], title: str = ""):
    """The target, a T at ``block_pose`` and each row's agent ``path``, coloured by its ``side`` and drawn
    solid where its episode was solved (``success``), dashed where not."""
    from matplotlib.patches import Polygon as Patch

    from ..sim.tasks.pusht import GOAL_POSE, keypoints
    from ..sim.tasks.pusht_expert import OUTLINE

    ax.add_patch(Patch(keypoints(GOAL_POSE)[OUTLINE], color="lightgreen", alpha=0.6))
    ax.add_patch(Patch(keypoints(block_pose)[OUTLINE], color="slategray", alpha=0.8))
    colours = {"left": "tab:blue", "right": "tab:orange", "neither": "tab:red"}
    for r in rows:   # the colour is the side; solid if the episode was solved, dashed if not
        p = np.asarray(r["path"])
        ax.plot(p[:, 0], p[:, 1], color=colours[r["side"]], lw=1.2, alpha=0.8, ls="-" if r.get("success", True) else "--")
    if rows:
        ax.plot(*np.asarray(rows[0]["path"])[0], "ko", ms=5)
    for side, c in colours.items():
        ax.plot([], [], color=c, label=side)
    if any("success" in r for r in rows):
        ax.plot([], [], color="gray", ls="-", label="solved"), ax.plot([], [], color="gray", ls="--", label="not solved")
    ax.set_xlim(0, 512), ax.set_ylim(512, 0), ax.set_aspect("equal")   # the screen's y points down
    ax.legend(fontsize=7, loc="lower right")
    ax.set_title(title, fontsize=9)
    return ax


def plot_paths(rows: list[dict], seed: int, ax=None, title: str = ""):
    """The agent's paths from start ``seed``, coloured by side, over the T's start and the target."""
    import matplotlib.pyplot as plt

    from ..sim.envs import reset_seeded
    from ..sim.tasks.pusht import PushT

    env = PushT()
    pose = reset_seeded(env, seed)["block_pose"]
    env.close()
    ax = ax or plt.subplots(figsize=(4, 4))[1]
    return draw_scene(ax, pose, [r for r in rows if r["seed"] == seed], title or f"start {seed}")


def sides_study(policies: dict, starts: int = 10, rollouts: int = 10, workers: int = 1,
                seed_start: int = STARTS_FROM) -> dict:
    """Each of ``policies`` ({name: policy}) from the same ``starts`` both-sides starts, ``rollouts`` times
    each: {"starts": [seeds], "policies": [{"name", **summarise_sides, "rows"}]}."""
    seeds = both_sides_starts(starts, seed_start)
    out = []
    for name, policy in policies.items():
        rows = rollout_sides(policy, seeds, rollouts, workers=workers)
        out.append({"name": name, **summarise_sides(rows), "rows": rows})
    return {"starts": seeds, "rollouts_per_start": int(rollouts), "side_deg": SIDE_DEG, "switch_deg": SWITCH_DEG,
            "policies": out}


def plot_sides(result: dict, seed: int | None = None):
    """One path panel per policy from one start (default: the one where the first policy's rollouts split
    most evenly between left and right), and the sides' shares with intervals."""
    import matplotlib.pyplot as plt

    pols = result["policies"]
    if seed is None:
        split = lambda s: min(sum(r["side"] == side for r in pols[0]["rows"] if r["seed"] == s) for side in ("left", "right"))
        seed = max(result["starts"], key=lambda s: (split(s), -result["starts"].index(s)))
    fig, axes = plt.subplots(1, len(pols) + 1, figsize=(4 * (len(pols) + 1), 4))
    for ax, p in zip(axes, pols):
        plot_paths(p["rows"], seed, ax=ax, title=f"{p['name']}: start {seed}")
    ax = axes[-1]
    names = ("left", "right", "neither", "switched", "success")
    width = 0.8 / len(pols)
    for i, p in enumerate(pols):
        rates = np.array([p[n]["rate"] for n in names])
        lo = rates - np.array([p[n]["ci95"][0] for n in names])
        hi = np.array([p[n]["ci95"][1] for n in names]) - rates
        ax.bar(np.arange(len(names)) + i * width, rates, width, yerr=[lo, hi], capsize=3, label=p["name"])
    ax.set_xticks(np.arange(len(names)) + width * (len(pols) - 1) / 2, names, fontsize=8)
    ax.set_ylim(0, 1), ax.set_ylabel(f"share of {pols[0]['rollouts']} rollouts (95% CI)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig
