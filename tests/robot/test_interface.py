"""The Robot protocol and its PyBullet implementation; the executor that talks only to the protocol."""

import inspect

import numpy as np
import pytest

from edgegrasp.arm.kinematics import fk_X_BG
from edgegrasp.arm.spec import default_arm
from edgegrasp.execution import ExecutionConfig, execute_grasp
from edgegrasp.planning.grasp import GraspPlan
from edgegrasp.robot.interface import Robot
from edgegrasp.scenario import Scenario
from edgegrasp.sim.arm import PyBulletArm
from edgegrasp.sim.cell import Cell


def test_the_simulated_arm_implements_every_method_of_the_protocol_with_its_signature():
    declared = {n for n, v in vars(Robot).items() if callable(v) and not n.startswith("_")}
    assert {"wait", "X_BG", "finger_contacts", "move_joints", "close_gripper"} <= declared
    for name in declared:
        ours, theirs = inspect.signature(getattr(PyBulletArm, name)), inspect.signature(getattr(Robot, name))
        assert list(ours.parameters) == list(theirs.parameters), name


def test_the_arm_reports_its_tcp_as_the_kinematics_predicts_and_touches_nothing_in_an_empty_cell():
    from edgegrasp.arm.model import ArmModel
    from edgegrasp.planning.grasp import ready_configuration

    spec = default_arm("right")
    q_home = ready_configuration(ArmModel(spec))  # the TCP 18 cm above the table, pointing down
    with Cell(Scenario(seed=0)) as cell:
        arm = PyBulletArm(cell, "right", home_rad=q_home)
        with pytest.raises(RuntimeError, match="connect"):
            arm.enable()
        arm.connect()
        arm.enable()
        arm.reset()
        q = arm.joint_state().q_rad
        assert np.allclose(q, q_home, atol=1e-9)
        X_err = np.linalg.inv(fk_X_BG(spec, q)) @ arm.X_BG()
        assert np.linalg.norm(X_err[:3, 3]) < 1e-6 and np.allclose(X_err[:3, :3], np.eye(3), atol=1e-6)
        t0 = arm.t_s
        arm.wait(0.5)
        assert arm.t_s == pytest.approx(t0 + 0.5, abs=1e-9)
        assert arm.finger_contacts() == (False, False) and arm.finger_contacts(cell.table) == (False, False)
        closed = arm.close_gripper(10.0)
        assert closed < 0.005  # nothing between the fingers: they close fully
        arm.open_gripper()
        assert arm.joint_state().gripper_opening_m == pytest.approx(spec.gripper.stroke_m, abs=2e-3)
        with pytest.raises(ValueError, match="grip force"):
            arm.close_gripper(1e6)


def test_the_executor_refuses_a_plan_that_is_not_complete_and_its_settings_are_checked():
    with Cell(Scenario(seed=0)) as cell:
        arm = PyBulletArm(cell, "right")
        with pytest.raises(ValueError, match="not complete: no IK"):
            execute_grasp(arm, GraspPlan(False, "no IK"), ExecutionConfig(), lambda: 0.0)
    for bad, needle in (({"grip_force_N": 0.0}, "grip_force_N"), ({"hold_s": -1.0}, "hold_s"),
                        ({"success_lift_m": 2.0}, "success_lift_m")):  # fmt: skip
        with pytest.raises(ValueError, match=needle):
            ExecutionConfig(**bad)  # type: ignore[arg-type]


def _disc_grasp(stroke_clearance_m: float, seen_m: float = 0.080, size_m: float = 0.085) -> tuple:
    """A disc size_m across (default the gripper's 85 mm stroke) seen seen_m across: planned across its
    diameter (the pre-shape fully open), executed with stroke_clearance_m, then released (clear.release:
    opened, raised 6 cm). (result, still held after the release, the disc's rise then in m; None, None
    when not lifted)."""
    from dataclasses import replace

    from edgegrasp.arm.model import ArmModel
    from edgegrasp.planning.grasp import PlanConfig, plan_grasp, ready_configuration
    from edgegrasp.scenario import ObjectSpec
    from edgegrasp.scenes import default_scenario
    from edgegrasp.sim.collision import arm_collision_world
    from edgegrasp.stages.clear import ClearConfig, oracle_detections, release

    disc = ObjectSpec("disc", "cylinder", (size_m, size_m, 0.042), (0.2, 0.3, 0.8, 1.0), (0.30, -0.10), 0.0)
    sc = replace(default_scenario(0, 0), objects=(disc,))
    model = ArmModel()
    q0 = ready_configuration(model)
    with Cell(sc) as cell:
        det = oracle_detections(sc, cell.object_poses_W(), {"disc"})[0]
        seen = replace(det, size_m=(seen_m, seen_m, det.size_m[2]))
        plan = plan_grasp(
            model, seen, q0, arm_collision_world(cell, "right", 0.003), {"table": cell.table}, PlanConfig()
        )
        assert plan.ok and plan.open_width_m == pytest.approx(0.085), plan.reason
        robot = PyBulletArm(cell, "right", home_rad=q0)
        robot.connect()
        robot.enable()
        robot.reset()
        robot.wait(0.3)
        z0 = cell.object_z_W_m("disc")
        cfg = ExecutionConfig(stroke_clearance_m=stroke_clearance_m)
        res = execute_grasp(robot, plan, cfg, lambda: cell.object_z_W_m("disc"), cell.objects["disc"], 0.085)
        if not res.closed:
            return res, None, None
        held = release(robot, model, ClearConfig(), np.full(6, 0.3), np.full(6, 0.6))
        return res, held, cell.object_z_W_m("disc") - z0


def test_fingers_that_do_not_close_lift_nothing_and_back_out():
    """Closed at the stroke, the disc is held by the pads pushed past it, and opening them never releases
    it (it rises with the open hand: the jam of clutter scene 93); the executor's check sees the fingers
    stop at the stroke, lifts nothing and backs out, the disc left on the table, free. An 80 mm
    disc closes, lifts and is released."""
    before, held, rose_m = _disc_grasp(0.0)  # recordings before: lifted regardless
    assert before.success and before.closed and before.opening_m >= 0.085 - 1e-4
    assert held is True and rose_m is not None and rose_m > 0.12
    res, _, _ = _disc_grasp(ExecutionConfig().stroke_clearance_m)
    assert not res.success and not res.closed and res.lift_m == 0.0 and res.contacts == (False, False)
    assert "stopped at the stroke" in res.reason and "backed out, not lifted" in res.reason
    fits, held, rose_m = _disc_grasp(ExecutionConfig().stroke_clearance_m, size_m=0.080)
    assert fits.success and held is False and rose_m is not None and abs(rose_m) < 0.12
    with pytest.raises(ValueError, match="stroke_clearance_m"):
        ExecutionConfig(stroke_clearance_m=-0.001)
