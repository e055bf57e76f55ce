"""Pixels to the robot base: what perception does with the hand-eye result (eye-to-hand, X_BC)."""

from __future__ import annotations

import cv2
import numpy as np

from edgegrasp.camera.calibration import CameraIntrinsics


def pixel_rays_C(uv_px: np.ndarray, intr: CameraIntrinsics) -> np.ndarray:
    """Unit-depth rays (n, 3) in C (z_C = 1) through distorted pixels uv (n, 2)."""
    uv = np.asarray(uv_px, dtype=np.float64).reshape(-1, 1, 2)
    xy = cv2.undistortPoints(uv, intr.K, intr.dist).reshape(-1, 2)
    return np.c_[xy, np.ones(len(xy))]


def pixels_to_base_with_depth(
    uv_px: np.ndarray, depth_m: np.ndarray, intr: CameraIntrinsics, X_BC: np.ndarray
) -> np.ndarray:
    """p_B (n, 3) of pixels with their depth along z_C (m)."""
    p_C = pixel_rays_C(uv_px, intr) * np.asarray(depth_m, dtype=np.float64).reshape(-1, 1)
    return p_C @ X_BC[:3, :3].T + X_BC[:3, 3]


def pixels_to_base_on_plane(
    uv_px: np.ndarray, intr: CameraIntrinsics, X_BC: np.ndarray, normal_B: np.ndarray, offset_m: float
) -> np.ndarray:
    """p_B (n, 3) where the pixels' rays meet the plane n . p_B = offset (e.g. the table top, n = z_B)."""
    rays_B = pixel_rays_C(uv_px, intr) @ X_BC[:3, :3].T
    o = X_BC[:3, 3]
    n = np.asarray(normal_B, dtype=float)
    t = (offset_m - o @ n) / (rays_B @ n)
    if np.any(t <= 0):
        raise ValueError("a pixel's ray does not meet the plane in front of the camera")
    return o + rays_B * t[:, None]
