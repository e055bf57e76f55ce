"""Two-arm carry planning: the mirror convention, the closed chain, the shared time law, refusals."""

import itertools
import math

import numpy as np
import pytest

from edgegrasp.arm.model import ArmModel
from edgegrasp.arm.spec import default_arm
from edgegrasp.frames import inv_X, make_X, rot_z, rotation_angle_rad
from edgegrasp.planning.carry import CarryConfig, CarryObject, mirror_X, object_path, plan_carry
from edgegrasp.planning.grasp import ready_configuration

TOP_T = -0.33  # the table's top in T (B and T share their z)


@pytest.fixture(scope="module")
def arms():
    right, left = ArmModel(default_arm("right")), ArmModel(default_arm("left"))
    q = ready_configuration(right)
    return right, left, (q, q.copy())


def _X_TG(arm: ArmModel, q: np.ndarray) -> np.ndarray:
    return arm.spec.X_TB @ arm.fk(q)


def test_the_left_arm_is_the_right_one_mirrored(arms):
    """arm.md: the same joint angles put the left TCP at the right one's mirror image in T."""
    right, left, _ = arms
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = right.lower_rad + (right.upper_rad - right.lower_rad) * rng.random(6)
        assert np.allclose(_X_TG(left, q), mirror_X(_X_TG(right, q)), atol=1e-12)
    X = _X_TG(right, q)
    assert np.allclose(mirror_X(mirror_X(X)), X) and abs(np.linalg.det(mirror_X(X)[:3, :3]) - 1) < 1e-12


def test_object_path_lifts_moves_and_lowers():
    X0 = make_X(np.eye(3), np.array([0.25, 0.0, -0.3]))
    X1 = make_X(rot_z(0.3), np.array([0.35, 0.1, -0.3]))
    path, ends = object_path(X0, X1, 0.10, 0.01, math.radians(3))
    assert [n for n, _ in ends] == ["lift", "move", "lower"]
    assert np.allclose(path[0], X0) and np.allclose(path[-1], X1, atol=1e-12)
    assert np.allclose(path[ends[0][1]][:3, 3], [0.25, 0.0, -0.2])
    steps = np.linalg.norm(np.diff(path[:, :3, 3], axis=0), axis=1)
    assert steps.max() <= 0.01 + 1e-12
    same, _ = object_path(X0, X0, 0.10, 0.01, 0.05)
    assert [n for n, _ in _] == ["lift", "lower"] and np.allclose(same[-1], X0)


def test_a_tray_carry_holds_the_hands_fixed_to_each_other(arms):
    """A 30 cm tray moved 10 cm forward and 5 cm left: along the closed chain's waypoints the hands'
    relative pose is the grasp's (IK: 1e-5), and along the timed trajectories (joint-space between
    waypoints 1 cm apart) within 0.5 mm and 0.1 degree; both arms' segments share their sample times
    and stay within the velocity limits (the carry at carry_speed_fraction of them)."""
    right, left, q0 = arms
    obj = CarryObject("tray", (0.15, 0.30, 0.05))
    X0 = make_X(np.eye(3), np.array([0.25, 0.0, TOP_T + 0.025]))
    X1 = make_X(np.eye(3), np.array([0.35, 0.05, TOP_T + 0.025]))
    cfg = CarryConfig()
    plan = plan_carry(right, left, obj, X0, X1, q0, cfg)
    assert plan.ok, plan.reason
    assert list(plan.segments) == ["approach", "descend", "lift", "move", "lower", "retreat"]
    X_rel = inv_X(plan.X_OG[0]) @ plan.X_OG[1]
    for k, X_TO in enumerate(plan.X_TO_path):
        Xr, Xl = _X_TG(right, plan.carry_q[0][k]), _X_TG(left, plan.carry_q[1][k])
        assert np.allclose(Xr, X_TO @ plan.X_OG[0], atol=1e-5) and np.allclose(Xl, X_TO @ plan.X_OG[1], atol=1e-5)
    for name in ("lift", "move", "lower"):
        a, b = plan.segments[name]
        assert np.array_equal(a.t_s, b.t_s)
        for qa, qb in zip(a.q_rad[::5], b.q_rad[::5], strict=True):
            E = inv_X(X_rel) @ inv_X(_X_TG(right, qa)) @ _X_TG(left, qb)
            assert np.linalg.norm(E[:3, 3]) < 5e-4 and math.degrees(rotation_angle_rad(E[:3, :3])) < 0.1
        for tr, arm in ((a, right), (b, left)):
            assert np.all(np.abs(tr.qd_rad_s) <= cfg.carry_speed_fraction * arm.spec.velocity_limits_rad_s + 1e-9)
    for name in ("approach", "descend", "retreat"):
        a, b = plan.segments[name]
        assert np.array_equal(a.t_s, b.t_s)
    # the segments join: each starts where the one before ended
    names = list(plan.segments)
    for n0, n1 in itertools.pairwise(names):
        for side in (0, 1):
            assert np.allclose(plan.segments[n0][side].q_rad[-1], plan.segments[n1][side].q_rad[0], atol=1e-9)
    assert np.allclose(plan.segments["approach"][0].q_rad[0], q0[0])


def test_refusals_name_the_stage_and_the_reason(arms):
    right, left, q0 = arms
    X0 = make_X(np.eye(3), np.array([0.25, 0.0, TOP_T + 0.02]))
    bar = plan_carry(right, left, CarryObject("bar", (0.04, 0.30, 0.04)), X0, X0, q0)
    # this arm's wrist cannot close across a bar lying along y_T at table height (arm.md's limits)
    assert not bar.ok and bar.stage == "grasp" and "no IK for the right hand" in bar.reason
    far = make_X(np.eye(3), np.array([0.75, 0.0, TOP_T + 0.025]))
    tray = CarryObject("tray", (0.15, 0.30, 0.05))
    out = plan_carry(right, left, tray, make_X(np.eye(3), np.array([0.25, 0.0, TOP_T + 0.025])), far, q0)
    assert not out.ok and out.stage == "goal" and "at the goal" in out.reason

    def inside(which, p):
        return "beyond 0.6 m" if which == "object" and np.any(p[:, 0] > 0.6) else None

    gate = plan_carry(right, left, tray, X0, far, q0, inside=inside)
    assert not gate.ok and gate.stage == "workspace" and gate.reason == "beyond 0.6 m" and gate.grasps_tried == 0
    # a box wider than the stroke is squeezed between the hands (its end faces): one too low for the
    # fingertips' edge is refused before any IK, saying why; so is a bar no hand closes across
    low = plan_carry(right, left, CarryObject("box", (0.30, 0.20, 0.02)), X0, X0, q0)
    assert not low.ok and low.stage == "grasp" and low.grasps_tried == 0
    assert "2.0 cm high" in low.reason and "needs 3 cm of its end faces" in low.reason
    wide_bar = plan_carry(right, left, CarryObject("bar", (0.10, 0.30, 0.04)), X0, X0, q0)
    assert not wide_bar.ok and wide_bar.grasps_tried == 0 and "wider than the hands' 8.5 cm stroke" in wide_bar.reason
    with pytest.raises(ValueError, match="unknown object kind"):
        CarryObject("plate", (0.1, 0.3, 0.02))
    with pytest.raises(ValueError, match="positive"):
        CarryObject("tray", (0.1, -0.3, 0.02))


def test_a_squeezing_hand_touches_the_end_face_with_its_fingertips_back_edge():
    """hand_offsets for a box wider than the stroke: each hand points down beside an end face, leaning
    in by the roll, the back edge of its nearer finger's tip on the face squeeze_below_top_m below the
    top; the left hand is the right one mirrored."""
    from edgegrasp.planning.carry import (
        FINGER_THICK_M,
        FINGER_TIP_PAST_TCP_M,
        CarryConfig,
        grasp_choices,
        hand_offsets,
        squeezes,
    )

    cfg = CarryConfig()
    box = CarryObject("box", (0.14, 0.24, 0.06))
    assert squeezes(box, 0.085, cfg) and not squeezes(CarryObject("box", (0.05, 0.24, 0.06)), 0.085, cfg)
    choices = grasp_choices(box, cfg, squeeze=True)
    assert {r for _, r in choices} == {math.radians(a) for a in (0, 10, 20, 30, 40)}
    for yaw, roll in choices:
        X_r, X_l = hand_offsets(box, yaw, roll, cfg, squeeze=True)
        y_G, z_G = X_r[:3, 1], X_r[:3, 2]
        facing = y_G if y_G[1] > 0 else -y_G  # the finger nearer the box
        edge = X_r[:3, 3] + FINGER_THICK_M * facing + FINGER_TIP_PAST_TCP_M * z_G
        assert abs(edge[1] + 0.12) < 1e-12 and abs(edge[2] - (0.03 - cfg.squeeze_below_top_m)) < 1e-12
        assert z_G[2] < -0.7 and z_G[1] >= -1e-12  # down, leaning in (towards +y_O) over the box
        assert np.allclose(X_l[:3, 3] * [1, -1, 1], X_r[:3, 3])
