"""The spec against design/arm.md's reference table, the mirror rule, validation."""

import math

import numpy as np
import pytest

from edgegrasp.arm.kinematics import fk_p_BF, fk_X_BG
from edgegrasp.arm.spec import default_arm
from tests.conftest import random_q

PI = math.pi
# design/arm.md, "Reference values" (right arm): q, p_BF (m), p_BG (m); 4-decimal table values.
REFERENCE = [
    ((0, 0, 0, 0, 0, 0), (0, 0, -0.518), (0, 0, -0.638)),
    ((PI / 2, 0, 0, 0, 0, 0), (0.518, 0, 0), (0.638, 0, 0)),
    ((0, PI / 2, 0, 0, 0, 0), (0, -0.518, 0), (0, -0.638, 0)),
    ((0, 0, 0, PI / 2, 0, 0), (0.258, 0, -0.260), (0.378, 0, -0.260)),
    ((0, 0, 0, 0, 0, PI / 2), (0, 0, -0.518), (0.120, 0, -0.518)),
    ((0.3, 0.4, 0.5, 1.0, -0.2, 0.6), (0.3027, -0.0597, -0.3339), (0.4134, -0.0170, -0.3158)),
]
MIRROR = np.diag([1.0, -1.0, 1.0])


@pytest.mark.parametrize(("q", "p_BF", "p_BG"), REFERENCE)
def test_reference_table_right(q, p_BF, p_BG):
    spec = default_arm("right")
    assert np.allclose(fk_p_BF(spec, np.array(q)), p_BF, atol=5e-5)
    assert np.allclose(fk_X_BG(spec, np.array(q))[:3, 3], p_BG, atol=5e-5)


@pytest.mark.parametrize(("q", "p_BF", "p_BG"), REFERENCE)
def test_reference_table_left_is_mirrored(q, p_BF, p_BG):
    spec = default_arm("left")
    assert np.allclose(fk_p_BF(spec, np.array(q)), MIRROR @ p_BF, atol=5e-5)
    assert np.allclose(fk_X_BG(spec, np.array(q))[:3, 3], MIRROR @ p_BG, atol=5e-5)


def test_left_tcp_value_from_arm_md():
    p = fk_X_BG(default_arm("left"), np.array([0.3, 0.4, 0.5, 1.0, -0.2, 0.6]))[:3, 3]
    assert np.allclose(p, (0.4134, 0.0170, -0.3158), atol=5e-5)


def test_mirror_property_full_pose():
    right, left = default_arm("right"), default_arm("left")
    S4 = np.diag([1.0, -1.0, 1.0, 1.0])
    for q in random_q(right, 200, seed=1):
        assert np.allclose(fk_X_BG(left, q), S4 @ fk_X_BG(right, q) @ S4, atol=1e-12)
    assert np.allclose(left.X_TB[:3, 3], (0, 0.20, 0)) and np.allclose(right.X_TB[:3, 3], (0, -0.20, 0))
    back = left.mirrored()
    assert back.spec_hash() == right.spec_hash()
    assert left.spec_hash() != right.spec_hash()


def test_human_like_directions():
    spec = default_arm("right")
    assert fk_p_BF(spec, np.array([PI / 2, 0, 0, 0, 0, 0]))[0] > 0.5  # raise forward
    assert fk_p_BF(spec, np.array([0, PI / 2, 0, 0, 0, 0]))[1] < -0.5  # raise sideways to the right
    assert fk_p_BF(spec, np.array([0, 0, 0, PI / 2, 0, 0]))[0] > 0.2  # bend the forearm forward
    assert default_arm("left").omega[1].tolist() == [1.0, 0.0, 0.0]


def test_inner_radius_is_the_elbow_cavity():
    spec = default_arm()
    assert math.isclose(spec.inner_radius_m, 0.13408, abs_tol=1e-5)
    assert math.isclose(spec.reach_m, 0.518)


def test_spec_hash_is_stable_and_sensitive():
    a, b = default_arm(), default_arm()
    assert a.spec_hash() == b.spec_hash()
    assert len(a.spec_hash()) == 64


def test_spec_arrays_are_read_only():
    spec = default_arm()
    with pytest.raises(ValueError):
        spec.limits_rad[0, 0] = 0.0


def test_unknown_arm_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown arm"):
        default_arm("middle")


def test_check_q_errors():
    spec = default_arm()
    with pytest.raises(ValueError, match="shape"):
        spec.check_q(np.zeros(5))
    with pytest.raises(ValueError, match="NaN"):
        spec.check_q(np.array([0, 0, np.nan, 0, 0, 0]))
    with pytest.raises(ValueError, match=r"joint 4 .*elbow_flexion.* outside"):
        spec.check_q(np.array([0, 0, 0, -0.5, 0, 0]), within_limits=True)
    assert spec.check_q(np.array([0, 0, 0, -0.5, 0, 0])).shape == (6,)


def test_spec_validation():
    import dataclasses

    spec = default_arm()
    with pytest.raises(ValueError, match="omega"):
        dataclasses.replace(spec, omega=np.zeros((5, 3)))
    with pytest.raises(ValueError, match="unit"):
        dataclasses.replace(spec, omega=2 * np.asarray(spec.omega))
    with pytest.raises(ValueError, match="lower limit"):
        dataclasses.replace(spec, limits_rad=np.asarray(spec.limits_rad)[:, ::-1])
