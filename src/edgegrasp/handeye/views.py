"""Hand-eye views from images and robot poses: detection, PnP, corner-order flips, input checks.

poses.csv: ``image,x_m,y_m,z_m,qx,qy,qz,qw`` = the gripper (flange) pose X_BG in the robot base for
that image, metres and a unit quaternion (x, y, z, w).
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import cv2
import numpy as np

from edgegrasp.camera.board import BoardSpec, detect
from edgegrasp.camera.calibration import CameraIntrinsics
from edgegrasp.frames import X_from_rvec_tvec, inv_X, make_X, quat_xyzw_to_R, rotation_angle_rad
from edgegrasp.handeye.solve import HandEyeView, Setup

POSE_COLUMNS = ["image", "x_m", "y_m", "z_m", "qx", "qy", "qz", "qw"]


def read_poses(path: str | Path) -> dict[str, np.ndarray]:
    """{image name: X_BG} from poses.csv; ValueError naming the first problem."""
    try:
        with open(path, newline="", encoding="utf-8") as f:
            rows = list(csv.DictReader(f))
    except OSError as exc:
        raise ValueError(f"cannot read poses {path}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise ValueError(f"poses file {path} is not a UTF-8 CSV (image,x_m,y_m,z_m,qx,qy,qz,qw)") from None
    except csv.Error as exc:
        raise ValueError(f"poses file {path} is not a readable CSV: {exc}") from None
    if not rows or list(rows[0].keys()) != POSE_COLUMNS:
        raise ValueError(f"poses file {path} needs the header {','.join(POSE_COLUMNS)}")
    out: dict[str, np.ndarray] = {}
    for n, r in enumerate(rows, start=2):
        try:
            vals = np.array([float(r[c]) for c in POSE_COLUMNS[1:]])
        except (TypeError, ValueError):
            raise ValueError(f"{path} line {n}: pose values must be numbers") from None
        if not np.all(np.isfinite(vals)):
            raise ValueError(f"{path} line {n}: pose contains NaN or inf")
        q = vals[3:]
        if abs(np.linalg.norm(q) - 1.0) > 1e-3:
            raise ValueError(f"{path} line {n}: quaternion norm {np.linalg.norm(q):.4f} is not 1 (not a rigid pose)")
        if r["image"] in out:
            raise ValueError(f"{path} line {n}: image {r['image']!r} appears twice")
        out[r["image"]] = make_X(quat_xyzw_to_R(q), vals[:3])
    return out


def write_poses(path: str | Path, poses: dict[str, np.ndarray]) -> Path:
    """poses.csv from {image: X_BG} (used by tests and by the simulator's exports)."""
    from edgegrasp.frames import R_to_quat_xyzw

    lines = [",".join(POSE_COLUMNS)]
    for name, X in poses.items():
        q = R_to_quat_xyzw(X[:3, :3])
        lines.append(",".join([name, *(repr(float(v)) for v in X[:3, 3]), *(repr(float(v)) for v in q)]))
    Path(path).write_text("\n".join(lines) + "\n")
    return Path(path)


def _pnp(obj: np.ndarray, img: np.ndarray, intr: CameraIntrinsics) -> np.ndarray | None:
    ok, rvec, tvec = cv2.solvePnP(
        obj.astype(np.float64), img.astype(np.float64), intr.K, intr.dist, flags=cv2.SOLVEPNP_ITERATIVE
    )
    if not ok:
        return None
    return X_from_rvec_tvec(rvec, tvec)  # object (board) points into the camera: X_CK


def _relative_angle(A: np.ndarray, B: np.ndarray) -> float:
    return rotation_angle_rad(A[:3, :3] @ B[:3, :3].T)


def fix_corner_order(
    views: list[HandEyeView], intr: CameraIntrinsics, board: BoardSpec, setup: Setup
) -> tuple[list[HandEyeView], list[tuple[str, str]]]:
    """A symmetric chessboard can be detected with its corner order reversed (a 180 degree turn of the
    board frame). The rotation angle of each relative camera motion must equal that of the robot's
    (A X = X B): choose, per view, the order that agrees with the first view's; report the fixes."""
    if board.kind != "chessboard" or len(views) < 2:
        return views, []
    robot = [v.X_BG if setup == "eye-in-hand" else inv_X(v.X_BG) for v in views]
    ref = views[0]
    out, notes = [ref], []
    for v, Xr in zip(views[1:], robot[1:], strict=True):
        want = _relative_angle(robot[0], Xr)
        flipped_X = _pnp(v.board_pts_m, v.corners_px[::-1], intr)
        if flipped_X is None:
            out.append(v)
            continue
        err_keep = abs(_relative_angle(ref.X_CK, v.X_CK) - want)
        err_flip = abs(_relative_angle(ref.X_CK, flipped_X) - want)
        if err_flip < err_keep and err_flip < math.radians(5):
            out.append(HandEyeView(v.name, v.X_BG, flipped_X, v.corners_px[::-1].copy(), v.board_pts_m))
            notes.append((v.name, "corner order was reversed (symmetric board): fixed"))
        else:
            out.append(v)
    return out, notes


def make_view(
    name: str, grey: np.ndarray, X_BG: np.ndarray, intr: CameraIntrinsics, board: BoardSpec
) -> HandEyeView | str:
    """The view of one image (board detected, PnP with the intrinsics), or the reason it has none."""
    det = detect(grey, board)
    if det is None:
        return "board not found"
    obj = det.object_points(board).astype(np.float64)
    X_CK = _pnp(obj, det.corners_px, intr)
    if X_CK is None:
        return "PnP failed"
    return HandEyeView(name, X_BG, X_CK, det.corners_px.astype(np.float64), obj)


def views_from_images(
    images: Path, poses: dict[str, np.ndarray], intr: CameraIntrinsics, board: BoardSpec, setup: Setup
) -> tuple[list[HandEyeView], list[tuple[str, str]], list[tuple[str, str]]]:
    """(views, rejected (name, reason), fixes) for every image named in poses."""
    images = Path(images)
    if not images.is_dir():
        raise ValueError(f"image folder {images} does not exist")
    from edgegrasp.camera.images import IMAGE_SUFFIXES

    present = {p.name for p in images.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES}
    missing = sorted(set(poses) - present)
    if missing:
        raise ValueError(f"poses name {len(missing)} images not in {images}, e.g. {missing[0]!r}")
    extra = sorted(present - set(poses))
    if extra:
        raise ValueError(
            f"image/pose count mismatch: {len(present)} images in {images} but {len(poses)} poses "
            f"(no pose for {extra[0]!r})"
        )
    views, rejected = [], []
    for name in sorted(poses):
        g = cv2.imread(str(images / name), cv2.IMREAD_GRAYSCALE)
        if g is None:
            rejected.append((name, "unreadable image"))
            continue
        if (g.shape[1], g.shape[0]) != tuple(intr.image_size_px):
            rejected.append(
                (
                    name,
                    f"image size {(g.shape[1], g.shape[0])} differs from the intrinsics' {tuple(intr.image_size_px)}",
                )
            )
            continue
        view = make_view(name, g, poses[name], intr, board)
        if isinstance(view, str):
            rejected.append((name, view))
        else:
            views.append(view)
    views, fixes = fix_corner_order(views, intr, board, setup)
    return views, rejected, fixes
