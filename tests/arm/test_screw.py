"""Screw theory: exp/log round trips (including near 0 and pi), against Pinocchio; Jacobians vs finite differences."""

import math

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from edgegrasp.arm import screw
from edgegrasp.frames import inv_X, twist_from_pin

unit3 = st.lists(st.floats(-1, 1, allow_nan=False), min_size=3, max_size=3).filter(lambda v: np.linalg.norm(v) > 1e-2)
special_angles = [
    0.0,
    1e-14,
    1e-9,
    1e-6,
    1e-4,
    0.3,
    math.pi / 2,
    3.0,
    math.pi - 1e-4,
    math.pi - 1e-7,
    math.pi - 1e-10,
    math.pi,
]


def _unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def test_hat_vee_inverse():
    w = np.array([0.1, -0.2, 0.3])
    v = np.array([1.0, 2.0, 3.0])
    assert np.array_equal(screw.vee3(screw.hat3(w)), w)
    assert np.allclose(screw.hat3(w) @ v, np.cross(w, v))
    S = np.concatenate([w, v])
    assert np.array_equal(screw.vee6(screw.hat6(S)), S)


@settings(max_examples=200, deadline=None)
@given(unit3, st.sampled_from(special_angles) | st.floats(0, math.pi))
def test_so3_round_trip(axis, theta):
    w = _unit(axis)
    R = screw.exp3(w * theta)
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-14)
    assert np.allclose(R, pin.exp3(w * theta), atol=1e-14)
    back = screw.log3(R)
    # at theta = pi the axis sign is ambiguous: compare rotations, and the vector otherwise
    assert np.allclose(screw.exp3(back), R, atol=1e-13)
    if theta < math.pi - 1e-6:
        assert np.allclose(back, w * theta, atol=1e-12)
    assert abs(np.linalg.norm(back) - theta) < 1e-9


@settings(max_examples=200, deadline=None)
@given(
    unit3,
    st.sampled_from(special_angles) | st.floats(0, math.pi),
    st.lists(st.floats(-2, 2), min_size=3, max_size=3),
)
def test_se3_round_trip_and_pinocchio(axis, theta, v):
    xi = np.concatenate([_unit(axis) * theta, np.array(v)])
    X = screw.exp6(xi)
    X_pin = pin.exp6(pin.Motion(xi[3:], xi[:3])).homogeneous  # Pinocchio orders (linear, angular)
    assert np.allclose(X, X_pin, atol=1e-12)
    back = screw.log6(X)
    assert np.allclose(screw.exp6(back), X, atol=1e-11)
    if theta < math.pi - 1e-6:
        assert np.allclose(back, xi, atol=1e-10)
        assert np.allclose(back, twist_from_pin(pin.log6(pin.SE3(X)).vector), atol=1e-9)


def test_pure_translation():
    xi = np.array([0, 0, 0, 0.1, -0.2, 0.3])
    X = screw.exp6(xi)
    assert np.array_equal(X[:3, :3], np.eye(3)) and np.allclose(X[:3, 3], xi[3:])
    assert np.allclose(screw.log6(X), xi)


def test_adjoint_maps_twists():
    rng = np.random.default_rng(3)
    for _ in range(20):
        X = screw.exp6(rng.normal(size=6))
        V = rng.normal(size=6)
        lhs = screw.adjoint(X) @ V
        rhs = screw.vee6(X @ screw.hat6(V) @ inv_X(X))
        assert np.allclose(lhs, rhs, atol=1e-12)


@pytest.fixture(scope="module")
def chain():
    from edgegrasp.arm.spec import default_arm

    spec = default_arm()
    return spec.screws, spec.M_G


def test_space_jacobian_finite_differences(chain):
    S, M = chain
    rng = np.random.default_rng(5)
    h = 1e-6
    for _ in range(20):
        th = rng.uniform(-2, 2, 6)
        J = screw.jacobian_space(S, th)
        X = screw.poe_space(S, M, th)
        for i in range(6):
            d = np.zeros(6)
            d[i] = h
            Xp, Xm = screw.poe_space(S, M, th + d), screw.poe_space(S, M, th - d)
            V = screw.vee6((Xp - Xm) / (2 * h) @ inv_X(X))  # spatial twist [V_s] = Xdot X^-1
            assert np.allclose(J[:, i], V, atol=1e-8)


def test_body_jacobian_finite_differences(chain):
    S, M = chain
    rng = np.random.default_rng(6)
    h = 1e-6
    for _ in range(20):
        th = rng.uniform(-2, 2, 6)
        J = screw.jacobian_body(S, M, th)
        X = screw.poe_space(S, M, th)
        for i in range(6):
            d = np.zeros(6)
            d[i] = h
            V = screw.vee6(inv_X(X) @ (screw.poe_space(S, M, th + d) - screw.poe_space(S, M, th - d)) / (2 * h))
            assert np.allclose(J[:, i], V, atol=1e-8)


def test_body_screws_give_same_pose(chain):
    S, M = chain
    B = screw.body_screws(S, M)
    th = np.array([0.3, 0.4, 0.5, 1.0, -0.2, 0.6])
    X_body = M.copy()
    for b, t in zip(B, th, strict=True):
        X_body = X_body @ screw.exp6(b * t)
    assert np.allclose(X_body, screw.poe_space(S, M, th), atol=1e-14)
