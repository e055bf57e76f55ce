"""The paper's contour-extraction pipeline (it used Halcon), one OpenCV function per step.

The camera is fixed, so what it knows about the empty scene is estimated once (``table_model``): the
table plane in C (RANSAC), the table's image region, the table's colour range in HSV and, per pixel,
the undistorted ray. Per frame (``segment``), with H x W the distorted image as the camera delivers it:

1. grey -> RGB -> HSV (the paper's route), per ROI. Undistortion is applied to geometry, not to pixels: every
   pixel's ray comes from the calibrated intrinsics (cv2.undistortPoints, once), so depth becomes
   points in C without resampling the images (the undistorted image is produced for --debug-images);
2. coarse positioning, over the whole image: height above the table plane from depth (so objects
   coloured like the table are found too, and light does not matter), inside the table's region;
3. fine positioning: an ROI around each rough region, a threshold just above the table's local
   level there (its median height around the region), united with the
   pixels whose chroma (hue, saturation: inRange on the table's range) is unlike the table's within
   grow_px of the rough region (the side faces' lowest millimetres; shadows keep the table's chroma);
4. connected regions (the external contours of the rough mask), a structuring element, opening and
   dilation -> mask A;
5. region features (area, rectangularity, width, height, colour statistics) decide which regions
   are objects -> mask B;
6. C = A and B; 3D edges (height jumps) and hue edges cut touching objects apart; a region that
   still holds two top faces (flush side faces of one colour) is split by a watershed on the height
   map grown from the tops; specks are dropped;
7. the contours of C, refined to sub-pixel edges along their normals on the colour-distance image.

Every intermediate image is kept in ``Segmentation.debug`` when asked for.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import cv2
import numpy as np

from edgegrasp.camera.calibration import CameraIntrinsics
from edgegrasp.perception.outline import plane_basis


@dataclass(frozen=True)
class SegmentConfig:
    min_height_m: float = 0.008  # a pixel at least this far above the table plane belongs to an object
    plane_inlier_m: float = 0.004
    ransac_iterations: int = 200
    min_area_px: int = 80
    max_area_px: int = 20_000
    min_rectangularity: float = 0.55  # region area / min-area-rectangle area
    min_rectangularity_top: float = 0.3  # ... for a region with a top face of its own (irregular shapes)
    min_width_px: float = 8.0  # thinner regions are edges and slivers, not 3 cm objects
    # the pixel footprint at the table (mm) the three sizes above are meant at: the default camera's (fx
    # 600 px, the table 0.89 m away on the optical axis); other cameras and ranges scale them (at_pixel_scale)
    reference_mm_per_px: float = 1.48
    # the robot flood (_Flood) stops where Lab changes more than this within 3 x 3 (0: it does not): an
    # object lying against the robot's mount is another surface (measured on a real frame)
    flood_colour_edge: int = 50
    max_height_m: float = 0.20  # taller than this above the table: the robot, not an object (a box on end: 0.16)
    depth_edge_m: float = 0.006  # a height step this large between neighbours separates two objects
    flat_tol_m: float = 0.003  # a top face: the filtered height varies less than this over 5 x 5 px
    top_min_height_m: float = 0.010  # ... and stands this far above the table's local level
    sloped_tol_m: float = 0.006  # a region without a level top may have a sloped one (varies this little)
    merge_facets: bool = True  # a facet without a level top joins a touching region of its colour (_merge_facets)
    facet_hue: int = 10  # ... of its colour: mean hues within this (OpenCV units), or values within 3x it
    whole_blob_max_rest: float = 0.15  # ... or none, when nothing else was cut from its blob (_whole_blob; 0: off)
    # an open container (a cup, a bowl) seen from above: its floor at the table's level is a hole in mask
    # A inside its rim; a hole ringed by a raised rim of its own colour is the container's, carved out
    # with its rim as one region (_containers; False: recordings before)
    containers: bool = True
    rim_tol_m: float = 0.015  # ... whose rim is as high all around, within this
    # touching objects of one colour and height share one top face; it is cut where a thin dark crease
    # crosses it (the shadowed gap between two flush boxes: brightness's 3 x 3 black-hat above seam_value;
    # 0: off) or at a neck (two concavities at least neck_depth_px deep facing each other: a cylinder
    # against a box; 0: off), when the cut leaves two convex pieces (_cut_tops)
    seam_value: int = 12
    neck_depth_px: float = 3.0
    # ... and a neck's two pieces stand at two levels this far apart (their median heights): one
    # object's lobes share one top (a T-shaped flat shape: two rectangles, one level); 0: any
    neck_step_m: float = 0.0006
    # a top face of min_area_px / 8 to / 4 pixels splits its region too when it lies this much above or
    # below every larger one (a 23 mm cylinder's top, foreshortened to ~18 px far from the camera, 8 mm
    # above a touching box's: clutter scene 60, seen as one 117 x 62 mm object); 0: min_area_px / 4 only
    small_top_step_m: float = 0.005
    # ... but top faces of one colour part their region only when each is regular, a rectangle or a disc
    # (area over its minimum-area rectangle's or enclosing circle's at least this, and convex): separate
    # boxes and cylinders have such tops; an irregular shape's several levels are one colour and ragged
    # (shapes_tune's 50 frames: 16 phantom pieces -> 7, clutter's unchanged; 0.8 parted 4 clutter
    # objects fewer). 0: any (recordings before)
    same_colour_split_regular: float = 0.7
    # ... and a raised pixel whose point, dropped onto the table plane, lies within this of one top face's
    # footprint (its hull in the plane) and UNDER_TOP_MARGIN_M nearer to it than to any other's belongs to
    # that face's object before the watershed runs: a wall stands under its top's edge. Without it the
    # watershed gives the lower object of a touching pair the taller one's lower side face (a 35 mm box
    # against a 70 mm one: 61 x 49 mm for 50 x 36). On clutter's 50 suite frames with 6 mm: sizes' p95
    # error 6.5 -> 3.5 mm, positions' 4.7 -> 3.7 mm, 2 objects more found. Off (0) by default: on the
    # clear task's 100 clutter scenes it removed 698 objects against 721 (refusals 22 -> 35, arm contacts
    # 19 -> 53 samples), not understood yet (a first version also claimed the bin's wall: fixed)
    under_top_reach_m: float = 0.0
    hue_edge: int = 20  # a hue step this large (OpenCV units, 0..179) between saturated neighbours too
    sat_edge: tuple[int, int, int] = (110, 45, 60)  # (high, low, min value): a saturated | grey step, both lit (0: off)
    roi_margin_px: int = 8
    grow_px: int = 3
    fine_height_m: float = 0.005  # fine positioning: this far above the table's local level
    kernel_px: int = 3
    colour_k_sigma: float = 5.0  # the table's colour range: median +- k sigma (with floors below)
    subpixel: bool = True
    seed: int = 0
    # locating (perception/pose.py): the top face is the band of heights within top_band_m (wider with
    # noisy depth) of the top_quantile height; a region needs min_depth_pixels with depth
    top_band_m: float = 0.004
    top_quantile: float = 0.95
    # the top face's centre is its area centroid (each pixel weighted by the patch of the face it sees,
    # z^2 / |n . ray|: a plain mean of pixels leans towards the camera, where pixels are denser: 2.2 mm on
    # 10-14 cm boxes); False: the plain mean (recordings before)
    area_weighted_centre: bool = True
    # a top-band pixel lower than the face's height (the side face's top millimetres the band takes in)
    # meets the plane at its own height, not the face's (where its ray would lie beyond the edge)
    band_own_height: bool = True
    # the top face's sizes and outline from its pixels opened by 3 x 3 (its yaw from them all): depth noise
    # lets single side-face pixels into the band beyond the edge, and the hull takes each (boxes' length
    # and width on 12 easy scenes, no pad: +1.7 mm median with the suite's noise, +0.1 mm without;
    # opened +0.9-1.2 mm; positions and yaws unchanged). False: as recordings before
    face_open: bool = True
    # position_std_m includes the camera pose's uncertainty when locate is given it (False: perception's
    # own only, as recordings before did)
    calibration_in_std: bool = True
    min_depth_pixels: int = 10
    round_below: float = 0.85  # hull area / min-area rectangle below this: round (a disc is pi/4)
    # added to length and width (recordings before: 0.002, "a pixel's worth at the edges"): the simulated
    # frames show no such loss (box sizes +0.1 mm median without noise and pad), and a pad on top of the
    # noise's bias made every box 3-4 mm larger than it is
    edge_pad_m: float = 0.0
    max_tilt_deg: float = 10.0  # a top face tilted more than this: noted (Detection.notes), not refused
    irregular_below: float = 0.3  # the top band holds less of the raised pixels than this: not a prism
    # ... nor when its footprint's area centroid lies more than this from its top face's centre (both in
    # the table plane): a flat top over a wider or offset base (measured on shapes_tune frames: such
    # shapes' top-face centres were 6 mm from the truth, their footprints' 0.9 mm; boxes and cylinders
    # keep the two within 2.2 mm, p95); with noisy depth (smoothed heights) not tested. 0: off, the default:
    # on the clear task's first 25 held-back shapes scenes 3 mm grasped 3 fewer objects and one attempt
    # touched a neighbour for 366 samples (not understood yet); it also costs ~3 ms a clutter frame
    prism_gap_m: float = 0.0
    # ... whose height is this quantile of its raised pixels' heights (a peak; 0: the band's median, as
    # for a prism's face: recordings before; that read shapes 4.2 mm low on average)
    irregular_height_quantile: float = 0.99
    max_missing_fraction: float = 0.3  # flagged when depth is missing on more of the region
    max_occluded_border: float = 0.25  # flagged when more of its border lies behind a nearer surface (0: off)
    occluder_step_m: float = 0.02  # ... a surface this much nearer to the camera than the region's edge
    # the table's image region: plane-height bands thinner than this (px) are not the table (_table_region)
    table_open_px: int = 21
    full_confidence_px: int = 50  # top-face pixels for full confidence (fewer scale it down)
    min_confidence: float = 0.5  # flagged below
    # where depth is missing (perception/outline.py): found by colour and brightness against the table,
    # located from the outline; dark_ratio / bright_ratio of the table's shadowed / lit brightness
    outline_route: bool = True
    dark_ratio: float = 0.7
    bright_ratio: float = 1.3
    max_height_std_m: float = 0.01  # an outline-located object whose height is less sure: flagged


@dataclass(frozen=True)
class TableModel:
    """What the fixed camera knows about its empty scene. plane_C (4,): n . p + d = 0 in C, n towards the
    camera (m); region (H, W) uint8, 255 inside the table's image region; hsv_ranges: inclusive HSV boxes
    of table-like colour; rays (H, W, 2) float32: undistorted normalised coordinates (x/z, y/z) of each
    distorted pixel; gain (H, W) float32 = n . (x/z, y/z, 1), so height above the table = z * gain + d."""

    plane_C: np.ndarray
    region: np.ndarray
    hsv_ranges: tuple[tuple[tuple[int, int, int], tuple[int, int, int]], ...]
    table_rgb: tuple[float, float, float]
    rays: np.ndarray
    gain: np.ndarray
    noise_m: float = 0.0  # robust std of the table's heights about its plane (MAD x 1.4826), raw depth
    # (H, W) uint8 255 on the table's own holes: where its model frame had no depth along the region's
    # border (the far edge's stereo shadow, grazing rims), never an object by itself; None: no holes
    holes: np.ndarray | None = None

    def to_json_dict(self) -> dict:
        """The estimated parts (plane, region as its convex polygon, colour ranges, noise); the rays
        and gain follow from the intrinsics."""
        contours, _ = cv2.findContours(self.region, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        hull = cv2.convexHull(max(contours, key=cv2.contourArea)).reshape(-1, 2).tolist() if contours else []
        d = {"plane_C": self.plane_C.tolist(), "region_polygon_px": hull,
             "hsv_ranges": [list(map(list, r)) for r in self.hsv_ranges], "table_rgb": list(self.table_rgb),
             "noise_m": self.noise_m, "image_size_px": [self.region.shape[1], self.region.shape[0]]}  # fmt: skip
        if self.holes is not None:  # as polygons (their outer contours, filled), only when there are any
            cs, _ = cv2.findContours(self.holes, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
            d["holes_polygons_px"] = [c.reshape(-1, 2).tolist() for c in cs]
        return d

    @staticmethod
    def from_json_dict(d: dict, intr: CameraIntrinsics) -> TableModel:
        w, h = intr.image_size_px
        if list(d["image_size_px"]) != [w, h]:
            raise ValueError(f"table model is for {d['image_size_px']} px images, the camera has {[w, h]}")
        plane = np.array(d["plane_C"], float)
        rays = pixel_rays(intr)
        gain = (rays[..., 0] * plane[0] + rays[..., 1] * plane[1] + plane[2]).astype(np.float32)
        region = np.zeros((h, w), np.uint8)
        if d["region_polygon_px"]:
            cv2.fillConvexPoly(region, np.array(d["region_polygon_px"], np.int32), 255)
        ranges = tuple((tuple(lo), tuple(hi)) for lo, hi in d["hsv_ranges"])
        holes = None
        if d.get("holes_polygons_px"):
            holes = np.zeros((h, w), np.uint8)
            cv2.drawContours(holes, [np.array(c, np.int32).reshape(-1, 1, 2) for c in d["holes_polygons_px"]], -1, 255,
                             thickness=cv2.FILLED)  # fmt: skip
        return TableModel(plane, region, ranges, tuple(d["table_rgb"]), rays, gain, float(d["noise_m"]), holes)  # type: ignore[arg-type]

    def depth_limit_m(self, height_m: float) -> np.ndarray:
        """(H, W) float32: a pixel stands more than height_m above the table iff its depth is below this
        (z gain + d > h <=> z < (h - d) / gain, gain < 0 where the ray meets the table; +inf where it
        does not, as every depth is then above). Computed once per height (a fixed camera)."""
        cache = self.__dict__.setdefault("_depth_limits", {})
        if height_m not in cache:
            g = self.gain.astype(np.float64)
            with np.errstate(divide="ignore", invalid="ignore"):
                lim = np.where(g < 0, (height_m - self.plane_C[3]) / g, np.inf)
            cache[height_m] = lim.astype(np.float32)
        return cache[height_m]  # type: ignore[no-any-return]

    def height_window_m(self, depth_m: np.ndarray, x0: int, y0: int, x1: int, y1: int) -> np.ndarray:
        """(y1 - y0, x1 - x0) float32 height above the table of one window of the (unfiltered) depth
        image (height_m is this over the whole image, then filtered)."""
        h = cv2.multiply(depth_m[y0:y1, x0:x1], self.gain[y0:y1, x0:x1])
        np.add(h, np.float32(self.plane_C[3]), out=h)
        cv2.patchNaNs(h, 0.0)  # missing depth reads as the table: never an object by itself
        return h  # type: ignore[no-any-return]

    def warm(self, cfg: SegmentConfig) -> None:
        """Build the per-pixel maps segment() uses with cfg now (each is made once, on first use)."""
        self.depth_limit_m(cfg.min_height_m)
        _ = self.outside

    @functools.cached_property
    def outside(self) -> np.ndarray:
        """(H, W) uint8, 255 outside the table's image region."""
        return cv2.bitwise_not(self.region)  # type: ignore[no-any-return]

    def height_m(self, depth_m: np.ndarray, smooth_px: int = 1) -> np.ndarray:
        """(H, W) float32 height above the table plane (0 where depth is missing), box-filtered over
        smooth_px x smooth_px when smooth_px > 1 (noise std / smooth_px)."""
        H, W = self.gain.shape
        h = self.height_window_m(depth_m.astype(np.float32, copy=False), 0, 0, W, H)
        return cv2.blur(h, (smooth_px, smooth_px)) if smooth_px > 1 else h

    def smooth_px(self, cfg: SegmentConfig) -> int:
        """The height filter's size: large enough that noise stays below a quarter of min_height_m."""
        need = 4.0 * self.noise_m / cfg.min_height_m
        return 1 if need <= 1.0 else min(9, 2 * math.ceil((need - 1) / 2) + 1)


@dataclass(frozen=True)
class Region:
    """One object candidate, in distorted pixels. roi (x0, y0, x1, y1); mask (y1-y0, x1-x0) bool;
    contour_px (n, 2) float, sub-pixel, full-image coordinates; features."""

    roi: tuple[int, int, int, int]
    mask: np.ndarray
    contour_px: np.ndarray
    area_px: int
    rectangularity: float
    mean_hsv: tuple[float, float, float]
    touches_border: bool
    # "depth": it has a top face of its own in the depth image; "outline": depth is missing on most of
    # it, it was found by colour against the table (perception/outline.py locates it)
    route: str = "depth"
    level_top: bool = True  # it has a level top face of its own (not only a sloped or curved one)

    def full_mask(self, shape: tuple[int, int]) -> np.ndarray:
        """(H, W) bool mask of the region in the full image."""
        out = np.zeros(shape, bool)
        x0, y0, x1, y1 = self.roi
        out[y0:y1, x0:x1] = self.mask
        return out


@dataclass(frozen=True)
class Segmentation:
    regions: tuple[Region, ...]
    table: TableModel
    depth_m: np.ndarray  # (H, W) float32 as delivered (distorted), z along the optical axis
    # (H, W) float32 height above the table plane box-filtered over smooth_px when smooth_px > 1; None when
    # unfiltered (smooth_px 1): then a pixel's height is z * gain + d (TableModel.height_window_m)
    height_m: np.ndarray | None
    smooth_px: int = 1
    debug: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def plane_C(self) -> np.ndarray:
        return self.table.plane_C

    def points_C_m(self, region: Region) -> np.ndarray:
        """(m, 3) points in C of the region's pixels (NaN rows where depth is missing)."""
        x0, y0, x1, y1 = region.roi
        z = self.depth_m[y0:y1, x0:x1][region.mask].astype(np.float64)
        r = self.table.rays[y0:y1, x0:x1][region.mask].astype(np.float64)
        return np.column_stack([r[:, 0] * z, r[:, 1] * z, z])


def check_frame(rgb: np.ndarray, depth_m: np.ndarray, intr: CameraIntrinsics) -> np.ndarray:
    """ValueError naming what is wrong with a frame; else the (H, W) uint8 mask of missing depth (255)."""
    w, h = intr.image_size_px
    if not isinstance(rgb, np.ndarray) or rgb.shape != (h, w, 3) or rgb.dtype != np.uint8:
        raise ValueError(f"colour image must be ({h}, {w}, 3) uint8, got {np.shape(rgb)} {getattr(rgb, 'dtype', '?')}")
    if not isinstance(depth_m, np.ndarray) or depth_m.shape != (h, w) or depth_m.dtype not in (np.float32, np.float64):
        raise ValueError(
            f"depth image must be ({h}, {w}) float metres, got {np.shape(depth_m)} {getattr(depth_m, 'dtype', '?')}"
        )
    missing = cv2.compare(depth_m, depth_m, cv2.CMP_NE)  # NaN != NaN
    if cv2.countNonZero(missing) > 0.5 * depth_m.size:
        raise ValueError("depth image is mostly missing (NaN/inf)")
    return missing  # type: ignore[no-any-return]


_RAYS: dict[bytes, np.ndarray] = {}
WATERSHED_RANGE_M = 0.12  # _split_by_tops's heights, 8 bits over 0..this (0.47 mm steps)
_K3 = np.ones((3, 3), np.uint8)
_K5 = np.ones((5, 5), np.uint8)
_K7 = np.ones((7, 7), np.uint8)
_S9 = np.linspace(-2.0, 2.0, 9, dtype=np.float32)  # sub-pixel profile samples along the normal (px)
_SUM3 = np.ones((1, 3), np.float32)


def _gt(img: np.ndarray, threshold: float) -> np.ndarray:
    """uint8 255 where img > threshold (NaN: 0)."""
    return cv2.compare(img, float(threshold), cv2.CMP_GT)  # type: ignore[call-overload,no-any-return]


def quantile(x: np.ndarray, q: float) -> float:
    """The q-quantile of a 1-D array by partition (the lower order statistic; np.percentile costs ~10x)."""
    k = min(len(x) - 1, max(0, int(q * (len(x) - 1))))
    return float(np.partition(x, k)[k])


def median(x: np.ndarray) -> float:
    """np.median of a 1-D array without NaN, the same value (the mean of the two middle order
    statistics when the length is even) by one partition: np.median's checks cost ~50 us a call."""
    n = len(x)
    k = n // 2
    if n % 2:
        return float(np.partition(x, k)[k])
    p = np.partition(x, (k - 1, k))
    return float((p[k - 1] + p[k]) / 2)


def pixel_rays(intr: CameraIntrinsics) -> np.ndarray:
    """(H, W, 2) float32 undistorted normalised coordinates of every distorted pixel centre, computed
    once per camera model (cv2.undistortPoints, iterative inverse of Brown-Conrady)."""
    key = intr.K.tobytes() + intr.dist.tobytes() + bytes(str(intr.image_size_px), "ascii")
    if key not in _RAYS:
        w, h = intr.image_size_px
        u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        pts = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-10)
        n = cv2.undistortPoints(pts, intr.K, intr.dist, R=None, P=None, criteria=crit).reshape(h, w, 2)
        _RAYS.clear()
        _RAYS[key] = n.astype(np.float32)
    return _RAYS[key]


def points_C(depth_m: np.ndarray, rays: np.ndarray) -> np.ndarray:
    """(H, W, 3) points in C from a distorted depth image (z along the optical axis) and its rays."""
    z = depth_m.astype(np.float64)
    return np.stack([rays[..., 0] * z, rays[..., 1] * z, z], axis=-1)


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
    r = np.abs(pts @ n + d0)
    sigma = 1.4826 * float(np.median(r[r < 3 * cfg.plane_inlier_m]))  # noisy depth: a wider inlier band
    inl = pts[r < max(cfg.plane_inlier_m, 2.5 * sigma)]
    centre = inl.mean(axis=0)
    _, vecs = np.linalg.eigh(np.cov((inl - centre).T))
    n = vecs[:, 0]  # the direction of least spread
    if n[2] > 0:  # point towards the camera (the camera sees the table from above: n . z_C < 0)
        n = -n
    return np.concatenate([n, [-n @ centre]])


def table_model(
    rgb: np.ndarray, depth_m: np.ndarray, intr: CameraIntrinsics, cfg: SegmentConfig | None = None
) -> TableModel:
    """Estimate the table once from one frame (objects may stand on it: RANSAC ignores them)."""
    cfg = cfg or SegmentConfig()
    check_frame(rgb, depth_m, intr)
    rays = pixel_rays(intr)
    plane = fit_table_plane(points_C(depth_m, rays), cfg)
    gain = (rays[..., 0] * plane[0] + rays[..., 1] * plane[1] + plane[2]).astype(np.float32)
    height = depth_m.astype(np.float32) * gain + np.float32(plane[3])
    inl = np.abs(height) < cfg.plane_inlier_m * 2
    noise = float(1.4826 * np.nanmedian(np.abs(height[::2, ::2][inl[::2, ::2]])))
    table_px = np.abs(height) < max(cfg.plane_inlier_m * 2, 3 * noise)
    region = _table_region(table_px, cfg.table_open_px)
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    sub = (table_px & (region > 0))[::3, ::3]
    tpx = hsv[::3, ::3][sub].astype(np.float32)
    med, sd = np.median(tpx, axis=0), tpx.std(axis=0)
    k = cfg.colour_k_sigma
    s_lo, s_hi = max(0, med[1] - max(k * sd[1], 50)), min(255, med[1] + max(k * sd[1], 50))
    # chroma only (hue, saturation): a shadow on the table changes V, not the colour, and stays table-like
    v_lo, v_hi = 0, 255
    # below saturation 40 the hue means nothing: any hue is table-like there; above it, the table's hue
    ranges = [((0, int(s_lo), int(v_lo)), (179, int(min(s_hi, 40)), int(v_hi)))]
    dh = max(k * float(sd[0]), 8.0)
    h_lo, h_hi = round(float(med[0]) - dh), round(float(med[0]) + dh)
    for lo, hi in ((max(h_lo, 0), min(h_hi, 179)), (h_lo + 180, 179), (0, h_hi - 180)):
        if lo <= hi and s_hi > 40:
            ranges.append(((lo, int(max(s_lo, 41)), int(v_lo)), (hi, int(s_hi), int(v_hi))))
    table_rgb = tuple(float(c) for c in np.median(rgb[::3, ::3][sub].astype(np.float32), axis=0))
    holes = _table_holes(cv2.compare(depth_m, depth_m, cv2.CMP_NE), region)
    return TableModel(plane, region, tuple(ranges), table_rgb, rays, gain, noise, holes)  # type: ignore[arg-type]


def unlike_table(hsv: np.ndarray, table: TableModel) -> np.ndarray:
    """(H, W) uint8, 255 where the colour lies outside every table-like HSV range."""
    like = cv2.inRange(hsv, table.hsv_ranges[0][0], table.hsv_ranges[0][1])
    for lo, hi in table.hsv_ranges[1:]:
        like = cv2.bitwise_or(like, cv2.inRange(hsv, lo, hi))
    return cv2.bitwise_not(like)


@dataclass
class _FrameState:
    """One frame's shared state between the steps of ``segment`` (coarse masks, heights, the robot's
    pixels found so far, debug accumulators)."""

    rgb: np.ndarray
    depth: np.ndarray
    table: TableModel
    cfg: SegmentConfig
    kernel: np.ndarray
    missing: np.ndarray  # (H, W) uint8: 255 where depth is missing
    above: np.ndarray  # (H, W) uint8: clearly above the table plane
    rough: np.ndarray  # (H, W) uint8: the coarse mask inside the table's region
    above_out: np.ndarray  # (H, W) uint8: raised, outside the table's image region (robot, torso)
    height: np.ndarray | None  # the filtered heights (noisy depth) or None (computed per window)
    robot: np.ndarray | None = None  # the robot's pixels beyond the table region, found by the flood
    flood: _Flood | None = None
    debug: dict[str, np.ndarray] | None = None  # "fine", "a", "b", "containers" accumulators when debugging

    def height_window(self, x0: int, y0: int, x1: int, y1: int) -> np.ndarray:
        if self.height is not None:
            return self.height[y0:y1, x0:x1]
        return self.table.height_window_m(self.depth, x0, y0, x1, y1)


def _coarse(rgb: np.ndarray, depth_m: np.ndarray, missing: np.ndarray, table: TableModel,
            cfg: SegmentConfig) -> _FrameState:  # fmt: skip
    """Step 2, over the whole image: clearly above the table plane, inside the table's region."""
    depth = depth_m.astype(np.float32, copy=False)
    smooth = table.smooth_px(cfg)
    if smooth > 1:  # noisy depth: the coarse step needs the filtered height everywhere
        height: np.ndarray | None = table.height_m(depth, smooth)
        above = _gt(height, cfg.min_height_m)  # type: ignore[arg-type]
    else:  # one comparison with a per-pixel depth limit; heights only where a window needs them
        height = None
        above = cv2.compare(depth, table.depth_limit_m(cfg.min_height_m), cv2.CMP_LT)
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (cfg.kernel_px, cfg.kernel_px))
    # missing depth is unknown, not table: it joins the rough mask (an object whose depth is lost is
    # then reported with the loss measured and flagged; a patch with no top face of its own is dropped)
    if table.holes is not None:  # the table's own holes are the table
        missing = cv2.subtract(missing, table.holes)
    rough = cv2.morphologyEx(cv2.bitwise_and(cv2.bitwise_or(above, missing), table.region), cv2.MORPH_OPEN, k)
    # what rises above the table outside its image region (the robot, the torso) is not on the table
    above_out = cv2.bitwise_and(above, table.outside)
    return _FrameState(rgb, depth, table, cfg, k, missing, above, rough, above_out, height)


def _blob_roi(f: _FrameState, blob: np.ndarray) -> tuple[tuple[int, int, int, int], np.ndarray] | None:
    """The ROI (x0, y0, x1, y1) around one coarse blob and its rough mask there, grown by the raised
    surfaces it continues into beyond the table's region; None when the blob is mostly the robot."""
    H, W = f.rough.shape
    m = f.cfg.roi_margin_px
    x, y, w, h = cv2.boundingRect(blob)
    x0, y0, x1, y1 = max(x - m, 0), max(y - m, 0), min(x + w + m, W), min(y + h + m, H)
    roi_rough = np.zeros((y1 - y0, x1 - x0), np.uint8)
    cv2.drawContours(roi_rough, [blob], -1, 255, thickness=cv2.FILLED, offset=(-x0, -y0))
    roi_rough = cv2.bitwise_and(roi_rough, f.rough[y0:y1, x0:x1])
    touching = cv2.bitwise_and(cv2.dilate(roi_rough, _K7), f.above_out[y0:y1, x0:x1])
    if not cv2.countNonZero(touching):
        return (x0, y0, x1, y1), roi_rough
    # it continues beyond the table's image region: the robot / torso (large, tall, or running off the
    # image: its parts are dropped below, an object cut from it by a depth edge stays), or an object
    # standing near the table's edge whose top sticks out (taken in)
    if f.flood is None:
        f.robot = np.zeros_like(f.above)
        f.flood = _Flood(f.above, f.height_window, f.robot, f.cfg, f.rgb)
    found = f.flood.pieces(touching, (x0, y0))
    assert f.robot is not None
    if 2 * cv2.countNonZero(cv2.bitwise_and(roi_rough, f.robot[y0:y1, x0:x1])) > cv2.countNonZero(roi_rough):
        return None  # the blob is mostly the robot's own surface
    if found is None:  # it leads only to the robot (or to nothing new)
        return (x0, y0, x1, y1), roi_rough
    pieces, (px0, py0, px1, py1) = found
    nx0, ny0, nx1, ny1 = min(x0, px0 - m), min(y0, py0 - m), max(x1, px1 + m), max(y1, py1 + m)
    nx0, ny0, nx1, ny1 = max(nx0, 0), max(ny0, 0), min(nx1, W), min(ny1, H)
    grown = np.zeros((ny1 - ny0, nx1 - nx0), np.uint8)
    grown[y0 - ny0 : y1 - ny0, x0 - nx0 : x1 - nx0] = roi_rough
    grown |= pieces[ny0:ny1, nx0:nx1]
    return (nx0, ny0, nx1, ny1), grown


def _fine_regions(f: _FrameState, roi: tuple[int, int, int, int], roi_rough: np.ndarray) -> list[Region]:
    """Steps 1 and 3-7 in one ROI: the objects' regions."""
    cfg, (x0, y0, x1, y1) = f.cfg, roi
    # 1. grey -> RGB -> HSV, in the ROI; chroma unlike the table's
    hsv = cv2.cvtColor(f.rgb[y0:y1, x0:x1], cv2.COLOR_RGB2HSV)
    coloured = unlike_table(hsv, f.table)
    # 3. fine
    hroi = f.height_window(x0, y0, x1, y1)
    # the table's local level around the region (the plane model is global; tables sag, sensors
    # drift) and a threshold just above it: the side faces' low parts are kept
    around = hroi[roi_rough == 0]
    level = quantile(around, 0.5) if len(around) > 20 else 0.0
    fine_h = _gt(hroi, level + cfg.fine_height_m)
    # colour may extend the region by up to grow_px beyond the depth mask (the side faces' lowest
    # millimetres, too low for depth to tell from the table)
    near = cv2.dilate(roi_rough, np.ones((2 * cfg.grow_px + 1,) * 2, np.uint8))
    fine = cv2.bitwise_and(near, cv2.bitwise_or(fine_h, coloured))
    miss_roi = f.missing[y0:y1, x0:x1]
    lost = cv2.bitwise_and(miss_roi, roi_rough)
    if cfg.outline_route and cv2.countNonZero(lost) >= cfg.min_area_px // 2:
        # where depth is missing, intensity against the table's too (black and dark brown have the
        # table's chroma or none): much darker than the table's shadows or brighter than its lit parts
        light = _unlike_table_light(hsv, hroi, miss_roi, cfg)
        fine = cv2.bitwise_or(fine, cv2.bitwise_and(cv2.dilate(lost, f.kernel), light))
    # 4. morphology -> mask A
    mask_a = cv2.dilate(cv2.morphologyEx(fine, cv2.MORPH_OPEN, f.kernel), f.kernel)
    mask_a = cv2.bitwise_and(mask_a, near)
    # 6 (first half). 3D edges (a height step) and hue edges between saturated neighbours (shading
    # changes brightness, not hue) cut touching objects apart
    cut = cv2.bitwise_or(_depth_edges(hroi, cfg.depth_edge_m), _hue_edges(hsv, cfg.hue_edge))
    if cfg.sat_edge[0] > 0:
        # only between raised pixels: at the outline, the table and the shadows are grey too
        cut = cv2.bitwise_or(cut, cv2.bitwise_and(_sat_edges(hsv, *cfg.sat_edge), cv2.erode(fine_h, _K3)))
    container = None
    if cfg.containers:
        container = _containers(mask_a, hsv, hroi, level, cfg)
        if f.debug is not None:
            np.bitwise_or(f.debug["containers"][y0:y1, x0:x1], container, out=f.debug["containers"][y0:y1, x0:x1])
        if cv2.countNonZero(container):  # the container whole, apart from what touches it
            mask_a = cv2.bitwise_or(mask_a, container)
            around = cv2.bitwise_and(cv2.subtract(cv2.dilate(container, _K3), container), mask_a)
            cut = cv2.bitwise_or(cv2.subtract(cut, container), around)
        else:
            container = None
    mask_c = cv2.subtract(mask_a, cut)  # 0/255 masks: a AND NOT b
    # ... and where one region still holds two top faces (flush side faces), a watershed on the
    # height map grown from the tops draws the line between them
    tops = _top_faces(hroi, mask_c, level, cfg)
    if cfg.seam_value > 0 or cfg.neck_depth_px > 0:
        tops = _cut_tops(tops, hsv, hroi, cfg)
    split = _split_by_tops(hroi, mask_c, tops, cfg, hsv, lambda: _plane_xy(f, roi))
    if split is not None:
        cut = cv2.bitwise_or(cut, split)
        mask_c = cv2.subtract(mask_c, split)
    if f.debug is not None:
        np.bitwise_or(f.debug["fine"][y0:y1, x0:x1], fine, out=f.debug["fine"][y0:y1, x0:x1])
        np.bitwise_or(f.debug["a"][y0:y1, x0:x1], mask_a, out=f.debug["a"][y0:y1, x0:x1])
        np.bitwise_or(f.debug["tops"][y0:y1, x0:x1], tops, out=f.debug["tops"][y0:y1, x0:x1])
    parts, _ = cv2.findContours(mask_c, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    cut_a = cv2.bitwise_and(mask_a, cut)
    regions = []
    for c in parts:
        if len(c) < 16:  # a speck: its area is below min_area_px anyway
            continue
        reg = _region(c, roi, mask_a, cut_a, tops, f.missing[y0:y1, x0:x1], hroi, level, hsv, f.rgb, f.robot,
                      f.table, cfg, f.rough.shape, container)  # fmt: skip
        if reg is not None:
            regions.append(reg)
    if cfg.merge_facets:
        regions = _merge_facets(regions, cut_a, f.rgb, f.table, cfg)
    if f.debug is not None:
        for reg in regions:
            f.debug["b"][y0:y1, x0:x1][reg.mask] = 255
    return regions


def _same_colour(a: tuple[float, float, float], b: tuple[float, float, float], cfg: SegmentConfig) -> bool:
    """Two mean HSV colours of one material: hues within facet_hue (circular) when both are saturated,
    else both unsaturated with values within 3 x facet_hue."""
    if min(a[1], b[1]) > 60:
        d = abs(a[0] - b[0])
        return min(d, 180 - d) <= cfg.facet_hue and abs(a[1] - b[1]) <= 60
    return max(a[1], b[1]) <= 60 and abs(a[2] - b[2]) <= 3 * cfg.facet_hue


def _merge_facets(regions: list[Region], cut_a: np.ndarray, rgb: np.ndarray, table: TableModel,
                  cfg: SegmentConfig) -> list[Region]:  # fmt: skip
    """A depth region without a level top face of its own (a sloped or curved facet) that touches a
    region of the same colour in its ROI is a piece of that region's object (a tall irregular shape
    cut by the depth edges of its own steep faces): the two become one region. Boxes and cylinders
    have level tops, so touching ones are never merged."""
    out = list(regions)
    merged = True
    while merged:
        merged = False
        for i, a in enumerate(out):
            if a.level_top or a.route != "depth":
                continue
            grown = cv2.dilate(a.mask.astype(np.uint8), _K5) > 0
            for j, b in enumerate(out):
                if (
                    j != i
                    and b.route == "depth"
                    and np.count_nonzero(grown & b.mask) >= 3
                    and _same_colour(a.mean_hsv, b.mean_hsv, cfg)
                ):
                    out[j] = _union(b, a, cut_a, rgb, table, cfg)
                    del out[i]
                    merged = True
                    break
            if merged:
                break
    return out


def _union(a: Region, b: Region, cut_a: np.ndarray, rgb: np.ndarray, table: TableModel, cfg: SegmentConfig) -> Region:
    """One region of two in the same ROI: both masks and the cut pixels between them; a's top."""
    x0, y0, _, _ = a.roi
    ga, gb = (cv2.dilate(r.mask.astype(np.uint8), _K3) > 0 for r in (a, b))
    mask = a.mask | b.mask | (ga & gb & (cut_a > 0))
    parts, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    c = max(parts, key=cv2.contourArea)
    _, rect, _ = _area_rect(c)
    contour = _image_contour(c, (x0, y0), rgb, table, cfg)
    n = int(np.count_nonzero(mask))
    wa, wb = a.area_px / (a.area_px + b.area_px), b.area_px / (a.area_px + b.area_px)
    hue = a.mean_hsv if a.area_px >= b.area_px else b.mean_hsv
    hsv = (hue[0], wa * a.mean_hsv[1] + wb * b.mean_hsv[1], wa * a.mean_hsv[2] + wb * b.mean_hsv[2])
    return Region(a.roi, mask, contour, n, rect, hsv, a.touches_border or b.touches_border, "depth", a.level_top)


def _area_rect(c: np.ndarray) -> tuple[float, float, float]:
    """(area px, rectangularity, the min-area rectangle's shorter side px) of a pixel contour (n, 1, 2);
    contourArea runs through pixel centres: the half border is added."""
    area = cv2.contourArea(c) + 0.5 * len(c)
    (_, (rw, rh), _) = cv2.minAreaRect(c)
    return area, float(area / max((rw + 1) * (rh + 1), 1.0)), min(rw, rh)


def _image_contour(c: np.ndarray, origin: tuple[int, int], rgb: np.ndarray, table: TableModel,
                   cfg: SegmentConfig) -> np.ndarray:  # fmt: skip
    """A ROI's pixel contour (n, 1, 2) as full-image coordinates (n, 2) float, sub-pixel if cfg.subpixel."""
    x0, y0 = origin
    contour = c.reshape(-1, 2).astype(np.float64) + np.array([x0, y0], np.float64)
    if cfg.subpixel:
        bx, by, bw, bh = cv2.boundingRect(c)
        contour = subpixel_contour(rgb, contour, table.table_rgb, (bx + x0, by + y0, bw, bh))
    return contour


def segment(
    rgb: np.ndarray,
    depth_m: np.ndarray,
    intr: CameraIntrinsics,
    table: TableModel | None = None,
    cfg: SegmentConfig | None = None,
    debug: bool = False,
) -> Segmentation:
    """Steps 1-7 on one RGB-D frame (distorted, as the camera delivers it). Without a table model one
    is estimated from this frame (slower: a fixed camera estimates it once, see table_model)."""
    cfg = cfg or SegmentConfig()
    missing = check_frame(rgb, depth_m, intr)
    if table is None:
        table = table_model(rgb, depth_m, intr, cfg)
    cfg = at_pixel_scale(cfg, table, intr)
    f = _coarse(rgb, depth_m, missing, table, cfg)
    dbg: dict[str, np.ndarray] = {}
    if debug:
        hsv_full = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
        dbg |= {"1_undistorted": intr.undistort(rgb), "1_hsv_saturation": hsv_full[..., 1]}
        dbg |= {"2_colour_unlike_table": unlike_table(hsv_full, table), "2_above_table": f.above, "2_rough": f.rough}
        f.debug = {name: np.zeros_like(f.rough) for name in ("fine", "a", "b", "containers", "tops")}
    regions: list[Region] = []
    for blob in cv2.findContours(f.rough, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)[0]:
        if cv2.contourArea(blob) < cfg.min_area_px // 2:
            continue
        roi = _blob_roi(f, blob)
        if roi is not None:
            regions += _fine_regions(f, *roi)
    if f.debug is not None:
        a, b = f.debug["a"], f.debug["b"]
        dbg |= {
            "3_fine": f.debug["fine"],
            "4_mask_a": a,
            "4_containers": f.debug["containers"],
            "4_top_faces": f.debug["tops"],
            "5_mask_b": b,
            "6_mask_c": cv2.bitwise_and(a, b),
        }
    return Segmentation(tuple(regions), table, f.depth, f.height, table.smooth_px(cfg), dbg)


def at_pixel_scale(cfg: SegmentConfig, table: TableModel, intr: CameraIntrinsics) -> SegmentConfig:
    """cfg with its object sizes in pixels (min_area_px, max_area_px, min_width_px) for this camera and
    table: they are meant at reference_mm_per_px (the default camera's pixel at the table), so a frame
    whose pixel at the table (depth along the optical axis over the focal length) is k times smaller
    takes k^2 times the areas and k times the width. Within 5 % of the reference (the simulated cells),
    or with reference_mm_per_px 0 (recordings made before), cfg as it is."""
    n_z, d = float(table.plane_C[2]), float(table.plane_C[3])
    z_m = -d / n_z if abs(n_z) > 1e-6 else 0.0
    if cfg.reference_mm_per_px <= 0 or z_m <= 0:
        return cfg
    mm_per_px = 1e3 * z_m / math.sqrt(float(intr.K[0, 0]) * float(intr.K[1, 1]))
    k = cfg.reference_mm_per_px / mm_per_px
    if abs(k - 1.0) <= 0.05:
        return cfg
    lo, hi = max(8, round(cfg.min_area_px * k * k)), max(16, round(cfg.max_area_px * k * k))
    return dataclasses.replace(cfg, min_area_px=lo, max_area_px=hi, min_width_px=cfg.min_width_px * k)


def _region(
    c: np.ndarray,
    roi: tuple[int, int, int, int],
    mask_a: np.ndarray,
    cut_a: np.ndarray,
    tops: np.ndarray,
    missing: np.ndarray,  # the ROI's
    hroi: np.ndarray,
    level: float,  # the table's local height in the ROI
    hsv: np.ndarray,  # the ROI's
    rgb: np.ndarray,
    robot: np.ndarray | None,
    table: TableModel,
    cfg: SegmentConfig,
    shape: tuple[int, int],
    container: np.ndarray | None = None,  # the ROI's open containers (_containers), uint8 0/255
) -> Region | None:
    """5. region features -> is it an object? 6. its mask (holes filled, the cut edge given back)."""
    x0, y0, x1, y1 = roi
    area, rect, side = _area_rect(c)
    if not (cfg.min_area_px <= area <= cfg.max_area_px):
        return None
    if rect < cfg.min_rectangularity_top or side + 1 < cfg.min_width_px:
        return None
    filled = np.zeros_like(mask_a)
    cv2.drawContours(filled, [c], -1, 255, thickness=cv2.FILLED)
    route = "depth"
    has_top = level_top = cv2.countNonZero(cv2.bitwise_and(tops, filled)) >= cfg.min_area_px // 4
    if not has_top and cfg.sloped_tol_m > cfg.flat_tol_m:  # an irregular object's top: sloped, not level
        sloped = _top_faces(hroi, filled, level, cfg, cfg.sloped_tol_m)
        has_top = cv2.countNonZero(sloped) >= cfg.min_area_px // 4
    if not has_top and cfg.whole_blob_max_rest > 0:  # a small irregular object with a curved or ragged top
        has_top = _whole_blob(filled, mask_a, hroi, missing, level, cfg)
    if not has_top and container is not None:  # an open container: its rim is its top
        has_top = 2 * cv2.countNonZero(cv2.bitwise_and(container, filled)) > cv2.countNonZero(filled)
    if not has_top and rect < cfg.min_rectangularity:
        return None  # a sliver without a top face of its own (an irregular object has one)
    if not has_top:
        # no top face of its own: a piece of side face cut off by an edge, not an object, unless depth
        # is missing on most of it (a dark or shiny object found by its colour: the outline route)
        lost = cv2.countNonZero(cv2.bitwise_and(filled, missing))
        if not (cfg.outline_route and 2 * lost > cv2.countNonZero(filled)):
            return None
        route = "outline"
    # the cut edge pixels next to this part (cut_a: the cut inside mask A) belong to it when they are as
    # high as it is
    mask8 = cv2.bitwise_or(filled, cv2.bitwise_and(cv2.dilate(filled, _K3), cut_a))
    n = cv2.countNonZero(mask8)
    # its 0.9-quantile height (the lower order statistic k) above max_height_m <=> >= n - k pixels above
    k = min(n - 1, max(0, int(0.9 * (n - 1))))
    if n == 0 or cv2.countNonZero(cv2.bitwise_and(_gt(hroi, cfg.max_height_m), mask8)) >= n - k:
        return None
    on_robot = 0 if robot is None else cv2.countNonZero(cv2.bitwise_and(filled, robot[y0:y1, x0:x1]))
    if 2 * on_robot > cv2.countNonZero(filled):
        return None  # this part is the robot's own surface
    H, W = shape
    bx, by, bw, bh = cv2.boundingRect(c)  # ROI coordinates
    border = bx + x0 <= 1 or by + y0 <= 1 or bx + x0 + bw >= W - 1 or by + y0 + bh >= H - 1
    hsv_mean = tuple(float(v) for v in cv2.mean(hsv, mask=mask8)[:3])
    contour = _image_contour(c, (x0, y0), rgb, table, cfg)
    return Region(roi, mask8 > 0, contour, n, rect, hsv_mean, bool(border), route, level_top)  # type: ignore[arg-type]


def _containers(mask_a: np.ndarray, hsv: np.ndarray, hroi: np.ndarray, level: float, cfg: SegmentConfig,
                rim_px: int = 4) -> np.ndarray:  # fmt: skip
    """uint8 255 on open containers (a cup, a bowl) in the ROI: a hole of mask A (uint8 0/255) of
    min_area_px / 2 .. max_area_px (the floor, at the table's level) whose ring rim_px wide around it lies
    in mask A (90 %) and has the hole's colour (mean hues within facet_hue, saturations within 4 x that:
    the floor is the container's inside, not the table seen through a gap several objects enclose), with the mask-A
    pixels around it out to its wall's thickness (the median distance from the floor of mask A's outer
    edge within 16 x rim_px of it); the floor convex (90 % of its hull: a gap between objects is
    ragged), the rim's highest point in each of 16 sectors about the floor's centre within rim_tol_m of
    the others and at least top_min_height_m above the table's local level. hsv, hroi: the ROI's HSV
    and heights (m)."""
    out = np.zeros_like(mask_a)
    contours, hierarchy = cv2.findContours(mask_a, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
    if hierarchy is None:
        return out
    k = np.ones((2 * rim_px + 1, 2 * rim_px + 1), np.uint8)
    outer_edge = cv2.subtract(mask_a, cv2.erode(mask_a, _K3))
    for c, (_, _, _, parent) in zip(contours, hierarchy[0], strict=True):
        if parent < 0 or not (cfg.min_area_px // 2 <= cv2.contourArea(c) <= cfg.max_area_px):
            continue  # an outer boundary, or a hole too small or too large
        hole = np.zeros_like(mask_a)
        cv2.drawContours(hole, [c], -1, 255, thickness=cv2.FILLED)
        grown = cv2.dilate(hole, k)
        ring = cv2.bitwise_and(cv2.subtract(grown, hole), mask_a)
        if cv2.countNonZero(ring) < 0.9 * (cv2.countNonZero(grown) - cv2.countNonZero(hole)):
            continue
        if cv2.contourArea(c) < 0.9 * cv2.contourArea(cv2.convexHull(c)):
            continue  # a floor is round or square: a gap between objects is ragged
        (h_in, s_in), (h_rim, s_rim) = (_mean_hue_sat(hsv, m) for m in (hole, ring))
        d_hue = abs(h_in - h_rim) % 180
        if min(d_hue, 180 - d_hue) > cfg.facet_hue or abs(s_in - s_rim) > 4 * cfg.facet_hue:
            continue
        dist = cv2.distanceTransform(cv2.bitwise_not(hole), cv2.DIST_L2, 3)
        wall = dist[(outer_edge > 0) & (hole == 0) & (dist <= 4 * rim_px * 4)]
        reach = float(np.median(wall)) if len(wall) else float(rim_px)
        body = cv2.bitwise_and(cv2.compare(dist, reach, cv2.CMP_LE), mask_a)  # type: ignore[call-overload]
        # the rim: as high all around (the highest point of each of 16 sectors about the floor's centre)
        ys, xs = np.nonzero(body)
        m = cv2.moments(hole, binaryImage=True)
        sector = ((np.arctan2(ys - m["m01"] / m["m00"], xs - m["m10"] / m["m00"]) + math.pi) * (8 / math.pi)).astype(
            int
        ) % 16
        tops = [float(hroi[ys[sector == j], xs[sector == j]].max()) for j in range(16) if np.any(sector == j)]
        if len(tops) < 16 or max(tops) - min(tops) > cfg.rim_tol_m or min(tops) < level + cfg.top_min_height_m:
            continue
        out |= cv2.bitwise_or(hole, body)
    return out


def _mean_hue_sat(hsv: np.ndarray, mask: np.ndarray) -> tuple[float, float]:
    """The circular mean hue (OpenCV units, 0..180) and the mean saturation of hsv's pixels in mask."""
    hue = hsv[..., 0][mask > 0].astype(np.float64) * (math.pi / 90)
    sat = hsv[..., 1][mask > 0].astype(np.float64)
    if not len(hue):
        return 0.0, 0.0
    mean = math.atan2(float(np.sin(hue).mean()), float(np.cos(hue).mean()))
    return (math.degrees(mean) / 2) % 180, float(sat.mean())


def _whole_blob(filled: np.ndarray, mask_a: np.ndarray, hroi: np.ndarray, missing: np.ndarray, level: float,
                cfg: SegmentConfig) -> bool:  # fmt: skip
    """A region without a top face is an object of its own, not a piece of side face cut off by an edge,
    when it is its mask-A blob nearly entire (at most whole_blob_max_rest of its area of that blob lies
    outside it: nothing else was cut from the blob), depth covers most of it and it stands at least
    top_min_height_m above the table's local level (the 0.9-quantile of its heights)."""
    _, labels = cv2.connectedComponents(mask_a, connectivity=8)
    ids = np.unique(labels[filled > 0])
    inside = np.count_nonzero(filled)
    blob = np.isin(labels, ids[ids > 0])
    rest = np.count_nonzero(blob & (cv2.dilate(filled, _K5) == 0))
    if rest > cfg.whole_blob_max_rest * inside or 2 * np.count_nonzero(missing[filled > 0]) > inside:
        return False
    h = hroi[filled > 0]
    return len(h) >= cfg.min_depth_pixels and quantile(h, 0.9) >= level + cfg.top_min_height_m


def _unlike_table_light(hsv: np.ndarray, hroi: np.ndarray, missing: np.ndarray, cfg: SegmentConfig) -> np.ndarray:
    """uint8 255 in the ROI where the brightness (V, 3 x 3 mean) is below dark_ratio x the table's
    shadows or above bright_ratio x its lit parts: the ROI's table pixels with depth (their 5 % and 95 %
    brightness quantiles); 0 everywhere when too few of them are seen."""
    v = cv2.blur(hsv[..., 2], (3, 3))
    low = cv2.compare(hroi, cfg.min_height_m * 0.5, cv2.CMP_LT)  # type: ignore[call-overload]
    table_px = cv2.subtract(low, missing)
    ring = v[table_px > 0]
    if len(ring) < 50:
        return np.zeros_like(missing)
    dark = cv2.compare(v, cfg.dark_ratio * quantile(ring, 0.05), cv2.CMP_LT)  # type: ignore[call-overload]
    bright = cv2.compare(v, cfg.bright_ratio * quantile(ring, 0.95), cv2.CMP_GT)  # type: ignore[call-overload]
    return cv2.bitwise_or(dark, bright)  # type: ignore[no-any-return]


def _depth_edges(hroi: np.ndarray, step_m: float) -> np.ndarray:
    """uint8 255 where the height changes by more than step_m per pixel across a pixel's 3 x 3
    neighbourhood (range over 2 px > 2 step_m) whose every pixel stands above the table (jumps to the
    table are the outline itself, not a cut): the morphological gradient, a 2 px wide cut that _region
    gives back."""
    lo = cv2.erode(hroi, _K3)
    jump = _gt(cv2.subtract(cv2.dilate(hroi, _K3), lo), 2.0 * step_m)
    return cv2.bitwise_and(jump, _gt(lo, step_m))


class _Flood:
    """Per frame, made on first use: flood fills over continuous raised surfaces (neighbours within
    depth_edge_m of height) from the pixels where a blob touches the outside of the table's image
    region. An object's top in front of the torso is another surface than the torso. Surfaces larger
    than max_area_px, taller than max_height_m or running off the image are the robot (``robot``)."""

    def __init__(self, above: np.ndarray, height_window, robot: np.ndarray, cfg: SegmentConfig,  # type: ignore[no-untyped-def]
                 rgb: np.ndarray) -> None:  # fmt: skip
        # every raised pixel lies in above's bounding box, and a fill only visits raised pixels: the
        # fills run on that window (its height only), in the window's coordinates (ox, oy)
        ox, oy, w, h = cv2.boundingRect(above)
        self.origin, self.shape = (ox, oy), above.shape
        _, blocked = cv2.threshold(above[oy : oy + h, ox : ox + w], 0, 1, cv2.THRESH_BINARY_INV)  # 1: not raised
        if cfg.flood_colour_edge > 0:
            # nor across a colour edge: an object lying flush against the robot's mount is another surface
            lab = cv2.cvtColor(rgb[oy : oy + h, ox : ox + w], cv2.COLOR_RGB2Lab)
            L, a, b = cv2.split(cv2.morphologyEx(lab, cv2.MORPH_GRADIENT, _K3))  # dilate - erode
            step = cv2.max(cv2.max(L, a), b)  # the largest channel step (numpy's max over axis 2: ~20x slower)
            blocked[step > cfg.flood_colour_edge] = 1
        self.work = cv2.copyMakeBorder(blocked, 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=1)  # 0: raised, unfilled
        self.height = height_window(ox, oy, ox + w, oy + h)
        self.robot, self.cfg = robot, cfg

    def pieces(
        self, touching: np.ndarray, origin: tuple[int, int]
    ) -> tuple[np.ndarray, tuple[int, int, int, int]] | None:
        """The object pieces (mask (H, W) uint8 255, bounding box x0, y0, x1, y1) the touching pixels
        lead to, or None when they lead only to the robot (or to nothing new)."""
        H, W = self.shape
        ox, oy = self.origin
        ys, xs = np.nonzero(touching)
        pieces: np.ndarray | None = None
        box = [W, H, 0, 0]
        step, cfg = self.cfg.depth_edge_m, self.cfg
        flags = 4 | cv2.FLOODFILL_MASK_ONLY | (255 << 8)
        for yy, xx in zip(ys + (origin[1] - oy), xs + (origin[0] - ox), strict=True):
            if self.work[yy + 1, xx + 1] != 0:
                continue  # not raised, or filled from an earlier seed
            area, _, _, (rx, ry, rw, rh) = cv2.floodFill(
                self.height, self.work, (int(xx), int(yy)), 0, step, step, flags
            )
            sub = self.work[ry + 1 : ry + rh + 1, rx + 1 : rx + rw + 1]
            piece = sub == 255
            sub[piece] = 2
            tall = float(self.height[ry : ry + rh, rx : rx + rw][piece].max()) > cfg.max_height_m
            rx, ry = rx + ox, ry + oy  # image coordinates
            if area > cfg.max_area_px or tall or rx <= 0 or ry <= 0 or rx + rw >= W or ry + rh >= H:
                self.robot[ry : ry + rh, rx : rx + rw][piece] = 255
                continue
            if pieces is None:
                pieces = np.zeros((H, W), np.uint8)
            pieces[ry : ry + rh, rx : rx + rw][piece] = 255
            box = [min(box[0], rx), min(box[1], ry), max(box[2], rx + rw), max(box[3], ry + rh)]
        if pieces is None:
            return None
        return pieces, (box[0], box[1], box[2], box[3])


def _top_faces(hroi: np.ndarray, mask_c: np.ndarray, level: float, cfg: SegmentConfig,
               tol_m: float | None = None) -> np.ndarray:  # fmt: skip
    """uint8 255 on top faces: flat patches (the height's 5 x 5 range below tol_m, default flat_tol_m,
    after a 5 x 5 mean) at least top_min_height_m above the table's local level, inside the (eroded)
    region."""
    fl = cv2.blur(hroi, (5, 5))
    rng = cv2.subtract(cv2.dilate(fl, _K5), cv2.erode(fl, _K5))
    flat = cv2.compare(rng, cfg.flat_tol_m if tol_m is None else tol_m, cv2.CMP_LT)  # type: ignore[call-overload]
    return cv2.bitwise_and(cv2.bitwise_and(flat, _gt(fl, level + cfg.top_min_height_m)), cv2.erode(mask_c, _K3))


NECK_REGULAR = 0.8  # a neck's pieces are a box's top and a cylinder's, not an irregular shape's lobes


def _cut_tops(tops: np.ndarray, hsv: np.ndarray, hroi: np.ndarray, cfg: SegmentConfig) -> np.ndarray:
    """tops (uint8 0/255) with each top face that spans two touching objects of one colour and height
    cut in two: along a dark crease (the gap between two flush boxes, shadowed: brightness's 3 x 3
    black-hat above cfg.seam_value, in runs of at least 6 px, grown 2 px) or at a neck (a segment
    between two convexity defects, each at least cfg.neck_depth_px deep, mostly inside the face: the
    shortest that passes). A cut is kept only when it leaves two pieces of min_area_px / 4 or more, each
    convex (solidity >= 0.85): a single object's top is convex, two of them joined are not, or are split
    by their gap; a neck's pieces must also be a rectangle or a disc each, at levels cfg.neck_step_m
    apart (a T-shaped flat shape is two rectangles at one level). Touching-object splitting at
    concavities: as in cell and coin segmentation (e.g. Farhan et al., Pattern Recognition 2013)."""
    min_px = cfg.min_area_px // 4
    seam = None
    if cfg.seam_value > 0:
        crease = _gt(cv2.morphologyEx(hsv[..., 2], cv2.MORPH_BLACKHAT, _K3), cfg.seam_value)
        crease = cv2.bitwise_and(crease, tops)
        n, labels, stats, _ = cv2.connectedComponentsWithStats(crease, connectivity=8)
        runs = [i for i in range(1, n) if max(stats[i, cv2.CC_STAT_WIDTH], stats[i, cv2.CC_STAT_HEIGHT]) >= 6]
        if runs:
            seam = cv2.dilate(np.isin(labels, runs).astype(np.uint8) * 255, _K5)
    out = tops
    for c in cv2.findContours(tops, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)[0]:
        if len(c) < 16 or cv2.contourArea(c) < 2 * min_px:
            continue
        x, y, w, h = cv2.boundingRect(c)
        box = (slice(y, y + h), slice(x, x + w))
        creased = seam is not None and cv2.countNonZero(seam[box]) > 0
        deep = _deep_defects(c, cfg.neck_depth_px) - (x, y) if cfg.neck_depth_px > 0 else np.zeros((0, 2))
        if not creased and len(deep) < 2:
            continue  # most faces: convex, uncreased
        filled = np.zeros((h, w), np.uint8)
        cv2.drawContours(filled, [c], -1, 255, cv2.FILLED, offset=(-x, -y))
        face = cv2.bitwise_and(filled, tops[box])
        cut = _two_convex(cv2.subtract(face, seam[box]), min_px) if creased else None  # type: ignore[index]
        for line in _necks(face, deep) if cut is None else []:
            cut = _two_convex(cv2.subtract(face, line), min_px, NECK_REGULAR)
            if cut is not None and not _heights_differ(cut, hroi[box], min_px, cfg.neck_step_m):
                cut = None
            if cut is not None:
                break
        if cut is not None:
            out = out.copy() if out is tops else out
            out[box] = cv2.bitwise_or(cv2.subtract(out[box], face), cut)
    return out


def _deep_defects(c: np.ndarray, depth_px: float) -> np.ndarray:
    """(k, 2) int pixels of contour c's convexity defects at least depth_px deep (their farthest points)."""
    try:
        defects = cv2.convexityDefects(c, cv2.convexHull(c, returnPoints=False))
    except cv2.error:  # a self-intersecting hull order on a ragged contour
        return np.zeros((0, 2), np.int64)
    if defects is None:
        return np.zeros((0, 2), np.int64)
    d = defects.reshape(-1, 4)
    far = d[d[:, 3] >= depth_px * 256, 2].astype(np.intp)
    return c[far, 0].astype(np.int64)  # type: ignore[no-any-return]


def _heights_differ(pieces: np.ndarray, hroi: np.ndarray, min_px: int, step_m: float) -> bool:
    """Whether the median heights (m) of the pieces (uint8 0/255) of min_px or more span step_m or more:
    two objects' tops stand at two levels, the lobes of one object's top at one."""
    n, labels = cv2.connectedComponents(pieces, connectivity=8)
    levels = [float(np.median(hroi[labels == j])) for j in range(1, n) if np.count_nonzero(labels == j) >= min_px]
    return len(levels) >= 2 and max(levels) - min(levels) >= step_m


def _necks(face: np.ndarray, deep: np.ndarray, most: int = 12) -> list[np.ndarray]:
    """uint8 255 masks of 3 px lines across the face's necks, shortest first (at most ``most``): each
    between two of the deep convexity defects ``deep`` (k, 2) px whose joining segment lies mostly
    inside the face."""
    pairs = []
    t = np.linspace(0.15, 0.85, 8)[:, None]
    for a in range(len(deep)):
        for b in range(a + 1, len(deep)):
            p, q = deep[a], deep[b]
            pts = np.round(p + t * (q - p)).astype(int)
            if np.count_nonzero(face[pts[:, 1], pts[:, 0]]) >= 4:  # mostly inside (a ragged neck: not all)
                pairs.append((float(np.hypot(*(q - p))), a, b))
    out = []
    for _, a, b in sorted(pairs)[:most]:
        line = np.zeros_like(face)
        cv2.line(line, (int(deep[a][0]), int(deep[a][1])), (int(deep[b][0]), int(deep[b][1])), 255, 3)
        out.append(line)
    return out


def _two_convex(pieces: np.ndarray, min_px: int, regular: float = 0.0) -> np.ndarray | None:
    """pieces (uint8 0/255) when it holds two or more pieces of min_px or more and every such piece is
    convex (area over its hull's >= 0.85; specks are dropped) and, with ``regular`` > 0, a rectangle or
    a disc (its area over its minimum-area rectangle's or its enclosing circle's >= regular); else None."""
    n, labels, stats, _ = cv2.connectedComponentsWithStats(pieces, connectivity=8)
    big = [i for i in range(1, n) if stats[i, cv2.CC_STAT_AREA] >= min_px]
    if len(big) < 2:
        return None
    for i in big:
        cs, _ = cv2.findContours((labels == i).astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        c = max(cs, key=cv2.contourArea)
        area = float(stats[i, cv2.CC_STAT_AREA])
        hull_area = cv2.contourArea(cv2.convexHull(c))
        if hull_area <= 0 or area < 0.85 * hull_area:
            return None
        if regular > 0:
            (_, (w, h), _), (_, r) = cv2.minAreaRect(c), cv2.minEnclosingCircle(c)
            if max(area / max(w * h, 1.0), area / max(math.pi * r * r, 1.0)) < regular:
                return None
    return np.isin(labels, big).astype(np.uint8) * 255


def _colour_groups(labels: np.ndarray, keep: list[int], hsv: np.ndarray, cfg: SegmentConfig) -> list[int]:
    """Per kept top face (labels' components ``keep``) the marker it floods from: faces of one colour
    (_same_colour of their circular mean hues) share one unless every one of them is a convex rectangle
    or disc (_two_convex's test at cfg.same_colour_split_regular), as separate boxes' and cylinders'
    tops are; an irregular object's several levels are one colour and ragged."""
    # per face: the circular mean hue (OpenCV units), the mean saturation and value (_mean_hue_sat's)
    on = labels > 0
    lab, px = labels[on], hsv[on]
    hue = px[:, 0].astype(np.float32) * np.float32(math.pi / 90)
    count = np.bincount(lab)
    sums = [np.bincount(lab, weights=w, minlength=len(count)) for w in (np.sin(hue), np.cos(hue), px[:, 1], px[:, 2])]
    colours = [((math.degrees(math.atan2(sums[0][i], sums[1][i])) / 2) % 180, sums[2][i] / count[i],
                sums[3][i] / count[i]) for i in keep]  # fmt: skip
    colour = list(keep)  # one label per colour: faces of one colour take the first one's
    for a in range(len(keep)):
        for b in range(a + 1, len(keep)):
            if colour[b] != colour[a] and _same_colour(colours[a], colours[b], cfg):
                old = colour[b]
                colour = [colour[a] if c == old else c for c in colour]
    marker = list(keep)
    for c in set(colour):
        faces = [k for k in range(len(keep)) if colour[k] == c]
        pieces = np.isin(labels, [keep[k] for k in faces]).astype(np.uint8) * 255
        if len(faces) > 1 and _two_convex(pieces, 1, cfg.same_colour_split_regular) is None:
            for k in faces:
                marker[k] = c
    return marker


UNDER_TOP_MARGIN_M = 0.003  # _claim_under_tops: this much nearer one top face's footprint than any other's


def _plane_xy(f: _FrameState, roi: tuple[int, int, int, int]) -> np.ndarray:
    """(h, w, 2) float32 coordinates (m) in the table plane (an in-plane basis, plane_basis) of the ROI's
    points dropped onto the plane along its normal; NaN where depth is missing."""
    x0, y0, x1, y1 = roi
    z, ray = f.depth[y0:y1, x0:x1], f.table.rays[y0:y1, x0:x1]
    _, E = plane_basis(f.table.plane_C)  # (3, 2): p . E = (z rx, z ry, z) . E
    out = np.empty((*z.shape, 2), np.float32)
    for k in range(2):
        out[..., k] = z * (ray[..., 0] * np.float32(E[0, k]) + ray[..., 1] * np.float32(E[1, k]) + np.float32(E[2, k]))
    return out


def _claim_under_tops(markers: np.ndarray, n: int, mask_c: np.ndarray, xy: np.ndarray, hroi: np.ndarray,
                      reach_m: float) -> None:  # fmt: skip
    """Label in place the unlabelled region pixels (markers 0 inside mask_c) whose plane point xy (h, w, 2)
    lies within reach_m of one of the n top-face markers' footprints (the convex hull of its pixels'
    plane points, on a 1 mm grid around it), no higher than that face (its median height in hroi, +
    UNDER_TOP_MARGIN_M), and UNDER_TOP_MARGIN_M nearer to it than to any other such face, as long as it
    connects to that face through pixels claimed alike (8-neighbours; claims of two faces that touch are
    parted by their shared border): a taller neighbour's wall beside a face is not under it, nor a thin
    wall's far side reached over its rim (the clear task's bin wall against a cylinder), nor a stray
    noisy point."""
    valid = np.isfinite(xy[..., 0])
    free = (markers == 0) & (mask_c > 0) & valid
    if not free.any():
        return
    cell_m = 0.001
    g = np.zeros(xy.shape, np.int32)  # the points' 1 mm grid cells
    np.rint(xy / cell_m, out=g, where=valid[..., None], casting="unsafe")
    fy, fx = np.nonzero(free)
    q, z = g[fy, fx], hroi[fy, fx]  # (m, 2), (m,)
    pad = math.ceil((reach_m + 2 * UNDER_TOP_MARGIN_M) / cell_m)
    d = np.full((n, len(fy)), 1e6, np.float32)  # each point's distance (cells) from each footprint
    for j in range(1, n + 1):
        face = (markers == j) & valid
        p = g[face]
        if len(p) < 3:
            continue
        top = median(hroi[face]) + UNDER_TOP_MARGIN_M
        lo = p.min(0) - pad  # the face's own grid: beyond it, farther than pad
        w, h = (p.max(0) + pad - lo + 1).tolist()
        outside = np.full((h, w), 255, np.uint8)
        cv2.fillPoly(outside, [cv2.convexHull((p - lo).reshape(-1, 1, 2))], 0)
        dist = cv2.distanceTransform(outside, cv2.DIST_L2, 3)
        c = q - lo
        near = (c[:, 0] >= 0) & (c[:, 0] < w) & (c[:, 1] >= 0) & (c[:, 1] < h) & (z <= top)
        d[j - 1, near] = dist[c[near, 1], c[near, 0]]
    best = np.argmin(d, axis=0)
    first = d[best, np.arange(len(fy))]
    d[best, np.arange(len(fy))] = np.inf
    ok = (first * cell_m <= reach_m) & ((d.min(0) - first) * cell_m >= UNDER_TOP_MARGIN_M)
    faces = (markers > 0) & (markers <= n)
    lab = np.where(faces, markers, 0).astype(np.uint8)
    lab[fy[ok], fx[ok]] = best[ok] + 1
    apart = _basin_borders(lab, n) & (markers == 0)  # a claim beside another face's pixels: neither's
    # opened (3 x 3): a bridge of a pixel or two (mixed depths along a thin wall's rim) does not connect
    keep = np.asarray(cv2.morphologyEx(((lab > 0) & ~apart).astype(np.uint8), cv2.MORPH_OPEN, _K3)) > 0
    _, comp_ = cv2.connectedComponents((keep | faces).astype(np.uint8), connectivity=8)
    comp = np.asarray(comp_, np.intp)
    face_of = np.zeros(int(comp.max()) + 1, np.int32)  # each component's face (0: none)
    face_of[comp[faces]] = markers[faces]
    claimed = (markers == 0) & keep & (face_of[comp] == lab)
    markers[claimed] = lab[claimed]


def _basin_borders(markers: np.ndarray, n: int) -> np.ndarray:
    """bool: pixels of basins 1..n with a pixel of another of them among their 8 neighbours (basins that
    meet without a flood front between them, claimed by footprints, get no -1 line from cv2.watershed)."""
    lab = np.where((markers > 0) & (markers <= n), markers, 0).astype(np.uint8)
    hi = cv2.dilate(lab, _K3)
    lo = cv2.erode(np.where(lab > 0, lab, 255).astype(np.uint8), _K3)
    return (lab > 0) & (hi > 0) & (lo < 255) & (hi != lo)  # type: ignore[no-any-return]


def _split_by_tops(
    hroi: np.ndarray,
    mask_c: np.ndarray,
    tops: np.ndarray,
    cfg: SegmentConfig,
    hsv: np.ndarray | None = None,
    plane_xy: Callable[[], np.ndarray] | None = None,
) -> np.ndarray | None:
    """uint8 255 on the watershed lines between two or more top faces (of min_area_px / 4 pixels, or of
    min_area_px / 8 at least cfg.small_top_step_m from every larger one's median height) inside one
    region, or None when there is at most one; with the ROI's hsv, faces of one colour that are not all
    regular flood as one (_colour_groups); with the ROI's plane points (plane_xy()), the pixels under a
    top face's footprint are its own before the flood (_claim_under_tops)."""
    n, labels, stats, _ = cv2.connectedComponentsWithStats(tops, connectivity=8)
    keep = [i for i in range(1, n) if stats[i, cv2.CC_STAT_AREA] >= cfg.min_area_px // 4]
    if keep and cfg.small_top_step_m > 0:
        levels = [median(hroi[labels == i]) for i in keep]
        for i in range(1, n):
            if cfg.min_area_px // 8 <= stats[i, cv2.CC_STAT_AREA] < cfg.min_area_px // 4:
                h = median(hroi[labels == i])
                if all(abs(h - level) >= cfg.small_top_step_m for level in levels):
                    keep.append(i)
    if len(keep) < 2:
        return None
    marker = keep if hsv is None or cfg.same_colour_split_regular <= 0 else _colour_groups(labels, keep, hsv, cfg)
    ids = {m: j for j, m in enumerate(dict.fromkeys(marker), start=1)}
    if len(ids) < 2:
        return None
    markers = np.zeros(hroi.shape, np.int32)
    for i, m in zip(keep, marker, strict=True):
        markers[labels == i] = ids[m]
    markers[cv2.dilate(mask_c, _K3) == 0] = len(ids) + 1  # the table around the region
    if plane_xy is not None and cfg.under_top_reach_m > 0:
        _claim_under_tops(markers, len(ids), mask_c, plane_xy(), hroi, cfg.under_top_reach_m)
    # flood over the height map (its steps are the objects' borders; colour says nothing between two
    # faces of one colour), quantised to 8 bits over 0..WATERSHED_RANGE_M
    hq = np.clip(hroi * (255.0 / WATERSHED_RANGE_M), 0, 255).astype(np.uint8)
    cv2.watershed(cv2.merge([hq, hq, hq]), markers)
    line = markers == -1
    if plane_xy is not None and cfg.under_top_reach_m > 0:
        line |= _basin_borders(markers, len(ids))
    line &= mask_c > 0
    return cv2.dilate(line.astype(np.uint8) * 255, _K3)  # 1 px watershed lines leak under 8-connectivity: 3 px wide


def _hue_edges(hsv: np.ndarray, step: int) -> np.ndarray:
    """uint8 255 where the hue (OpenCV 0..179, circular) changes by more than step within a 3 x 3
    neighbourhood whose every pixel is saturated (> 60): where two differently coloured objects meet."""
    h, s, _ = cv2.split(hsv)
    rng_h = cv2.subtract(cv2.dilate(h, _K3), cv2.erode(h, _K3))
    # a red hue wraps around 0/179 inside one object: the circular range is min(r, 180 - r)
    rng_h = cv2.min(rng_h, cv2.absdiff(rng_h, 180.0))  # type: ignore[call-overload]
    sat = cv2.compare(cv2.erode(s, _K3), 60, cv2.CMP_GT)  # type: ignore[call-overload]
    return cv2.bitwise_and(cv2.compare(rng_h, step, cv2.CMP_GT), sat)  # type: ignore[call-overload,no-any-return]


def _sat_edges(hsv: np.ndarray, high: int, low: int, min_value: int) -> np.ndarray:
    """uint8 255 where a saturated colour (> high) meets a grey one (< low) within a 3 x 3
    neighbourhood whose every pixel is lit (value > min_value): a coloured object against a grey,
    black or white one of its height (hue says nothing about grey; in the dark, saturation is noise)."""
    _, s, v = cv2.split(hsv)
    step = cv2.bitwise_and(cv2.compare(cv2.dilate(s, _K3), high, cv2.CMP_GT),  # type: ignore[call-overload]
                           cv2.compare(cv2.erode(s, _K3), low, cv2.CMP_LT))  # type: ignore[call-overload]  # fmt: skip
    return cv2.bitwise_and(step, cv2.compare(cv2.erode(v, _K3), min_value, cv2.CMP_GT))  # type: ignore[call-overload,no-any-return]


def subpixel_contour(
    rgb: np.ndarray,
    contour_px: np.ndarray,
    table_rgb: tuple[float, float, float],
    bbox_px: tuple[int, int, int, int] | None = None,
) -> np.ndarray:
    """(n, 2) contour points moved along their normals to the sub-pixel edge: the point where the colour
    distance to the table (L1 over RGB) crosses halfway between its values 2 px inside and 2 px outside
    (linear interpolation on 9 bilinear samples from -2 to +2 px). Points with no clear step stay put.
    bbox_px: the integer contour's bounding box (x, y, w, h), when the caller has it (cv2.boundingRect)."""
    n = len(contour_px)
    if n < 5:
        return contour_px
    c = contour_px
    wrapped = np.concatenate([c[-2:], c, c[:2]])
    tangent = wrapped[4:] - wrapped[:-4]  # central difference over +-2 points
    norm = np.maximum(np.hypot(tangent[:, 0], tangent[:, 1]), 1e-9)
    normal = np.empty_like(c)
    normal[:, 0] = tangent[:, 1] / norm
    normal[:, 1] = -tangent[:, 0] / norm
    H, W = rgb.shape[:2]
    if bbox_px is None:
        (cx0, cy0), (cx1, cy1) = c.min(axis=0), c.max(axis=0)
        x0, y0, x1, y1 = math.floor(cx0) - 4, math.floor(cy0) - 4, math.ceil(cx1) + 5, math.ceil(cy1) + 5
    else:
        x0, y0, x1, y1 = bbox_px[0] - 4, bbox_px[1] - 4, bbox_px[0] + bbox_px[2] + 4, bbox_px[1] + bbox_px[3] + 4
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, W), min(y1, H)
    diff = cv2.absdiff(rgb[y0:y1, x0:x1].astype(np.float32), np.array(table_rgb, np.float32).reshape(1, 1, 3))
    dist = cv2.transform(diff, _SUM3)  # (h, w) float32 sum over the channels
    xy = np.empty((n, 9, 2), np.float32)  # the sample points, patch coordinates (px)
    xy[..., 0] = (c[:, 0] - x0)[:, None] + _S9 * normal[:, 0:1]
    xy[..., 1] = (c[:, 1] - y0)[:, None] + _S9 * normal[:, 1:2]
    prof = cv2.remap(dist, xy, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)  # (n, 9)
    # orient each profile so it goes from inside (high) to outside (low) along +s
    flip = prof[:, 0] < prof[:, 8]
    prof[flip] = prof[flip, ::-1]
    inside, outside = 0.5 * (prof[:, 0] + prof[:, 1]), 0.5 * (prof[:, 7] + prof[:, 8])
    level = 0.5 * (inside + outside)
    first = np.argmax(prof < level[:, None], axis=1)  # 0 also when no sample lies below the level
    ok = (inside - outside > 20.0) & (first > 0)
    at = np.arange(0, 9 * n, 9) + np.maximum(first, 1)  # flat index of the first sample below the level
    a, b = prof.ravel()[at - 1], prof.ravel()[at]
    frac = np.where(np.abs(a - b) > 1e-6, (a - level) / (a - b + 1e-12), 0.5)
    offset = _S9[at % 9 - 1] + frac * (_S9[1] - _S9[0])
    return c + np.where(ok, np.where(flip, -offset, offset), 0.0)[:, None] * normal


def _table_holes(missing: np.ndarray, region: np.ndarray, band_px: int = 3, reach_px: int = 12) -> np.ndarray | None:
    """uint8 255 on the missing-depth patches of the table's region that reach its border (or the
    image's), within reach_px of it (the far edge's stereo shadow is a band; an object standing at the
    border in the model frame keeps the rest of its patch), grown by band_px (a hole's edge flickers
    with the noise); None when there are none. Patches inside the region are objects, not the table's."""
    inside = cv2.bitwise_and(missing, region)
    if not cv2.countNonZero(inside):
        return None
    rim = cv2.bitwise_not(cv2.erode(region, _K5, borderType=cv2.BORDER_CONSTANT, borderValue=0))
    _, labels = cv2.connectedComponents(inside, connectivity=8)
    touching = np.unique(labels[(rim > 0) & (labels > 0)])
    if not len(touching):
        return None
    inner = cv2.copyMakeBorder(region, 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0)
    near_rim = cv2.distanceTransform(inner, cv2.DIST_L2, 3)[1:-1, 1:-1] <= reach_px
    holes = (np.isin(labels, touching) & near_rim).astype(np.uint8) * 255
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * band_px + 1, 2 * band_px + 1))
    return cv2.bitwise_and(cv2.dilate(holes, k), region)  # type: ignore[no-any-return]


def _table_region(table_px: np.ndarray, open_px: int = 21) -> np.ndarray:
    """The table's image region: the convex hull of the largest blob of table-plane pixels (objects
    standing on it, even at its edge, fall inside; the table top is convex)."""
    t = cv2.morphologyEx(
        table_px.astype(np.uint8) * 255, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_RECT, (5, 5))
    )
    # an opening removes what only crosses the table's plane (an arm link, the torso's front face: a
    # band of plane-height pixels up to ~20 px thick along the near edge), which would otherwise stretch
    # the hull over the floor beyond the edge; 9 x 9 (recordings before table_open_px) left the torso's
    # band (a 12 px wedge of floor in the region, where the arm's shadow then made a phantom object)
    t = cv2.morphologyEx(t, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_RECT, (open_px, open_px)))
    contours, _ = cv2.findContours(t, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    out = np.zeros_like(t)
    if contours:
        cv2.fillConvexPoly(out, cv2.convexHull(max(contours, key=cv2.contourArea)), 255)
    return out
