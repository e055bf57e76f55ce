"""Pushing an object clear of its neighbours (singulation) when no grasp of it plans because the fingers
would meet a neighbour: the closed fingers come down behind the object, push it a few centimetres along
the table, rise and leave; the next attempt perceives the scene again and grasps what is now free.

Pushing to separate clutter before grasping is the classic remedy when a parallel gripper has no room
beside an object (Dogar & Srinivasa, "Push-grasping with dexterous hands", IROS 2010; Zeng et al.,
"Learning synergies between pushing and grasping", IROS 2018, push then grasp in clutter). Here the
push is planned geometrically from the table's footprints seen from above:

- directions: ``directions`` yaws about z_B; the object's footprint (its convex hull) swept
  ``distance_m`` along the direction must stay ``sweep_clearance_m`` from every other footprint or move
  away from it from the start (it pushes nothing and slides along nothing), end inside the table's
  usable region and the arm's workspace, away from the bin, and leave room behind the object for the
  closed fingers; the best direction leaves the object farthest from its nearest neighbour (capped at
  ``clearance_goal_m``), and each must gain ``min_gain_m`` over where it stands.
- the pusher: the two closed fingers, a 20 x 20 mm block about the TCP G (fingertips 5 mm below it),
  at ``tcp_above_table_m`` above the table, starting ``standoff_m`` behind the footprint's back along
  the direction (the block's reach at any yaw, finger_half sqrt 2, included); it travels standoff +
  distance. Straight down (z_G = -z_B) at each waypoint's solving yaw nearest the previous one's (this
  wrist reaches straight down at few yaws near the table), else tilted by ``tilts_rad``, the fingertips
  ahead along the push or out along the arm's reach.
- motion: the free path to ``above_m`` over the start (straight or OMPL, clear of everything, the target
  too), down (clear of everything), along, and up, through Cartesian waypoints ``step_m`` apart (IK
  seeded from the previous one, joints within ``max_joint_step_rad``); the push and the rise clear of
  everything but the target.

Everything in B's x, y (m) but the collision checks (the CollisionWorld's, in W). Pure: the same inputs
give the same plan (IK and OMPL seeded).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from edgegrasp.arm.ik import IkConfig, grasp_pose, solve_ik
from edgegrasp.arm.model import ArmModel
from edgegrasp.perception.pose import Detection
from edgegrasp.planning.antipodal import point_polygon_distance
from edgegrasp.planning.motion import MotionConfig, plan_motion
from edgegrasp.planning.trajectory import joined, quintic
from edgegrasp.planning.world import CollisionWorld, Obstacle
from edgegrasp.robot.interface import JointTrajectory

__all__ = ["PushConfig", "PushDirection", "PushPlan", "footprint_B_m", "plan_push", "polygon_distance",
           "push_directions"]  # fmt: skip


@dataclass(frozen=True)
class PushConfig:
    distance_m: float = 0.05  # how far the object is pushed
    directions: int = 16  # push directions sampled over [0, 2 pi)
    # the swept footprint stays sweep_clearance_m from every other footprint, or leaves it: its distance
    # grows by leave_rate x start_sweep_m over the first start_sweep_m (the distance between convex
    # shapes is convex in the translation, so it grows all along then: the push neither pushes nor drags
    # a neighbour it touches)
    start_sweep_m: float = 0.002
    leave_rate: float = 0.3
    sweep_clearance_m: float = 0.006
    clearance_goal_m: float = 0.04  # a direction's score: the clearance it leaves, capped here
    min_gain_m: float = 0.008  # a push must leave the object at least this much farther from its neighbours
    standoff_m: float = 0.012  # the closed fingers start this far behind the footprint
    pusher_clearance_m: float = 0.005  # ... and this far from every other footprint (2D, before the 3D checks)
    finger_half_m: float = 0.010  # the closed fingers: a block 2 x this about the TCP, across and along
    tcp_above_table_m: float = 0.015  # the fingertips 10 mm above the table (below most objects' middle)
    above_m: float = 0.06  # the pusher comes down from this high above its push height
    step_m: float = 0.01  # the push's Cartesian waypoints
    max_joint_step_rad: float = 0.5  # between consecutive waypoints (a jump: another IK branch)
    region_inset_m: float = 0.03  # the pushed object ends this far inside the table's edges
    bin_margin_m: float = 0.03  # ... and this far from the bin's footprint
    tried_directions: int = 8  # directions planned (IK and collisions) per object before the next one
    tilts_rad: tuple[float, ...] = (0.0, 0.4, 0.7)  # the pusher's tilts from straight down, tried in turn
    gripper_yaws: int = 16  # the closed gripper's yaws tried at each waypoint (nearest the previous first)
    speed_fraction: float = 0.08  # of the joint velocity limits, for the descent, the push and the rise
    free_speed_fraction: float = 0.5
    accel_per_velocity_s: float = 2.0
    motion: MotionConfig = field(default_factory=MotionConfig)

    def __post_init__(self) -> None:
        if not (0 < self.distance_m <= 0.2 and self.directions >= 4 and self.step_m > 0):
            raise ValueError("PushConfig: distance_m in (0, 0.2], directions >= 4 and step_m > 0 are required")


@dataclass(frozen=True)
class PushDirection:
    """One push direction: yaw (rad about z_B), the object's clearance from its nearest neighbour before
    and after (m, capped), and whether the swept footprint stays clear."""

    yaw_rad: float
    clearance_before_m: float
    clearance_after_m: float


@dataclass(frozen=True)
class PushPlan:
    """A planned push (``ok``) or why there is none. direction: the chosen PushDirection; start / end:
    the TCP's x, y in B (m) where the push begins and ends; approach: free motion + descent; push: the
    push + the rise (timed, rad); free_waypoints_rad: the free motion's waypoints; planner: the free
    motion's ("straight" or "ompl"); directions_tried; planning_ms."""

    ok: bool
    reason: str
    direction: PushDirection | None = None
    start_B_m: np.ndarray | None = None
    end_B_m: np.ndarray | None = None
    approach: JointTrajectory | None = None
    push: JointTrajectory | None = None
    free_waypoints_rad: np.ndarray | None = None
    planner: str = ""
    directions_tried: int = 0
    planning_ms: float = 0.0


def footprint_B_m(det: Detection, circle_points: int = 16) -> np.ndarray:
    """The detection's footprint seen from above, (k, 2) in B's x, y (m), convex, counter-clockwise: the
    convex hull of its outline when it has one, else its box (length along yaw, width) or its circle."""
    import cv2

    if det.outline_B_m is not None and len(det.outline_B_m) >= 3:
        hull = cv2.convexHull(np.asarray(det.outline_B_m, np.float64).astype(np.float32)).reshape(-1, 2)
        return hull.astype(float)
    c = np.asarray(det.p_BO_m, float)[:2]
    if det.round:
        r = max(det.size_m[0], det.size_m[1]) / 2
        a = np.arange(circle_points) * (2 * math.pi / circle_points)
        return c + r * np.column_stack([np.cos(a), np.sin(a)])
    ca, sa = math.cos(det.yaw_rad), math.sin(det.yaw_rad)
    hx, hy = det.size_m[0] / 2, det.size_m[1] / 2
    local = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
    return c + local @ np.array([[ca, sa], [-sa, ca]])


def _point_segment_distances(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(n, m) distances of points p (n, 2) from segments a[j] -> b[j] (m, 2)."""
    ab = b - a
    t = np.einsum("nmk,mk->nm", p[:, None, :] - a[None], ab) / np.maximum(np.einsum("mk,mk->m", ab, ab), 1e-18)
    closest = a[None] + np.clip(t, 0.0, 1.0)[..., None] * ab[None]
    return np.linalg.norm(p[:, None, :] - closest, axis=2)


def _inside(p: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """(n,) whether points p (n, 2) lie inside polygon poly (k, 2) (even-odd rule)."""
    a, b = poly, np.roll(poly, -1, axis=0)
    crosses = (a[None, :, 1] > p[:, None, 1]) != (b[None, :, 1] > p[:, None, 1])
    dy = np.where(b[:, 1] == a[:, 1], 1e-18, b[:, 1] - a[:, 1])
    x_at = a[None, :, 0] + (p[:, None, 1] - a[None, :, 1]) * (b[None, :, 0] - a[None, :, 0]) / dy[None]
    return np.count_nonzero(crosses & (p[:, None, 0] < x_at), axis=1) % 2 == 1


def _edges_cross(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether any edge of polygon a crosses any edge of polygon b (proper crossings)."""
    a0, a1, b0, b1 = a, np.roll(a, -1, axis=0), b, np.roll(b, -1, axis=0)

    def orient(p: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
        return (q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1]) - (q[..., 1] - p[..., 1]) * (r[..., 0] - p[..., 0])

    A0, A1, B0, B1 = a0[:, None], a1[:, None], b0[None], b1[None]
    return bool(np.any((orient(A0, A1, B0) * orient(A0, A1, B1) < 0) & (orient(B0, B1, A0) * orient(B0, B1, A1) < 0)))


def polygon_distance(a: np.ndarray, b: np.ndarray) -> float:
    """The least distance (m) between polygons a (k, 2) and b (l, 2); 0 when they overlap."""
    if _inside(a, b).any() or _inside(b, a).any() or _edges_cross(a, b):
        return 0.0
    d_ab = _point_segment_distances(a, b, np.roll(b, -1, axis=0)).min()
    d_ba = _point_segment_distances(b, a, np.roll(a, -1, axis=0)).min()
    return float(min(d_ab, d_ba))


def _swept(poly: np.ndarray, d: np.ndarray, s0: float, s1: float) -> np.ndarray:
    """The region a convex polygon sweeps moved from s0 to s1 along unit d: the hull of both ends."""
    import cv2

    both = np.vstack([poly + s0 * d, poly + s1 * d]).astype(np.float32)
    return cv2.convexHull(both).reshape(-1, 2).astype(float)


def push_directions(target: np.ndarray, others: Sequence[np.ndarray], region_lo: np.ndarray, region_hi: np.ndarray,
                    keepout_lo: np.ndarray, keepout_hi: np.ndarray, cfg: PushConfig,
                    reachable=None) -> list[PushDirection]:  # type: ignore[no-untyped-def]  # fmt: skip
    """The usable push directions of a footprint ``target`` (k, 2) among ``others`` (footprints), best
    first (module doc): the swept footprint clear of the others, the end inside [region_lo, region_hi]
    (x, y) shrunk by region_inset_m, outside the keep-out box (the bin) grown by bin_margin_m, its centre
    reachable (``reachable(xy) -> bool``, optional), and a clearance gain of at least min_gain_m."""
    c = target.mean(axis=0)
    near = [o for o in others if polygon_distance(target, o) < cfg.distance_m + cfg.clearance_goal_m]

    def clearance(poly: np.ndarray) -> float:
        return min([polygon_distance(poly, o) for o in near] + [cfg.clearance_goal_m])

    start = [polygon_distance(target, o) for o in near]
    before = min([*start, cfg.clearance_goal_m])
    lo, hi = region_lo + cfg.region_inset_m, region_hi - cfg.region_inset_m
    k_lo, k_hi = keepout_lo - cfg.bin_margin_m, keepout_hi + cfg.bin_margin_m
    out = []
    for k in range(cfg.directions):
        yaw = 2 * math.pi * k / cfg.directions
        d = np.array([math.cos(yaw), math.sin(yaw)])
        end = target + cfg.distance_m * d
        if np.any(end < lo) or np.any(end > hi):
            continue
        if np.any(np.all((end >= k_lo) & (end <= k_hi), axis=1)):
            continue
        if reachable is not None and not reachable(c + cfg.distance_m * d):
            continue
        # the closed fingers come down behind it (any yaw: within finger_half sqrt 2 of the TCP)
        pusher = c - d * (float(np.max((target - c) @ -d)) + math.sqrt(2) * cfg.finger_half_m + cfg.standoff_m)
        if any(point_polygon_distance(pusher, o) < math.sqrt(2) * cfg.finger_half_m + cfg.pusher_clearance_m
               for o in near):  # fmt: skip
            continue
        sweep = _swept(target, d, 0.0, cfg.distance_m)
        step = target + cfg.start_sweep_m * d
        if not all(polygon_distance(sweep, o) >= cfg.sweep_clearance_m or polygon_distance(step, o) - d0
                   >= cfg.leave_rate * cfg.start_sweep_m for o, d0 in zip(near, start, strict=True)):  # fmt: skip
            continue
        after = clearance(end)
        if after >= before + cfg.min_gain_m:
            out.append(PushDirection(yaw, before, after))
    # the most clearance first; among equals (capped) the shortest way back to the base's side (-x_B)
    return sorted(out, key=lambda p: (-round(p.clearance_after_m, 4), -math.cos(p.yaw_rad + math.pi)))


def _yawed_path(arm: ArmModel, points: Sequence[np.ndarray], yaw0_rad: float, q_start_rad: np.ndarray, ik: IkConfig,
                cfg: PushConfig, tilt_rad: float = 0.0, azimuth_rad: float = 0.0) -> list[np.ndarray]:  # fmt: skip
    """Joint positions of the TCP at each point (3,) in B, its approach z_G tilted by tilt_rad from
    straight down towards azimuth_rad: the first point at the first of gripper_yaws yaws from yaw0
    that solves, each next at the solving yaw nearest the previous one's, within max_joint_step_rad of
    the previous joints; as many as solved in order."""
    step = 2 * math.pi / cfg.gripper_yaws
    offsets = sorted(range(-(cfg.gripper_yaws // 2), cfg.gripper_yaws // 2 + 1), key=lambda j: (abs(j), j))
    qs: list[np.ndarray] = []
    yaw, seed = yaw0_rad, q_start_rad
    rng = np.random.default_rng(0)
    for i, p in enumerate(points):
        for j in range(cfg.gripper_yaws) if i == 0 else offsets:
            y = yaw + j * step
            r = solve_ik(arm, grasp_pose(p, y, tilt_rad, azimuth_rad), seed, ik, rng)
            if r.success and (not qs or np.max(np.abs(r.q_rad - qs[-1])) <= cfg.max_joint_step_rad):
                qs.append(r.q_rad)
                yaw, seed = y, r.q_rad
                break
        else:
            return qs
    return qs


def plan_push(arm: ArmModel, target: np.ndarray, directions: Sequence[PushDirection], table_z_B_m: float,
              q_start_rad: np.ndarray, checker: CollisionWorld, obstacles: Mapping[str, Obstacle],
              target_obstacle: Obstacle | None, cfg: PushConfig) -> PushPlan:  # fmt: skip
    """The first of ``directions`` (push_directions) whose push solves and clears (module doc): IK along
    the pusher's path, the free motion around ``obstacles`` and the target (``target_obstacle``, the
    target's primitive in W), the descent clear of both, the push and the rise clear of ``obstacles``
    (the others: table, bin, body, neighbours). With the fingers closed (checker.fingers_open(0))."""
    t0 = time.perf_counter()
    spec = arm.spec
    v = spec.velocity_limits_rad_s
    v_slow, v_free = cfg.speed_fraction * v, cfg.free_speed_fraction * v
    ik = IkConfig(max_attempts=4, budget="iterations")
    with_target = {**obstacles, "the target": target_obstacle} if target_obstacle is not None else dict(obstacles)
    z = table_z_B_m + cfg.tcp_above_table_m
    c = target.mean(axis=0)
    why = "no push direction keeps the object clear of the others and on the table"
    tried = 0
    for pd in directions[: cfg.tried_directions]:
        tried += 1
        d = np.array([math.cos(pd.yaw_rad), math.sin(pd.yaw_rad)])
        back = float(np.max((target - c) @ -d))
        n = max(2, math.ceil((cfg.standoff_m + cfg.distance_m) / cfg.step_m))
        n_v = max(2, math.ceil(cfg.above_m / cfg.step_m))
        # the closed fingers (a square block) push at any yaw, reaching back along d at most
        # finger_half sqrt 2; this wrist reaches straight down at few yaws (about 4 of 16 at a place,
        # and not the same ones along a 6 cm line), so each waypoint takes the solving yaw nearest the
        # previous one's
        start = c - d * (back + math.sqrt(2) * cfg.finger_half_m + cfg.standoff_m)
        travel = cfg.standoff_m + cfg.distance_m
        end = start + d * travel
        line = [np.array([*(start + d * travel * i / n), z]) for i in range(n + 1)]
        down = [np.array([*start, z + cfg.above_m * (1 - i / n_v)]) for i in range(n_v)]
        up = [np.array([*end, z + cfg.above_m * i / n_v]) for i in range(1, n_v + 1)]
        points = [*down, *line, *up]  # above the start, down, along, up above the end
        # straight down, else leaning (where straight down has no IK): the fingertips ahead along the
        # push (the hand behind them, clear of the object), or out along the arm's reach
        tilts = [(0.0, 0.0)] + [(t, az) for t in cfg.tilts_rad if t > 0
                                for az in (pd.yaw_rad, math.atan2(start[1], start[0]))]  # fmt: skip
        for tilt, azimuth in tilts:
            qs = _yawed_path(arm, points, pd.yaw_rad, q_start_rad, ik, cfg, tilt, azimuth)
            where = f"direction {math.degrees(pd.yaw_rad):.0f} deg, tilt {math.degrees(tilt):.0f} deg"
            if len(qs) < len(points):
                at = "above the start" if not qs else f"{1000 * (points[len(qs)][2] - z):.0f} mm above the push height"
                why = why if "meets" in why or "free path" in why else f"{where}: no IK along the push ({at})"
                continue
            with checker.fingers_open(0.0):
                free = plan_motion(q_start_rad, qs[0], spec.lower_rad, spec.upper_rad, checker, with_target, cfg.motion)
                if not free.ok:
                    why = f"{where}: no free path above the push: {free.reason}"
                    continue
                descent, _ = quintic(qs[: n_v + 1], v_slow, cfg.accel_per_velocity_s * v_slow)
                hit = checker.first_collision(descent.q_rad, with_target)
                if hit is not None:
                    why = f"{where}: the descent meets {hit[1]}"
                    continue
                push, _ = quintic(qs[n_v:], v_slow, cfg.accel_per_velocity_s * v_slow)
                hit = checker.first_collision(push.q_rad, obstacles)
                if hit is not None:
                    why = f"{where}: the push meets {hit[1]}"
                    continue
            freet, _ = quintic(list(free.waypoints_rad), v_free, cfg.accel_per_velocity_s * v_free)
            approach = joined(freet, descent)
            return PushPlan(True, "planned", pd, start, end, approach, push, free.waypoints_rad,
                            free.planner, tried, (time.perf_counter() - t0) * 1e3)  # fmt: skip
    return PushPlan(False, why, directions_tried=tried, planning_ms=(time.perf_counter() - t0) * 1e3)
