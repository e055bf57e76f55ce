"""Position, attitude and size of each segmented object, in the camera and then in the base frame.

The object's pixels give points in C (depth along each pixel's undistorted ray); the top face is the
set of points within ``TOP_BAND_M`` of the highest; a plane fitted to it gives the tilt (angle between
its normal and the table's). p_CO = top centre - h/2 n: O is the object's centre (n the table normal,
h the top's height above the table). Yaw comes from the minimum-area rectangle of the top face in the
table plane (x_B, y_B): a box's yaw is known modulo pi/2, a cylinder's not at all (``round``).
X_BO = X_BC @ X_CO.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from edgegrasp.camera.calibration import CameraIntrinsics
from edgegrasp.frames import make_X, rot_z
from edgegrasp.perception.segment import Segmentation

TOP_BAND_M = 0.004
MAX_TILT_DEG = 10.0  # a top face tilted more than this is not resting flat: flagged


@dataclass(frozen=True)
class Detection:
    """One object: pixel centroid (distorted px), area, p_BO (m, object centre in B), yaw (rad about
    z_B, of the longer side), tilt (rad), size (m: length, width, height), contour (n, 2) px, confidence 0..1, flags."""

    centroid_px: tuple[float, float]
    area_px: int
    p_BO_m: np.ndarray
    yaw_rad: float
    tilt_rad: float
    size_m: tuple[float, float, float]
    round: bool
    confidence: float
    flags: tuple[str, ...]
    contour_px: np.ndarray

    @property
    def X_BO(self) -> np.ndarray:
        return make_X(rot_z(self.yaw_rad), self.p_BO_m)

    @property
    def graspable(self) -> bool:
        return not self.flags


def long_side_yaw(xy: np.ndarray) -> tuple[float, float, float]:
    """Minimum-area rectangle of (m, 2) float32 points: (yaw of its longer side in [0, pi), length,
    width), in the points' units. x_O runs along the longer side (a box's yaw is then known modulo pi)."""
    corners = cv2.boxPoints(cv2.minAreaRect(xy)).astype(np.float64)
    e1, e2 = corners[1] - corners[0], corners[2] - corners[1]
    n1, n2 = float(np.linalg.norm(e1)), float(np.linalg.norm(e2))
    e = e1 if n1 >= n2 else e2
    return math.atan2(e[1], e[0]) % math.pi, max(n1, n2), min(n1, n2)


def locate(
    seg: Segmentation, intr: CameraIntrinsics, X_BC: np.ndarray, gripper_stroke_m: float = 0.085
) -> list[Detection]:
    """One Detection per segmented region; what cannot be trusted is flagged with the reason."""
    n_C = seg.plane_C[:3]
    R_BC, p_BC = X_BC[:3, :3], X_BC[:3, 3]
    out = []
    for r in seg.regions:
        x0, y0, _, _ = r.roi
        pts = seg.points_C_m(r)
        h = seg.height_m[y0 : y0 + r.mask.shape[0], x0 : x0 + r.mask.shape[1]][r.mask].astype(np.float64)
        ok = np.isfinite(pts).all(axis=1) & np.isfinite(h)
        missing = 1.0 - float(ok.mean())
        pts, h = pts[ok], h[ok]
        if len(pts) < 10:
            continue
        top_h = float(np.percentile(h, 95))
        sel = h > top_h - TOP_BAND_M
        top = pts[sel]
        centre_top_C = top.mean(axis=0)
        height = float(np.median(h[sel]))
        _, vecs = np.linalg.eigh(np.cov((top - centre_top_C).T)) if len(top) >= 3 else (None, np.eye(3))
        tilt = math.acos(min(1.0, abs(float(vecs[:, 0] @ n_C))))
        p_CO = centre_top_C - 0.5 * height * n_C
        p_BO = R_BC @ p_CO + p_BC
        top_B = top @ R_BC.T + p_BC
        xy_mm = (top_B[:, :2] * 1000).astype(np.float32)
        yaw, length_mm, width_mm = long_side_yaw(xy_mm)
        roundness = float(cv2.contourArea(cv2.convexHull(xy_mm)) / max(length_mm * width_mm, 1e-9))  # disc pi/4
        is_round = roundness < 0.85
        size = (length_mm / 1000 + 0.002, width_mm / 1000 + 0.002, height)  # + a pixel's worth at the edges
        flags = []
        if r.touches_border:
            flags.append("cut by the image border")
        if min(size[0], size[1]) > gripper_stroke_m:
            flags.append(f"too large for the gripper ({min(size[0], size[1]) * 1000:.0f} mm > stroke)")
        if math.degrees(tilt) > MAX_TILT_DEG:
            flags.append(f"not resting flat (top tilted {math.degrees(tilt):.0f} deg)")
        if missing > 0.3:
            flags.append(f"depth missing on {missing:.0%} of the region")
        conf = float(min(1.0, r.rectangularity) * min(1.0, len(top) / 50) * (1.0 - missing))
        if conf < 0.5:
            flags.append(f"low confidence ({conf:.2f})")
        mom = cv2.moments(r.mask.astype(np.uint8), binaryImage=True)
        centroid = (x0 + mom["m10"] / mom["m00"], y0 + mom["m01"] / mom["m00"])
        out.append(
            Detection(centroid, r.area_px, p_BO, yaw, tilt, size, is_round, conf, tuple(flags), r.contour_px)
        )
    return out
