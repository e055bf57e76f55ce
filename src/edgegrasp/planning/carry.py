"""Two-arm carrying: a grasp for each hand on opposite ends of one object, a synchronised approach, and
a closed-chain motion in which the object follows a Cartesian path and each hand holds its grasp.

Frames: T the torso (both arms' bases B_r, B_l are translations of it: arm.md), O the object (centred
in it, x_O across it, y_O along the span between the hands, z_O up), G_r, G_l the two TCPs. The
hands hold fixed offsets X_OG_r, X_OG_l; along the object's path X_TO(s) each hand's target is
X_TG(s) = X_TO(s) X_OG, solved by IK for each arm at dense waypoints, each seeded by the one before
(a continuous branch; a jump larger than ``max_joint_step_rad`` between waypoints is a refusal). One
time law s(t) (quintic, rest to rest) drives both arms, its duration the shortest under both arms'
velocity and acceleration limits: with q'(s), q''(s) the path derivatives, qd = q' sd and
qdd = q'' sd^2 + q' sdd, and the quintic's peaks |sd| <= 1.875 / T, |sdd| <= 5.7735 / T^2 (Lynch &
Park, sec. 9.2 and 9.4, time scaling of a path).

The left arm is the right arm mirrored in T's x-z plane (arm.md): its grasp offset is the right one's
reflected, R -> S R S, p -> S p with S = diag(1, -1, 1), so the same joint angles serve both sides of a
symmetric carry.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from edgegrasp.arm.ik import IkConfig, grasp_pose, solve_ik
from edgegrasp.arm.model import ArmModel
from edgegrasp.arm.urdf import LinkGeometry
from edgegrasp.frames import make_X, rot_z
from edgegrasp.planning.trajectory import PEAK_ACC, PEAK_VEL
from edgegrasp.robot.interface import JointTrajectory

S_Y = np.diag([1.0, -1.0, 1.0])  # the reflection y -> -y (T's x-z plane)
CARRY_KINDS = ("tray", "bar", "box")
FINGER_TIP_PAST_TCP_M = LinkGeometry().finger_tip_past_tcp_m  # the fingertips' ends past the TCP along z_G
FINGER_THICK_M = LinkGeometry().finger_size_m[1]  # ... and each finger's thickness along y_G
# a squeezed object's end faces must be this high: the fingertip's edge presses squeeze_below_top_m below
# the top or 1 cm above the table, the higher of the two
MIN_SQUEEZE_HEIGHT_M = 0.03


@dataclass(frozen=True)
class CarryObject:
    """What two hands carry: an open tray (floor and four walls ``wall_m`` thick) with a round handle
    (a rod along x_O, ``handle_d_m`` across, its top level with the walls', ``handle_out_m`` beyond each
    end wall, on two brackets), a bar held at its two ends, or a box squeezed between the hands;
    size_m = (width along x_O, length along y_O between the ends, height) m, the tray's without its
    handles."""

    kind: str
    size_m: tuple[float, float, float]
    wall_m: float = 0.006
    mass_kg: float = 0.3
    handle_d_m: float = 0.014
    handle_out_m: float = 0.04

    def handle_y_O_m(self) -> float:
        """|y_O| of a tray's handle axes (m)."""
        return self.size_m[1] / 2 + self.handle_out_m

    def handle_z_O_m(self) -> float:
        """z_O of a tray's handle axes (m): their tops level with the walls'."""
        return self.size_m[2] / 2 - self.handle_d_m / 2

    def __post_init__(self) -> None:
        if self.kind not in CARRY_KINDS:
            raise ValueError(f"unknown object kind {self.kind!r}; expected one of {', '.join(CARRY_KINDS)}")
        if not all(math.isfinite(v) and v > 0 for v in (*self.size_m, self.wall_m, self.mass_kg)):
            raise ValueError(f"object size, wall and mass must be positive, got {self.size_m}, {self.wall_m}, "
                             f"{self.mass_kg}")  # fmt: skip
        if self.kind == "tray" and 2 * self.wall_m >= min(self.size_m[:2]):
            raise ValueError(f"a tray's walls ({self.wall_m} m) leave no inside in {self.size_m}")


@dataclass(frozen=True)
class CarryConfig:
    """The carry's settings: the lift and the approach (m), the path's waypoint spacing (m and rad), the
    grasp search (rolls about the handle, rad), speeds (fractions of the joint
    velocity limits; accelerations a = accel_per_velocity_s x v), the IK's per-waypoint budget."""

    lift_m: float = 0.10
    approach_m: float = 0.08
    grip_depth_m: float = 0.015  # the TCP this far below the top of what it pinches
    handle_depth_m: float = 0.008  # ... this far past a handle's axis (the fingertips 5 mm further)
    step_m: float = 0.01
    step_rad: float = math.radians(3.0)
    roll_step_rad: float = math.radians(10.0)
    max_roll_rad: float = math.radians(60.0)  # about a tray's handle
    max_incline_rad: float = math.radians(20.0)  # the pads against a bar's or box's faces
    max_squeeze_roll_rad: float = math.radians(40.0)  # a squeezing hand leaning in over the box
    squeeze_below_top_m: float = 0.02  # ... its fingertip touching the end face this far below the top
    release_m: float = 0.03  # ... and letting go: this far away from the other hand while rising approach_m
    squeeze_plan_depth_m: float = 0.003  # ... its held path planned this far inside the contact (1 mm measured)
    stroke_margin_m: float = 0.01  # what each hand closes across must be this much narrower than its stroke
    max_joint_step_rad: float = 0.25
    speed_fraction: float = 0.3  # free motion to the pre-grasps
    carry_speed_fraction: float = 0.15  # holding the object
    accel_per_velocity_s: float = 2.0
    # False: the benchmark's baseline, each arm interpolating in joint space between the ends of each
    # leg (lift, move, lower) over the closed chain's duration, the hands' poses held only there
    closed_chain: bool = True
    # the grasps' IK: the closed form's branches (exact for arm.md's arm), no DLS search where none is in
    # limits (an unreachable grasp answers in ~0.1 ms, not the timeout)
    ik: IkConfig = field(default_factory=lambda: IkConfig(max_attempts=30, dls_fallback=False, budget="iterations"))


@dataclass(frozen=True)
class CarryPlan:
    """A planned carry, or why not (ok False: ``stage`` where it failed, ``reason`` one line). Segments,
    each a pair of trajectories of one duration (right, left): approach (ready -> pre-grasps), descend
    (-> grasps), then after the grippers close the closed chain: lift, move, lower (each rest to rest),
    then after they open: retreat (back along the approach). X_TO_path (m, 4, 4): the object's poses at
    the closed chain's waypoints, carry_q its joints there; X_OG: (right, left) offsets."""

    ok: bool
    stage: str = ""
    reason: str = ""
    X_OG: tuple[np.ndarray, np.ndarray] | None = None
    segments: dict[str, tuple[JointTrajectory, JointTrajectory]] = field(default_factory=dict)
    X_TO_path: np.ndarray | None = None
    carry_q: tuple[np.ndarray, np.ndarray] | None = None  # (m, 6) rad each: the closed chain's waypoints
    grasps_tried: int = 0
    plan_ms: float = 0.0
    squeeze: bool = False  # the hands press the object's ends (squeezes) instead of closing on them


def mirror_X(X: np.ndarray) -> np.ndarray:
    """A pose reflected in T's x-z plane, kept right-handed: R -> S R S, p -> S p (S = diag(1, -1, 1))."""
    out = np.eye(4)
    out[:3, :3] = S_Y @ X[:3, :3] @ S_Y
    out[:3, 3] = S_Y @ X[:3, 3]
    return out


def grasp_choices(obj: CarryObject, cfg: CarryConfig, squeeze: bool = False) -> list[tuple[float, float]]:
    """The right hand's grasps to try, (yaw, roll) rad: the TCP pointing down at yaw (arm.ik.grasp_pose),
    then turned by roll about x_O, smallest roll first. A tray's handle is a rod along x_O: the fingers
    close across it (along y_O: yaw 0 or pi) and may turn about it by any roll, the pads still closing
    antipodally on the rod; a bar's or box's end closes across its width (yaw +-pi/2), the roll tilting
    the pads against its faces (up to max_incline_rad). A squeezed box (``squeeze``): the back of one
    closed finger against each end face (y_G along y_O: this arm's wrist does not reach y_G along x_O
    at table height), the hand leaning in over the box by a roll about x_O of 0 .. max_squeeze_roll_rad
    (straight down is out of reach here too): the fingertip's back edge touches the face."""
    yaws = (0.0, math.pi) if obj.kind == "tray" else (math.pi / 2, -math.pi / 2)
    limit = cfg.max_roll_rad if obj.kind == "tray" else cfg.max_incline_rad
    if squeeze:  # the closed fingers' back against each end face, the hand leaning in over the box
        n = int(cfg.max_squeeze_roll_rad / cfg.roll_step_rad + 1e-9)
        return [(yaw, k * cfg.roll_step_rad) for k in range(n + 1) for yaw in (0.0, math.pi)]
    rolls = sorted({r for k in range(int(limit / cfg.roll_step_rad + 1e-9) + 1)
                    for r in (k * cfg.roll_step_rad, -k * cfg.roll_step_rad)}, key=lambda r: (abs(r), r))  # fmt: skip
    return [(yaw, roll) for roll in rolls for yaw in yaws]


def hand_offsets(obj: CarryObject, yaw_rad: float, roll_rad: float, cfg: CarryConfig,
                 squeeze: bool = False) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """(X_OG_r, X_OG_l): the right hand at the -y_O end, the left at the +y_O end (its mirror image).
    A tray: the TCP handle_depth_m past its handle's axis along the approach, at the middle; a bar and
    a box: at the end, inset by a pad's width, grip_depth_m below the top. A squeezed box: pointing down
    beside its end face, leaning in over the box by roll about x_O, the back edge of the nearer closed
    finger's tip (a finger's thickness from the TCP along y_G, 5 mm past it along z_G) touching the face
    squeeze_below_top_m below the box's top (above its centre: the box hangs below the two contacts),
    or 1 cm above the table for a low box."""
    from edgegrasp.frames import rot_x

    if squeeze:
        h, c, s = obj.size_m[2], math.cos(roll_rad), math.sin(roll_rad)
        z_touch = max(h / 2 - cfg.squeeze_below_top_m, -h / 2 + 0.01)
        p = np.array([0.0, -obj.size_m[1] / 2 - (FINGER_THICK_M * c + FINGER_TIP_PAST_TCP_M * s),
                      z_touch - (FINGER_THICK_M * s - FINGER_TIP_PAST_TCP_M * c)])  # fmt: skip
        X = grasp_pose(p, yaw_rad, 0.0, 0.0)
        X_r = make_X(rot_x(roll_rad) @ X[:3, :3], p)
        return X_r, mirror_X(X_r)
    if obj.kind == "tray":
        p = np.array([0.0, -obj.handle_y_O_m(), obj.handle_z_O_m()])
    else:
        p = np.array([0.0, -obj.size_m[1] / 2 + 0.02, obj.size_m[2] / 2 - cfg.grip_depth_m])
    X = grasp_pose(p, yaw_rad, 0.0, 0.0)
    R = rot_x(roll_rad) @ X[:3, :3]
    if obj.kind == "tray":  # the rod well inside the pads, not at their tips
        p = p + cfg.handle_depth_m * R[:, 2]
    X_r = make_X(R, p)
    return X_r, mirror_X(X_r)


def closing_width_m(obj: CarryObject) -> float:
    """What each hand's fingers close across: a tray's handle, a bar's or box's width."""
    return obj.handle_d_m if obj.kind == "tray" else obj.size_m[0]


def squeezes(obj: CarryObject, stroke_m: float, cfg: CarryConfig) -> bool:
    """Whether the hands squeeze obj between them (a box no hand closes across: wider than the stroke
    less stroke_margin_m) instead of each closing on one end."""
    return obj.kind == "box" and closing_width_m(obj) > stroke_m - cfg.stroke_margin_m


def object_path(X_TO_start: np.ndarray, X_TO_goal: np.ndarray, lift_m: float, step_m: float,
                step_rad: float) -> tuple[np.ndarray, list[tuple[str, int]]]:  # fmt: skip
    """The object's poses (m, 4, 4) in T: straight up lift_m, across to above the goal (position and
    yaw linear: both poses stand upright on their z_O), straight down; waypoints at most step_m and
    step_rad apart. Also each leg's name and the index where it ends (a leg of no length is left out)."""
    up = np.array([0.0, 0.0, lift_m])
    p0, p1 = X_TO_start[:3, 3], X_TO_goal[:3, 3]
    yaw0 = math.atan2(X_TO_start[1, 0], X_TO_start[0, 0])
    dyaw = (math.atan2(X_TO_goal[1, 0], X_TO_goal[0, 0]) - yaw0 + math.pi) % (2 * math.pi) - math.pi
    legs = {"lift": (p0, p0 + up, 0.0, 0.0), "move": (p0 + up, p1 + up, 0.0, dyaw), "lower": (p1 + up, p1, dyaw, dyaw)}
    poses, ends = [X_TO_start.copy()], []
    for name, (a, b, ya, yb) in legs.items():
        n = math.ceil(max(float(np.linalg.norm(b - a)) / step_m, abs(yb - ya) / step_rad) - 1e-9)
        for k in range(1, n + 1):
            f = k / n
            poses.append(make_X(rot_z(yaw0 + ya + f * (yb - ya)), a + f * (b - a)))
        if n:
            ends.append((name, len(poses) - 1))
    return np.array(poses), ends


def hand_ik(arm: ArmModel, X_BT: np.ndarray, X_TG: np.ndarray, seed: np.ndarray | None, cfg: CarryConfig,
            near: bool = False) -> np.ndarray | None:  # fmt: skip
    """IK of one hand's target X_TG (in T; X_BT: T in the arm's base B); near: the seed is a waypoint
    away, so damped least squares from it alone first (the same branch, ~10x cheaper), the full search
    only when that fails."""
    if near and seed is not None:
        res = solve_ik(arm, X_BT @ X_TG, seed, _NEAR, None)
        if res.success:
            return res.q_rad
    res = solve_ik(arm, X_BT @ X_TG, seed, cfg.ik, np.random.default_rng(0))
    return res.q_rad if res.success else None


_NEAR = IkConfig(method="dls", max_attempts=1, max_iterations=20, tol=1e-8, budget="iterations")


def chain_ik(arm: ArmModel, X_TO_path: np.ndarray, X_OG: np.ndarray, q0: np.ndarray,
             cfg: CarryConfig) -> tuple[np.ndarray, int, str]:  # fmt: skip
    """One arm's joints (m, 6) along the object's path, each waypoint's IK seeded by the one before;
    (q, index of the first failure or -1, why)."""
    X_BT = np.linalg.inv(arm.spec.X_TB)
    out = [np.asarray(q0, float)]
    for k in range(1, len(X_TO_path)):
        q = hand_ik(arm, X_BT, X_TO_path[k] @ X_OG, out[-1], cfg, near=True)
        if q is None:
            return np.array(out), k, "no IK"
        if np.max(np.abs(q - out[-1])) > cfg.max_joint_step_rad:
            return np.array(out), k, f"the IK branch jumps by {np.max(np.abs(q - out[-1])):.2f} rad"
        out.append(q)
    return np.array(out), -1, ""


def path_duration_s(s: np.ndarray, q_paths: Sequence[np.ndarray], v_max: Sequence[np.ndarray],
                    a_max: Sequence[np.ndarray]) -> float:  # fmt: skip
    """The shortest quintic time law over the path (module doc) under every arm's limits: s (m,) the
    waypoints' parameter, q_paths (m, 6) per arm."""
    T = 1e-3
    for q, v, a in zip(q_paths, v_max, a_max, strict=True):
        d1 = np.gradient(q, s, axis=0)
        d2 = np.gradient(d1, s, axis=0)
        T = max(T, float(np.max(PEAK_VEL * np.abs(d1) / v)))
        T = max(T, float(np.max(np.sqrt((PEAK_VEL**2 * np.abs(d2) + PEAK_ACC * np.abs(d1)) / a))))
    return T


def time_path(s: np.ndarray, q: np.ndarray, T_s: float, rate_hz: float = 240.0) -> JointTrajectory:
    """q(s) (m, 6) at waypoints s (m,), driven by the quintic s(t) over T_s, sampled at rate_hz
    (positions interpolated linearly between waypoints; velocities q'(s) sd)."""
    n = max(2, math.ceil(T_s * rate_hz))
    tau = np.arange(n + 1) / n
    st = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    sd = (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / T_s
    qs = np.column_stack([np.interp(st, s, q[:, j]) for j in range(q.shape[1])])
    d1 = np.gradient(q, s, axis=0)
    qd = np.column_stack([np.interp(st, s, d1[:, j]) for j in range(q.shape[1])]) * sd[:, None]
    return JointTrajectory(tau * T_s, qs, qd)


def _timed(paths: Sequence[np.ndarray], v: Sequence[np.ndarray], cfg: CarryConfig,
           T_s: float | None = None) -> tuple[JointTrajectory, JointTrajectory]:  # fmt: skip
    """Both arms' joint paths (m_i, 6), waypoints evenly spaced in s, driven by one quintic time law:
    the shortest under every arm's limits v (a = accel_per_velocity_s x v), or T_s."""
    ss = [np.linspace(0.0, 1.0, len(q)) for q in paths]
    if T_s is None:
        T_s = max(
            path_duration_s(s, [q], [vv], [cfg.accel_per_velocity_s * vv])
            for s, q, vv in zip(ss, paths, v, strict=True)
        )
    a, b = (time_path(s, q, T_s) for s, q in zip(ss, paths, strict=True))
    return a, b


def _straight(
    arm: ArmModel, X_TG0: np.ndarray, X_TG1: np.ndarray, q0: np.ndarray, cfg: CarryConfig
) -> np.ndarray | None:
    """A Cartesian straight line of one hand: its joints (m, 6) at step_m waypoints (IK), or None."""
    n = max(2, math.ceil(np.linalg.norm(X_TG1[:3, 3] - X_TG0[:3, 3]) / cfg.step_m))
    path = np.array([make_X(X_TG0[:3, :3], X_TG0[:3, 3] + f * (X_TG1[:3, 3] - X_TG0[:3, 3]))
                     for f in np.linspace(0, 1, n + 1)])  # fmt: skip
    q, bad, _ = chain_ik(arm, path, np.eye(4), q0, cfg)
    return None if bad >= 0 else q


_DEPTH = ("grasp", "goal", "workspace", "path", "collision")  # how far a candidate came


def graspable_at_both_ends(right: ArmModel, left: ArmModel, obj: CarryObject, X_TO_start: np.ndarray,
                           X_TO_goal: np.ndarray, cfg: CarryConfig | None = None) -> bool:  # fmt: skip
    """Whether one grasp pair (grasp_choices) has IK for both hands at both the start and the goal: the
    static half of a carry's feasibility (the path between may still fail). A bar's grasps are tried
    pinched, then pressed (as run_trial plans them)."""
    cfg = cfg or CarryConfig()
    X_BT = [np.linalg.inv(a.spec.X_TB) for a in (right, left)]
    must = squeezes(obj, min(a.spec.gripper.stroke_m for a in (right, left)), cfg)
    modes = (True,) if must else (False, True) if obj.kind == "bar" else (False,)  # a bar: pinched, else pressed
    for squeeze in modes:
        for yaw, roll in grasp_choices(obj, cfg, squeeze):
            X_OG = hand_offsets(obj, yaw, roll, cfg, squeeze)
            if all(hand_ik(a, B, X_TO @ X, None, cfg) is not None for X_TO in (X_TO_start, X_TO_goal)
                   for a, B, X in zip((right, left), X_BT, X_OG, strict=True)):  # fmt: skip
                return True
    return False


# (segment, q_r (n, 6), q_l (n, 6), X_OG_r: the right hand's grasp of the object) -> why not, or None
Checker = Callable[[str, np.ndarray, np.ndarray, np.ndarray], str | None]


def plan_carry(
    right: ArmModel,
    left: ArmModel,
    obj: CarryObject,
    X_TO_start: np.ndarray,
    X_TO_goal: np.ndarray,
    q_start: tuple[np.ndarray, np.ndarray],
    cfg: CarryConfig | None = None,
    inside: Callable[[str, np.ndarray], str | None] | None = None,
    check: Checker | None = None,
    squeeze: bool | None = None,
) -> CarryPlan:
    """Plan a two-arm carry of obj from X_TO_start to X_TO_goal (4, 4 in T; upright on the table), the
    arms starting at q_start (right, left) rad. Grasp pairs are tried most upright first; the first
    whose grasps, pre-grasps and whole closed chain have IK within limits and whose segments ``check``
    clears (collisions) is planned. ``inside(which, p_T)`` (points (n, 3) m in T -> None, or why not)
    gates it first: the object's centre along the whole path ("object": the cooperative workspace,
    the paper's rule before moving an object with two arms), then each candidate's hands at every
    waypoint ("right", "left": each arm's own workspace) before their IK. Refusals say which stage
    the candidate that came furthest failed at: grasp (start), goal, workspace, path, collision.
    ``squeeze``: press the object's ends (a bar or a box) instead of closing on them; None: only where
    no hand closes across it (squeezes)."""
    cfg = cfg or CarryConfig()
    t0 = time.perf_counter()
    X_BT = [np.linalg.inv(a.spec.X_TB) for a in (right, left)]
    v = [cfg.speed_fraction * a.spec.velocity_limits_rad_s for a in (right, left)]
    path, ends = object_path(X_TO_start, X_TO_goal, cfg.lift_m, cfg.step_m, cfg.step_rad)
    why: tuple[str, str] = ("grasp", "no grasp pair tried")
    tried = 0

    def failed(stage: str, reason: str) -> None:
        """The refusal reports the candidate that came furthest (the last of those)."""
        nonlocal why
        if _DEPTH.index(stage) >= _DEPTH.index(why[0]):
            why = (stage, reason)

    def refuse(stage: str, reason: str) -> CarryPlan:
        return CarryPlan(False, stage, reason, grasps_tried=tried, X_TO_path=path,
                         plan_ms=(time.perf_counter() - t0) * 1e3)  # fmt: skip

    width, stroke = closing_width_m(obj), min(a.spec.gripper.stroke_m for a in (right, left))
    if squeeze is None:
        squeeze = squeezes(obj, stroke, cfg)
    if squeeze and obj.kind == "tray":
        raise ValueError("a tray is held by its handles, not squeezed")
    if squeeze and obj.size_m[2] < MIN_SQUEEZE_HEIGHT_M:  # before any IK, with the reason
        need_cm = 100 * MIN_SQUEEZE_HEIGHT_M
        return refuse("grasp", f"the {obj.kind} is {100 * obj.size_m[2]:.1f} cm high: squeezing it needs "
                               f"{need_cm:.0f} cm of its end faces")  # fmt: skip
    if width > stroke - cfg.stroke_margin_m and not squeeze:  # no hand closes across it
        margin_mm = 1000 * cfg.stroke_margin_m
        return refuse("grasp", f"the {obj.kind} is {100 * width:.1f} cm across its ends, wider than the hands' "
                               f"{100 * stroke:.1f} cm stroke less {margin_mm:.0f} mm: no hand holds it")  # fmt: skip
    if inside is not None:  # the object's own path first: no grasp can make it reachable
        out = inside("object", path[:, :3, 3])
        if out is not None:
            return refuse("workspace", out)
    for yaw, roll in grasp_choices(obj, cfg, squeeze):
        tried += 1
        X_OG = hand_offsets(obj, yaw, roll, cfg, squeeze)
        grasp = [X_TO_start @ X for X in X_OG]
        back = [make_X(np.eye(3), -cfg.approach_m * g[:3, 2]) @ g for g in grasp]
        found = [hand_ik(a, B, g, None, cfg) for a, B, g in zip((right, left), X_BT, grasp, strict=True)]
        if found[0] is None or found[1] is None:
            failed("grasp", f"no IK for the {'right' if found[0] is None else 'left'} hand's grasp")
            continue
        q_grasp = [found[0], found[1]]
        found = [hand_ik(a, B, g, q, cfg) for a, B, g, q in zip((right, left), X_BT, back, q_grasp, strict=True)]
        if found[0] is None or found[1] is None:
            failed("grasp", f"no IK for the {'right' if found[0] is None else 'left'} hand's pre-grasp")
            continue
        q_pre = [found[0], found[1]]
        at_goal = [hand_ik(a, B, X_TO_goal @ X, None, cfg) for a, B, X in zip((right, left), X_BT, X_OG, strict=True)]
        if at_goal[0] is None or at_goal[1] is None:  # cheaper than finding out at the path's end
            failed("goal", f"no IK for the {'right' if at_goal[0] is None else 'left'} hand's grasp at the goal")
            continue
        if inside is not None:
            out = next((o for side, X in zip(("right", "left"), X_OG, strict=True)
                        if (o := inside(side, (path @ X)[:, :3, 3])) is not None), None)  # fmt: skip
            if out is not None:
                failed("workspace", out)
                continue
        # a squeeze holds the object a few millimetres inside the contact: the held path is planned there,
        # so a plan with no room for it (a joint at its limit) is refused before anything moves
        X_OG_held = X_OG if not squeeze else (
            make_X(np.eye(3), np.array([0.0, cfg.squeeze_plan_depth_m, 0.0])) @ X_OG[0],
            make_X(np.eye(3), np.array([0.0, -cfg.squeeze_plan_depth_m, 0.0])) @ X_OG[1])  # fmt: skip
        held = closed_chain(right, left, path, ends, X_OG_held, (q_grasp[0], q_grasp[1]), cfg, squeeze=squeeze)
        if isinstance(held[0], str):
            failed(held[0], str(held[1]))
            continue
        carry, (q_r, q_l) = held  # type: ignore[misc]
        descend = [_straight(a, b, g, q, cfg) for a, b, g, q in zip((right, left), back, grasp, q_pre, strict=True)]
        if descend[0] is None or descend[1] is None:
            failed("grasp", "no straight descent to the grasps")
            continue
        approach = _timed([np.vstack([q0, q1]) for q0, q1 in zip(q_start, q_pre, strict=True)], v, cfg)
        segments = {"approach": approach, "descend": _timed([descend[0], descend[1]], v, cfg), **carry}
        hit = _collision(segments, X_OG_held[0], check)  # the held legs hold it by X_OG_held
        if hit is not None:
            failed("collision", hit)
            continue
        return CarryPlan(True, "", "", X_OG, segments, path, (q_r, q_l), tried, (time.perf_counter() - t0) * 1e3,
                         squeeze)  # fmt: skip
    return refuse(*why)


def _collision(segments: dict[str, tuple[JointTrajectory, JointTrajectory]], X_OG_r: np.ndarray,
               check: Checker | None) -> str | None:  # fmt: skip
    """The first segment's collision ("segment: why"), or None (also without a checker)."""
    if check is None:
        return None
    return next((f"{name}: {h}" for name, (a, b) in segments.items()
                 if (h := check(name, a.q_rad, b.q_rad, X_OG_r)) is not None), None)  # fmt: skip


Held = tuple[dict[str, tuple[JointTrajectory, JointTrajectory]], tuple[np.ndarray, np.ndarray]]


def closed_chain(right: ArmModel, left: ArmModel, path: np.ndarray, ends: list[tuple[str, int]],
                 X_OG: tuple[np.ndarray, np.ndarray], q_grasp: tuple[np.ndarray, np.ndarray], cfg: CarryConfig,
                 check: Checker | None = None, squeeze: bool = False) -> Held | tuple[str, str]:  # fmt: skip
    """The held legs (lift, move, lower: object_path's ``ends``) and the retreat from the goal for hands
    holding the object by X_OG with joints q_grasp at path[0]: (segments, both arms' waypoint joints
    (m, 6)), or (stage, reason) when there is no IK along the path, no straight retreat or (with
    ``check``) a collision. The retreat backs off along the approach, or (``squeeze``: the hands press
    the object's ends) away from each other by release_m and up: backing off along a vertical approach
    would lift the pressed object with it. Also what a carry replans from once the hands hold the object
    where they really do (a squeeze ends a few millimetres inside the planned contact)."""
    vc = [cfg.carry_speed_fraction * a.spec.velocity_limits_rad_s for a in (right, left)]
    v = [cfg.speed_fraction * a.spec.velocity_limits_rad_s for a in (right, left)]
    chains = [chain_ik(a, path, X, q, cfg) for a, X, q in zip((right, left), X_OG, q_grasp, strict=True)]
    bad = [(c[1], side, c[2]) for c, side in zip(chains, ("right", "left"), strict=True) if c[1] >= 0]
    if bad:
        k, side, what = min(bad)
        p = path[k][:3, 3]
        return "path", (f"{what} for the {side} hand at waypoint {k} of {len(path)} (object at "
                        f"({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m in T)")  # fmt: skip
    q_r, q_l = chains[0][0], chains[1][0]
    carry = {}
    for (name, k1), k0 in zip(ends, [0] + [e for _, e in ends[:-1]], strict=True):
        leg = [q_r[k0 : k1 + 1], q_l[k0 : k1 + 1]]
        carry[name] = _timed(leg, vc, cfg)
        if not cfg.closed_chain:  # the baseline: each arm straight in joint space between the leg's ends
            ends_only = [np.vstack([q[0], q[-1]]) for q in leg]
            carry[name] = _timed(ends_only, vc, cfg, carry[name][0].duration_s)
    goal = [path[-1] @ X for X in X_OG]
    if squeeze:  # each hand away from the object's middle along y_O (the right hand at -y_O), then up
        R_TO = path[-1][:3, :3]
        away = [R_TO @ np.array([0.0, -1.0, 0.0]), R_TO @ np.array([0.0, 1.0, 0.0])]
        up = [make_X(np.eye(3), cfg.release_m * a + np.array([0.0, 0.0, cfg.approach_m])) @ g
              for a, g in zip(away, goal, strict=True)]  # fmt: skip
    else:
        up = [make_X(np.eye(3), -cfg.approach_m * g[:3, 2]) @ g for g in goal]
    retreat = [_straight(a, g, u, q[-1], cfg) for a, g, u, q in zip((right, left), goal, up, (q_r, q_l), strict=True)]
    if retreat[0] is None or retreat[1] is None:
        return "path", "no straight retreat from the goal"
    segments = {**carry, "retreat": _timed([retreat[0], retreat[1]], v, cfg)}
    hit = _collision(segments, X_OG[0], check)
    if hit is not None:
        return "collision", hit
    return segments, (q_r, q_l)
