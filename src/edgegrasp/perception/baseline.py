"""The paper's image pipeline as written, a baseline beside ours (benchmarks: the robustness curve).

Colour only, no depth: RGB -> HSV; coarse positioning over the table's image region (colour outside the
table's HSV ranges, learnt once from the empty table: TableModel.hsv_ranges); per coarse region a fine
ROI whose threshold is re-estimated from the ROI's own table pixels (median +- k MAD in H, S and V);
opening and closing; connected regions above a minimum area; the largest external contour per ROI;
its centroid's undistorted ray met with the calibrated table plane. The result is a position on the
table plane (x, y in B): the paper's route knows no object height.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from edgegrasp.camera.calibration import CameraIntrinsics
from edgegrasp.perception.segment import TableModel, unlike_table

_K3 = np.ones((3, 3), np.uint8)


@dataclass(frozen=True)
class PaperConfig:
    min_area_px: int = 80
    roi_margin_px: int = 12
    k_mad: float = 6.0  # fine threshold: this many robust sigmas from the ROI's table colour
    floor: tuple[float, float, float] = (4.0, 12.0, 18.0)  # ... at least this far (H, S, V levels)


@dataclass(frozen=True)
class PaperDetection:
    centroid_px: tuple[float, float]
    area_px: int
    xy_B_m: np.ndarray  # (2,) the contour's centroid on the table plane, in B
    contour_px: np.ndarray  # (n, 2)


def paper_pipeline(rgb: np.ndarray, intr: CameraIntrinsics, table: TableModel, X_BC: np.ndarray,
                   cfg: PaperConfig | None = None) -> list[PaperDetection]:  # fmt: skip
    """The paper's route on one colour frame (module docstring): one PaperDetection per region."""
    cfg = cfg or PaperConfig()
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    coarse = cv2.bitwise_and(unlike_table(hsv, table), table.region)
    coarse = cv2.morphologyEx(cv2.morphologyEx(coarse, cv2.MORPH_OPEN, _K3), cv2.MORPH_CLOSE, _K3)
    n, _, stats, _ = cv2.connectedComponentsWithStats(coarse, connectivity=8)
    H, W = coarse.shape
    out = []
    for i in range(1, n):
        x, y, w, h, area = stats[i]
        if area < cfg.min_area_px // 2:
            continue
        m = cfg.roi_margin_px
        x0, y0, x1, y1 = max(0, x - m), max(0, y - m), min(W, x + w + m), min(H, y + h + m)
        fine = _fine(hsv[y0:y1, x0:x1], coarse[y0:y1, x0:x1], cfg)
        if fine is None:
            continue
        cs, _ = cv2.findContours(fine, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        if not cs:
            continue
        c = max(cs, key=cv2.contourArea)
        mom = cv2.moments(c)
        if mom["m00"] < cfg.min_area_px:
            continue
        u, v = x0 + mom["m10"] / mom["m00"], y0 + mom["m01"] / mom["m00"]
        out.append(PaperDetection((u, v), int(mom["m00"]), _on_table(u, v, intr, table, X_BC),
                                  c.reshape(-1, 2).astype(np.float64) + np.array([x0, y0])))  # fmt: skip
    return out


def _fine(hsv: np.ndarray, coarse: np.ndarray, cfg: PaperConfig) -> np.ndarray | None:
    """The ROI's object mask: HSV beyond k MADs of the ROI's table pixels (outside the grown coarse
    mask), opened and closed; None without enough table pixels to learn from."""
    ring = cv2.dilate(coarse, _K3, iterations=3) == 0
    if np.count_nonzero(ring) < 30:
        return None
    px = hsv[ring].astype(np.float32)
    med = np.median(px, axis=0)
    mad = 1.4826 * np.median(np.abs(px - med), axis=0)
    tol = np.maximum(cfg.k_mad * mad, np.array(cfg.floor, np.float32))
    d = np.abs(hsv.astype(np.float32) - med)
    d[..., 0] = np.minimum(d[..., 0], 180 - d[..., 0])  # hue is circular
    mask = (np.any(d > tol, axis=2) & ~ring).astype(np.uint8) * 255
    return cv2.morphologyEx(cv2.morphologyEx(mask, cv2.MORPH_OPEN, _K3), cv2.MORPH_CLOSE, _K3)  # type: ignore[no-any-return]


def _on_table(u: float, v: float, intr: CameraIntrinsics, table: TableModel, X_BC: np.ndarray) -> np.ndarray:
    """(2,) x, y in B of pixel (u, v)'s undistorted ray met with the table plane."""
    xn, yn = cv2.undistortPoints(np.array([[[u, v]]], np.float64), intr.K, intr.dist).reshape(2)
    ray = np.array([xn, yn, 1.0])
    n, d = table.plane_C[:3], float(table.plane_C[3])
    p_C = ray * (-d / float(n @ ray))
    return (X_BC[:3, :3] @ p_C + X_BC[:3, 3])[:2]  # type: ignore[no-any-return]
