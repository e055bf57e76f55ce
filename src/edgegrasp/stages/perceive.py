"""The perceive stage on a run: the scene frames of capture.mcap -> objects in the base frame.

Reads the calibrate stage's intrinsics and the hand-eye stage's X_BC (never the truth), estimates the
table once from the first scene frame (a fixed camera), then segments and locates every scene frame.
Writes ``perception/``: detections.parquet (one row per detection), perception.mcap (ImageAnnotations
over /camera/image: contours, centroids, yaw axes; SceneUpdate boxes in right_base; a PoseInFrame per
object; /tf right_base -> camera_estimated), overlay_NNNN.png per frame, truth_errors.json (matched
against the recorded ground truth), and with ``debug_images`` every intermediate mask under debug/.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from edgegrasp.atomic import atomic_write_bytes, atomic_write_text, output_dir
from edgegrasp.camera.calibration import CameraIntrinsics
from edgegrasp.frames import inv_X, project_points
from edgegrasp.perception.pose import Detection, locate
from edgegrasp.perception.segment import SegmentConfig, segment, table_model
from edgegrasp.recording import tables
from edgegrasp.recording.layout import RunDir
from edgegrasp.recording.mcap_io import Recorder, pose_msg, read_topics, timestamp
from edgegrasp.records import to_json, to_row

BASE_FRAME = "right_base"
CAMERA_FRAME = "camera_estimated"


def scene_frames(run: RunDir) -> list[tuple[int, np.ndarray, np.ndarray, dict]]:
    """[(t_ns, rgb (H, W, 3) uint8, depth (H, W) float32 m, frame record)] of the run's scene frames."""
    return scene_frames_in(run.path("capture.mcap"))


def scene_frames_in(path: Path) -> list[tuple[int, np.ndarray, np.ndarray, dict]]:
    """The scene frames of one capture MCAP (a run's, or a trial's)."""
    frames: dict[int, dict] = {}
    for topic, t, msg in read_topics(path, ["/camera/image", "/camera/depth", "/capture/frame"])[0]:
        frames.setdefault(t, {})[topic] = msg
    out = []
    for t in sorted(frames):
        f = frames[t]
        if f.get("/capture/frame", {}).get("kind") != "scene" or "/camera/image" not in f or "/camera/depth" not in f:
            continue
        out.append((t, f["/camera/image"], f["/camera/depth"], f["/capture/frame"]))
    return out


def overlay(rgb: np.ndarray, dets: list[Detection]) -> np.ndarray:
    """The frame with each detection's contour (green, or orange when flagged), centroid and yaw arrow."""
    img = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    for i, d in enumerate(dets):
        colour = (0, 200, 0) if d.graspable else (0, 140, 255)
        pts = np.round(d.contour_px * 4).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(img, [pts], True, colour, 1, cv2.LINE_AA, shift=2)
        cx, cy = d.centroid_px
        cv2.circle(img, (round(cx), round(cy)), 3, (0, 0, 255), -1)
        cv2.putText(img, str(i), (round(cx) + 5, round(cy) - 5), cv2.FONT_HERSHEY_SIMPLEX, 0.45, colour, 1)
    return img


def _annotations(t_ns: int, dets: list[Detection], project) -> object:  # type: ignore[no-untyped-def]
    from foxglove import messages as fm

    ts = timestamp(t_ns)
    points, texts = [], []
    for i, d in enumerate(dets):
        c = fm.Color(r=0.1, g=0.9, b=0.1, a=1) if d.graspable else fm.Color(r=1.0, g=0.55, b=0.0, a=1)
        outline = [fm.Point2(x=float(x) + 0.5, y=float(y) + 0.5) for x, y in d.contour_px]  # Foxglove: corner origin
        points.append(fm.PointsAnnotation(timestamp=ts, type=fm.PointsAnnotationType.LineLoop, points=outline,
                                          outline_color=c, thickness=1.5))  # fmt: skip
        axis_B = np.array([math.cos(d.yaw_rad), math.sin(d.yaw_rad), 0.0]) * 0.03
        a, b = project(d.p_BO_m), project(d.p_BO_m + axis_B)
        points.append(fm.PointsAnnotation(timestamp=ts, type=fm.PointsAnnotationType.LineList,
                                          points=[fm.Point2(x=a[0] + 0.5, y=a[1] + 0.5),
                                                  fm.Point2(x=b[0] + 0.5, y=b[1] + 0.5)],
                                          outline_color=fm.Color(r=1, g=0.1, b=0.1, a=1), thickness=2.0))  # fmt: skip
        cx, cy = d.centroid_px
        label = f"{i}: {d.p_BO_m[0]:.3f} {d.p_BO_m[1]:.3f} {d.p_BO_m[2]:.3f} m"
        label += f" ({d.flags[0]})" if d.flags else ""
        back = fm.Color(r=0, g=0, b=0, a=0.5)
        texts.append(fm.TextAnnotation(timestamp=ts, position=fm.Point2(x=cx + 8, y=cy - 8), text=label,
                                       font_size=12.0, text_color=c, background_color=back))  # fmt: skip
    return fm.ImageAnnotations(points=points, texts=texts)


def _entities(t_ns: int, dets: list[Detection]) -> list:  # type: ignore[type-arg]
    from foxglove import messages as fm

    ts = timestamp(t_ns)
    out = []
    for i, d in enumerate(dets):
        c = fm.Color(r=0.1, g=0.9, b=0.1, a=0.6) if d.graspable else fm.Color(r=1.0, g=0.55, b=0.0, a=0.6)
        size = fm.Vector3(x=d.size_m[0], y=d.size_m[1], z=d.size_m[2])
        out.append(fm.SceneEntity(timestamp=ts, frame_id=BASE_FRAME, id=f"detection_{i}",
                                  cubes=[fm.CubePrimitive(pose=pose_msg(d.X_BO), size=size, color=c)]))  # fmt: skip
    return out


@dataclass(frozen=True)
class DetectionRow:
    """One detection of perception/detections.parquet: pixel centroid, area, p_BO, yaw, tilt, size."""

    frame: int
    object: int
    u_px: float = field(metadata={"unit": "px"})
    v_px: float = field(metadata={"unit": "px"})
    area_px: int = field(metadata={"unit": "px^2"})
    x_B_m: float = field(metadata={"unit": "m"})
    y_B_m: float = field(metadata={"unit": "m"})
    z_B_m: float = field(metadata={"unit": "m"})
    yaw_rad: float = field(metadata={"unit": "rad"})
    tilt_rad: float = field(metadata={"unit": "rad"})
    length_m: float = field(metadata={"unit": "m"})
    width_m: float = field(metadata={"unit": "m"})
    height_m: float = field(metadata={"unit": "m"})
    round: bool
    confidence: float
    flags: str  # "; "-joined reasons not to trust it (empty: none)
    route: str = "depth"  # how it was located (perception/pose.py: depth, outline+depth, outline)
    position_std_m: float = field(default=math.nan, metadata={"unit": "m"})  # the route's 1-sigma, calibration aside
    irregular: bool = False  # not a prism: centre, yaw and size from its footprint (perception/pose.py)
    notes: str = ""  # "; "-joined: reported, no reason to refuse (a tilted top)
    outline_x_B_m: tuple[float, ...] = field(default=(), metadata={"unit": "m"})  # seen from above (polygon in B)
    outline_y_B_m: tuple[float, ...] = field(default=(), metadata={"unit": "m"})

    @staticmethod
    def of(frame: int, i: int, d: Detection) -> DetectionRow:
        (u, v), (x, y, z), (ln, w, h) = d.centroid_px, d.p_BO_m.tolist(), d.size_m
        return DetectionRow(frame, i, float(u), float(v), int(d.area_px), x, y, z, float(d.yaw_rad),
                            float(d.tilt_rad), float(ln), float(w), float(h), bool(d.round), float(d.confidence),
                            "; ".join(d.flags), d.route, float(d.position_std_m), bool(d.irregular),
                            "; ".join(d.notes), *d.outline_columns())  # fmt: skip


@dataclass(frozen=True)
class PerceptionSummary:
    """perception/truth_errors.json: detections of every scene frame against the recorded truth (a true
    object is found when a detection lies within MATCH_M of its centre)."""

    frames: int
    detections: int
    true_objects: int
    recall: float | None  # None: no true object
    position_error_median_m: float | None = field(default=None, metadata={"unit": "m"})
    position_error_max_m: float | None = field(default=None, metadata={"unit": "m"})

    def to_json_dict(self) -> dict:
        return to_json(self)


MATCH_M = 0.02


def _truth_errors(dets: list[Detection], record: dict, X_BW: np.ndarray) -> tuple[int, list[float]]:
    """(true objects in the frame's record, position errors (m) of those found within MATCH_M)."""
    errors = []
    objects = record.get("objects", [])
    for o in objects:
        p_true = (X_BW @ np.array(o["X_WO"]))[:3, 3]
        err = min((float(np.linalg.norm(d.p_BO_m - p_true)) for d in dets), default=math.inf)
        if err < MATCH_M:
            errors.append(err)
    return len(objects), errors


def perceive_run(run_dir: str, cfg: SegmentConfig | None = None, debug_images: bool = False) -> PerceptionSummary:
    """Run perception on every scene frame of a run (settings: cfg, default the run's recorded ones)
    into perception/ (perception.mcap, detections.parquet, overlays, truth_errors.json)."""
    from edgegrasp.stages.run import Run

    run = Run.open(run_dir)
    handeye = run.handeye()
    intr, X_BC = run.intrinsics(), handeye.X_BC
    frames = scene_frames(run)
    if not frames:
        raise ValueError(f"{run_dir}: capture.mcap holds no scene frames")
    cfg = cfg or run.settings().perceive
    table = table_model(frames[0][1], frames[0][2], intr, cfg)
    X_CB, X_BW = inv_X(X_BC), inv_X(run.scenario().X_WB)

    project = projector(intr, X_CB)

    rows: list[DetectionRow] = []
    errors: list[float] = []
    n_true = 0
    out = run.path("perception")
    with output_dir(out) as tmp:
        with Recorder(tmp / "perception.mcap") as rec:
            rec.transform(BASE_FRAME, CAMERA_FRAME, X_BC, frames[0][0])
            for fi, (t, rgb, depth, record) in enumerate(frames):
                try:
                    seg = segment(rgb, depth, intr, table, cfg, debug=debug_images)
                except ValueError as e:  # a bad frame is flagged and skipped, never a crash
                    rec.record("/perception/skipped", {"frame": fi, "reason": str(e)}, t)
                    continue
                dets = locate(seg, intr, X_BC, cfg=cfg, X_BC_std=handeye.X_BC_std)
                rows += [DetectionRow.of(fi, i, d) for i, d in enumerate(dets)]
                record_detections(rec, t, dets, project)
                _write_images(tmp, fi, rgb, dets, seg.debug if debug_images else {})
                n, errs = _truth_errors(dets, record, X_BW)
                n_true, errors = n_true + n, errors + errs
        table_d = tables.records_table(DetectionRow, [to_row(r) for r in rows], {"frame_B": BASE_FRAME})
        tables.write(tmp / "detections.parquet", table_d)
        summary = PerceptionSummary(
            len(frames), len(rows), n_true, len(errors) / n_true if n_true else None,
            float(np.median(errors)) if errors else None, float(np.max(errors)) if errors else None,
        )  # fmt: skip
        atomic_write_text(tmp / "truth_errors.json", json.dumps(summary.to_json_dict(), indent=2) + "\n")
    run.register("perception", sorted(p for p in Path(out).rglob("*") if p.is_file()))
    return summary


def projector(intr: CameraIntrinsics, X_CB: np.ndarray):  # type: ignore[no-untyped-def]
    """p_B (3,) m -> its pixel (2,) through the camera at X_CB with its distortion."""

    def project(p_B: np.ndarray) -> np.ndarray:
        p_C = X_CB[:3, :3] @ p_B + X_CB[:3, 3]
        return project_points(p_C.reshape(1, 3), np.eye(4), intr.K, intr.dist).reshape(2)

    return project


def record_detections(rec: Recorder, t: int, dets: list[Detection], project) -> None:  # type: ignore[no-untyped-def]
    """One frame's detections into a recording: a pose per object, image annotations (the contours on the
    camera image), scene boxes in B."""
    for i, d in enumerate(dets):
        rec.pose_in_frame(f"/perception/object_{i}", d.X_BO, BASE_FRAME, t)
    rec.annotations("/perception/annotations", _annotations(t, dets, project), t)  # type: ignore[arg-type]
    rec.scene("/perception/objects", _entities(t, dets), t)


def _write_images(folder: Path, fi: int, rgb: np.ndarray, dets: list[Detection], debug: dict[str, np.ndarray]) -> None:
    """overlay_NNNN.png (contours and poses drawn) and, when given, the debug images of the steps."""
    _, png = cv2.imencode(".png", overlay(rgb, dets))
    atomic_write_bytes(folder / f"overlay_{fi:04d}.png", png.tobytes())
    for name, im in debug.items():
        im_bgr = cv2.cvtColor(im, cv2.COLOR_RGB2BGR) if im.ndim == 3 else im
        atomic_write_bytes(folder / "debug" / f"{fi:04d}_{name}.png", cv2.imencode(".png", im_bgr)[1].tobytes())
