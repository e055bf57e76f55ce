"""Grasp planning for one detected object: workspace gate, grasp family + IK, pre-grasp / grasp / lift,
quintic joint trajectories, and a collision check along them against the table and the other objects.
The free motion to the pre-grasp is a straight joint-space segment when it is clear, else (``replan``)
a path around the obstacles from OMPL (edgegrasp.planning.motion); the last approach and the lift stay
straight.

Frames: B the arm's base, G the TCP (fingers close along y_G, approach along +z_G), O the object (x_O
along its longer side). The TCP goes to the object's centre p_BO (fingertips 5 mm below it), raised
for low objects to ``tcp_above_table_m`` above the table (straight down; ``tilted_tcp_above_table_m``
for the tilted family, whose fingers reach lower); the gripper opens to the closing width plus
``preshape_clearance_m`` a side before the approach (``tight_preshape_clearance_m`` where that meets
a neighbour), and the fingers closed to the width must clear the neighbours too (a box closing across
its length: its length); the pre-grasp backs off ``approach_m`` along -z_G; the lift raises the grasp
pose ``lift_m`` along +z_B. A grasp that missed (``avoid_X_BG``) is not planned again.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from edgegrasp.arm.ik import GraspFamilyConfig, GraspIkResult, IkConfig, IkResult, grasp_pose, solve_grasp_ik, solve_ik
from edgegrasp.arm.model import ArmModel
from edgegrasp.frames import make_X
from edgegrasp.perception.pose import Detection
from edgegrasp.planning.antipodal import AntipodalConfig, antipodal_closings, chord, preshape_opening_m
from edgegrasp.planning.motion import MotionConfig, plan_motion
from edgegrasp.planning.trajectory import joined, quintic
from edgegrasp.planning.world import CollisionWorld, Obstacle
from edgegrasp.robot.interface import JointTrajectory


@dataclass(frozen=True)
class PlanConfig:
    approach_m: float = 0.08  # pre-grasp: this far back along -z_G
    lift_m: float = 0.10
    grip_force_N: float = 20.0
    # the closing width must be this much below the gripper's stroke (2.5 mm a side: 6 sigma of the
    # perceived position; 10 mm refused the clutter suite's 75-80 mm cylinders, which fit the 85 mm)
    stroke_margin_m: float = 0.005
    speed_fraction: float = 0.5  # of the joint velocity limits, for free motion
    approach_speed_fraction: float = 0.15  # for the last approach and the lift
    accel_per_velocity_s: float = 2.0  # a_max = this x v_max (rad/s^2)
    collision_margin_m: float = 0.003
    max_candidates: int = 24  # ranked grasps tried before giving up
    # the TCP at least this high above the table (the fingertips are 5 mm below it): a straight-down
    # grasp's fingertips 7 mm above the table (a 15 mm object is held over 8 mm of its side); a tilted
    # one's outer finger corner drops ~19 mm below its TCP at 30 deg (the 20 mm finger, 40 mm apart)
    tcp_above_table_m: float = 0.012
    tilted_tcp_above_table_m: float = 0.022
    # 6 yaws over [0, pi) for a cylinder (x2 finger orders): the family's 12 cost ~3x the planning time
    family: GraspFamilyConfig = field(default_factory=lambda: GraspFamilyConfig(cylinder_yaw_samples=6))
    # a free motion that collides: plan around (OMPL) instead of trying the next candidate
    replan: bool = True
    motion: MotionConfig = field(default_factory=MotionConfig)
    # an irregular detection (its outline, not a box or cylinder) closes on antipodal chords of its
    # outline (planning.antipodal), the best antipodal_closings of them tried in turn; off: as a box
    antipodal: bool = True
    antipodal_closings: int = 3
    closing: AntipodalConfig = field(default_factory=AntipodalConfig)
    # the gripper opens only to the closing width + 2 x this before the approach (a pre-shape: the open
    # fingers reach less far into the neighbours and, tilted, less far down); 0: fully open
    preshape_clearance_m: float = 0.015
    # where the pre-grasp or the lift has no IK (near the reach's edge): a shorter approach, a lift
    # that also comes this far towards the base (0: none)
    short_approach_m: float = 0.05
    lift_inward_m: float = 0.05
    # the fingers closed to the closing width at the grasp must clear the neighbours too (their sweep
    # from the pre-shape: a neighbour touching the target where a pad lands is pushed)
    closed_fingers_check: bool = True
    # where every candidate's pre-shape meets a neighbour (or the table), the same candidates again with
    # the fingers this much a side from the object (0: none); smaller than the perception's errors at
    # their worst (10 mm in clutter), so only a fallback
    tight_preshape_clearance_m: float = 0.006
    # a candidate whose own closing width (a tilted grasp closes across width / cos) is over the stroke
    # less stroke_margin_m is not tried (off: only the object's width was checked; recordings before)
    closing_width_limit: bool = True
    # a box's or cylinder's tilted candidates that tilt about their closing axis (y_G within
    # level_closing_deg of horizontal: the pads stay parallel to the vertical sides) are tried before
    # those whose closing axis rises (the pads meet the sides on their edges: width cos + height sin
    # between them, a line contact the object turns about; clutter scene 12's grey box slipped out
    # mid-carry, scene 56's 73 mm box held the fingers open); 0: ranked by score alone (recordings before)
    level_closing_deg: float = 6.0
    # where no candidate at the centre's height completes, the tilted family again with the TCP this far
    # below the object's top (a tall object's upper part: the fingers pass above lower neighbours, and a
    # tilted one's lower finger stays clear of the table); 0: none (recordings before). Oracle, clutter
    # scenes 0-59: 419 -> 437 of 456 removed
    tilted_hold_m: float = 0.015
    # the grasp pose and the last approach clear the target too (a box's or cylinder's; fingers at the
    # pre-shape), shrunk by approach_target_inset_m a side (the caller's: clear.plan_attempt): a tilted
    # pair of pads spans a tall box's width cos + height sin, more than the stroke, and its finger swept
    # the box away (oracle clutter scene 27: 33 mm); a pad or the palm within millimetres of the target
    # is no sweep. False: against the others only (recordings before)
    approach_clears_target: bool = True
    approach_target_inset_m: float = 0.005

    def __post_init__(self) -> None:
        """Refuses, naming the field, a value the planner would misuse silently (a negative inset grows
        the target, a zero speed never arrives): each within the range its comment implies."""
        ranges: dict[str, tuple[float, float, bool]] = {  # name: (low, high, low excluded)
            "approach_m": (0.0, 0.3, True), "lift_m": (0.0, 0.5, True), "grip_force_N": (0.0, 1000.0, True),
            "stroke_margin_m": (0.0, 0.05, False), "speed_fraction": (0.0, 1.0, True),
            "approach_speed_fraction": (0.0, 1.0, True), "accel_per_velocity_s": (0.0, 100.0, True),
            "collision_margin_m": (0.0, 0.05, False), "tcp_above_table_m": (0.0, 0.1, False),
            "tilted_tcp_above_table_m": (0.0, 0.1, False), "preshape_clearance_m": (0.0, 0.05, False),
            "short_approach_m": (0.0, 0.3, False), "lift_inward_m": (0.0, 0.3, False),
            "tight_preshape_clearance_m": (0.0, 0.05, False), "level_closing_deg": (0.0, 90.0, False),
            "tilted_hold_m": (0.0, 0.2, False), "approach_target_inset_m": (0.0, 0.05, False),
        }  # fmt: skip
        for name, (lo, hi, open_lo) in ranges.items():
            v = getattr(self, name)
            if not (math.isfinite(v) and (v > lo if open_lo else v >= lo) and v <= hi):
                raise ValueError(f"PlanConfig.{name} must be within {'(' if open_lo else '['}{lo:g}, {hi:g}], got {v}")
        counts = (self.max_candidates, self.antipodal_closings)
        if not all(isinstance(n, int) and not isinstance(n, bool) and n >= 1 for n in counts):
            raise ValueError(
                f"PlanConfig.max_candidates and antipodal_closings must be whole numbers >= 1, got "
                f"{self.max_candidates} and {self.antipodal_closings}"
            )


# a refusal's separator before the earlier passes' last failures ("every grasp candidate failed; last:
# <the last pass's>; before: <each earlier pass's> / ...")
EARLIER_PASSES = "; before: "


@dataclass(frozen=True)
class GraspPlan:
    """A plan, or the reason there is none (``ok`` False: nothing may be sent to the arm)."""

    ok: bool
    reason: str
    grasp: GraspIkResult | None = None
    q_pre_rad: np.ndarray | None = None
    q_lift_rad: np.ndarray | None = None
    approach: JointTrajectory | None = None  # start -> pre-grasp -> grasp
    lift: JointTrajectory | None = None  # grasp -> lift
    closing_width_m: float = math.nan
    in_cooperative_workspace: bool | None = None
    candidates_tried: int = 0
    plan_ms: float = 0.0
    planner: str = ""  # the free motion's: "straight" or "ompl" ("" without a plan)
    motion_ms: float = 0.0  # of plan_ms: planning the free motion around obstacles (OMPL)
    # the free motion's waypoints (k, 6) rad, start to pre-grasp: the straight segment's two ends, or
    # OMPL's shortened path
    free_waypoints_rad: np.ndarray | None = None
    open_width_m: float = math.nan  # the gripper's opening for the approach (m between the pads; nan: fully)


READY_TCP_B_M = (0.10, -0.15, -0.15)  # the working home: TCP above the table's near edge, pointing down


def ready_configuration(arm: ArmModel) -> np.ndarray:
    """(6,) rad: the arm's working home for grasping, TCP at READY_TCP_B_M pointing straight down (IK;
    the closed form makes it deterministic). The kinematic zero hangs the hand below the table top,
    from where no joint-space motion reaches the table without hitting its edge."""
    X = grasp_pose(np.array(READY_TCP_B_M), 0.0, 0.0, 0.0)
    res = solve_ik(arm, X, None, IkConfig(max_attempts=20, budget="iterations"), np.random.default_rng(0))
    if not res.success:
        raise RuntimeError(f"the ready pose {READY_TCP_B_M} is not reachable: {res.reason}")
    return res.q_rad


def closing_options(det: Detection, stroke_m: float, margin_m: float) -> tuple[str, float, float] | str:
    """(symmetry, yaw for grasp_yaws, closing width) for a detection, or why it cannot be gripped.
    A box closes across its width at its yaw and, when its length also fits, across its length too."""
    length, width = det.size_m[0], det.size_m[1]
    limit = stroke_m - margin_m
    if det.round:
        if width > limit:
            return f"too wide for the gripper: diameter {width * 1000:.0f} mm > {limit * 1000:.0f} mm"
        return "cylinder", det.yaw_rad, width
    if width > limit:
        return f"too wide for the gripper: {width * 1000:.0f} mm across > {limit * 1000:.0f} mm"
    return ("box" if length <= limit else "parallel"), det.yaw_rad, width


def plan_grasp(
    arm: ArmModel,
    det: Detection,
    q_start_rad: np.ndarray,
    checker: CollisionWorld | None,
    obstacles: Mapping[str, Obstacle],
    cfg: PlanConfig | None = None,
    workspace=None,  # type: ignore[no-untyped-def]  # WorkspaceModel (TCP point) or None
    cooperative=None,  # type: ignore[no-untyped-def]  # CooperativeModel or None
    target: Obstacle | None = None,
    neighbours_B_m: Sequence[np.ndarray] = (),
    avoid_X_BG: Sequence[np.ndarray] = (),
    approach_target: Obstacle | None = None,
) -> GraspPlan:
    """Plan the grasp of one detection (p_BO, yaw, size). Refuses, with the reason, a flagged detection,
    a target outside the saved workspace, an object too wide for the gripper, no IK solution, or every
    candidate colliding. ``obstacles``: everything but the target; ``target`` (optional): the target's
    own shape, which the free motion to the pre-grasp must clear (the last ``approach_m`` and the lift
    are checked against the others only; with cfg.approach_clears_target the grasp pose and the last
    approach of a box or cylinder also against ``approach_target``, default ``target``: the caller's
    unpadded shape); ``neighbours_B_m``: the other objects' outlines (k, 2) in B,
    for the antipodal closings' clearance; ``avoid_X_BG``: grasps (4, 4) that were executed and missed
    (the closed loop's retry takes the next candidate, not the same grasp again: same_grasp)."""
    cfg = cfg or PlanConfig()
    t0 = time.perf_counter()

    def refuse(reason: str, **kw: object) -> GraspPlan:
        return GraspPlan(False, reason, plan_ms=(time.perf_counter() - t0) * 1e3, **kw)  # type: ignore[arg-type]

    if det.flags:
        return refuse(f"detection flagged: {'; '.join(det.flags)}")
    p = np.asarray(det.p_BO_m, float)
    if workspace is not None and not bool(workspace.in_workspace(p)[0]):
        return refuse(f"target ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m is outside the arm's saved workspace")
    coop = None
    if cooperative is not None:
        p_T = arm.spec.X_TB[:3, :3] @ p + arm.spec.X_TB[:3, 3]
        coop = bool(cooperative.in_cooperative_workspace(p_T)[0])
    stroke = arm.spec.gripper.stroke_m
    outline = det.outline_B_m if cfg.antipodal and det.irregular else None
    if outline is not None and len(outline) >= 3:
        closings = _antipodal(det, outline, stroke, neighbours_B_m, cfg)
        if isinstance(closings, str):
            return refuse(closings, in_cooperative_workspace=coop)
    else:
        opt = closing_options(det, stroke, cfg.stroke_margin_m)
        if isinstance(opt, str):
            return refuse(opt, in_cooperative_workspace=coop)
        closings = [(p[:2], *opt)]
    table_z = p[2] - det.size_m[2] / 2  # the object stands on the table
    # straight-down grasps first (cheap: a few candidates); the tilted family only when none of them
    # gives a complete plan, its TCP higher (its fingers reach lower); then, on a tall object, the tilted
    # family near its top (cfg.tilted_hold_m)
    z_down = max(p[2], table_z + cfg.tcp_above_table_m)
    z_tilted = max(p[2], table_z + cfg.tilted_tcp_above_table_m)
    passes = [(dataclasses.replace(cfg.family, tilt_levels=0), z_down), (cfg.family, z_tilted)]
    if not cfg.family.tilt_levels:
        passes = [(cfg.family, z_down)]
    elif cfg.tilted_hold_m > 0 and (z_high := p[2] + det.size_m[2] / 2 - cfg.tilted_hold_m) > z_tilted + 0.005:
        passes.append((cfg.family, z_high))  # only 5 mm or more above the tilted pass (else the same grasps)
    per_closing = max(1, cfg.max_candidates // len(closings))
    # what the grasp pose and the last approach must clear: the others, and a prism's own shape
    own = approach_target if approach_target is not None else target
    landing = obstacles
    if cfg.approach_clears_target and own is not None and not det.irregular:
        landing = {**obstacles, "the target": own}
    tried = 0
    why = "no candidate"
    last_reason = ""
    earlier: list[str] = []  # each earlier pass's last failure (a neighbour there, the table in the next)
    for fam, z in passes:
        if tried and why not in earlier:
            earlier.append(why)
        for xy, symmetry, yaw, width in closings:
            ranked: list[GraspIkResult] = []
            best = solve_grasp_ik(arm, np.array([xy[0], xy[1], z]), yaw, symmetry, fam, None, ranked)  # type: ignore[arg-type]
            if not best.success:
                last_reason = best.reason
                continue
            fresh = [g for g in ranked if not any(same_grasp(g.X_BG, X) for X in avoid_X_BG)]  # type: ignore[arg-type]
            if not fresh:
                last_reason = f"every grasp of this closing missed before ({len(ranked)} candidates)"
                continue
            # each candidate closes across the side its y_G lies along ("box": width or length), farther
            # when y_G is tilted (the pre-shape and the closed fingers' check use that width, at most
            # the stroke; the pads' edges touch first, so the closing itself fits the stroke)
            fresh = fresh[:per_closing]
            if cfg.level_closing_deg > 0 and not det.irregular:  # the same candidates, level ones first
                fresh = _level_first(fresh, symmetry, yaw, math.sin(math.radians(cfg.level_closing_deg)))
            widths = [min(stroke, _closing_width(g.X_BG, det, symmetry, yaw, width)) for g in fresh]  # type: ignore[arg-type]
            if cfg.closing_width_limit:
                fits = [w <= stroke - cfg.stroke_margin_m + 1e-9 for w in widths]
                if not any(fits):
                    last_reason = (
                        f"every candidate of this closing closes over {1000 * (stroke - cfg.stroke_margin_m):.0f} mm"
                    )
                    continue
                fresh, widths = (
                    [g for g, f in zip(fresh, fits, strict=True) if f],
                    [w for w, f in zip(widths, fits, strict=True) if f],
                )
            # the pre-shape; where its fingers (or the arm) meet a neighbour or the table, a tighter one
            clearances = [cfg.preshape_clearance_m]
            if checker is not None and 0 < cfg.tight_preshape_clearance_m < cfg.preshape_clearance_m:
                clearances.append(cfg.tight_preshape_clearance_m)
            for clearance in clearances:
                plan, why, n = _first_complete(arm, fresh, q_start_rad, checker, obstacles, cfg, target, widths,
                                               clearance, landing)  # fmt: skip
                tried += n
                if plan is not None:
                    ms = (time.perf_counter() - t0) * 1e3
                    return dataclasses.replace(plan, in_cooperative_workspace=coop, candidates_tried=tried, plan_ms=ms)
                if "collides with" not in why and "fingers touch" not in why:
                    break  # no IK, not a neighbour: a tighter opening changes nothing
    if tried == 0:
        return refuse(last_reason, in_cooperative_workspace=coop)
    before = [w for w in earlier if w != why]
    also = f"{EARLIER_PASSES}{' / '.join(before)}" if before else ""
    return refuse(f"every grasp candidate failed; last: {why}{also}", in_cooperative_workspace=coop,
                  candidates_tried=tried)  # fmt: skip


def same_grasp(X_a: np.ndarray, X_b: np.ndarray, within_m: float = 0.01, within_deg: float = 20.0) -> bool:
    """Whether two grasps (X_BG, 4 x 4) close on the same place: TCPs within ``within_m`` and closing
    axes (y_G, either sign: the fingers are alike) within ``within_deg``."""
    near = float(np.linalg.norm(X_a[:3, 3] - X_b[:3, 3])) <= within_m
    return near and abs(float(X_a[:3, 1] @ X_b[:3, 1])) >= math.cos(math.radians(within_deg))


def _antipodal(det: Detection, outline: np.ndarray, stroke_m: float, neighbours_B_m: Sequence[np.ndarray],
               cfg: PlanConfig) -> list[tuple[np.ndarray, str, float, float]] | str:  # fmt: skip
    """The best antipodal closings of an irregular detection's outline as (centre xy, symmetry, yaw for
    grasp_yaws, width), or why there is none (narrower than the stroke, or no antipodal chord)."""
    limit = stroke_m - cfg.stroke_margin_m
    c = np.asarray(det.p_BO_m, float)[:2]
    found = antipodal_closings(outline, c, limit, stroke_m, neighbours_B_m, cfg.closing, cfg.preshape_clearance_m)
    if not found:
        dirs = [
            np.array([math.cos(a), math.sin(a)])
            for a in np.arange(cfg.closing.directions) * math.pi / cfg.closing.directions
        ]
        hits = [h for n in dirs if (h := chord(outline, c, n)) is not None]
        narrowest = min((float(np.linalg.norm(h[1] - h[0])) for h in hits), default=math.inf)
        if narrowest > limit:
            return (f"too wide for the gripper: its outline's narrowest chord is {narrowest * 1000:.0f} mm "
                    f"> {limit * 1000:.0f} mm")  # fmt: skip
        return (f"no antipodal closing on its outline (friction {cfg.closing.friction:g}) narrower than "
                f"{limit * 1000:.0f} mm")  # fmt: skip
    # the fingers close along the closing direction: grasp_yaws' yaw is that direction - 90 deg
    best = found[: cfg.antipodal_closings]
    return [(g.centre_B_m, "parallel", g.closing_yaw_rad - math.pi / 2, g.width_m) for g in best]


def _first_complete(
    arm: ArmModel,
    ranked: list[GraspIkResult],
    q_start_rad: np.ndarray,
    checker: CollisionWorld | None,
    obstacles: Mapping[str, Obstacle],
    cfg: PlanConfig,
    target: Obstacle | None,
    widths_m: Sequence[float],
    clearance_m: float,
    landing: Mapping[str, Obstacle],
) -> tuple[GraspPlan | None, str, int]:
    """The first ranked grasp whose pre-grasp and lift solve and whose motion is collision-free:
    (plan or None, why the last one failed, candidates tried). The grasp pose itself (where the last
    approach ends) is checked first, one sample with the fingers at the pre-shape: in clutter most
    candidates fail there, before their retreats' IK and their paths. The free motion is checked against the
    target too (``target``), the grasp pose and the last approach against ``landing`` (the others, or
    the others and the target's own shape), the lift against the others only, with the fingers
    at the pre-shape (each candidate's closing width ``widths_m`` + ``clearance_m`` a side); with
    ``cfg.closed_fingers_check`` the fingers closed to that width at the grasp too (their sweep from
    the pre-shape ends there: a neighbour touching the target where a finger lands is in the way)."""
    stroke = arm.spec.gripper.stroke_m
    free_obstacles = {**obstacles, "the target": target} if target is not None else obstacles
    v = arm.spec.velocity_limits_rad_s
    ik = IkConfig(max_attempts=4, budget="iterations")
    rng = np.random.default_rng(0)
    why = "no candidate"
    motion_ms = 0.0
    for k, g in enumerate(ranked, start=1):
        assert g.q_rad is not None and g.X_BG is not None
        width = widths_m[k - 1]
        open_w = preshape_opening_m(width, stroke, clearance_m)
        if checker is not None:  # the approach ends here: a grasp pose in collision fails before any IK
            with checker.fingers_open(open_w):
                hit = checker.first_collision(g.q_rad[None], landing)
            if hit is not None:
                why = f"candidate {k}: the grasp pose collides with {hit[1]} (fingers open {1000 * open_w:.0f} mm)"
                continue
        pre, lift = _retreats(arm, g, cfg, ik, rng)
        if not (pre.success and lift.success):
            why = f"candidate {k}: no IK for the {'pre-grasp' if not pre.success else 'lift'} pose"
            continue
        free, _ = quintic([q_start_rad, pre.q_rad], cfg.speed_fraction * v, cfg.accel_per_velocity_s * v)
        slow_v = cfg.approach_speed_fraction * v
        last, _ = quintic([pre.q_rad, g.q_rad], slow_v, cfg.accel_per_velocity_s * slow_v)
        up, _ = quintic([g.q_rad, lift.q_rad], slow_v, cfg.accel_per_velocity_s * slow_v)
        approach = joined(free, last)
        planner = "straight"
        waypoints = np.stack([q_start_rad, pre.q_rad])
        if checker is not None:
            with checker.fingers_open(open_w):
                failed, ms, replanned = _check(arm, checker, q_start_rad, pre.q_rad, free, last, up, obstacles,
                                               free_obstacles, cfg, k, landing)  # fmt: skip
            motion_ms += ms
            if failed is not None:
                why = failed
                continue
            if replanned is not None:
                free, _ = quintic(list(replanned.waypoints_rad), cfg.speed_fraction * v, cfg.accel_per_velocity_s * v)
                approach, planner, waypoints = joined(free, last), replanned.planner, replanned.waypoints_rad
            if cfg.closed_fingers_check:
                with checker.fingers_open(width):
                    hit = checker.first_collision(g.q_rad[None], obstacles)
                if hit is not None:
                    why = f"candidate {k}: the closing fingers touch {hit[1]}"
                    continue
        plan = GraspPlan(True, "planned", g, pre.q_rad, lift.q_rad, approach, up, closing_width_m=width,
                         planner=planner, motion_ms=motion_ms, free_waypoints_rad=waypoints,
                         open_width_m=open_w)  # fmt: skip
        return plan, why, k
    return None, why, len(ranked)


def _check(arm: ArmModel, checker: CollisionWorld, q_start_rad: np.ndarray, q_pre_rad: np.ndarray,
           free: JointTrajectory, last: JointTrajectory, up: JointTrajectory, obstacles: Mapping[str, Obstacle],
           free_obstacles: Mapping[str, Obstacle], cfg: PlanConfig, k: int,
           landing: Mapping[str, Obstacle]):  # type: ignore[no-untyped-def]  # fmt: skip
    """One candidate's collision checks: the free motion against obstacles and target (around them with
    OMPL when only it collides and ``cfg.replan``), the last approach against ``landing``, the lift
    against the others.
    (why the candidate fails or None, OMPL milliseconds, the re-planned motion or None)."""
    # the free motion must clear the target as well (one pass: the obstacles' union with it)
    hit = checker.first_collision(free.q_rad, free_obstacles)
    if hit is None:
        hit = checker.first_collision(last.q_rad, landing)
        hit = None if hit is None else (len(free.t_s) - 1 + hit[0], hit[1])
    in_free = hit is not None and hit[0] < len(free.t_s) - 1
    ms, motion = 0.0, None
    if in_free and cfg.replan and checker.first_collision(last.q_rad, landing) is None:
        motion = plan_motion(q_start_rad, q_pre_rad, arm.spec.lower_rad, arm.spec.upper_rad, checker, free_obstacles,
                             cfg.motion)  # fmt: skip
        ms = motion.planning_ms
        if not motion.ok:
            return f"candidate {k}: approach collides with {hit[1]}; around it: {motion.reason}", ms, None  # type: ignore[index]
        hit = None
    if hit is not None:
        t_s = np.concatenate([free.t_s, free.t_s[-1] + last.t_s[1:]])
        return f"candidate {k}: approach collides with {hit[1]} at t = {t_s[hit[0]]:.2f} s", ms, None
    hit = checker.first_collision(up.q_rad, obstacles)
    if hit is not None:
        return f"candidate {k}: lift collides with {hit[1]} at t = {up.t_s[hit[0]]:.2f} s", ms, None
    return None, ms, motion


def _level_first(ranked: list[GraspIkResult], symmetry: str, yaw_rad: float, level: float) -> list[GraspIkResult]:
    """ranked with, among the candidates closing across one side (a "box": its width or its length, as
    _closing_width tells them), those whose closing axis y_G rises less than asin(level) first (in score
    order), then the rest: each side keeps its places in the ranking."""
    out = list(ranked)
    cosines = [_side_cosines(np.asarray(g.X_BG, float)[:3, 1], yaw_rad) for g in ranked]
    sides = [symmetry == "box" and along > across for along, across in cosines]
    for s in set(sides):
        places = [i for i, x in enumerate(sides) if x == s]
        mine = sorted((ranked[i] for i in places), key=lambda g: abs(float(np.asarray(g.X_BG)[2, 1])) > level)
        for i, g in zip(places, mine, strict=True):
            out[i] = g
    return out


def _closing_width(X_BG: np.ndarray, det: Detection, symmetry: str, yaw_rad: float, width_m: float) -> float:
    """The width a grasp closes across (m), along its closing axis y_G: the faces' horizontal distance
    (a cylinder's diameter; a box's width across the closing yaw's direction c = R_z(yaw) e_y, or, "box",
    its length when y_G is nearer the other side) divided by |y_G . c|: a tilted grasp whose y_G
    rises by phi closes across width / cos(phi) between vertical faces."""
    y = np.asarray(X_BG, float)[:3, 1]
    if symmetry == "cylinder":
        return width_m / max(float(np.hypot(y[0], y[1])), 1e-9)
    along, across = _side_cosines(y, yaw_rad)
    if symmetry == "box" and along > across:  # nearer the length direction: it closes across the length
        return float(det.size_m[0]) / max(along, 1e-9)
    return width_m / max(across, 1e-9)


def _side_cosines(y_B: np.ndarray, yaw_rad: float) -> tuple[float, float]:
    """(|y . a|, |y . c|): a closing axis y_G (3,) in B against a box's length direction a = R_z(yaw) e_x
    and its width direction c = R_z(yaw) e_y."""
    along = abs(float(y_B[0] * math.cos(yaw_rad) + y_B[1] * math.sin(yaw_rad)))
    return along, abs(float(y_B @ np.array([-math.sin(yaw_rad), math.cos(yaw_rad), 0.0])))


def _retreats(arm: ArmModel, g: GraspIkResult, cfg: PlanConfig, ik: IkConfig,
              rng: np.random.Generator) -> tuple[IkResult, IkResult]:  # fmt: skip
    """IK of the grasp's pre-grasp and lift poses: the pre-grasp ``approach_m`` back along -z_G, else
    ``short_approach_m``; the lift ``lift_m`` up along +z_B, else as high and ``lift_inward_m`` towards
    the base's z axis (near the reach's edge straight up leaves the workspace). The first of each that
    solves, or the last tried (unsolved)."""
    assert g.X_BG is not None
    X = g.X_BG
    backs = [cfg.approach_m] + ([cfg.short_approach_m] if 0 < cfg.short_approach_m < cfg.approach_m else [])
    xy = X[:2, 3]
    inward = -xy / max(float(np.linalg.norm(xy)), 1e-9)
    ups = [np.array([0.0, 0.0, cfg.lift_m])]
    if cfg.lift_inward_m > 0:
        ups.append(np.array([*(cfg.lift_inward_m * inward), cfg.lift_m]))
    for back in backs:
        pre = solve_ik(arm, X @ make_X(np.eye(3), np.array([0.0, 0.0, -back])), g.q_rad, ik, rng)
        if pre.success:
            break
    for up in ups:
        lift = solve_ik(arm, make_X(np.eye(3), up) @ X, g.q_rad, ik, rng)
        if lift.success:
            break
    return pre, lift
