"""Replay a recorded run: its recordings (capture.mcap, handeye_capture.mcap, each trial's capture.mcap)
go through the downstream stages again (calibrate, table, hand-eye, perceive, plan; ``execute``:
re-simulated from the recorded scene) into a new run directory, with settings changed by
``stage.param=value``; a run that cleared the table has each recorded attempt re-planned and compared
(edgegrasp.stages.clear.replan_clear: clear_replan.json). A per-stage diff report says which numbers
changed and by how much; with unchanged settings the outputs are the same, bit for bit.

The replay starts from the settings the source recorded (meta/info.json; a format-1 recording: the
settings format 1 was made with) and changes only what ``--set`` names, so "unchanged settings" means
the same recorded settings through the same code path. Settable stages and their config records:
calibrate (CalibrationConfig), handeye (HandEyeConfig), perceive (SegmentConfig), plan (PlanConfig),
execute (ExecutionConfig).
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
from edgegrasp.scenario import Scenario
from edgegrasp.stages.run import Run, RunSettings, truth_B
from edgegrasp.stages.trial import TrialResult, with_truth


@dataclasses.dataclass(frozen=True)
class ReplayReport:
    """A replay's report (replay.json): the source, the settings changed by --set, what was damaged
    and recovered, the stages' wall times (s) and, per stage, the numbers that changed (diff_runs)."""

    source: str
    out: str
    settings: dict[str, dict[str, Any]]
    execute: bool
    partial: bool
    damaged: dict[str, str]  # source file -> what was recovered from it
    trials: int
    seconds: dict[str, float]
    diff: dict[str, dict[str, Any]]

    @property
    def identical(self) -> bool:
        """Every compared stage came out the same."""
        return all(d.get("identical", False) for d in self.diff.values())

    @property
    def within_rounding(self) -> bool:
        """Every compared stage came out the same but for floating-point rounding (ROUNDING_REL): a
        recording replayed on another machine; identical implies it."""
        return all(d.get("within_rounding", d.get("identical", False)) for d in self.diff.values())

    @property
    def changed_stages(self) -> list[str]:
        return [s for s, d in self.diff.items() if not d.get("identical", False)]

    def to_json_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @staticmethod
    def read(path: str | Path) -> ReplayReport:
        from edgegrasp.records import from_json, read_json_file

        return from_json(ReplayReport, read_json_file(path, "replay report", "edgegrasp replay"), "replay.json")


SETTABLE = ("calibrate", "handeye", "perceive", "plan", "execute")  # RunSettings fields --set may change


def _configs() -> dict[str, type]:
    hints = {f.name: f.default_factory for f in dataclasses.fields(RunSettings)}
    return {name: hints[name] for name in SETTABLE}  # type: ignore[misc]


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


def _damaged_recordings(src: Run) -> dict[Path, int]:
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
) -> ReplayReport:
    """Replay src_dir into out (a new run directory); returns the report (also out/replay.json).
    figures: each trial's perception overlay and joint-curve plot (PNG; ~140 ms per trial, against
    ~7 ms for the rest of a replayed trial).

    The run is built under a temporary name beside out and renamed when complete: a failed replay
    leaves nothing, and a previous replay at out stays until the new one replaces it. An existing out
    that is not an edgegrasp run is refused, never deleted."""
    from edgegrasp.safety import check_output, output_folder

    src = Run.open(src_dir)
    out = Path(out)
    check_output(out, "replay", [src.root])  # only an earlier replay is replaced, never a recording
    damaged = _damaged_recordings(src)
    tmp_name = ""
    try:
        with output_folder(out, "replay", [src.root]) as tmp:
            tmp_name = str(tmp)
            report = _replay_into(src, tmp, damaged, sets or {}, execute, figures, str(out))
            atomic_write_text(tmp / "replay.json", json.dumps(report.to_json_dict(), indent=2, default=str) + "\n")
    except ValueError as exc:  # bad input: named by the source run's files, not the temporary copy's
        msg = str(exc)
        if tmp_name:  # the stages name files by absolute path; a relative --out gives a relative tmp_name
            for t in (str(Path(tmp_name).absolute()), tmp_name):
                msg = msg.replace(t, str(src.root))
        raise type(exc)(msg) from None
    return report


def _replay_into(
    src: Run,
    out: Path,
    damaged: dict[Path, int],
    sets: dict[str, dict[str, Any]],
    execute: bool,
    figures: bool,
    final_out: str,
) -> ReplayReport:
    """Every replayed stage into the new run directory out (renamed to final_out when complete)."""
    from edgegrasp.stages.calibrate import calibrate_run
    from edgegrasp.stages.handeye import handeye_run
    from edgegrasp.stages.online import handeye_config, stage_table, stage_workspace
    from edgegrasp.stages.perceive import perceive_run
    from edgegrasp.stages.trial import write_summary

    scenario = src.scenario()
    try:
        settings = src.settings().with_sets(sets)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"--set: {exc}") from None
    t_start = time.perf_counter()
    run = Run.create(out, scenario.to_json_dict(), settings.to_json_dict())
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

    timed("calibrate", calibrate_run, run.root, settings.calibrate)
    timed("table", stage_table, run)  # the trials' table model, with the perceive settings
    timed("handeye", handeye_run, str(run.root), handeye_config(run))
    timed("workspace", stage_workspace, run)
    timed("perceive", perceive_run, str(run.root), settings.perceive)
    t0 = time.perf_counter()
    if execute:
        rows = _resimulate_trials(src, run, damaged, settings)
    else:
        rows = _replan_trials(src, run, damaged, settings, figures)
    timings["trials"] = time.perf_counter() - t0
    if rows:
        write_summary(run, rows)
    diff = diff_runs(src, run)
    if any(src.path("clear").glob("attempt_*.mcap")):  # a clear run: its attempts re-planned, compared
        from edgegrasp.stages.clear import replan_clear

        t0 = time.perf_counter()
        clear = replan_clear(src.path("clear"), run)
        timings["clear"] = time.perf_counter() - t0
        atomic_write_text(run.path("clear_replan.json"), json.dumps(clear.attempts, indent=2) + "\n")
        changed = [a["attempt"] for a in clear.attempts if not (a["same_choice"] and a["same_plan"])]
        diff["clear"] = {"identical": clear.identical, "attempts": len(clear.attempts), "changed": changed}
    return ReplayReport(
        source=str(src.root),
        out=final_out,
        settings=sets,
        execute=execute,
        partial=bool(damaged),
        damaged={str(p.relative_to(src.root)): f"{n} messages recovered" for p, n in damaged.items()},
        trials=len(rows),
        seconds=timings | {"total": time.perf_counter() - t_start},
        diff=diff,
    )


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


def _source_result(path: Path) -> TrialResult | None:
    """The recorded trial's result (None: none, or one this edgegrasp cannot read)."""
    try:
        return TrialResult.from_row(json.loads(path.read_text()))
    except (OSError, ValueError):
        return None


def _trial_folders(src: Run, run: Run, damaged: dict[Path, int]):  # type: ignore[no-untyped-def]
    """(trial number, the replay's trial folder with the capture placed, the source's TrialResult or None)."""
    for trial_cap in sorted(src.root.glob("trials/trial_*/capture.mcap")):
        name = trial_cap.parent.name
        folder = run.path(f"trials/{name}")
        folder.mkdir(parents=True, exist_ok=True)
        _place(trial_cap, folder / "capture.mcap", damaged)
        res = trial_cap.parent / "result.json"
        yield int(name.split("_")[1]), folder, _source_result(res)


def _replan_trials(src: Run, run: Run, damaged: dict[Path, int], settings: RunSettings,
                   figures: bool) -> list[TrialResult]:  # fmt: skip
    """Perceive and plan every recorded trial frame again, without simulating: one PyBullet world for
    the whole replay (torso and table) serves the collision check, with each trial's objects as
    collision shapes at their recorded poses (no bodies) and the robot's joints at their recorded
    state (the ready pose, gripper open, in recordings without one). The truth is the recorded poses."""
    from edgegrasp.planning.world import scene_obstacles
    from edgegrasp.sim.cell import Cell
    from edgegrasp.sim.collision import arm_collision_world
    from edgegrasp.stages.trial import TrialInputs, TrialWorld, perceive_and_plan, write_joint_curves, write_overlay

    inp = TrialInputs.load(run)
    scenario, truth_errors = run.scenario(), run.truth_errors()
    results: list[TrialResult] = []
    with Cell(dataclasses.replace(scenario, objects=())) as cell:
        collision = arm_collision_world(cell, "right", settings.plan.collision_margin_m)
        for trial, folder, src_row in _trial_folders(src, run, damaged):
            t_trial = time.perf_counter()
            r = TrialResult(trial, scenario.seed, success=None, source_success=src_row.success if src_row else None)
            cap, why = _trial_frame(folder / "capture.mcap")
            if cap is None:
                results.append(r.failed("replay", why))
                continue
            X_WO = {o["name"]: np.array(o["X_WO"]) for o in cap.frame["objects"]}  # PyBullet's, at the frame
            placed, table = scene_obstacles(cap.scenario.objects, X_WO, cap.scenario.table, scenario.X_WB)
            if cap.joint_state is not None:
                cell.set_torso_joints(cap.joint_state["torso_joints"])
                q_start = np.array(cap.joint_state["q_rad"])
            else:
                cell.set_torso_joints(_ready_torso(cell, inp))
                q_start = inp.q_ready_rad
            r = dataclasses.replace(with_truth(r, truth_errors), n_objects=len(cap.scenario.objects))
            r, dets, plan = perceive_and_plan(inp, r, cap.rgb, cap.depth_m, truth_B(X_WO, scenario.X_WB),
                                              cap.scenario.objects, TrialWorld(collision, placed, table), q_start,
                                              settings)  # fmt: skip
            if figures:
                write_overlay(folder, cap.rgb, dets)
                if plan is not None and plan.ok:
                    write_joint_curves(folder, plan)
            r = dataclasses.replace(r, trial_s=time.perf_counter() - t_trial)  # read, perceive, plan, write
            atomic_write_text(folder / "result.json", json.dumps(r.to_row(), indent=2) + "\n")
            results.append(r)
    return results


def _ready_torso(cell, inp) -> dict[str, float]:  # type: ignore[no-untyped-def]
    """The torso as a trial starts it (PyBulletArm.reset): right arm ready, left arm at zero, fingers open."""
    out = {n: 0.0 for n in cell.joint_index if n.startswith("left_")}
    out |= {f"right_{n}": float(a) for n, a in zip(inp.arm.spec.joint_names, inp.q_ready_rad, strict=True)}
    half = inp.arm.spec.gripper.stroke_m / 2
    return out | {"right_finger_left_joint": half, "right_finger_right_joint": half}


def _resimulate_trials(src: Run, run: Run, damaged: dict[Path, int], settings: RunSettings) -> list[TrialResult]:
    """Every recorded trial frame perceived, planned and executed again in a PyBullet cell built from
    the trial's recorded scene."""
    from edgegrasp.stages.trial import execute_trial

    scenario, truth_errors = run.scenario(), run.truth_errors()
    results: list[TrialResult] = []
    for trial, folder, src_row in _trial_folders(src, run, damaged):
        t_trial = time.perf_counter()
        r = TrialResult(trial, scenario.seed, source_success=src_row.success if src_row else None)
        cap, why = _trial_frame(folder / "capture.mcap")
        if cap is None:
            results.append(r.failed("replay", why))
            continue
        r = dataclasses.replace(with_truth(r, truth_errors), n_objects=len(cap.scenario.objects))
        r = execute_trial(run, cap.scenario, settings, folder, r, frame=(cap.rgb, cap.depth_m), execute=True)
        r = dataclasses.replace(r, trial_s=time.perf_counter() - t_trial)
        atomic_write_text(folder / "result.json", json.dumps(r.to_row(), indent=2) + "\n")
        results.append(r)
    return results


# a change of at most this, relative to the values (at least 1), is floating-point rounding: the same
# code on another machine (its CPU's vector units: which SIMD kernels numpy and OpenCV dispatch to)
# gives results that differ in the last few bits (up to 1e-10 m and 3e-10 mm on the sample between two
# machines of the CI's kind); a discrete decision (target, candidate) that flipped is not rounding
ROUNDING_REL = 1e-9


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
        elif both.any():  # another CPU's SIMD kernels (numpy, OpenCV) round differently in the last bits
            scale = max(1.0, float(np.max(np.abs(x[both]))), float(np.max(np.abs(y[both]))))
            entry["rounding"] = bool(entry["max_abs_change"] <= ROUNDING_REL * scale)
    out[name] = entry


def diff_runs(a: Run, b: Run) -> dict:
    """Per stage, the numbers of run b against run a: changed or not, and the largest change."""
    import pyarrow.parquet as pq

    rep: dict[str, dict] = {}

    def js(run: Run, rel: str) -> dict | None:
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
        d["within_rounding"] = all(not v["changed"] or v.get("rounding", False) for v in flat)
    return rep
