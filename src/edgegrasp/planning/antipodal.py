"""Antipodal closings for a parallel gripper on a perceived outline: where, along which direction and how
wide the fingers close on an object known only by its outline seen from above (any shape, not a box or
a cylinder).

A closing is a chord of the outline: the line through a point c (the centroid, or c moved +-offset
across the closing direction) along the closing direction n (sampled, and normal to each of the
outline's edges) meets the outline first and last at the two
contacts; its width is their distance, its centre their midpoint. It is antipodal when both contact
normals (the outward normals of the outline's edges there) lie within the friction cone about -+n:
|normal . n| >= cos(atan(mu)) (Nguyen, "Constructing force-closure grasps", IJRR 1988: two contacts
with opposed normals inside their friction cones close a planar grasp). Candidates are scored by that
alignment, the width's margin below the stroke, the centre's distance from the centroid (lifting off
centre tips the object) and the open fingers' clearance from the neighbours' outlines.

Everything is in B's x, y (m); the outline is a polygon (k, 2), either orientation, convex or not.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["AntipodalConfig", "Closing", "antipodal_closings", "chord", "point_polygon_distance", "preshape_opening_m"]


def preshape_opening_m(width_m: float, stroke_m: float, clearance_m: float) -> float:
    """The gripper's opening (m between the pads) before it closes on width_m: clearance_m a side, at
    most the stroke; 0 clearance: fully open."""
    return min(stroke_m, width_m + 2 * clearance_m) if clearance_m > 0 else stroke_m


@dataclass(frozen=True)
class AntipodalConfig:
    directions: int = 18  # closing directions sampled over [0, pi), besides the outline's edge normals
    offsets_m: tuple[float, ...] = (0.0, -0.008, 0.008)  # chords through the centroid and beside it
    friction: float = 0.8  # mu of the finger pads on the object (cone half-angle atan(mu) = 38.7 deg)
    finger_depth_m: float = 0.012  # the open finger's thickness beyond its contact (for the clearance)
    simplify_m: float = 0.002  # the outline's polygon is simplified to this before its normals are taken
    weight_alignment: float = 2.0
    weight_margin: float = 0.5
    weight_offset: float = 1.0
    weight_clearance: float = 0.5
    clearance_cap_m: float = 0.02

    def __post_init__(self) -> None:
        if self.directions < 1 or self.friction <= 0 or self.simplify_m < 0:
            raise ValueError("AntipodalConfig: directions >= 1, friction > 0 and simplify_m >= 0 are required")


@dataclass(frozen=True)
class Closing:
    """One closing: centre (2,) m in B, closing direction's yaw (rad, about z_B: the fingers move along
    (cos, sin)), width (m), alignment (min |normal . n| of the two contacts), the centre's distance from
    the centroid (m), the open fingers' clearance (m, capped), score (higher is better)."""

    centre_B_m: np.ndarray
    closing_yaw_rad: float
    width_m: float
    alignment: float
    offset_m: float
    clearance_m: float
    score: float


def _simplified(outline: np.ndarray, eps_m: float) -> np.ndarray:
    """The polygon with vertices closer than eps_m to the line of their neighbours dropped
    (Douglas-Peucker, OpenCV), at least a triangle."""
    import cv2

    if eps_m <= 0 or len(outline) <= 3:
        return outline
    scale = 1e4  # OpenCV's approxPolyDP takes float32 points; work in 0.1 mm units
    out = cv2.approxPolyDP((outline * scale).astype(np.float32).reshape(-1, 1, 2), eps_m * scale, True)
    out = out.reshape(-1, 2).astype(float) / scale
    return out if len(out) >= 3 else outline


Chord = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def chord(outline: np.ndarray, point: np.ndarray, n: np.ndarray) -> Chord | None:
    """The outline's first and last crossings of the line point + t n: (contact at min t, contact at
    max t, outward unit normal there, outward unit normal there), or None when the line misses it."""
    a = outline
    b = np.roll(outline, -1, axis=0)
    e = b - a
    # solve point + t n = a + s e for (t, s) on every edge: [n, -e] [t, s]^T = a - point
    det = n[0] * (-e[:, 1]) - n[1] * (-e[:, 0])
    ok = np.abs(det) > 1e-12
    if not np.any(ok):
        return None
    r = a - point
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (r[:, 0] * (-e[:, 1]) - r[:, 1] * (-e[:, 0])) / det
        s = (n[0] * r[:, 1] - n[1] * r[:, 0]) / det
    hit = ok & (s >= 0) & (s <= 1)
    if np.count_nonzero(hit) < 2:
        return None
    idx = np.flatnonzero(hit)
    i0, i1 = idx[np.argmin(t[idx])], idx[np.argmax(t[idx])]
    area2 = float(np.sum(a[:, 0] * b[:, 1] - b[:, 0] * a[:, 1]))  # > 0: counter-clockwise
    sign = 1.0 if area2 > 0 else -1.0
    normals = sign * np.column_stack([e[:, 1], -e[:, 0]]) / np.linalg.norm(e, axis=1)[:, None]
    return point + t[i0] * n, point + t[i1] * n, normals[i0], normals[i1]


def point_polygon_distance(p: np.ndarray, poly: np.ndarray) -> float:
    """Distance (m) from point p (2,) to the polygon's boundary, 0 inside it."""
    import cv2

    scale = 1e4
    contour = (poly * scale).astype(np.float32).reshape(-1, 1, 2)
    d = cv2.pointPolygonTest(contour, (float(p[0] * scale), float(p[1] * scale)), True)
    return max(0.0, -float(d) / scale)


def antipodal_closings(
    outline_B_m: np.ndarray,
    centroid_B_m: np.ndarray,
    width_limit_m: float,
    stroke_m: float,
    neighbours_B_m: Sequence[np.ndarray] = (),
    cfg: AntipodalConfig | None = None,
    preshape_clearance_m: float = 0.0,
) -> list[Closing]:
    """The antipodal closings of an outline (k, 2) about its centroid (2,), narrower than width_limit_m
    (the stroke minus a margin), best first (module doc); the open fingers stand half the opening from
    the centre: the width + 2 x preshape_clearance_m (0: stroke_m). Empty when none is antipodal within
    the width."""
    cfg = cfg or AntipodalConfig()
    poly = _simplified(np.asarray(outline_B_m, float), cfg.simplify_m)
    c0 = np.asarray(centroid_B_m, float)[:2]
    size = float(np.max(np.ptp(poly, axis=0)))
    cos_cone = math.cos(math.atan(cfg.friction))
    out: list[Closing] = []
    # sampled directions, and each edge's normal (a flat face closes best straight across it)
    e = np.roll(poly, -1, axis=0) - poly
    normals = np.mod(np.arctan2(e[:, 0], -e[:, 1]), math.pi)
    yaws = np.unique(np.round(np.concatenate([np.arange(cfg.directions) * math.pi / cfg.directions, normals]), 9))
    for yaw in map(float, yaws):
        n = np.array([math.cos(yaw), math.sin(yaw)])
        across = np.array([-n[1], n[0]])
        for off in cfg.offsets_m:
            hit = chord(poly, c0 + off * across, n)
            if hit is None:
                continue
            p0, p1, n0, n1 = hit
            width = float(np.linalg.norm(p1 - p0))
            align = min(float(-(n0 @ n)), float(n1 @ n))  # the first contact faces -n, the last +n
            if width > width_limit_m or align < cos_cone:
                continue
            centre = (p0 + p1) / 2
            offset = float(np.linalg.norm(centre - c0))
            # the open fingers' middles from the centre
            reach = preshape_opening_m(width, stroke_m, preshape_clearance_m) / 2 + cfg.finger_depth_m / 2
            fingers = (centre - reach * n, centre + reach * n)
            clearance = cfg.clearance_cap_m
            for other in neighbours_B_m:
                if len(other) >= 3:
                    clearance = min(clearance, *(point_polygon_distance(f, np.asarray(other, float)) for f in fingers))
            score = (cfg.weight_alignment * align + cfg.weight_margin * (width_limit_m - width) / width_limit_m
                     - cfg.weight_offset * offset / max(size / 2, 1e-3)
                     + cfg.weight_clearance * clearance / cfg.clearance_cap_m)  # fmt: skip
            out.append(Closing(centre, yaw, width, align, offset, clearance, score))
    out.sort(key=lambda g: (-g.score, g.closing_yaw_rad, g.offset_m))
    return out
