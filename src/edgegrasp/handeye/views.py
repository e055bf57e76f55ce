"""Hand-eye views from images and robot poses: detection, PnP, corner-order flips, input checks.

poses.csv: ``image,x_m,y_m,z_m,qx,qy,qz,qw`` = the gripper (flange) pose X_BG in the robot base for
that image, metres and a unit quaternion (x, y, z, w).
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Literal

import cv2
import numpy as np

from edgegrasp.camera.board import BoardSpec, detect
from edgegrasp.camera.calibration import CameraIntrinsics
from edgegrasp.frames import X_from_rvec_tvec, inv_X, make_X, quat_xyzw_to_R, rotation_angle_rad
from edgegrasp.handeye.solve import HandEyeView, Setup

POSE_COLUMNS = ["image", "x_m", "y_m", "z_m", "qx", "qy", "qz", "qw"]


PoseUnits = Literal["m", "mm"]
QuatOrder = Literal["xyzw", "wxyz"]
MAX_TRANSLATION_M = 10.0  # a flange 10 m from its robot's base: not metres (millimetres read as metres)
MIN_SPREAD_M = 0.01  # every pose within 1 cm of the base after reading millimetres: metres read as mm
MATRIX_COLUMNS = 16


def _quat_order_from_header(names: list[str]) -> QuatOrder | None:
    q = [n.strip().lower() for n in names[4:8]]
    if q == ["qx", "qy", "qz", "qw"]:
        return "xyzw"
    if q == ["qw", "qx", "qy", "qz"]:
        return "wxyz"
    return None


def _units_from_header(names: list[str]) -> PoseUnits | None:
    t = [n.strip().lower() for n in names[1:4]]
    if all(n.endswith("_mm") for n in t):
        return "mm"
    if all(n.endswith("_m") for n in t):
        return "m"
    return None


def read_pose_file(
    path: str | Path, units: PoseUnits | None = None, quat_order: QuatOrder | None = None
) -> tuple[dict[str, np.ndarray], str]:
    """({image name: X_BG}, what was assumed, in words) from a CSV with a header whose first column is
    ``image``, then either x y z and a quaternion (8 columns) or a 4 x 4 matrix row-major (17 columns).

    Units: the header's suffixes (x_m / x_mm) or ``units`` (default metres); a quaternion's order: the
    header's names (qx qy qz qw / qw qx qy qz) or ``quat_order`` (default x y z w). An explicit option
    that contradicts the header is an error. A translation over 10 m (millimetres read as metres), or
    every pose within 1 cm (metres read as millimetres), is refused with the hint. ValueError, one line.
    """
    try:
        with open(path, newline="", encoding="utf-8") as f:
            rows = list(csv.reader(f))
    except OSError as exc:
        raise ValueError(f"cannot read poses {path}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise ValueError(f"poses file {path} is not a UTF-8 CSV (image,x_m,y_m,z_m,qx,qy,qz,qw)") from None
    except csv.Error as exc:
        raise ValueError(f"poses file {path} is not a readable CSV: {exc}") from None
    rows = [r for r in rows if any(c.strip() for c in r)]
    if not rows or not rows[0] or rows[0][0].strip().lower() != "image":
        raise ValueError(f"poses file {path} needs a header starting with 'image', e.g. {','.join(POSE_COLUMNS)}")
    header = rows[0]
    ncol = len(header) - 1
    if ncol not in (7, MATRIX_COLUMNS):
        raise ValueError(
            f"poses file {path}: {ncol} numbers per pose; expected 7 (x y z + quaternion) or 16 (a 4x4 matrix)"
        )
    head_units = _units_from_header(header)
    if units is not None and head_units is not None and units != head_units:
        raise ValueError(f"poses file {path}: --pose-units {units} contradicts its header ({', '.join(header[1:4])})")
    u: PoseUnits = units or head_units or "m"
    why = " (--pose-units)" if units else " (from the header)" if head_units else " (the default)"
    said = [f"translations in {'millimetres' if u == 'mm' else 'metres'}{why}"]
    order: QuatOrder = "xyzw"
    if ncol == 7:
        head_order = _quat_order_from_header(header)
        if quat_order is not None and head_order is not None and quat_order != head_order:
            raise ValueError(
                f"poses file {path}: --quat-order {quat_order} contradicts its header ({', '.join(header[4:])})"
            )
        order = quat_order or head_order or "xyzw"
        where = (
            " (from the header)"
            if head_order and not quat_order
            else " (--quat-order)"
            if quat_order
            else " (the default)"
        )
        said.append(f"quaternions {' '.join(order)}{where}")
    else:
        said.append("4x4 matrices, row-major")
    scale = 1e-3 if u == "mm" else 1.0
    out: dict[str, np.ndarray] = {}
    for n, r in enumerate(rows[1:], start=2):
        if len(r) != ncol + 1:
            raise ValueError(f"{path} line {n}: {len(r) - 1} numbers, the header has {ncol}")
        try:
            vals = np.array([float(c) for c in r[1:]])
        except (TypeError, ValueError):
            raise ValueError(f"{path} line {n}: pose values must be numbers") from None
        if not np.all(np.isfinite(vals)):
            raise ValueError(f"{path} line {n}: pose contains NaN or inf")
        if ncol == 7:
            q = vals[3:] if order == "xyzw" else np.roll(vals[3:], -1)
            q_norm = math.hypot(*q)  # no overflow on absurd values (a fuzzed file's 1e300)
            if abs(q_norm - 1.0) > 1e-3:
                raise ValueError(f"{path} line {n}: quaternion norm {q_norm:.4f} is not 1 (not a rigid pose)")
            X = make_X(quat_xyzw_to_R(q), vals[:3] * scale)
        else:
            X = vals.reshape(4, 4).copy()
            X[:3, 3] *= scale
            R = X[:3, :3]
            if np.abs(X[3] - (0, 0, 0, 1)).max() > 1e-9:
                raise ValueError(f"{path} line {n}: a pose matrix's last row must be 0 0 0 1")
            if np.abs(R.T @ R - np.eye(3)).max() > 1e-4 or np.linalg.det(R) < 0:
                raise ValueError(f"{path} line {n}: the matrix's rotation is not a proper rotation (row-major?)")
        t = math.hypot(*X[:3, 3])
        if t > MAX_TRANSLATION_M:
            hint = "--pose-units mm" if u == "m" else "check the file"
            raise ValueError(f"{path} line {n}: a {t:,.1f} m translation is not a robot pose; millimetres? ({hint})")
        name = r[0]
        if name in out:
            raise ValueError(f"{path} line {n}: image {name!r} appears twice")
        out[name] = X
    if not out:
        raise ValueError(f"poses file {path} has a header but no poses")
    if u == "mm" and max(float(np.linalg.norm(X[:3, 3])) for X in out.values()) < MIN_SPREAD_M:
        raise ValueError(f"poses file {path}: every pose within 1 cm of the base when read as millimetres; "
                         "metres? (--pose-units m)")  # fmt: skip
    return out, "poses read as " + ", ".join(said)


def read_poses(path: str | Path) -> dict[str, np.ndarray]:
    """{image name: X_BG} from poses.csv (read_pose_file with its defaults); ValueError naming the problem."""
    return read_pose_file(path)[0]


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
