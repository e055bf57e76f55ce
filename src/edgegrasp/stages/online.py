"""The online pipeline, stage by stage, into one run directory: capture -> calibrate -> hand-eye ->
(workspace) -> per trial: place objects, perceive, plan, execute.

Each stage is skipped when the run already holds it with the same inputs key (scenario, settings,
code version) and intact files, so a rerun of the same scenario redoes only what is missing. A trial
(``trials/trial_NNN/``) places ``objects_per_trial`` objects by rng([seed, 1 + trial]), renders the
fixed camera, perceives through the *estimated* calibration, plans the grasp of one detected object and
executes it in PyBullet; its row (errors against the truth, success, failure stage and reason,
per-stage seconds) goes to ``summary.parquet``.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from edgegrasp import __version__
from edgegrasp.atomic import atomic_write_bytes, atomic_write_png, atomic_write_text, output_dir
from edgegrasp.recording import tables
from edgegrasp.recording.layout import RunDir
from edgegrasp.scenario import Scenario, grasp_reachable, place_objects

if TYPE_CHECKING:  # for annotations only: the stages import these where they run
    from edgegrasp.arm.model import ArmModel
    from edgegrasp.camera.calibration import CameraIntrinsics
    from edgegrasp.perception.pose import Detection
    from edgegrasp.perception.segment import SegmentConfig, TableModel
    from edgegrasp.planning.grasp import CollisionChecker, GraspPlan, Obstacle, PlanConfig
    from edgegrasp.workspace.query import CooperativeModel, WorkspaceModel

JOINT_STATE_SCHEMA = {
    "title": "edgegrasp.JointState", "type": "object",
    "description": "the right arm's joints (rad, rad/s), gripper opening (m) and every torso joint by name",
}  # fmt: skip
SUMMARY_UNITS = {
    "intrinsics_fx_rel": "1", "intrinsics_cx_px": "px", "handeye_rot_deg": "deg", "handeye_trans_mm": "mm",
    "pos_err_mm": "mm", "yaw_err_deg": "deg", "lift_m": "m", "perceive_ms": "ms", "plan_ms": "ms",
    "execute_s": "s", "render_s": "s", "trial_s": "s",
}  # fmt: skip


TRIAL_NOISE_STREAM = 17  # rng([seed, 17, trial]): a trial's sensor noise (placement is rng([seed, 1 + trial, 7]))


@dataclass(frozen=True)
class OnlineConfig:
    trials: int = 3
    objects_per_trial: int = 3
    workspace_samples: int = 500_000  # TCP-point Monte Carlo samples per arm for the workspace gate
    grip_force_N: float = 20.0
    record_hz: float = 30.0
    # a trial's capture.mcap: uncompressed, so a replay reads a 640 x 480 frame in under 1 ms (zstd ~4 ms,
    # for a third less space); "zstd" or "lz4" where space matters more
    trial_capture_compression: str = "none"

    def __post_init__(self) -> None:
        if self.trial_capture_compression not in ("none", "zstd", "lz4"):
            got = self.trial_capture_compression
            raise ValueError(f"trial_capture_compression must be none, zstd or lz4, got {got!r}")
        if self.trials < 0:
            raise ValueError(f"trials must be >= 0, got {self.trials}")
        if not 1 <= self.objects_per_trial <= 5:
            raise ValueError(f"objects_per_trial must be 1..5, got {self.objects_per_trial}")
        if self.workspace_samples < 10_000:
            raise ValueError(f"workspace_samples must be >= 10000, got {self.workspace_samples}")


def _key(*parts: object) -> str:
    return hashlib.sha256(json.dumps([__version__, *parts], sort_keys=True, default=str).encode()).hexdigest()[:16]


def same_scenario(run: RunDir, scenario: Scenario) -> bool:
    return json.dumps(run.info["scenario"], sort_keys=True) == json.dumps(scenario.to_json_dict(), sort_keys=True)


@contextmanager
def claim_run(out: str | Path, scenario: Scenario, force: bool = False, echo=print) -> Iterator[RunDir]:  # type: ignore[no-untyped-def]
    """The run directory for this scenario, held by this process for the block (edgegrasp.safety):
    a new or empty folder, or a run of the same scenario (reused). A run of another scenario is
    refused, or with ``force`` moved aside to ``<out>.replaced-<time>`` (never deleted); anything
    else (a file, a user's folder, a replay) is refused and left untouched."""
    from edgegrasp.safety import OutputRefused, claim_output, move_aside, write_marker

    with claim_output(out, "run"):
        run: RunDir | None = None
        problem = ""
        if (Path(out) / "meta" / "info.json").exists():
            try:
                run = RunDir.open(out)
            except ValueError as exc:
                problem = f"holds a run that cannot be read ({exc})"
            if run is not None and not same_scenario(run, scenario):
                problem = f"holds a run of another scenario (seed {run.info['scenario'].get('seed')})"
                run = None
        if problem and not force:
            raise OutputRefused(f"--out {out} {problem}; use another --out, or --force to move that run aside")
        if problem:
            echo(f"moved the run aside to {move_aside(out)} (it {problem})")
        if run is None:
            run = RunDir.create(out, scenario.to_json_dict())
            write_marker(run.root, "run")
        yield run


def drop_extra_trials(run: RunDir, trials: int) -> list[str]:
    """Remove the run's trials numbered ``trials`` and above (left by an earlier run of the same
    scenario with more trials: seeded, so a run asking for them again makes the same bytes), so the
    run holds exactly the trials it reports and a replay replays; returns their names."""
    import shutil

    dropped = []
    for folder in sorted(run.path("trials").glob("trial_*")):
        suffix = folder.name.removeprefix("trial_")
        if folder.is_dir() and suffix.isdigit() and int(suffix) >= trials:
            shutil.rmtree(folder)
            run.unregister(folder.name)
            dropped.append(folder.name)
    return dropped


def stage_capture(run: RunDir) -> bool:
    """Calibration views and one scene frame; True when it ran (False: skipped, already done)."""
    from edgegrasp.sim.capture import capture

    sc = Scenario.from_json_dict(run.info["scenario"])
    key = _key("capture", sc.to_json_dict())
    if run.is_done("capture", key):
        return False
    capture(sc, run, scene_frames=1)
    run.mark("capture", key)
    return True


def stage_calibrate(run: RunDir) -> bool:
    from edgegrasp.stages.calibrate import calibrate_run

    key = _key("calibrate", run.refresh().info["stages"]["capture"])
    if run.is_done("calibrate", key):
        return False
    calibrate_run(run.root)
    run.mark("calibrate", key)
    return True


def stage_handeye(run: RunDir) -> bool:
    from edgegrasp.sim.handeye_capture import capture_handeye
    from edgegrasp.stages.handeye import handeye_run

    sc = Scenario.from_json_dict(run.info["scenario"])
    key = _key("handeye_capture", sc.to_json_dict())
    ran = False
    if not run.is_done("handeye_capture", key):
        capture_handeye(sc, run)
        run.mark("handeye_capture", key)
        ran = True
    key = _key("handeye", run.refresh().info["stages"]["handeye_capture"], run.info["stages"]["calibrate"])
    if ran or not run.is_done("handeye", key):
        handeye_run(str(run.root))
        run.mark("handeye", key)
        ran = True
    return ran


def stage_table(run: RunDir, seg_cfg: SegmentConfig | None = None) -> bool:
    """The fixed camera's table model, estimated once from the capture's scene frame (table/table.json)
    with the perception settings the trials use (a replay's ``perceive.*`` settings included)."""
    from edgegrasp.camera.calibration import CameraIntrinsics
    from edgegrasp.perception.segment import SegmentConfig, table_model
    from edgegrasp.stages.perceive import scene_frames

    seg_cfg = seg_cfg or SegmentConfig()
    key = _key("table", run.refresh().info["stages"]["capture"], run.info["stages"]["calibrate"], asdict(seg_cfg))
    if run.is_done("table", key):
        return False
    intr = CameraIntrinsics.read(run.path("calibration/intrinsics.json"))
    frames = scene_frames(run)
    if not frames:
        raise ValueError(f"{run.path('capture.mcap')}: no scene frame to model the table from (a recording cut short?)")
    _, rgb, depth, _ = frames[0]
    path = atomic_write_text(
        run.path("table/table.json"), json.dumps(table_model(rgb, depth, intr, seg_cfg).to_json_dict()) + "\n"
    )
    run.register("table", [path], key)
    return True


def stage_workspace(run: RunDir, samples: int) -> bool:
    """The dual-arm TCP workspace (voxels for the planner's gate) into run/workspace/."""
    from edgegrasp.workspace.run import run_workspace
    from edgegrasp.workspace.sampling import WorkspaceConfig
    from edgegrasp.workspace.store import ChunkStore, default_store_dir

    key = _key("workspace", samples)
    if run.is_done("workspace", key):
        return False
    cfg = WorkspaceConfig(samples=samples, seed=0, point="tcp")
    out = run.path("workspace")
    run_workspace("dual", cfg, out, ChunkStore(default_store_dir()), workers=1, plots=False)
    run.register("workspace", sorted(p for p in out.rglob("*") if p.is_file()), key)
    return True


def _truth(run: RunDir) -> dict[str, float]:
    cal = json.loads(run.path("calibration/truth_errors.json").read_text())
    he = json.loads(run.path("handeye/truth_errors.json").read_text())
    return {
        "intrinsics_fx_rel": float(cal["fx_rel"]),
        "intrinsics_cx_px": float(cal["cx_px"]),
        "handeye_rot_deg": float(he["X_BC_rotation_deg"]),
        "handeye_trans_mm": 1000 * float(he["X_BC_translation_m"]),
    }


def run_trial(run: RunDir, trial: int, cfg: OnlineConfig) -> dict:
    """One seeded trial; returns its summary row (also written to trials/trial_NNN/result.json)."""
    folder = run.path(f"trials/trial_{trial:03d}")
    stage = f"trial_{trial:03d}"
    key = _key(
        stage, asdict(cfg) | {"trials": None}, run.info["stages"].get("handeye"), run.info["stages"].get("table")
    )
    if run.is_done(stage, key):
        return json.loads((folder / "result.json").read_text())  # type: ignore[no-any-return]
    t_trial = time.perf_counter()
    sc = Scenario.from_json_dict(run.info["scenario"])
    objects = place_objects(sc.seed, 1 + trial, cfg.objects_per_trial, sc.table, grasp_reachable())
    row = {"trial": trial, "seed": sc.seed, "n_objects": len(objects)} | _truth(run)
    with output_dir(folder) as tmp:
        row |= _execute_trial(run, replace(sc, objects=objects), cfg, tmp, trial=trial)
        row["trial_s"] = time.perf_counter() - t_trial
        atomic_write_text(tmp / "result.json", json.dumps(row, indent=2) + "\n")
    run.register(stage, sorted(p for p in folder.rglob("*") if p.is_file()), key)
    return row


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

    @staticmethod
    def load(run: RunDir) -> TrialInputs:
        from edgegrasp.arm.model import ArmModel
        from edgegrasp.arm.spec import default_arm
        from edgegrasp.camera.calibration import CameraIntrinsics
        from edgegrasp.perception.segment import TableModel
        from edgegrasp.planning.grasp import ready_configuration
        from edgegrasp.workspace.query import CooperativeModel, WorkspaceModel

        intr = CameraIntrinsics.read(run.path("calibration/intrinsics.json"))
        table = TableModel.from_json_dict(json.loads(run.path("table/table.json").read_text()), intr)
        X_BC = np.array(json.loads(run.path("handeye/handeye.json").read_text())["X_BC"])
        ws_dir = run.path("workspace/right")
        workspace = WorkspaceModel.load(ws_dir) if ws_dir.is_dir() else None
        coop = CooperativeModel.load(run.path("workspace")) if workspace is not None else None
        arm = ArmModel(default_arm("right"))
        return TrialInputs(intr, table, X_BC, workspace, coop, arm, ready_configuration(arm))


def empty_row() -> dict:
    """A trial's result fields before anything ran (NaN: not measured)."""
    return {"target": "", "success": False, "failure_stage": "", "reason": "", "pos_err_mm": math.nan,
            "yaw_err_deg": math.nan, "lift_m": math.nan, "perceive_ms": math.nan, "plan_ms": math.nan,
            "execute_s": math.nan, "render_s": math.nan, "candidates_tried": 0, "planned": False,
            "q_grasp_rad": []}  # fmt: skip


def perceive_and_plan(
    inp: TrialInputs,
    rgb: np.ndarray,
    depth_m: np.ndarray,
    truth: dict[str, tuple[np.ndarray, float]],
    objects: tuple,  # type: ignore[type-arg]  # the scene's ObjectSpecs (for the yaw symmetry)
    world: tuple[CollisionChecker, Mapping[str, Obstacle], Obstacle],  # (checker, {object: obstacle}, table)
    q_start_rad: np.ndarray,
    seg_cfg: SegmentConfig | None = None,
    plan_cfg: PlanConfig | None = None,
) -> tuple[dict, list[Detection], GraspPlan | None]:
    """Perceive one frame and plan the grasp of one detection: (row fields, detections, plan or None).

    The target is the graspable detection nearest the arm's preferred zone centre (0.25, -0.10) in B;
    when its plan fails the next one is tried. Errors are measured against ``truth`` ({object: (p_BO,
    yaw)}), the detection matched to the nearest true object."""
    from edgegrasp.perception.evaluate import yaw_error_rad
    from edgegrasp.perception.pose import locate
    from edgegrasp.perception.segment import SegmentConfig, segment
    from edgegrasp.planning.grasp import PlanConfig, plan_grasp

    row: dict = {}
    seg_cfg = seg_cfg or SegmentConfig()
    inp.table.warm(seg_cfg)  # the fixed camera's per-pixel set-up: once, not per frame
    t0 = time.perf_counter()
    dets = locate(segment(rgb, depth_m, inp.intr, inp.table, seg_cfg), inp.intr, inp.X_BC)
    row["perceive_ms"] = (time.perf_counter() - t0) * 1e3
    if not dets:
        return row | {"failure_stage": "perceive", "reason": "no object detected"}, dets, None
    order = sorted(range(len(dets)), key=lambda i: (bool(dets[i].flags), float(np.hypot(
        dets[i].p_BO_m[0] - 0.25, dets[i].p_BO_m[1] + 0.10))))  # fmt: skip
    checker, bodies, table_body = world
    pcfg = plan_cfg or PlanConfig()
    t0 = time.perf_counter()
    plan, target_i, target_name = None, -1, ""
    for i in order:
        name = _nearest(truth, dets[i].p_BO_m)
        obstacles = {"table": table_body} | {n: b for n, b in bodies.items() if n != name}
        plan = plan_grasp(inp.arm, dets[i], q_start_rad, checker, obstacles, pcfg, inp.workspace, inp.cooperative)
        target_i, target_name = i, name
        if plan.ok:
            break
    row["plan_ms"] = (time.perf_counter() - t0) * 1e3
    det = dets[target_i]
    row["target"] = target_name
    p_true, yaw_obj = truth[target_name]
    row["pos_err_mm"] = 1000 * float(np.linalg.norm(det.p_BO_m - p_true))
    obj = next(o for o in objects if o.name == target_name)
    ye = yaw_error_rad(replace(obj, yaw_rad=yaw_obj), det.yaw_rad)
    row["yaw_err_deg"] = math.degrees(ye) if ye is not None else math.nan
    assert plan is not None
    row["candidates_tried"] = plan.candidates_tried
    if not plan.ok:
        return row | {"failure_stage": "plan", "reason": plan.reason}, dets, plan
    row["planned"] = True
    row["q_grasp_rad"] = plan.grasp.q_rad.tolist() if plan.grasp is not None and plan.grasp.q_rad is not None else []
    return row, dets, plan


def _execute_trial(
    run: RunDir,
    sc: Scenario,
    cfg: OnlineConfig,
    out: Path,
    frame=None,  # type: ignore[no-untyped-def]  # a recorded (rgb, depth_m) to perceive instead of rendering
    execute: bool = True,
    seg_cfg=None,  # type: ignore[no-untyped-def]
    plan_cfg=None,  # type: ignore[no-untyped-def]
    trial: int = 0,
) -> dict:
    """Render (or take the recorded frame) -> perceive -> plan -> execute (unless not execute) in one
    PyBullet cell; writes the trial's recording."""
    import cv2
    import pybullet as pb

    from edgegrasp.frames import X_from_pybullet
    from edgegrasp.planning.grasp import CollisionChecker, PlanConfig, scene_obstacles
    from edgegrasp.recording.mcap_io import Recorder
    from edgegrasp.robot.sim import PyBulletArm
    from edgegrasp.sim.cell import Cell, add_noise
    from edgegrasp.stages.perceive import overlay

    inp = TrialInputs.load(run)
    row = empty_row()
    rng = np.random.default_rng([sc.seed, TRIAL_NOISE_STREAM, trial])  # each trial its own sensor noise
    with Cell(sc) as cell, Recorder(out / "execution.mcap") as rec:
        X_WB = sc.X_WB
        names = {body: name for name, body in cell.objects.items()}

        def observe(t_s: float) -> None:
            t_ns = round(t_s * 1e9)
            js = robot.joint_state()
            rec.record("/robot/joint_state", {"q_rad": js.q_rad.tolist(), "qd_rad_s": js.qd_rad_s.tolist(),
                                              "gripper_opening_m": js.gripper_opening_m}, t_ns)  # fmt: skip
            rec.transform("world", "right_tcp", robot.X_WG(), t_ns)
            for body, name in names.items():
                pos, quat = pb.getBasePositionAndOrientation(body, physicsClientId=cell.client)
                rec.transform("world", name, X_from_pybullet(pos, quat), t_ns)

        every = max(1, round(240 / cfg.record_hz))
        robot = PyBulletArm(cell, "right", observer=observe, observe_every=every, home_rad=inp.q_ready_rad)
        robot.connect()
        robot.enable()
        robot.reset()
        robot.wait(0.3)  # objects settle on the table
        X_WO = object_poses_W(cell)  # at rest: the poses the frame shows, the planner avoids, replay reads
        truth = truth_B(X_WO, X_WB)
        if frame is None:
            t0 = time.perf_counter()
            f = add_noise(cell.render(), sc, rng)
            row["render_s"] = time.perf_counter() - t0
            _write_trial_capture(out / "capture.mcap", sc, f, X_WO, cell, robot, cfg.trial_capture_compression)
            rgb, depth = f.rgb, f.depth_m
        else:
            rgb, depth = frame
        link_ids = [j for n, j in cell.joint_index.items() if n.startswith("right_")]
        pcfg = plan_cfg or PlanConfig(grip_force_N=cfg.grip_force_N)
        checker = CollisionChecker(cell.client, cell.robot, robot.joints, link_ids, pcfg.collision_margin_m)
        placed, table = scene_obstacles(sc.objects, X_WO, sc.table, X_WB)  # as its replay will check them
        fields, dets, plan = perceive_and_plan(inp, rgb, depth, truth, sc.objects, (checker, placed, table),
                                               robot.joint_state().q_rad, seg_cfg, pcfg)  # fmt: skip
        row |= fields
        atomic_write_bytes(out / "perception.png", cv2.imencode(".png", overlay(rgb, dets))[1].tobytes())
        if not row["planned"]:
            return row
        if not execute:
            _write_joint_curves(out, plan)
            return row
        t0 = time.perf_counter()
        body = cell.objects[row["target"]]
        z0 = _z_W(cell, body)
        assert plan is not None and plan.approach is not None and plan.lift is not None
        robot.open_gripper()
        robot.move_joints(plan.approach)
        opening = robot.close_gripper(pcfg.grip_force_N)
        robot.move_joints(plan.lift)
        robot.wait(1.0)
        lift = _z_W(cell, body) - z0
        contacts = robot.finger_contacts(body)
        row["execute_s"] = time.perf_counter() - t0
        row["lift_m"] = lift
        _write_joint_curves(out, plan)
        success = lift >= 0.08 and all(contacts)
        row["success"] = bool(success)
        if not success:
            why = f"object lifted {lift * 100:.1f} cm (needs >= 8); finger contacts {contacts}; "
            why += f"opening {opening * 1000:.0f} mm"
            row |= {"failure_stage": "execute", "reason": why}
        robot.reset()
    return row


def torso_joints_rad(cell) -> dict[str, float]:  # type: ignore[no-untyped-def]
    """{joint name: position (rad or m)} of every movable joint of the cell's torso (both arms, fingers)."""
    import pybullet as pb

    out = {}
    for name, j in cell.joint_index.items():
        if pb.getJointInfo(cell.robot, j, physicsClientId=cell.client)[2] != pb.JOINT_FIXED:
            out[name] = float(pb.getJointState(cell.robot, j, physicsClientId=cell.client)[0])
    return out


def set_torso_joints(cell, joints_rad: dict[str, float]) -> None:  # type: ignore[no-untyped-def]
    """Set the torso's joints to recorded positions (torso_joints_rad's form)."""
    import pybullet as pb

    for name, a in joints_rad.items():
        pb.resetJointState(cell.robot, cell.joint_index[name], float(a), 0.0, physicsClientId=cell.client)


def _write_trial_capture(path: Path, sc: Scenario, frame, X_WO: dict[str, np.ndarray], cell, robot,  # type: ignore[no-untyped-def]
                         compression: str) -> None:  # fmt: skip
    """The trial's camera frame, the robot's joint state and the ground truth (the objects' poses
    X_WO at the frame), in the capture stage's form (replay reads it)."""
    from edgegrasp.recording.mcap_io import Recorder
    from edgegrasp.sim.capture import FRAME_SCHEMA

    objects = [{"name": o.name, "kind": o.kind, "size_m": list(o.size_m), "X_WO": X_WO[o.name].tolist()}
               for o in sc.objects]  # fmt: skip
    js = robot.joint_state()
    state = {"q_rad": js.q_rad.tolist(), "qd_rad_s": js.qd_rad_s.tolist(), "gripper_opening_m": js.gripper_opening_m,
             "torso_joints": torso_joints_rad(cell)}  # fmt: skip
    with Recorder(path, compression=compression) as rec:
        schema = {"title": "edgegrasp.Scenario", "type": "object", "description": "the trial's Scenario"}
        rec.record("/meta/scenario", sc.to_json_dict(), 0, schema)
        rec.record("/robot/joint_state", state, 0, JOINT_STATE_SCHEMA)
        rec.transform("world", "camera", sc.camera.X_WC, 0)
        rec.image_rgb("/camera/image", frame.rgb, "camera", 0)
        rec.image_depth("/camera/depth", frame.depth_m, "camera", 0)
        rec.record("/capture/frame", {"index": 0, "kind": "scene", "X_WK": None, "objects": objects}, 0, FRAME_SCHEMA)


def object_poses_W(cell) -> dict[str, np.ndarray]:  # type: ignore[no-untyped-def]
    """{object: X_WO (4, 4)} from the simulation (after settling)."""
    import pybullet as pb

    from edgegrasp.frames import X_from_pybullet

    return {name: X_from_pybullet(*pb.getBasePositionAndOrientation(body, physicsClientId=cell.client))
            for name, body in cell.objects.items()}  # fmt: skip


def truth_B(X_WO: dict[str, np.ndarray], X_WB: np.ndarray) -> dict[str, tuple[np.ndarray, float]]:
    """{object: (p_BO (3,) m, yaw about z_B rad)} of poses X_WO: what perception is measured against."""
    from edgegrasp.frames import inv_X

    X_BW = inv_X(X_WB)
    out = {}
    for name, X in X_WO.items():
        X_BO = X_BW @ X
        out[name] = (X_BO[:3, 3].copy(), math.atan2(X_BO[1, 0], X_BO[0, 0]))
    return out


def _nearest(truth: dict[str, tuple[np.ndarray, float]], p_B: np.ndarray) -> str:
    return min(truth, key=lambda n: float(np.linalg.norm(truth[n][0] - p_B)))


def _z_W(cell, body: int) -> float:  # type: ignore[no-untyped-def]
    import pybullet as pb

    return float(pb.getBasePositionAndOrientation(body, physicsClientId=cell.client)[0][2])


def _write_joint_curves(out: Path, plan) -> None:  # type: ignore[no-untyped-def]
    """The six joint-angle curves of the planned motion (the paper's Figure 6): Parquet and PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.concatenate([plan.approach.t_s, plan.approach.t_s[-1] + plan.lift.t_s[1:]])
    q = np.vstack([plan.approach.q_rad, plan.lift.q_rad[1:]])
    cols = {"t_s": t} | {f"q{i + 1}_rad": q[:, i] for i in range(6)}
    tables.write(out / "joint_curves.parquet", tables.table(cols, {k: ("s" if k == "t_s" else "rad") for k in cols}))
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
    atomic_write_png(out / "joint_curves.png", fig)


def write_summary(run: RunDir, rows: list[dict]) -> Path:
    """summary.parquet (one row per trial) in the run directory. The columns are every field any row
    has, in first-seen order (a trial that failed early has fewer: null there), never the first row's."""
    keys = list(dict.fromkeys(k for r in rows for k in r)) or ["trial"]
    cols = {k: [r.get(k) for r in rows] for k in keys}
    path = tables.write(run.path("summary.parquet"), tables.table(cols, SUMMARY_UNITS))
    run.register("summary", [path])
    return path


def _f2(x: float | None) -> str:
    """Two decimals, or a dash where there is no number (a cylinder's yaw, a trial that stopped early)."""
    return "-" if x is None or not math.isfinite(x) else f"{x:.2f}"


def summary_markdown(run: RunDir, rows: list[dict]) -> str:
    """The key figures and the table, for a Prefect artifact and the terminal."""
    n = len(rows)
    ok = sum(bool(r["success"]) for r in rows)
    lines = [f"# edgegrasp run `{run.root}`", "", f"grasp success: **{ok}/{n}**", ""]
    if rows:
        r0 = rows[0]
        lines += [
            f"camera fx error {100 * r0['intrinsics_fx_rel']:+.3f} %, cx {r0['intrinsics_cx_px']:+.2f} px; "
            f"hand-eye X_BC {r0['handeye_rot_deg']:.3f} deg / {r0['handeye_trans_mm']:.2f} mm", "",
            "| trial | target | pos err (mm) | yaw err (deg) | success | failure | perceive (ms) | plan (ms) |",
            "| --- | --- | --- | --- | --- | --- | --- | --- |",
        ]  # fmt: skip
        for r in rows:
            fail = f"{r['failure_stage']}: {r['reason']}" if r["failure_stage"] else ""
            lines.append(
                f"| {r['trial']} | {r['target']} | {_f2(r['pos_err_mm'])} | {_f2(r['yaw_err_deg'])} | "
                f"{'yes' if r['success'] else 'no'} | {fail} | {_f2(r['perceive_ms'])} | {_f2(r['plan_ms'])} |"
            )
    lines += ["", f"run directory: `{run.root}`"]
    return "\n".join(lines) + "\n"


def scenario_for(seed: int, cfg: OnlineConfig, scenario_file: str | Path | None = None) -> Scenario:
    """The run's scenario: a validated file, or the default cell for the seed."""
    from edgegrasp.scenario import check_memory, default_scenario, load_scenario

    sc = load_scenario(scenario_file) if scenario_file is not None else default_scenario(seed, cfg.objects_per_trial)
    check_memory(sc.validate())  # before any stage: a run that cannot fit is refused, not started
    return sc


def run_online(
    out: str | Path,
    seed: int,
    cfg: OnlineConfig,
    echo=print,  # type: ignore[no-untyped-def]
    scenario_file: str | Path | None = None,
    force: bool = False,
) -> tuple[RunDir, list[dict]]:
    """The whole pipeline without Prefect (the CLI and `make demo`), holding the run directory (see
    claim_run) throughout."""
    sc = scenario_for(seed, cfg, scenario_file)
    echo(f"memory estimate: {sc.memory_estimate_bytes() / 1e6:.0f} MB")
    with claim_run(out, sc, force, echo) as run:
        return _run_stages(run, cfg, echo)


def _run_stages(run: RunDir, cfg: OnlineConfig, echo) -> tuple[RunDir, list[dict]]:  # type: ignore[no-untyped-def]
    stages = (("capture", stage_capture), ("calibrate", stage_calibrate), ("table", stage_table),
              ("hand-eye", stage_handeye))  # fmt: skip
    for name, fn in stages:
        t0 = time.perf_counter()
        ran = fn(run)
        echo(f"{name}: {'done' if ran else 'reused'} ({time.perf_counter() - t0:.1f} s)")
    t0 = time.perf_counter()
    ran = stage_workspace(run, cfg.workspace_samples)
    echo(f"workspace: {'done' if ran else 'reused'} ({time.perf_counter() - t0:.1f} s)")
    rows = []
    for k in range(cfg.trials):
        row = run_trial(run, k, cfg)
        rows.append(row)
        echo(f"trial {k}: {'success' if row['success'] else 'FAILED ' + row['failure_stage'] + ': ' + row['reason']}")
    drop_extra_trials(run, cfg.trials)
    write_summary(run, rows)
    atomic_write_text(run.path("summary.md"), summary_markdown(run, rows))
    return run, rows
