"""Geometry from an object's image outline where depth is missing (the paper's 2D route, made 3D by the
table plane).

An object standing on the table is modelled as a right prism: a convex footprint F in the table plane,
extruded by its height h along the table normal n. Its image silhouette is the convex hull of F's
projections at height 0 and at height h. Back-projecting the silhouette (its convex hull, sub-pixel,
undistorted) onto the plane at height 0 gives P_0 (F plus what the top hides behind it), onto the plane
at height h gives P_h (F plus the near side faces): F = P_0 n P_h. The near bottom edge bounds P_0 and
the far top edge bounds P_h, so along a line of sight every h fits (a taller, shorter object looks the
same); the lateral edges (the vertical edges of the prism, lines through the vertical vanishing point)
bound h from above: every lower prism (a wider footprint) reprojects onto the silhouette too, a taller
one cannot reach its lateral edges. ``fit_height`` takes the height where the silhouette's coverage
turns from flat to falling, unless the height is known from valid depth on the object (``given_height``).

Shapes: hull_xy (m, 2) float64 normalised image coordinates (x/z, y/z) in C; plane_C (4,) with
n . p + d = 0, n (unit) towards the camera, height above the table = n . p + d; footprints (k, 3) points
in C (m).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

SLIVER = 0.35  # a footprint narrower than this fraction of the lowest prism's: the fit ran out of it
FIT_SLACK = 0.01  # the tallest prism whose silhouette keeps this fraction of the observed one's area


@dataclass(frozen=True)
class PrismFit:
    """The prism that explains a silhouette: footprint_C (k, 3) m, in the table plane, in C; height_m; the
    fraction of the silhouette's area its reprojection covers (1: exact) and the height's 1-sigma (m)."""

    footprint_C: np.ndarray
    height_m: float
    coverage: float
    height_std_m: float


def _on_plane(rays: np.ndarray, plane_C: np.ndarray, h: float) -> np.ndarray:
    """(m, 3) points in C where rays (m, 3) meet the plane at height h above the table."""
    n, d = plane_C[:3], float(plane_C[3])
    t = (h - d) / (rays @ n)
    return rays * t[:, None]


def plane_basis(plane_C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """An origin (3,) on the plane and an orthonormal in-plane basis E (3, 2)."""
    n = plane_C[:3]
    a = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(n, a)
    e1 /= np.linalg.norm(e1)
    return -float(plane_C[3]) * n, np.column_stack([e1, np.cross(n, e1)])


def _hull(p: np.ndarray) -> np.ndarray:
    """(k, 2) float64 convex hull of (m, 2) points, the points themselves (cv2.convexHull picks them)."""
    idx = cv2.convexHull(p.astype(np.float32), returnPoints=False, clockwise=False).ravel().astype(np.intp)
    return p[idx]


def area(poly: np.ndarray) -> float:
    """Shoelace area of a (k, 2) polygon."""
    if len(poly) < 3:
        return 0.0
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * abs(float(x[:-1] @ y[1:] - y[:-1] @ x[1:] + x[-1] * y[0] - y[-1] * x[0]))


def clip_convex(subject: np.ndarray, clip: np.ndarray) -> np.ndarray:
    """(k, 2) intersection of a polygon with a convex counter-clockwise polygon (Sutherland-Hodgman in
    float64: exact where the two share edges, as P_0 and P_h do along the footprint's outline). Plain
    Python over the vertices: a dozen-vertex polygon clips ~10x faster than numpy's per-call overhead."""
    out = [(float(x), float(y)) for x, y in subject]
    cl = [(float(x), float(y)) for x, y in clip]
    for i, (ax, ay) in enumerate(cl):
        if not out:
            break
        bx, by = cl[(i + 1) % len(cl)]
        ex, ey = bx - ax, by - ay
        sides = [ex * (y - ay) - ey * (x - ax) for x, y in out]  # >= 0: inside (left of a -> b)
        if min(sides) >= 0:
            continue
        nxt: list[tuple[float, float]] = []
        n = len(out)
        for k in range(n):
            (px, py), sp = out[k], sides[k]
            (qx, qy), sq = out[(k + 1) % n], sides[(k + 1) % n]
            if sp >= 0:
                nxt.append((px, py))
            if (sp >= 0) != (sq >= 0):
                f = sp / (sp - sq)
                nxt.append((px + (qx - px) * f, py + (qy - py) * f))
        out = nxt
    return np.array(out) if out else np.zeros((0, 2))


class Silhouette:
    """One silhouette's back-projection P_0 (plane coordinates, mm, origin at the camera's foot on the
    table plane, where the plane at height h sees P_h = s P_0 with s = (d - h) / d, d the camera's height):
    every height's footprint from one hull."""

    def __init__(self, hull_xy: np.ndarray, plane_C: np.ndarray) -> None:
        rays = np.column_stack([hull_xy, np.ones(len(hull_xy))])
        self.o, self.E = plane_basis(plane_C)
        self.plane = plane_C
        self.p0 = _hull((_on_plane(rays, plane_C, 0.0) - self.o) @ self.E * 1000.0)
        self.area0 = area(self.p0)

    def footprint(self, height_m: float) -> tuple[np.ndarray | None, float]:
        """(F (k, 3) in C, or None when P_0 and P_h do not meet; the fraction of the silhouette's area the
        prism (F, height_m) back-projects onto). The prism's silhouette lies inside the observed one (F's
        points at 0 and at h project inside it, and it is convex), so the fraction is its coverage, 1 at
        most; measured on the table plane (a point at height h back-projects to q / s)."""
        s = (float(self.plane[3]) - height_m) / float(self.plane[3])
        if s <= 0:
            return None, 0.0
        F = clip_convex(self.p0, s * self.p0)
        if len(F) < 3:
            return None, 0.0
        pred = _hull(np.vstack([F, F / s]))
        F_C = self.o + (F / 1000.0) @ self.E.T
        return F_C, area(pred) / max(self.area0, 1e-30)

    def width_mm(self, height_m: float) -> float:
        """The footprint's width (its minimum-area rectangle's shorter side, mm) at height_m; 0 when none."""
        s = (float(self.plane[3]) - height_m) / float(self.plane[3])
        F = clip_convex(self.p0, s * self.p0) if s > 0 else np.zeros((0, 2))
        return 0.0 if len(F) < 3 else float(min(cv2.minAreaRect(F.astype(np.float32))[1]))


def outline_footprint(hull_xy: np.ndarray, plane_C: np.ndarray, height_m: float) -> tuple[np.ndarray | None, float]:
    """Silhouette(hull_xy, plane_C).footprint(height_m)."""
    return Silhouette(hull_xy, plane_C).footprint(height_m)


def _knee(hs: np.ndarray, cov: np.ndarray) -> tuple[float, float]:
    """(breakpoint, slope above it, coverage per m, > 0 falling) of the continuous two-segment least-
    squares line through (hs, cov) whose second segment falls faster than its first, the breakpoint
    tried at every inner sample."""
    best = (float(hs[-1]), 0.0, math.inf)
    for b in hs[1:-1]:
        A = np.column_stack([np.ones_like(hs), np.minimum(hs - b, 0.0), np.maximum(hs - b, 0.0)])
        coef, *_ = np.linalg.lstsq(A, cov, rcond=None)
        if coef[2] >= coef[1]:  # the coverage must fall faster above the height
            continue
        rms = float(np.sqrt(np.mean((A @ coef - cov) ** 2)))
        if rms < best[2]:
            best = (float(b), float(-coef[2]), rms)
    return best[0], best[1]


def fit_height(hull_xy: np.ndarray, plane_C: np.ndarray, lo_m: float, hi_m: float, step_m: float = 0.004,
               fine_m: float = 0.001) -> PrismFit | None:  # fmt: skip
    """The prism (module docstring) at the knee of the silhouette's coverage against the height: below
    the true height the coverage stays ~1 (lower prisms with wider footprints fit too: a silhouette
    bounds the height from above only), above it falls as a taller prism loses the lateral edges.
    The knee of a two-segment line fit on a grid of step_m over [lo_m, hi_m] (where the coverage is
    above 1 - 8 FIT_SLACK: far above the knee the fall curves), then of fine_m within a step of it.
    1-sigma of the height: FIT_SLACK over the fall's slope (a box seen face-on shows no lateral edge:
    its coverage falls slowly and its height is unsure), at least a coarse step. None when no height
    gives a footprint or the silhouette is no prism's."""
    sil = Silhouette(hull_xy, plane_C)
    hs = np.arange(lo_m, hi_m + 1e-12, step_m)
    cov = np.array([sil.footprint(float(h))[1] for h in hs])
    if cov[0] < 1.0 - 10 * FIT_SLACK:
        return None  # not a prism's silhouette even at the lowest height
    near = cov >= 1.0 - 8 * FIT_SLACK
    if np.count_nonzero(near) >= 4:
        k0, _ = _knee(hs[near], cov[near])
    else:
        k0 = float(hs[np.argmax(~near)])
    fine = np.arange(max(lo_m, k0 - step_m), min(hi_m, k0 + step_m) + 1e-12, fine_m)
    cf = np.array([sil.footprint(float(h))[1] for h in fine])
    both = np.argsort(np.concatenate([hs[near], fine]))
    h_all, c_all = np.concatenate([hs[near], fine])[both], np.concatenate([cov[near], cf])[both]
    h, fall = _knee(h_all, c_all) if len(h_all) >= 4 else (k0, 0.0)
    std = FIT_SLACK / fall if fall > 0 else hi_m - lo_m
    if sil.width_mm(h) < SLIVER * sil.width_mm(lo_m):
        # the knee is where the footprint runs out (a sliver), not a lateral edge (a box seen face-on
        # shows none): every height up to it fits; the middle of them, with a uniform spread
        h, std = 0.5 * (lo_m + h), max(std, (h - lo_m) / (2 * math.sqrt(3)))
    F, c = sil.footprint(h)
    if F is None:
        return None
    return PrismFit(F, h, c, float(min(max(std, step_m), hi_m - lo_m)))


def given_height(hull_xy: np.ndarray, plane_C: np.ndarray, height_m: float, height_std_m: float) -> PrismFit | None:
    """The prism of known height (from valid depth on the object) under the silhouette; None when no
    footprint fits under it."""
    F, c = outline_footprint(hull_xy, plane_C, height_m)
    return None if F is None else PrismFit(F, height_m, c, height_std_m)


def centre_shift_per_height(hull_xy: np.ndarray, plane_C: np.ndarray, fit: PrismFit, dh_m: float = 0.002) -> float:
    """How far (m per m) the footprint's centroid moves when the height changes: the route's position
    uncertainty is this times the height's."""
    F2, _ = outline_footprint(hull_xy, plane_C, max(fit.height_m - dh_m, 1e-4))
    if F2 is None:
        return 1.0
    return float(np.linalg.norm(F2.mean(axis=0) - fit.footprint_C.mean(axis=0)) / dh_m)


def hull_rays(contour_px: np.ndarray, K: np.ndarray, dist: np.ndarray, tol_px: float = 0.2) -> np.ndarray:
    """(m, 2) normalised undistorted coordinates of the convex hull of a distorted contour (n, 2) px,
    its vertices thinned where they lie within tol_px of a straight hull edge (Douglas-Peucker)."""
    hull = cv2.convexHull(contour_px.astype(np.float32))
    hull = cv2.approxPolyDP(hull, tol_px, True).reshape(-1, 1, 2).astype(np.float64)
    return cv2.undistortPoints(hull, K, dist).reshape(-1, 2)  # type: ignore[no-any-return]
