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
from edgegrasp.scenario import ObjectSpec

TOP_BAND_M = 0.004
_K3 = np.ones((3, 3), np.uint8)
SQUARE_TOL_M = 0.005  # a box whose sides differ by less than this is treated as square (yaw mod pi/2)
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
    """Minimum-area rectangle of (m, 2) or (m, 1, 2) float32 points (or their convex hull): (yaw of its
    longer side in [0, pi), length, width), in the points' units. x_O runs along the longer side (a box's
    yaw is then known modulo pi)."""
    (ax, ay), (bx, by), (cx, cy), _ = cv2.boxPoints(cv2.minAreaRect(xy)).tolist()
    e1, e2 = (bx - ax, by - ay), (cx - bx, cy - by)
    n1, n2 = math.hypot(*e1), math.hypot(*e2)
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
    W = seg.depth_m.shape[1]
    rays_all, gain_all = seg.table.rays.reshape(-1, 2), seg.table.gain.ravel()
    depth_all = seg.depth_m.ravel()
    height_all = None if seg.height_m is None else seg.height_m.ravel()  # filtered, or z * gain + d below
    for r in seg.regions:
        x0, y0, _, _ = r.roi
        ys, xs = np.nonzero(r.mask)
        idx = (ys + y0) * W + (xs + x0)  # the region's pixels, flat indices into the full image
        z = depth_all[idx].astype(np.float64)
        ok = np.isfinite(z)  # the height map has no NaN (missing depth reads as the table)
        missing = 1.0 - float(np.count_nonzero(ok)) / len(z)
        if missing > 0.0:
            idx, z, ys, xs = idx[ok], z[ok], ys[ok], xs[ok]
        if len(z) < 10:
            continue
        if height_all is None:  # float32 as TableModel.height_window_m computes it
            h = (depth_all[idx] * gain_all[idx] + np.float32(d_plane)).astype(np.float64)
        else:
            h = height_all[idx].astype(np.float64)
        # the top face: the highest band of (filtered) heights; its height is their median
        sel = h > quantile(h, 0.95) - band
        idx, z, fy, fx = idx[sel], z[sel], ys[sel], xs[sel]
        height = quantile(h[sel], 0.5)
        gain = gain_all[idx].astype(np.float64)
        # each top pixel's ray meets the plane parallel to the table at that height: the face's geometry
        # comes from pixels and the calibration, depth noise enters only through one median height
        t = (height - d_plane) / gain
        m = len(t)
        top = np.empty((m, 3))
        np.multiply(rays_all[idx], t[:, None], out=top[:, :2])
        top[:, 2] = t
        centre_C = np.full(m, 1.0 / m) @ top  # the top face's centre (a mean as one product)
        p_BO = R_BC @ (centre_C - 0.5 * height * n_C) + p_BC
        # the face in the table plane's x_B, y_B, about its centre (m, 2)
        dxy = (top - centre_C) @ R_BC[:2].T
        xy_mm = ((dxy + (R_BC[:2] @ centre_C + p_BC[:2])) * 1000).astype(np.float32)
        # tilt: least-squares slope of the raw heights across the face (centred coordinates: a 2 x 2
        # system; dxy sums to zero, so the heights need no centring)
        S = dxy.T @ dxy
        b = dxy.T @ (z * gain)
        det = S[0, 0] * S[1, 1] - S[0, 1] ** 2
        if det > 1e-18 * max(S[0, 0] * S[1, 1], 1e-300):
            sx, sy = (S[1, 1] * b[0] - S[0, 1] * b[1]) / det, (S[0, 0] * b[1] - S[0, 1] * b[0]) / det
        else:  # a degenerate (line-like) face: no slope to speak of
            sx = sy = 0.0
        tilt = math.atan(math.hypot(sx, sy))
        # the face's hull (and its minimum-area rectangle) from its outline pixels only: an interior pixel,
        # surrounded by its 8 neighbours, stays inside their hull under the smooth pixel -> plane map
        face = np.zeros(r.mask.shape, np.uint8)
        face[fy, fx] = 1
        inner = cv2.erode(face, _K3, borderType=cv2.BORDER_CONSTANT, borderValue=0)
        hull_mm = cv2.convexHull(xy_mm[inner[fy, fx] == 0])
        yaw, length_mm, width_mm = long_side_yaw(hull_mm)
        roundness = float(cv2.contourArea(hull_mm) / max(length_mm * width_mm, 1e-9))  # disc pi/4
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
        conf = float(min(1.0, r.rectangularity) * min(1.0, len(t) / 50) * (1.0 - missing))
        if conf < 0.5:
            flags.append(f"low confidence ({conf:.2f})")
        centroid = (x0 + float(xs.sum()) / len(xs), y0 + float(ys.sum()) / len(ys))  # of the region's pixels
        out.append(Detection(centroid, r.area_px, p_BO, yaw, tilt, size, is_round, conf, tuple(flags), r.contour_px))
    return out


def yaw_error_rad(obj: ObjectSpec, yaw_rad: float) -> float | None:
    """|yaw - truth| modulo the object's symmetry; None for a cylinder. Truth is the yaw of the longer
    side (x_O along size[0], or y_O when size[1] is longer)."""
    if obj.kind != "box":
        return None
    lx, ly = obj.size_m[:2]
    truth = obj.yaw_rad + (math.pi / 2 if ly > lx else 0.0)
    period = math.pi / 2 if abs(lx - ly) < SQUARE_TOL_M else math.pi
    d = (yaw_rad - truth) % period
    return min(d, period - d)
