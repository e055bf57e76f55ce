"""Collision-free motion (edgegrasp.planning.motion) in a real PyBullet cell: straight when clear, OMPL's
RRT-Connect around an obstacle that blocks the straight segment, the same path on the same inputs,
refusals with reasons."""

import itertools

import numpy as np
import pytest

from edgegrasp.arm.ik import IkConfig, grasp_pose, solve_ik
from edgegrasp.arm.model import ArmModel
from edgegrasp.arm.spec import default_arm
from edgegrasp.frames import make_X
from edgegrasp.planning.grasp import ready_configuration
from edgegrasp.planning.motion import MotionConfig, plan_motion, segment_clear, shortcut
from edgegrasp.planning.world import ShapeAt


@pytest.fixture(scope="module")
def world():
    from edgegrasp.scenes import default_scenario
    from edgegrasp.sim.cell import Cell
    from edgegrasp.sim.collision import arm_collision_world

    arm = ArmModel(default_arm("right"))
    sc = default_scenario(0, 0)
    with Cell(sc) as cell:
        yield arm, sc, cell, arm_collision_world(cell, "right", 0.003)


def _ik(arm, p_B, q_seed):
    res = solve_ik(arm, grasp_pose(np.array(p_B), 0.0, 0.0, 0.0), q_seed, IkConfig(timeout_ms=50.0, max_attempts=20),
                   np.random.default_rng(0))  # fmt: skip
    assert res.success, res.reason
    return res.q_rad


def _wall(sc, arm, centre_B, size_m=(0.10, 0.04, 0.16)):
    """A block standing on the TCP's straight way between two reach points, as a primitive in W."""
    return ShapeAt.at("box", size_m, sc.X_WB @ make_X(np.eye(3), np.array(centre_B)))


def test_straight_when_clear_and_ompl_around_a_wall(world):
    arm, sc, cell, checker = world
    spec = arm.spec
    q_ready = ready_configuration(arm)
    a = _ik(arm, (0.22, -0.22, -0.20), q_ready)
    b = _ik(arm, (0.22, -0.02, -0.20), q_ready)
    free = plan_motion(a, b, spec.lower_rad, spec.upper_rad, checker, {"table": cell.table})
    assert free.ok and free.planner == "straight" and len(free.waypoints_rad) == 2
    obstacles = {"table": cell.table, "wall": _wall(sc, arm, (0.22, -0.12, -0.25))}
    assert not segment_clear(checker, obstacles, a, b)  # the wall stands in the straight segment's way
    around = plan_motion(a, b, spec.lower_rad, spec.upper_rad, checker, obstacles, MotionConfig(timeout_s=2.0))
    assert around.ok, around.reason
    assert around.planner == "ompl" and 3 <= len(around.waypoints_rad) <= around.ompl_states
    path = around.waypoints_rad
    assert np.array_equal(path[0], a) and np.array_equal(path[-1], b)
    assert np.all(path >= spec.lower_rad - 1e-9) and np.all(path <= spec.upper_rad + 1e-9)
    for qa, qb in itertools.pairwise(path):  # every segment of the result is clear
        assert segment_clear(checker, obstacles, qa, qb)
    again = plan_motion(a, b, spec.lower_rad, spec.upper_rad, checker, obstacles, MotionConfig(timeout_s=2.0))
    assert np.array_equal(again.waypoints_rad, path)  # reseeded: the same path on the same inputs
    # the search stops after a count of validity checks, not seconds: a budget of 1 finds nothing
    starved = plan_motion(a, b, spec.lower_rad, spec.upper_rad, checker, obstacles, MotionConfig(max_checks=1))
    assert not starved.ok and "RRT-Connect in 2 runs of 1 checks" in starved.reason


def test_refusals_name_the_reason(world):
    arm, sc, cell, checker = world
    spec = arm.spec
    q_ready = ready_configuration(arm)
    inside = _ik(arm, (0.22, -0.12, -0.22), q_ready)
    obstacles = {"table": cell.table, "wall": _wall(sc, arm, (0.22, -0.12, -0.25))}
    res = plan_motion(q_ready, inside, spec.lower_rad, spec.upper_rad, checker, obstacles)
    assert not res.ok and "goal configuration collides with wall" in res.reason
    out = q_ready.copy()
    out[0] = spec.upper_rad[0] + 0.1
    res = plan_motion(out, inside, spec.lower_rad, spec.upper_rad, checker, obstacles)
    assert not res.ok and "start configuration is outside the joint limits" in res.reason
    with pytest.raises(ValueError, match="attempts"):
        MotionConfig(attempts=0)


def test_a_start_touching_an_obstacle_is_left_for_a_free_one_nearby(world):
    """A TCP resting 1 mm from a block (inside the 3 mm margin: the start collides): the path leaves it for a
    clear configuration within start_escape_rad on every joint (MoveIt's FixStartStateCollision), then
    plans as usual, the same path every time; without the escape the start is refused as before; a start
    deep inside the block has no free configuration that near."""
    arm, sc, cell, checker = world
    spec = arm.spec
    q_ready = ready_configuration(arm)
    q_start = _ik(arm, (0.26, -0.10, -0.20), q_ready)
    p_tcp = arm.fk(q_start)[:3, 3]
    # a block whose top face lies 1 mm below the fingertips (5 mm below the TCP)
    block = _wall(sc, arm, (p_tcp[0], p_tcp[1], p_tcp[2] - 0.006 - 0.02), (0.06, 0.06, 0.04))
    obstacles = {"table": cell.table, "block": block}
    assert checker.first_collision(q_start[None], obstacles) is not None
    cfg = MotionConfig()
    res = plan_motion(q_start, q_ready, spec.lower_rad, spec.upper_rad, checker, obstacles, cfg)
    assert res.ok and "start configuration collides with block" in res.reason, res.reason
    path = res.waypoints_rad
    assert np.array_equal(path[0], q_start) and np.array_equal(path[-1], q_ready)
    assert np.max(np.abs(path[1] - q_start)) <= cfg.start_escape_rad + 1e-12
    assert checker.first_collision(path[1:2], obstacles) is None
    for a, b in itertools.pairwise(path[1:]):  # from the free one on, every segment clear
        assert segment_clear(checker, obstacles, a, b)
    again = plan_motion(q_start, q_ready, spec.lower_rad, spec.upper_rad, checker, obstacles, cfg)
    assert np.array_equal(again.waypoints_rad, path)
    off = MotionConfig(start_escape_rad=0.0)
    res = plan_motion(q_start, q_ready, spec.lower_rad, spec.upper_rad, checker, obstacles, off)
    assert not res.ok and res.reason == "the start configuration collides with block"
    deep = {"table": cell.table, "block": _wall(sc, arm, tuple(p_tcp), (0.12, 0.12, 0.12))}
    res = plan_motion(q_start, q_ready, spec.lower_rad, spec.upper_rad, checker, deep, cfg)
    assert not res.ok and res.reason == "the start configuration collides with block"
    with pytest.raises(ValueError, match="start_escape_rad"):
        MotionConfig(start_escape_rad=-0.1)


def test_shortcut_keeps_the_ends_and_skips_what_it_can():
    pts = np.arange(6, dtype=float)[:, None] * np.ones((1, 6))

    def clear(a, b):  # a blocked stretch: nothing may jump over index 3
        return not (a[0] < 3 < b[0])

    out = shortcut(pts, clear)
    assert out[:, 0].tolist() == [0.0, 3.0, 5.0]
    assert shortcut(pts, lambda a, b: True)[:, 0].tolist() == [0.0, 5.0]


def test_a_grasp_behind_a_wall_is_planned_around_it_not_given_up(world):
    """A 25 cm wall between the ready pose and the object: every straight approach hits it; with
    ``replan`` the first candidate's free motion goes around (OMPL), the whole approach is clear and
    within the velocity limits; without it every candidate is refused."""
    import dataclasses

    from edgegrasp.perception.pose import Detection
    from edgegrasp.planning.grasp import PlanConfig, plan_grasp

    arm, sc, cell, checker = world
    top = sc.table.top_z_B_m
    det = Detection((0.0, 0.0), 1000, np.array([0.27, -0.02, top + 0.025]), 0.3, 0.0, (0.05, 0.04, 0.05), False,
                    0.9, (), np.zeros((0, 2)))  # fmt: skip
    wall = ShapeAt.at("box", (0.02, 0.14, 0.25), sc.X_WB @ make_X(np.eye(3), np.array([0.18, -0.06, top + 0.125])))
    obstacles = {"table": cell.table, "wall": wall}
    q0 = ready_configuration(arm)
    plan = plan_grasp(arm, det, q0, checker, obstacles, PlanConfig())
    assert plan.ok and plan.planner == "ompl" and plan.candidates_tried == 1 and 0 < plan.motion_ms <= plan.plan_ms
    assert checker.first_collision(plan.approach.q_rad, obstacles) is None
    assert np.allclose(plan.approach.q_rad[0], q0) and np.allclose(plan.approach.q_rad[-1], plan.grasp.q_rad)
    assert np.all(np.abs(plan.approach.qd_rad_s) <= arm.spec.velocity_limits_rad_s + 1e-9)
    again = plan_grasp(arm, det, q0, checker, obstacles, PlanConfig())
    assert np.array_equal(again.approach.q_rad, plan.approach.q_rad)
    straight_only = plan_grasp(arm, det, q0, checker, obstacles, dataclasses.replace(PlanConfig(), replan=False))
    assert not straight_only.ok and "collides with wall" in straight_only.reason


def test_the_free_motion_clears_the_target_but_the_last_approach_may_touch_it(world):
    """The target's own shape is an obstacle for the free motion only: its true box lets the plan
    through (the last 8 cm and the lift come to it by design); a box grown to 12 cm around it holds the
    pre-grasp, and every candidate is refused naming it."""
    from edgegrasp.perception.pose import Detection
    from edgegrasp.planning.grasp import PlanConfig, plan_grasp
    from edgegrasp.planning.world import detection_shape

    arm, sc, cell, checker = world
    top = sc.table.top_z_B_m
    det = Detection((0.0, 0.0), 1000, np.array([0.27, -0.12, top + 0.025]), 0.3, 0.0, (0.05, 0.04, 0.05), False,
                    0.9, (), np.zeros((0, 2)))  # fmt: skip
    q0 = ready_configuration(arm)
    obstacles = {"table": cell.table}
    cfg = PlanConfig(replan=False)
    plan = plan_grasp(arm, det, q0, checker, obstacles, cfg, target=detection_shape(det, sc.X_WB))
    assert plan.ok, plan.reason
    big = plan_grasp(arm, det, q0, checker, obstacles, cfg, target=detection_shape(det, sc.X_WB, pad_m=0.06))
    assert not big.ok and "collides with the target" in big.reason


def test_a_grasp_pose_whose_open_fingers_meet_a_neighbour_is_refused_before_its_approach(world):
    """Four walls 6 mm around a 50 x 40 mm box, as tall as it: every candidate's open fingers land on
    one, so each is refused at its grasp pose (one check, before its pre-grasp's IK and its approach),
    naming the wall; with the walls 60 mm out the same detection plans."""
    from edgegrasp.perception.pose import Detection
    from edgegrasp.planning.grasp import PlanConfig, plan_grasp

    arm, sc, cell, checker = world
    top = sc.table.top_z_B_m
    x, y = 0.27, -0.12
    det = Detection((0.0, 0.0), 1000, np.array([x, y, top + 0.025]), 0.0, 0.0, (0.05, 0.04, 0.05), False,
                    0.9, (), np.zeros((0, 2)))  # fmt: skip

    def walls(gap_m: float) -> dict:
        a, b = 0.025 + gap_m + 0.005, 0.02 + gap_m + 0.005  # wall centres, 1 cm thick
        return {"table": cell.table} | {
            name: _wall(sc, arm, (x + dx, y + dy, top + 0.025), size)
            for name, dx, dy, size in (("wall +x", a, 0.0, (0.01, 0.2, 0.05)), ("wall -x", -a, 0.0, (0.01, 0.2, 0.05)),
                                       ("wall +y", 0.0, b, (0.2, 0.01, 0.05)), ("wall -y", 0.0, -b, (0.2, 0.01, 0.05)))
        }  # fmt: skip

    q0 = ready_configuration(arm)
    boxed = plan_grasp(arm, det, q0, checker, walls(0.006), PlanConfig(replan=False))
    assert not boxed.ok and "grasp pose collides with wall" in boxed.reason, boxed.reason
    assert boxed.candidates_tried > 1
    free = plan_grasp(arm, det, q0, checker, walls(0.06), PlanConfig(replan=False))
    assert free.ok, free.reason


def test_a_detection_becomes_its_primitive_in_the_world():
    from edgegrasp.frames import X_from_pybullet
    from edgegrasp.perception.pose import Detection
    from edgegrasp.planning.world import detection_shape

    X_WB = make_X(np.eye(3), np.array([0.1, 0.2, 0.3]))
    box = Detection((0.0, 0.0), 1, np.array([0.3, -0.1, -0.3]), 0.5, 0.0, (0.06, 0.04, 0.05), False, 0.9, (),
                    np.zeros((0, 2)))  # fmt: skip
    sh = detection_shape(box, X_WB, pad_m=0.005)
    assert sh.kind == "box" and np.allclose(sh.size_m, (0.07, 0.05, 0.06))
    X = X_from_pybullet(sh.position_W_m, sh.quat_W_xyzw)
    assert np.allclose(X[:3, 3], (0.4, 0.1, 0.0)) and np.isclose(np.arctan2(X[1, 0], X[0, 0]), 0.5)
    can = detection_shape(Detection((0.0, 0.0), 1, np.zeros(3), 0.0, 0.0, (0.05, 0.048, 0.08), True, 0.9, (),
                                    np.zeros((0, 2))), X_WB)  # fmt: skip
    assert can.kind == "cylinder" and can.size_m == (0.05, 0.05, 0.08)


def test_a_held_object_is_checked_with_the_tcp_and_removed_afterwards(world):
    """A 4 cm box held 6 cm below the TCP: a block where the box is (not the arm) is a collision of the
    held object only while it is held, unless that obstacle is ignored; the temporary body goes away."""
    import pybullet as pb

    arm, sc, cell, checker = world
    q = _ik(arm, (0.25, -0.10, -0.15), ready_configuration(arm))
    X_BG = arm.fk(q)
    X_GO = make_X(np.eye(3), np.array([0.0, 0.0, 0.06]))  # along the approach, beyond the fingertips
    X_WO = sc.X_WB @ X_BG @ X_GO
    block = {"block": ShapeAt.at("box", (0.02, 0.02, 0.02), X_WO)}
    bodies = pb.getNumBodies(physicsClientId=cell.client)
    assert checker.first_collision(q[None], block) is None  # the arm alone is clear of it
    with checker.holding("box", (0.04, 0.04, 0.04), X_GO):
        assert checker.first_collision(q[None], block) == (0, "block (the held object)")
        assert pb.getNumBodies(physicsClientId=cell.client) == bodies + 1
    with checker.holding("box", (0.04, 0.04, 0.04), X_GO, frozenset({"block"})):
        assert checker.first_collision(q[None], block) is None
    assert pb.getNumBodies(physicsClientId=cell.client) == bodies
    assert checker.first_collision(q[None], block) is None


def test_the_torso_and_the_other_arm_are_obstacles_the_ready_pose_clears(world):
    from edgegrasp.sim.collision import body_obstacles

    arm, _, cell, checker = world
    body = body_obstacles(cell, "right")
    assert set(body) == {"torso", "the other arm"}
    assert body["torso"].size_m[2] > 0.3 and body["the other arm"].position_W_m[1] > 0.1  # left of the torso
    assert checker.first_collision(ready_configuration(arm)[None], body) is None
    # random configurations: where the checker finds the torso, PyBullet finds an arm link at the
    # torso's own body (within 1 cm), and some of them do
    import pybullet as pb

    rng = np.random.default_rng(0)
    lo, hi = arm.spec.lower_rad, arm.spec.upper_rad
    qs = lo + rng.random((300, 6)) * (hi - lo)
    hits = [q for q in qs if checker.first_collision(q[None], {"torso": body["torso"]}) is not None]
    assert hits
    c = cell.client
    saved = pb.getJointStates(cell.robot, checker.joints, physicsClientId=c)
    try:
        for q in hits[:10]:
            pb.resetJointStatesMultiDof(cell.robot, checker.joints, [[a] for a in q], physicsClientId=c)
            near = [pb.getClosestPoints(cell.robot, cell.robot, 0.01, linkIndexA=link, linkIndexB=-1, physicsClientId=c)
                    for link in checker.links]  # fmt: skip
            assert any(near), q
    finally:
        pb.resetJointStatesMultiDof(cell.robot, checker.joints, [[st[0]] for st in saved], physicsClientId=c)
