"""One trial of the online pipeline, top to bottom: the frame (rendered, or recorded), perception
through the *estimated* calibration, the grasp plan of one detection, its execution on the Robot
protocol, and the trial's recordings (capture.mcap, execution.mcap, perception.png, joint curves).

``TrialResult`` is the trial's typed row (summary.parquet, result.json): every field has a unit in its
metadata; a field a trial did not reach is None (null in Parquet). The stage runner
(edgegrasp.stages.online) and the replay (edgegrasp.stages.replay) both go through this module.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from edgegrasp import streams
from edgegrasp.arm.model import ArmModel
from edgegrasp.atomic import atomic_write_bytes, atomic_write_png
from edgegrasp.camera.calibration import CameraIntrinsics
from edgegrasp.perception.pose import Detection
from edgegrasp.perception.segment import SegmentConfig, TableModel
from edgegrasp.planning.grasp import GraspPlan
from edgegrasp.planning.trajectory import joined
from edgegrasp.planning.world import CollisionWorld, Obstacle
from edgegrasp.recording import tables
from edgegrasp.records import from_row, to_row
from edgegrasp.scenario import ObjectSpec, Scenario
from edgegrasp.stages.run import CalibrationTruth, Run, RunSettings, truth_B
from edgegrasp.workspace.query import CooperativeModel, WorkspaceModel

PREFERRED_TARGET_B_M = (0.25, -0.10)  # the arm's preferred zone centre in B: the nearest detection first


def _f(unit: str) -> float | None:
    return field(default=None, metadata={"unit": unit})  # type: ignore[return-value]


@dataclass(frozen=True)
class TrialResult:
    """A trial's row. Errors are against the simulation's truth: pos_err_mm the distance of the
    detection's p_BO, yaw_err_deg modulo the object's symmetry (None for a cylinder)."""

    trial: int
    seed: int = 0
    n_objects: int = 0
    intrinsics_fx_rel: float | None = _f("1")
    intrinsics_cx_px: float | None = _f("px")
    handeye_rot_deg: float | None = _f("deg")
    handeye_trans_mm: float | None = _f("mm")
    target: str = ""
    success: bool | None = False  # None: not executed (a replay that only re-plans)
    failure_stage: str = ""  # perceive, plan, execute, replay
    reason: str = ""
    pos_err_mm: float | None = _f("mm")
    yaw_err_deg: float | None = _f("deg")
    lift_m: float | None = _f("m")
    perceive_ms: float | None = _f("ms")
    plan_ms: float | None = _f("ms")
    execute_s: float | None = _f("s")
    render_s: float | None = _f("s")
    candidates_tried: int = 0
    planner: str = ""  # the free motion's: straight, or ompl (planned around obstacles)
    motion_ms: float | None = _f("ms")  # of plan_ms: OMPL's part
    planned: bool = False
    q_grasp_rad: tuple[float, ...] = field(default=(), metadata={"unit": "rad"})
    trial_s: float | None = _f("s")
    source_success: bool | None = None  # a replay: the recorded trial's success

    def to_row(self) -> dict:
        return to_row(self)

    @staticmethod
    def from_row(row: dict) -> TrialResult:
        return from_row(TrialResult, row)

    def failed(self, stage: str, reason: str) -> TrialResult:
        return replace(self, failure_stage=stage, reason=reason)


def with_truth(r: TrialResult, truth: CalibrationTruth) -> TrialResult:
    return replace(r, **dataclasses.asdict(truth))


@dataclass(frozen=True)
class TrialInputs:
    """What every trial of a run shares, read once from the run directory: the estimated intrinsics,
    table model and X_BC, the saved workspace models (or None), the right arm and its ready pose."""

    intr: CameraIntrinsics
    table: TableModel
    X_BC: np.ndarray  # (4, 4) the camera in the right arm's base B, from the hand-eye stage
    workspace: WorkspaceModel | None
    cooperative: CooperativeModel | None
    arm: ArmModel
    q_ready_rad: np.ndarray  # (6,)
    X_BC_std: tuple[float, float] | None = None  # X_BC's 1-sigma (m, rad), the hand-eye's jackknife spread

    @staticmethod
    def load(run: Run) -> TrialInputs:
        from edgegrasp.arm.spec import default_arm
        from edgegrasp.planning.grasp import ready_configuration

        intr = run.intrinsics()
        ws_dir = run.path("workspace/right")
        workspace = WorkspaceModel.load(ws_dir) if ws_dir.is_dir() else None
        coop = CooperativeModel.load(run.path("workspace")) if workspace is not None else None
        arm = ArmModel(default_arm("right"))
        handeye = run.handeye()
        return TrialInputs(intr, run.table(intr), handeye.X_BC, workspace, coop, arm, ready_configuration(arm),
                           handeye.X_BC_std)  # fmt: skip


@dataclass(frozen=True)
class TrialWorld:
    """What the planner checks a trial's motion against: the collision world and the scene's
    obstacles (each object by name, and the table)."""

    collision: CollisionWorld
    objects: Mapping[str, Obstacle]
    table: Obstacle


def perceive(
    inp: TrialInputs, rgb: np.ndarray, depth_m: np.ndarray, seg_cfg: SegmentConfig
) -> tuple[list[Detection], float]:
    """(detections, milliseconds) of one frame: segment and locate through the estimated calibration."""
    from edgegrasp.perception.pose import locate
    from edgegrasp.perception.segment import segment

    inp.table.warm(seg_cfg)  # the fixed camera's per-pixel set-up: once, not per frame
    t0 = time.perf_counter()
    dets = locate(segment(rgb, depth_m, inp.intr, inp.table, seg_cfg), inp.intr, inp.X_BC, cfg=seg_cfg,
                  X_BC_std=inp.X_BC_std)  # fmt: skip
    return dets, (time.perf_counter() - t0) * 1e3


def target_order(dets: list[Detection]) -> list[int]:
    """Detections to try, best first: unflagged before flagged, then nearest the preferred zone centre."""
    x0, y0 = PREFERRED_TARGET_B_M

    def rank(i: int) -> tuple[bool, float]:
        return bool(dets[i].flags), float(np.hypot(dets[i].p_BO_m[0] - x0, dets[i].p_BO_m[1] - y0))

    return sorted(range(len(dets)), key=rank)


def perceive_and_plan(
    inp: TrialInputs,
    r: TrialResult,
    rgb: np.ndarray,
    depth_m: np.ndarray,
    truth: dict[str, tuple[np.ndarray, float]],
    objects: tuple[ObjectSpec, ...],
    world: TrialWorld,
    q_start_rad: np.ndarray,
    settings: RunSettings,
) -> tuple[TrialResult, list[Detection], GraspPlan | None]:
    """Perceive one frame and plan the grasp of one detection: (the result so far, detections, plan).

    The target is the graspable detection nearest the preferred zone centre; when its plan fails the
    next one is tried. Errors are measured against ``truth`` ({object: (p_BO, yaw)}), the detection
    matched to the nearest true object."""
    from edgegrasp.perception.pose import yaw_error_rad
    from edgegrasp.planning.grasp import plan_grasp

    dets, ms = perceive(inp, rgb, depth_m, settings.perceive)
    r = replace(r, perceive_ms=ms)
    if not dets:
        return r.failed("perceive", "no object detected"), dets, None
    t0 = time.perf_counter()
    plan, target_i, name = None, -1, ""
    for i in target_order(dets):
        name = nearest(truth, dets[i].p_BO_m)
        obstacles = {"table": world.table} | {n: b for n, b in world.objects.items() if n != name}
        plan = plan_grasp(inp.arm, dets[i], q_start_rad, world.collision, obstacles, settings.plan, inp.workspace,
                          inp.cooperative)  # fmt: skip
        target_i = i
        if plan.ok:
            break
    assert plan is not None
    det = dets[target_i]
    p_true, yaw_true = truth[name]
    obj = next(o for o in objects if o.name == name)
    ye = yaw_error_rad(replace(obj, yaw_rad=yaw_true), det.yaw_rad)
    r = replace(r, plan_ms=(time.perf_counter() - t0) * 1e3, target=name, candidates_tried=plan.candidates_tried,
                pos_err_mm=1000 * float(np.linalg.norm(det.p_BO_m - p_true)),
                yaw_err_deg=math.degrees(ye) if ye is not None else None)  # fmt: skip
    if not plan.ok:
        return r.failed("plan", plan.reason), dets, plan
    q = plan.grasp.q_rad if plan.grasp is not None and plan.grasp.q_rad is not None else np.zeros(0)
    r = replace(r, planned=True, q_grasp_rad=tuple(float(a) for a in q), planner=plan.planner, motion_ms=plan.motion_ms)
    return r, dets, plan


def nearest(truth: dict[str, tuple[np.ndarray, float]], p_B: np.ndarray) -> str:
    """The true object nearest a detected position p_B (3,) m."""
    return min(truth, key=lambda n: float(np.linalg.norm(truth[n][0] - p_B)))


def execute_trial(
    run: Run,
    sc: Scenario,
    settings: RunSettings,
    out: Path,
    r: TrialResult,
    frame: tuple[np.ndarray, np.ndarray] | None = None,
    execute: bool = True,
) -> TrialResult:
    """Render (or take the recorded frame (rgb, depth_m)) -> perceive -> plan -> execute (unless not
    execute) in one PyBullet cell built from sc; writes the trial's recordings into out."""
    from edgegrasp.execution import execute_grasp
    from edgegrasp.planning.world import scene_obstacles
    from edgegrasp.recording.mcap_io import Recorder
    from edgegrasp.sim.arm import PyBulletArm
    from edgegrasp.sim.capture import write_trial_capture
    from edgegrasp.sim.cell import Cell, add_noise
    from edgegrasp.sim.collision import arm_collision_world

    inp = TrialInputs.load(run)
    rng = streams.TRIAL_NOISE.rng(sc.seed, r.trial)  # each trial its own sensor noise
    with Cell(sc) as cell, Recorder(out / "execution.mcap") as rec:
        every = max(1, round(240 / settings.online.record_hz))
        holder: list[PyBulletArm] = []  # the observer is called by the arm it records
        robot = PyBulletArm(cell, "right", _observer(rec, cell, lambda: holder[0], sc.X_WT), every, inp.q_ready_rad)
        holder.append(robot)
        robot.connect()
        robot.enable()
        robot.reset()
        robot.wait(settings.execute.settle_s)  # objects settle on the table
        X_WO = cell.object_poses_W()  # at rest: the poses the frame shows, the planner avoids, replay reads
        if frame is None:
            t0 = time.perf_counter()
            f = add_noise(cell.render(), sc, rng)
            r = replace(r, render_s=time.perf_counter() - t0)
            write_trial_capture(out / "capture.mcap", sc, f, X_WO, cell, robot.joint_state(),
                                settings.online.trial_capture_compression)  # fmt: skip
            frame = (f.rgb, f.depth_m)
        placed, table = scene_obstacles(sc.objects, X_WO, sc.table, sc.X_WB)  # as its replay will check them
        world = TrialWorld(arm_collision_world(cell, "right", settings.plan.collision_margin_m), placed, table)
        r, dets, plan = perceive_and_plan(inp, r, *frame, truth_B(X_WO, sc.X_WB), sc.objects, world,
                                          robot.joint_state().q_rad, settings)  # fmt: skip
        write_overlay(out, frame[0], dets)
        from edgegrasp.frames import inv_X
        from edgegrasp.stages.perceive import BASE_FRAME, CAMERA_FRAME, projector, record_detections

        rec.transform(BASE_FRAME, CAMERA_FRAME, inp.X_BC, 0)  # the hand-eye estimate: where B sees from
        record_detections(rec, 0, dets, projector(inp.intr, inv_X(inp.X_BC)))  # on capture.mcap's frame (t = 0)
        if plan is None or not plan.ok:
            return r
        write_joint_curves(out, plan)
        if not execute:
            return r
        body = cell.objects[r.target]
        res = execute_grasp(
            robot, plan, settings.execute, lambda: cell.object_z_W_m(r.target), body, inp.arm.spec.gripper.stroke_m
        )
        r = replace(r, execute_s=res.execute_s, lift_m=res.lift_m, success=res.success)
        if not res.success:
            r = r.failed("execute", res.reason)
        robot.reset()
    return r


def _observer(rec, cell, robot, X_WT):  # type: ignore[no-untyped-def]
    """The execution recording's hook: the right arm's joint state, both arms' links (robot/foxglove.py:
    the robot's geometry once, then /tf of every link) and every object's pose in W."""
    from edgegrasp.arm.spec import default_arm
    from edgegrasp.robot.foxglove import JOINT_STATE_SCHEMA, record_arm_tf, record_body_tf, record_robot_geometry

    specs = [default_arm("right"), default_arm("left")]
    chains = [s.as_chain() for s in specs]  # once: the observer runs at every recorded sample
    sent = [False]

    def observe(t_s: float) -> None:
        t_ns = round(t_s * 1e9)
        arm = robot()
        js = arm.joint_state()
        if not sent[0]:
            record_robot_geometry(rec, specs, t_ns)
            sent[0] = True
        q, qd = js.q_rad.tolist(), js.qd_rad_s.tolist()
        state = {"q_rad": q, "qd_rad_s": qd, "gripper_opening_m": js.gripper_opening_m}
        rec.record("/robot/joint_state", state, t_ns, JOINT_STATE_SCHEMA)
        record_body_tf(rec, X_WT, specs, t_ns)
        joints = cell.torso_joints()
        for chain in chains:
            record_arm_tf(rec, chain, np.array([joints[n] for n in chain.joint_names]), t_ns)
        for name, X in cell.object_poses_W().items():
            rec.transform("world", name, X, t_ns)

    return observe


def write_overlay(out: Path, rgb: np.ndarray, dets: list[Detection], name: str = "perception.png") -> None:
    """out/name: the frame with the detections' contours and poses drawn."""
    import cv2

    from edgegrasp.stages.perceive import overlay

    atomic_write_bytes(out / name, cv2.imencode(".png", overlay(rgb, dets))[1].tobytes())


def write_joint_curves(out: Path, plan: GraspPlan, stem: str = "joint_curves") -> None:
    """The six joint-angle curves of the planned motion (the paper's Figure 6): out/stem.parquet and
    out/stem.png."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    assert plan.approach is not None and plan.lift is not None
    path = joined(plan.approach, plan.lift)
    t, q = path.t_s, path.q_rad
    cols = {"t_s": t} | {f"q{i + 1}_rad": q[:, i] for i in range(6)}
    tables.write(out / f"{stem}.parquet", tables.table(cols, {k: ("s" if k == "t_s" else "rad") for k in cols}))
    fig, ax = plt.subplots(figsize=(8, 4))
    for i in range(6):
        ax.plot(t, np.degrees(q[:, i]), label=f"joint {i + 1}")
    ax.axvline(plan.approach.t_s[-1], color="k", ls=":", lw=0.8)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("joint angle (deg)")
    ax.set_title("joint angles: approach, grasp (dotted), lift")
    ax.legend(ncol=3, fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    atomic_write_png(out / f"{stem}.png", fig)


def write_summary(run: Run, results: list[TrialResult]) -> Path:
    """summary.parquet (one row per trial): the schema is TrialResult's, whatever the rows reached."""
    path = tables.write(run.path("summary.parquet"), tables.records_table(TrialResult, [r.to_row() for r in results]))
    run.register("summary", [path])
    return path


def read_summary(run: Run) -> list[TrialResult]:
    """The run's summary.parquet as TrialResults."""
    import pyarrow.parquet as pq

    return [TrialResult.from_row(row) for row in pq.read_table(run.path("summary.parquet")).to_pylist()]
