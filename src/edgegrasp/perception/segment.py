"""The paper's contour-extraction pipeline (it used Halcon), one OpenCV function per step.

1. undistort colour and depth with the calibrated intrinsics; grey -> RGB -> HSV;
2. coarse positioning: Otsu on saturation over the whole image, plus "above the table" from depth
   (a RANSAC plane fit of the table), so objects coloured like the table are found too;
3. fine positioning: an ROI around each rough region, Otsu again inside it;
4. connected regions, a structuring element, opening and dilation -> mask A;
5. region features (area, rectangularity, colour statistics) decide which regions are objects -> mask B;
6. C = A and B, small specks removed, holes filled;
7. the contours of C (cv2.findContours).

Every intermediate image is kept in ``Segmentation.debug`` when asked for.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from edgegrasp.camera.calibration import CameraIntrinsics


@dataclass(frozen=True)
class SegmentConfig:
    min_height_m: float = 0.008  # a pixel at least this far above the table plane belongs to an object
    plane_inlier_m: float = 0.004
    ransac_iterations: int = 200
    min_area_px: int = 80
    max_area_px: int = 20_000
    min_rectangularity: float = 0.55  # region area / min-area-rectangle area
    min_width_px: float = 8.0  # thinner regions are edges and slivers, not 3 cm objects
    max_height_m: float = 0.12  # taller than this above the table: the robot or clutter, not an object
    roi_margin_px: int = 8
    kernel_px: int = 3
    seed: int = 0


@dataclass(frozen=True)
class Region:
    """One object candidate: its mask (H, W) bool, contour (n, 2) px, and features."""

    mask: np.ndarray
    contour_px: np.ndarray
    area_px: int
    rectangularity: float
    mean_hsv: tuple[float, float, float]
    touches_border: bool


@dataclass(frozen=True)
class Segmentation:
    regions: tuple[Region, ...]
    plane_C: np.ndarray  # (4,) table plane n . p + d = 0 in C, n towards the camera
    points_C_m: np.ndarray  # (H, W, 3) points of the undistorted depth in C
    height_m: np.ndarray  # (H, W) height above the table plane
    rgb_undistorted: np.ndarray
    depth_undistorted_m: np.ndarray
    debug: dict[str, np.ndarray] = field(default_factory=dict)


def check_frame(rgb: np.ndarray, depth_m: np.ndarray, intr: CameraIntrinsics) -> None:
    """ValueError naming what is wrong with a frame."""
    w, h = intr.image_size_px
    if rgb.shape != (h, w, 3) or rgb.dtype != np.uint8:
        raise ValueError(f"colour image must be ({h}, {w}, 3) uint8, got {rgb.shape} {rgb.dtype}")
    if depth_m.shape != (h, w) or depth_m.dtype not in (np.float32, np.float64):
        raise ValueError(f"depth image must be ({h}, {w}) float metres, got {depth_m.shape} {depth_m.dtype}")
    if not np.isfinite(depth_m).mean() > 0.5:
        raise ValueError("depth image is mostly missing (NaN/inf)")


_MAPS: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}


def _maps(intr: CameraIntrinsics) -> tuple[np.ndarray, np.ndarray]:
    """Undistortion maps, computed once per camera model (a fixed camera: every frame reuses them)."""
    key = intr.K.tobytes() + intr.dist.tobytes() + bytes(str(intr.image_size_px), "ascii")
    if key not in _MAPS:
        _MAPS.clear()
        _MAPS[key] = intr.undistort_maps()
    return _MAPS[key]


def undistort(rgb: np.ndarray, depth_m: np.ndarray, intr: CameraIntrinsics) -> tuple[np.ndarray, np.ndarray]:
    """Step 1a: both images to the ideal pinhole with the same K (bilinear colour, nearest depth)."""
    m1, m2 = _maps(intr)
    return cv2.remap(rgb, m1, m2, cv2.INTER_LINEAR), cv2.remap(depth_m.astype(np.float32), m1, m2, cv2.INTER_NEAREST)


def points_C(depth_m: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(H, W, 3) points in C from an undistorted depth image (z along the optical axis)."""
    h, w = depth_m.shape
    u, v = np.meshgrid(np.arange(w), np.arange(h))
    z = depth_m.astype(np.float64)
    return np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], axis=-1)


def fit_table_plane(P: np.ndarray, cfg: SegmentConfig) -> np.ndarray:
    """RANSAC plane (n, d) with n . p + d = 0, n towards the camera, from the dominant plane of the
    points (the table), refined by least squares on its inliers. Hypotheses are scored together
    (one matrix product) on a subsample; the refinement uses every 4th pixel."""
    pts = P[::4, ::4].reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1) & (pts[:, 2] > 0)]
    rng = np.random.default_rng(cfg.seed)
    sample = pts[rng.choice(len(pts), size=min(len(pts), 3000), replace=False)]
    tri = sample[rng.integers(0, len(sample), size=(cfg.ransac_iterations, 3))]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norms = np.linalg.norm(normals, axis=1)
    ok = norms > 1e-12
    normals = normals[ok] / norms[ok, None]
    d = -np.einsum("ij,ij->i", normals, tri[ok, 0])
    counts = (np.abs(sample @ normals.T + d) < cfg.plane_inlier_m).sum(axis=0)
    n, d0 = normals[int(np.argmax(counts))], d[int(np.argmax(counts))]
    inl = pts[np.abs(pts @ n + d0) < cfg.plane_inlier_m]
    centre = inl.mean(axis=0)
    _, vecs = np.linalg.eigh(np.cov((inl - centre).T))
    n = vecs[:, 0]  # the direction of least spread
    if n[2] > 0:  # point towards the camera (the camera sees the table from above: n . z_C < 0)
        n = -n
    return np.concatenate([n, [-n @ centre]])


def segment(
    rgb: np.ndarray, depth_m: np.ndarray, intr: CameraIntrinsics, cfg: SegmentConfig | None = None, debug: bool = False
) -> Segmentation:
    """Steps 1-7 on one RGB-D frame (distorted, as the camera delivers it)."""
    cfg = cfg or SegmentConfig()
    check_frame(rgb, depth_m, intr)
    dbg: dict[str, np.ndarray] = {}
    rgb_u, depth_u = undistort(rgb, depth_m, intr)
    hsv = cv2.cvtColor(rgb_u, cv2.COLOR_RGB2HSV)
    P = points_C(depth_u, intr.K)
    plane = fit_table_plane(P, cfg)
    height = P @ plane[:3] + plane[3]  # metres above the table (the normal points towards the camera)
    height = np.where(np.isfinite(height), height, 0.0)
    # 2. coarse: colour unlike the table's (its HSV histogram from the plane's pixels), and height
    table_px = np.abs(height) < cfg.plane_inlier_m * 2
    on_table = _table_region(table_px)
    sat_mask = _unlike_table(hsv, table_px & (on_table > 0))
    above = (height > cfg.min_height_m).astype(np.uint8) * 255
    rough = cv2.bitwise_and(cv2.bitwise_or(sat_mask, above), on_table)
    if debug:
        dbg |= {
            "1_undistorted": rgb_u,
            "2_saturation": hsv[..., 1],
            "2_coarse_saturation": sat_mask,
            "2_above_table": above,
            "2_rough": rough,
        }
    # 3. fine: Otsu inside each rough region's ROI, on saturation or on height
    fine = np.zeros_like(rough)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(rough, connectivity=8)
    m = cfg.roi_margin_px
    for i in range(1, n):
        x, y, w, h, area = stats[i]
        if area < cfg.min_area_px // 4:
            continue
        x0, y0, x1, y1 = max(x - m, 0), max(y - m, 0), min(x + w + m, rough.shape[1]), min(y + h + m, rough.shape[0])
        roi_h = np.clip(height[y0:y1, x0:x1] * 255 / 0.08, 0, 255).astype(np.uint8)
        roi_s = hsv[y0:y1, x0:x1, 1]
        _, t_h = cv2.threshold(roi_h, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
        _, t_s = cv2.threshold(roi_s, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
        local = cv2.bitwise_or(cv2.bitwise_and(t_h, above[y0:y1, x0:x1]), cv2.bitwise_and(t_s, sat_mask[y0:y1, x0:x1]))
        fine[y0:y1, x0:x1] = np.maximum(fine[y0:y1, x0:x1], local)
    fine = cv2.bitwise_and(fine, on_table)
    # 4. morphology -> mask A
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (cfg.kernel_px, cfg.kernel_px))
    mask_a = cv2.dilate(cv2.morphologyEx(fine, cv2.MORPH_OPEN, k), k)
    # 5. region features -> mask B; 6. C = A and B, specks removed, holes filled; 7. contours
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask_a, connectivity=8)
    mask_b = np.zeros_like(mask_a)
    # what rises above the table and continues beyond the table's image region (the robot, the torso)
    # is not an object standing on the table
    _, above_labels = cv2.connectedComponents(above, connectivity=8)
    outside = np.bincount(above_labels[on_table == 0].ravel(), minlength=above_labels.max() + 1)
    total = np.bincount(above_labels.ravel(), minlength=above_labels.max() + 1)
    off_table = (outside > 0.2 * np.maximum(total, 1)) & (np.arange(len(total)) > 0)
    regions = []
    H, W = mask_a.shape
    for i in range(1, n):
        area = int(stats[i, cv2.CC_STAT_AREA])
        if not (cfg.min_area_px <= area <= cfg.max_area_px):
            continue
        reg = (labels == i).astype(np.uint8) * 255
        contours, _ = cv2.findContours(reg, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        c = max(contours, key=cv2.contourArea)
        (_, (rw, rh), _) = cv2.minAreaRect(c)
        rect = area / max(rw * rh, 1.0)
        if rect < cfg.min_rectangularity or min(rw, rh) < cfg.min_width_px:
            continue
        in_region = labels == i
        if float(np.percentile(height[in_region], 90)) > cfg.max_height_m:
            continue
        touching = np.unique(above_labels[in_region])
        if np.any(off_table[touching]):
            continue
        mask_b = cv2.bitwise_or(mask_b, reg)
        filled = np.zeros_like(reg)
        cv2.drawContours(filled, [c], -1, 255, thickness=cv2.FILLED)
        region_mask = cv2.bitwise_and(filled, mask_a) > 0
        x, y, w, h = cv2.boundingRect(c)
        hsv_mean = tuple(float(v) for v in hsv[region_mask].mean(axis=0))
        border = x <= 1 or y <= 1 or x + w >= W - 1 or y + h >= H - 1
        regions.append(Region(region_mask, c.reshape(-1, 2), int(region_mask.sum()), float(rect), hsv_mean, border))  # type: ignore[arg-type]
    if debug:
        dbg |= {"3_fine": fine, "4_mask_a": mask_a, "5_mask_b": mask_b, "6_mask_c": cv2.bitwise_and(mask_a, mask_b)}
    return Segmentation(tuple(regions), plane, P, height, rgb_u, depth_u, dbg)


def _unlike_table(hsv: np.ndarray, table_px: np.ndarray, k_sigma: float = 5.0) -> np.ndarray:
    """Pixels whose hue, saturation or value lies outside the table's own spread (255 where unlike)."""
    h = hsv[..., 0].astype(np.float32)
    s = hsv[..., 1].astype(np.float32)
    v = hsv[..., 2].astype(np.float32)
    sub = table_px[::3, ::3]  # the table's statistics from every 3rd pixel: plenty, and 9x cheaper
    th, ts, tv = h[::3, ::3][sub], s[::3, ::3][sub], v[::3, ::3][sub]
    dh = np.abs(h - np.median(th))
    dh = np.minimum(dh, 180 - dh)  # OpenCV hue is 0..179, circular
    unlike = (dh > max(k_sigma * th.std(), 8)) & (s > 40)  # hue only means something when saturated
    unlike |= np.abs(s - np.median(ts)) > max(k_sigma * ts.std(), 50)
    unlike |= np.abs(v - np.median(tv)) > max(k_sigma * tv.std(), 60)
    return unlike.astype(np.uint8) * 255


def _table_region(table_px: np.ndarray) -> np.ndarray:
    """The table's image region: the convex hull of the largest blob of table-plane pixels (objects
    standing on it, even at its edge, fall inside; the table top is convex)."""
    t = cv2.morphologyEx(
        table_px.astype(np.uint8) * 255, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_RECT, (5, 5))
    )
    contours, _ = cv2.findContours(t, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    out = np.zeros_like(t)
    if contours:
        cv2.fillConvexPoly(out, cv2.convexHull(max(contours, key=cv2.contourArea)), 255)
    return out
