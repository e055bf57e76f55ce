"""The calibrate-camera stage over a folder of images: detection, calibration, and its report files.

Writes (atomically, into a temporary sibling folder renamed at the end): ``intrinsics.json``,
``intrinsics_opencv.yaml`` (cv2.FileStorage), ``camera_info.yaml`` (ROS), ``corners/<image>.png`` with
the detected corners drawn (green: used; red: rejected), ``reprojection_errors.png`` (per-view RMS and
the residual scatter) and ``views.parquet`` (one row per image: used, reason, corners, rms_px).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from edgegrasp.atomic import atomic_write_bytes, atomic_write_png
from edgegrasp.camera.board import BoardSpec, detect
from edgegrasp.camera.calibration import CalibrationConfig, CameraIntrinsics, View, calibrate

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


def list_images(folder: Path) -> list[Path]:
    """Image files in a folder, sorted by name; ValueError if the folder is missing or holds none."""
    folder = Path(folder)
    if not folder.is_dir():
        raise ValueError(f"image folder {folder} does not exist")
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file())
    if not files:
        raise ValueError(f"no images ({', '.join(IMAGE_SUFFIXES)}) in {folder}")
    return files


def detect_folder(
    files: list[Path], board: BoardSpec, subpix_half_window_px: int = 5
) -> tuple[list[View], list[tuple[str, str]], tuple[int, int], dict[str, np.ndarray]]:
    """Detect the board in every image: (views, rejected (name, reason), image size, grey images).
    The image size is the most common one (ties: the larger); images of another size are rejected
    with a reason that names it, not the first image's."""
    from collections import Counter

    rejected: list[tuple[str, str]] = []
    read: dict[str, np.ndarray] = {}
    for f in files:
        img = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)
        if img is None:
            rejected.append((f.name, "unreadable image"))
        else:
            read[f.name] = img
    if not read:
        raise ValueError(f"none of the {len(files)} images could be read")
    sizes = Counter((g.shape[1], g.shape[0]) for g in read.values())
    size, count = max(sizes.items(), key=lambda kv: (kv[1], kv[0]))
    views: list[View] = []
    greys: dict[str, np.ndarray] = {}
    for name, img in read.items():
        this = (img.shape[1], img.shape[0])
        if this != size:
            rejected.append((name, f"image size {this} differs from the most common size {size} ({count} images)"))
            continue
        greys[name] = img
        det = detect(img, board, subpix_half_window_px)
        if det is None:
            rejected.append((name, "board not found"))
            continue
        views.append(View(name, det))
    if not views:
        raise ValueError(f"board {board} found in none of the {len(files)} images")
    return views, rejected, size, greys


def _png(img: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise OSError("PNG encoding failed")
    return buf.tobytes()


def _residuals(intr: CameraIntrinsics, views: list[View], board: BoardSpec) -> dict[str, np.ndarray]:
    """Per-view reprojection residuals (m, 2) px, from a PnP pose with the calibrated intrinsics."""
    out = {}
    for v in views:
        obj = v.detection.object_points(board).astype(np.float64)
        ok, rvec, tvec = cv2.solvePnP(obj, v.detection.corners_px.astype(np.float64), intr.K, intr.dist)
        if ok:
            proj, _ = cv2.projectPoints(obj, rvec, tvec, intr.K, intr.dist)
            out[v.name] = proj.reshape(-1, 2) - v.detection.corners_px
    return out


def write_report(
    intr: CameraIntrinsics, views: list[View], board: BoardSpec, greys: dict[str, np.ndarray], folder: Path
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    intr.write_json(folder / "intrinsics.json")
    intr.write_opencv_yaml(folder / "intrinsics_opencv.yaml")
    intr.write_ros_yaml(folder / "camera_info.yaml")
    used = set(intr.views_used)
    (folder / "corners").mkdir(exist_ok=True)
    for v in views:
        img = cv2.cvtColor(greys[v.name], cv2.COLOR_GRAY2BGR)
        colour = (0, 200, 0) if v.name in used else (0, 0, 255)
        for x, y in v.detection.corners_px:
            cv2.circle(img, (round(float(x)), round(float(y))), 3, colour, 1, cv2.LINE_AA)
        if board.kind == "chessboard" and len(v.detection.ids) == board.n_corners:
            cv2.drawChessboardCorners(img, (board.cols, board.rows), v.detection.corners_px.reshape(-1, 1, 2), True)
        atomic_write_bytes(folder / "corners" / f"{Path(v.name).stem}.png", _png(img))
    res = _residuals(intr, [v for v in views if v.name in used], board)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(12, 4.5))
    names = list(intr.per_view_rms_px)
    a1.bar(range(len(names)), [intr.per_view_rms_px[n] for n in names], color="tab:blue")
    a1.axhline(intr.rms_px, color="k", ls="--", label=f"overall RMS {intr.rms_px:.3f} px")
    a1.set_xticks(range(len(names)), names, rotation=60, fontsize=7)
    a1.set_ylabel("view RMS (px)")
    a1.legend()
    for n, r in res.items():
        a2.scatter(r[:, 0], r[:, 1], s=4, label=n)
    a2.set_aspect("equal")
    a2.set_xlabel("residual x (px)")
    a2.set_ylabel("residual y (px)")
    a2.set_title("reprojection residuals")
    a2.grid(alpha=0.3)
    fig.tight_layout()
    atomic_write_png(folder / "reprojection_errors.png", fig)
    rejected = dict(intr.views_rejected)
    names_all = sorted({*greys, *rejected})
    table = pa.table(
        {
            "image": names_all,
            "used": [n in used for n in names_all],
            "reason": [rejected.get(n, "") for n in names_all],
            "corners": [next((len(v.detection.ids) for v in views if v.name == n), 0) for n in names_all],
            "rms_px": [intr.per_view_rms_px.get(n, float("nan")) for n in names_all],
        }
    )
    table = table.cast(pa.schema([f.with_metadata({"unit": "px"}) if f.name == "rms_px" else f for f in table.schema]))
    pq.write_table(table, folder / "views.parquet", compression="zstd")


def calibrate_images(
    images: Path,
    board: BoardSpec,
    out: Path | None,
    config: CalibrationConfig | None = None,
    subpix_half_window_px: int = 5,
) -> CameraIntrinsics:
    """The whole stage: detect, calibrate, and (when ``out`` is given) write the report folder. An
    ``out`` that is not an earlier calibrate-camera output, or that is or holds the images folder, is
    refused before any work (edgegrasp.safety)."""
    from edgegrasp.safety import check_output, output_folder

    if out is not None:
        check_output(out, "calibrate-camera", [images])
    files = list_images(Path(images))
    views, rejected, size, greys = detect_folder(files, board, subpix_half_window_px)
    intr = calibrate(views, board, size, config, rejected)
    if out is not None:
        with output_folder(out, "calibrate-camera", [images]) as tmp:
            write_report(intr, views, board, greys, tmp)
    return intr
