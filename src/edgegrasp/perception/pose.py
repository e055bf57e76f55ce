"""Position, attitude and size of each segmented object, in the camera and then in the base frame.

The top face is the set of the object's pixels whose (filtered) height above the table lies within a
band of the highest (``TOP_BAND_M``, wider with noisy depth); h is their median height. Each top pixel's
undistorted ray is intersected with the plane parallel to the table at height h, so the face's shape
and centre come from pixels and calibration and depth noise enters only through h. The slope of the raw
heights across the face gives the tilt. p_CO = top centre - h/2 n: O is the object's centre (n the
table normal). Yaw comes from the minimum-area rectangle of the top face in the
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
from edgegrasp.perception.segment import Segmentation, quantile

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
    band = max(TOP_BAND_M, 3.0 * seg.table.noise_m / seg.smooth_px)
    d_plane = float(seg.plane_C[3])
    for r in seg.regions:
        x0, y0, _, _ = r.roi
        sl = (slice(y0, y0 + r.mask.shape[0]), slice(x0, x0 + r.mask.shape[1]))
        rays = seg.table.rays[sl][r.mask].astype(np.float64)
        gain = seg.table.gain[sl][r.mask].astype(np.float64)
        z = seg.depth_m[sl][r.mask].astype(np.float64)
        h = seg.height_m[sl][r.mask].astype(np.float64)
        ok = np.isfinite(z) & np.isfinite(h)
        missing = 1.0 - float(ok.mean())
        rays, gain, z, h = rays[ok], gain[ok], z[ok], h[ok]
        if len(z) < 10:
            continue
        # the top face: the highest band of (filtered) heights; its height is their median
        top_h = quantile(h, 0.95)
        sel = h > top_h - band
        height = quantile(h[sel], 0.5)
        # each top pixel's ray meets the plane parallel to the table at that height: the face's geometry
        # comes from pixels and the calibration, depth noise enters only through one median height
        t = (height - d_plane) / gain[sel]
        top = np.column_stack([rays[sel] * t[:, None], t])
        centre_top_C = top.mean(axis=0)
        p_CO = centre_top_C - 0.5 * height * n_C
        p_BO = R_BC @ p_CO + p_BC
        top_B = top @ R_BC.T + p_BC
        xy_mm = (top_B[:, :2] * 1000).astype(np.float32)
        # tilt: least-squares slope of the raw heights across the face
        h_raw = z[sel] * gain[sel] + d_plane
        A = np.column_stack([np.ones(len(h_raw)), top_B[:, 0] - top_B[:, 0].mean(), top_B[:, 1] - top_B[:, 1].mean()])
        try:
            coef = np.linalg.solve(A.T @ A, A.T @ h_raw)
        except np.linalg.LinAlgError:  # a degenerate (line-like) face: no slope to speak of
            coef = np.zeros(3)
        tilt = math.atan(math.hypot(coef[1], coef[2]))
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
        out.append(Detection(centroid, r.area_px, p_BO, yaw, tilt, size, is_round, conf, tuple(flags), r.contour_px))
    return out
