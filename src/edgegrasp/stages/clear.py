"""Clear the table: perceive, pick the best object, grasp it, carry it to the bin, drop it; repeat until the
table is empty or nothing graspable is left (issue 18's task).

One PyBullet cell holds a suite's scene (edgegrasp.suites: scene 0 of the run's scenario) and a bin: an
open tray at a fixed place on the table (``ClearConfig.bin_xy_B_m``, beside the objects' region; a suite
object that would stand where the bin stands is left out of the scene and says so). Every attempt renders
a new frame, so what earlier attempts moved is seen as it is. Perception runs through the run's
*estimated* calibration (edgegrasp.stages.trial.perceive); detections inside the bin's footprint are the
bin and what it holds, and detections off the table's top (its rectangle, which the cell knows as the
planner does: the 2D route's blobs on the floor beyond its edge) are not targets either. The target is
the best unflagged detection (trial.target_order) that has not failed ``retries + 1`` times at that place
(2 cm), nor been refused there since the arm last moved an object; its grasp is planned with every
other detection (as perception saw it: planning.world.detection_shape; the oracle's: the true
shapes), the table and the bin as obstacles, and the target itself along the free motion to the
pre-grasp (OMPL around them where the straight free motion collides), executed, judged (lift and finger contacts:
execution.execute_grasp), then carried to the drop pose above the bin (OMPL) clear of what the bin holds
(a drop pose where the held object fits inside the bin's walls, over the lowest of what it holds; else
the freest drop point; when none is clear of what it holds, regardless of it) and released. An attempt
that misses leaves its object where it lies; its grasp is not planned again (a retry takes the next
candidate: planning.grasp.same_grasp). After each attempt the arm returns to its ready pose along a
planned path (straight, else OMPL around the table's objects; the joints are reset only when no path is
found, and the row says so).

Writes into the clear folder: ``attempts.parquet`` (one row per attempt: ``Attempt``), ``summary.json``
(``ClearSummary``: removed, left, attempts, why it stopped), ``execution.mcap`` (joint states, TCP and
every object's pose through the whole task; each executed attempt's planned approach on /plan/approach:
the free motion's waypoints and the timed path), each attempt's ``attempt_NNN.png`` (the frame with the
detections drawn), each executed attempt's joint curves (``attempt_NNN_joints.png`` and ``.parquet``,
the paper's Figure 6) and ``attempt_NNN.mcap`` (its frame, joints, true poses and context: what
``replan_clear`` and ``edgegrasp replay`` re-plan from; the choice and path come out the same, bit for
bit, on the same inputs: ``plan_attempt`` is the one decision both call). The carry to the bin is
planned with the held object (its perceived shape, fixed to the TCP as planned) clearing the table and
the other objects as well as the arm.
"""

from __future__ import annotations

import json
import math
import re
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from edgegrasp import streams
from edgegrasp.arm.ik import IkConfig, grasp_pose, solve_ik
from edgegrasp.atomic import atomic_write_text, output_dir
from edgegrasp.frames import make_X
from edgegrasp.planning.motion import plan_motion
from edgegrasp.planning.trajectory import joined, quintic
from edgegrasp.planning.world import TRAY_WALL_M, ShapeAt
from edgegrasp.recording import tables
from edgegrasp.records import from_row, to_row
from edgegrasp.scenario import Scenario
from edgegrasp.stages.run import Run, RunSettings

__all__ = ["Attempt", "ClearConfig", "ClearSummary", "clear_scenario", "clear_table", "drop_configuration"]


def _f(unit: str) -> float | None:
    return field(default=None, metadata={"unit": unit})  # type: ignore[return-value]


@dataclass(frozen=True)
class ClearConfig:
    """The task's settings: attempts in all (0: 2 per object + 2), further attempts at one place after a
    failed one, the bin (centre in B, outer size), the drop point (TCP, m: inset from the bin's centre
    towards the arm, height above the table)."""

    max_attempts: int = 0
    retries: int = 1
    # beyond the suites' object region (x_B <= 0.44 m), inside the arm's reach with the TCP pointing down
    bin_xy_B_m: tuple[float, float] = (0.51, -0.08)
    # 6 cm walls let dropped cylinders roll out; 12 x 18 cm overflowed with the clutter suite's 8 cm boxes;
    # 14 x 24 cm filled to 9-15 cm after 4-5 objects and its far third (x 0.56 m) was out of reach (27 of
    # 45 fitted drops reachable): 12 x 34 cm, 3 x 7 fitted drop points (19 of 21 reachable); on 100 clutter
    # scenes drops outside it 14 -> 9, knocked out of it 12 -> 7
    bin_size_m: tuple[float, float, float] = (0.12, 0.34, 0.08)
    # the drop points: the bin's centre and the 4 corners of a rectangle this far (x, y) from it; each
    # drop goes to the one farthest from what the bin holds (as seen), so a pile does not build up
    drop_spread_m: tuple[float, float] = (0.035, 0.07)
    drop_above_table_m: float = 0.14
    # the drop pose fits the held object: of a grid of drop points (drop_grid: x, y across the bin's
    # inside) at three gripper yaws (FIT_YAWS_DEG), those where the held object (as planned, fixed to the
    # TCP) lies inside the bin's walls by this margin, over the lowest of what the bin holds, then the
    # freest; none fits: the drop points above. 0: the drop points above alone (recordings made before).
    # The corners 3.5 cm from the walls dropped long objects onto the wall and out of the bin, the
    # freest point dropped them onto the pile, where they rolled out (fitting_drops)
    drop_fit_margin_m: float = 0.01
    drop_grid: tuple[int, int] = (3, 7)
    # after the release the TCP first rises this far straight up (MoveIt's post-place retreat), then
    # returns: the open fingers of a return that swung away at once dragged an object released onto a
    # high pile out of the bin (clutter scene 13). 0: straight back (recordings made before)
    release_retreat_m: float = 0.06
    settle_s: float = 0.5  # after a drop, before the next frame
    carry_speed_fraction: float = 0.25  # of the joint velocity limits, holding the object (by friction)
    # the pipeline's approaches also clear what depth shows on the table and no detection explains
    # (unexplained_occupancy); recordings made before it: off
    depth_occupancy: bool = True
    # ... where a depth point counts as a surface when this many of its 8 neighbours (every other pixel)
    # lie within 1 cm of it: the flying pixels along depth edges have fewer (0: the 3 x 3 range test of
    # recordings before, which also dropped every surface strip next to a depth edge: the visible rim of
    # an object hidden behind a taller one, which perception misses too)
    occupancy_surface_neighbours: int = 4
    # ... and where a detection may go on out of the camera's sight (hidden_beside): up to this far beyond
    # it, behind a taller object, as high as its top (0: not; recordings made before: 0)
    hidden_beside_m: float = 0.06
    # when no grasp plans because neighbours are in the fingers' way, push one of the blocked objects
    # clear of them (planning.push) and look again: at most this many pushes per task (0: never push;
    # recordings made before pushing: 0), each push_m long
    pushes: int = 4
    push_m: float = 0.05
    # ... a detection counts as blocked when any grasp pass's last failure named a neighbour (a low
    # object's straight-down candidates meet a neighbour, its tilted ones then the table: oracle clutter
    # scenes 20-59, 282 -> 284 removed); False: the last pass's only (recordings made before)
    push_when_any_pass_blocked: bool = True
    # the pipeline's obstacles: each detection's primitive grown by this many of its position's
    # 1-sigma (Detection.position_std_m), at most neighbour_pad_max_m a side (recordings before: 0)
    neighbour_pad_sigma: float = 2.0
    neighbour_pad_max_m: float = 0.005
    # a detection flagged for low confidence alone is planned after every unflagged one, not refused: its
    # confidence is its top face's rectangularity x size x depth coverage, low for any top that is not a
    # rectangle; of 29 such detections on 60 shapes_tune and 40 clutter frames 26 were objects within
    # 2 cm (a phantom's grasp closes on nothing and is not retried there). Recordings before: False
    low_confidence_last: bool = True

    def __post_init__(self) -> None:
        if self.max_attempts < 0:
            raise ValueError(f"max_attempts must be >= 0, got {self.max_attempts}")
        if self.retries < 0:
            raise ValueError(f"retries must be >= 0, got {self.retries}")
        if not (self.neighbour_pad_sigma >= 0 and 0 <= self.neighbour_pad_max_m <= 0.05):
            raise ValueError("neighbour_pad_sigma must be >= 0 and neighbour_pad_max_m within [0, 0.05] m")
        if self.pushes < 0:
            raise ValueError(f"pushes must be >= 0, got {self.pushes}")
        if not (0 <= self.occupancy_surface_neighbours <= 8):
            raise ValueError(
                f"occupancy_surface_neighbours must be within 0..8, got {self.occupancy_surface_neighbours}"
            )
        if not (0 <= self.hidden_beside_m <= 0.2):
            raise ValueError(f"hidden_beside_m must be within [0, 0.2] m, got {self.hidden_beside_m}")
        if not (0 < self.push_m <= 0.2):
            raise ValueError(f"push_m must be within (0, 0.2] m, got {self.push_m}")
        if not all(math.isfinite(v) for v in (*self.bin_xy_B_m, *self.bin_size_m, self.drop_above_table_m)):
            raise ValueError("the bin's position and size must be finite numbers")
        if min(self.bin_size_m) <= 0.02 or max(self.bin_size_m) > 0.5:
            raise ValueError(f"bin_size_m must be within 0.02 .. 0.5 m, got {self.bin_size_m}")
        if not all(0 <= d < h / 2 for d, h in zip(self.drop_spread_m, self.bin_size_m[:2], strict=False)):
            raise ValueError(f"drop_spread_m must be within [0, half the bin's size), got {self.drop_spread_m}")
        if not (0 <= self.release_retreat_m <= 0.2):
            raise ValueError(f"release_retreat_m must be within [0, 0.2] m, got {self.release_retreat_m}")
        if not (0 <= self.drop_fit_margin_m <= 0.05) or not all(1 <= n <= 9 for n in self.drop_grid):
            raise ValueError(
                f"drop_fit_margin_m must be within [0, 0.05] m and drop_grid within 1..9 points a side, "
                f"got {self.drop_fit_margin_m} and {self.drop_grid}"
            )

    def drop_points_B_m(self) -> list[tuple[float, float]]:
        """The drop points (x, y in B, m): the bin's centre first, then the corners at drop_spread_m."""
        (x, y), (dx, dy) = self.bin_xy_B_m, self.drop_spread_m
        corners = [(x + sx * dx, y + sy * dy) for sx in (-1, 1) for sy in (-1, 1)] if dx or dy else []
        return [(x, y), *corners]

    def drop_grid_B_m(self) -> list[tuple[float, float]]:
        """The fitted drops' points (x, y in B, m): drop_grid points a side, evenly across the bin's inside
        (its walls, TRAY_WALL_M, and 2.5 cm more in), row by row along y."""
        inset = TRAY_WALL_M + 0.025
        axes = [
            np.linspace(c - h / 2 + inset, c + h / 2 - inset, n) if n > 1 else np.array([c])
            for c, h, n in zip(self.bin_xy_B_m, self.bin_size_m[:2], self.drop_grid, strict=True)
        ]
        return [(float(x), float(y)) for x in axes[0] for y in axes[1]]


@dataclass(frozen=True)
class Attempt:
    """One attempt's row (attempts.parquet). target: the true object nearest the chosen detection;
    outcome: removed (in the bin), dropped (lifted, not in the bin), missed (not lifted), refused (no
    plan: every candidate detection, with the last reason), pushed (no grasp planned, neighbours in
    the fingers' way: one of the blocked objects pushed clear of them, planning.push; target: the
    pushed object, planner "push (free motion's planner)", motion_ms the push's planning time)."""

    attempt: int
    detections: int = 0
    target: str = ""
    candidates_tried: int = 0
    planner: str = ""
    outcome: str = ""
    reason: str = ""
    pos_err_mm: float | None = _f("mm")
    lift_m: float | None = _f("m")
    perceive_ms: float | None = _f("ms")
    plan_ms: float | None = _f("ms")
    motion_ms: float | None = _f("ms")
    execute_s: float | None = _f("s")
    carry_plan_ms: float | None = _f("ms")
    # recorded samples (record_hz) with the arm touching an object on the table other than the target:
    # during the approach, the grasp and the lift; during the carry to the bin and the return
    arm_contacts: int = 0
    carry_contacts: int = 0
    # the return to the ready pose: "straight" or "ompl" (planned around the table's objects), or
    # "reset: why" when no path was found (the simulation's shortcut: the joints are set)
    return_planner: str = ""
    # the grasp check: the planned closing width (the object across the fingers, as perceived) and
    # the fingers' opening once they stopped (narrower: they closed past it, on a corner or nothing)
    closing_width_mm: float | None = _f("mm")
    opening_mm: float | None = _f("mm")

    def to_row(self) -> dict:
        return to_row(self)

    @staticmethod
    def from_row(row: dict) -> Attempt:
        return from_row(Attempt, row)


@dataclass(frozen=True)
class ClearSummary:
    """The task's outcome (summary.json)."""

    suite: str
    seed: int
    objects: int
    removed: int  # objects in the bin at the end
    attempts: int
    attempts_per_removed: float | None
    stopped: str
    left: dict[str, str]  # object -> why it is still out of the bin (on the table, or fallen off it)
    left_out: dict[str, str]  # suite objects not placed (where the bin stands)
    arm_contacts_with_others: int  # recorded samples (record_hz), arm touching a non-target object: approach
    carry_contacts_with_others: int  # the same during the carries and the returns
    seconds: float


def clear_scenario(sc: Scenario, cfg: ClearConfig, scene: int = 0) -> tuple[Scenario, dict[str, str]]:
    """The run's scene (its suite's scene ``scene``, or its own objects) without the objects whose
    footprint comes within 1 cm of the bin's: (scenario, {left-out object: why})."""
    from edgegrasp.suites import footprint_xy, suite_scene

    scene_sc = suite_scene(sc, scene, max(1, len(sc.objects))) if sc.suite else sc
    lo = np.array(cfg.bin_xy_B_m) - np.array(cfg.bin_size_m[:2]) / 2 - 0.01
    hi = np.array(cfg.bin_xy_B_m) + np.array(cfg.bin_size_m[:2]) / 2 + 0.01
    keep, out = [], {}
    for o in scene_sc.objects:
        fp = footprint_xy(o)
        if np.any(np.all((fp >= lo) & (fp <= hi), axis=1)) or _inside(np.array(o.xy_B_m), lo, hi):
            out[o.name] = "stands where the bin stands"
        else:
            keep.append(o)
    return replace(scene_sc, objects=tuple(keep)), out


def _inside(p_xy: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> bool:
    return bool(np.all(p_xy >= lo) and np.all(p_xy <= hi))


_K3 = np.ones((3, 3), np.uint8)
EMPTY_CLOSE_M = 0.002  # a missed grasp whose fingers closed to within this, touching nothing, held nothing
DROP_TILTS_DEG = (0.0, 15.0, 30.0, 45.0)  # tried in this order: the most upright reachable drop pose
# the fitted drops' gripper yaws: above the bin this wrist points down only within ~15 deg of yaw 0 and
# reaches +-30 deg tilted 15-30 deg, 90 deg nowhere (measured on the default bin's grid)
FIT_YAWS_DEG = (0.0, -30.0, 30.0)


def drop_configuration(cfg: ClearConfig, table_z_B_m: float, xy_B_m: tuple[float, float] | None = None,
                       yaws_rad: tuple[float, ...] = (0.0, math.pi / 2),
                       tilts_deg: tuple[float, ...] = DROP_TILTS_DEG) -> np.ndarray:  # fmt: skip
    """(6,) rad: the right arm's TCP at a drop point above the bin (xy_B_m; default its centre; IK from
    the ready pose), pointing down or, where the arm cannot reach that, tilted by the smallest of
    tilts_deg towards one of 8 azimuths, at the first of yaws_rad that solves; ValueError when none
    is reachable."""
    from edgegrasp.arm.model import ArmModel
    from edgegrasp.arm.spec import default_arm
    from edgegrasp.planning.grasp import ready_configuration

    arm = ArmModel(default_arm("right"))
    q_ready = ready_configuration(arm)
    p = np.array([*(xy_B_m or cfg.bin_xy_B_m), table_z_B_m + cfg.drop_above_table_m])
    ik = IkConfig(max_attempts=8, budget="iterations")
    why = ""
    for tilt in tilts_deg:
        for azimuth in np.arange(8) * math.pi / 4 if tilt else [0.0]:
            for yaw in yaws_rad:
                X = grasp_pose(p, yaw, math.radians(tilt), float(azimuth))
                res = solve_ik(arm, X, q_ready, ik, np.random.default_rng(0))
                if res.success:
                    return res.q_rad  # type: ignore[no-any-return]
                why = res.reason
    raise ValueError(f"the bin's drop point ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m in B is outside the arm's reach, "
                     f"even tilted {tilts_deg[-1]:.0f} deg ({why})")  # fmt: skip


def drop_configurations(cfg: ClearConfig, table_z_B_m: float) -> dict[tuple[float, float], np.ndarray]:
    """{drop point: configuration} of the bin's drop points the arm reaches (drop_configuration); the
    centre must be reachable (ValueError), a corner that is not is left out."""
    points = cfg.drop_points_B_m()
    out = {points[0]: drop_configuration(cfg, table_z_B_m)}
    for xy in points[1:]:
        try:
            out[xy] = drop_configuration(cfg, table_z_B_m, xy)
        except ValueError:
            continue
    return out


def fitted_drop_configurations(cfg: ClearConfig, table_z_B_m: float) -> dict[tuple[float, float, float], np.ndarray]:
    """{(x, y, gripper yaw rad): configuration} of the fitted drops (ClearConfig.drop_fit_margin_m): every
    point of drop_grid_B_m at the gripper yaws FIT_YAWS_DEG the arm reaches tilted at most 30 deg
    (drop_configuration); {} when the margin is 0."""
    out: dict[tuple[float, float, float], np.ndarray] = {}
    if cfg.drop_fit_margin_m <= 0:
        return out
    for xy in cfg.drop_grid_B_m():
        for yaw in np.radians(FIT_YAWS_DEG):
            try:
                out[(*xy, float(yaw))] = drop_configuration(cfg, table_z_B_m, xy, (float(yaw),), DROP_TILTS_DEG[:3])
            except ValueError:
                continue
    return out


def hull_points_B_m(kind: str, size_m: Sequence[float], X_BO: np.ndarray, n_round: int = 16) -> np.ndarray:
    """(n, 3) m in B: a box's 8 corners, or points on a cylinder's two end circles (n_round each;
    diameter size_m[0], height size_m[2] along its z), at pose X_BO (4, 4)."""
    lx, ly, lz = (float(v) for v in size_m)
    if kind == "cylinder":
        a = np.arange(n_round) * 2 * math.pi / n_round
        ring = np.column_stack([lx / 2 * np.cos(a), lx / 2 * np.sin(a)])
        P = np.vstack([np.column_stack([ring, np.full(n_round, z)]) for z in (-lz / 2, lz / 2)])
    else:
        P = np.array([[sx * lx / 2, sy * ly / 2, sz * lz / 2] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    return P @ X_BO[:3, :3].T + X_BO[:3, 3]  # type: ignore[no-any-return]


def content_boxes_B(content: dict[str, ShapeAt], X_BW: np.ndarray) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """What the bin holds (shapes in W) as (xy lo, xy hi, top z) in B, m: each shape's bounding box."""
    from edgegrasp.frames import X_from_pybullet

    out = []
    for s in content.values():
        P = hull_points_B_m(s.kind, s.size_m, X_BW @ X_from_pybullet(s.position_W_m, s.quat_W_xyzw))
        out.append((P[:, :2].min(axis=0), P[:, :2].max(axis=0), float(P[:, 2].max())))
    return out


def fitting_drops(drops: dict[tuple[float, float, float], np.ndarray], X_BG_of, held_kind: str,  # type: ignore[no-untyped-def]
                  held_size_m: Sequence[float], X_GO: np.ndarray, inner_lo: np.ndarray, inner_hi: np.ndarray,
                  content_B: Sequence[tuple[np.ndarray, np.ndarray, float]],
                  held_xy_B_m: list[np.ndarray]) -> list[tuple[float, float, float]]:  # fmt: skip
    """The fitted drops (keys of ``drops``) where the held object (kind, size, at X_BG_of(q) @ X_GO:
    X_GO (4, 4) the object in the gripper's frame) lies within [inner_lo, inner_hi] (x, y in B, m: the
    bin's inside less the margin), ordered by the top of the highest content beneath it (content_B:
    (xy lo, xy hi, top z) in B, m, each; beneath: its bounding box overlapping the object's grown by
    1 cm), lowest first, then by the distance to the nearest thing the bin holds (held_xy_B_m),
    farthest first, then in the grid's order. The TCP stays at its height: raised to clear a high pile
    (tried), objects fell farther and rolled over the far wall (15 clutter scenes: 109 -> 104 removed)."""
    ranked = []
    for k, (key, q) in enumerate(drops.items()):
        xy = hull_points_B_m(held_kind, held_size_m, X_BG_of(q) @ X_GO)[:, :2]
        lo, hi = xy.min(axis=0), xy.max(axis=0)
        if np.any(lo < inner_lo) or np.any(hi > inner_hi):
            continue
        under = max((top for c_lo, c_hi, top in content_B if np.all(c_lo <= hi + 0.01) and np.all(c_hi >= lo - 0.01)),
                    default=-math.inf)  # fmt: skip
        centre = (lo + hi) / 2
        gap = min((float(np.hypot(*(np.asarray(h, float)[:2] - centre))) for h in held_xy_B_m), default=0.0)
        ranked.append((round(under, 3), -round(gap, 3), k, key))
    return [key for *_, key in sorted(ranked)]


def raised(arm, q_rad: np.ndarray, rise_m: float) -> np.ndarray | None:  # type: ignore[no-untyped-def]
    """(6,) rad: configuration q_rad with its TCP rise_m higher in B, the same orientation (IK from q_rad);
    None for no rise or when the arm does not reach it."""
    if rise_m <= 0:
        return None
    X = arm.fk(q_rad)
    X[2, 3] += rise_m
    res = solve_ik(arm, X, q_rad, IkConfig(max_attempts=8, budget="iterations"), np.random.default_rng(0))
    return res.q_rad if res.success else None  # type: ignore[no-any-return]


def release(robot, arm, cfg: ClearConfig, v_rad_s: np.ndarray, a_rad_s2: np.ndarray) -> bool:  # type: ignore[no-untyped-def]
    """Open the hand where it is, let the object fall and settle (cfg.settle_s), then rise
    cfg.release_retreat_m straight up (where the arm reaches that; raised) at joint speeds v_rad_s,
    accelerations a_rad_s2 (each (6,)). True when a pad still touches something up there (STUCK)."""
    robot.open_gripper()
    robot.wait(cfg.settle_s)
    q_here = robot.joint_state().q_rad
    q_up = raised(arm, q_here, cfg.release_retreat_m)
    if q_up is None:
        return False
    robot.move_joints(quintic([q_here, q_up], v_rad_s, a_rad_s2)[0])
    return any(robot.finger_contacts())


def freest_drop(points: list[tuple[float, float]], held_xy_B_m: list[np.ndarray]) -> tuple[float, float]:
    """The drop point farthest (in x, y) from everything the bin holds (the first point when it is
    empty; the earlier point on a tie)."""
    return drops_by_freedom(points, held_xy_B_m)[0]


def drops_by_freedom(points: list[tuple[float, float]], held_xy_B_m: list[np.ndarray]) -> list[tuple[float, float]]:
    """The drop points, farthest (in x, y) from everything the bin holds first (in their order when it
    is empty or on a tie)."""
    if not held_xy_B_m:
        return list(points)
    held = np.asarray(held_xy_B_m, float)[:, :2]
    gaps = [float(np.min(np.hypot(*(held - np.asarray(p)).T))) for p in points]
    return [points[k] for k in sorted(range(len(points)), key=lambda k: -gaps[k])]


def bin_content(depth_m: np.ndarray, intr, X_BC: np.ndarray, site: Site, top_z_B_m: float,  # type: ignore[no-untyped-def]
                X_WB: np.ndarray, cells: tuple[int, int] = (2, 3),
                floor_m: float = 0.012) -> dict[str, ShapeAt]:  # fmt: skip
    """What the bin holds as the camera sees it: the bin's inside (inset 1 cm from its outer sides, clear
    of the walls) split into cells (nx, ny along x_B, y_B); a cell whose highest depth points (the 95th
    percentile of their z in B, against flying pixels) stand more than floor_m above the table top is a
    box in W from the table top up to that height, over the cell. Pixels without depth see nothing
    (a dark object in the bin is not there for the planner). depth_m (H, W) m along the optical axis,
    distorted pixels (intr), X_BC (4, 4)."""
    import cv2

    from edgegrasp.perception.segment import pixel_rays, points_C

    lo, hi = site.bin_lo + 0.01, site.bin_hi - 0.01
    zs = (top_z_B_m, top_z_B_m + 0.25)
    corners_B = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in zs])
    X_CB = np.linalg.inv(X_BC)
    rvec, _ = cv2.Rodrigues(X_CB[:3, :3])
    px, _ = cv2.projectPoints(corners_B, rvec, X_CB[:3, 3], intr.K, intr.dist)
    w_px, h_px = intr.image_size_px
    (u0, v0), (u1, v1) = np.floor(px.reshape(-1, 2).min(axis=0)), np.ceil(px.reshape(-1, 2).max(axis=0))
    u0, v0, u1, v1 = max(int(u0), 0), max(int(v0), 0), min(int(u1) + 1, w_px), min(int(v1) + 1, h_px)
    if u1 <= u0 or v1 <= v0:
        return {}
    P = points_C(depth_m[v0:v1, u0:u1], pixel_rays(intr)[v0:v1, u0:u1]).reshape(-1, 3)
    P = P[np.isfinite(P).all(axis=1) & (P[:, 2] > 0)]
    P_B = P @ X_BC[:3, :3].T + X_BC[:3, 3]
    inside = np.all((P_B[:, :2] >= lo) & (P_B[:, :2] <= hi), axis=1)
    P_B = P_B[inside]
    out: dict[str, ShapeAt] = {}
    step = (hi - lo) / np.array(cells)
    ij = np.minimum(((P_B[:, :2] - lo) / step).astype(int), np.array(cells) - 1)
    for i in range(cells[0]):
        for j in range(cells[1]):
            z = P_B[(ij[:, 0] == i) & (ij[:, 1] == j), 2]
            if len(z) < 20:
                continue
            height = float(np.quantile(z, 0.95)) - top_z_B_m
            if height > floor_m:
                c = lo + (np.array([i, j]) + 0.5) * step
                X = X_WB @ make_X(np.eye(3), np.array([c[0], c[1], top_z_B_m + height / 2]))
                out[f"in the bin ({i}, {j})"] = ShapeAt.at("box", (float(step[0]), float(step[1]), height), X)
    return out


def _inside_primitive(d, xy_B_m: np.ndarray, pad_m: float = 0.0) -> np.ndarray:  # type: ignore[no-untyped-def]
    """(n,) bool: points xy_B_m (n, 2) inside detection d's footprint (its box at its yaw, or its circle:
    planning.world.detection_shape), grown by pad_m."""
    dx, dy = xy_B_m[:, 0] - d.p_BO_m[0], xy_B_m[:, 1] - d.p_BO_m[1]
    if d.round:
        return np.hypot(dx, dy) <= max(d.size_m[:2]) / 2 + pad_m  # type: ignore[no-any-return]
    c, s = math.cos(d.yaw_rad), math.sin(d.yaw_rad)
    return (np.abs(c * dx + s * dy) <= d.size_m[0] / 2 + pad_m) & (np.abs(-s * dx + c * dy) <= d.size_m[1] / 2 + pad_m)  # type: ignore[no-any-return]


def unexplained_occupancy(depth_m: np.ndarray, table, X_BC: np.ndarray, site: Site, top_z_B_m: float,  # type: ignore[no-untyped-def]
                          X_WB: np.ndarray, dets: Sequence, cell_m: float = 0.012, floor_m: float = 0.010,  # type: ignore[type-arg]
                          ceiling_m: float = 0.15, margin_m: float = 0.010, edge_m: float = 0.01,
                          min_points: int = 5, surface_neighbours: int = 0) -> dict[str, ShapeAt]:  # fmt: skip
    """What the camera sees standing on the table that no detection explains, as boxes (an occupancy
    grid from depth, as MoveIt's octomap layer keeps one): the depth points over the table's top, away
    from the bin (1 cm), between floor_m and ceiling_m above the table top (the arm above), outside
    every detection's primitive grown by margin_m (planning.world.detection_shape), on a surface (with
    surface_neighbours > 0: that many of its 8 neighbours within edge_m of it; else the depth's 3 x 3
    range below edge_m: not a flying pixel at a depth edge), binned into
    cell_m squares in B's x, y (every other pixel's point: 16 per fully seen 12 mm square at the
    reference 1.5 mm per pixel); a square holding min_points or more (not a stray speck) is a
    box in W from the table top up to its points' 95th-percentile height. Objects segmentation merged
    into a neighbour, cut to a fragment or missed (mostly hidden, too dark to see but with depth) stay
    obstacles. depth_m (H, W) m along the optical axis, table: its perception.segment.TableModel (plane,
    per-pixel rays), X_BC (4, 4)."""
    import cv2

    # raised above the table's plane (its model's per-pixel gain: no back-projection of the whole
    # frame) and on a surface: the depth varies less than edge_m over 3 x 3 of them (flying pixels along
    # depth edges, mixtures of the near and the far surface, stand alone; missing depth reads as a step)
    z = np.ascontiguousarray(depth_m[::2, ::2], dtype=np.float32)  # every other pixel
    cv2.patchNaNs(z, 0.0)
    if surface_neighbours > 0:  # on a surface: this many of its 8 neighbours within edge_m of it
        zp = np.pad(z, 1, mode="edge")
        H, W = z.shape
        near = sum((np.abs(zp[1 + dy : 1 + dy + H, 1 + dx : 1 + dx + W] - z) < edge_m).astype(np.uint8)
                   for dy in (-1, 0, 1) for dx in (-1, 0, 1) if dy or dx)  # fmt: skip
        surface = (near >= surface_neighbours) & (z > 0)
    else:
        surface = cv2.subtract(cv2.dilate(z, _K3), cv2.erode(z, _K3)) < edge_m
    h = z * table.gain[::2, ::2] + np.float32(table.plane_C[3])
    vs, us = np.nonzero((h > floor_m) & (h < ceiling_m) & surface)
    r = table.rays[::2, ::2][vs, us].astype(np.float64)
    P = z[vs, us, None].astype(np.float64) * np.column_stack([r, np.ones(len(r))])
    P_B = P @ X_BC[:3, :3].T + X_BC[:3, 3]
    keep = np.all((P_B[:, :2] >= site.table_lo) & (P_B[:, :2] <= site.table_hi), axis=1)
    keep &= ~np.all((P_B[:, :2] >= site.bin_lo - 0.01) & (P_B[:, :2] <= site.bin_hi + 0.01), axis=1)
    P_B = P_B[keep]
    for d in dets:  # what a detection explains: inside its primitive, grown
        top = d.p_BO_m[2] + d.size_m[2] / 2 + margin_m
        P_B = P_B[~(_inside_primitive(d, P_B[:, :2], margin_m) & (P_B[:, 2] <= top))]
    if not len(P_B):
        return {}
    ij = np.floor(P_B[:, :2] / cell_m).astype(np.int64) + 2**20  # cell indices, positive
    # one key per cell, rows of y_B: sorted by (j, i)
    keys, inverse, counts = np.unique(ij[:, 1] * 2**21 + ij[:, 0], return_inverse=True, return_counts=True)
    cells = np.column_stack([keys // 2**21, keys % 2**21]) - 2**20  # (j, i)
    # each cell's 95th-percentile height (the points sorted by cell, then by height)
    order = np.lexsort((P_B[:, 2], inverse.ravel()))
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])
    top_B = P_B[order[first + (0.95 * (counts - 1)).astype(np.int64)], 2]
    full = counts >= min_points
    cells, top_B = cells[full], top_B[full]
    # runs of occupied cells along x_B (one row of y_B each) become one box as high as its highest
    out: dict[str, ShapeAt] = {}
    k = 0
    while k < len(cells):
        e = k + 1
        while e < len(cells) and cells[e, 0] == cells[k, 0] and cells[e, 1] == cells[e - 1, 1] + 1:
            e += 1
        (j, i0), i1, height = cells[k], cells[e - 1, 1], float(top_B[k:e].max()) - top_z_B_m
        mid = np.array([(i0 + i1 + 1) / 2 * cell_m, (j + 0.5) * cell_m, top_z_B_m + height / 2])
        size = ((i1 - i0 + 1) * cell_m, cell_m, height)
        out[f"unexplained ({i0}..{i1}, {j})"] = ShapeAt.at("box", size, X_WB @ make_X(np.eye(3), mid))
        k = e
    return out


def hidden_beside(depth_m: np.ndarray, intr, X_BC: np.ndarray, site: Site, top_z_B_m: float, X_WB: np.ndarray,  # type: ignore[no-untyped-def]
                  dets: Sequence, reach_m: float = 0.06, cell_m: float = 0.008,  # type: ignore[type-arg]
                  nearer_m: float = 0.01) -> dict[str, ShapeAt]:  # fmt: skip
    """Where a detection may go on out of the camera's sight: the table squares (cell_m in B's x, y) up
    to reach_m beyond detection i's footprint where a point at its top's height is hidden (the depth at
    its pixel is nearer_m or more nearer to the camera than the point: something taller stands in
    front), inside no detection's footprint and connected to i's, as boxes in W from the table top to
    i's top (runs along x_B), named "detection i (hidden beside it, ...)". Perception ends a half-hidden
    object where the camera stops seeing it (a 25 x 43 mm box seen 25 x 20 behind a 56 mm cylinder:
    pipeline clutter scene 47), and fingers planned around what was seen grazed the rest; a detection's
    own hidden squares are its own, not its obstacle. depth_m (H, W) m along the optical axis, intr its
    camera.calibration.CameraIntrinsics, X_BC (4, 4)."""
    import cv2

    from edgegrasp.frames import inv_X, project_points

    H, W = depth_m.shape
    X_CB = inv_X(X_BC)
    usable = [(i, d) for i, d in enumerate(dets) if site.usable(d)]
    out: dict[str, ShapeAt] = {}
    for i, d in usable:
        top = float(d.p_BO_m[2] + d.size_m[2] / 2)
        h = top - top_z_B_m
        if h < 0.005:
            continue
        r = max(d.size_m[:2]) / 2 + reach_m
        n = math.ceil(2 * r / cell_m)
        lo = np.floor((np.asarray(d.p_BO_m[:2], float) - r) / cell_m) * cell_m  # squares aligned in B
        ii, jj = np.meshgrid(np.arange(n), np.arange(n))  # (rows: y, columns: x)
        xy = np.column_stack([lo[0] + (ii.ravel() + 0.5) * cell_m, lo[1] + (jj.ravel() + 0.5) * cell_m])
        own = _inside_primitive(d, xy)
        free = ~own & _inside_primitive(d, xy, reach_m)
        for j, e in usable:
            if j != i:
                free &= ~_inside_primitive(e, xy)
        free &= np.all((xy >= site.table_lo) & (xy <= site.table_hi), axis=1)
        if not free.any():
            continue
        P_C = np.column_stack([xy, np.full(len(xy), top)]) @ X_CB[:3, :3].T + X_CB[:3, 3]
        uv = np.rint(project_points(P_C, np.eye(4), intr.K, intr.dist)).astype(np.int64)
        seen = (uv[:, 0] >= 0) & (uv[:, 0] < W) & (uv[:, 1] >= 0) & (uv[:, 1] < H) & (P_C[:, 2] > 0)
        z = np.full(len(xy), np.nan)
        z[seen] = depth_m[uv[seen, 1], uv[seen, 0]]
        with np.errstate(invalid="ignore"):
            hidden = free & (z > 0) & (z < P_C[:, 2] - nearer_m)
        if not hidden.any():
            continue
        # the hidden squares connected (8-neighbours) to the detection's own
        grid = (hidden | own).reshape(n, n).astype(np.uint8)
        _, labels = cv2.connectedComponents(grid, connectivity=8)
        keep = set(np.unique(labels.ravel()[own])) - {0}
        mask = hidden.reshape(n, n) & np.isin(labels, list(keep))
        for row in range(n):  # runs along x_B
            cols = np.flatnonzero(mask[row])
            if not len(cols):
                continue
            breaks = np.flatnonzero(np.diff(cols) > 1)
            for a, b in zip(np.r_[0, breaks + 1], np.r_[breaks, len(cols) - 1], strict=True):
                c0, c1 = int(cols[a]), int(cols[b])
                mid = np.array([lo[0] + (c0 + c1 + 1) / 2 * cell_m, lo[1] + (row + 0.5) * cell_m, top_z_B_m + h / 2])
                size = ((c1 - c0 + 1) * cell_m, cell_m, h)
                out[f"detection {i} (hidden beside it, {row}: {c0}..{c1})"] = ShapeAt.at(
                    "box", size, X_WB @ make_X(np.eye(3), mid)
                )
    return out


def _others_hidden(unexplained: dict[str, ShapeAt] | None, own: str) -> dict[str, ShapeAt]:
    """``unexplained`` (seen_unexplained) without the hidden continuation of ``own`` ("detection i"): the
    target's own hidden squares are its own, not its obstacle."""
    return {n: b for n, b in (unexplained or {}).items() if not n.startswith(f"{own} (hidden")}


def seen_unexplained(
    inp,
    cfg: ClearConfig,
    site: Site,
    sc: Scenario,
    depth_m: np.ndarray,  # type: ignore[no-untyped-def]
    dets: Sequence,
) -> dict[str, ShapeAt]:  # type: ignore[type-arg]
    """unexplained_occupancy of one frame through the run's calibration (inp: trial.TrialInputs) and the
    detections' hidden continuations (hidden_beside, cfg.hidden_beside_m > 0), or nothing when
    cfg.depth_occupancy is off."""
    if not cfg.depth_occupancy:
        return {}
    out = unexplained_occupancy(depth_m, inp.table, inp.X_BC, site, sc.table.top_z_B_m, sc.X_WB, dets,
                                surface_neighbours=cfg.occupancy_surface_neighbours)  # fmt: skip
    if cfg.hidden_beside_m > 0:
        out |= hidden_beside(depth_m, inp.intr, inp.X_BC, site, sc.table.top_z_B_m, sc.X_WB, dets, cfg.hidden_beside_m)
    return out


def oracle_detections(sc: Scenario, X_WO: dict[str, np.ndarray], names: set[str]) -> list:  # type: ignore[type-arg]
    """What a perfect perception would report of the named objects: each one's true centre p_BO, yaw
    of its longer side and size (a URDF object: the box of its extents, and its true footprint as an
    irregular detection's outline), nothing flagged. The
    benchmark's oracle plans from these, to separate perception and calibration from planning."""
    from edgegrasp.perception.pose import Detection
    from edgegrasp.stages.run import truth_B

    truth = truth_B({n: X for n, X in X_WO.items() if n in names}, sc.X_WB)
    out = []
    for o in sc.objects:
        if o.name not in truth:
            continue
        p, yaw = truth[o.name]
        lx, ly, lz = o.size_m
        if ly > lx:
            lx, ly, yaw = ly, lx, yaw + math.pi / 2
        outline, irregular = None, False
        if o.kind == "urdf":  # its true footprint, as perception's irregular route reports one
            c, s_ = math.cos(truth[o.name][1]), math.sin(truth[o.name][1])
            outline = o.geometry().footprint_O_m @ np.array([[c, s_], [-s_, c]]) + p[:2]
            irregular = True
        out.append(Detection((0.0, 0.0), 0, p, math.remainder(yaw, math.pi), 0.0, (lx, ly, lz),
                             o.kind == "cylinder", 1.0, (), np.zeros((0, 2)), outline_B_m=outline,
                             irregular=irregular))  # fmt: skip
    return out


@dataclass(frozen=True)
class Site:
    """The clear task's fixed geometry: the table's top and the bin's footprint (x, y bounds in B, m),
    the bin's and the table's collision boxes in W."""

    table_lo: np.ndarray
    table_hi: np.ndarray
    bin_lo: np.ndarray
    bin_hi: np.ndarray
    bin_shape: ShapeAt
    table_shape: ShapeAt
    # the bin's floor and walls as they stand (planning.world.tray_parts): what a held object must clear
    # on its way in (bin_shape, the solid box, keeps the arm above it)
    bin_parts: dict[str, ShapeAt] = field(default_factory=dict)

    @staticmethod
    def of(sc: Scenario, cfg: ClearConfig) -> Site:
        from edgegrasp.planning.world import scene_obstacles, tray_parts

        t = sc.table
        bin_xy, bin_half = np.array(cfg.bin_xy_B_m), np.array(cfg.bin_size_m[:2]) / 2
        X_W_bin = sc.X_WB @ make_X(np.eye(3), np.array([*cfg.bin_xy_B_m, t.top_z_B_m + cfg.bin_size_m[2] / 2]))
        table_shape = scene_obstacles((), {}, t, sc.X_WB)[1]
        centre, half = np.array(t.centre_xy_B_m), np.array(t.size_xy_m) / 2
        X_W_tray = sc.X_WB @ make_X(np.eye(3), np.array([*cfg.bin_xy_B_m, t.top_z_B_m]))
        parts = {f"bin part {k}": ShapeAt.at("box", size, X_W_tray @ make_X(np.eye(3), np.array(c)))
                 for k, (c, size) in enumerate(tray_parts(cfg.bin_size_m))}  # fmt: skip
        return Site(centre - half, centre + half, bin_xy - bin_half, bin_xy + bin_half,
                    ShapeAt.at("box", cfg.bin_size_m, X_W_bin), table_shape, parts)  # fmt: skip

    def holds(self, p_B: np.ndarray, top_z_B_m: float) -> bool:
        """Whether a point p_B (3,) lies in the bin (over its footprint, not fallen below the table top)."""
        return _inside(p_B[:2], self.bin_lo, self.bin_hi) and p_B[2] > top_z_B_m - 0.02

    def usable(self, det) -> bool:  # type: ignore[no-untyped-def]
        """On the table's top and not over the bin (or what it holds)."""
        return not _in_bin(det, self.bin_lo, self.bin_hi) and _inside(det.p_BO_m[:2], self.table_lo, self.table_hi)


@dataclass(frozen=True)
class AttemptPlan:
    """What one attempt decided from its detections: the candidate detections in order (indices), the
    chosen one (None: every one refused), the true object it is named after, its plan (the last
    refusal when none), candidates tried, each refusal ("object: reason") and where (p_BO), the
    obstacles of the chosen (or last) plan."""

    targets: list[int]
    chosen: int | None
    name: str
    plan: object  # GraspPlan
    tried: int
    refusals: list[str]
    refused_at: list[np.ndarray]
    obstacles: dict  # type: ignore[type-arg]
    target_shape: ShapeAt | None = None  # the chosen target's own primitive (perceived; the oracle's: true)
    # what was placed as obstacles ({key: primitive}: "detection i", or the oracle's object names), and
    # the refused detections whose last refusal named a neighbour in the fingers' way: (index, its key, name)
    placed: dict = field(default_factory=dict)  # type: ignore[type-arg]
    blocked: list[tuple[int, str, str]] = field(default_factory=list)


def plan_attempt(inp, settings: RunSettings, cfg: ClearConfig, sc: Scenario, site: Site, dets: list,  # type: ignore[no-untyped-def,type-arg]
                 X_WO: dict[str, np.ndarray], remaining: set[str], oracle: bool, history: list[np.ndarray],
                 q_start_rad: np.ndarray, collision,
                 body: dict[str, ShapeAt] | None = None,
                 avoid_X_BG: Sequence[np.ndarray] = (),
                 unexplained: dict[str, ShapeAt] | None = None) -> AttemptPlan:  # fmt: skip
    """Choose and plan one attempt (module doc): the usable detections not failed retries + 1 times at
    their place (history: where attempts failed or were refused), best first (trial.target_order),
    planned in turn until one plans, against the table, the bin, the robot's own body (``body``: the
    torso and the other arm, sim.collision.body_obstacles) and every other detection (the oracle: the
    true shapes of the objects still on the table, X_WO), never repeating a grasp that missed
    (``avoid_X_BG``: the next candidate instead); the approaches also clear ``unexplained`` (what depth
    shows and no detection explains: unexplained_occupancy). The same inputs give the same answer:
    the live task and its replay both call this."""
    from edgegrasp.planning.grasp import EARLIER_PASSES, plan_grasp
    from edgegrasp.planning.world import detection_shape, scene_obstacles
    from edgegrasp.stages.trial import nearest, target_order

    X_BW = np.linalg.inv(sc.X_WB)
    truth = {n: ((X_BW @ X)[:3, 3], 0.0) for n, X in X_WO.items() if n in remaining}
    targets = [i for i in target_order(dets) if site.usable(dets[i])
               and _failures_near(dets[i].p_BO_m, history) <= cfg.retries]  # fmt: skip
    if oracle:
        placed = {n: b for n, b in scene_obstacles(sc.objects, X_WO, sc.table, sc.X_WB)[0].items() if n in remaining}
    else:  # the planner knows what perception saw, on the table's top, out of the bin
        placed = {f"detection {i}": detection_shape(d, sc.X_WB, _pad_m(d, cfg)) for i, d in enumerate(dets)
                  if site.usable(d)}  # fmt: skip
    out = AttemptPlan(targets, None, "", None, 0, [], [], {}, placed=placed)
    for i in targets:
        det = dets[i]
        if cfg.low_confidence_last and det.flags and all(f.startswith("low confidence") for f in det.flags):
            det = replace(det, flags=())  # planned after every confident detection (target_order): see ClearConfig
        name = nearest(truth, det.p_BO_m) if truth else ""
        own = name if oracle else f"detection {i}"
        obstacles = {"table": site.table_shape, "bin": site.bin_shape, **(body or {})}
        obstacles |= {n: b for n, b in placed.items() if n != own}
        others = [d.outline_B_m for j, d in enumerate(dets) if j != i and d.outline_B_m is not None]
        # the grasp and its last approach clear the target's own box or cylinder (the oracle's detections
        # are the true ones), shrunk by approach_target_inset_m: a sweep, not a graze
        landing = detection_shape(det, sc.X_WB, -settings.plan.approach_target_inset_m)
        seen = _others_hidden(unexplained, own)
        plan = plan_grasp(inp.arm, det, q_start_rad, collision, {**obstacles, **seen}, settings.plan,
                          inp.workspace, inp.cooperative, placed.get(own), others, avoid_X_BG, landing)  # fmt: skip
        out = replace(out, name=name, plan=plan, tried=out.tried + plan.candidates_tried, obstacles=obstacles,
                      target_shape=placed.get(own))  # fmt: skip
        if plan.ok:
            return replace(out, chosen=i)
        out.refused_at.append(np.asarray(det.p_BO_m, float))
        out.refusals.append(f"{name}: {plan.reason}")
        # a neighbour named by any pass's last failure (PlanConfig's passes: straight down, tilted, ...)
        said = plan.reason if cfg.push_when_any_pass_blocked else plan.reason.partition(EARLIER_PASSES)[0]
        if any(re.search(rf"(with|touch) {re.escape(n)}(?![\w])", said) for n in placed if n != own):
            out.blocked.append((i, own, name))
    return out


def plan_push_attempt(inp, cfg: ClearConfig, sc: Scenario, site: Site, dets: list, choice: AttemptPlan,  # type: ignore[no-untyped-def,type-arg]
                      q_start_rad: np.ndarray, collision, body: dict[str, ShapeAt] | None,
                      unexplained: dict[str, ShapeAt] | None, pushed_at: Sequence[np.ndarray]):  # fmt: skip
    """A push (planning.push) of one of a refused attempt's blocked detections (``choice.blocked``, in the
    order they were tried), none pushed before at its place (``pushed_at``, 2 cm): its footprint pushed
    ``cfg.push_m`` clear of the other usable detections' footprints, on the table, away from the bin,
    ending in the arm's workspace; the pusher clear of the table, the bin, the body, the other
    detections and ``unexplained``. (PushPlan, the detection's index or None, its obstacle key, its
    name, the obstacles the push was planned against). The same inputs give the same answer."""
    from edgegrasp.planning.push import PushConfig, PushPlan, footprint_B_m, plan_push, push_directions

    pcfg = PushConfig(distance_m=cfg.push_m)
    top = sc.table.top_z_B_m
    feet = {i: footprint_B_m(d) for i, d in enumerate(dets) if site.usable(d)}
    whys: list[str] = []
    for i, own, name in choice.blocked:
        if i not in feet or _failures_near(dets[i].p_BO_m, list(pushed_at)) > 0:
            continue
        h = float(dets[i].size_m[2])

        def reachable(xy: np.ndarray, h: float = h) -> bool:
            return bool(inp.workspace.in_workspace(np.array([*xy, top + h / 2]))[0])

        others = [f for j, f in feet.items() if j != i]
        dirs = push_directions(feet[i], others, site.table_lo, site.table_hi, site.bin_lo, site.bin_hi, pcfg, reachable)
        if not dirs:
            whys.append(f"{name}: no push direction keeps it clear of the others, on the table and in reach")
            continue
        obstacles = {"table": site.table_shape, "bin": site.bin_shape, **(body or {}),
                     **{n: b for n, b in choice.placed.items() if n != own},
                     **_others_hidden(unexplained, own)}  # fmt: skip
        plan = plan_push(inp.arm, feet[i], dirs, top, q_start_rad, collision, obstacles, choice.placed.get(own), pcfg)
        if plan.ok:
            return plan, i, own, name, obstacles
        whys.append(f"{name}: {plan.reason}")
    return PushPlan(False, "; ".join(whys) or "no refused object was blocked by a neighbour"), None, "", "", {}


# a pad of the open hand touches something off the table (after a grasp's back-out or lift, or 6 cm above
# the release): an object jammed between the fingers at the stroke, which opening never releases; carried
# on, it was dragged through the next attempts' neighbours (pipeline clutter scene 93: 5 misses and ~700
# samples of the arm touching other objects), so the task stops
STUCK = "an object is stuck between the open fingers"


def clear_table(run: Run, out: str | Path, cfg: ClearConfig, echo=print, scene: int = 0,  # type: ignore[no-untyped-def]
                oracle: bool = False) -> ClearSummary:  # fmt: skip
    """Clear the run's scene (module doc; a suite's scene ``scene``) into folder ``out``; the run must hold
    a calibrated run's stages (capture, calibrate, table, handeye, workspace). ``oracle``: plan from the
    true poses and shapes (oracle_detections) instead of perceiving. ValueError for a bin the arm
    cannot reach."""
    from edgegrasp.execution import execute_grasp
    from edgegrasp.frames import X_from_pybullet
    from edgegrasp.planning.grasp import GraspPlan
    from edgegrasp.planning.world import detection_shape, scene_obstacles
    from edgegrasp.recording.mcap_io import Recorder
    from edgegrasp.sim.arm import PyBulletArm
    from edgegrasp.sim.capture import write_trial_capture
    from edgegrasp.sim.cell import Cell, add_noise
    from edgegrasp.sim.collision import arm_collision_world, body_obstacles
    from edgegrasp.stages.trial import TrialInputs, _observer, perceive, write_joint_curves, write_overlay

    t_task = time.perf_counter()
    settings: RunSettings = run.settings()
    inp = TrialInputs.load(run)
    sc, left_out = clear_scenario(run.scenario(), cfg, scene)
    top = sc.table.top_z_B_m
    q_drops = drop_configurations(cfg, top)
    q_fits = fitted_drop_configurations(cfg, top)
    n_objects = len(sc.objects)
    budget = cfg.max_attempts or 2 * n_objects + 2
    # what stands off the table's top (the cell knows its table, as the planner does) is no target
    site = Site.of(sc, cfg)
    bin_lo, bin_hi = site.bin_lo, site.bin_hi
    rows: list[Attempt] = []
    failed_at: list[np.ndarray] = []  # where executed attempts failed (p_BO of their detections)
    # where plans were refused since the arm last moved an object (a neighbour in the way may be gone then)
    refused_at: list[np.ndarray] = []
    missed: list[np.ndarray] = []  # the grasps (X_BG) that closed on an object and did not lift it
    pushed_at: list[np.ndarray] = []  # where objects were pushed from (p_BO): not pushed from there again
    pushes_left = [cfg.pushes]
    stopped = f"attempt budget ({budget}) used"
    with output_dir(Path(out)) as tmp, Cell(sc) as cell, Recorder(tmp / "execution.mcap") as rec:
        cell.add_bin(cfg.bin_xy_B_m, cfg.bin_size_m)
        every = max(1, round(240 / settings.online.record_hz))
        holder: list[PyBulletArm] = []
        record = _observer(rec, cell, lambda: holder[0], sc.X_WT)
        watch: list[int] = []  # the bodies the arm must not touch now (the table's objects but the target)
        touched = {"approach": 0, "carry": 0}  # recorded samples with the arm touching one of them, by phase
        phase = ["approach"]
        arm_links = {j for n, j in cell.joint_index.items() if n.startswith("right_")}  # not the torso's base

        def observe(t_s: float) -> None:
            record(t_s)
            if watch and _arm_contacts(cell, watch, arm_links):
                touched[phase[0]] += 1

        robot = PyBulletArm(cell, "right", observe, every, inp.q_ready_rad)
        holder.append(robot)
        robot.connect()
        robot.enable()
        robot.reset()
        robot.wait(settings.execute.settle_s)
        collision = arm_collision_world(cell, "right", settings.plan.collision_margin_m)
        body = body_obstacles(cell, "right")  # the left arm at home, where it stays
        X_BW = np.linalg.inv(sc.X_WB)

        def on_table() -> dict[str, np.ndarray]:
            """Objects still on the table (not in the bin, not fallen off): {name: p_BO}."""
            poses = cell.object_poses_W()
            p_B = {n: (X_BW @ X)[:3, 3] for n, X in poses.items()}
            return {n: p for n, p in p_B.items() if p[2] > top - 0.02 and not _inside(p[:2], bin_lo, bin_hi)}

        def done(row: Attempt, outcome: str, reason: str) -> None:
            rows.append(replace(row, outcome=outcome, reason=reason, arm_contacts=touched["approach"] - before[0],
                                carry_contacts=touched["carry"] - before[1]))  # fmt: skip

        spec = inp.arm.spec
        v_free = settings.plan.speed_fraction * spec.velocity_limits_rad_s

        def go_ready(obstacles: dict, also: dict | None = None) -> str:  # type: ignore[type-arg]
            """Back to the ready pose around the obstacles (and ``also`` where a path clears them too: what
            the bin held before a drop) (the planner's name), or reset when no path."""
            for around in ([{**obstacles, **also}] if also else []) + [obstacles]:
                path = plan_motion(robot.joint_state().q_rad, inp.q_ready_rad, spec.lower_rad, spec.upper_rad,
                                   collision, around, settings.plan.motion)  # fmt: skip
                if path.ok:
                    break
            if not path.ok:
                robot.reset()
                robot.wait(cfg.settle_s)
                return f"reset: {path.reason}"
            traj, _ = quintic(list(path.waypoints_rad), v_free, settings.plan.accel_per_velocity_s * v_free)
            robot.move_joints(traj)
            robot.wait(cfg.settle_s)
            return path.planner

        def push_instead(k: int, row: Attempt, choice: AttemptPlan, dets: list, q_start: np.ndarray,  # type: ignore[type-arg]
                         unexplained: dict[str, ShapeAt], X_WO: dict[str, np.ndarray], remaining: set[str],
                         refusals: str) -> str:  # fmt: skip
            """Push one of the refused attempt's blocked objects clear of its neighbours (plan_push_attempt)
            and record the attempt as "pushed": "" when it pushed, else why not."""
            t0 = time.perf_counter()
            push, i, own, name, around = plan_push_attempt(inp, cfg, sc, site, dets, choice, q_start, collision, body,
                                                           unexplained, pushed_at)  # fmt: skip
            row = replace(row, plan_ms=(row.plan_ms or 0.0) + (time.perf_counter() - t0) * 1e3)
            if not push.ok or i is None or push.direction is None:
                return push.reason
            pushes_left[0] -= 1
            pushed_at.append(np.asarray(dets[i].p_BO_m, float))
            _record_push(rec, k, push, robot.t_s)
            p0 = (X_BW @ X_WO[name])[:3, 3] if name else np.asarray(dets[i].p_BO_m, float)
            watch[:] = [b for n, b in cell.objects.items() if n != name and n in remaining]
            robot.open_gripper(0.0)  # the closed fingers push
            robot.move_joints(push.approach)
            robot.move_joints(push.push)
            phase[0] = "carry"
            # back to the ready pose around the pushed object where the push left it (as planned)
            yaw = push.direction.yaw_rad
            moved_W = sc.X_WB[:3, :3] @ (cfg.push_m * np.array([math.cos(yaw), math.sin(yaw), 0.0]))
            was = choice.placed.get(own)
            there = {}
            if was is not None:
                at_W = tuple(map(float, np.asarray(was.position_W_m) + moved_W))
                there = {"the pushed object": replace(was, position_W_m=at_W)}
            row = replace(row, target=name, planner=f"push ({push.planner})", motion_ms=push.planning_ms,
                          candidates_tried=push.directions_tried,
                          pos_err_mm=1000 * float(np.linalg.norm(dets[i].p_BO_m - p0)),
                          return_planner=go_ready({**around, **there}))  # fmt: skip
            p1 = (X_BW @ cell.object_poses_W()[name])[:3, 3] if name else p0
            refused_at.clear()  # the scene changed: what was refused may plan now
            gap = push.direction
            done(row, "pushed", f"pushed {name} {100 * cfg.push_m:.0f} cm towards {math.degrees(yaw):.0f} deg "
                 f"(clearance {1000 * gap.clearance_before_m:.0f} -> {1000 * gap.clearance_after_m:.0f} mm as "
                 f"planned; it moved {100 * float(np.linalg.norm((p1 - p0)[:2])):.1f} cm) | {refusals}")  # fmt: skip
            return ""

        for k in range(budget):
            watch.clear()
            phase[0] = "approach"
            before = (touched["approach"], touched["carry"])
            remaining = on_table()
            if not remaining:
                stopped = "the table is empty"
                break
            X_WO = cell.object_poses_W()
            q_start = robot.joint_state().q_rad
            if oracle:
                dets, perceive_ms = oracle_detections(sc, X_WO, set(remaining)), 0.0
                unexplained: dict[str, ShapeAt] = {}  # the oracle knows every object
            else:
                frame = add_noise(cell.render(), sc, streams.TRIAL_NOISE.rng(sc.seed, 10_000 + k))
                dets, perceive_ms = perceive(inp, frame.rgb, frame.depth_m, settings.perceive)
                t0 = time.perf_counter()
                unexplained = seen_unexplained(inp, cfg, site, sc, frame.depth_m, dets)
                perceive_ms += (time.perf_counter() - t0) * 1e3
                write_overlay(tmp, frame.rgb, dets, f"attempt_{k:03d}.png")
            # a place refused since the arm last moved an object is not planned again (the same answer)
            history = failed_at + refused_at * (cfg.retries + 1)
            t0 = time.perf_counter()
            choice = plan_attempt(inp, settings, cfg, sc, site, dets, X_WO, set(remaining), oracle, history, q_start,
                                  collision, body, missed, unexplained)  # fmt: skip
            plan_ms = (time.perf_counter() - t0) * 1e3
            row = Attempt(attempt=k, detections=len(dets), perceive_ms=perceive_ms)
            if not choice.targets:
                stopped = "nothing graspable is left" if dets else "nothing is detected"
                break
            if not oracle:  # what the replay re-plans from (the oracle's inputs are X_WO alone)
                meta = {"attempt": k, "remaining": sorted(remaining), "history_B_m": [h.tolist() for h in history],
                        "clear": asdict(cfg), "chosen": choice.chosen, "target": choice.name,
                        "avoid_X_BG": [X.tolist() for X in missed],
                        "pushed_at_B_m": [p.tolist() for p in pushed_at], "pushes_left": pushes_left[0]}  # fmt: skip
                write_trial_capture(tmp / f"attempt_{k:03d}.mcap", sc, frame, X_WO, cell, robot.joint_state(),
                                    settings.online.trial_capture_compression, {"/clear/attempt": meta})  # fmt: skip
            refused_at.extend(choice.refused_at)
            plan, name, obstacles = choice.plan, choice.name, choice.obstacles
            det = dets[choice.chosen if choice.chosen is not None else choice.targets[-1]]
            assert isinstance(plan, GraspPlan)
            p_true = (X_BW @ X_WO[name])[:3, 3] if name else det.p_BO_m
            row = replace(row, target=name, candidates_tried=choice.tried, plan_ms=plan_ms,
                          pos_err_mm=1000 * float(np.linalg.norm(det.p_BO_m - p_true)),
                          planner=plan.planner, motion_ms=plan.motion_ms)  # fmt: skip
            if not plan.ok:
                refusals = " | ".join(choice.refusals)
                if pushes_left[0] > 0 and choice.blocked:
                    why = push_instead(k, row, choice, dets, q_start, unexplained, X_WO, set(remaining), refusals)
                    if not why:
                        continue
                    refusals += f" | push: {why}"
                done(row, "refused", refusals)
                continue
            _record_plan(rec, k, plan, robot.t_s)
            write_joint_curves(tmp, plan, f"attempt_{k:03d}_joints")
            watch[:] = [b for n, b in cell.objects.items() if n != name and n in remaining]
            refused_at.clear()
            res = execute_grasp(robot, plan, settings.execute, lambda n=name: cell.object_z_W_m(n),  # type: ignore[misc]
                                cell.objects[name], spec.gripper.stroke_m)  # fmt: skip
            row = replace(row, lift_m=res.lift_m, execute_s=res.execute_s, opening_mm=1000 * res.opening_m,
                          closing_width_mm=1000 * plan.closing_width_m)  # fmt: skip
            if not res.success:
                empty = res.opening_m < EMPTY_CLOSE_M and not any(res.contacts)
                # the fingers closed on nothing: nothing is there to retry (a phantom, or it moved away);
                # they stopped at the stroke: the object spans it as it lies (a retry jammed it in the hand)
                final = empty or not res.closed
                failed_at.extend([np.asarray(det.p_BO_m, float)] * (cfg.retries + 1 if final else 1))
                assert plan.grasp is not None and plan.grasp.X_BG is not None
                missed.append(plan.grasp.X_BG)
                why = res.reason + ("; closed on nothing: not retried there" if empty else "")
                why += "; not retried there" if not res.closed else ""
                robot.open_gripper()
                if any(robot.finger_contacts()):  # off the table, the open hand still holds something
                    done(row, "missed", f"{why}; {STUCK}")
                    stopped = f"{STUCK} (attempt {k}): the task stops for an operator"
                    break
                phase[0] = "carry"
                row = replace(row, return_planner=go_ready(obstacles))
                done(row, "missed", why)
                continue
            phase[0] = "carry"
            # what the bin holds: seen (pipeline), or known (the oracle); its shapes stick out above the
            # bin's box when it fills, and a carry through them knocks them out of it
            if oracle:
                p_B = {n: (X_BW @ X)[:3, 3] for n, X in X_WO.items()}
                inside = [n for n, p in p_B.items() if n != name and _inside(p[:2], bin_lo, bin_hi)]
                truth = scene_obstacles(sc.objects, X_WO, sc.table, sc.X_WB)[0]
                content = {f"{n} (in the bin)": truth[n] for n in inside}
                held_xy = [p_B[n] for n in inside]
            else:  # seen: the depth over the bin (perception's detections miss what lies in it)
                content = bin_content(frame.depth_m, inp.intr, inp.X_BC, site, top, sc.X_WB)
                held_xy = [d.p_BO_m for d in dets
                           if _in_bin(d, bin_lo, bin_hi, 0.0) and d.size_m[0] < cfg.bin_size_m[0]]  # fmt: skip
                held_xy += [(X_BW @ np.array([*b.position_W_m, 1.0]))[:3] for b in content.values()]
            # the held object goes with the TCP as planned (its perceived shape; the oracle's: the true
            # one) and must clear the table and the other objects; it is put down into the bin
            held = choice.target_shape if oracle and choice.target_shape is not None else detection_shape(det, sc.X_WB)
            assert plan.grasp is not None and plan.grasp.X_BG is not None
            X_GO = np.linalg.inv(sc.X_WB @ plan.grasp.X_BG) @ X_from_pybullet(held.position_W_m, held.quat_W_xyzw)
            # it clears the bin's walls on its way in (the arm stays above the bin's box) and what the
            # bin holds: to the drop points freest first, then (when none is clear of them) as before
            # to the freest ignoring them
            # (fitted drops first: the held object inside the walls, over the lowest of the content)
            drops = [q_drops[xy] for xy in drops_by_freedom(list(q_drops), held_xy)]
            inset = TRAY_WALL_M + cfg.drop_fit_margin_m
            fitting = fitting_drops(q_fits, inp.arm.fk, held.kind, held.size_m, X_GO, bin_lo + inset,
                                    bin_hi - inset, content_boxes_B(content, X_BW), held_xy)  # fmt: skip
            fits = [q_fits[key] for key in fitting[:3]]
            order = fits + drops
            tries = [(q, content) for q in order] + [(order[0], {})] if content else [(q, {}) for q in fits + drops[:1]]
            with collision.holding(held.kind, held.size_m, X_GO, frozenset({"bin"})):
                for q_drop, around in tries:
                    carry = plan_motion(robot.joint_state().q_rad, q_drop, spec.lower_rad, spec.upper_rad,
                                        collision, {**obstacles, **site.bin_parts, **around},
                                        settings.plan.motion)  # fmt: skip
                    if carry.ok:
                        break
            row = replace(row, carry_plan_ms=carry.planning_ms)
            if not carry.ok:
                failed_at.append(np.asarray(det.p_BO_m, float))
                robot.open_gripper()  # where it is, above its place (the lift)
                row = replace(row, return_planner=go_ready(obstacles))
                done(row, "dropped", f"no path to the bin: {carry.reason}")
                continue
            v = inp.arm.spec.velocity_limits_rad_s
            v_carry = cfg.carry_speed_fraction * v
            traj, _ = quintic(list(carry.waypoints_rad), v_carry, settings.plan.accel_per_velocity_s * v_carry)
            robot.move_joints(traj)
            if release(robot, inp.arm, cfg, v_carry, settings.plan.accel_per_velocity_s * v_carry):
                done(row, "dropped", f"released over the bin, it rose with the retreat: {STUCK}")
                stopped = f"{STUCK} (attempt {k}): the task stops for an operator"
                break
            p = (X_BW @ cell.object_poses_W()[name])[:3, 3]
            row = replace(row, return_planner=go_ready(obstacles, content))
            if site.holds(p, top):  # in the bin (on what it holds, maybe)
                done(row, "removed", "in the bin")
            else:
                failed_at.append(np.asarray(det.p_BO_m, float))
                where = f"({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m in B"
                done(row, "dropped", f"released, came to rest at {where}, not in the bin")
        else:
            if not on_table():
                stopped = "the table is empty"
        last: dict[str, str] = {}
        for r in rows:  # a refusal row names every detection it refused ("object: reason | ...")
            said = [p.partition(": ") for p in r.reason.split(" | ")] if r.outcome == "refused" else []
            for who, _, why in said or [(r.target, "", r.reason)]:
                if who:
                    last[who] = f"last attempt {r.attempt}: {r.outcome}, {why}"
        never = "never a target (not detected, or within 1 cm of the bin)"
        if stopped.startswith(STUCK):
            never = "not attempted: the task stopped"
        left = {n: last.get(n, never) for n in on_table()}
        fell = {n: f"fell off the table ({last.get(n, 'not a target')})" for n, X in cell.object_poses_W().items()
                if (X_BW @ X)[2, 3] < top - 0.02}  # fmt: skip
        left |= fell
        # in the hand (a task stopped, STUCK)
        in_hand = {n for n, b in cell.objects.items() if any(robot.finger_contacts(b))}
        left |= {n: f"{STUCK} ({last.get(n, 'not a target')})" for n in in_hand}
        # what the bin holds at the end (an object that rolled out again is not counted)
        poses_B = {n: (X_BW @ X)[:3, 3] for n, X in cell.object_poses_W().items() if n not in in_hand}
        removed = int(sum(site.holds(p, top) for p in poses_B.values()))
        summary = ClearSummary(
            suite=sc.suite or "", seed=sc.seed, objects=n_objects, removed=removed, attempts=len(rows),
            attempts_per_removed=(len(rows) / removed) if removed else None, stopped=stopped, left=left,
            left_out=left_out, arm_contacts_with_others=touched["approach"],
            carry_contacts_with_others=touched["carry"],
            seconds=time.perf_counter() - t_task,
        )  # fmt: skip
        tables.write(tmp / "attempts.parquet", tables.records_table(Attempt, [r.to_row() for r in rows]))
        atomic_write_text(tmp / "summary.json", json.dumps(asdict(summary), indent=2) + "\n")
    echo(f"clear: {removed}/{n_objects} objects in the bin in {len(rows)} attempts ({stopped})")
    return summary


PLAN_SCHEMA = {
    "title": "edgegrasp.PlannedPath",
    "type": "object",
    "description": "an attempt's planned approach: the free motion's waypoints (rad) and the timed path",
}


def _record_plan(rec, attempt: int, plan, t_s: float) -> None:  # type: ignore[no-untyped-def]
    """The attempt's planned approach into the execution recording at the sim time it starts (t_s): the
    free motion's waypoints (OMPL's, shortened; or the straight segment's ends) and the timed joint
    path, which a replay re-plans and compares, and a plot shows beside the executed joints."""
    traj = plan.approach
    msg = {"attempt": attempt, "planner": plan.planner, "waypoints_rad": plan.free_waypoints_rad.tolist(),
           "t_s": traj.t_s.tolist(), "q_rad": traj.q_rad.tolist()}  # fmt: skip
    rec.record("/plan/approach", msg, round(t_s * 1e9), PLAN_SCHEMA)


PUSH_SCHEMA = {
    "title": "edgegrasp.PlannedPush",
    "type": "object",
    "description": "an attempt's planned push: direction (rad about z_B), TCP start and end (m in B), the timed path",
}


def _record_push(rec, attempt: int, push, t_s: float) -> None:  # type: ignore[no-untyped-def]
    """The attempt's planned push into the execution recording at the sim time it starts (t_s)."""
    path = joined(push.approach, push.push)
    msg = {"attempt": attempt, "planner": push.planner, "yaw_rad": push.direction.yaw_rad,
           "start_B_m": push.start_B_m.tolist(), "end_B_m": push.end_B_m.tolist(),
           "waypoints_rad": push.free_waypoints_rad.tolist(),
           "t_s": path.t_s.tolist(), "q_rad": path.q_rad.tolist()}  # fmt: skip
    rec.record("/plan/push", msg, round(t_s * 1e9), PUSH_SCHEMA)


def _pad_m(det, cfg: ClearConfig) -> float:  # type: ignore[no-untyped-def]
    """How much a detection's obstacle grows a side (m): neighbour_pad_sigma x its position's 1-sigma,
    at most neighbour_pad_max_m (a detection without one: the cap)."""
    s = float(det.position_std_m)
    sigma = s if math.isfinite(s) else math.inf
    return min(cfg.neighbour_pad_max_m, cfg.neighbour_pad_sigma * sigma) if cfg.neighbour_pad_sigma > 0 else 0.0


def _in_bin(det, lo: np.ndarray, hi: np.ndarray, margin_m: float = 0.01) -> bool:  # type: ignore[no-untyped-def]
    """Whether a detection lies over the bin's footprint (grown by margin_m): the bin, or what it holds."""
    return _inside(np.asarray(det.p_BO_m[:2], float), lo - margin_m, hi + margin_m)


def _failures_near(p_B: np.ndarray, failed_at: list[np.ndarray], radius_m: float = 0.02) -> int:
    """How many failed attempts were at (within radius_m in x, y of) this place."""
    return sum(float(np.hypot(*(np.asarray(p_B)[:2] - f[:2]))) < radius_m for f in failed_at)


def _arm_contacts(cell, bodies: list[int], links: set[int]) -> int:  # type: ignore[no-untyped-def]
    """PyBullet contact points between these links of the robot (an arm's) and these bodies, now."""
    import pybullet as pb

    c = cell.client
    return sum(sum(p[3] in links for p in pb.getContactPoints(cell.robot, b, physicsClientId=c)) for b in bodies)


def clear_run(run: Run, cfg: ClearConfig, echo=print) -> ClearSummary:  # type: ignore[no-untyped-def]
    """clear_table into the run's clear/ folder, registered as the run's stage "clear"."""
    folder = run.path("clear")
    summary = clear_table(run, folder, cfg, echo)
    run.register("clear", sorted(p for p in folder.rglob("*") if p.is_file()))
    return summary


def summary_markdown(run: Run, summary: ClearSummary) -> str:
    """The task's outcome and its attempts, for a Prefect artifact and the terminal."""
    import pyarrow.parquet as pq

    rows = [Attempt.from_row(r) for r in pq.read_table(run.path("clear/attempts.parquet")).to_pylist()]
    per = "-" if summary.attempts_per_removed is None else f"{summary.attempts_per_removed:.2f}"
    lines = [f"# edgegrasp clear `{run.root}`", "",
             f"**{summary.removed}/{summary.objects}** objects in the bin in {summary.attempts} attempts "
             f"({per} per object removed); stopped: {summary.stopped}; arm touching other objects on the table in "
             f"{summary.arm_contacts_with_others} recorded samples of the approaches and lifts, "
             f"{summary.carry_contacts_with_others} of the carries and returns", "",
             "| attempt | target | planner | outcome | reason | pos err (mm) | plan (ms) |",
             "| --- | --- | --- | --- | --- | --- | --- |"]  # fmt: skip
    for r in rows:
        err = "-" if r.pos_err_mm is None else f"{r.pos_err_mm:.1f}"
        plan = "-" if r.plan_ms is None else f"{r.plan_ms:.1f}"
        lines.append(f"| {r.attempt} | {r.target} | {r.planner} | {r.outcome} | {r.reason[:80]} | {err} | {plan} |")
    for name, why in {**summary.left, **summary.left_out}.items():
        lines.append(f"\n- {name}: {why}")
    return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class ClearReplan:
    """A recorded clear run re-planned (replan_clear): per attempt, the recorded and the re-planned
    choice and whether the planned approach is the same, bit for bit (max |dq| rad when not)."""

    attempts: list[dict]  # type: ignore[type-arg]

    @property
    def identical(self) -> bool:
        return all(a["same_choice"] and a["same_plan"] for a in self.attempts)


def replan_clear(src_folder: str | Path, run: Run) -> ClearReplan:
    """Perceive and plan every recorded attempt of a clear folder again (its attempt_NNN.mcap: the frame,
    the joints, the true poses, the attempt's context) with ``run``'s calibration and settings, and
    compare each choice and planned approach with the recorded ones (execution.mcap's /plan/approach).
    The collision world is the robot alone at its recorded joints, the obstacles primitives as the live
    task placed them. ValueError for a folder without attempt recordings."""
    from edgegrasp.recording.mcap_io import read_topics
    from edgegrasp.sim.cell import Cell
    from edgegrasp.sim.collision import arm_collision_world, body_obstacles
    from edgegrasp.stages.replay import read_trial_capture
    from edgegrasp.stages.trial import TrialInputs, perceive

    folder = Path(src_folder)
    files = sorted(folder.glob("attempt_*.mcap"))
    if not files:
        raise ValueError(f"{folder} holds no attempt recordings (attempt_NNN.mcap) of a clear run")
    plans = read_topics(folder / "execution.mcap", ["/plan/approach", "/plan/push"])[0]
    recorded = {m["attempt"]: m for t, _, m in plans if isinstance(m, dict) and t == "/plan/approach"}
    recorded_push = {m["attempt"]: m for t, _, m in plans if isinstance(m, dict) and t == "/plan/push"}
    settings, inp = run.settings(), TrialInputs.load(run)
    out: list[dict] = []  # type: ignore[type-arg]
    cell = None
    try:
        for path in files:
            cap = read_trial_capture(path)
            (meta,) = [m for _, _, m in read_topics(path, ["/clear/attempt"])[0]] or [None]
            if cap is None or not isinstance(meta, dict) or cap.joint_state is None:
                raise ValueError(f"{path} is not a clear attempt's recording (frame, joints and /clear/attempt)")
            fields = {k: tuple(v) if isinstance(v, list) else v for k, v in meta["clear"].items()}
            fields.setdefault("depth_occupancy", False)  # recorded before there was one
            fields.setdefault("pushes", 0)  # recorded before pushing
            fields.setdefault("neighbour_pad_sigma", 0.0)  # ... and before the obstacles' padding
            fields.setdefault("low_confidence_last", False)  # ... and before low-confidence detections were tried
            fields.setdefault("occupancy_surface_neighbours", 0)  # ... and before the neighbour surface test
            fields.setdefault("drop_fit_margin_m", 0.0)  # ... and before the drops fitted the held object
            fields.setdefault("release_retreat_m", 0.0)  # ... and before the retreat after the release
            fields.setdefault("push_when_any_pass_blocked", False)  # ... and before every pass's refusal counted
            fields.setdefault("hidden_beside_m", 0.0)  # ... and before the detections' hidden continuations
            sc, cfg = cap.scenario, ClearConfig(**fields)  # type: ignore[arg-type]
            if cell is None:
                cell = Cell(replace(sc, objects=()))
                collision = arm_collision_world(cell, "right", settings.plan.collision_margin_m)
            cell.set_torso_joints(cap.joint_state["torso_joints"])
            body = body_obstacles(cell, "right")
            X_WO = {o["name"]: np.array(o["X_WO"]) for o in cap.frame["objects"]}
            dets, _ = perceive(inp, cap.rgb, cap.depth_m, settings.perceive)
            site = Site.of(sc, cfg)
            unexplained = seen_unexplained(inp, cfg, site, sc, cap.depth_m, dets)
            choice = plan_attempt(inp, settings, cfg, sc, site, dets, X_WO, set(meta["remaining"]), False,
                                  [np.array(h) for h in meta["history_B_m"]], np.array(cap.joint_state["q_rad"]),
                                  collision, body, [np.array(X) for X in meta.get("avoid_X_BG", [])],
                                  unexplained)  # fmt: skip
            k = int(meta["attempt"])
            was = recorded.get(k)
            plan = choice.plan
            q_new = plan.approach.q_rad if choice.chosen is not None else None  # type: ignore[attr-defined]
            q_old = np.array(was["q_rad"]) if was is not None else None
            both = q_new is not None and q_old is not None and q_new.shape == q_old.shape
            same = (q_new is None and q_old is None) or (both and np.array_equal(q_new, q_old))  # type: ignore[arg-type]
            dq = float(np.max(np.abs(q_new - q_old))) if both else None  # type: ignore[operator]
            if k in recorded_push or (choice.chosen is None and choice.blocked and meta.get("pushes_left", 0) > 0):
                # a refused attempt that pushed (or could have): the push planned again from the same inputs
                pushed_at = [np.array(p) for p in meta.get("pushed_at_B_m", [])]
                q_at = np.array(cap.joint_state["q_rad"])
                push = plan_push_attempt(
                    inp, cfg, sc, site, dets, choice, q_at, collision, body, unexplained, pushed_at
                )[0]
                was_push = recorded_push.get(k)
                q_push = joined(push.approach, push.push).q_rad if push.ok else None  # type: ignore[arg-type]
                q_was = np.array(was_push["q_rad"]) if was_push is not None else None
                same = same and ((q_push is None and q_was is None) or (
                    q_push is not None and q_was is not None and q_push.shape == q_was.shape
                    and bool(np.array_equal(q_push, q_was))))  # fmt: skip
            out.append({"attempt": k, "recorded_target": meta["target"], "target": choice.name,
                        "recorded_chosen": meta["chosen"], "chosen": choice.chosen,
                        "same_choice": meta["chosen"] == choice.chosen and meta["target"] == choice.name,
                        "planner": getattr(plan, "planner", ""), "same_plan": bool(same), "pushed": k in recorded_push,
                        "max_dq_rad": dq})  # fmt: skip
    finally:
        if cell is not None:
            cell.close()
    return ClearReplan(out)
