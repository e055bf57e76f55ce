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


def _source_recordings(src: RunDir) -> tuple[list[Path], bool]:
    """The recordings to replay and whether any was truncated (then its readable prefix is used)."""
    from edgegrasp.recording.mcap_io import recover, summary_counts

    needed = [src.path("capture.mcap"), src.path("handeye_capture.mcap")]
    for p in needed:
        if not p.is_file():
            raise ValueError(f"{src.root}: {p.name} is missing; nothing to replay")
    partial = False
    for p in [*needed, *sorted(src.root.glob("trials/trial_*/capture.mcap"))]:
        try:
            summary_counts(p)
        except Exception:  # any unreadable summary means a damaged file
            msgs, _ = recover(p)
            if not msgs:
                raise ValueError(f"{p}: not a readable MCAP recording (nothing recoverable)") from None
            partial = True
    return needed, partial


def replay(
    src_dir: str | Path, out: str | Path, sets: dict[str, dict[str, Any]] | None = None, execute: bool = False
) -> dict:
    """Replay src_dir into out (a new run directory); returns the report (also out/replay.json)."""
    from edgegrasp.stages.calibrate import calibrate_run
    from edgegrasp.stages.handeye import handeye_run
    from edgegrasp.stages.online import OnlineConfig, _execute_trial, stage_table, write_summary
    from edgegrasp.stages.perceive import perceive_run, scene_frames_in

    sets = sets or {}
    src = RunDir.open(src_dir)
    if Path(out).resolve() == src.root.resolve():
        raise ValueError("--out must differ from the run being replayed")
    inputs, partial = _source_recordings(src)
    scenario = Scenario.from_json_dict(src.info["scenario"])
    t_start = time.perf_counter()
    if Path(out).exists():
        shutil.rmtree(out)
    run = RunDir.create(out, scenario.to_json_dict())
    for p in inputs:
        shutil.copyfile(p, run.path(p.name))
    run.register("capture", [run.path("capture.mcap")])
    run.register("handeye_capture", [run.path("handeye_capture.mcap")])
    timings: dict[str, float] = {}

    def timed(name: str, fn, *a, **k):  # type: ignore[no-untyped-def]
        t0 = time.perf_counter()
        r = fn(*a, **k)
        timings[name] = time.perf_counter() - t0
        return r

    timed("calibrate", calibrate_run, run.root, _config("calibrate", sets))
    timed("table", stage_table, run)
    from edgegrasp.camera.calibration import CameraIntrinsics

    intr = CameraIntrinsics.read(run.path("calibration/intrinsics.json"))
    timed("handeye", handeye_run, str(run.root), _config("handeye", sets, setup="eye-to-hand",
                                                          intrinsics_std=intr.pinhole_std()))  # fmt: skip
    from edgegrasp.stages.online import stage_workspace

    timed("workspace", stage_workspace, run, OnlineConfig().workspace_samples)
    seg_cfg = _config("perceive", sets)
    timed("perceive", perceive_run, str(run.root), seg_cfg)
    plan_cfg = _config("plan", sets)
    rows = []
    t0 = time.perf_counter()
    for trial_cap in sorted(src.root.glob("trials/trial_*/capture.mcap")):
        name = trial_cap.parent.name
        folder = run.path(f"trials/{name}")
        folder.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(trial_cap, folder / "capture.mcap")
        src_row = json.loads((trial_cap.parent / "result.json").read_text()) if (
            trial_cap.parent / "result.json").is_file() else {}  # fmt: skip
        frames = scene_frames_in(folder / "capture.mcap")
        if not frames:
            rows.append({"trial": name, "failure_stage": "replay", "reason": "no frame in the trial's capture"})
            continue
        from edgegrasp.recording.mcap_io import read_messages

        sc_t = next(
            Scenario.from_json_dict(m)  # type: ignore[arg-type]
            for _, _, _, m in read_messages(folder / "capture.mcap", ["/meta/scenario"])
        )
        _, rgb, depth, _ = frames[0]
        row = {"trial": int(name.split("_")[1])} | _execute_trial(
            run, sc_t, OnlineConfig(), folder, frame=(rgb, depth), execute=execute, seg_cfg=seg_cfg, plan_cfg=plan_cfg
        )
        if not execute:
            row["success"] = None  # not executed: only the plan is compared
        row["source_success"] = src_row.get("success")
        atomic_write_text(folder / "result.json", json.dumps(row, indent=2) + "\n")
        rows.append(row)
    timings["trials"] = time.perf_counter() - t0
    if rows:
        write_summary(run, rows)
    report = {
        "source": str(src.root),
        "out": str(run.root),
        "settings": sets,
        "execute": execute,
        "partial": partial,
        "trials": len(rows),
        "seconds": timings | {"total": time.perf_counter() - t_start},
        "diff": diff_runs(src, run),
    }
    atomic_write_text(run.path("replay.json"), json.dumps(report, indent=2, default=str) + "\n")
    return report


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
