"""The calibrate stage on a run directory: board views from capture.mcap -> intrinsics, with the error
against the simulator's ground truth when the run has one.

Writes ``calibration/`` (intrinsics.json, intrinsics_opencv.yaml, camera_info.yaml, views.parquet,
corners/*.png, reprojection_errors.png, truth_errors.json) and registers it in meta/info.json.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from edgegrasp.atomic import atomic_write_text, output_dir
from edgegrasp.camera.board import BoardSpec, detect
from edgegrasp.camera.calibration import (
    CalibrationConfig,
    CameraIntrinsics,
    View,
    calibrate,
    mean_distortion_difference_px,
)
from edgegrasp.camera.images import write_report
from edgegrasp.recording.layout import RunDir
from edgegrasp.recording.mcap_io import Recorder, read_topics, timestamp
from edgegrasp.scenario import Scenario


def calibration_frames(run: RunDir) -> dict[str, tuple[int, np.ndarray]]:
    """{view name: (log time ns, grey image)} of the calibration frames in the run's capture.mcap."""
    return _calibration_frames(run)[0]


def _calibration_frames(run: RunDir) -> tuple[dict[str, tuple[int, np.ndarray]], bool]:
    kinds: dict[int, str | None] = {}
    images: dict[int, np.ndarray] = {}
    msgs, complete = read_topics(run.path("capture.mcap"), ["/capture/frame", "/camera/image"])
    for topic, t_ns, msg in msgs:
        if topic == "/capture/frame":
            kinds[t_ns] = msg.get("kind") if isinstance(msg, dict) else None
        elif isinstance(msg, np.ndarray) and msg.ndim == 3:
            images[t_ns] = cv2.cvtColor(msg, cv2.COLOR_RGB2GRAY)
    frames = {f"frame_{i:04d}": (t, images[t]) for i, t in enumerate(sorted(images)) if kinds.get(t) == "calibration"}
    return frames, complete


def calibration_images(run: RunDir) -> dict[str, np.ndarray]:
    """{view name: grey image} of the calibration frames."""
    return {name: g for name, (_, g) in calibration_frames(run).items()}


def write_overlays(path: Path, intr: CameraIntrinsics, views: list[View], times: dict[str, int]) -> Path:
    """ImageAnnotations on /camera/annotations at each view's capture time: detected corners (green
    used, red rejected); open beside capture.mcap in Foxglove to see them over /camera/image."""
    from foxglove import messages as fm

    used = set(intr.views_used)
    with Recorder(path) as rec:
        for v in views:
            t = times[v.name]
            c = fm.Color(r=0.1, g=0.9, b=0.1, a=1) if v.name in used else fm.Color(r=1, g=0.1, b=0.1, a=1)
            pts = [
                fm.Point2(x=float(x) + 0.5, y=float(y) + 0.5) for x, y in v.detection.corners_px
            ]  # Foxglove: corner origin
            ann = fm.PointsAnnotation(timestamp=timestamp(t), type=fm.PointsAnnotationType.Points, points=pts,
                                      outline_color=c, thickness=4.0)  # fmt: skip
            rec.annotations("/camera/annotations", fm.ImageAnnotations(points=[ann]), t)
        return rec.close()


def truth_errors(intr: CameraIntrinsics, scenario: Scenario) -> dict[str, float]:
    """The calibration's error against the simulated camera."""
    cam = scenario.camera
    truth = CameraIntrinsics(cam.K, np.array(cam.dist), cam.size_px)
    return {
        "fx_rel": float(intr.K[0, 0] / cam.fx_px - 1),
        "fy_rel": float(intr.K[1, 1] / cam.fy_px - 1),
        "cx_px": float(intr.K[0, 2] - cam.cx_px),
        "cy_px": float(intr.K[1, 2] - cam.cy_px),
        "distortion_mean_px": mean_distortion_difference_px(intr, truth),
    }


def calibrate_run(
    run_dir: str | Path, config: CalibrationConfig | None = None, subpix_half_window_px: int = 5
) -> tuple[CameraIntrinsics, dict]:
    """Calibrate the camera of a run; returns the intrinsics and the truth errors (empty without truth)."""
    run = RunDir.open(run_dir)
    scenario = Scenario.from_json_dict(run.info["scenario"])
    board = BoardSpec.parse(scenario.board)
    frames, complete = _calibration_frames(run)
    damage = "" if complete else " (capture.mcap is damaged: only its intact part was read)"
    greys = {name: g for name, (_, g) in frames.items()}
    if not greys:
        raise ValueError(f"{run_dir}: capture.mcap holds no calibration frames{damage}")
    views, rejected = [], []
    for name, g in greys.items():
        det = detect(g, board, subpix_half_window_px)
        if det is None:
            rejected.append((name, "board not found"))
        else:
            views.append(View(name, det))
    size = (greys[next(iter(greys))].shape[1], greys[next(iter(greys))].shape[0])
    try:
        intr = calibrate(views, board, size, config, rejected)
    except ValueError as exc:
        raise ValueError(f"{exc}{damage}") from None
    errors = truth_errors(intr, scenario)
    out = run.path("calibration")
    with output_dir(out) as tmp:
        write_report(intr, views, board, greys, tmp)
        atomic_write_text(tmp / "truth_errors.json", json.dumps(errors, indent=2) + "\n")
        write_overlays(tmp / "overlays.mcap", intr, views, {name: t for name, (t, _) in frames.items()})
    run.register("calibrate", sorted(p for p in out.rglob("*") if p.is_file()))
    return intr, errors
