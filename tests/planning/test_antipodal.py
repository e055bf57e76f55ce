"""Antipodal closings on outlines (edgegrasp.planning.antipodal): a square closes across its sides, a
triangle on the chords whose two contact normals both lie within the friction cone, an outline wider
than the stroke has none, a neighbour beside the fingers lowers a closing's rank; plan_grasp closes an
irregular detection on such a chord."""

import math

import numpy as np
import pytest

from edgegrasp.planning.antipodal import AntipodalConfig, antipodal_closings, chord


def _square(side, yaw=0.0, centre=(0.0, 0.0)):
    c, s = math.cos(yaw), math.sin(yaw)
    pts = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], float) * side / 2
    return pts @ np.array([[c, s], [-s, c]]) + np.asarray(centre)


def test_a_square_closes_across_its_sides():
    for yaw in (0.0, 0.3):
        sq = _square(0.04, yaw, (0.3, -0.1))
        found = antipodal_closings(sq, np.array([0.3, -0.1]), 0.075, 0.085)
        best = found[0]
        assert best.width_m == pytest.approx(0.04, abs=1e-6) and best.alignment == pytest.approx(1.0)
        assert best.offset_m < 1e-6 and np.allclose(best.centre_B_m, (0.3, -0.1))
        assert math.isclose(math.remainder(best.closing_yaw_rad - yaw, math.pi / 2), 0.0, abs_tol=1e-6)
        # every closing returned is antipodal: both normals within the cone
        assert all(g.alignment >= math.cos(math.atan(0.8)) - 1e-12 for g in found)
    # clockwise points give the same closings (outward normals either way)
    a = antipodal_closings(_square(0.04), np.zeros(2), 0.075, 0.085)
    b = antipodal_closings(_square(0.04)[::-1], np.zeros(2), 0.075, 0.085)
    assert [(g.closing_yaw_rad, round(g.width_m, 12)) for g in a] == [
        (g.closing_yaw_rad, round(g.width_m, 12)) for g in b
    ]


def test_a_triangle_closes_only_where_both_normals_are_in_the_cone():
    side = 0.05
    tri = np.array([[0.0, 0.0], [side, 0.0], [side / 2, side * math.sqrt(3) / 2]])
    centroid = tri.mean(axis=0)
    found = antipodal_closings(tri, centroid, 0.075, 0.085)
    assert found, "a 60-degree wedge is antipodal with mu = 0.8 (half-angles 30 deg < 38.7 deg)"
    assert all(0.85 <= g.alignment <= 0.87 for g in found[:3])  # cos 30 deg: the best a triangle allows
    strict = antipodal_closings(tri, centroid, 0.075, 0.085, cfg=AntipodalConfig(friction=0.5))
    assert strict == []  # a 26.6-degree cone: no two edges of a triangle are opposed enough


def test_too_wide_has_no_closing_and_a_chord_misses_outside():
    assert antipodal_closings(_square(0.12), np.zeros(2), 0.075, 0.085) == []
    assert chord(_square(0.04), np.array([0.1, 0.1]), np.array([1.0, 0.0])) is None


def test_a_neighbour_beside_the_fingers_lowers_the_closing():
    rect = np.array([[-0.03, -0.015], [0.03, -0.015], [0.03, 0.015], [-0.03, 0.015]])
    alone = antipodal_closings(rect, np.zeros(2), 0.075, 0.085)
    assert math.isclose(
        math.remainder(alone[0].closing_yaw_rad - math.pi / 2, math.pi), 0.0, abs_tol=1e-9
    )  # across 3 cm
    beside = _square(0.03, 0.0, (0.0, 0.055))  # where the open finger comes down when closing along y
    crowded = antipodal_closings(rect, np.zeros(2), 0.075, 0.085, [beside])
    top = crowded[0]
    assert math.isclose(math.remainder(top.closing_yaw_rad, math.pi), 0.0, abs_tol=1e-9)  # now along x (6 cm)
    assert top.width_m == pytest.approx(0.06)


def test_plan_grasp_closes_an_irregular_detection_on_an_antipodal_chord():
    from edgegrasp.arm.model import ArmModel
    from edgegrasp.arm.spec import default_arm
    from edgegrasp.perception.pose import Detection
    from edgegrasp.planning.grasp import PlanConfig, plan_grasp, ready_configuration

    arm = ArmModel(default_arm("right"))
    side = 0.06
    tri = np.array([[0.0, 0.0], [side, 0.0], [side / 2, side * math.sqrt(3) / 2]]) + np.array([0.25, -0.12])
    c = tri.mean(axis=0)
    det = Detection((0.0, 0.0), 500, np.array([*c, -0.31]), 0.0, 0.0, (side, 0.052, 0.04), False, 0.9, (),
                    np.zeros((0, 2)), outline_B_m=tri, irregular=True)  # fmt: skip
    plan = plan_grasp(arm, det, ready_configuration(arm), None, {}, PlanConfig())
    assert plan.ok, plan.reason
    y_G = plan.grasp.X_BG[:3, 1]  # the fingers close along y_G: the chord's direction, seen from above
    y_G = y_G[:2] / np.linalg.norm(y_G[:2])
    top = antipodal_closings(tri, c, 0.075, 0.085)[:3]  # the triangle's three equal closings
    used = [g for g in top if abs(float(y_G @ (math.cos(g.closing_yaw_rad), math.sin(g.closing_yaw_rad)))) > 0.99]
    assert used and plan.closing_width_m == pytest.approx(used[0].width_m)
    box = plan_grasp(arm, det, ready_configuration(arm), None, {}, PlanConfig(antipodal=False))
    assert box.ok and box.closing_width_m == pytest.approx(0.052)  # the legacy path: across the box's width
