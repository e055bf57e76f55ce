"""Geometry from an object's image outline where depth is missing (the paper's 2D route, made 3D by the
table plane).

An object standing on the table is modelled as a right prism: a convex footprint F in the table plane,
extruded by its height h along the table normal n. Its image silhouette is the convex hull of F's
projections at height 0 and at height h. Back-projecting the silhouette (its convex hull, sub-pixel,
undistorted) onto the plane at height 0 gives P_0 (F plus what the top hides behind it), onto the plane
at height h gives P_h (F plus the near side faces): F = P_0 n P_h. The near bottom edge bounds P_0 and
the far top edge bounds P_h, so along a line of sight every h fits (a taller, shorter object looks the
same); the lateral edges (the vertical edges of the prism, lines through the vertical vanishing point)
fix h. ``fit_height`` picks the h whose prism reprojects closest to the silhouette (intersection over
union of convex polygons in normalised image coordinates), unless the height is known from valid depth
on the object (``outline_footprint`` with h given). Its uncertainty is the half-width of the h-interval
whose fit stays within ``IOU_SLACK`` of the best.

Shapes: hull_xy (m, 2) float64 normalised image coordinates (x/z, y/z) in C; plane_C (4,) with
n . p + d = 0, n (unit) towards the camera, height above the table = n . p + d; footprints (k, 3) points
in C (m).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

IOU_SLACK = 0.01  # the fit's uncertainty: heights whose IoU stays within this of the best


@dataclass(frozen=True)
class PrismFit:
    """The prism that explains a silhouette: footprint_C (k, 3) m, in the table plane, in C; height_m; the
    fit's IoU with the silhouette (1: exact) and the height's uncertainty (m, half-width; 0 when the
    height was given)."""

    footprint_C: np.ndarray
    height_m: float
    iou: float
    height_std_m: float


def _on_plane(rays: np.ndarray, plane_C: np.ndarray, h: float) -> np.ndarray:
    """(m, 3) points in C where rays (m, 3) meet the plane at height h above the table."""
    n, d = plane_C[:3], float(plane_C[3])
    t = (h - d) / (rays @ n)
    return rays * t[:, None]


def _basis(plane_C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """An origin (3,) on the plane and an orthonormal in-plane basis E (3, 2)."""
    n = plane_C[:3]
    a = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(n, a)
    e1 /= np.linalg.norm(e1)
    return -float(plane_C[3]) * n, np.column_stack([e1, np.cross(n, e1)])


def _hull(p: np.ndarray) -> np.ndarray:
    return cv2.convexHull(p.astype(np.float32)).reshape(-1, 2)  # type: ignore[no-any-return]


def _poly_area(p: np.ndarray) -> float:
    return float(abs(cv2.contourArea(p.astype(np.float32))))


def _intersect(a: np.ndarray, b: np.ndarray) -> tuple[float, np.ndarray | None]:
    """(area, polygon (k, 2) or None) of the intersection of two convex polygons (m, 2)."""
    area, poly = cv2.intersectConvexConvex(a.astype(np.float32), b.astype(np.float32))
    return float(area), (None if poly is None else poly.reshape(-1, 2).astype(np.float64))


def outline_footprint(hull_xy: np.ndarray, plane_C: np.ndarray, height_m: float) -> tuple[np.ndarray | None, float]:
    """(F (k, 3) in C or None when P_0 and P_h do not meet, the IoU of F's prism with the silhouette)."""
    rays = np.column_stack([hull_xy, np.ones(len(hull_xy))])
    o, E = _basis(plane_C)
    # in mm (plane) and thousandths (image): OpenCV's polygon routines work in float32
    p0 = (_on_plane(rays, plane_C, 0.0) - o) @ E * 1000.0
    ph = (_on_plane(rays, plane_C, height_m) - o) @ E * 1000.0
    _, F = _intersect(_hull(p0), _hull(ph))
    if F is None or len(F) < 3:
        return None, 0.0
    F_C = o + (F / 1000.0) @ E.T
    both = np.vstack([F_C, F_C + height_m * plane_C[:3]])
    pred = _hull(both[:, :2] / both[:, 2:3] * 1000.0)
    sil = _hull(hull_xy * 1000.0)
    inter, _ = _intersect(pred, sil)
    union = _poly_area(pred) + _poly_area(sil) - inter
    return F_C, (inter / union if union > 0 else 0.0)


def fit_height(hull_xy: np.ndarray, plane_C: np.ndarray, lo_m: float, hi_m: float, step_m: float = 0.002,
               fine_step_m: float = 0.00025) -> PrismFit | None:  # fmt: skip
    """The prism (module docstring) whose reprojection best matches the silhouette hull_xy, h searched
    on a grid of step_m over [lo_m, hi_m], then of fine_step_m around the best; None when no height
    gives a footprint."""
    hs = np.arange(lo_m, hi_m + 1e-12, step_m)
    ious = np.array([outline_footprint(hull_xy, plane_C, float(h))[1] for h in hs])
    if not np.any(ious > 0):
        return None
    k = int(np.argmax(ious))
    fine = np.arange(max(lo_m, hs[k] - step_m), min(hi_m, hs[k] + step_m) + 1e-12, fine_step_m)
    fi = np.array([outline_footprint(hull_xy, plane_C, float(h))[1] for h in fine])
    j = int(np.argmax(fi))
    h_best, best = float(fine[j]), float(fi[j])
    F, _ = outline_footprint(hull_xy, plane_C, h_best)
    assert F is not None
    # uncertainty: the coarse grid's heights within IOU_SLACK of the best, as a half-width
    near = np.concatenate([hs[ious >= best - IOU_SLACK], fine[fi >= best - IOU_SLACK]])
    half = 0.5 * float(near.max() - near.min()) if len(near) else step_m
    return PrismFit(F, h_best, best, max(half, fine_step_m))


def given_height(hull_xy: np.ndarray, plane_C: np.ndarray, height_m: float, height_std_m: float) -> PrismFit | None:
    """The prism of known height (from valid depth on the object) under the silhouette; None when the
    silhouette is lower than that height allows."""
    F, iou = outline_footprint(hull_xy, plane_C, height_m)
    return None if F is None else PrismFit(F, height_m, iou, height_std_m)


def centre_shift_per_height(hull_xy: np.ndarray, plane_C: np.ndarray, fit: PrismFit, dh_m: float = 0.002) -> float:
    """How far (m per m) the footprint's centroid moves when the height changes: the route's position
    uncertainty is this times the height's."""
    F2, _ = outline_footprint(hull_xy, plane_C, fit.height_m + dh_m)
    if F2 is None:
        return 1.0
    return float(np.linalg.norm(F2.mean(axis=0) - fit.footprint_C.mean(axis=0)) / dh_m)


def hull_rays(contour_px: np.ndarray, K: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """(m, 2) normalised undistorted coordinates of the convex hull of a distorted contour (n, 2) px."""
    hull = cv2.convexHull(contour_px.astype(np.float32)).reshape(-1, 1, 2).astype(np.float64)
    return cv2.undistortPoints(hull, K, dist).reshape(-1, 2)  # type: ignore[no-any-return]


def polygon_area_m2(poly_xy: np.ndarray) -> float:
    """Shoelace area of a (k, 2) polygon."""
    x, y = poly_xy[:, 0], poly_xy[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))
