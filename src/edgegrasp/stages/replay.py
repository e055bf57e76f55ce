"""Replay a recorded run: its recordings (capture.mcap, handeye_capture.mcap, each trial's capture.mcap)
go through the downstream stages again (calibrate, table, hand-eye, perceive, plan; ``execute``:
re-simulated from the recorded scene) into a new run directory, with settings changed by
``stage.param=value``. A per-stage diff report says which numbers changed and by how much; with
unchanged settings the outputs are the same, bit for bit.

Settable stages and their config records: calibrate (CalibrationConfig), handeye (HandEyeConfig),
perceive (SegmentConfig), plan (PlanConfig).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np

from edgegrasp.atomic import atomic_write_text
from edgegrasp.recording.layout import RunDir
from edgegrasp.scenario import Scenario


def _configs() -> dict[str, type]:
    from edgegrasp.camera.calibration import CalibrationConfig
    from edgegrasp.handeye.solve import HandEyeConfig
    from edgegrasp.perception.segment import SegmentConfig
    from edgegrasp.planning.grasp import PlanConfig

    return {"calibrate": CalibrationConfig, "handeye": HandEyeConfig, "perceive": SegmentConfig, "plan": PlanConfig}


def parse_sets(items: list[str]) -> dict[str, dict[str, Any]]:
    """["perceive.min_height_m=0.01", ...] -> {"perceive": {"min_height_m": 0.01}}, typed by the field's
    default; ValueError naming a bad item."""
    configs = _configs()
    out: dict[str, dict[str, Any]] = {}
    for item in items:
        if "=" not in item or "." not in item.split("=", 1)[0]:
            raise ValueError(f"--set {item!r}: expected stage.param=value")
        key, raw = item.split("=", 1)
        stage, param = key.split(".", 1)
        if stage not in configs:
            raise ValueError(f"--set {item!r}: unknown stage {stage!r} (settable: {', '.join(configs)})")
        fields = {f.name: f for f in dataclasses.fields(configs[stage])}
        if param not in fields:
            raise ValueError(f"--set {item!r}: {stage} has no parameter {param!r} (has: {', '.join(fields)})")
        default = getattr(configs[stage](), param)
        try:
            if isinstance(default, bool):
                if raw.lower() not in ("true", "false", "1", "0"):
                    raise ValueError
                value: Any = raw.lower() in ("true", "1")
            elif isinstance(default, int):
                value = int(raw)
            elif isinstance(default, float):
                value = float(raw)
                if not math.isfinite(value):
                    raise ValueError
            elif isinstance(default, str):
                value = raw
            else:
                raise ValueError
        except ValueError:
            raise ValueError(f"--set {item!r}: {raw!r} is not a valid {type(default).__name__}") from None
        out.setdefault(stage, {})[param] = value
    return out


def _config(stage: str, sets: dict[str, dict[str, Any]], **base: Any) -> Any:
    cls = _configs()[stage]
    return cls(**(base | sets.get(stage, {})))


def _damaged_recordings(src: RunDir) -> dict[Path, int]:
    """The run's damaged recordings -> how many messages are recoverable from each (then that prefix is
    replayed and the run is partial). capture.mcap and handeye_capture.mcap are read whole with their
    chunk CRCs checked (a stage reads them whole anyway) and must keep something; a trial's capture is
    judged by its summary (its frame is read once, later; an unreadable one fails only its trial).
    ValueError naming a missing or wholly unreadable capture."""
    from edgegrasp.recording.mcap_io import scan, summary_counts

    def recoverable(p: Path, check_crcs: bool) -> tuple[int, bool]:
        try:
            msgs, complete = scan(p, check_crcs)
        except ValueError:  # not MCAP at all
            return 0, False
        return len(msgs), complete

    damaged: dict[Path, int] = {}
    for p in (src.path("capture.mcap"), src.path("handeye_capture.mcap")):
        if not p.is_file():
            raise ValueError(f"{src.root}: {p.name} is missing; nothing to replay")
        n, complete = recoverable(p, True)
        if n == 0:
            raise ValueError(f"{p}: not a readable MCAP recording (nothing recoverable)")
        if not complete:
            damaged[p] = n
    for p in sorted(src.root.glob("trials/trial_*/capture.mcap")):
        try:
            summary_counts(p)
        except Exception:  # any unreadable summary means a damaged file
            damaged[p] = recoverable(p, True)[0]
    return damaged


def _place(src: Path, dst: Path, damaged: dict[Path, int]) -> None:
    """dst becomes the recording src: linked (or copied), or, when damaged, its recoverable messages
    re-written as a complete recording; nothing when none is recoverable."""
    from edgegrasp.recording.mcap_io import repair

    if src not in damaged:
        _link_or_copy(src, dst)
    elif damaged[src] > 0:
        repair(src, dst)


def replay(
    src_dir: str | Path,
    out: str | Path,
    sets: dict[str, dict[str, Any]] | None = None,
    execute: bool = False,
    figures: bool = True,
) -> dict:
    """Replay src_dir into out (a new run directory); returns the report (also out/replay.json).
    figures: each trial's perception overlay and joint-curve plot (PNG; ~140 ms per trial, against
    ~7 ms for the rest of a replayed trial).

    The run is built under a temporary name beside out and renamed when complete: a failed replay
    leaves nothing, and a previous replay at out stays until the new one replaces it. An existing out
    that is not an edgegrasp run is refused, never deleted."""
    from edgegrasp.safety import check_output, output_folder

    src = RunDir.open(src_dir)
    out = Path(out)
    check_output(out, "replay", [src.root])  # only an earlier replay is replaced, never a recording
    damaged = _damaged_recordings(src)
    tmp_name = ""
    try:
        with output_folder(out, "replay", [src.root]) as tmp:
            tmp_name = str(tmp)
            report = _replay_into(src, tmp, damaged, sets or {}, execute, figures) | {"out": str(out)}
            atomic_write_text(tmp / "replay.json", json.dumps(report, indent=2, default=str) + "\n")
    except ValueError as exc:  # bad input: named by the source run's files, not the temporary copy's
        msg = str(exc)
        if tmp_name:  # the stages name files by absolute path; a relative --out gives a relative tmp_name
            for t in (str(Path(tmp_name).absolute()), tmp_name):
                msg = msg.replace(t, str(src.root))
        raise type(exc)(msg) from None
    return report


def _replay_into(
    src: RunDir, out: Path, damaged: dict[Path, int], sets: dict[str, dict[str, Any]], execute: bool, figures: bool
) -> dict:
    """Every replayed stage into the new run directory out; the report (without "out")."""
    from edgegrasp.camera.calibration import CameraIntrinsics
    from edgegrasp.stages.calibrate import calibrate_run
    from edgegrasp.stages.handeye import handeye_run
    from edgegrasp.stages.online import OnlineConfig, stage_table, stage_workspace, write_summary
    from edgegrasp.stages.perceive import perceive_run

    scenario = Scenario.from_json_dict(src.info["scenario"])
    t_start = time.perf_counter()
    run = RunDir.create(out, scenario.to_json_dict())
    for name in ("capture.mcap", "handeye_capture.mcap"):
        _place(src.path(name), run.path(name), damaged)
    run.register("capture", [run.path("capture.mcap")])
    run.register("handeye_capture", [run.path("handeye_capture.mcap")])
    timings: dict[str, float] = {}

    def timed(name: str, fn, *a, **k):  # type: ignore[no-untyped-def]
        t0 = time.perf_counter()
        r = fn(*a, **k)
        timings[name] = time.perf_counter() - t0
        return r

    timed("calibrate", calibrate_run, run.root, _config("calibrate", sets))
    seg_cfg = _config("perceive", sets)
    timed("table", stage_table, run, seg_cfg)  # the trials' table model, with the perceive settings
    intr = CameraIntrinsics.read(run.path("calibration/intrinsics.json"))
    timed("handeye", handeye_run, str(run.root), _config("handeye", sets, setup="eye-to-hand",
                                                          intrinsics_std=intr.pinhole_std()))  # fmt: skip
    timed("workspace", stage_workspace, run, OnlineConfig().workspace_samples)
    timed("perceive", perceive_run, str(run.root), seg_cfg)
    plan_cfg = _config("plan", sets)
    t0 = time.perf_counter()
    if execute:
        rows = _resimulate_trials(src, run, damaged, seg_cfg, plan_cfg)
    else:
        rows = _replan_trials(src, run, damaged, scenario, seg_cfg, plan_cfg, figures)
    timings["trials"] = time.perf_counter() - t0
    if rows:
        write_summary(run, rows)
    return {
        "source": str(src.root),
        "settings": sets,
        "execute": execute,
        "partial": bool(damaged),
        "damaged": {str(p.relative_to(src.root)): f"{n} messages recovered" for p, n in damaged.items()},
        "trials": len(rows),
        "seconds": timings | {"total": time.perf_counter() - t_start},
        "diff": diff_runs(src, run),
    }


@dataclasses.dataclass(frozen=True)
class TrialCapture:
    """One recorded trial frame: the trial's scenario, the frame (distorted, as delivered), the capture
    record (objects with their true X_WO at the frame) and the robot's joint state then (None in
    recordings made before it was recorded)."""

    scenario: Scenario
    rgb: np.ndarray  # (H, W, 3) uint8
    depth_m: np.ndarray  # (H, W) float32
    frame: dict
    joint_state: dict | None


TRIAL_TOPICS = ("/meta/scenario", "/robot/joint_state", "/camera/image", "/camera/depth", "/capture/frame")


def read_trial_capture(path: Path) -> TrialCapture | None:
    """The first scene frame of a trial's capture.mcap, from one read of the file (None: no frame;
    a truncated capture gives what its complete prefix holds)."""
    from edgegrasp.recording.mcap_io import decode, image_view, scan

    images = {"/camera/image", "/camera/depth"}  # viewed in the file's bytes, not decoded (a copy)
    topics = set(TRIAL_TOPICS)
    first: dict[str, Any] = {}
    for m in scan(path)[0]:
        if m.topic in topics and m.topic not in first:
            first[m.topic] = image_view(m) if m.topic in images else decode(m)
    if not {"/meta/scenario", "/camera/image", "/camera/depth", "/capture/frame"} <= set(first):
        return None
    if first["/capture/frame"].get("kind") != "scene":
        return None
    rgb, depth = first["/camera/image"], first["/camera/depth"]
    sc = Scenario.from_json_dict(first["/meta/scenario"]).validate()  # a recording is input: checked like a file
    return TrialCapture(sc, rgb, depth, first["/capture/frame"], first.get("/robot/joint_state"))


def _trial_frame(path: Path) -> tuple[TrialCapture | None, str]:
    """(the trial's recorded frame, "") or (None, why there is none): a bad trial fails alone."""
    if not path.is_file():
        return None, "the trial's capture is unreadable (nothing recoverable)"
    try:
        cap = read_trial_capture(path)
    except ValueError as exc:  # a scenario that does not validate
        return None, f"the trial's capture holds an invalid scenario: {exc}"
    except Exception as exc:  # a damaged payload: whatever the decoders raise
        return None, f"the trial's capture is unreadable: {type(exc).__name__}: {exc}"
    return (cap, "") if cap is not None else (None, "no frame in the trial's capture")


def _link_or_copy(src: Path, dst: Path) -> None:
    """dst becomes a copy of the recording src (a reflink where the file system shares blocks, else
    bytes copied): never a hard link, which would let anything that opens the replay's file for
    writing change the original recording."""
    import fcntl

    dst.unlink(missing_ok=True)
    tmp = dst.with_name(f".{dst.name}.{os.getpid()}.copy.tmp")
    try:
        try:
            with open(src, "rb") as fi, open(tmp, "wb") as fo:
                fcntl.ioctl(fo.fileno(), _FICLONE, fi.fileno())  # copy-on-write clone (btrfs, xfs)
        except OSError:
            shutil.copyfile(src, tmp)  # sendfile: no copy through Python
        os.replace(tmp, dst)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


_FICLONE = 0x40049409  # linux/fs.h: _IOW(0x94, 9, int)


def _trial_folders(src: RunDir, run: RunDir, damaged: dict[Path, int]):  # type: ignore[no-untyped-def]
    """(trial number, the replay's trial folder with the capture placed, source row)."""
    for trial_cap in sorted(src.root.glob("trials/trial_*/capture.mcap")):
        name = trial_cap.parent.name
        folder = run.path(f"trials/{name}")
        folder.mkdir(parents=True, exist_ok=True)
        _place(trial_cap, folder / "capture.mcap", damaged)
        res = trial_cap.parent / "result.json"
        yield int(name.split("_")[1]), folder, json.loads(res.read_text()) if res.is_file() else {}


def _replan_trials(src: RunDir, run: RunDir, damaged: dict[Path, int], scenario: Scenario, seg_cfg, plan_cfg,  # type: ignore[no-untyped-def]
                   figures: bool) -> list[dict]:  # fmt: skip
    """Perceive and plan every recorded trial frame again, without simulating: one PyBullet world for
    the whole replay (torso and table) serves the collision check, with each trial's objects as
    collision shapes at their recorded poses (no bodies) and the robot's joints at their recorded
    state (the ready pose, gripper open, in recordings without one). The truth is the recorded poses."""
    import cv2

    from edgegrasp.atomic import atomic_write_bytes
    from edgegrasp.planning.grasp import CollisionChecker, scene_obstacles
    from edgegrasp.sim.cell import Cell
    from edgegrasp.stages.online import (
        TrialInputs,
        _write_joint_curves,
        empty_row,
        perceive_and_plan,
        set_torso_joints,
        truth_B,
    )
    from edgegrasp.stages.perceive import overlay

    inp = TrialInputs.load(run)
    rows: list[dict] = []
    with Cell(dataclasses.replace(scenario, objects=())) as cell:
        joints = [cell.joint_index[f"right_{n}"] for n in inp.arm.spec.joint_names]  # type: ignore[attr-defined]
        links = [j for n, j in cell.joint_index.items() if n.startswith("right_")]
        checker = CollisionChecker(cell.client, cell.robot, joints, links, plan_cfg.collision_margin_m)
        for trial, folder, src_row in _trial_folders(src, run, damaged):
            t_trial = time.perf_counter()
            cap, why = _trial_frame(folder / "capture.mcap")
            if cap is None:
                rows.append({"trial": trial, "failure_stage": "replay", "reason": why})
                continue
            X_WO = {o["name"]: np.array(o["X_WO"]) for o in cap.frame["objects"]}  # PyBullet's, at the frame
            placed, table = scene_obstacles(cap.scenario.objects, X_WO, cap.scenario.table, scenario.X_WB)
            truth = truth_B(X_WO, scenario.X_WB)  # as the online trial measured it
            if cap.joint_state is not None:
                set_torso_joints(cell, cap.joint_state["torso_joints"])
                q_start = np.array(cap.joint_state["q_rad"])
            else:
                set_torso_joints(cell, _ready_torso(cell, inp))
                q_start = inp.q_ready_rad
            world = (checker, placed, table)
            fields, dets, plan = perceive_and_plan(
                inp, cap.rgb, cap.depth_m, truth, cap.scenario.objects, world, q_start, seg_cfg, plan_cfg
            )
            row = {"trial": trial} | empty_row() | fields
            row["success"] = None  # not executed: only the plan is compared
            if figures:
                atomic_write_bytes(folder / "perception.png", cv2.imencode(".png", overlay(cap.rgb, dets))[1].tobytes())
                if row["planned"]:
                    _write_joint_curves(folder, plan)
            row["source_success"] = src_row.get("success")
            row["trial_s"] = time.perf_counter() - t_trial  # read, perceive, plan, write (this file last)
            atomic_write_text(folder / "result.json", json.dumps(row, indent=2) + "\n")
            rows.append(row)
    return rows


def _ready_torso(cell, inp) -> dict[str, float]:  # type: ignore[no-untyped-def]
    """The torso as a trial starts it (PyBulletArm.reset): right arm ready, left arm at zero, fingers open."""
    out = {n: 0.0 for n in cell.joint_index if n.startswith("left_")}
    out |= {f"right_{n}": float(a) for n, a in zip(inp.arm.spec.joint_names, inp.q_ready_rad, strict=True)}
    half = inp.arm.spec.gripper.stroke_m / 2
    return out | {"right_finger_left_joint": half, "right_finger_right_joint": half}


def _resimulate_trials(src: RunDir, run: RunDir, damaged: dict[Path, int], seg_cfg, plan_cfg) -> list[dict]:  # type: ignore[no-untyped-def]
    """Every recorded trial frame perceived, planned and executed again in a PyBullet cell built from
    the trial's recorded scene."""
    from edgegrasp.stages.online import OnlineConfig, _execute_trial

    rows: list[dict] = []
    for trial, folder, src_row in _trial_folders(src, run, damaged):
        cap, why = _trial_frame(folder / "capture.mcap")
        if cap is None:
            rows.append({"trial": trial, "failure_stage": "replay", "reason": why})
            continue
        row = {"trial": trial} | _execute_trial(run, cap.scenario, OnlineConfig(), folder, frame=(cap.rgb, cap.depth_m),
                                                execute=True, seg_cfg=seg_cfg, plan_cfg=plan_cfg)  # fmt: skip
        row["source_success"] = src_row.get("success")
        atomic_write_text(folder / "result.json", json.dumps(row, indent=2) + "\n")
        rows.append(row)
    return rows


def _num(a: Any) -> np.ndarray:
    return np.asarray(a, dtype=float)


def _cmp(out: dict, name: str, a: Any, b: Any) -> None:
    try:
        x, y = _num(a), _num(b)
    except (TypeError, ValueError):
        out[name] = {"source": a, "replay": b, "changed": a != b}
        return
    if x.shape != y.shape:
        out[name] = {"changed": True, "source_shape": list(x.shape), "replay_shape": list(y.shape)}
        return
    same = bool(np.array_equal(x, y, equal_nan=True))
    entry: dict[str, Any] = {"changed": not same, "max_abs_change": 0.0}
    if not same:
        both = np.isfinite(x) & np.isfinite(y)
        entry["max_abs_change"] = float(np.max(np.abs(x[both] - y[both]))) if both.any() else None
        if np.any(np.isfinite(x) != np.isfinite(y)):
            entry["note"] = "a value appeared or disappeared (NaN on one side)"
    out[name] = entry


def diff_runs(a: RunDir, b: RunDir) -> dict:
    """Per stage, the numbers of run b against run a: changed or not, and the largest change."""
    import pyarrow.parquet as pq

    rep: dict[str, dict] = {}

    def js(run: RunDir, rel: str) -> dict | None:
        p = run.path(rel)
        return json.loads(p.read_text()) if p.is_file() else None

    ca, cb = js(a, "calibration/intrinsics.json"), js(b, "calibration/intrinsics.json")
    if ca and cb:
        rep["calibrate"] = {}
        for k in ("camera_matrix", "dist_coeffs", "rms_px"):
            if k in ca and k in cb:
                _cmp(rep["calibrate"], k, ca[k], cb[k])
    ha, hb = js(a, "handeye/handeye.json"), js(b, "handeye/handeye.json")
    if ha and hb:
        rep["handeye"] = {}
        for k in ("X_BC", "reprojection_rms_px", "loo_spread_m", "chosen_method"):
            _cmp(rep["handeye"], k, ha.get(k), hb.get(k))
    pa_, pb_ = a.path("perception/detections.parquet"), b.path("perception/detections.parquet")
    if pa_.is_file() and pb_.is_file():
        ta, tb = pq.read_table(pa_), pq.read_table(pb_)
        n = {"source": ta.num_rows, "replay": tb.num_rows, "changed": ta.num_rows != tb.num_rows}
        rep["perceive"] = {"detections": n}
        for k in ("x_B_m", "y_B_m", "z_B_m", "yaw_rad", "length_m", "width_m", "height_m"):
            if ta.num_rows == tb.num_rows:
                _cmp(rep["perceive"], k, ta.column(k).to_numpy(), tb.column(k).to_numpy())
    sa, sb = a.path("summary.parquet"), b.path("summary.parquet")
    if sa.is_file() and sb.is_file():
        ra = {r["trial"]: r for r in pq.read_table(sa).to_pylist()}
        rb = {r["trial"]: r for r in pq.read_table(sb).to_pylist()}
        rep["plan"] = {}
        for t in sorted(set(ra) & set(rb)):
            d: dict = {}
            if rb[t].get("failure_stage") == "replay":  # its frame could not be read: nothing to compare
                rep["plan"][f"trial_{t}"] = {"replayed": {"changed": True, "note": rb[t].get("reason", "")}}
                continue
            for k in ("target", "pos_err_mm", "yaw_err_deg", "planned", "q_grasp_rad", "candidates_tried", "success"):
                if k in ra[t] and k in rb[t] and ra[t][k] is not None and rb[t][k] is not None:
                    _cmp(d, k, ra[t][k], rb[t][k])
            rep["plan"][f"trial_{t}"] = d
    for d in rep.values():
        flat = [v for v in d.values() if isinstance(v, dict) and "changed" in v]
        flat += [
            w for v in d.values() if isinstance(v, dict) for w in v.values() if isinstance(w, dict) and "changed" in w
        ]
        d["identical"] = not any(v["changed"] for v in flat)
    return rep
