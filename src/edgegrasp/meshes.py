"""The geometry of objects named by a URDF file: what the scenario, the truth and the planners need of
a shape nobody here designed (pybullet_data's random_urdfs, a user's own object).

An object's URDF has one link L whose visual geometry is meshes (Wavefront .obj, ``scale`` and
``origin`` applied) and/or boxes, cylinders and spheres. The object rests on the table with L turned by
R_rest (roll, pitch, yaw about L's fixed axes, ObjectSpec.rest_rpy_rad); its frame O (the scenario's
object frame, z up) sits above the area centroid of the rested shape's footprint (its vertical
projection, every triangle filled), half its height above the table, so O means for an irregular object what it
means for a box: the footprint's centre at mid height. X_OL places the link in O.
"""

from __future__ import annotations

import functools
import math
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from edgegrasp.frames import make_X

__all__ = [
    "RANDOM_URDFS", "ObjectGeometry", "convex_hull_2d", "footprint_raster", "object_geometry", "polygon_area",
    "principal_axes", "resolve_urdf", "rpy_R",
]  # fmt: skip

RANDOM_URDFS = 1000  # pybullet_data/random_urdfs/000 .. 999
_RANDOM = re.compile(r"^random_urdfs/(\d+)$")


def random_urdfs_dir() -> Path:
    import pybullet_data  # a data package (paths only), not the simulator

    return Path(pybullet_data.getDataPath()) / "random_urdfs"


def resolve_urdf(ref: str) -> Path:
    """The URDF file a scenario names: ``random_urdfs/N`` (0 <= N < 1000, pybullet_data's procedurally
    generated shapes) or a path to a .urdf file. ValueError naming the problem."""
    m = _RANDOM.match(ref)
    if m:
        i = int(m.group(1))
        if not 0 <= i < RANDOM_URDFS:
            raise ValueError(f"random_urdfs index {i} out of range 0 .. {RANDOM_URDFS - 1}")
        return random_urdfs_dir() / f"{i:03d}" / f"{i:03d}.urdf"
    p = Path(ref).expanduser()
    if p.suffix.lower() != ".urdf":
        raise ValueError(f"urdf {ref!r} is neither random_urdfs/N nor a path to a .urdf file")
    if not p.is_file():
        raise ValueError(f"urdf file {ref} does not exist")
    return p


def rpy_R(rpy: tuple[float, float, float] | np.ndarray) -> np.ndarray:
    """(3, 3) R = Rz(yaw) Ry(pitch) Rx(roll): URDF's and PyBullet's fixed-axis roll, pitch, yaw."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])  # fmt: skip


def _floats(text: str | None, n: int, default: float) -> np.ndarray:
    vals = [float(v) for v in (text or "").split()] or [default] * n
    if len(vals) == 1 and n > 1:
        vals *= n
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise ValueError(f"expected {n} numbers, got {text!r}")
    return np.array(vals)


def _obj_mesh(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """((n, 3) vertices, (m, 3) triangle indices) of a Wavefront .obj file (polygons fanned)."""
    try:
        lines = path.read_text(errors="replace").splitlines()
    except OSError as exc:
        raise ValueError(f"cannot read mesh {path}: {exc.strerror or exc}") from None
    v = [ln.split()[1:4] for ln in lines if ln.startswith("v ")]
    if not v:
        raise ValueError(f"mesh {path} has no vertices")
    try:
        V = np.array(v, float)
    except ValueError:
        raise ValueError(f"mesh {path}: a vertex line is not three numbers") from None
    if V.ndim != 2 or V.shape[1] != 3 or not np.isfinite(V).all():
        raise ValueError(f"mesh {path}: a vertex line is not three finite numbers")
    tris = []
    for ln in lines:
        if ln.startswith("f "):
            try:
                ids = [int(t.split("/")[0]) for t in ln.split()[1:]]
            except ValueError:
                raise ValueError(f"mesh {path}: a face line's vertex indices are not integers") from None
            ids = [i - 1 if i > 0 else len(V) + i for i in ids]
            tris += [(ids[0], ids[k], ids[k + 1]) for k in range(1, len(ids) - 1)]
    F = np.array(tris, np.int64).reshape(-1, 3)
    if len(F) and (F.min() < 0 or F.max() >= len(V)):
        raise ValueError(f"mesh {path} has a face with a vertex index out of range")
    return V, F


def _geometry_part(geom: ET.Element, folder: Path) -> tuple[np.ndarray, np.ndarray | None]:
    """One URDF <geometry> in its own frame: (points (n, 3), triangles (m, 3) or None for a convex
    primitive, its points spanning it: corners, 64 rim points per circle)."""
    child = next(iter(geom), None)
    if child is None:
        raise ValueError("a <geometry> without a shape")
    a = np.linspace(0, 2 * math.pi, 64, endpoint=False)
    if child.tag == "mesh":
        name = child.get("filename", "")
        path = folder / name.removeprefix("package://")
        if path.suffix.lower() != ".obj":
            raise ValueError(f"mesh {name!r}: only Wavefront .obj meshes are read")
        V, F = _obj_mesh(path)
        return V * _floats(child.get("scale"), 3, 1.0), F
    if child.tag == "box":
        h = _floats(child.get("size"), 3, 0.0) / 2
        return np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h, None
    if child.tag == "cylinder":
        r, ln = float(child.get("radius", "0")), float(child.get("length", "0"))
        ring = np.column_stack([r * np.cos(a), r * np.sin(a)])
        return np.vstack([np.column_stack([ring, np.full(64, z)]) for z in (-ln / 2, ln / 2)]), None
    if child.tag == "sphere":
        r = float(child.get("radius", "0"))
        el = np.linspace(-math.pi / 2, math.pi / 2, 17)
        return np.array([[r * math.cos(e) * math.cos(t), r * math.cos(e) * math.sin(t), r * math.sin(e)]
                         for e in el for t in a]), None  # fmt: skip
    raise ValueError(f"unknown geometry <{child.tag}>")


def urdf_parts_L(path: Path) -> list[tuple[np.ndarray, np.ndarray | None]]:
    """The visual geometry of a one-link URDF in its link frame L (m): (points, triangles or None) per
    <visual> (_geometry_part)."""
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise ValueError(f"urdf file {path} cannot be read: {exc}") from None
    links = root.findall("link")
    if len(links) != 1:
        raise ValueError(f"urdf file {path} has {len(links)} links; an object is one rigid link")
    visuals = links[0].findall("visual") or links[0].findall("collision")
    if not visuals:
        raise ValueError(f"urdf file {path}: its link has no visual or collision geometry")
    parts = []
    for vis in visuals:
        geom = vis.find("geometry")
        if geom is None:
            raise ValueError(f"urdf file {path}: a <visual> without <geometry>")
        org = vis.find("origin")
        xyz = _floats(org.get("xyz") if org is not None else None, 3, 0.0)
        rpy = _floats(org.get("rpy") if org is not None else None, 3, 0.0)
        try:
            local, tris = _geometry_part(geom, path.parent)
        except ValueError as exc:
            raise ValueError(f"urdf file {path}: {exc}") from None
        parts.append((local @ rpy_R(rpy).T + xyz, tris))
    return parts


FOOTPRINT_CELLS = 2000  # the footprint's raster: at most this many cells a side, 0.25 mm at most


def footprint_raster(parts: list[tuple[np.ndarray, np.ndarray | None]]) -> tuple[np.ndarray, float, np.ndarray]:
    """The vertical projection of parts (points (n, 3) in a z-up frame, triangles or None: convex) as
    a raster: (uint8 mask, cell size m, (2,) x, y of cell (0, 0)'s centre), every triangle (a convex
    part's hull) filled. OpenCV fills the cells from edge to edge inclusive: the area is half a cell
    too large all round, the centroid unbiased."""
    P = np.vstack([p for p, _ in parts])[:, :2]
    lo, hi = P.min(axis=0), P.max(axis=0)
    cell = max(2.5e-4, float((hi - lo).max()) / (FOOTPRINT_CELLS - 4))
    origin = lo - 2 * cell
    n = np.ceil((hi - origin) / cell).astype(int) + 3
    mask = np.zeros((n[1], n[0]), np.uint8)
    shift = 4  # sub-cell vertex positions (1/16 cell)

    def fix(xy: np.ndarray) -> np.ndarray:
        return np.round((xy - origin) / cell * (1 << shift)).astype(np.int32)

    for pts, tris in parts:
        if tris is None:
            cv2.fillConvexPoly(mask, fix(convex_hull_2d(pts[:, :2])), 1, cv2.LINE_8, shift)
        else:
            for tri in fix(pts[:, :2])[tris]:
                cv2.fillConvexPoly(mask, tri, 1, cv2.LINE_8, shift)
    return mask, cell, origin


@dataclass(frozen=True)
class ObjectGeometry:
    """A rested URDF shape: size_m (x, y, z extents in O, m), X_OL (4, 4) the link in O, footprint_O_m
    (k, 2) the convex hull of its vertical projection in O's x, y (counter-clockwise; O above the
    projection's own area centroid, not the hull's)."""

    size_m: tuple[float, float, float]
    X_OL: np.ndarray
    footprint_O_m: np.ndarray


@functools.lru_cache(maxsize=4096)
def object_geometry(urdf: str, scale: float, rest_rpy_rad: tuple[float, float, float]) -> ObjectGeometry:
    """The geometry of the URDF object ``urdf`` scaled by ``scale`` and turned by rest_rpy_rad (module
    docstring: O above the area centroid of its footprint, rasterised at <= 0.25 mm); ValueError naming
    what cannot be read."""
    R = rpy_R(rest_rpy_rad)
    parts = [((pts * scale) @ R.T, tris) for pts, tris in urdf_parts_L(resolve_urdf(urdf))]
    P = np.vstack([p for p, _ in parts])
    mask, cell, origin = footprint_raster(parts)
    ys, xs = np.nonzero(mask)
    if len(xs) == 0 or not np.isfinite(P).all():
        raise ValueError(f"{urdf}: its geometry covers no area seen from above")
    c = origin + cell * np.array([xs.mean(), ys.mean()])
    z0, z1 = float(P[:, 2].min()), float(P[:, 2].max())
    p_OL = np.array([-c[0], -c[1], -z0 - (z1 - z0) / 2])
    lo, hi = P[:, :2].min(axis=0) - c, P[:, :2].max(axis=0) - c
    size = (float(hi[0] - lo[0]), float(hi[1] - lo[1]), z1 - z0)
    return ObjectGeometry(size, make_X(R, p_OL), convex_hull_2d(P[:, :2]) - c)


def convex_hull_2d(P: np.ndarray) -> np.ndarray:
    """(k, 2) convex hull of points P (n, 2), counter-clockwise, float64 (Andrew's monotone chain)."""
    pts = np.unique(np.asarray(P, np.float64), axis=0)  # sorted by x, then y
    if len(pts) < 3:
        return pts

    def half(seq: np.ndarray) -> list[np.ndarray]:
        out: list[np.ndarray] = []
        for p in seq:
            while (
                len(out) >= 2
                and (out[-1][0] - out[-2][0]) * (p[1] - out[-2][1]) - (out[-1][1] - out[-2][1]) * (p[0] - out[-2][0])
                <= 0
            ):
                out.pop()
            out.append(p)
        return out

    lower, upper = half(pts), half(pts[::-1])
    return np.array(lower[:-1] + upper[:-1])


def polygon_area(P: np.ndarray) -> float:
    """Signed area of a polygon (k, 2) (positive counter-clockwise)."""
    x, y = P[:, 0], P[:, 1]
    return float((x * _next(y) - _next(x) * y).sum() / 2)


def _next(a: np.ndarray) -> np.ndarray:
    """np.roll(a, -1) of a 1-D array (the next vertex of each), without np.roll's ~20 us a call."""
    out = np.empty_like(a)
    out[:-1], out[-1:] = a[1:], a[:1]
    return out


def principal_axes(P: np.ndarray) -> tuple[float, float, float]:
    """(yaw rad in [0, pi) of the major axis, length, width) of a simple polygon P (k, 2): the axes of
    its area's second moments (the shoelace's moment sums), its extents along them (P's units)."""
    if polygon_area(P) < 0:
        P = P[::-1]
    x, y = P[:, 0] - P[:, 0].mean(), P[:, 1] - P[:, 1].mean()
    xn, yn = _next(x), _next(y)
    cross = x * yn - xn * y
    a = cross.sum() / 2
    if abs(a) < 1e-15:
        return 0.0, 0.0, 0.0
    cx, cy = ((x + xn) * cross).sum() / (6 * a), ((y + yn) * cross).sum() / (6 * a)
    ixx = (cross * (y**2 + y * yn + yn**2)).sum() / 12 - a * cy**2  # integral of y^2 about the centroid
    iyy = (cross * (x**2 + x * xn + xn**2)).sum() / 12 - a * cx**2
    ixy = (cross * (x * yn + 2 * x * y + 2 * xn * yn + xn * y)).sum() / 24 - a * cx * cy
    yaw = 0.5 * math.atan2(2 * ixy, iyy - ixx) % math.pi  # the axis of the least moment about it
    u = np.array([math.cos(yaw), math.sin(yaw)])
    v = np.array([-u[1], u[0]])
    along, across = P @ u, P @ v
    return yaw, float(along.max() - along.min()), float(across.max() - across.min())
