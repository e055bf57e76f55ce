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
from pathlib import Path

import cv2
import numpy as np

from edgegrasp.atomic import atomic_write_bytes, atomic_write_text, output_dir
from edgegrasp.frames import inv_X, project_points
from edgegrasp.perception.pose import Detection, locate
from edgegrasp.perception.segment import SegmentConfig, segment, table_model
from edgegrasp.recording import tables
from edgegrasp.recording.layout import RunDir
from edgegrasp.recording.mcap_io import Recorder, pose_msg, read_topics, timestamp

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


def perceive_run(run_dir: str, cfg: SegmentConfig | None = None, debug_images: bool = False) -> dict:
    """Run perception on every scene frame of a run; returns the truth-error summary."""
    from edgegrasp.stages.run import Run

    run = Run.open(run_dir)
    scenario = run.scenario()
    intr = run.intrinsics()
    X_BC = run.handeye().X_BC
    frames = scene_frames(run)
    if not frames:
        raise ValueError(f"{run_dir}: capture.mcap holds no scene frames")
    cfg = cfg or run.settings().perceive
    table = table_model(frames[0][1], frames[0][2], intr, cfg)
    X_CB = inv_X(X_BC)

    def project(p_B: np.ndarray) -> np.ndarray:
        p_C = X_CB[:3, :3] @ p_B + X_CB[:3, 3]
        return project_points(p_C.reshape(1, 3), np.eye(4), intr.K, intr.dist).reshape(2)

    rows: dict[str, list] = {k: [] for k in (
        "frame", "object", "u_px", "v_px", "area_px", "x_B_m", "y_B_m", "z_B_m", "yaw_rad", "tilt_rad",
        "length_m", "width_m", "height_m", "round", "confidence", "flags")}  # fmt: skip
    errors: list[float] = []
    n_true = n_found = 0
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
                dets = locate(seg, intr, X_BC, cfg=cfg)
                for i, d in enumerate(dets):
                    for k, v in zip(rows, (fi, i, d.centroid_px[0], d.centroid_px[1], d.area_px, *d.p_BO_m,
                                           d.yaw_rad, d.tilt_rad, *d.size_m, d.round, d.confidence,
                                           "; ".join(d.flags)), strict=True):  # fmt: skip
                        rows[k].append(v.item() if isinstance(v, np.generic) else v)
                    rec.pose_in_frame(f"/perception/object_{i}", d.X_BO, BASE_FRAME, t)
                rec.annotations("/perception/annotations", _annotations(t, dets, project), t)  # type: ignore[arg-type]
                rec.scene("/perception/objects", _entities(t, dets), t)
                _, png = cv2.imencode(".png", overlay(rgb, dets))
                atomic_write_bytes(tmp / f"overlay_{fi:04d}.png", png.tobytes())
                if debug_images:
                    for name, im in seg.debug.items():
                        im_bgr = cv2.cvtColor(im, cv2.COLOR_RGB2BGR) if im.ndim == 3 else im
                        png_d = cv2.imencode(".png", im_bgr)[1].tobytes()
                        atomic_write_bytes(tmp / "debug" / f"{fi:04d}_{name}.png", png_d)
                X_BW = inv_X(scenario.X_WB)
                for o in record.get("objects", []):
                    p_true = (X_BW @ np.array(o["X_WO"]))[:3, 3]
                    n_true += 1
                    err = min((float(np.linalg.norm(d.p_BO_m - p_true)) for d in dets), default=math.inf)
                    if err < 0.02:
                        n_found += 1
                        errors.append(err)
        t_units = {"u_px": "px", "v_px": "px", "area_px": "px^2", "x_B_m": "m", "y_B_m": "m", "z_B_m": "m",
                   "yaw_rad": "rad", "tilt_rad": "rad", "length_m": "m", "width_m": "m", "height_m": "m"}  # fmt: skip
        tables.write(tmp / "detections.parquet", tables.table(rows, t_units, {"frame_B": BASE_FRAME}))
        summary = {
            "frames": len(frames),
            "detections": len(rows["frame"]),
            "true_objects": n_true,
            "recall": n_found / n_true if n_true else None,
            "position_error_median_m": float(np.median(errors)) if errors else None,
            "position_error_max_m": float(np.max(errors)) if errors else None,
        }
        atomic_write_text(tmp / "truth_errors.json", json.dumps(summary, indent=2) + "\n")
    run.register("perception", sorted(p for p in Path(out).rglob("*") if p.is_file()))
    return summary
