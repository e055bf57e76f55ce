"""Collision-free joint-space motion between two configurations: the straight segment when it is clear,
else a path planned with OMPL's RRT-Connect (Kuffner & LaValle, ICRA 2000; the planner MoveIt uses by
default) in the arm's joint-limit box, shortened, then timed with the quintic law of
``edgegrasp.planning.trajectory`` (rest to rest at each waypoint, under the velocity and acceleration
limits).

Validity comes from a ``CollisionWorld`` (edgegrasp.planning.world): a configuration is valid when the
world finds nothing closer than its margin; a segment when every sample ``step_rad`` apart (max-norm
in joint space) is. OMPL checks its own motions at the same resolution.

Deterministic: OMPL's random numbers are reseeded (``cfg.seed``) before each plan, its search stops
after a number of validity checks, not seconds (a wall-clock stop depends on the machine's load), and
the shortcut is greedy (from each waypoint, the farthest later one with a clear straight segment), so
the same inputs give the same path, bit for bit, in any process and under any load (the replay of a
recorded run relies on it). OMPL's own random shortcutting is not used for that reason.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, replace

import numpy as np

from edgegrasp.planning.world import CollisionWorld, Obstacle

__all__ = ["MotionConfig", "MotionPath", "plan_motion", "segment_clear", "shortcut"]

_OMPL_LOCK = threading.Lock()  # OMPL's seed is process-wide: one plan at a time per process


@dataclass(frozen=True)
class MotionConfig:
    # OMPL's budget per attempt: max_checks state validity checks (the same stop on a loaded machine as
    # on an idle one, so the same plans: ~0.4-0.6 s here at 160-250 us a check), timeout_s of wall
    # clock only as a guard behind it
    max_checks: int = 2500
    timeout_s: float = 5.0
    attempts: int = 2  # OMPL runs (each reseeded: seed, seed + 1, ...) before giving up
    range_rad: float = 0.0  # RRT-Connect's extension step in joint space (0: OMPL's choice, 20 % of the extent)
    seed: int = 0
    # a start in collision (the arm left touching what it just let go of, a held object's shape overlapping
    # the torso after a lift) is left first for a free configuration within start_escape_rad on every
    # joint (start_escape_samples seeded samples, nearest first), as MoveIt's FixStartStateCollision
    # adapter does (its jiggle: 2 % of each joint's range, 100 samples); 0: refused, as before
    start_escape_rad: float = 0.05
    start_escape_samples: int = 100

    def __post_init__(self) -> None:
        if not (self.timeout_s > 0 and math.isfinite(self.timeout_s)):
            raise ValueError(f"timeout_s must be positive, got {self.timeout_s}")
        if self.max_checks < 1:
            raise ValueError(f"max_checks must be at least 1, got {self.max_checks}")
        if self.attempts < 1:
            raise ValueError(f"attempts must be at least 1, got {self.attempts}")
        if not (self.range_rad >= 0 and math.isfinite(self.range_rad)):
            raise ValueError(f"range_rad must be >= 0, got {self.range_rad}")
        if not (0 <= self.start_escape_rad <= 0.5) or self.start_escape_samples < 1:
            raise ValueError(
                f"start_escape_rad must be within [0, 0.5] rad and start_escape_samples at least 1, got "
                f"{self.start_escape_rad} and {self.start_escape_samples}"
            )


@dataclass(frozen=True)
class MotionPath:
    """A collision-free path (``ok``) as waypoints (k, 6) rad from start to goal, or why there is none.
    planner: "straight" (one segment) or "ompl"; planning_ms: the wall time of the query."""

    ok: bool
    reason: str
    waypoints_rad: np.ndarray
    planner: str
    planning_ms: float
    ompl_states: int = 0  # the path's states as OMPL returned it, before the shortcut


def _segment(q0: np.ndarray, q1: np.ndarray, step_rad: float) -> np.ndarray:
    """(n, 6): q0 to q1 in equal steps of at most step_rad on every joint (both ends included)."""
    n = max(2, math.ceil(float(np.max(np.abs(q1 - q0))) / step_rad) + 1)
    return q0 + np.linspace(0.0, 1.0, n)[:, None] * (q1 - q0)


def segment_clear(checker: CollisionWorld, obstacles: Mapping[str, Obstacle], q0: np.ndarray,
                  q1: np.ndarray) -> bool:  # fmt: skip
    """Whether the straight joint-space segment q0 -> q1 (each (6,) rad) is clear at the checker's step."""
    return checker.first_collision(_segment(q0, q1, checker.step_rad), obstacles) is None


def shortcut(waypoints: np.ndarray, clear) -> np.ndarray:  # type: ignore[no-untyped-def]
    """Greedy shortcut of a path (k, 6): from each kept waypoint, jump to the farthest later one that
    ``clear(qa, qb)`` connects by a straight segment. Deterministic; keeps both ends."""
    out = [0]
    i = 0
    last = len(waypoints) - 1
    while i < last:
        j = last
        while j > i + 1 and not clear(waypoints[i], waypoints[j]):
            j -= 1
        out.append(j)
        i = j
    return waypoints[out]


def plan_motion(
    q_start_rad: np.ndarray,
    q_goal_rad: np.ndarray,
    lower_rad: np.ndarray,
    upper_rad: np.ndarray,
    checker: CollisionWorld,
    obstacles: Mapping[str, Obstacle],
    cfg: MotionConfig | None = None,
) -> MotionPath:
    """A clear path from q_start to q_goal ((6,) rad each) within [lower, upper]: the straight segment if
    it is clear, else OMPL's RRT-Connect, shortened (module doc). Refuses, with the reason, an end
    outside the limits or in collision, or no path within the attempts."""
    cfg = cfg or MotionConfig()
    t0 = time.perf_counter()
    q0, q1 = np.asarray(q_start_rad, float), np.asarray(q_goal_rad, float)
    lo, hi = np.asarray(lower_rad, float), np.asarray(upper_rad, float)

    def answer(ok: bool, reason: str, path: np.ndarray, planner: str, states: int = 0) -> MotionPath:
        return MotionPath(ok, reason, path, planner, (time.perf_counter() - t0) * 1e3, states)

    none = np.zeros((0, len(q0)))
    for name, q in (("start", q0), ("goal", q1)):
        if np.any(q < lo - 1e-9) or np.any(q > hi + 1e-9):
            return answer(False, f"the {name} configuration is outside the joint limits", none, "")
        hit = checker.first_collision(q[None], obstacles)
        if hit is not None and name == "start" and cfg.start_escape_rad > 0:
            q_free = _free_near(q0, lo, hi, checker, obstacles, cfg)
            if q_free is not None:
                rest = plan_motion(q_free, q1, lo, hi, checker, obstacles, replace(cfg, start_escape_rad=0.0))
                why = f"the start configuration collides with {hit[1]}; left for a free one nearby"
                if not rest.ok:
                    return answer(False, f"{why}: {rest.reason}", none, rest.planner, rest.ompl_states)
                path = np.vstack([q0[None], rest.waypoints_rad])
                return answer(True, f"{why}: {rest.reason}", path, rest.planner, rest.ompl_states)
        if hit is not None:
            return answer(False, f"the {name} configuration collides with {hit[1]}", none, "")
    if segment_clear(checker, obstacles, q0, q1):
        return answer(True, "straight", np.stack([q0, q1]), "straight")
    for attempt in range(cfg.attempts):
        raw = _ompl_path(q0, q1, lo, hi, checker, obstacles, cfg, cfg.seed + attempt)
        if raw is not None:
            path = shortcut(raw, lambda a, b: segment_clear(checker, obstacles, a, b))
            return answer(True, "planned", path, "ompl", len(raw))
    why = f"no collision-free path found by RRT-Connect in {cfg.attempts} runs of {cfg.max_checks} checks"
    return answer(False, why, none, "ompl")


def _free_near(q0: np.ndarray, lo: np.ndarray, hi: np.ndarray, checker: CollisionWorld,
               obstacles: Mapping[str, Obstacle], cfg: MotionConfig) -> np.ndarray | None:  # fmt: skip
    """A configuration (6,) rad within cfg.start_escape_rad of q0 on every joint, inside the limits, that the
    checker finds clear: of start_escape_samples seeded samples (uniform in the box, seed cfg.seed), the
    nearest to q0 (max-norm) clear one; None when none is."""
    rng = np.random.default_rng(cfg.seed)
    dq = rng.uniform(-1.0, 1.0, (cfg.start_escape_samples, len(q0))) * cfg.start_escape_rad
    for d in dq[np.argsort(np.max(np.abs(dq), axis=1), kind="stable")]:
        q = np.clip(q0 + d, lo, hi)
        if checker.first_collision(q[None], obstacles) is None:
            return q
    return None


@contextmanager
def _ompl_quiet(ou) -> Iterator[None]:  # type: ignore[no-untyped-def]
    """OMPL's log level as it was after the block."""
    level = ou.getLogLevel()
    try:
        yield
    finally:
        ou.setLogLevel(level)


def _ompl_path(q0: np.ndarray, q1: np.ndarray, lo: np.ndarray, hi: np.ndarray, checker: CollisionWorld,
               obstacles: Mapping[str, Obstacle], cfg: MotionConfig, seed: int) -> np.ndarray | None:  # fmt: skip
    """RRT-Connect's path (k, 6) from q0 to q1 (the exact ends), or None when it found none within
    cfg.max_checks validity checks (or the guard cfg.timeout_s)."""
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    n = len(q0)
    checks = [0]

    class Valid(ob.StateValidityChecker):  # type: ignore[misc]
        def isValid(self, state) -> bool:  # type: ignore[no-untyped-def]  # OMPL's name
            checks[0] += 1
            q = np.array([state[i] for i in range(n)])
            return checker.first_collision(q[None], obstacles) is None

    with _OMPL_LOCK, _ompl_quiet(ou):
        ou.setLogLevel(ou.LogLevel.LOG_NONE)  # reseeding after the first plan logs an error; it still reseeds
        ou.RNG.setSeed(int(seed) % (2**32 - 1) + 1)
        ou.setLogLevel(ou.LogLevel.LOG_WARN)  # not its per-plan info lines
        space = ob.RealVectorStateSpace(n)
        bounds = ob.RealVectorBounds(n)
        for i in range(n):
            bounds.setLow(i, float(lo[i]))
            bounds.setHigh(i, float(hi[i]))
        space.setBounds(bounds)
        si = ob.SpaceInformation(space)
        si.setStateValidityChecker(Valid(si))
        si.setStateValidityCheckingResolution(checker.step_rad / space.getMaximumExtent())
        si.setup()
        start, goal = space.allocState(), space.allocState()
        for i in range(n):
            start[i], goal[i] = float(q0[i]), float(q1[i])
        pdef = ob.ProblemDefinition(si)
        pdef.setStartAndGoalStates(start, goal)
        planner = og.RRTConnect(si)
        if cfg.range_rad:
            planner.setRange(cfg.range_rad)
        planner.setProblemDefinition(pdef)
        planner.setup()
        spent = ob.PlannerTerminationCondition(lambda: checks[0] >= cfg.max_checks)
        solved = planner.solve(
            ob.plannerOrTerminationCondition(spent, ob.timedPlannerTerminationCondition(cfg.timeout_s))
        )
        if not solved or not pdef.hasExactSolution():
            return None
        path = pdef.getSolutionPath()
        return np.array([[path.getState(k)[i] for i in range(n)] for k in range(path.getStateCount())])
