"""The scripted Push-T expert: choose a push by trying it, walk round the T to it, push, choose again.

Each plan tries every candidate push in a private copy of the physics and keeps the one that brings
the T's corners nearest the target's::

    candidates   points on the T's edges, each pushed along the edge's inward normal
    try each     put the agent just outside the point, push 4 actions, measure the corners' error
    keep         the lowest error, plus a little for the walk there (so it doesn't wander)
    walk there   straight if the way is clear, else round the T, left or right
    push         4 actions along the normal, then plan again

Going round is where Push-T's two modes come from. When the chosen point is on the far side of the
T, the walk goes round it clockwise on the screen ("left": the agent, facing the T, veers left) or
counter-clockwise ("right"). The expert takes the
shorter way when one is clearly shorter (by more than ``SIDE_MARGIN``), and otherwise tosses a
coin from its episode generator, so the demos hold both ways round in about equal numbers. Each
walk's side is kept in ``sides`` (the first in ``first_side``).

Two styles (``style``; ``collect --style``). ``"replan"``, the default and the shipped demos', chooses
afresh after every push and steps back from the T before each one; near the target it spends most of
its actions walking round the T between small pushes. ``"steady"`` walks twice as fast (``STEADY_WALK``
px ahead) and, when the contact it chooses is the one it has just pushed, pushes on from where it is
instead of stepping back: shorter demos, nearer the length of the human ones.
"""

from __future__ import annotations

import numpy as np

from .pusht import AGENT_RADIUS, GOAL_POSE, SUCCESS_COVERAGE, T_CORNERS, coverage_of, keypoints, rotation

__all__ = ["PushTExpert", "corner_error", "SIDE_MARGIN", "OUTLINE", "STEADY_WALK"]

SIDE_MARGIN = np.deg2rad(60)   # a way round shorter by more than this is taken; else a coin decides
PUSH_ACTIONS = 4               # actions of one push before planning again
CLEAR = AGENT_RADIUS + 4.0     # how far outside the T the agent starts a push (px)
WALK = 35.0                    # px per action while walking (a PD target this far ahead)
ROUND = AGENT_RADIUS + 14.0    # how wide of the T's outline the walk round it goes
STEADY_WALK = 70.0             # the same for the "steady" style
GOAL_CORNERS = keypoints(GOAL_POSE)
OUTLINE = [3, 2, 1, 7, 6, 5, 4, 0]   # T_CORNERS in order round the T's outline


def corner_error(pose) -> float:
    """Mean distance (px) of a T's eight corners at ``pose`` from the target's: 0 when it is in place."""
    return float(np.linalg.norm(keypoints(pose) - GOAL_CORNERS, axis=1).mean())


def _candidates() -> tuple[np.ndarray, np.ndarray]:
    """Contact points on the T's outline (body frame, px) and their outward normals."""
    pts, normals = [], []
    def edge(xs, ys, n):
        for x, y in zip(np.broadcast_to(xs, np.broadcast(xs, ys).shape), np.broadcast_to(ys, np.broadcast(xs, ys).shape)):
            pts.append((x, y)), normals.append(n)
    edge(np.arange(-55, 56, 10.0), 0.0, (0, -1))                     # the bar's outer edge
    edge(np.array([-55, -45, -35, -25, 25, 35, 45, 55.0]), 30.0, (0, 1))   # the bar's inner edge, either side of the stem
    edge(-60.0, np.array([6, 15, 24.0]), (-1, 0))                    # the bar's ends
    edge(60.0, np.array([6, 15, 24.0]), (1, 0))
    edge(-15.0, np.arange(40, 116, 10.0), (-1, 0))                   # the stem's sides
    edge(15.0, np.arange(40, 116, 10.0), (1, 0))
    edge(np.array([-10, 0, 10.0]), 120.0, (0, 1))                    # the stem's end
    pts, normals = np.asarray(pts, float), np.asarray(normals, float)
    from shapely.geometry import Point, Polygon
    t = Polygon(T_CORNERS[OUTLINE])
    room = [t.distance(Point(p + n * CLEAR)) >= AGENT_RADIUS + 1 for p, n in zip(pts, normals)]
    return pts[room], normals[room]              # only where the disc fits beside the T (not in the corners)


class PushTExpert:
    """Scripted Push-T from any start; ``act(obs)`` gives the next target position (2,) in px."""

    STYLES = ("replan", "steady")

    def __init__(self, style: str = "replan"):
        from .pusht import PushT
        if style not in self.STYLES:
            raise ValueError(f"PushTExpert: style must be one of {', '.join(self.STYLES)}, got {style!r}")
        self.style = style
        self._stride = STEADY_WALK if style == "steady" else WALK
        self._world = PushT()              # a private copy of the physics, for trying pushes
        self._pts, self._normals = _candidates()
        self.phase, self.done, self.retries = "push", False, 0
        self._banned: set[int] = set()
        self._last_i: int | None = None    # the contact of the push just finished

    def reset(self, obs: dict, rng: np.random.Generator) -> None:
        self.rng = rng
        self.plan: dict | None = None
        self.side: int | None = None       # +1 counter-clockwise on the screen ("right"), -1 clockwise ("left")
        self.sides: list[str] = []
        self._banned: set[int] = set()     # candidates the walk could not reach from here
        self._trail: list[np.ndarray] = []
        self._last_i = None
        self.phase, self.done, self.retries = "push", False, 0

    @property
    def first_side(self) -> str | None:
        return self.sides[0] if self.sides else None

    # -- choosing a push -----------------------------------------------------------------------------
    def _try(self, agent, pose) -> dict:
        """The best push from here: {"pre", "dir", "step"}, by trying each candidate in the private world."""
        R = rotation(pose[2])
        world_pts = self._pts @ R + pose[:2]
        normals = self._normals @ R
        err_now = corner_error(pose)
        step = float(np.clip(0.25 * err_now, 2.0, 16.0))   # small pushes near the target
        best, best_cost = None, np.inf
        for i, (p, n) in enumerate(zip(world_pts, normals)):
            pre = p + n * CLEAR
            if np.any(pre < 20) or np.any(pre > 492) or i in self._banned:
                continue
            end = self._simulate(pre, -n, step, pose)
            cost = corner_error(end) + 0.01 * float(np.linalg.norm(pre - agent))
            if cost < best_cost:
                best, best_cost = dict(pre=pre, dir=-n, step=step, err=corner_error(end), i=i), cost
        if best is None:                      # every candidate banned: start afresh
            self._banned.clear()
            return self._try(agent, pose)
        return best

    def _simulate(self, pre, d, step, pose) -> np.ndarray:
        e = self._world._env   # placed by hand, not rebuilt: 45 tries a plan
        e.agent.position, e.agent.velocity = (float(pre[0]), float(pre[1])), (0.0, 0.0)
        e.block.angle, e.block.position = float(pose[2]), (float(pose[0]), float(pose[1]))
        e.block.velocity, e.block.angular_velocity = (0.0, 0.0), 0.0
        for k in range(PUSH_ACTIONS):
            target = pre + d * step * (k + 1) + d * (CLEAR - AGENT_RADIUS)
            for _ in range(10):   # gym-pusht's PD law at its 100 Hz physics
                acc = e.k_p * (target - np.array(e.agent.position)) - e.k_v * np.array(e.agent.velocity)
                e.agent.velocity = tuple(np.array(e.agent.velocity) + acc * e.dt)
                e.space.step(e.dt)
        return np.array([*e.block.position, e.block.angle])

    # -- walking -------------------------------------------------------------------------------------
    def _outline(self, pose):
        from shapely.geometry import Polygon
        k = keypoints(pose)
        return Polygon(k[OUTLINE])

    def _walk(self, agent, pre, pose) -> np.ndarray:
        from shapely.geometry import LineString, Point
        from shapely.ops import nearest_points
        t = self._outline(pose)
        if not LineString([agent, pre]).intersects(t.buffer(AGENT_RADIUS - 1.0)):
            self.side = None
            return self._toward(agent, pre, self._stride)
        if t.distance(Point(agent)) < ROUND - 4.0:          # too close to go round: step away from the T first
            near = np.array(nearest_points(t, Point(agent))[0].coords[0])
            away = agent - near
            return agent + away / max(float(np.linalg.norm(away)), 1e-6) * 10.0
        ring, centre, here, ang = self._ring(agent, t)
        if self.side is None:
            ccw, open_ = self._ways(agent, pre, t)
            if len(open_) == 1:
                self.side = open_[0]
            elif abs(ccw - (2 * np.pi - ccw)) > SIDE_MARGIN:
                self.side = 1 if ccw < np.pi else -1
            else:
                self.side = 1 if self.rng.random() < 0.5 else -1
            self.sides.append("right" if self.side > 0 else "left")
        ahead = (self.side * (ang - here)) % (2 * np.pi)
        ahead[ahead < np.deg2rad(15)] += 2 * np.pi       # a corner just passed is behind
        return self._toward(agent, ring[int(np.argmin(ahead))], self._stride)

    @staticmethod
    def _ring(agent, t):
        """The walk's corners round T outline ``t``, its centre, and the angles of the agent and the corners."""
        ring = np.array(t.convex_hull.buffer(ROUND, join_style=2).exterior.coords[:-1])
        centre = np.array(t.centroid.coords[0])
        here = np.arctan2(-(agent[1] - centre[1]), agent[0] - centre[0])
        return ring, centre, here, np.arctan2(-(ring[:, 1] - centre[1]), ring[:, 0] - centre[0])

    def _ways(self, agent, pre, t) -> tuple[float, list[int]]:
        """(the angle to ``pre`` counter-clockwise round the T, the ways round (+1, -1) the walls leave open)."""
        ring, centre, here, ang = self._ring(agent, t)
        there = np.arctan2(-(pre[1] - centre[1]), pre[0] - centre[0])
        ccw = float((there - here) % (2 * np.pi))
        inside = np.all((ring > 18) & (ring < 494), axis=1)
        passes = {1: ((ang - here) % (2 * np.pi)) < ccw, -1: ((here - ang) % (2 * np.pi)) < 2 * np.pi - ccw}
        return ccw, [side for side in (1, -1) if inside[passes[side]].all()]

    def ways_round(self, obs: dict) -> dict:
        """How the first walk from ``obs`` can go: {"direct": the way to the first push is clear, "open":
        the ways round the walls leave open ("left", "right"), "coin": both open and neither clearly
        shorter, so the expert would toss a coin}. A start with ``coin`` is one where both sides are valid."""
        from shapely.geometry import LineString
        agent, pose = np.asarray(obs["agent_pos"], float), np.asarray(obs["block_pose"], float)
        plan, t = self._try(agent, pose), self._outline(pose)
        direct = not LineString([agent, plan["pre"]]).intersects(t.buffer(AGENT_RADIUS - 1.0))
        ccw, open_ = self._ways(agent, plan["pre"], t)
        names = ["right" if side > 0 else "left" for side in open_]
        return {"direct": bool(direct), "open": names,
                "coin": bool(not direct and len(open_) == 2 and abs(ccw - (2 * np.pi - ccw)) <= SIDE_MARGIN)}

    @staticmethod
    def _toward(a, b, most: float) -> np.ndarray:
        d = np.asarray(b, float) - a
        n = float(np.linalg.norm(d))
        return np.asarray(b, float) if n <= most else a + d * (most / n)

    def _at_contact(self, plan) -> float:
        """How near (px) the agent must be to a push's start to begin it: "steady" pushes on when the push
        is the one it just made (the agent already on the T, a few px past the start); "replan" steps back."""
        on = self.style == "steady" and plan.get("i") == self._last_i
        return CLEAR + 3.0 if on else 3.0

    # -- acting --------------------------------------------------------------------------------------
    def act(self, obs: dict) -> np.ndarray:
        agent = np.asarray(obs["agent_pos"], float)
        pose = np.asarray(obs["block_pose"], float)
        if coverage_of(pose) > SUCCESS_COVERAGE:
            self.done = True
            return agent.copy()
        if self.plan is None:
            self.plan = self._try(agent, pose)
            self.plan["pushed"] = 0
            self.plan["pose"] = pose
        p = self.plan
        if p["pushed"] == 0 and corner_error(pose) - corner_error(p["pose"]) > 0 and \
                np.abs(keypoints(pose) - keypoints(p["pose"])).max() > 3.0:   # bumped it on the way: plan again
            self.plan = self._try(agent, pose)
            self.plan.update(pushed=0, pose=pose)
            p = self.plan
        if p["pushed"] == 0 and np.linalg.norm(agent - p["pre"]) > self._at_contact(p):
            self.phase = "walk"
            self._trail.append(agent)
            if len(self._trail) > 60 or (len(self._trail) > 8 and
                                          np.linalg.norm(self._trail[-1] - self._trail[-9]) < 10.0):   # stuck
                self._banned.add(p["i"])
                self._trail.clear()
                self.side, self.retries = None, self.retries + 1
                self.plan = p = dict(self._try(agent, pose), pushed=0, pose=pose)
            target = self._walk(agent, p["pre"], pose)
        else:
            self.phase = "push"
            self._banned.clear()
            self._trail.clear()
            p["pushed"] += 1
            target = p["pre"] + p["dir"] * (p["step"] * p["pushed"] + CLEAR - AGENT_RADIUS)
            if p["pushed"] >= PUSH_ACTIONS:
                self.plan, self._last_i = None, p["i"]
        return np.clip(target, 15.0, 497.0)
