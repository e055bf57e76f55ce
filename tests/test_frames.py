import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from edgegrasp.frames import (
    R_to_quat_xyzw,
    R_to_rpy,
    X_from_pybullet,
    X_to_pybullet,
    inv_X,
    make_X,
    pose_error,
    quat_xyzw_to_R,
    rotation_angle_rad,
    rpy_to_R,
    twist_from_pin,
)

angles = st.floats(-math.pi, math.pi, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(-1, 1, allow_nan=False), min_size=4, max_size=4).filter(lambda v: np.linalg.norm(v) > 1e-3))
def test_quaternion_round_trip(v):
    q = np.array(v) / np.linalg.norm(v)
    R = quat_xyzw_to_R(q)
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-12) and np.linalg.det(R) > 0
    q2 = R_to_quat_xyzw(R)
    assert q2[3] >= 0
    assert np.allclose(q2, q, atol=1e-9) or np.allclose(q2, -q, atol=1e-9)  # w = 0: either sign


@settings(max_examples=300, deadline=None)
@given(angles, st.floats(-math.pi / 2 + 1e-6, math.pi / 2 - 1e-6), angles)
def test_rpy_round_trip(r, p, y):
    R = rpy_to_R(np.array([r, p, y]))
    assert np.allclose(rpy_to_R(R_to_rpy(R)), R, atol=1e-9)


def test_rpy_gimbal_lock_reconstructs_rotation():
    for pitch in (math.pi / 2, -math.pi / 2):
        R = rpy_to_R(np.array([0.3, pitch, -0.7]))
        assert np.allclose(rpy_to_R(R_to_rpy(R)), R, atol=1e-9)


def test_inverse_and_pose_error():
    X = make_X(rpy_to_R(np.array([0.1, 0.2, 0.3])), np.array([0.4, -0.5, 0.6]))
    assert np.allclose(X @ inv_X(X), np.eye(4), atol=1e-15)
    rot, dist = pose_error(X, X)
    assert rot < 1e-12 and dist == 0.0
    Y = make_X(X[:3, :3] @ rpy_to_R(np.array([0.0, 0.0, 0.01])), X[:3, 3] + [0.001, 0, 0])
    rot, dist = pose_error(Y, X)
    assert math.isclose(rot, 0.01, rel_tol=1e-9) and math.isclose(dist, 0.001, rel_tol=1e-9)


def test_rotation_angle_near_pi():
    R = rpy_to_R(np.array([math.pi, 0.0, 0.0]))
    assert math.isclose(rotation_angle_rad(R), math.pi, rel_tol=1e-12)


def test_pybullet_conversion_round_trip():
    X = make_X(rpy_to_R(np.array([0.5, -0.2, 2.0])), np.array([1.0, 2.0, 3.0]))
    pos, quat = X_to_pybullet(X)
    assert np.allclose(X_from_pybullet(pos, quat), X, atol=1e-12)


def test_twist_ordering_from_pinocchio():
    v = np.arange(6.0)  # (linear 0 1 2, angular 3 4 5)
    assert twist_from_pin(v).tolist() == [3, 4, 5, 0, 1, 2]
    J = np.arange(12.0).reshape(6, 2)
    assert np.array_equal(twist_from_pin(J)[:3], J[3:])
