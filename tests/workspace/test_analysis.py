"""The analysis against arm.md's analytic facts and internal cross-checks."""

import math

import numpy as np
import pytest

from edgegrasp.arm.spec import default_arm
from edgegrasp.workspace.analysis import analyse, run_chunks
from edgegrasp.workspace.boundary import extract_boundary
from edgegrasp.workspace.fit import fit_auto, fit_paper
from edgegrasp.workspace.sampling import ChunkExtrema, WorkspaceConfig, make_grids


def test_cloud_inside_the_analytic_shell(right_analysis):
    c = right_analysis.checks
    assert c["inside_shell"] is True
    spec = default_arm()
    assert spec.inner_radius_m - 1e-6 <= c["r_min_m"] < spec.inner_radius_m + 0.01
    assert spec.reach_m - 0.005 < c["r_max_m"] <= spec.reach_m + 1e-6


def test_outer_boundary_on_the_sphere_where_the_straight_arm_reaches(right_analysis):
    c = right_analysis.checks
    assert c["full_sphere_cells"] > 500
    d = c["outer_distance_to_sphere_mm"]
    assert d["median"] < 0.5 and d["max"] < 6.0  # 2 M samples here; make bench checks 12 M against 2 mm


def test_layer_z_ranges_from_the_analytic_bound(right_analysis):
    layers = right_analysis.layers
    assert len(layers) == 25
    assert layers[0].z_lo_m == pytest.approx(-0.518) and layers[-1].z_hi_m == pytest.approx(0.518)
    heights = [L.z_hi_m - L.z_lo_m for L in layers]
    assert np.allclose(heights, 2 * 0.518 / 25)


def test_areas_agree_with_the_occupancy_grid(right_analysis):
    for L in right_analysis.layers:
        if L.samples > 200_000:
            assert L.area_fit_m2 == pytest.approx(L.area_grid_m2, rel=0.03), L.index
    an = right_analysis
    assert an.volume_fit_m3 == pytest.approx(an.volume_voxel_m3, rel=0.06)
    # the shell's volume bounds the workspace volume
    assert an.volume_fit_m3 < 4 / 3 * math.pi * (0.518**3 - 0.13408**3)


def test_fits_describe_the_boundary(right_analysis):
    for L in right_analysis.layers[3:-3]:
        assert L.outer_fit is not None and L.inner_fit is not None
        assert L.outer_fit.rms_m < 0.010  # at 2 M samples the boundary points scatter by millimetres
        assert 1 <= len(L.outer_fit.pieces) <= 4


def test_convergence_is_reported(right_analysis):
    conv = right_analysis.convergence
    assert conv["samples"] == [500_000, 1_000_000, 2_000_000]
    for k in ("quarter_to_half", "half_to_full"):
        assert conv[k]["median_mm"] >= 0 and np.isfinite(conv[k]["p95_mm"])
    # the boundary moves less as N grows
    assert conv["half_to_full"]["p95_mm"] <= conv["quarter_to_half"]["p95_mm"] * 1.5


def test_analyse_needs_every_chunk():
    spec = default_arm()
    cfg = WorkspaceConfig(samples=40_000)
    chunks, _ = run_chunks(spec, cfg)
    with pytest.raises(ValueError, match="expected 4 chunks"):
        analyse(spec, cfg, chunks[:3])


def _synthetic_extrema(radius: np.ndarray, cfg: WorkspaceConfig) -> ChunkExtrema:
    """One populated layer (index 12) whose outer boundary follows radius[sector] (inner at 0.1 m)."""
    g = make_grids(default_arm(), cfg)
    L, S = g.layers, g.sectors
    ang = (np.arange(S) + 0.5) * g.sector_width_rad
    outer_rho = np.full(L * S, -np.inf, np.float32)
    inner_rho = np.full(L * S, np.inf, np.float32)
    outer_xyz = np.full((L * S, 3), np.nan, np.float32)
    inner_xyz = np.full((L * S, 3), np.nan, np.float32)
    k = 12 * S + np.arange(S)
    outer_rho[k] = radius
    outer_xyz[k] = np.stack([radius * np.cos(ang), radius * np.sin(ang), np.zeros(S)], axis=1)
    inner_rho[k] = 0.1
    inner_xyz[k] = np.stack([0.1 * np.cos(ang), 0.1 * np.sin(ang), np.zeros(S)], axis=1)
    count = np.zeros(L * S, np.int64)
    count[k] = 100
    z = np.zeros((1, 1, 1), bool)
    return ChunkExtrema(outer_rho, outer_xyz, inner_rho, inner_xyz, count, z, z, 0.1, 0.5, 0.0, 0.0, 100 * S)


def test_pseudo_boundary_point_is_flagged():
    cfg = WorkspaceConfig(samples=1000)
    radius = np.full(120, 0.45)
    radius[40] = 0.30  # a spike inward: a pseudo-boundary point
    ext = _synthetic_extrema(radius, cfg)
    b = extract_boundary(ext, make_grids(default_arm(), cfg), pseudo_factor=3.0)
    outer = b.select(12, 1, include_pseudo=True)
    flagged = set(b.sector[outer[b.pseudo[outer]]])
    assert 40 in flagged
    assert flagged <= {39, 40, 41}  # the paper's rule also drops the spike's two neighbours
    assert not b.pseudo[b.select(12, 0, include_pseudo=True)].any()
    # the pieces' distances are in metres: the median adjacent distance on a 0.45 m circle, 3 deg apart
    assert b.threshold_m[12, 1] == pytest.approx(3 * 2 * 0.45 * math.sin(math.radians(1.5)), rel=1e-3)


def test_fit_recovers_a_known_piecewise_polynomial():
    alpha = np.sort(np.random.default_rng(0).uniform(0, 2 * math.pi, 400))
    rho = np.where(alpha < math.pi, 0.4 + 0.02 * alpha, 0.4 + 0.02 * math.pi - 0.01 * (alpha - math.pi) ** 2)
    fit = fit_auto(alpha, rho)
    assert fit.rms_m < 1e-9 and fit.max_m < 1e-8
    assert np.allclose(fit.evaluate(alpha), rho, atol=1e-8)
    circle = fit_auto(alpha, np.full_like(alpha, 0.3))
    assert len(circle.pieces) == 1 and circle.pieces[0].degree == 0 and circle.rms_m < 1e-12


def test_paper_preset_has_the_paper_pieces():
    alpha = np.linspace(0, 2 * math.pi, 240, endpoint=False)
    rho = 0.4 + 0.05 * np.sin(alpha)
    fit = fit_paper(alpha, rho)
    got = [(round(p.start_rad, 6), round(p.start_rad + p.length_rad, 6), p.degree) for p in fit.pieces]
    assert got == [(0.0, round(math.pi / 2, 6), 4), (round(math.pi / 2, 6), round(3 * math.pi / 2, 6), 1),
                   (round(3 * math.pi / 2, 6), round(2 * math.pi, 6), 5)]  # fmt: skip
    # coefficients in alpha reproduce the curve on each piece
    for p in fit.pieces:
        a = np.linspace(p.start_rad, p.start_rad + p.length_rad, 7, endpoint=False)
        assert np.allclose(np.polynomial.polynomial.polyval(a, p.coef_alpha()), p.evaluate(a), atol=1e-9)
