"""Pushing an object clear of its neighbours (edgegrasp.planning.push): the footprints' geometry, the
directions a push may take, and a planned push run in PyBullet on a cluster the grasp planner cannot
enter (clutter scene 4's three touching boxes)."""

import math

import numpy as np
import pytest

from edgegrasp.planning.push import PushConfig, footprint_B_m, plan_push, polygon_distance, push_directions


def _square(cx, cy, half=0.02, yaw=0.0):
    c, s = math.cos(yaw), math.sin(yaw)
    local = np.array([[half, half], [-half, half], [-half, -half], [half, -half]])
    return np.array([cx, cy]) + local @ np.array([[c, s], [-s, c]])


def test_polygon_distance_is_zero_on_overlap_and_the_gap_otherwise():
    a = _square(0.0, 0.0)
    assert polygon_distance(a, _square(0.05, 0.0)) == pytest.approx(0.01)
    assert polygon_distance(a, _square(0.05, 0.05)) == pytest.approx(math.hypot(0.01, 0.01))
    assert polygon_distance(a, _square(0.03, 0.0)) == 0.0  # overlapping
    assert polygon_distance(a, _square(0.0, 0.0, 0.005)) == 0.0  # one inside the other
    # a plus sign: two bars crossing with no corner of either inside the other
    bar = np.array([[-0.05, -0.005], [0.05, -0.005], [0.05, 0.005], [-0.05, 0.005]])
    assert polygon_distance(bar, bar[:, ::-1]) == 0.0


def test_pushes_leave_a_touching_neighbour_and_stay_on_the_table():
    """A 4 cm box with a neighbour flush against its +x face and the table's edge 6 cm to its -y side:
    no push goes into the neighbour or slides along it, none needs the fingers where the neighbour
    stands (straight away from it), none ends off the table's usable region, and each leaves the
    object farther from the neighbour."""
    cfg = PushConfig()
    target, other = _square(0.30, 0.0), _square(0.3405, 0.0)
    lo, hi = np.array([0.10, -0.08]), np.array([0.60, 0.30])
    dirs = push_directions(target, [other], lo, hi, np.array([0.5, 0.2]), np.array([0.55, 0.25]), cfg)
    assert dirs, "a free side exists"
    for d in dirs:
        assert -0.95 < math.cos(d.yaw_rad) < 0.3 + 1e-9  # leaving the neighbour, the fingers beside it
        end = target + cfg.distance_m * np.array([math.cos(d.yaw_rad), math.sin(d.yaw_rad)])
        assert end[:, 1].min() >= lo[1] + cfg.region_inset_m - 1e-9
        assert d.clearance_before_m == pytest.approx(0.0005, abs=1e-6)
        assert d.clearance_after_m >= d.clearance_before_m + cfg.min_gain_m
    assert [d.clearance_after_m for d in dirs] == sorted((d.clearance_after_m for d in dirs), reverse=True)
    assert math.cos(dirs[0].yaw_rad) < 0  # the best is more away from it than across
    # boxed in on three sides and by the table's edge: nowhere to go
    walls = [other, _square(0.2595, 0.0), _square(0.30, 0.0405)]
    assert push_directions(target, walls, lo, hi, np.array([0.5, 0.2]), np.array([0.55, 0.25]), cfg) == []


def test_a_planned_push_moves_the_object_clear_and_leaves_its_neighbours(tmp_path):
    """Clutter scene 4's cluster: no grasp of the three boxes plans (each one's fingers meet another);
    the push planned for the largest moves it along the planned direction, leaves the other two where
    they stand, and the arm touches neither of them."""
    from dataclasses import replace

    import pybullet as pb

    from edgegrasp.arm.model import ArmModel
    from edgegrasp.frames import make_X, rot_z
    from edgegrasp.planning.grasp import ready_configuration
    from edgegrasp.planning.world import scene_obstacles
    from edgegrasp.scenario import ObjectSpec
    from edgegrasp.scenes import default_scenario
    from edgegrasp.sim.arm import PyBulletArm
    from edgegrasp.sim.cell import Cell
    from edgegrasp.sim.collision import arm_collision_world, body_obstacles
    from edgegrasp.stages.clear import oracle_detections

    red, yellow, wood = (0.8, 0.1, 0.1, 1), (0.9, 0.8, 0.1, 1), (0.6, 0.4, 0.2, 1)
    boxes = (ObjectSpec("red_box_2", "box", (0.046, 0.079, 0.057), red, (0.309, -0.061), 1.116),
             ObjectSpec("yellow_box_6", "box", (0.031, 0.020, 0.048), yellow, (0.341, -0.013), 1.007),
             ObjectSpec("wood_box_4", "box", (0.049, 0.074, 0.041), wood, (0.393, -0.028), 0.838))  # fmt: skip
    sc = replace(default_scenario(0, 0), objects=boxes)
    arm = ArmModel()
    q0 = ready_configuration(arm)
    top = sc.table.top_z_B_m
    X_WO = {o.name: sc.X_WB @ make_X(rot_z(o.yaw_rad), np.array([*o.xy_B_m, top + o.size_m[2] / 2])) for o in boxes}
    dets = oracle_detections(sc, X_WO, set(X_WO))
    feet = [footprint_B_m(d) for d in dets]
    cfg = PushConfig()
    dirs = push_directions(feet[0], feet[1:], np.array([0.12, -0.5]), np.array([0.62, 0.3]),
                           np.array([0.45, -0.2]), np.array([0.59, 0.04]), cfg)  # fmt: skip
    assert dirs
    with Cell(sc) as cell:
        world = arm_collision_world(cell, "right", 0.003)
        placed = scene_obstacles(sc.objects, X_WO, sc.table, sc.X_WB)[0]
        table = scene_obstacles((), {}, sc.table, sc.X_WB)[1]
        others = {"table": table, **body_obstacles(cell, "right"), "yellow_box_6": placed["yellow_box_6"],
                  "wood_box_4": placed["wood_box_4"]}  # fmt: skip
        plan = plan_push(arm, feet[0], dirs, top, q0, world, others, placed["red_box_2"], cfg)
        assert plan.ok, plan.reason
        again = plan_push(arm, feet[0], dirs, top, q0, world, others, placed["red_box_2"], cfg)
        assert np.array_equal(again.push.q_rad, plan.push.q_rad)  # the same inputs, the same push
        touched = []
        arm_links = {j for n, j in cell.joint_index.items() if n.startswith("right_")}
        watch = [cell.objects["yellow_box_6"], cell.objects["wood_box_4"]]

        def observe(t_s):
            touched.extend(p for b in watch for p in pb.getContactPoints(cell.robot, b, physicsClientId=cell.client)
                           if p[3] in arm_links)  # fmt: skip

        robot = PyBulletArm(cell, "right", observe, 4, q0)
        robot.connect()
        robot.enable()
        robot.reset()
        robot.wait(0.2)
        before = {n: X[:3, 3].copy() for n, X in cell.object_poses_W().items()}
        robot.open_gripper(0.0)
        robot.move_joints(plan.approach)
        robot.move_joints(plan.push)
        robot.wait(0.3)
        after = {n: X[:3, 3] for n, X in cell.object_poses_W().items()}
    d = np.array([math.cos(plan.direction.yaw_rad), math.sin(plan.direction.yaw_rad), 0.0])
    moved_B = sc.X_WB[:3, :3].T @ (after["red_box_2"] - before["red_box_2"])
    assert moved_B @ d > 0.03 and np.linalg.norm(moved_B - (moved_B @ d) * d) < 0.015  # along the push
    for n in ("yellow_box_6", "wood_box_4"):
        assert np.linalg.norm(after[n] - before[n]) < 0.003, n
    assert touched == []
