"""Grasp planning pieces: the time law, closing widths, refusals before any motion."""

import math

import numpy as np
import pytest

from edgegrasp.arm.model import ArmModel
from edgegrasp.arm.spec import default_arm
from edgegrasp.perception.pose import Detection
from edgegrasp.planning.grasp import closing_options, plan_grasp, ready_configuration
from edgegrasp.planning.trajectory import PEAK_ACC, PEAK_VEL, quintic
from edgegrasp.robot.interface import JointTrajectory


@pytest.fixture(scope="module")
def arm():
    return ArmModel(default_arm("right"))


def _det(p, size=(0.05, 0.04, 0.05), yaw=0.3, round_=False, flags=()):
    return Detection((0.0, 0.0), 1000, np.array(p, float), yaw, 0.0, size, round_, 0.9, tuple(flags), np.zeros((0, 2)))


def test_quintic_respects_the_limits_and_rests_at_the_ends():
    v, a = np.full(6, 1.0), np.full(6, 2.0)
    q0, q1, q2 = np.zeros(6), np.array([1.0, -0.5, 0.2, 0, 0, 0]), np.array([1.0, 0.5, 0.2, 0.3, 0, 0])
    traj, starts = quintic([q0, q1, q2], v, a)
    assert np.allclose(traj.q_rad[0], q0) and np.allclose(traj.q_rad[-1], q2) and len(starts) == 3
    assert np.all(np.abs(traj.qd_rad_s) <= v + 1e-9)
    assert np.allclose(traj.qd_rad_s[0], 0) and np.allclose(traj.qd_rad_s[-1], 0)
    qdd = np.diff(traj.qd_rad_s, axis=0) / np.diff(traj.t_s)[:, None]
    assert np.max(np.abs(qdd)) <= a[0] * 1.02  # finite differences of the analytic peak
    # the shortest duration is set by the binding limit
    T1 = starts[1] - starts[0]
    assert T1 == pytest.approx(max(PEAK_VEL * 1.0 / 1.0, math.sqrt(PEAK_ACC * 1.0 / 2.0)), rel=1e-9)
    with pytest.raises(ValueError, match="increase"):
        JointTrajectory(np.array([0.0, 0.0]), np.zeros((2, 6)), np.zeros((2, 6)))


def test_closing_width_decides_the_grasp_axis():
    assert closing_options(_det((0.25, -0.1, -0.3), (0.06, 0.04, 0.05)), 0.085, 0.01)[0] == "box"
    assert closing_options(_det((0.25, -0.1, -0.3), (0.09, 0.04, 0.05)), 0.085, 0.01)[0] == "parallel"
    assert "too wide" in closing_options(_det((0.25, -0.1, -0.3), (0.09, 0.08, 0.05)), 0.085, 0.01)
    assert closing_options(_det((0.25, -0.1, -0.3), (0.05, 0.05, 0.05), round_=True), 0.085, 0.01)[0] == "cylinder"


def test_refusals_send_no_motion(arm):
    q0 = ready_configuration(arm)
    flagged = plan_grasp(arm, _det((0.25, -0.1, -0.3), flags=("cut by the image border",)), q0, None, {})
    assert not flagged.ok and "flagged" in flagged.reason and flagged.approach is None
    far = plan_grasp(arm, _det((0.9, -0.1, -0.3)), q0, None, {})
    assert not far.ok and "no grasp" in far.reason and far.approach is None
    wide = plan_grasp(arm, _det((0.25, -0.1, -0.3), (0.12, 0.10, 0.05)), q0, None, {})
    assert not wide.ok and "too wide" in wide.reason


def test_workspace_gate_refuses_with_the_reason(arm, tmp_path):
    from edgegrasp.workspace.query import WorkspaceModel
    from edgegrasp.workspace.run import run_workspace
    from edgegrasp.workspace.sampling import WorkspaceConfig

    run_workspace("right", WorkspaceConfig(samples=200_000, point="tcp"), tmp_path / "ws", None, workers=1, plots=False)
    ws = WorkspaceModel.load(tmp_path / "ws")
    q0 = ready_configuration(arm)
    out = plan_grasp(arm, _det((0.0, 0.0, -0.9)), q0, None, {}, workspace=ws)
    assert not out.ok and "outside the arm's saved workspace" in out.reason
    ok = plan_grasp(arm, _det((0.25, -0.10, -0.305)), q0, None, {}, workspace=ws)
    assert ok.ok, ok.reason
    assert ok.approach is not None and ok.lift is not None
    assert np.allclose(ok.approach.q_rad[0], q0) and np.allclose(ok.approach.q_rad[-1], ok.grasp.q_rad)


def test_collision_checker_finds_the_first_colliding_sample_and_restores_the_arm(arm):
    """A straight joint-space path from the ready pose down through the table top: clear at the start,
    in collision at the end; the checker reports the table at a sample between (every checked sample
    sees the arm where that sample puts it), and leaves the arm's joints as they were."""
    import pybullet as pb

    from edgegrasp.arm.ik import IkConfig, grasp_pose, solve_ik
    from edgegrasp.planning.world import check_indices
    from edgegrasp.scenes import default_scenario
    from edgegrasp.sim.cell import Cell
    from edgegrasp.sim.collision import PyBulletCollisionWorld as CollisionChecker

    sc = default_scenario(0, 0)
    q_ready = ready_configuration(arm)
    with Cell(sc) as cell:
        joints = [cell.joint_index[f"right_{n}"] for n in arm.spec.joint_names]
        links = [j for n, j in cell.joint_index.items() if n.startswith("right_")]
        checker = CollisionChecker(cell.client, cell.robot, joints, links, 0.003)
        # the table top in B: the height of its highest point under the ready TCP
        hit = pb.rayTest(*(list(p) for p in _ray_W(sc, (0.25, -0.10))), physicsClientId=cell.client)[0]
        assert hit[0] == cell.table
        z_top_B = float((np.linalg.inv(sc.X_WB) @ np.append(hit[3], 1.0))[2])
        below = solve_ik(arm, grasp_pose(np.array([0.25, -0.10, z_top_B - 0.03]), 0.0, 0.0, 0.0), q_ready,
                         IkConfig(timeout_ms=50.0, max_attempts=20), np.random.default_rng(0))  # fmt: skip
        assert below.success
        path = np.linspace(q_ready, below.q_rad, 200)
        before = [pb.getJointState(cell.robot, j, physicsClientId=cell.client)[0] for j in joints]
        assert checker.first_collision(path[:1], {"table": cell.table}) is None
        found = checker.first_collision(path, {"table": cell.table})
        assert found is not None and found[1] == "table"
        assert 0 < found[0] < len(path) - 1 and found[0] in check_indices(path, checker.step_rad)
        # the sample checked just before it is clear: the first colliding one was found, not a later one
        idx = check_indices(path, checker.step_rad)
        prev = idx[idx.index(found[0]) - 1]
        assert checker.first_collision(path[prev : prev + 1], {"table": cell.table}) is None
        assert checker.first_collision(path[::-1], {"table": cell.table})[0] == 0  # type: ignore[index]
        after = [pb.getJointState(cell.robot, j, physicsClientId=cell.client)[0] for j in joints]
        assert after == before


def _ray_W(sc, xy_B):  # type: ignore[no-untyped-def]
    """A vertical ray in W through (x, y) of B, from 1 m above B's origin height to 1 m below."""
    top = sc.X_WB @ np.array([xy_B[0], xy_B[1], 1.0, 1.0])
    bottom = sc.X_WB @ np.array([xy_B[0], xy_B[1], -1.0, 1.0])
    return top[:3], bottom[:3]


def test_primitive_obstacles_are_found_where_the_bodies_are(arm):
    """The table given as a primitive (ShapeAt, no body) collides at the same sample as the table
    body; with several primitives (screened through their union) the hit is still named, in the
    mapping's order; a primitive out of reach never collides; the arm's joints are restored."""
    import pybullet as pb

    from edgegrasp.arm.ik import IkConfig, grasp_pose, solve_ik
    from edgegrasp.frames import make_X
    from edgegrasp.planning.world import ShapeAt
    from edgegrasp.scenes import default_scenario
    from edgegrasp.sim.cell import Cell
    from edgegrasp.sim.collision import PyBulletCollisionWorld as CollisionChecker

    sc = default_scenario(0, 0)
    q_ready = ready_configuration(arm)
    t = sc.table
    table = ShapeAt.at("box", t.box_size_m, sc.X_WB @ make_X(np.eye(3), np.array(t.box_centre_B_m)))
    far = ShapeAt.at("cylinder", (0.04, 0.04, 0.05), make_X(np.eye(3), np.array([5.0, 5.0, 0.0])))
    with Cell(sc) as cell:
        joints = [cell.joint_index[f"right_{n}"] for n in arm.spec.joint_names]
        links = [j for n, j in cell.joint_index.items() if n.startswith("right_")]
        checker = CollisionChecker(cell.client, cell.robot, joints, links, 0.003)
        below = solve_ik(arm, grasp_pose(np.array([0.25, -0.10, t.top_z_B_m - 0.03]), 0.0, 0.0, 0.0), q_ready,
                         IkConfig(timeout_ms=50.0, max_attempts=20), np.random.default_rng(0))  # fmt: skip
        assert below.success
        path = np.linspace(q_ready, below.q_rad, 200)
        before = [pb.getJointState(cell.robot, j, physicsClientId=cell.client)[0] for j in joints]
        by_body = checker.first_collision(path, {"table": cell.table})
        assert by_body is not None and 0 < by_body[0] < len(path) - 1
        assert checker.first_collision(path, {"table": table}) == by_body
        assert checker.first_collision(path, {"far": far, "table": table}) == by_body
        assert checker.first_collision(path, {"table": table, "also the table": table}) == by_body
        assert checker.first_collision(path, {"also the table": table, "table": cell.table}) == (
            by_body[0],
            "also the table",
        )
        assert checker.first_collision(path, {"far": far}) is None
        after = [pb.getJointState(cell.robot, j, physicsClientId=cell.client)[0] for j in joints]
        assert after == before


def test_a_missed_grasp_is_not_planned_again(arm):
    """The closed loop's retry: a grasp given as missed (avoid_X_BG) is skipped for the next candidate,
    a different grasp each time, until none is left: a refusal. A 50 x 40 mm box closes across its
    width and across its length; tilting about the same closing line is the same grasp."""
    from edgegrasp.planning.grasp import PlanConfig, same_grasp

    q0 = ready_configuration(arm)
    det = _det((0.25, -0.10, -0.305))
    first = plan_grasp(arm, det, q0, None, {})
    assert first.ok and first.grasp is not None and first.grasp.X_BG is not None
    assert same_grasp(first.grasp.X_BG, first.grasp.X_BG)
    second = plan_grasp(arm, det, q0, None, {}, avoid_X_BG=[first.grasp.X_BG])
    assert second.ok and second.grasp is not None
    assert not same_grasp(second.grasp.X_BG, first.grasp.X_BG)
    missed = [first.grasp.X_BG]
    for _ in range(60):
        plan = plan_grasp(arm, det, q0, None, {}, PlanConfig(max_candidates=4), avoid_X_BG=missed)
        if not plan.ok:
            break
        assert not any(same_grasp(plan.grasp.X_BG, X) for X in missed)  # type: ignore[union-attr]
        missed.append(plan.grasp.X_BG)  # type: ignore[union-attr]
    assert not plan.ok and plan.reason and len(missed) >= 2, (plan.reason, len(missed))


def test_grasps_reach_low_objects_and_open_only_as_wide_as_they_need(arm):
    """A 15 mm tall box: the straight-down TCP 12 mm above the table (fingertips 7 mm: 8 mm of the pads
    on its sides; at the old 22 mm they closed above it); the gripper opens to the closing width plus
    the pre-shape's clearance a side, at most the stroke; 0 clearance opens fully."""
    from edgegrasp.planning.grasp import PlanConfig

    q0 = ready_configuration(arm)
    table_z = -0.33
    det = _det((0.25, -0.10, table_z + 0.0075), size=(0.05, 0.03, 0.015))
    plan = plan_grasp(arm, det, q0, None, {})
    assert plan.ok and plan.grasp is not None and plan.grasp.X_BG is not None
    assert plan.grasp.X_BG[2, 3] == pytest.approx(table_z + 0.012, abs=1e-6)
    assert plan.open_width_m == pytest.approx(0.03 + 2 * PlanConfig().preshape_clearance_m)
    full = plan_grasp(arm, det, q0, None, {}, PlanConfig(preshape_clearance_m=0.0))
    assert full.open_width_m == arm.spec.gripper.stroke_m
    wide = plan_grasp(arm, _det((0.25, -0.10, -0.305), size=(0.07, 0.07, 0.05)), q0, None, {})
    assert wide.ok and wide.open_width_m == arm.spec.gripper.stroke_m


def test_the_collision_world_checks_with_the_fingers_at_the_pre_shape(arm):
    """fingers_open puts both fingers at half the width for the block's checks and restores them: an
    obstacle between a fully open finger's place and a pre-shaped one collides only fully open."""
    import pybullet as pb

    from edgegrasp.frames import make_X
    from edgegrasp.planning.world import ShapeAt
    from edgegrasp.scenes import default_scenario
    from edgegrasp.sim.cell import Cell
    from edgegrasp.sim.collision import arm_collision_world

    sc = default_scenario(0, 0)
    q = ready_configuration(arm)
    with Cell(sc) as cell:
        world = arm_collision_world(cell, "right", 0.003)
        c = cell.client
        for j in world.finger_joints:  # fully open, as the arm stands after open_gripper()
            pb.resetJointState(cell.robot, j, arm.spec.gripper.stroke_m / 2, 0.0, physicsClientId=c)
        pb.resetJointStatesMultiDof(cell.robot, world.joints, [[a] for a in q.tolist()], physicsClientId=c)
        X_WG = sc.X_WB @ arm.fk(q)
        # a thin block 45 mm out along y_G (the fully open pad's inner face is at 42.5 mm; pre-shaped
        # to 40 mm, at 20 mm): in the open finger's way, clear of the pre-shaped one
        block = ShapeAt.at("box", (0.01, 0.004, 0.01), X_WG @ make_X(np.eye(3), np.array([0.0, 0.045, 0.0])))
        path = q[None, :]
        assert world.first_collision(path, {"block": block}) is not None
        with world.fingers_open(0.04):
            assert world.first_collision(path, {"block": block}) is None
        states = [pb.getJointState(cell.robot, j, physicsClientId=c)[0] for j in world.finger_joints]
        assert states == pytest.approx([arm.spec.gripper.stroke_m / 2] * 2)


def test_near_the_reach_s_edge_the_lift_comes_towards_the_base(arm):
    """At (0.33, 0.15) m the straight-up lift has no IK (the reach's edge); the fallback lifts as high
    and 5 cm towards the base's z axis. Without the fallbacks (format-1 runs) it is refused."""
    from edgegrasp.planning.grasp import PlanConfig

    q0 = ready_configuration(arm)
    det = _det((0.33, 0.15, -0.31), size=(0.04, 0.03, 0.04))
    off = plan_grasp(arm, det, q0, None, {}, PlanConfig(short_approach_m=0.0, lift_inward_m=0.0))
    assert not off.ok and "no IK for the" in off.reason
    plan = plan_grasp(arm, det, q0, None, {})
    assert plan.ok and plan.grasp is not None and plan.q_lift_rad is not None
    p_grasp, p_lift = plan.grasp.X_BG[:3, 3], arm.fk(plan.q_lift_rad)[:3, 3]  # type: ignore[index]
    assert p_lift[2] - p_grasp[2] == pytest.approx(PlanConfig().lift_m, abs=1e-4)
    assert np.linalg.norm(p_lift[:2]) < np.linalg.norm(p_grasp[:2]) - 0.04


def test_the_torso_and_the_other_arm_are_checked_as_a_whole_robot_query_would(arm):
    """The body's boxes (torso, other arm) reach the robot's own links, so they are checked per moving
    link behind an AABB screen: on random paths from the ready pose the first collision is the one a
    query of the whole robot (filtered to the arm's links) finds at the same samples."""
    import pybullet as pb

    from edgegrasp.planning.world import check_indices
    from edgegrasp.scenes import default_scenario
    from edgegrasp.sim.cell import Cell
    from edgegrasp.sim.collision import arm_collision_world, body_obstacles

    sc = default_scenario(0, 0)
    q0 = ready_configuration(arm)
    rng = np.random.default_rng(3)
    with Cell(sc) as cell:
        world = arm_collision_world(cell, "right", 0.003)
        from edgegrasp.frames import make_X
        from edgegrasp.planning.world import ShapeAt

        body = body_obstacles(cell, "right")
        # a slab at the table top's height from the table into the torso: it reaches the robot's own
        # body, and the arm meets it going down
        lo_t, hi_t = (np.array(v) for v in pb.getAABB(cell.robot, -1, physicsClientId=cell.client))
        lo_s, hi_s = (np.array(v) for v in pb.getAABB(cell.table, -1, physicsClientId=cell.client))
        lo, hi = np.minimum(lo_t, lo_s), np.maximum(hi_t, hi_s)
        lo[2], hi[2] = hi_s[2] - 0.02, hi_s[2]
        assert lo_t[2] < lo[2] and hi_t[2] > hi[2]  # the torso crosses the slab's height
        body["slab"] = ShapeAt.at("box", tuple(hi - lo), make_X(np.eye(3), (lo + hi) / 2))
        assert all(world._reaches_body(o, world._query(o)) for o in body.values())
        c, found = cell.client, []
        for _ in range(16):
            q1 = rng.uniform(arm.spec.lower_rad, arm.spec.upper_rad)
            path = np.linspace(q0, q1, 120)
            want = None
            for i in check_indices(path, world.step_rad):
                q = [[a] for a in path[i].tolist()]
                pb.resetJointStatesMultiDof(cell.robot, world.joints, q, physicsClientId=c)
                for name, o in body.items():
                    pts = pb.getClosestPoints(cell.robot, distance=0.003, physicsClientId=c, **world._query(o))
                    if any(pt[3] in world.links for pt in pts):
                        want = (i, name)
                        break
                if want:
                    break
            assert world.first_collision(path, body) == want
            found.append(want)
        assert any(f is not None and f[0] > 0 for f in found) and any(f is None for f in found)


def _plate(X_WO, offset_y_m, thick_m, long_m=0.03):  # type: ignore[no-untyped-def]
    """A plate beside a target's face: thick_m along y_O, centred offset_y_m from O, 40 mm tall."""
    from edgegrasp.frames import make_X
    from edgegrasp.planning.world import ShapeAt

    return ShapeAt.at("box", (long_m, thick_m, 0.04), X_WO @ make_X(np.eye(3), np.array([0.0, offset_y_m, -0.005])))


def test_closing_fingers_must_clear_a_neighbour_touching_the_target(arm):
    """A 6 mm plate flush against a box's long face (where a pad lands closing across the width),
    clear of the pre-shaped fingers: with the closed-finger check the box closes across its length
    instead; without it, across its width onto the plate."""
    from edgegrasp.frames import make_X
    from edgegrasp.planning.grasp import PlanConfig
    from edgegrasp.scenes import default_scenario
    from edgegrasp.sim.cell import Cell
    from edgegrasp.sim.collision import arm_collision_world

    sc = default_scenario(0, 0)
    q0 = ready_configuration(arm)
    top = sc.table.top_z_B_m
    det = _det((0.25, -0.10, top + 0.025), size=(0.05, 0.03, 0.05), yaw=0.0)
    X_WO = sc.X_WB @ make_X(np.eye(3), det.p_BO_m)
    plate = _plate(X_WO, 0.015 + 0.003, 0.006)
    with Cell(sc) as cell:
        world = arm_collision_world(cell, "right", 0.003)
        checked = plan_grasp(arm, det, q0, world, {"table": cell.table, "plate": plate})
        blind = plan_grasp(arm, det, q0, world, {"table": cell.table, "plate": plate},
                           PlanConfig(closed_fingers_check=False))  # fmt: skip
    assert checked.ok and blind.ok
    # each closes across the side its y_G lies along, width / cos(its rise): blind across the 30 mm
    # width (onto the plate), checked across the 50 mm length (x_O = x_B here: away from the plate)
    y_blind, y_checked = (p.grasp.X_BG[:3, 1] for p in (blind, checked))  # type: ignore[union-attr,index]
    assert abs(y_blind[1]) > abs(y_blind[0]) and blind.closing_width_m == pytest.approx(0.03 / abs(y_blind[1]))
    assert abs(y_checked[0]) > abs(y_checked[1]) and checked.closing_width_m == pytest.approx(0.05 / abs(y_checked[0]))


def test_a_tighter_pre_shape_passes_a_neighbour_the_full_one_meets(arm):
    """An 82 mm box closes only across its 30 mm width (its length is over the 80 mm a closing may take:
    stroke less margin); a plate 20-26 mm beside a long face meets the
    finger pre-shaped 15 mm from the face, not one 6 mm from it: the fallback plans with the tight
    opening (0: refused)."""
    from edgegrasp.frames import make_X
    from edgegrasp.planning.grasp import PlanConfig
    from edgegrasp.scenes import default_scenario
    from edgegrasp.sim.cell import Cell
    from edgegrasp.sim.collision import arm_collision_world

    sc = default_scenario(0, 0)
    q0 = ready_configuration(arm)
    top = sc.table.top_z_B_m
    det = _det((0.25, -0.10, top + 0.025), size=(0.082, 0.03, 0.05), yaw=0.0)
    X_WO = sc.X_WB @ make_X(np.eye(3), det.p_BO_m)
    plate = _plate(X_WO, 0.015 + 0.023, 0.006, long_m=0.06)
    obstacles = {"table": 0, "plate": plate}
    with Cell(sc) as cell:
        obstacles["table"] = cell.table
        world = arm_collision_world(cell, "right", 0.003)
        tight = plan_grasp(arm, det, q0, world, obstacles)
        none = plan_grasp(arm, det, q0, world, obstacles, PlanConfig(tight_preshape_clearance_m=0.0))
    assert tight.ok, tight.reason
    assert tight.open_width_m == pytest.approx(0.03 + 2 * PlanConfig().tight_preshape_clearance_m)
    assert not none.ok and "plate" in none.reason


def test_a_tilted_grasp_of_a_box_keeps_its_closing_axis_level(arm):
    """A 70 mm wide, 60 mm tall box near the reach's edge (no straight-down grasp): tried level-first,
    the tilted grasp keeps its closing axis y_G horizontal (the pads parallel to the box's vertical
    sides, closing across its 70 mm); ranked by score alone, the best one's axis rises 19 deg (the pads
    would meet the sides on their edges, 74 mm apart)."""
    from edgegrasp.planning.grasp import PlanConfig
    from edgegrasp.scenes import default_scenario

    sc = default_scenario(0, 0)
    q0 = ready_configuration(arm)
    det = _det((0.40, 0.10, sc.table.top_z_B_m + 0.03), size=(0.095, 0.07, 0.06), yaw=0.8)
    level, ranked = (plan_grasp(arm, det, q0, None, {}, PlanConfig(level_closing_deg=d)) for d in (6.0, 0.0))
    assert level.ok and ranked.ok and level.grasp is not None and ranked.grasp is not None
    assert level.grasp.X_BG[2, 2] > -0.99 and abs(level.grasp.X_BG[2, 1]) < math.sin(math.radians(6))
    assert level.closing_width_m == pytest.approx(0.07, abs=1e-6)
    assert abs(ranked.grasp.X_BG[2, 1]) > math.sin(math.radians(15)) and ranked.closing_width_m > 0.073


def _plan_walled_in(arm, size_m: tuple[float, float, float], gap_m: float, wall_m: float, *cfgs) -> tuple:
    """A box detection (size_m, axis-aligned, on the default scenario's table at (0.25, -0.10)) with four
    3 cm thick blocks wall_m tall gap_m off each face ("block 0".."block 3"): (table top z in B, a
    plan_grasp from the ready pose per PlanConfig in cfgs, None: the defaults)."""
    from edgegrasp.frames import make_X
    from edgegrasp.planning.world import ShapeAt
    from edgegrasp.scenes import default_scenario
    from edgegrasp.sim.cell import Cell
    from edgegrasp.sim.collision import arm_collision_world

    sc = default_scenario(0, 0)
    top = sc.table.top_z_B_m
    length, width, h = size_m
    det = _det((0.25, -0.10, top + h / 2), size=size_m, yaw=0.0)
    X_WO = sc.X_WB @ make_X(np.eye(3), det.p_BO_m)
    a, b = width / 2 + gap_m + 0.015, length / 2 + gap_m + 0.015  # the blocks' centres
    sides = [((0.0, a), (length + 0.08, 0.03)), ((0.0, -a), (length + 0.08, 0.03)), ((b, 0.0), (0.03, width)),
             ((-b, 0.0), (0.03, width))]  # fmt: skip
    up = (wall_m - h) / 2  # the blocks stand on the table
    blocks = {f"block {k}": ShapeAt.at("box", (*size, wall_m), X_WO @ make_X(np.eye(3), np.array([*c, up])))
              for k, (c, size) in enumerate(sides)}  # fmt: skip
    with Cell(sc) as cell:
        world = arm_collision_world(cell, "right", 0.003)
        obstacles = {"table": cell.table, **blocks}
        plans = [plan_grasp(arm, det, ready_configuration(arm), world, obstacles, cfg) for cfg in cfgs or (None,)]
    return top, *plans


def test_a_tall_object_walled_in_by_lower_ones_is_held_near_its_top(arm):
    """A 70 mm box with 35 mm blocks 5 mm off each face: every grasp at its centre's height puts a
    finger into a block; the tilted family again with the TCP tilted_hold_m below its top passes above
    them (0: refused, naming a block)."""
    from edgegrasp.planning.grasp import PlanConfig

    h = 0.07
    top, held, centre = _plan_walled_in(arm, (0.06, 0.04, h), 0.005, 0.035, None, PlanConfig(tilted_hold_m=0.0))
    assert not centre.ok and "collides with block" in centre.reason
    assert held.ok, held.reason
    assert held.grasp is not None and held.grasp.X_BG is not None
    assert held.grasp.X_BG[2, 3] - top == pytest.approx(h - PlanConfig().tilted_hold_m, abs=1e-6)


def test_the_grasp_and_its_last_approach_clear_the_target_s_own_shape(arm):
    """A 77 mm tall box at (0.30, 0.15) m is reached only tilted: checked against the others alone
    (approach_clears_target False, recordings before) the chosen plan's last approach sweeps a finger or
    the palm through the box (its tilted pads span width cos + height sin); checked against the box too,
    the chosen plan's whole approach clears it, fingers at the pre-shape."""
    from edgegrasp.planning.grasp import PlanConfig
    from edgegrasp.planning.world import detection_shape
    from edgegrasp.scenes import default_scenario
    from edgegrasp.sim.cell import Cell
    from edgegrasp.sim.collision import arm_collision_world

    sc = default_scenario(0, 0)
    q0 = ready_configuration(arm)
    top = sc.table.top_z_B_m
    det = _det((0.30, 0.15, top + 0.0385), size=(0.068, 0.051, 0.077), yaw=0.0)
    box = detection_shape(det, sc.X_WB)
    with Cell(sc) as cell:
        world = arm_collision_world(cell, "right", 0.003)
        plans = {flag: plan_grasp(arm, det, q0, world, {"table": cell.table}, PlanConfig(approach_clears_target=flag),
                                  target=box) for flag in (False, True)}  # fmt: skip
        hits = {}
        for flag, plan in plans.items():
            assert plan.ok and plan.approach is not None, plan.reason
            with world.fingers_open(plan.open_width_m):
                hits[flag] = world.first_collision(plan.approach.q_rad, {"the box": box})
    assert hits[False] is not None and hits[False][0] < len(plans[False].approach.q_rad) - 1  # type: ignore[union-attr]
    assert hits[True] is None


def test_a_shrunk_target_keeps_a_positive_extent_the_collision_world_accepts(arm):
    """The last approach's target is the detection shrunk 5 mm a side (clear.plan_attempt); an 8 mm tall
    detection would go negative: each extent stays at 1 mm at least, and the planner checks against it
    (a 100-scene clear benchmark stopped on PyBullet's "createCollisionShape failed" before)."""
    from edgegrasp.planning.world import MIN_SHAPE_M, detection_shape
    from edgegrasp.scenes import default_scenario
    from edgegrasp.sim.cell import Cell
    from edgegrasp.sim.collision import arm_collision_world

    sc = default_scenario(0, 0)
    top = sc.table.top_z_B_m
    det = _det((0.25, -0.10, top + 0.004), size=(0.03, 0.02, 0.008), yaw=0.0)
    flat = detection_shape(det, sc.X_WB, -0.005)
    assert flat.size_m == pytest.approx((0.02, 0.01, MIN_SHAPE_M))
    with Cell(sc) as cell:
        world = arm_collision_world(cell, "right", 0.003)
        plan = plan_grasp(arm, det, ready_configuration(arm), world, {"table": cell.table}, target=flat,
                          approach_target=flat)  # fmt: skip
    assert plan.reason


def test_plan_settings_out_of_range_are_refused_naming_the_field():
    """PlanConfig refuses what the planner would misuse silently: a negative target inset (it would grow
    the target), a zero speed, no candidates, NaN; the defaults pass (the recorded formats' settings are
    read back in tests/stages/test_run.py)."""
    import dataclasses

    from edgegrasp.planning.grasp import PlanConfig

    PlanConfig()
    for name, bad in (("approach_target_inset_m", -0.001), ("speed_fraction", 0.0), ("lift_m", math.nan),
                      ("tilted_hold_m", -0.01), ("level_closing_deg", 120.0), ("max_candidates", 0)):  # fmt: skip
        with pytest.raises(ValueError, match=name):
            dataclasses.replace(PlanConfig(), **{name: bad})


def test_a_refusal_names_each_pass_s_last_failure(arm):
    """A 12 mm box walled in by 30 mm blocks 4 mm off each face: the straight-down pass and the tilted one
    fail on different blocks; the refusal names the last failure and, after "before:", the earlier
    pass's (a low object's tilted candidates often end on the table after its straight-down ones met a
    neighbour: the refusal names that neighbour too)."""
    _, plan = _plan_walled_in(arm, (0.05, 0.03, 0.012), 0.004, 0.03)
    assert not plan.ok
    last, _, before = plan.reason.partition("; before: ")
    assert last.startswith("every grasp candidate failed; last: candidate") and "collides with block" in last
    assert "collides with block" in before and before.split("block ")[1][0] != last.split("block ")[1][0]
