"""Three independent forward kinematics: our PoE, Pinocchio and PyBullet, all from the generated URDF."""

import numpy as np
import pinocchio as pin
import pybullet as pb
import pytest

from edgegrasp.arm.kinematics import fk_p_BF, fk_X_BG, jacobian_body, jacobian_space
from edgegrasp.arm.spec import default_arm
from edgegrasp.arm.urdf import arm_urdf, torso_urdf, write_urdf
from edgegrasp.frames import X_from_pybullet, pose_error, twist_from_pin
from tests.conftest import random_q

N = 1000


def test_poe_vs_pinocchio(arm):
    spec = arm.spec
    worst_m = worst_rad = 0.0
    for q in random_q(spec, N, seed=11):
        X_poe, X_pin = fk_X_BG(spec, q), arm.fk(q)
        rot, dist = pose_error(X_pin, X_poe)
        worst_m, worst_rad = max(worst_m, dist), max(worst_rad, rot)
        assert np.allclose(arm.fk(q, "wrist")[:3, 3], fk_p_BF(spec, q), atol=1e-9)
    assert worst_m < 1e-9 and worst_rad < 1e-9


def test_jacobians_vs_pinocchio(arm):
    spec = arm.spec
    for q in random_q(spec, 100, seed=12):
        J_local = twist_from_pin(arm.frame_jacobian(q))
        assert np.allclose(J_local, jacobian_body(spec, q), atol=1e-9)
        # Pinocchio's WORLD Jacobian is the space Jacobian (twist at the origin of B)
        pin.computeJointJacobians(arm.model, arm.data, q)
        J_world = twist_from_pin(pin.getFrameJacobian(arm.model, arm.data, arm.tcp_frame, pin.WORLD))
        assert np.allclose(J_world, jacobian_space(spec, q), atol=1e-9)


def _pybullet_links(body: int, client: int) -> tuple[dict[str, int], dict[str, int]]:
    links, joints = {}, {}
    for j in range(pb.getNumJoints(body, physicsClientId=client)):
        info = pb.getJointInfo(body, j, physicsClientId=client)
        joints[info[1].decode()] = j
        links[info[12].decode()] = j
    return links, joints


@pytest.fixture()
def bullet():
    client = pb.connect(pb.DIRECT)
    yield client
    pb.disconnect(client)


def test_poe_vs_pybullet(arm, bullet, tmp_path):
    spec = arm.spec
    path = write_urdf(arm_urdf(spec), tmp_path / "arm.urdf")
    body = pb.loadURDF(str(path), useFixedBase=True, physicsClientId=bullet)
    links, joints = _pybullet_links(body, bullet)
    arm_joints = [joints[f"{spec.side}_{n}"] for n in spec.joint_names]
    tcp = links[f"{spec.side}_tcp"]
    worst_m = worst_rad = 0.0
    for q in random_q(spec, N, seed=13):
        for j, a in zip(arm_joints, q, strict=True):
            pb.resetJointState(body, j, float(a), physicsClientId=bullet)
        st = pb.getLinkState(body, tcp, computeForwardKinematics=True, physicsClientId=bullet)
        rot, dist = pose_error(X_from_pybullet(st[4], st[5]), fk_X_BG(spec, q))
        worst_m, worst_rad = max(worst_m, dist), max(worst_rad, rot)
    assert worst_m < 1e-6 and worst_rad < 1e-6


def test_urdf_limits_and_gripper_in_pybullet(bullet, tmp_path):
    spec = default_arm()
    body = pb.loadURDF(str(write_urdf(arm_urdf(spec), tmp_path / "a.urdf")), useFixedBase=True, physicsClientId=bullet)
    _, joints = _pybullet_links(body, bullet)
    for i, name in enumerate(spec.joint_names):
        info = pb.getJointInfo(body, joints[f"right_{name}"], physicsClientId=bullet)
        assert info[2] == pb.JOINT_REVOLUTE
        assert np.isclose(info[8], spec.lower_rad[i]) and np.isclose(info[9], spec.upper_rad[i])
        assert np.isclose(info[11], spec.velocity_limits_rad_s[i]) and info[10] > 0
    for name, sign in (("finger_left_joint", 1), ("finger_right_joint", -1)):
        info = pb.getJointInfo(body, joints[f"right_{name}"], physicsClientId=bullet)
        assert info[2] == pb.JOINT_PRISMATIC
        assert np.isclose(info[8], 0.0) and np.isclose(info[9], spec.gripper.stroke_m / 2)
        assert np.allclose(info[13], (0, sign, 0))  # along y of the hand frame, which is y_G


def test_fingers_close_along_y_G_and_open_to_the_stroke(bullet, tmp_path):
    spec = default_arm()
    body = pb.loadURDF(str(write_urdf(arm_urdf(spec), tmp_path / "a.urdf")), useFixedBase=True, physicsClientId=bullet)
    links, joints = _pybullet_links(body, bullet)
    q = np.array([0.3, 0.4, 0.5, 1.0, -0.2, 0.6])
    for j, a in zip([joints[f"right_{n}"] for n in spec.joint_names], q, strict=True):
        pb.resetJointState(body, j, float(a), physicsClientId=bullet)
    half = spec.gripper.stroke_m / 2
    pb.resetJointState(body, joints["right_finger_left_joint"], half, physicsClientId=bullet)
    pb.resetJointState(body, joints["right_finger_right_joint"], half, physicsClientId=bullet)
    X_BG = fk_X_BG(spec, q)
    pl = np.array(
        pb.getLinkState(body, links["right_finger_left"], computeForwardKinematics=True, physicsClientId=bullet)[4]
    )
    pr = np.array(
        pb.getLinkState(body, links["right_finger_right"], computeForwardKinematics=True, physicsClientId=bullet)[4]
    )
    d_G = X_BG[:3, :3].T @ (pl - pr)  # finger separation in G
    assert np.allclose(d_G, (0, spec.gripper.stroke_m, 0), atol=1e-6)
    mid_G = X_BG[:3, :3].T @ (0.5 * (pl + pr) - X_BG[:3, 3])
    assert abs(mid_G[0]) < 1e-6 and abs(mid_G[1]) < 1e-6  # the TCP is midway between the fingers


def test_torso_variant_places_both_arms(bullet, tmp_path):
    body = pb.loadURDF(str(write_urdf(torso_urdf(), tmp_path / "t.urdf")), useFixedBase=True, physicsClientId=bullet)
    links, joints = _pybullet_links(body, bullet)
    q = np.array([0.3, 0.4, 0.5, 1.0, -0.2, 0.6])
    for side in ("right", "left"):
        spec = default_arm(side)
        for n, a in zip(spec.joint_names, q, strict=True):
            pb.resetJointState(body, joints[f"{side}_{n}"], float(a), physicsClientId=bullet)
        st = pb.getLinkState(body, links[f"{side}_tcp"], computeForwardKinematics=True, physicsClientId=bullet)
        rot, dist = pose_error(X_from_pybullet(st[4], st[5]), spec.X_TB @ fk_X_BG(spec, q))
        assert dist < 1e-6 and rot < 1e-6
    model = pin.buildModelFromXML(torso_urdf())
    assert model.nq == 16  # 2 x (6 arm joints + 2 fingers)
    data = model.createData()
    qf = np.zeros(model.nq)
    pin.framesForwardKinematics(model, data, qf)
    p_left = data.oMf[model.getFrameId("left_tcp")].translation
    assert np.allclose(p_left, (0, 0.20, -0.638), atol=1e-12)
