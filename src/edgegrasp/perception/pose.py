"""Position, attitude and size of each segmented object, in the camera and then in the base frame.

The top face is the set of the object's pixels whose (filtered) height above the table lies within a
band of the highest (``SegmentConfig.top_band_m``, wider with noisy depth); h is their median height. Each top pixel's
undistorted ray is intersected with the plane parallel to the table at height h, so the face's shape
and centre come from pixels and calibration and depth noise enters only through h (band pixels lower
than h, a side face's top edge, meet the plane at their own height). The centre is the face's area
centroid: each pixel weighted by the patch of plane it sees, z^2 / |n . (u, v, 1)| per unit image area
(the Jacobian of P = z (u, v, 1) on the plane n . P + d = 0; a plain mean of the pixels would lean
towards the camera, where a face's pixels are denser). The slope of the raw
heights across the face gives the tilt. p_CO = top centre - h/2 n: O is the object's centre (n the
table normal). Yaw comes from the minimum-area rectangle of the top face in the
table plane (x_B, y_B): a box's yaw is known modulo pi/2, a cylinder's not at all (``round``).
X_BO = X_BC @ X_CO.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import cv2
import numpy as np

from edgegrasp.camera.calibration import CameraIntrinsics
from edgegrasp.frames import make_X, rot_z
from edgegrasp.meshes import polygon_area, principal_axes
from edgegrasp.perception import outline
from edgegrasp.perception.segment import Region, Segmentation, SegmentConfig, TableModel, median, quantile
from edgegrasp.scenario import ObjectSpec

_K3 = np.ones((3, 3), np.uint8)
_K5 = np.ones((5, 5), np.uint8)
SQUARE_TOL_M = 0.005  # a box whose sides differ by less than this is treated as square (yaw mod pi/2)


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
    # how it was located: "depth" (its top face's depth), "outline+depth" (depth missing on most of it:
    # the outline's rays met with the table plane, the height from the depth it has), "outline" (no
    # depth on it: the height fitted to the outline too); position_std_m: 1-sigma of p_BO's error the
    # route expects (pixel size, depth noise, the height's uncertainty through the outline's geometry) and,
    # given the camera pose's uncertainty (locate's X_BC_std), the calibration's
    route: str = "depth"
    position_std_m: float = math.nan
    # the outline seen from above (k, 2) in B's x, y (m), counter-clockwise: a prism's top face (its
    # convex hull, depth route), its footprint (convex, outline routes), an irregular object's
    # footprint (the contour of every raised pixel met with the plane at its height, projected along
    # the table's normal: not convex); None when not located
    outline_B_m: np.ndarray | None = None
    # irregular: the top band holds less than SegmentConfig.irregular_below of the raised pixels (not
    # a prism): p_BO is the footprint's area centroid at half the height, yaw and size its principal axes
    irregular: bool = False
    notes: tuple[str, ...] = ()  # reported, no reason to refuse (a tilted top)

    def outline_columns(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """(x values, y values) of outline_B_m, as the Parquet rows hold them; empty without one."""
        if self.outline_B_m is None:
            return (), ()
        return tuple(map(float, self.outline_B_m[:, 0])), tuple(map(float, self.outline_B_m[:, 1]))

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
    seg: Segmentation,
    intr: CameraIntrinsics,
    X_BC: np.ndarray,
    gripper_stroke_m: float = 0.085,
    cfg: SegmentConfig | None = None,
    X_BC_std: tuple[float, float] | None = None,
) -> list[Detection]:
    """One Detection per segmented region; what cannot be trusted is flagged with the reason. X_BC_std:
    the camera pose's 1-sigma (translation m, rotation rad: the hand-eye's jackknife spread); with
    cfg.calibration_in_std each position_std_m adds it (t, and r times the object's range, in
    quadrature), else position_std_m is perception's own."""
    cfg = cfg or SegmentConfig()
    band = max(cfg.top_band_m, 3.0 * seg.table.noise_m / seg.smooth_px)
    out = []
    for r in seg.regions:
        px = _region_heights(seg, r, cfg.min_depth_pixels)
        lost = px is None or float(px[-1]) > cfg.max_missing_fraction
        if cfg.outline_route and (r.route == "outline" or lost):
            d = _locate_outline(seg, r, intr, X_BC, band, gripper_stroke_m, cfg)
        else:
            d = None if px is None else _locate_region(seg, r, px, intr, X_BC, band, gripper_stroke_m, cfg)
        if d is not None:
            if X_BC_std is not None and cfg.calibration_in_std:
                range_m = float(np.linalg.norm(X_BC[:3, :3].T @ (d.p_BO_m - X_BC[:3, 3])))
                std = math.sqrt(d.position_std_m**2 + X_BC_std[0] ** 2 + (X_BC_std[1] * range_m) ** 2)
                d = dataclasses.replace(d, position_std_m=std)
            out.append(d)
    return out


def _locate_outline(seg: Segmentation, r: Region, intr: CameraIntrinsics, X_BC: np.ndarray, band_m: float,
                    gripper_stroke_m: float, cfg: SegmentConfig) -> Detection | None:  # fmt: skip
    """A region with depth missing on most of it, located from its outline (perception/outline.py):
    the height from the depth it has (the highest band of its valid heights, when at least
    min_depth_pixels stand above min_height_m), else fitted to the outline; None when no prism fits."""
    plane = seg.plane_C
    hull = outline.hull_rays(r.contour_px, intr.K, intr.dist)
    high = _surface_heights(seg, r, cfg)
    if len(high) >= cfg.min_depth_pixels:
        sel = high[high > quantile(high, cfg.top_quantile) - band_m]
        fit = outline.given_height(hull, plane, quantile(sel, 0.5), max(band_m / 2, seg.table.noise_m))
        route = "outline+depth"
    else:
        fit = outline.fit_height(hull, plane, cfg.min_height_m, cfg.max_height_m)
        route = "outline"
    if fit is None:
        return None
    R_BC, p_BC = X_BC[:3, :3], X_BC[:3, 3]
    F_B = fit.footprint_C @ R_BC.T + p_BC
    centre_B = _polygon_centroid(F_B)
    n_B = R_BC @ plane[:3]
    p_BO = centre_B + 0.5 * fit.height_m * n_B
    xy_mm = (F_B[:, :2] * 1000).astype(np.float32)
    yaw, length_mm, width_mm = long_side_yaw(xy_mm)
    is_round = float(cv2.contourArea(xy_mm) / max(length_mm * width_mm, 1e-9)) < cfg.round_below
    size = (length_mm / 1000, width_mm / 1000, fit.height_m)
    z = float(np.linalg.norm(fit.footprint_C.mean(axis=0)))
    pixel_m = z / float(intr.K[0, 0])
    shift = outline.centre_shift_per_height(hull, plane, fit)
    std = math.hypot(0.5 * pixel_m, math.hypot(shift, 0.5) * fit.height_std_m)
    conf = float(min(1.0, r.rectangularity) * fit.coverage)
    flags = list(_flags(r, size, conf, gripper_stroke_m, cfg, 0.0))
    if fit.height_std_m > cfg.max_height_std_m:
        flags.append(f"height uncertain (+-{fit.height_std_m * 1000:.0f} mm)")
    ys, xs = np.nonzero(r.mask)
    x0, y0, _, _ = r.roi
    centroid = (x0 + float(xs.mean()), y0 + float(ys.mean()))
    return Detection(centroid, r.area_px, p_BO, yaw, 0.0, size, is_round, conf, tuple(flags), r.contour_px,
                     route, std, _ccw(F_B[:, :2]))  # fmt: skip


def _ccw(P: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(P[::-1] if polygon_area(P) < 0 else P, np.float64)


def _surface_heights(seg: Segmentation, r: Region, cfg: SegmentConfig) -> np.ndarray:
    """(m,) heights above the table of the region's pixels that lie on a surface with depth (the pixel
    and its 8 neighbours have depth: not a flying pixel at an edge) above min_height_m."""
    x0, y0, x1, y1 = r.roi
    z = seg.depth_m[y0:y1, x0:x1]
    ok = cv2.erode((np.isfinite(z) & r.mask).astype(np.uint8), _K3, borderType=cv2.BORDER_CONSTANT, borderValue=0)
    if not ok.any():
        return np.zeros(0)
    h = seg.table.height_window_m(seg.depth_m, x0, y0, x1, y1)[ok > 0].astype(np.float64)
    return h[h > cfg.min_height_m]  # type: ignore[no-any-return]


def _polygon_centroid(P: np.ndarray) -> np.ndarray:
    """(3,) area centroid of a planar convex polygon (k, 3) (fan of triangles from its first vertex)."""
    a, b, c = P[0], P[1:-1], P[2:]
    w = np.linalg.norm(np.cross(b - a, c - a), axis=1)
    if w.sum() <= 0:
        return P.mean(axis=0)  # type: ignore[no-any-return]
    return (w[:, None] * (a + b + c) / 3.0).sum(axis=0) / w.sum()  # type: ignore[no-any-return]


def _locate_region(seg: Segmentation, r: Region, px: tuple[np.ndarray, ...], intr: CameraIntrinsics,
                   X_BC: np.ndarray, band_m: float, gripper_stroke_m: float,
                   cfg: SegmentConfig) -> Detection | None:  # fmt: skip
    """The region's object: its top face at the median height of its highest band of heights, each
    top pixel's ray met with the plane parallel to the table there (module docstring)."""
    idx, z, ys, xs, h, missing_a = px
    missing = float(missing_a)
    n_C, d_plane = seg.plane_C[:3], float(seg.plane_C[3])
    R_BC, p_BC = X_BC[:3, :3], X_BC[:3, 3]
    # the top face: the highest band of (filtered) heights; its height is their median
    sel = h > quantile(h, cfg.top_quantile) - band_m
    idx, z, fy, fx = idx[sel], z[sel], ys[sel], xs[sel]
    height = quantile(h[sel], 0.5)
    gain = seg.table.gain.ravel()[idx].astype(np.float64)
    # each top pixel's ray meets the plane parallel to the table at that height: the face's geometry
    # comes from pixels and the calibration, depth noise enters only through one median height
    # (a pixel of the band below the median height: the top edge of a side face seen beside the top, met
    # with the plane at its own height when cfg.band_own_height)
    top = _at_heights(seg, idx, np.minimum(h[sel], height) if cfg.band_own_height else height, gain)
    m = len(top)
    if cfg.area_weighted_centre:  # each pixel sees z^2 / |gain| of the plane (Jacobian of P = z (u, v, 1))
        w = np.abs(gain) ** -3.0  # z = (h - d) / gain, h one height
        centre_C = (w / w.sum()) @ top
    else:
        centre_C = np.full(m, 1.0 / m) @ top  # the top face's pixels' mean (as one product)
    p_BO = R_BC @ (centre_C - 0.5 * height * n_C) + p_BC
    # the face in the table plane's x_B, y_B, about its centre (m, 2)
    dxy = (top - centre_C) @ R_BC[:2].T
    xy_mm = ((dxy + (R_BC[:2] @ centre_C + p_BC[:2])) * 1000).astype(np.float32)
    tilt = _tilt_rad(dxy, z * gain)
    yaw, length_mm, width_mm, is_round, hull_mm = _outline(fy, fx, xy_mm, cfg)
    pad = cfg.edge_pad_m  # a pixel's worth at the edges
    size = (length_mm / 1000 + pad, width_mm / 1000 + pad, height)
    outline_B = hull_mm.reshape(-1, 2).astype(np.float64) / 1000
    # the footprint: every pixel with depth above the table, met with the plane at its (filtered)
    # height, seen along the table's normal (plane coordinates: independent of X_BC); a top band
    # holding few of those pixels is not a prism's top
    # the test: the share of the raised pixels in the top band (counts, not hulls: a hull grows with
    # every noisy height on the sides, whose rays meet the plane far out)
    raised = h > cfg.min_height_m
    n_raised = int(np.count_nonzero(raised))
    irregular = n_raised >= 3 and m < cfg.irregular_below * n_raised
    footprint = None
    # a prism's footprint lies under its top face: their centres (in the plane's coordinates) agree; not
    # tested on smoothed heights (noisy depth: the filter blurs the side faces' heights across the edges,
    # and a box's two centres drift up to 9.5 mm apart at 3x the nominal noise)
    gap_test = cfg.prism_gap_m > 0 and seg.smooth_px == 1
    pixel_m = median(z) / float(intr.K[0, 0])  # a pixel's side at the face's range
    if n_raised >= 3 and (irregular or gap_test):
        E = _plane_basis(n_C)
        foot_uv = _at_heights(seg, px[0][raised], h[raised]) @ E.T
        footprint = _footprint(foot_uv, pixel_m=pixel_m)
        irregular = irregular or float(np.linalg.norm(E @ centre_C - footprint[0])) > cfg.prism_gap_m
    if irregular:
        assert footprint is not None
        c_uv, outline_uv = footprint
        origin_C = -d_plane * n_C  # the plane's point nearest the camera
        on_plane_C = origin_C + c_uv @ E
        outline_B = ((origin_C + outline_uv @ E) @ R_BC.T + p_BC)[:, :2]
        is_round = False
        yaw, length_m, width_m = principal_axes(outline_B)
        if cfg.irregular_height_quantile > 0:  # its top is a peak, not a face: the band's median is below it
            height = quantile(h, cfg.irregular_height_quantile)
        p_BO = R_BC @ (on_plane_C + 0.5 * height * n_C) + p_BC
        size = (length_m, width_m, height)
    conf = float(min(1.0, r.rectangularity) * min(1.0, m / cfg.full_confidence_px) * (1.0 - missing))
    flags = _flags(r, size, conf, gripper_stroke_m, cfg, missing)
    if cfg.max_occluded_border > 0 and (hidden := _occluded_border(seg, r, cfg)) > cfg.max_occluded_border:
        flags = (*flags, f"partly hidden by a nearer surface ({hidden:.0%} of its border)")
    notes = (f"top tilted {math.degrees(tilt):.0f} deg",) if math.degrees(tilt) > cfg.max_tilt_deg else ()
    x0, y0, _, _ = r.roi
    centroid = (x0 + float(xs.sum()) / len(xs), y0 + float(ys.sum()) / len(ys))  # of the region's pixels
    # 1 sigma: half a pixel at the face's range and the depth noise through the face's median height
    std = math.hypot(0.5 * pixel_m, seg.table.noise_m / seg.smooth_px / math.sqrt(m))
    return Detection(centroid, r.area_px, p_BO, yaw, tilt, size, is_round, conf, flags, r.contour_px, "depth", std,
                     _ccw(outline_B), irregular, notes)  # fmt: skip


def _plane_basis(n: np.ndarray) -> np.ndarray:
    """(2, 3) orthonormal rows spanning the plane with unit normal n (3,)."""

    def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:  # np.cross costs ~20 us on two 3-vectors
        return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])

    a = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = cross(n, a)
    e1 /= np.linalg.norm(e1)
    return np.stack([e1, cross(n, e1)])


def _at_heights(seg: Segmentation, idx: np.ndarray, h_m: np.ndarray | float,
                gain: np.ndarray | None = None) -> np.ndarray:  # fmt: skip
    """(m, 3) in C: each pixel idx's (flat index) undistorted ray met with the plane parallel to the
    table at height h_m above it (one height, or one per pixel: a flying pixel's depth then does not
    move it along its ray); gain: the pixels' TableModel.gain as float64, when already at hand."""
    return _table_rays_at_heights(seg.table, idx, h_m, gain)


def _table_rays_at_heights(table: TableModel, idx: np.ndarray, h_m: np.ndarray | float,
                           gain: np.ndarray | None = None) -> np.ndarray:  # fmt: skip
    """_at_heights on the table model alone: (m, 3) in C, pixel idx's rays met with the planes at h_m."""
    if gain is None:
        gain = table.gain.ravel()[idx].astype(np.float64)
    t = (h_m - float(table.plane_C[3])) / gain
    P = np.empty((len(t), 3))
    np.multiply(table.rays.reshape(-1, 2)[idx], t[:, None], out=P[:, :2])
    P[:, 2] = t
    return P


FOOTPRINT_CELL_M = 0.001


def _footprint(xy: np.ndarray, pixel_m: float) -> tuple[np.ndarray, np.ndarray]:
    """((2,) area centroid, (k, 2) outline) of what the footprint points xy (m, 2) (plane coordinates)
    cover: a 1 mm raster of the points, each grown by half a pixel at its range (pixel_m), the
    largest connected part's cells and outer contour."""
    lo = xy.min(axis=0) - 0.005
    cells = np.floor((xy - lo) / FOOTPRINT_CELL_M).astype(np.int64)
    w, h = cells.max(axis=0) + 6
    mask = np.zeros((h, w), np.uint8)
    mask[cells[:, 1], cells[:, 0]] = 255
    r = max(1, round(0.5 * pixel_m / FOOTPRINT_CELL_M))
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    mask = cv2.morphologyEx(cv2.dilate(mask, k), cv2.MORPH_CLOSE, _K3)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    big = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA])) if n > 1 else 0
    part = (labels == big).astype(np.uint8)
    ys, xs = np.nonzero(part)
    c = lo + FOOTPRINT_CELL_M * (np.array([xs.mean(), ys.mean()]) + 0.5)
    cs, _ = cv2.findContours(part, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    return c, lo + FOOTPRINT_CELL_M * (max(cs, key=cv2.contourArea).reshape(-1, 2) + 0.5)


@dataclass(frozen=True)
class Footprint:
    """A raised blob seen from above (blob_footprints): the minimum-area rectangle of what it covers on
    the table plane, centre_B_m (3,) its centre on the plane in B (m), yaw_rad of its longer side about
    the table's normal in B ([0, pi)), length_m >= width_m, height_m above the table (the 0.99-quantile
    of its pixels' heights), pixels with depth."""

    centre_B_m: np.ndarray
    yaw_rad: float
    length_m: float
    width_m: float
    height_m: float
    pixels: int


def blob_footprints(depth_m: np.ndarray, intr: CameraIntrinsics, table: TableModel, X_BC: np.ndarray,
                    cfg: SegmentConfig | None = None) -> list[Footprint]:  # fmt: skip
    """The coarse route, for objects without a top face (an open tray: walls, a floor too low to tell
    from the table, handles): every blob of pixels more than min_height_m above the table inside its
    image region (a 3 x 3 opening, at least min_area_px), each pixel's ray met with the plane parallel to
    the table at the pixel's own height and projected along the normal (the footprint raster of
    irregular objects: 1 mm cells, half a pixel grown), its minimum-area rectangle. Largest first."""
    cfg = cfg or SegmentConfig()
    z = depth_m.astype(np.float32, copy=False)
    h_img = table.height_m(z)
    above = cv2.bitwise_and(cv2.compare(h_img, cfg.min_height_m, cv2.CMP_GT), table.region)  # type: ignore[call-overload]
    above = cv2.morphologyEx(above, cv2.MORPH_OPEN, _K3)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(above, connectivity=8)
    n_C, d = table.plane_C[:3], float(table.plane_C[3])
    E = _plane_basis(n_C)
    R_BC, p_BC = X_BC[:3, :3], X_BC[:3, 3]
    origin_C = -d * n_C
    out = []
    for i in range(1, n):
        if stats[i, cv2.CC_STAT_AREA] < cfg.min_area_px:
            continue
        ys, xs = np.nonzero(labels == i)
        zz = z[ys, xs].astype(np.float64)
        ok = np.isfinite(zz)
        if np.count_nonzero(ok) < cfg.min_depth_pixels:
            continue
        ys, xs, zz = ys[ok], xs[ok], zz[ok]
        hh = h_img[ys, xs].astype(np.float64)
        # each ray met with the plane at its pixel's height
        uv = _table_rays_at_heights(table, ys * h_img.shape[1] + xs, hh) @ E.T
        _, outline_uv = _footprint(uv, pixel_m=median(zz) / float(intr.K[0, 0]))
        rect = cv2.minAreaRect(outline_uv.astype(np.float32))
        (cu, cv), corners_uv = rect[0], cv2.boxPoints(rect).astype(np.float64)
        corners_B = (origin_C + corners_uv @ E) @ R_BC.T + p_BC
        yaw, length, width = long_side_yaw(corners_B[:, :2].astype(np.float32))
        centre_B = R_BC @ (origin_C + np.array([cu, cv]) @ E) + p_BC
        out.append(Footprint(centre_B, yaw, length, width, quantile(hh, 0.99), len(zz)))
    return sorted(out, key=lambda f: -f.pixels)


def _outline(fy: np.ndarray, fx: np.ndarray, xy_mm: np.ndarray,
             cfg: SegmentConfig) -> tuple[float, float, float, bool, np.ndarray]:  # fmt: skip
    """(yaw rad, length mm, width mm, round, its convex hull (k, 1, 2) float32 mm) of the top face from
    its outline pixels only: an interior pixel, surrounded by its 8 neighbours, stays inside their hull
    under the smooth pixel -> plane map."""
    ox, oy = int(fx.min()), int(fy.min())  # the face's bounding box (outside it the mask is 0 anyway)
    face = np.zeros((int(fy.max()) - oy + 1, int(fx.max()) - ox + 1), np.uint8)
    face[fy - oy, fx - ox] = 1
    inner = cv2.erode(face, _K3, borderType=cv2.BORDER_CONSTANT, borderValue=0)
    edge = inner[fy - oy, fx - ox] == 0
    hull_mm = cv2.convexHull(xy_mm[edge])
    yaw, length_mm, width_mm = long_side_yaw(hull_mm)
    if cfg.face_open:  # the sizes and the outline of the face opened by 3 x 3 (the yaw as before)
        opened = edge & (cv2.dilate(inner, _K3)[fy - oy, fx - ox] > 0)
        if np.count_nonzero(opened) >= 3:
            hull_mm = cv2.convexHull(xy_mm[opened])
            P = hull_mm.reshape(-1, 2).astype(np.float64)
            along, across = P @ np.array([math.cos(yaw), math.sin(yaw)]), P @ np.array([-math.sin(yaw), math.cos(yaw)])
            length_mm, width_mm = float(np.ptp(along)), float(np.ptp(across))
    roundness = float(cv2.contourArea(hull_mm) / max(length_mm * width_mm, 1e-9))  # disc pi/4
    return yaw, length_mm, width_mm, roundness < cfg.round_below, hull_mm


def _flags(r: Region, size_m: tuple[float, float, float], conf: float, gripper_stroke_m: float,
           cfg: SegmentConfig, missing: float) -> tuple[str, ...]:  # fmt: skip
    """Why a detection cannot be trusted (empty: it can). A tilted top is a note, not a flag."""
    flags = []
    if r.touches_border:
        flags.append("cut by the image border")
    if min(size_m[0], size_m[1]) > gripper_stroke_m:
        flags.append(f"too large for the gripper ({min(size_m[0], size_m[1]) * 1000:.0f} mm > stroke)")
    if missing > cfg.max_missing_fraction:
        flags.append(f"depth missing on {missing:.0%} of the region")
    if conf < cfg.min_confidence:
        flags.append(f"low confidence ({conf:.2f})")
    return tuple(flags)


def _occluded_border(seg: Segmentation, r: Region, cfg: SegmentConfig) -> float:
    """The fraction of a region's border (the pixels just outside it, with depth) where a surface at
    least occluder_step_m nearer to the camera than the region's own edge lies: something in front
    hides part of the object, so its outline and centre are not all seen."""
    x0, y0, _, _ = r.roi
    # the region's bounding box grown by 3 px (the 5 x 5 ring lies within 2 px), inside the ROI
    bx, by, bw, bh = cv2.boundingRect(r.mask.view(np.uint8))
    H, W = r.mask.shape
    cx0, cy0, cx1, cy1 = max(bx - 3, 0), max(by - 3, 0), min(bx + bw + 3, W), min(by + bh + 3, H)
    depth = seg.depth_m[y0 + cy0 : y0 + cy1, x0 + cx0 : x0 + cx1]
    mask = r.mask[cy0:cy1, cx0:cx1].view(np.uint8)  # 0 / 1
    ring = cv2.subtract(cv2.dilate(mask, _K5), mask)  # just outside
    edge = cv2.subtract(mask, cv2.erode(mask, _K5))  # just inside
    inner = depth[edge > 0]
    inner = inner[np.isfinite(inner)]
    outer = depth[ring > 0]
    outer = outer[np.isfinite(outer)]
    if len(inner) < 3 or len(outer) < 3:
        return 0.0
    return float(np.count_nonzero(outer < median(inner) - cfg.occluder_step_m)) / len(outer)


def _region_heights(seg: Segmentation, r: Region, min_pixels: int) -> tuple[np.ndarray, ...] | None:
    """(flat indices, depth z, row, column, height above the table) of the region's pixels with depth,
    and the fraction without; None when fewer than min_pixels have depth."""
    x0, y0, _, _ = r.roi
    W = seg.depth_m.shape[1]
    ys, xs = np.nonzero(r.mask)
    idx = (ys + y0) * W + (xs + x0)  # the region's pixels, flat indices into the full image
    depth_all = seg.depth_m.ravel()
    z = depth_all[idx].astype(np.float64)
    ok = np.isfinite(z)  # the height map has no NaN (missing depth reads as the table)
    missing = 1.0 - float(np.count_nonzero(ok)) / len(z)
    if missing > 0.0:
        idx, z, ys, xs = idx[ok], z[ok], ys[ok], xs[ok]
    if len(z) < min_pixels:
        return None
    if seg.height_m is None:  # float32 as TableModel.height_window_m computes it
        h = (depth_all[idx] * seg.table.gain.ravel()[idx] + np.float32(seg.plane_C[3])).astype(np.float64)
    else:  # filtered
        h = seg.height_m.ravel()[idx].astype(np.float64)
    return idx, z, ys, xs, h, np.array(missing)


def _tilt_rad(dxy: np.ndarray, z_gain: np.ndarray) -> float:
    """Least-squares slope of the raw heights z_gain (m,) across the face dxy (m, 2) (centred: a 2 x 2
    system; dxy sums to zero, so the heights need no centring), as a tilt angle."""
    S = dxy.T @ dxy
    b = dxy.T @ z_gain
    det = S[0, 0] * S[1, 1] - S[0, 1] ** 2
    if det > 1e-18 * max(S[0, 0] * S[1, 1], 1e-300):
        sx, sy = (S[1, 1] * b[0] - S[0, 1] * b[1]) / det, (S[0, 0] * b[1] - S[0, 1] * b[0]) / det
    else:  # a degenerate (line-like) face: no slope to speak of
        sx = sy = 0.0
    return math.atan(math.hypot(sx, sy))


def yaw_error_rad(obj: ObjectSpec, yaw_rad: float) -> float | None:
    """|yaw - truth| modulo the object's symmetry; None for a cylinder or a URDF object whose footprint
    is nearly as wide as long (its principal axes 1.25:1 or closer). Truth is the yaw of the longer side
    (x_O along size[0], or y_O when size[1] is longer), a URDF object's footprint's major axis."""
    if obj.kind == "urdf":
        a, length, width = principal_axes(obj.geometry().footprint_O_m)
        if length < 1.25 * width:
            return None
        truth, period = obj.yaw_rad + a, math.pi
    elif obj.kind != "box":
        return None
    else:
        lx, ly = obj.size_m[:2]
        truth = obj.yaw_rad + (math.pi / 2 if ly > lx else 0.0)
        period = math.pi / 2 if abs(lx - ly) < SQUARE_TOL_M else math.pi
    d = (yaw_rad - truth) % period
    return min(d, period - d)
