"""IK: closed-form branches, DLS, the grasp family; unreachable targets give reasons, never exceptions."""

import math

import numpy as np
import pytest

from edgegrasp.arm.analytic import ClosedFormIK, supports_closed_form
from edgegrasp.arm.ik import (
    GraspFamilyConfig,
    IkConfig,
    grasp_candidates,
    grasp_feasible,
    solve_grasp_ik,
    solve_ik,
)
from edgegrasp.arm.kinematics import fk_X_BG
from edgegrasp.frames import make_X, pose_error, rpy_to_R
from tests.conftest import random_q

# Deterministic settings for tests: no wall-clock cut-off, a fixed number of attempts.
NO_CLOCK = 1e7


def _within_limits(arm, q):
    return bool(np.all(q >= arm.lower_rad - 1e-12) and np.all(q <= arm.upper_rad + 1e-12))


def test_1000_random_reachable_poses(arm):
    """FK of random q in limits, IK from a random seed: < 1e-5 pose error, within limits."""
    rng = np.random.default_rng(21)
    cfg = IkConfig(timeout_ms=NO_CLOCK)
    worst = 0.0
    for q_true in random_q(arm.spec, 1000, seed=20):
        X = arm.fk(q_true)
        res = solve_ik(arm, X, rng.uniform(arm.lower_rad, arm.upper_rad), cfg)
        assert res.success, res.reason
        assert _within_limits(arm, res.q_rad)
        rot, dist = pose_error(fk_X_BG(arm.spec, res.q_rad), X)
        worst = max(worst, rot + dist)
    assert worst < 1e-5


def test_dls_alone_solves_most_poses(right_arm):
    """The generic DLS path (no closed form), given attempts instead of a clock."""
    rng = np.random.default_rng(22)
    cfg = IkConfig(method="dls", timeout_ms=NO_CLOCK, max_attempts=60)
    results = [
        solve_ik(right_arm, right_arm.fk(q), rng.uniform(right_arm.lower_rad, right_arm.upper_rad), cfg)
        for q in random_q(right_arm.spec, 200, seed=23)
    ]
    ok = [r for r in results if r.success]
    assert len(ok) >= 196
    assert all(r.reason == "converged by DLS" and r.error < 1e-5 and _within_limits(right_arm, r.q_rad) for r in ok)


def test_closed_form_contains_the_true_configuration(arm):
    cf = ClosedFormIK(arm.spec)
    for q_true in random_q(arm.spec, 500, seed=24):
        branches = cf.solve(fk_X_BG(arm.spec, q_true))
        assert len(branches) >= 1
        assert np.min(np.abs(branches - q_true).max(axis=1)) < 1e-7
        for b in branches:
            rot, dist = pose_error(fk_X_BG(arm.spec, b), fk_X_BG(arm.spec, q_true))
            assert rot < 1e-9 and dist < 1e-9 and _within_limits(arm, b)


def test_closed_form_structure_check(right_arm):
    import dataclasses

    assert supports_closed_form(right_arm.spec)
    moved = np.array(right_arm.spec.q_points_m)
    moved[2] = (0.0, 0.05, 0.0)  # humeral axis no longer through the shoulder
    bent = dataclasses.replace(right_arm.spec, q_points_m=moved)
    assert not supports_closed_form(bent)
    with pytest.raises(ValueError, match="closed-form"):
        ClosedFormIK(bent)


def test_position_mode(right_arm):
    cfg = IkConfig(mode="position", timeout_ms=NO_CLOCK)
    for q in random_q(right_arm.spec, 200, seed=25):
        X = right_arm.fk(q)
        target = make_X(np.eye(3), X[:3, 3])  # orientation ignored
        res = solve_ik(right_arm, target, None, cfg)
        assert res.success and res.error < 1e-5 and _within_limits(right_arm, res.q_rad)
        assert np.linalg.norm(right_arm.fk(res.q_rad)[:3, 3] - X[:3, 3]) < 1e-5


def test_unreachable_targets_return_reasons(right_arm):
    far = make_X(rpy_to_R(np.array([math.pi, 0, 0])), np.array([0.8, 0.0, 0.0]))
    res = solve_ik(right_arm, far)
    assert not res.success and res.reason.startswith("unreachable") and "beyond the reach" in res.reason
    res = solve_ik(right_arm, far, config=IkConfig(mode="position"))
    assert not res.success and "TCP reach" in res.reason
    # wrist centre inside the elbow-limited cavity: F at 5 cm from the shoulder
    R = np.eye(3)
    inside = make_X(R, R @ np.array([0, 0, 0.12]) + np.array([0.05, 0, 0]))
    res = solve_ik(right_arm, inside)
    assert not res.success and "cavity" in res.reason


def test_reachable_position_with_infeasible_orientation(right_arm):
    """Gripper pointing straight up at a point in front of the hip: the wrist limits forbid it."""
    X = make_X(np.eye(3), np.array([0.2, 0.0, -0.3]))  # z_G = +z_B
    res = solve_ik(right_arm, X, config=IkConfig(timeout_ms=NO_CLOCK, max_attempts=20))
    assert not res.success
    assert "no solution within joint limits" in res.reason and res.attempts == 20
    assert _within_limits(right_arm, res.q_rad)


def test_deterministic(right_arm):
    X = right_arm.fk(np.array([0.3, 0.4, 0.5, 1.0, -0.2, 0.6]))
    cfg = IkConfig(method="dls", timeout_ms=NO_CLOCK, seed=7)
    a = solve_ik(right_arm, X, np.zeros(6), cfg)
    b = solve_ik(right_arm, X, np.zeros(6), cfg)
    assert a.q_rad.tobytes() == b.q_rad.tobytes() and a.iterations == b.iterations


def test_an_iteration_budget_ignores_the_clock(right_arm):
    """budget="iterations": a 1 ns wall-clock budget changes nothing (a loaded machine's answer is an
    idle one's); with the time budget the same search is cut after its first iteration."""
    X = right_arm.fk(np.array([0.3, 0.4, 0.5, 1.0, -0.2, 0.6]))
    full = solve_ik(right_arm, X, np.zeros(6), IkConfig(method="dls", timeout_ms=NO_CLOCK, seed=7))
    tiny = solve_ik(right_arm, X, np.zeros(6), IkConfig(method="dls", timeout_ms=1e-6, seed=7, budget="iterations"))
    assert full.success and tiny.q_rad.tobytes() == full.q_rad.tobytes() and tiny.iterations == full.iterations
    cut = solve_ik(right_arm, X, np.zeros(6), IkConfig(method="dls", timeout_ms=1e-6, seed=7))
    assert cut.iterations == 1 and "time budget" in cut.reason
    with pytest.raises(ValueError, match="budget"):
        IkConfig(budget="seconds")  # type: ignore[arg-type]


def test_bad_targets_raise_value_errors(right_arm):
    with pytest.raises(ValueError, match="NaN"):
        solve_ik(right_arm, np.full((4, 4), np.nan))
    with pytest.raises(ValueError, match=r"\(4, 4\)"):
        solve_ik(right_arm, np.eye(3))
    with pytest.raises(ValueError, match="proper rotation"):
        solve_ik(right_arm, np.diag([1.0, 1.0, -1.0, 1.0]))
    with pytest.raises(ValueError, match="mode"):
        IkConfig(mode="orientation")  # type: ignore[arg-type]


# --- grasp family -------------------------------------------------------------------------------


def test_grasp_candidates_respect_the_family():
    cfg = GraspFamilyConfig()
    cands = grasp_candidates(np.array([0.25, -0.1, -0.3]), 0.3, "box", cfg)
    assert len(cands) == 4 * (1 + cfg.tilt_levels * cfg.azimuth_samples)
    for c in cands:
        z_G, y_G = c.X_BG[:3, 2], c.X_BG[:3, 1]
        assert math.degrees(math.acos(-z_G[2])) <= 45.0 + 1e-9  # approach within 45 deg of down
        assert abs(y_G @ z_G) < 1e-12 and np.isclose(np.linalg.det(c.X_BG[:3, :3]), 1.0)
        assert np.allclose(c.X_BG[:3, 3], (0.25, -0.1, -0.3))


def test_grasp_ik_feasible_in_front_of_the_shoulder(right_arm):
    res = solve_grasp_ik(right_arm, np.array([0.25, -0.10, -0.30]), 0.3, "box")
    assert res.success and res.n_feasible >= 1 and res.tilt_rad <= math.pi / 4 + 1e-12
    rot, dist = pose_error(fk_X_BG(right_arm.spec, res.q_rad), res.X_BG)
    assert rot < 1e-9 and dist < 1e-9
    assert _within_limits(right_arm, res.q_rad) and 0 <= res.margin <= 0.5


def test_grasp_feasible_answers_as_the_full_grasp_search(right_arm):
    """The placement check stops at the first solution: it must agree with solve_grasp_ik everywhere,
    over a region that holds feasible, infeasible and out-of-reach points."""
    rng = np.random.default_rng(5)
    answers = []
    for _ in range(60):
        p = np.array([rng.uniform(0.05, 0.6), rng.uniform(-0.5, 0.3), rng.uniform(-0.45, -0.15)])
        yaw, symmetry = float(rng.uniform(0, math.pi)), ("box", "cylinder")[int(rng.integers(2))]
        full = solve_grasp_ik(right_arm, p, yaw, symmetry).success  # type: ignore[arg-type]
        assert grasp_feasible(right_arm, p, yaw, symmetry) == full  # type: ignore[arg-type]
        answers.append(full)
    assert 0 < sum(answers) < len(answers)  # both answers were exercised


def test_grasp_ik_reports_why_not(right_arm):
    res = solve_grasp_ik(right_arm, np.array([0.9, 0.0, -0.30]), 0.0)
    assert not res.success and "outside the reachable shell" in res.reason and res.q_rad is None
    with pytest.raises(ValueError, match="grasp point"):
        solve_grasp_ik(right_arm, np.array([0.2, np.nan, -0.3]), 0.0)
    with pytest.raises(ValueError, match="symmetry"):
        solve_grasp_ik(right_arm, np.array([0.2, 0.0, -0.3]), 0.0, "sphere")  # type: ignore[arg-type]


def test_arm_md_grasp_feasibility_claim(right_arm):
    """arm.md: top-down grasps with free yaw are infeasible over most of the table region, while a
    tilt of up to 45 deg with the gripper's symmetry makes nearly every point graspable."""
    from edgegrasp.arm.reach import grasp_reachability

    xs, ys = np.linspace(0.15, 0.35, 5), np.linspace(-0.30, 0.10, 5)
    yaws = np.linspace(0, math.pi, 6, endpoint=False)
    top_down = grasp_reachability(right_arm, xs, ys, -0.30, yaws, "parallel", GraspFamilyConfig(tilt_levels=0))
    tilted = grasp_reachability(right_arm, xs, ys, -0.30, yaws, "parallel", GraspFamilyConfig())
    assert top_down.fraction_yaws.mean() < 0.5
    assert tilted.fraction_yaws.mean() > 0.95
