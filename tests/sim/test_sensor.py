"""The active-stereo sensor model (sim/sensor.py) on known geometry: each effect where it must appear
and nowhere else, seeded; and through the simulated cell, a black object loses its depth."""

import dataclasses
import math

import numpy as np
import pytest

from edgegrasp.scenario import CameraSpec, Lighting, Scenario, SensorSpec
from edgegrasp.sim.sensor import apply_sensor, pixel_rays_C

W, H = 160, 120
OFF = dict(quantise=False, dark=False, specular=False, occlusion=False, grazing=False, flying=False,
           exposure=False, highlights=False)  # fmt: skip


def _scenario(intensity: float = 1.0, **sensor: object) -> Scenario:
    cam = CameraSpec(width_px=W, height_px=H, fx_px=150.0, fy_px=150.0, cx_px=80.0, cy_px=60.0,
                     dist=(0.0, 0.0, 0.0, 0.0, 0.0), depth_noise_m=(0.0, 0.0))  # fmt: skip
    spec = SensorSpec(model="active_stereo", **{**OFF, **sensor})  # type: ignore[arg-type]
    return Scenario(camera=cam, sensor=spec, lighting=Lighting(intensity=intensity))


def _plane_z(sc: Scenario, n_C: np.ndarray, point_C: np.ndarray) -> np.ndarray:
    """(H, W) depth of the plane through point_C with normal n_C, seen along each pixel's ray."""
    rays = pixel_rays_C(sc.camera).astype(np.float64)
    return (float(n_C @ point_C) / (rays @ n_C)).astype(np.float32)


def _frame(z: np.ndarray, albedo: float | np.ndarray = 0.8, gloss: float | np.ndarray = 0.0):  # type: ignore[no-untyped-def]
    rgb = np.full((H, W, 3), 128, np.uint8)
    seg = np.zeros((H, W), np.int32)
    a = np.broadcast_to(np.asarray(albedo, np.float32), (H, W)).copy()
    g = np.broadcast_to(np.asarray(gloss, np.float32), (H, W)).copy()
    return rgb, z, seg, a, g


def _run(sc: Scenario, frame, seed: int = 0):  # type: ignore[no-untyped-def]
    return apply_sensor(*frame, sc, np.random.default_rng(seed))


def _step_scene(sc: Scenario) -> np.ndarray:
    """A wall at 1.0 m facing the camera, a square block 0.2 m nearer in the middle (columns 60-99)."""
    z = np.full((H, W), 1.0, np.float32)
    z[40:80, 60:100] = 0.8
    return z


def test_all_effects_off_leaves_the_depth_exact():
    sc = _scenario()
    z = _step_scene(sc)
    _, d = _run(sc, _frame(z))
    assert np.array_equal(d, z)


def test_occlusion_band_is_left_of_the_nearer_block_and_as_wide_as_the_disparity_step():
    sc = _scenario(occlusion=True)
    _, d = _run(sc, _frame(_step_scene(sc)))
    missing = np.isnan(d)
    band = sc.camera.fx_px * sc.sensor.baseline_m * (1 / 0.8 - 1 / 1.0)  # 1.875 px here
    rows = slice(40, 80)
    cols = np.nonzero(missing[rows].any(axis=0))[0]
    assert cols.size and cols.max() < 60 and cols.min() >= 60 - math.ceil(band)  # only just left of it
    assert not missing[:40].any() and not missing[80:].any()  # not above or below the block
    assert not missing[:, 100:].any()  # not on the right: the second view sees that side


def test_flying_pixels_only_at_the_depth_jump_and_between_the_two_surfaces():
    sc = _scenario(flying=True)
    z = _step_scene(sc)
    _, d = _run(sc, _frame(z))
    changed = d != z
    assert changed.any()
    ii, jj = np.nonzero(changed)
    near_edge = ((ii >= 39) & (ii <= 80) & ((np.abs(jj - 60) <= 1) | (np.abs(jj - 99) <= 1))) | (
        (jj >= 59) & (jj <= 100) & ((np.abs(ii - 40) <= 1) | (np.abs(ii - 79) <= 1))
    )
    assert near_edge.all()
    assert np.all((d[changed] > 0.8) & (d[changed] < 1.0))


def test_quantised_depth_lies_on_disparity_steps_that_grow_as_z_squared():
    sc = _scenario(quantise=True)
    fb = sc.camera.fx_px * sc.sensor.baseline_m
    for z0 in (0.5, 1.0, 2.0):
        z = _plane_z(sc, np.array([0.0, 0.3, -1.0]), np.array([0.0, 0.0, z0]))
        _, d = _run(sc, _frame(z))
        k = fb / d / sc.sensor.disparity_step_px
        assert np.allclose(k, np.round(k), atol=1e-3)
        levels = np.unique(np.round(d[np.isfinite(d)], 6))
        step = np.median(np.diff(levels))
        expected = z0**2 * sc.sensor.disparity_step_px / fb
        assert 0.5 * expected < step < 1.6 * expected, (z0, step, expected)


def test_dark_surfaces_lose_depth_and_bright_ones_keep_it():
    sc = _scenario(dark=True)
    z = np.full((H, W), 1.0, np.float32)
    albedo = np.full((H, W), 0.8, np.float32)
    albedo[:, :40] = 0.03  # black cloth
    _, d = _run(sc, _frame(z, albedo))
    assert np.isnan(d[:, :39]).all() and np.isfinite(d[:, 41:]).all()


def test_specular_surfaces_lose_depth_only_near_the_mirror_direction():
    sc = _scenario(specular=True)
    facing = _plane_z(sc, np.array([0.0, 0.0, -1.0]), np.array([0.0, 0.0, 1.0]))
    tilted = _plane_z(sc, np.array([0.0, math.sin(math.radians(40)), -math.cos(math.radians(40))]),
                      np.array([0.0, 0.0, 1.0]))  # fmt: skip
    _, d_face = _run(sc, _frame(facing, gloss=0.9))
    _, d_tilt = _run(sc, _frame(tilted, gloss=0.9))
    _, d_matte = _run(sc, _frame(facing, gloss=0.0))
    centre = np.isnan(d_face[50:70, 70:90])
    assert centre.all()  # the mirror direction: the projector saturates the polished face
    assert np.isfinite(d_tilt).all() and np.isfinite(d_matte).all()


def test_grazing_angles_lose_depth():
    sc = _scenario(grazing=True)
    steep = _plane_z(sc, np.array([math.sin(math.radians(85)), 0.0, -math.cos(math.radians(85))]),
                     np.array([0.0, 0.0, 1.0]))  # fmt: skip
    mild = _plane_z(sc, np.array([math.sin(math.radians(45)), 0.0, -math.cos(math.radians(45))]),
                    np.array([0.0, 0.0, 1.0]))  # fmt: skip
    _, d_steep = _run(sc, _frame(np.where(steep > 0, steep, np.inf).astype(np.float32)))
    _, d_mild = _run(sc, _frame(mild))
    # the steep plane is seen beyond 78 deg from x = -0.093 (u = 66) to where it passes the camera
    assert np.isnan(d_steep[:, 66:]).all() and np.isfinite(d_steep[:, 48:60]).all()
    assert np.isfinite(d_mild).all()  # 45 deg +- the half field of view (28 deg): seen everywhere


def test_out_of_range_reads_missing():
    sc = _scenario()
    z = np.full((H, W), 1.0, np.float32)
    z[:, :20], z[:, -20:] = 0.2, 3.5
    _, d = _run(sc, _frame(z))
    assert np.isnan(d[:, :20]).all() and np.isnan(d[:, -20:]).all() and np.isfinite(d[:, 20:-20]).all()


def test_exposure_noise_grows_as_light_drops_and_bright_light_clips():
    std = {}
    for intensity in (1.0, 0.2, 0.05):
        sc = _scenario(intensity=intensity, exposure=True)
        rgb, _ = _run(sc, _frame(np.full((H, W), 1.0, np.float32)))
        std[intensity] = float(rgb.astype(float).std())
    # down to x0.2 a longer exposure (up to 4x) collects the same electrons: the same noise; below it
    # the gain amplifies the noise
    assert abs(std[0.2] - std[1.0]) < 0.1 * std[1.0] and std[0.05] > 1.5 * std[1.0]
    assert 1.0 < std[1.0] < 4.0  # near the gaussian model's 1.5 levels at the nominal exposure
    # auto-exposure serves the mean: a white patch in a dark scene saturates, the dark scene does not
    sc = _scenario(intensity=1.0, exposure=True)
    rgb = np.full((H, W, 3), 50, np.uint8)
    rgb[:, :16] = 255
    frame = (rgb, np.full((H, W), 1.0, np.float32), np.zeros((H, W), np.int32), np.full((H, W), 0.8, np.float32),
             np.zeros((H, W), np.float32))  # fmt: skip
    out, _ = apply_sensor(*frame, sc, np.random.default_rng(0))
    assert (out[:, :16] == 255).mean() > 0.9 and (out[:, 16:] == 255).mean() == 0.0


def test_highlights_brighten_only_glossy_pixels_near_the_half_vector():
    sc = _scenario(highlights=True)
    z = np.full((H, W), 1.0, np.float32)
    gloss = np.zeros((H, W), np.float32)
    gloss[:, W // 2 :] = 1.0
    rgb, _ = _run(sc, _frame(z, gloss=gloss))
    assert (rgb[:, : W // 2] == 128).all()
    assert rgb[:, W // 2 :].max() > 128


def test_the_same_seed_gives_the_same_frame_and_switching_one_effect_keeps_the_others_noise():
    sc = _scenario(quantise=True, flying=True, exposure=True, occlusion=True)
    frame = _frame(_step_scene(sc))
    a = _run(sc, frame, 3)
    b = _run(sc, frame, 3)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1], equal_nan=True)
    no_flying = dataclasses.replace(sc, sensor=dataclasses.replace(sc.sensor, flying=False))
    c = _run(no_flying, frame, 3)
    assert np.array_equal(a[0], c[0])  # the colour noise does not depend on the depth effects


@pytest.mark.parametrize("bad", [dict(model="lidar"), dict(baseline_m=0.0), dict(flying_probability=2.0)])
def test_bad_sensor_settings_are_refused_naming_the_field(bad):
    with pytest.raises(ValueError, match="sensor"):
        Scenario(sensor=SensorSpec(**bad)).validate()  # type: ignore[arg-type]


def test_through_the_cell_a_black_box_loses_its_depth_and_a_white_one_keeps_it():
    """The simulated cell with the active-stereo sensor: materials come from the scenario's objects."""
    from edgegrasp.scenario import ObjectSpec
    from edgegrasp.sim.cell import Cell, add_noise

    objects = (
        ObjectSpec("black_box", "box", (0.05, 0.05, 0.05), (0.03, 0.03, 0.03, 1.0), (0.22, -0.12), 0.3),
        ObjectSpec("white_box", "box", (0.05, 0.05, 0.05), (0.92, 0.92, 0.90, 1.0), (0.30, -0.02), 0.3),
    )
    sc = Scenario(objects=objects, sensor=SensorSpec(model="active_stereo")).validate()
    with Cell(sc) as cell:
        clean = cell.render()
        assert clean.albedo is not None and clean.gloss is not None
        frame = add_noise(clean, sc, np.random.default_rng(0))
        again = add_noise(cell.render(), sc, np.random.default_rng(0))
        ids = {name: cell.objects[name] for name in ("black_box", "white_box")}
    hole = {n: float(np.isnan(frame.depth_m[clean.seg == b]).mean()) for n, b in ids.items()}
    assert hole["black_box"] > 0.9 and hole["white_box"] < 0.1, hole
    table = clean.seg == cell.table
    assert np.isnan(frame.depth_m[table]).mean() < 0.05  # the table keeps its depth, but for the bands
    assert np.array_equal(frame.rgb, again.rgb) and np.array_equal(frame.depth_m, again.depth_m, equal_nan=True)
