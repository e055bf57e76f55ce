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
