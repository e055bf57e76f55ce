"""The two-arm carry task (the paper's cooperative example): seeded trials, each a tray placed on a table
in front of the torso and a goal up to 20 cm away; plan (planning.carry), execute in PyBullet with both
arms in step and both grippers force-limited (sim.dual), measure.

Per trial, measured from the simulation: the relative pose between the two TCPs during the closed
chain against what it was when the grippers closed (mm, deg: median, p95, max over the recorded
samples), the object's final pose against the goal (mm, deg about z), the internal force (the peak
over the carry of the hands' opposing push along the object's span: half the difference of the
contact forces each hand exerts on it, projected on y_O), dropped (the object below its lifted height
by more than 2 cm while carried, or off the table at the end), success (at the goal within 1 cm and 3
degrees, never dropped). A refusal is a row too: the planner's stage and reason, nothing moved.

Outputs (``edgegrasp carry --out DIR``): summary.parquet (one row per trial, CarryRow), carry.mcap
(every executed trial: /tf of both TCPs and the object in T, both arms' joint states on
/robot/joint_state, /carry/trial per trial), trial_NNN_joints.parquet and .png (all 12 joints, the
phases marked).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from edgegrasp import streams
from edgegrasp.frames import inv_X, make_X, rot_z, rotation_angle_rad
from edgegrasp.planning.carry import (
    CarryConfig,
    CarryObject,
    CarryPlan,
    closed_chain,
    closing_width_m,
    object_path,
    plan_carry,
    squeezes,
)
from edgegrasp.recording import tables
from edgegrasp.robot.interface import JointTrajectory
from edgegrasp.scenario import CameraSpec, Scenario, TableSpec

# the table in front of the torso, both arms' side (B is the right shoulder; T is 0.20 m to its left)
CARRY_TABLE = TableSpec(centre_xy_B_m=(0.37, 0.20), size_xy_m=(0.50, 0.80))
# the carry cell's camera: the default one's optics, in front of the torso above the carry table, looking
# at where the carried objects stand (x_T 0.2-0.45 m, y_T +-0.1 m; T is at (0, 0, 1) m in W)
CARRY_CAMERA = CameraSpec(eye_W_m=(0.95, 0.0, 1.40), target_W_m=(0.34, 0.0, 0.67))
GRIP_FORCE_N = 40.0
SUCCESS_POS_M, SUCCESS_ROT_DEG = 0.01, 3.0
DROP_M = 0.02
PRESHAPE_M = 0.016  # the fingers open this much wider than what they close on
# a squeezed box (planning.carry.squeezes): each hand presses its end face until its contact force
# reaches SQUEEZE_FORCE_N (a 0.8 kg box on pads of friction 1.0 needs 4 N a hand), stepping
# SQUEEZE_STEP_M towards the other hand, at most SQUEEZE_MAX_DEPTH_M past the planned contact; the
# internal force over the carry must stay below SQUEEZE_MAX_FORCE_N
SQUEEZE_FORCE_N, SQUEEZE_MAX_FORCE_N = 15.0, 60.0
SQUEEZE_STEP_M, SQUEEZE_MAX_DEPTH_M = 0.0005, 0.02
COLLISION_MARGIN_M = 0.003


def _f(unit: str) -> float | None:
    return field(default=None, metadata={"unit": unit})  # type: ignore[return-value]


@dataclass(frozen=True)
class CarryTrial:
    """One seeded carry: the object and its start and goal on the table, (x, y) m and yaw rad in T."""

    trial: int
    obj: CarryObject
    start_T: tuple[float, float, float]
    goal_T: tuple[float, float, float]
    expect: str = "feasible"  # or why it cannot be done (draw_infeasible): what the benchmark checks

    def X_TO(self, which: str, top_z_T_m: float) -> np.ndarray:
        x, y, yaw = self.start_T if which == "start" else self.goal_T
        return make_X(rot_z(yaw), np.array([x, y, top_z_T_m + self.obj.size_m[2] / 2]))


CARRY_DRAWS = {"tray": 0, "box": 20_000, "bar": 30_000}  # seeded carries' kinds: their streams' first trial


def draw_trials(seed: int, n: int, kind: str = "tray") -> list[CarryTrial]:
    """n seeded feasible trials (trial k from streams.CARRY_TRIAL): handled trays 10-18 cm wide, 20-36 cm
    long (28-44 cm between the handles), 4-7 cm high, starting at x_T 0.22-0.30 m, y_T +-2 cm, yaw +-8
    degrees; the goal 8 cm back to 14 cm forward and +-5 cm sideways of it, turned by up to +-10
    degrees; each drawn again (up to 50 times) until the tray stands clear of the torso (its handles'
    and walls' corners 2 cm in front of it) at both ends and one grasp pair reaches both
    (planning.carry.graspable_at_both_ends: the path between is the planner's to find). kind "box":
    boxes wider than the stroke (squeezed: 10-16 cm wide, 20-30 cm between the end faces, 4.5-8 cm
    high, 0.2-0.8 kg), drawn the same way (trial k from streams.CARRY_TRIAL numbered from 20,000); kind
    "bar": square bars 3-5 cm across, 30-45 cm long, 0.2-0.6 kg (from 30,000; their ends are pressed:
    this wrist closes across none lying along y_T at table height)."""
    from edgegrasp.arm.model import ArmModel
    from edgegrasp.arm.spec import default_arm
    from edgegrasp.planning.carry import graspable_at_both_ends

    right, left = ArmModel(default_arm("right")), ArmModel(default_arm("left"))
    top = CARRY_TABLE.top_z_B_m
    out = []
    if kind not in CARRY_DRAWS:
        raise ValueError(f"seeded carries draw {', '.join(CARRY_DRAWS)}, not {kind!r}")
    for k in range(n):
        rng = streams.CARRY_TRIAL.rng(seed, k + CARRY_DRAWS[kind])
        for _ in range(50):
            if kind == "tray":
                size = (float(rng.uniform(0.10, 0.18)), float(rng.uniform(0.20, 0.36)), float(rng.uniform(0.04, 0.07)))
                obj = CarryObject("tray", size)
            elif kind == "bar":
                side = float(rng.uniform(0.03, 0.05))
                obj = CarryObject(
                    "bar", (side, float(rng.uniform(0.30, 0.45)), side), mass_kg=float(rng.uniform(0.2, 0.6))
                )
            else:
                size = (float(rng.uniform(0.10, 0.16)), float(rng.uniform(0.20, 0.30)), float(rng.uniform(0.045, 0.08)))
                obj = CarryObject("box", size, mass_kg=float(rng.uniform(0.2, 0.8)))
            x, y, yaw = rng.uniform(0.22, 0.30), rng.uniform(-0.02, 0.02), math.radians(rng.uniform(-8, 8))
            turn = math.radians(rng.uniform(-10, 10))
            goal = (x + rng.uniform(-0.08, 0.14), y + rng.uniform(-0.05, 0.05), yaw + turn)
            t = CarryTrial(k, obj, (float(x), float(y), float(yaw)), tuple(float(v) for v in goal))  # type: ignore[arg-type]
            clear = all(_clear_of_torso(t.obj, p) for p in (t.start_T, t.goal_T))
            if clear and graspable_at_both_ends(right, left, t.obj, t.X_TO("start", top), t.X_TO("goal", top)):
                break
        out.append(t)
    return out


def _clear_of_torso(obj: CarryObject, pose_T: tuple[float, float, float], gap_m: float = 0.02) -> bool:
    """Whether the object's footprint (with a tray's handles) stands gap_m in front of the torso's face."""
    from edgegrasp.arm.urdf import LinkGeometry

    x, _, yaw = pose_T
    half = (obj.size_m[0] / 2, obj.handle_y_O_m() + obj.handle_d_m if obj.kind == "tray" else obj.size_m[1] / 2)
    c, s = math.cos(yaw), math.sin(yaw)
    xs = [x + c * sx * half[0] - s * sy * half[1] for sx in (-1, 1) for sy in (-1, 1)]
    return min(xs) >= LinkGeometry().torso_size_m[0] / 2 + gap_m


INFEASIBLE = ("start outside", "goal outside", "too long", "too short", "too low")


def draw_infeasible(seed: int, n: int) -> list[CarryTrial]:
    """n seeded carries that cannot be done (trial k of streams.CARRY_TRIAL, numbered from 10,000), in
    turn: the start beyond both arms' reach (x_T 0.50-0.60 m), the goal beyond it (x_T 0.55-0.65 m or
    |y_T| 0.30-0.40 m), a tray too long for the hands' span (1.08-1.28 m: its handles beyond either
    arm's reach), one too short for two hands (1.5-2 cm, its handles 5 mm out: 2.5-3 cm apart), and a
    board too low to squeeze (a box wider than the stroke, 1-2.5 cm high: no end face to press).
    Measured: trays of 0.9 m and of 5 cm (handles 5 cm apart) were carried; so are bars lying across the
    torso since their ends are pressed (they were in this set before)."""
    out = []
    for k in range(n):
        rng = streams.CARRY_TRIAL.rng(seed, 10_000 + k)
        size = (float(rng.uniform(0.10, 0.18)), float(rng.uniform(0.20, 0.36)), float(rng.uniform(0.04, 0.07)))
        x, y, yaw = rng.uniform(0.22, 0.30), rng.uniform(-0.02, 0.02), math.radians(rng.uniform(-8, 8))
        goal = (x + rng.uniform(-0.08, 0.14), y + rng.uniform(-0.05, 0.05), yaw)
        t = CarryTrial(k, CarryObject("tray", size), (float(x), float(y), float(yaw)),
                       tuple(float(v) for v in goal))  # type: ignore[arg-type]  # fmt: skip
        why = INFEASIBLE[k % len(INFEASIBLE)]
        w, span, h = t.obj.size_m
        if why == "start outside":
            t = replace(t, start_T=(float(rng.uniform(0.50, 0.60)), *t.start_T[1:]))
        elif why == "goal outside":
            far = (float(rng.uniform(0.55, 0.65)), t.goal_T[1]) if rng.random() < 0.5 else (
                t.goal_T[0], float(rng.choice([-1, 1]) * rng.uniform(0.30, 0.40)))  # fmt: skip
            t = replace(t, goal_T=(*far, t.goal_T[2]))
        elif why == "too long":  # the handles 0.58-0.68 m from the middle: beyond either hand's reach
            t = replace(t, obj=replace(t.obj, size_m=(w, float(rng.uniform(1.08, 1.28)), h)))
        elif why == "too short":  # the handles 2.5-3 cm apart: two hands' fingers overlap there
            t = replace(t, obj=replace(t.obj, size_m=(w, float(rng.uniform(0.015, 0.02)), h), handle_out_m=0.005))
        else:  # a board wider than the stroke, too low for the fingertips' edge to press its ends
            t = replace(
                t, obj=CarryObject("box", (float(rng.uniform(0.10, 0.16)), span, float(rng.uniform(0.01, 0.025))))
            )
        out.append(replace(t, trial=10_000 + k, expect=why))
    return out


@dataclass(frozen=True)
class CarryRow:
    """One trial's row (summary.parquet)."""

    trial: int
    kind: str
    expect: str  # "feasible", or why the trial was drawn not to be (draw_infeasible)
    width_m: float = field(metadata={"unit": "m"})
    span_m: float = field(metadata={"unit": "m"})
    height_m: float = field(metadata={"unit": "m"})
    start_x_T_m: float = field(metadata={"unit": "m"})
    start_y_T_m: float = field(metadata={"unit": "m"})
    start_yaw_rad: float = field(metadata={"unit": "rad"})
    goal_x_T_m: float = field(metadata={"unit": "m"})
    goal_y_T_m: float = field(metadata={"unit": "m"})
    goal_yaw_rad: float = field(metadata={"unit": "rad"})
    planned: bool = False
    stage: str = ""  # where it failed: grasp, goal, workspace, path, collision (planning), execute; "" success
    reason: str = ""
    grasps_tried: int = 0
    plan_ms: float | None = _f("ms")
    execute_s: float | None = _f("s")
    rel_pos_err_median_mm: float | None = _f("mm")
    rel_pos_err_p95_mm: float | None = _f("mm")
    rel_pos_err_max_mm: float | None = _f("mm")
    rel_rot_err_median_deg: float | None = _f("deg")
    rel_rot_err_p95_deg: float | None = _f("deg")
    rel_rot_err_max_deg: float | None = _f("deg")
    final_pos_err_mm: float | None = _f("mm")
    final_rot_err_deg: float | None = _f("deg")
    internal_force_peak_N: float | None = _f("N")
    squeeze_force_N: float | None = _f("N")  # a squeezed box: the smaller hand's force when the squeeze ended
    squeeze_depth_mm: float | None = _f("mm")  # ... and how far past the planned contact the hands pressed
    perceived: bool = False  # planned from the camera's view of the object (run_trial perceive), not the truth
    perceived_xy_err_mm: float | None = _f("mm")  # ... its start position's error (x, y in T)
    perceived_size_err_mm: float | None = _f("mm")  # ... its largest size error
    perceived_yaw_err_deg: float | None = _f("deg")  # ... its yaw's error (modulo pi)
    dropped: bool = False
    success: bool = False


def carry_scenario(base: Scenario | None = None) -> Scenario:
    """The carry cell: the default scenario with the table in front of the torso (CARRY_TABLE) and the
    camera over it (CARRY_CAMERA)."""
    return replace(base or Scenario(), table=CARRY_TABLE, camera=CARRY_CAMERA, objects=())


def _row(t: CarryTrial, plan: CarryPlan) -> CarryRow:
    w, span, h = t.obj.size_m
    return CarryRow(t.trial, t.obj.kind, t.expect, w, span, h, *t.start_T, *t.goal_T, planned=plan.ok, stage=plan.stage,
                    reason=plan.reason, grasps_tried=plan.grasps_tried, plan_ms=plan.plan_ms)  # fmt: skip


def _contact_force_W(client: int, robot: int, body: int, links: set[int]) -> np.ndarray:
    """(3,) N in W: the force the given robot links exert on body (normal forces along the contact
    normals, which PyBullet gives from B to A: from the body to the robot)."""
    import pybullet as pb

    f = np.zeros(3)
    for pt in pb.getContactPoints(robot, body, physicsClientId=client):
        if pt[3] in links:
            f -= pt[9] * np.array(pt[7])
    return f


HELD_LEGS = ("lift", "move", "lower", "retreat")


def _shifted_legs(segments: dict[str, tuple[JointTrajectory, JointTrajectory]], q_cmd: tuple[np.ndarray, np.ndarray],
                  models) -> dict[str, tuple[JointTrajectory, JointTrajectory]] | None:  # type: ignore[no-untyped-def]  # fmt: skip
    """The planned held legs with each arm's joints moved by q_cmd - the lift's first sample (the squeeze's
    joint change), or None when that exceeds 0.05 rad or takes a joint past its limits."""
    out = {}
    dq = [q - segments["lift"][i].q_rad[0] for i, q in enumerate(q_cmd)]
    if max(float(np.max(np.abs(d))) for d in dq) > 0.05:
        return None
    for name in HELD_LEGS:
        legs = []
        for i, traj in enumerate(segments[name]):
            q = traj.q_rad + dq[i]
            lim = models[i].spec.limits_rad
            if np.any(q < lim[:, 0]) or np.any(q > lim[:, 1]):
                return None
            legs.append(JointTrajectory(traj.t_s, q, traj.qd_rad_s))
        out[name] = (legs[0], legs[1])
    return out


def _body_X_W(client: int, body: int) -> np.ndarray:
    """(4, 4) a body's base pose in W."""
    import pybullet as pb

    pos, quat = pb.getBasePositionAndOrientation(body, physicsClientId=client)
    return make_X(np.array(pb.getMatrixFromQuaternion(quat)).reshape(3, 3), np.array(pos))


def _push_N(client: int, robot: int, body: int, links: set[int], z_W: np.ndarray) -> float:
    """The force (N) a hand's links press body with along the hand's z_G (z_W, in W)."""
    return float(_contact_force_W(client, robot, body, links) @ z_W)


def squeeze(dual, models, body: int, hand_links: dict[str, set[int]], cfg: CarryConfig,  # type: ignore[no-untyped-def]
            ) -> tuple[tuple[np.ndarray, np.ndarray], tuple[float, float], float] | str:  # fmt: skip
    """Press a box between the hands, force-limited (an admittance loop on the measured contact forces:
    these arms are position-controlled): each hand steps SQUEEZE_STEP_M towards the other (horizontally,
    the end faces' normal) from where it stands (the planned contact) until its links press the box with
    SQUEEZE_FORCE_N, then holds; the other goes on. Returns both arms' commanded joints, the forces (N,
    right and left) and the depth reached (m), or why not (one line)."""
    from edgegrasp.planning.carry import hand_ik
    from edgegrasp.sim.arm import DT_S

    c, robot = dual.cell.client, dual.cell.robot
    sides = ("right", "left")
    q = [arm._q_target.copy() for arm in dual.arms]
    X_BG0 = [m.fk(qq) for m, qq in zip(models, q, strict=True)]
    # B and T differ by translations only (arm.md): the direction between the TCPs is one vector in all
    gap = (models[1].spec.X_TB @ X_BG0[1])[:3, 3] - (models[0].spec.X_TB @ X_BG0[0])[:3, 3]
    gap[2] = 0.0
    towards = [gap / np.linalg.norm(gap), -gap / np.linalg.norm(gap)]
    depth, done, force = [0.0, 0.0], [False, False], [0.0, 0.0]
    while not all(done):
        q_next = list(q)
        for i in range(2):
            if done[i]:
                continue
            depth[i] += SQUEEZE_STEP_M
            if depth[i] > SQUEEZE_MAX_DEPTH_M:
                return (f"squeeze: the {sides[i]} hand pressed {1000 * SQUEEZE_MAX_DEPTH_M:.0f} mm past the planned "
                        f"contact and felt {force[i]:.1f} N (< {SQUEEZE_FORCE_N:.0f} N)")  # fmt: skip
            target = make_X(np.eye(3), depth[i] * towards[i]) @ X_BG0[i]
            got = hand_ik(models[i], np.eye(4), target, q[i], cfg, near=True)
            if got is None:
                return f"squeeze: no IK for the {sides[i]} hand {1000 * depth[i]:.1f} mm past the contact"
            q_next[i] = got
        n = 6  # 25 ms a step, then 25 ms to settle
        traj = [JointTrajectory(np.arange(n + 1) * DT_S, np.linspace(a, b, n + 1), np.zeros((n + 1, 6)))
                for a, b in zip(q, q_next, strict=True)]  # fmt: skip
        dual.move(*traj)
        dual.wait(n * DT_S)
        q = q_next
        for i, side in enumerate(sides):
            force[i] = _push_N(c, robot, body, hand_links[side], towards[i])
            done[i] = done[i] or force[i] >= SQUEEZE_FORCE_N
    return (q[0], q[1]), (force[0], force[1]), max(depth)


def _camera_model(sc: Scenario):  # type: ignore[no-untyped-def]
    """The scenario camera's intrinsics (camera.calibration.CameraIntrinsics: the carry uses the true model)."""
    from edgegrasp.camera.calibration import CameraIntrinsics

    cam = sc.camera
    return CameraIntrinsics(K=cam.K, dist=np.array(cam.dist), image_size_px=cam.size_px)


def perceived_trial(sc: Scenario, t: CarryTrial, cell, table) -> CarryTrial | str:  # type: ignore[no-untyped-def]
    """The trial as the camera sees it (the scenario's camera model and pose X_BC, with the sensor
    model's noise) and the trial's own goal; or why not (one line). A box or a bar: its size, centre and
    yaw from the detection with the largest area (perception.pose.locate). A tray has no top face to detect
    (its floor is too low to tell from the table): the largest raised blob's footprint
    (perception.pose.blob_footprints) gives its centre, yaw, width and height, its length is the
    footprint's less the handles the carry's trays have (handle_out_m and the rod beyond each end
    wall). The ends lie along the longer side; the mass is not seen (the default). ``table``: the
    empty table's perception.segment.TableModel."""
    from edgegrasp.arm.spec import default_arm
    from edgegrasp.perception.pose import blob_footprints, locate
    from edgegrasp.perception.segment import SegmentConfig, segment
    from edgegrasp.sim.cell import add_noise

    # a carried box's top and side faces cover up to ~25,000 px here (16 x 30 cm): the default's 20,000 px
    # (one hand's objects) would drop it as the robot's surface
    cfg = SegmentConfig(max_area_px=60_000)

    intr = _camera_model(sc)
    frame = add_noise(cell.render(), sc, streams.CARRY_NOISE.rng(sc.seed, 2 * t.trial + 1))
    if t.obj.kind == "tray":
        feet = blob_footprints(frame.depth_m, intr, table, sc.X_BC, cfg)
        if not feet:
            return "perception found no object on the carry table"
        f = feet[0]
        tray = CarryObject("tray", (1.0, 1.0, 1.0))  # the carry's handle design (defaults)
        span = f.length_m - 2 * (tray.handle_out_m + tray.handle_d_m / 2)
        if span <= 2 * tray.wall_m or f.width_m <= 2 * tray.wall_m:
            return f"the raised blob seen ({f.length_m * 100:.1f} x {f.width_m * 100:.1f} cm) is too small for a tray"
        obj = CarryObject("tray", (float(f.width_m), float(span), float(f.height_m)))
        p_B, yaw_long = f.centre_B_m, f.yaw_rad
    else:
        dets = locate(segment(frame.rgb, frame.depth_m, intr, table, cfg), intr, sc.X_BC, cfg=cfg)
        if not dets:
            return "perception found no object on the carry table"
        d = max(dets, key=lambda x: x.area_px)
        length, width, height = d.size_m
        obj = CarryObject(t.obj.kind, (float(width), float(length), float(height)))
        p_B, yaw_long = d.p_BO_m, d.yaw_rad
    p_T = default_arm("right").X_TB[:3, 3] + p_B  # B is T moved (arm.md)
    yaw = yaw_long % math.pi - math.pi / 2  # y_O along the longer side (its yaw), in [-pi/2, pi/2)
    return replace(t, obj=obj, start_T=(float(p_T[0]), float(p_T[1]), float(yaw)))


def empty_table_model(sc: Scenario, cell, trial: int):  # type: ignore[no-untyped-def]
    """The carry table's perception.segment.TableModel from a frame of it before the object is added."""
    from edgegrasp.perception.segment import table_model
    from edgegrasp.sim.cell import add_noise

    frame = add_noise(cell.render(), sc, streams.CARRY_NOISE.rng(sc.seed, 2 * trial))
    return table_model(frame.rgb, frame.depth_m, _camera_model(sc))


def workspace_gate(folder: Path):  # type: ignore[no-untyped-def]
    """planning.carry's ``inside`` from a dual-arm workspace analysis folder (TCP voxels):
    workspace.query.CarryWorkspace.outside."""
    from edgegrasp.workspace.query import CarryWorkspace

    return CarryWorkspace.load(folder).outside


def analyse_workspace(folder: Path) -> Path:
    """The dual-arm TCP workspace (the run's gate: 500,000 samples per arm, seed 0, chunks cached in the
    workspace store) analysed into folder."""
    from edgegrasp.workspace.run import run_workspace
    from edgegrasp.workspace.sampling import WorkspaceConfig
    from edgegrasp.workspace.store import ChunkStore, default_store_dir

    cfg = WorkspaceConfig(samples=500_000, seed=0, point="tcp")
    run_workspace("dual", cfg, folder, ChunkStore(default_store_dir()), workers=1, plots=False)
    return folder


def run_trial(sc: Scenario, t: CarryTrial, cfg: CarryConfig, rec=None, t0_ns: int = 0,  # type: ignore[no-untyped-def]
              gate=None, perceive: bool = False) -> tuple[CarryRow, dict[str, np.ndarray] | None]:  # fmt: skip
    """Plan and (when planned) execute one trial in a fresh cell: its row and the recorded samples
    ({"t_s", "q_right", "q_left", "phase"}: for the joint curves), or None when refused. ``rec``: a
    recording.mcap_io.Recorder for /tf and the joints (times from t0_ns); ``gate``: the workspaces the
    object and the hands must lie in (workspace_gate); ``perceive``: plan from what the camera sees
    (perceived_trial: a box's size and start pose), not from the truth."""
    import pybullet as pb

    from edgegrasp.arm.model import ArmModel
    from edgegrasp.arm.spec import default_arm
    from edgegrasp.planning.grasp import ready_configuration
    from edgegrasp.robot.foxglove import JOINT_STATE_SCHEMA, record_arm_tf, record_body_tf, record_robot_geometry
    from edgegrasp.sim.cell import Cell
    from edgegrasp.sim.collision import DualCollision
    from edgegrasp.sim.dual import DualArm

    right, left = ArmModel(default_arm("right")), ArmModel(default_arm("left"))
    q_ready = ready_configuration(right)
    top = sc.table.top_z_B_m  # B and T share z
    X0, X1 = t.X_TO("start", top), t.X_TO("goal", top)
    X_WT, X_TW = sc.X_WT, inv_X(sc.X_WT)
    log: dict[str, list] = {"t_s": [], "q_right": [], "q_left": [], "phase": []}  # type: ignore[type-arg]
    phase = ["approach"]
    rel: list[tuple[float, float]] = []
    force: list[float] = []
    low = [math.inf]
    with Cell(sc) as cell:
        c = cell.client
        table_seen = None
        if perceive:  # the empty table first, as the fixed camera learns it
            for side in ("right", "left"):
                cell.set_arm(side, q_ready)
            table_seen = empty_table_model(sc, cell, t.trial)
        body = cell.add_carry_object("object", t.obj, X_WT @ X0)
        for _ in range(60):  # settle on the table
            pb.stepSimulation(physicsClientId=c)
        for side in ("right", "left"):
            cell.set_arm(side, q_ready)
        seen = t  # what the plan starts from
        if perceive:
            got = perceived_trial(sc, t, cell, table_seen)
            if isinstance(got, str):
                return replace(_row(t, CarryPlan(False, "perceive", got)), perceived=True), None
            seen = got
        check = DualCollision(cell, body, COLLISION_MARGIN_M)
        stroke = min(right.spec.gripper.stroke_m, left.spec.gripper.stroke_m)
        X0_seen, X1_seen = seen.X_TO("start", top), seen.X_TO("goal", top)

        def planned(press: bool) -> CarryPlan:
            """The plan closing on the ends, or (press) squeezing them between the closed fingers."""
            check.opening_m["open"] = 0.0 if press else closing_width_m(seen.obj) + PRESHAPE_M
            check.opening_m["closed"] = 0.0
            return plan_carry(right, left, seen.obj, X0_seen, X1_seen, (q_ready, q_ready.copy()), cfg, gate, check,
                              squeeze=press)  # fmt: skip

        plan = planned(squeezes(seen.obj, stroke, cfg))
        if not plan.ok and not plan.squeeze and seen.obj.kind == "bar":
            # this wrist closes across no bar lying along y_T at table height: its ends are pressed instead
            pressed_plan = planned(True)
            if pressed_plan.ok or plan.stage == "grasp":
                plan = pressed_plan
        pressed = plan.squeeze
        opening = 0.0 if pressed else closing_width_m(seen.obj) + PRESHAPE_M
        row = _row(t, plan)
        if perceive:
            size_err = max(abs(a - b) for a, b in zip(seen.obj.size_m, t.obj.size_m, strict=True))
            yaw_err = (seen.start_T[2] - t.start_T[2] + math.pi / 2) % math.pi - math.pi / 2  # a box: mod pi
            xy_err = math.dist(seen.start_T[:2], t.start_T[:2])
            row = replace(row, perceived=True, perceived_xy_err_mm=1e3 * xy_err, perceived_size_err_mm=1e3 * size_err,
                          perceived_yaw_err_deg=abs(math.degrees(yaw_err)))  # fmt: skip
        if not plan.ok:
            return row, None
        hand_links = {j: set() for j in ("right", "left")}  # type: ignore[var-annotated]
        specs = [default_arm("right"), default_arm("left")]
        chains = [s.as_chain() for s in specs]  # once: the observer runs at every recorded sample
        geometry_sent: list[bool] = []
        X_rel0: list[np.ndarray] = []

        def observe(t_s: float) -> None:
            (qr, ql), (Xr, Xl) = dual.q(), dual.X_WG()
            log["t_s"].append(t_s)
            log["q_right"].append(qr)
            log["q_left"].append(ql)
            log["phase"].append(phase[0])
            X_WO = _body_X_W(c, body)
            if phase[0] in ("lift", "move", "lower") and X_rel0:
                E = inv_X(X_rel0[0]) @ inv_X(Xr) @ Xl
                rel.append((float(np.linalg.norm(E[:3, 3])) * 1e3, math.degrees(rotation_angle_rad(E[:3, :3]))))
                fr = _contact_force_W(c, cell.robot, body, hand_links["right"])
                fl = _contact_force_W(c, cell.robot, body, hand_links["left"])
                y_W = X_WO[:3, 1]
                force.append(abs(float((fr - fl) @ y_W)) / 2)
                if phase[0] == "move":
                    low[0] = min(low[0], float(X_WO[2, 3]))
            if rec is not None:
                t_ns = t0_ns + round(t_s * 1e9)
                for name, X in (("G_right", Xr), ("G_left", Xl), ("O", X_WO)):
                    rec.transform("T", name, X_TW @ X, t_ns)
                rec.record("/robot/joint_state", {"t_s": t_s, "phase": phase[0], "right_q_rad": qr.tolist(),
                                                  "left_q_rad": ql.tolist()}, t_ns, JOINT_STATE_SCHEMA)  # fmt: skip
                if not geometry_sent:
                    record_robot_geometry(rec, specs, t_ns)
                    geometry_sent.append(True)
                record_body_tf(rec, np.eye(4), specs, t_ns, parent="T")
                for chain, q in zip(chains, (qr, ql), strict=True):
                    record_arm_tf(rec, chain, q, t_ns)

        dual = DualArm(cell, (q_ready, q_ready.copy()), observe, observe_every=8)
        dual.open(opening)  # clear of a tray's end wall beside its handle; a squeeze's fingertips spread
        for side, arm in (("right", dual.right), ("left", dual.left)):
            hand_links[side] = set(arm.finger_links)
        t_exec = time.perf_counter()
        segments = dict(plan.segments)
        failure = ""
        pressed_with: tuple[tuple[float, float], float] | None = None
        for name in list(segments):
            if name == "lift" and pressed:
                phase[0] = "squeeze"
                pressing = squeeze(dual, (right, left), body, hand_links, cfg)
                if isinstance(pressing, str):
                    failure = pressing
                    break
                q_cmd, forces, depth = pressing
                pressed_with = (forces, depth)
                # replan the held legs from where the hands press: the object's pose now, each hand's
                # commanded grasp of it (a few mm inside the planned contact; not collision-checked again)
                X_TO_now = X_TW @ _body_X_W(c, body)
                X_OG_cmd = tuple(inv_X(X_TO_now) @ a.spec.X_TB @ a.fk(q) for a, q in zip((right, left), q_cmd,
                                                                                         strict=True))  # fmt: skip
                path_now, ends_now = object_path(X_TO_now, X1_seen, cfg.lift_m, cfg.step_m, cfg.step_rad)
                held = closed_chain(right, left, path_now, ends_now, X_OG_cmd, q_cmd, cfg, squeeze=True)  # type: ignore[arg-type]
                if isinstance(held[0], str):
                    # the planned held legs, each arm's joints shifted by what the squeeze moved them (a
                    # few mrad: the hands keep pressing, the relative pose to within the Jacobian's change)
                    shifted = _shifted_legs(segments, q_cmd, (right, left))
                    if shifted is None:
                        failure = f"squeeze: the held path from the pressed grasp failed ({held[0]}: {held[1]})"
                        break
                    segments.update(shifted)
                else:
                    segments.update(held[0])  # type: ignore[arg-type]
                X_rel0.append(inv_X(dual.X_WG()[0]) @ dual.X_WG()[1])
            elif name == "lift":
                phase[0] = "close"
                dual.close(GRIP_FORCE_N)
                X_rel0.append(inv_X(dual.X_WG()[0]) @ dual.X_WG()[1])
            if name == "retreat" and not pressed:
                phase[0] = "release"
                dual.open(closing_width_m(t.obj) + 0.03)
            phase[0] = name
            dual.move(*segments[name])
        phase[0] = "done"
        dual.wait(0.5)
        X_TO = X_TW @ _body_X_W(c, body)
        execute_s = time.perf_counter() - t_exec
    lifted = (X_WT @ X0)[2, 3] + cfg.lift_m
    dropped = low[0] < lifted - DROP_M or X_TO[2, 3] < top - 0.01
    pos_err = float(np.linalg.norm(X_TO[:3, 3] - X1[:3, 3]))
    rot_err = math.degrees(rotation_angle_rad(X1[:3, :3].T @ X_TO[:3, :3]))
    e = np.array(rel) if rel else np.full((1, 2), np.nan)
    row = replace(row, execute_s=execute_s,
                  rel_pos_err_median_mm=float(np.median(e[:, 0])), rel_pos_err_p95_mm=float(np.percentile(e[:, 0], 95)),
                  rel_pos_err_max_mm=float(e[:, 0].max()), rel_rot_err_median_deg=float(np.median(e[:, 1])),
                  rel_rot_err_p95_deg=float(np.percentile(e[:, 1], 95)), rel_rot_err_max_deg=float(e[:, 1].max()),
                  final_pos_err_mm=pos_err * 1e3, final_rot_err_deg=rot_err,
                  internal_force_peak_N=max(force) if force else None, dropped=bool(dropped),
                  success=bool(not dropped and pos_err <= SUCCESS_POS_M and rot_err <= SUCCESS_ROT_DEG))  # fmt: skip
    if pressed_with is not None:
        row = replace(row, squeeze_force_N=min(pressed_with[0]), squeeze_depth_mm=1e3 * pressed_with[1])
    crushed = pressed and force and max(force) > SQUEEZE_MAX_FORCE_N
    if failure or crushed:
        why = failure or f"the squeeze's internal force peaked at {max(force):.0f} N (> {SQUEEZE_MAX_FORCE_N:.0f} N)"
        row = replace(row, stage="execute", reason=why, success=False)
    elif not row.success:
        why = "dropped" if dropped else f"off the goal by {pos_err * 1e3:.1f} mm, {rot_err:.1f} deg"
        row = replace(row, stage="execute", reason=why)
    return row, {k: np.array(v) for k, v in log.items()}


def write_joint_curves(out: Path, samples: dict[str, np.ndarray], stem: str) -> None:
    """All 12 joints of a carry (both arms; the phases' starts dotted): out/stem.parquet and .png."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from edgegrasp.atomic import atomic_write_png

    t = samples["t_s"]
    cols: dict[str, object] = {"t_s": t, "phase": samples["phase"].tolist()}
    for side in ("right", "left"):
        cols |= {f"{side}_q{i + 1}_rad": samples[f"q_{side}"][:, i] for i in range(6)}
    units = {k: ("s" if k == "t_s" else "rad") for k in cols if k != "phase"}
    tables.write(out / f"{stem}.parquet", tables.table(cols, units))
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for ax, side in zip(axes, ("right", "left"), strict=True):
        for i in range(6):
            ax.plot(t, np.degrees(samples[f"q_{side}"][:, i]), label=f"joint {i + 1}")
        ax.set_ylabel(f"{side} arm (deg)")
        ax.grid(alpha=0.3)
        starts = [k for k in range(1, len(t)) if samples["phase"][k] != samples["phase"][k - 1]]
        for k in starts:
            ax.axvline(t[k], color="k", ls=":", lw=0.7)
    for k in [0, *starts]:
        axes[0].annotate(str(samples["phase"][k]), (t[k], 1.0), xycoords=("data", "axes fraction"), fontsize=7,
                         rotation=30, va="bottom")  # fmt: skip
    axes[0].legend(ncol=6, fontsize=7, loc="lower left")
    axes[1].set_xlabel("time (s)")
    fig.suptitle("two-arm carry: joint angles", y=0.995)
    fig.tight_layout()
    atomic_write_png(out / f"{stem}.png", fig)


@dataclass(frozen=True)
class CarrySummary:
    trials: int
    planned: int
    succeeded: int
    success_fraction_of_planned: float | None
    rel_pos_err_median_mm: float | None
    rel_rot_err_median_deg: float | None
    plan_ms_median: float | None
    seconds: float


def carry_run(out: str | Path, seed: int, trials: int, cfg: CarryConfig | None = None, echo=print,  # type: ignore[no-untyped-def]
              chosen: list[CarryTrial] | None = None, perceive: bool = False) -> CarrySummary:  # fmt: skip
    """Run ``trials`` seeded carries (draw_trials; ``chosen``: these instead) into the folder out
    (written as a whole: a failure leaves it as it was): summary.parquet, carry.mcap,
    trial_NNN_joints.{parquet,png}, summary.json, and workspace/ (the cooperative workspace every
    carry's hands are checked against before planning their path). ``perceive``: each carry plans from
    the camera's view of its object (run_trial)."""
    import json

    from edgegrasp.atomic import atomic_write_text
    from edgegrasp.recording.mcap_io import Recorder
    from edgegrasp.safety import output_folder

    cfg = cfg or CarryConfig()
    sc = carry_scenario(replace(Scenario(), seed=seed))
    t_start = time.perf_counter()
    rows: list[CarryRow] = []
    with output_folder(out, "carry") as tmp, Recorder(tmp / "carry.mcap") as rec:
        gate = workspace_gate(analyse_workspace(tmp / "workspace"))
        t0_ns = 0
        for t in chosen if chosen is not None else draw_trials(seed, trials):
            row, samples = run_trial(sc, t, cfg, rec, t0_ns, gate, perceive)
            rec.record("/carry/trial", {k: v for k, v in row.__dict__.items()}, t0_ns)
            if samples is not None:
                write_joint_curves(tmp, samples, f"trial_{t.trial:03d}_joints")
                t0_ns += round((samples["t_s"][-1] + 1.0) * 1e9)
            rows.append(row)
            what = "ok" if row.success else f"{row.stage}: {row.reason}"
            echo(f"trial {t.trial}: {t.obj.kind} {t.obj.size_m[1] * 100:.0f} cm, {what}")
        tables.write(tmp / "summary.parquet", tables.records_table(CarryRow, [r.__dict__ for r in rows]))
        done = [r for r in rows if r.planned]
        med = lambda xs: float(np.median(xs)) if xs else None  # noqa: E731
        finite = lambda x: x is not None and math.isfinite(x)  # noqa: E731  (a failed execution: NaN)
        summary = CarrySummary(len(rows), len(done), sum(r.success for r in rows),
                               sum(r.success for r in done) / len(done) if done else None,
                               med([r.rel_pos_err_median_mm for r in done if finite(r.rel_pos_err_median_mm)]),
                               med([r.rel_rot_err_median_deg for r in done if finite(r.rel_rot_err_median_deg)]),
                               med([r.plan_ms for r in rows if r.plan_ms is not None]),
                               time.perf_counter() - t_start)  # fmt: skip
        atomic_write_text(tmp / "summary.json", json.dumps(summary.__dict__, indent=2) + "\n")
    return summary


def summary_markdown(out: str | Path, s: CarrySummary) -> str:
    """The run's outcome and one table row per trial (out/summary.parquet)."""
    import pyarrow.parquet as pq

    rows = pq.read_table(Path(out) / "summary.parquet").to_pylist()
    lines = [f"# Two-arm carry: {s.succeeded} of {s.trials} carried ({s.planned} planned)", "",
             "| trial | object, span (cm) | outcome | hands, median (mm) | final error (mm) | plan (ms) |",
             "| --- | --- | --- | --- | --- | --- |"]  # fmt: skip
    for r in rows:
        what = "carried" if r["success"] else f"{r['stage']}: {r['reason'][:80]}"
        rel = f"{r['rel_pos_err_median_mm']:.2f}" if r["rel_pos_err_median_mm"] is not None else ""
        fin = f"{r['final_pos_err_mm']:.1f}" if r["final_pos_err_mm"] is not None else ""
        obj = f"{r['kind']}, {r['span_m'] * 100:.0f}"
        lines.append(f"| {r['trial']} | {obj} | {what} | {rel} | {fin} | {r['plan_ms']:.0f} |")
    return "\n".join(lines) + "\n"
