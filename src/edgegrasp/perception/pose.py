"""Position, attitude and size of each segmented object, in the camera and then in the base frame.

The object's pixels give points in C (undistorted depth); the top face is the set of points within
``top_band_m`` of the highest; its centroid is the top-face centre and p_CO = top centre - h/2 n
(O at the object's centre, n the table normal, h the top's height above the table). Yaw comes from the
minimum-area rectangle of the top face in the table plane (x_B, y_B): a box's yaw is known modulo pi/2
(and pi), a cylinder's not at all (flagged by its roundness). X_BO = X_BC @ X_CO.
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


@dataclass(frozen=True)
class Detection:
    """One object: pixel centroid, area, p_BO (m, object centre), yaw (rad about z_B), size (m), flags."""

    centroid_px: tuple[float, float]
    area_px: int
    p_BO_m: np.ndarray
    yaw_rad: float
    size_m: tuple[float, float, float]
    round: bool
    confidence: float
    flags: tuple[str, ...]

    @property
    def X_BO(self) -> np.ndarray:
        return make_X(rot_z(self.yaw_rad), self.p_BO_m)


def locate(
    seg: Segmentation, intr: CameraIntrinsics, X_BC: np.ndarray, gripper_stroke_m: float = 0.085
) -> list[Detection]:
    P = seg.points_C_m
    n_C = seg.plane_C[:3]
    out = []
    for r in seg.regions:
        pts = P[r.mask]
        h = seg.height_m[r.mask]
        ok = np.isfinite(pts).all(axis=1)
        pts, h = pts[ok], h[ok]
        if len(pts) < 10:
            continue
        top_h = float(np.percentile(h, 95))
        top = pts[h > top_h - TOP_BAND_M]
        centre_top_C = top.mean(axis=0)
        height = float(np.median(h[h > top_h - TOP_BAND_M]))
        p_CO = centre_top_C - 0.5 * height * n_C
        p_BO = X_BC[:3, :3] @ p_CO + X_BC[:3, 3]
        top_B = top @ X_BC[:3, :3].T + X_BC[:3, 3]
        _, (w, l), ang = cv2.minAreaRect((top_B[:, :2] * 1000).astype(np.float32))
        hull = cv2.convexHull((top_B[:, :2] * 1000).astype(np.float32))
        roundness = float(cv2.contourArea(hull) / max(w * l, 1e-9))  # pi/4 for a disc, 1 for a rectangle
        is_round = roundness < 0.85
        yaw = math.radians(ang) % math.pi
        size = (float(w) / 1000 + 0.002, float(l) / 1000 + 0.002, height)  # + a pixel's worth at the edges
        flags = []
        if r.touches_border:
            flags.append("cut by the image border")
        if min(size[0], size[1]) > gripper_stroke_m:
            flags.append(f"too large for the gripper ({min(size[0], size[1]) * 1000:.0f} mm > stroke)")
        conf = float(min(1.0, r.rectangularity) * min(1.0, len(top) / 50))
        if conf < 0.5:
            flags.append("low confidence")
        m = cv2.moments(r.mask.astype(np.uint8))
        out.append(
            Detection(
                (m["m10"] / m["m00"], m["m01"] / m["m00"]), r.area_px, p_BO, yaw, size, is_round, conf, tuple(flags)
            )
        )
    return out
