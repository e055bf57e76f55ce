"""Vectorised PoE against the single-configuration PoE; the analytic workspace shell."""

import numpy as np
import pytest

from edgegrasp.arm.kinematics import (
    fk_p_BF,
    fk_X_BG,
    jacobian_body,
    jacobian_space,
    tcp_positions,
    transform_home_point,
    wrist_centres,
)
from edgegrasp.arm.spec import default_arm
from tests.conftest import random_q


@pytest.mark.parametrize("side", ["right", "left"])
def test_vectorised_matches_single(side):
    spec = default_arm(side)
    Q = random_q(spec, 1000, seed=2)
    P_F, P_G = wrist_centres(spec, Q), tcp_positions(spec, Q)
    assert P_F.shape == (1000, 3) and P_F.dtype == np.float64
    for i in range(0, 1000, 7):
        assert np.allclose(P_F[i], fk_p_BF(spec, Q[i]), atol=1e-13)
        assert np.allclose(P_G[i], fk_X_BG(spec, Q[i])[:3, 3], atol=1e-13)


def test_float32_path_is_close_and_keeps_dtype():
    spec = default_arm()
    Q = random_q(spec, 10000, seed=3)
    P32 = wrist_centres(spec, Q.astype(np.float32))
    assert P32.dtype == np.float32
    assert np.abs(P32 - wrist_centres(spec, Q)).max() < 1e-6


def test_wrist_centre_shell():
    """arm.md: every wrist centre lies in 0.13408 <= |p_BF| <= 0.518 m, and both bounds are reached."""
    spec = default_arm()
    r = np.linalg.norm(wrist_centres(spec, random_q(spec, 200_000, seed=4)), axis=1)
    assert r.min() >= spec.inner_radius_m - 1e-12 and r.max() <= spec.reach_m + 1e-12
    assert r.min() < spec.inner_radius_m + 2e-3 and r.max() > spec.reach_m - 2e-3


def test_wrist_joints_do_not_move_the_wrist_centre():
    spec = default_arm()
    Q = random_q(spec, 100, seed=5)
    Q2 = Q.copy()
    Q2[:, 4:] = 0.0
    assert np.allclose(wrist_centres(spec, Q), wrist_centres(spec, Q2), atol=1e-15)


def test_point_on_no_axis_moves_with_every_joint():
    spec = default_arm()
    Q = random_q(spec, 50, seed=6)
    p = np.array([0.01, 0.02, -0.6])
    from edgegrasp.arm.screw import poe_space

    M = np.eye(4)
    M[:3, 3] = p
    expected = np.array([poe_space(spec.screws, M, q)[:3, 3] for q in Q])
    assert np.allclose(transform_home_point(spec, Q, p), expected, atol=1e-13)


def test_shapes_are_checked():
    spec = default_arm()
    with pytest.raises(ValueError, match=r"\(n, 6\)"):
        wrist_centres(spec, np.zeros(6))
    with pytest.raises(ValueError, match="one configuration"):
        fk_X_BG(spec, np.zeros((2, 6)))


def test_body_and_space_jacobians_agree():
    spec = default_arm()
    from edgegrasp.arm.screw import adjoint

    for q in random_q(spec, 10, seed=7):
        assert np.allclose(adjoint(fk_X_BG(spec, q)) @ jacobian_body(spec, q), jacobian_space(spec, q), atol=1e-12)
