"""The RGB-D sensor's failure model: what an active-stereo / structured-light camera does to a clean
frame (Scenario.sensor, a SensorSpec; every effect seeded by the caller's generator and switchable).

model "gaussian" (formats 1-2, the kind world): colour noise N(0, camera.colour_noise_std) and depth
noise N(0, a + b z^2), nothing else (sim/cell.py's add_noise, bit for bit as before).

model "active_stereo" (an Intel RealSense D435-class camera), in this order:

depth (float32 m along z_C, NaN where the sensor returns nothing)
- flying pixels: across a depth jump (> flying_jump_m between 4-neighbours) a pixel on either side
  takes, with flying_probability, a depth between the two surfaces (the mixed returns of a window that
  straddles the edge);
- noise: N(0, a + b z^2) (camera.depth_noise_m; the z^2 growth of triangulation: Intel's depth RMS
  error = z^2 x subpixel / (f x baseline), Grunnet-Jepsen et al., "Tuning depth cameras for best
  performance", Intel white paper, 2019; a, b as Nguyen, Izadi & Lovell, 3DIMPVT 2012, measured for
  structured light: 1.2 mm + 1.9 mm (z - 0.4)^2);
- disparity quantisation: d = f b / z rounded to disparity_step_px, so depth steps grow as z^2
  (1/8 px: Khoshelham & Oude Elberink, Sensors 12(2), 2012);
- missing (NaN) where real sensors lose it:
  - dark surfaces: a return albedo x (1 - gloss) x cos(incidence) x (z_ref / z)^2 below min_return;
  - specular surfaces near the mirror direction (the projector, beside the lens, saturates them):
    gloss > 0.5 and the normal within specular_half_angle_deg of the line of sight;
  - the occlusion band beside objects: points the second view, baseline_m along +x_C, cannot see (a
    nearer pixel to the right whose disparity exceeds it by more than their distance);
  - grazing angles: the normal more than grazing_deg from the line of sight;
  - out of range: z outside [min_range_m, max_range_m] (D435: min-Z 0.28 m at 848x480, Intel D400
    series datasheet; the background, nothing within range, reads as missing too);
  baseline 50 mm: the D435's (Intel D400 series datasheet).

colour (uint8 RGB)
- highlights: a Blinn-Phong lobe gloss x (n.h)^shininess from the key light on glossy pixels;
- exposure (EMVA 1288's linear camera model): the scene's light (lighting.intensity) scales the
  irradiance; auto-exposure aims the mean at exposure_target, first with a longer exposure (up to
  max_exposure_ratio: more electrons), then with analogue gain (up to max_gain: amplifies the noise);
  electrons = irradiance x exposure x full_well_e, with photon shot noise (sqrt of the signal) and read
  noise read_noise_e; the wells clip at full_well_e (highlights saturate) and the output at 255.
  full_well_e 6000 and read_noise_e 5 are the order of small-pixel (1.4-3 um) CMOS sensors; they set
  the noise at the nominal exposure to ~2 grey levels, near the "gaussian" model's 1.5.

Inputs per pixel besides the frame: albedo and gloss (Frame.albedo, Frame.gloss, looked up from each
body's material by sim/cell.py) and the surface normal (from the clean depth through the lens's rays).
"""

from __future__ import annotations

import functools
import math

import cv2
import numpy as np

from edgegrasp.frames import inv_X
from edgegrasp.scenario import CameraSpec, Scenario, SensorSpec

__all__ = ["apply_sensor", "normals_C", "pixel_rays_C", "stereo_occlusion"]


@functools.lru_cache(maxsize=4)
def _rays(K: tuple[float, ...], dist: tuple[float, ...], width: int, height: int) -> np.ndarray:
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    pts = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
    xy = cv2.undistortPoints(pts, np.array(K).reshape(3, 3), np.array(dist)).reshape(height, width, 2)
    rays = np.concatenate([xy, np.ones((height, width, 1))], axis=2).astype(np.float32)
    rays.setflags(write=False)
    return rays


def pixel_rays_C(cam: CameraSpec) -> np.ndarray:
    """(H, W, 3) float32: each pixel's ray (x, y, 1) in C through the true lens (undistorted)."""
    return _rays(tuple(cam.K.ravel()), tuple(cam.dist), cam.width_px, cam.height_px)


def _one_sided(X: np.ndarray, Y: np.ndarray, Z: np.ndarray, axis: int) -> tuple[np.ndarray, ...]:
    """Per pixel, the forward or backward difference of the point (X, Y, Z) along axis, whichever
    changes Z less (so a pixel beside a depth jump takes its own surface's slope, not the jump's)."""
    out = []
    dz = np.diff(Z, axis=axis)
    fwd_z = np.concatenate([dz, np.take(dz, [-1], axis=axis)], axis=axis)
    bwd_z = np.concatenate([np.take(dz, [0], axis=axis), dz], axis=axis)
    use_fwd = np.abs(fwd_z) <= np.abs(bwd_z)
    for C in (X, Y, Z):
        d = np.diff(C, axis=axis)
        fwd = np.concatenate([d, np.take(d, [-1], axis=axis)], axis=axis)
        bwd = np.concatenate([np.take(d, [0], axis=axis), d], axis=axis)
        out.append(np.where(use_fwd, fwd, bwd))
    return tuple(out)


def _normals(X: np.ndarray, Y: np.ndarray, Z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit normal components (each (H, W)) towards the camera: the cross product of each pixel's
    one-sided differences along u and v, the side that stays on its own surface."""
    ax, ay, az = _one_sided(X, Y, Z, 1)
    bx, by, bz = _one_sided(X, Y, Z, 0)
    nx, ny, nz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
    norm = np.sqrt(nx * nx + ny * ny + nz * nz) + np.float32(1e-30)
    sign = np.where(nx * X + ny * Y + nz * Z > 0, -1.0, 1.0).astype(np.float32) / norm  # n . p < 0
    return nx * sign, ny * sign, nz * sign


def normals_C(points_C: np.ndarray) -> np.ndarray:
    """(H, W, 3) unit normals in C, towards the camera, of (H, W, 3) points (see _normals)."""
    return np.stack(_normals(points_C[..., 0], points_C[..., 1], points_C[..., 2]), axis=2)


def stereo_occlusion(disparity_px: np.ndarray) -> np.ndarray:
    """(H, W) bool: pixels the second view (to the right, +x_C) cannot see: a pixel j to the right
    (j > u) nearer by more than its distance, d[j] - d[u] > j - u (the left-right consistency rule of
    stereo matching), i.e. max over j > u of (d[j] - j) above d[u] - u: a suffix maximum per row.
    NaN disparity (no surface) occludes nothing."""
    H, W = disparity_px.shape
    e = np.where(np.isnan(disparity_px), -np.inf, disparity_px) - np.arange(W, dtype=np.float32)
    acc = np.maximum.accumulate(e[:, ::-1], axis=1)[:, ::-1]  # max over j >= u
    beyond = np.full((H, W), -np.inf, np.float32)
    beyond[:, :-1] = acc[:, 1:]
    return beyond > e


def _flying(z: np.ndarray, spec: SensorSpec, rng: np.random.Generator) -> np.ndarray:
    """Depth with mixed returns across jumps (module doc)."""
    out = z.copy()
    t = rng.uniform(0.15, 0.85, z.shape).astype(np.float32)
    pick = rng.random(z.shape) < spec.flying_probability
    for axis in (0, 1):
        a = np.swapaxes(z, 0, axis)
        o, tt, pp = np.swapaxes(out, 0, axis), np.swapaxes(t, 0, axis), np.swapaxes(pick, 0, axis)
        jump = np.abs(a[1:] - a[:-1]) > spec.flying_jump_m
        jump &= np.isfinite(a[1:]) & np.isfinite(a[:-1])
        first, second = np.zeros(a.shape, bool), np.zeros(a.shape, bool)
        first[:-1], second[1:] = jump, jump
        for side, other in ((first & pp, 1), (second & pp, -1)):
            ii, jj = np.nonzero(side)
            o[ii, jj] = a[ii, jj] + tt[ii, jj] * (a[ii + other, jj] - a[ii, jj])
    return out


def _exposure(linear: np.ndarray, spec: SensorSpec, rng: np.random.Generator) -> np.ndarray:
    """The uint8 image of linear irradiance (H, W, 3) (1.0 = a white pixel at the nominal exposure),
    through auto-exposure, the wells and the noise (module doc)."""
    mean = float(np.mean(linear))
    required = spec.exposure_target / max(mean, 1e-6)
    exposure = min(required, spec.max_exposure_ratio)
    gain = float(np.clip(required / exposure, 1.0, spec.max_gain))
    electrons = linear * np.float32(exposure * spec.full_well_e)  # collected before the well fills
    noise = rng.standard_normal(linear.shape, dtype=np.float32) * np.sqrt(electrons + np.float32(spec.read_noise_e**2))
    electrons = np.clip(electrons + noise, 0.0, spec.full_well_e)  # a full well stays full
    out = np.clip(electrons * np.float32(gain * 255.0 / spec.full_well_e), 0, 255)
    return np.round(out).astype(np.uint8)


def apply_sensor(rgb: np.ndarray, depth_m: np.ndarray, seg: np.ndarray, albedo: np.ndarray, gloss: np.ndarray,
                 scenario: Scenario, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """(rgb uint8 (H, W, 3), depth float32 (H, W) m with NaN holes) of a clean frame through the
    active-stereo model (module doc). albedo, gloss: (H, W) float in [0, 1]. Each effect draws from its
    own child of ``rng``, so switching one off leaves the others' noise unchanged."""
    with np.errstate(invalid="ignore", divide="ignore"):  # missing and out-of-range depth become NaN
        return _apply(rgb, depth_m, seg, albedo, gloss, scenario, rng)


def _apply(rgb: np.ndarray, depth_m: np.ndarray, seg: np.ndarray, albedo: np.ndarray, gloss: np.ndarray,
           scenario: Scenario, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    cam, spec, light = scenario.camera, scenario.sensor, scenario.lighting
    gens = [np.random.default_rng(s) for s in rng.integers(0, 2**63, 3)]
    z = depth_m.astype(np.float32)
    rays = pixel_rays_C(cam)
    rx, ry = rays[..., 0], rays[..., 1]
    X, Y = rx * z, ry * z
    nx, ny, nz = _normals(X, Y, z)
    inv_len = 1.0 / np.sqrt(rx * rx + ry * ry + 1.0)
    vx, vy, vz = -rx * inv_len, -ry * inv_len, -inv_len  # towards the camera
    cos_view = nx * vx + ny * vy + nz * vz
    # colour: highlights, then the exposure
    lin = rgb.astype(np.float32) * np.float32(1.0 / 255.0)
    glossy = gloss > 0
    if spec.highlights and glossy.any():
        R_CW = inv_X(cam.X_WC)[:3, :3]
        l_C = (R_CW @ (np.asarray(light.direction_W, float) / np.linalg.norm(light.direction_W))).astype(np.float32)
        hx, hy, hz = vx[glossy] + l_C[0], vy[glossy] + l_C[1], vz[glossy] + l_C[2]
        n_dot_h = (nx[glossy] * hx + ny[glossy] * hy + nz[glossy] * hz) / np.sqrt(hx * hx + hy * hy + hz * hz)
        lobe = gloss[glossy] * np.clip(n_dot_h, 0, 1) ** spec.shininess * spec.highlight_strength
        lin[glossy] += lobe[:, None] * np.asarray(light.colour, np.float32)
    lin *= np.float32(light.intensity)
    if spec.exposure:
        rgb_out = _exposure(lin, spec, gens[0])
    else:
        rgb_out = np.clip(np.round(lin * 255.0), 0, 255).astype(np.uint8)
    # depth: flying pixels, noise, quantisation, then the holes
    zz = _flying(z, spec, gens[1]) if spec.flying else z.copy()
    a, b = cam.depth_noise_m
    zz = zz + gens[2].standard_normal(z.shape).astype(np.float32) * (a + b * zz**2)
    fb = cam.fx_px * spec.baseline_m
    if spec.quantise:
        step = spec.disparity_step_px
        zz = (fb / (np.round(fb / zz / step) * step)).astype(np.float32)
    in_range = (z >= spec.min_range_m) & (z <= spec.max_range_m) & (seg >= 0)
    missing = ~np.isfinite(zz) | ~in_range
    if spec.dark:
        ret = albedo * (1.0 - gloss) * np.clip(cos_view, 0, 1) * (spec.return_ref_z_m / np.maximum(z, 1e-3)) ** 2
        missing |= ret < spec.min_return
    if spec.specular:
        missing |= (gloss > 0.5) & (cos_view > math.cos(math.radians(spec.specular_half_angle_deg)))
    if spec.occlusion:  # every surface in range occludes, dark or not
        missing |= stereo_occlusion(fb / np.where(in_range, z, np.nan))
    if spec.grazing:
        missing |= ~(cos_view >= math.cos(math.radians(spec.grazing_deg)))
    zz = zz.astype(np.float32)
    zz[missing] = np.nan
    return rgb_out, zz
