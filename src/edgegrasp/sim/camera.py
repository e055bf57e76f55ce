"""A real lens on PyBullet's pinhole renderer: exact K <-> OpenGL conversion, distortion by remapping.

Conventions (converted here and nowhere else): OpenCV pixel (u, v) = (0, 0) is the centre of the top-left
pixel; K maps camera-frame points (C: x right, y down, z forward) to those coordinates. OpenGL's camera
frame Cgl looks down -z with y up: X_WCgl = X_WC @ diag(1, -1, -1, 1). Normalised device x = -1 is the
left edge of pixel 0, so pixel centre u sits at x_ndc = 2 (u + 0.5) / W - 1 (and v at
y_ndc = 1 - 2 (v + 0.5) / H, image rows top-down). PyBullet takes matrices column-major.

Distortion: PyBullet renders an ideal pinhole image, the canvas (with a margin, so every distorted pixel
has a source); each output pixel p is mapped to its undistorted position K * undistort(p) and sampled there
(bilinear for colour, nearest for depth and segmentation). Colour is antialiased like a real sensor's:
s x s samples per canvas pixel, box-filtered, either rendered whole ("supersampled") or only where they
matter (sim/cell.py's "composite": windows around the objects, the board's print computed exactly).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from edgegrasp.frames import inv_X, project_points

_GL_FROM_CV = np.diag([1.0, -1.0, -1.0, 1.0])


def gl_view_matrix(X_WC: np.ndarray) -> list[float]:
    """PyBullet/OpenGL view matrix (column-major 16) of an OpenCV camera pose X_WC."""
    return [float(v) for v in inv_X(X_WC @ _GL_FROM_CV).T.ravel()]


# Measured (tests/sim/test_camera.py): PyBullet's TinyRenderer samples pixel (u, v) on the ray that a
# pixel-centre-exact projection sends to (u - 0.5, v + 0.5), i.e. at GL window corners. The projection
# below shifts the principal point by this much, so the rendered pixel centres follow K exactly.
TINY_RENDERER_SAMPLE_OFFSET_PX = (-0.5, 0.5)


def gl_projection_matrix(
    K: np.ndarray,
    size_px: tuple[int, int],
    near_m: float,
    far_m: float,
    sample_offset_px: tuple[float, float] = TINY_RENDERER_SAMPLE_OFFSET_PX,
) -> list[float]:
    """OpenGL projection (column-major 16) whose rendered pixel centres follow K exactly (module doc).

    sample_offset_px: where the renderer samples a pixel, relative to its centre, under a
    centre-exact projection; (0, 0) for a renderer that samples pixel centres.
    """
    W, H = size_px
    fx, fy = K[0, 0], K[1, 1]
    cx, cy = K[0, 2] + sample_offset_px[0], K[1, 2] + sample_offset_px[1]
    n, f = near_m, far_m
    P = np.array(
        [
            [2 * fx / W, 0.0, 1.0 - 2 * (cx + 0.5) / W, 0.0],
            [0.0, 2 * fy / H, 2 * (cy + 0.5) / H - 1.0, 0.0],
            [0.0, 0.0, -(f + n) / (f - n), -2 * f * n / (f - n)],
            [0.0, 0.0, -1.0, 0.0],
        ]
    )
    return [float(v) for v in P.T.ravel()]


def crop_K(K: np.ndarray, u0_px: float, v0_px: float) -> np.ndarray:
    """Intrinsics of the window of an image that starts at pixel (u0, v0): the principal point moves."""
    Kw = np.array(K, float)
    Kw[0, 2] -= u0_px
    Kw[1, 2] -= v0_px
    return Kw


def depth_from_zbuffer(zbuf: np.ndarray, near_m: float, far_m: float) -> np.ndarray:
    """OpenGL depth buffer in [0, 1] -> depth along the optical axis z_C in metres (float32)."""
    z = np.asarray(zbuf, dtype=np.float64)
    return (far_m * near_m / (far_m - (far_m - near_m) * z)).astype(np.float32)


@dataclass(frozen=True)
class LensModel:
    """How to render one distorted camera: the pinhole canvas and the remap from it.

    K_canvas / size_canvas_px: the pinhole canvas at 1x (margin m px on every side); K_render /
    size_render_px: the same canvas supersampled s x s (canvas pixel i covers samples [s i, s i + s));
    map_x / map_y: for each output pixel, where to sample the 1x canvas.
    """

    K: np.ndarray
    dist: np.ndarray
    size_px: tuple[int, int]
    supersample: int
    margin_px: int
    K_canvas: np.ndarray
    size_canvas_px: tuple[int, int]
    K_render: np.ndarray
    size_render_px: tuple[int, int]
    map_x: np.ndarray
    map_y: np.ndarray


_LENSES: dict[tuple[bytes, bytes, tuple[int, ...], int], LensModel] = {}
MAX_LENSES = 8  # a process renders one or two cameras; the maps are ~4 MB at 640 x 480


def lens_model(K: np.ndarray, dist: np.ndarray, size_px: tuple[int, int], supersample: int = 3) -> LensModel:
    """Precompute the canvas and maps for a camera with intrinsics K, distortion dist (~0.2 s at
    640 x 480: kept per process, read-only, for every later world of the same camera)."""
    key = (np.asarray(K, float).tobytes(), np.asarray(dist, float).tobytes(), tuple(size_px), int(supersample))
    lens = _LENSES.get(key)
    if lens is None:
        lens = _lens_model(np.asarray(K, float), np.asarray(dist, float), size_px, supersample)
        for a in (lens.K, lens.dist, lens.K_canvas, lens.K_render, lens.map_x, lens.map_y):
            a.setflags(write=False)
        if len(_LENSES) >= MAX_LENSES:
            _LENSES.pop(next(iter(_LENSES)))
        _LENSES[key] = lens
    return lens


def _lens_model(K: np.ndarray, dist: np.ndarray, size_px: tuple[int, int], supersample: int) -> LensModel:
    W, H = size_px
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    pts = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-10)  # converged, not OpenCV's 5 steps
    ideal = cv2.undistortPoints(pts, K, np.asarray(dist, float), R=None, P=K, criteria=criteria).reshape(H, W, 2)
    lo = min(ideal[..., 0].min(), ideal[..., 1].min(), 0.0)
    hi_u, hi_v = max(ideal[..., 0].max() - (W - 1), 0.0), max(ideal[..., 1].max() - (H - 1), 0.0)
    margin = math.ceil(max(-lo, hi_u, hi_v)) + 2
    s = int(supersample)
    Wc, Hc = W + 2 * margin, H + 2 * margin
    K1 = K.copy()
    K1[0, 2] += margin
    K1[1, 2] += margin
    Ks = K1.copy()
    Ks[0, 0] *= s
    Ks[1, 1] *= s
    Ks[0, 2] = s * (K1[0, 2] + 0.5) - 0.5  # pixel i at 1x covers samples [s i, s i + s)
    Ks[1, 2] = s * (K1[1, 2] + 0.5) - 0.5
    return LensModel(
        K=K.copy(),
        dist=np.asarray(dist, float).copy(),
        size_px=(W, H),
        supersample=s,
        margin_px=margin,
        K_canvas=K1,
        size_canvas_px=(Wc, Hc),
        K_render=Ks,
        size_render_px=(Wc * s, Hc * s),
        map_x=(ideal[..., 0] + margin).astype(np.float32),
        map_y=(ideal[..., 1] + margin).astype(np.float32),
    )


def box_filter(s: int, rgb_s: np.ndarray) -> np.ndarray:
    """Colour rendered s x s per pixel (H s, W s, 3) -> (H, W, 3): the mean of each pixel's samples."""
    if s == 1:
        return rgb_s
    h, w = rgb_s.shape[0] // s, rgb_s.shape[1] // s
    return cv2.resize(rgb_s, (w, h), interpolation=cv2.INTER_AREA)


def canvas_from_supersampled(
    lens: LensModel, rgb_render: np.ndarray, depth_render_m: np.ndarray, seg_render: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A whole supersampled render -> the 1x canvas: box-filtered colour; depth and segmentation of the
    sample at each pixel's centre (s odd)."""
    s, c = lens.supersample, lens.supersample // 2
    return box_filter(s, rgb_render), depth_render_m[c::s, c::s], seg_render[c::s, c::s]


def distort(
    lens: LensModel, rgb_canvas: np.ndarray, depth_canvas_m: np.ndarray, seg_canvas: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The 1x pinhole canvas -> the camera's distorted colour (uint8), depth (m), segmentation."""
    rgb = cv2.remap(rgb_canvas, lens.map_x, lens.map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    d = cv2.remap(depth_canvas_m, lens.map_x, lens.map_y, cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE)
    sg = cv2.remap(seg_canvas.astype(np.float32), lens.map_x, lens.map_y, cv2.INTER_NEAREST).astype(np.int32)
    return rgb, d, sg


def project(K: np.ndarray, dist: np.ndarray, X_CW: np.ndarray, p_W: np.ndarray) -> np.ndarray:
    """Pixels (n, 2) of world points (n, 3) through the camera (OpenCV projectPoints)."""
    return project_points(p_W, X_CW, K, dist)
