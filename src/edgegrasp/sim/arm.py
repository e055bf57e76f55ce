"""The Robot Protocol on the PyBullet cell: position control at 240 Hz, a force-limited parallel gripper.

Physics: gravity, 1/240 s steps, the arm's joints under POSITION_CONTROL (targets and feed-forward
velocities from the trajectory, torque limits), the fingers under POSITION_CONTROL with the commanded
grip force as their force limit; finger pads and objects with friction 1.0. ``observer`` (optional) is
called every ``observe_every`` steps with the simulation time: the recording hook.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pybullet as pb

from edgegrasp.arm.spec import default_arm
from edgegrasp.robot.interface import JointState, JointTrajectory
from edgegrasp.sim.cell import Cell

DT_S = 1.0 / 240.0
ARM_TORQUE_NM = 150.0
POSITION_GAIN = 0.3
VELOCITY_GAIN = 1.0
FRICTION = 1.0


class PyBulletArm:
    """One arm of the cell's torso (the other is held at home, unless ``hold_other`` is False: two arms
    working together, sim.dual)."""

    def __init__(self, cell: Cell, side: str = "right", observer: Callable[[float], None] | None = None,
                 observe_every: int = 8, home_rad: np.ndarray | None = None,
                 hold_other: bool = True) -> None:  # fmt: skip
        self.cell, self.side, self.hold_other = cell, side, hold_other
        self.spec = default_arm(side)
        c = cell.client
        self.client = c
        self.body = cell.robot
        self.joints = [cell.joint_index[f"{side}_{n}"] for n in self.spec.joint_names]
        self.fingers = [cell.joint_index[f"{side}_finger_left_joint"], cell.joint_index[f"{side}_finger_right_joint"]]
        other = "left" if side == "right" else "right"
        self.other = [cell.joint_index[f"{other}_{n}"] for n in default_arm(other).joint_names]
        names = {pb.getJointInfo(self.body, j, physicsClientId=c)[12].decode(): j for j in cell.joint_index.values()}
        self.tcp_link = names[f"{side}_tcp"]
        self.finger_links = self.fingers  # a joint's child link has the joint's index
        self.observer, self.observe_every = observer, observe_every
        self.t_s = 0.0
        self._steps = 0
        self._connected = self._enabled = False
        self.home_rad = np.zeros(6) if home_rad is None else np.asarray(home_rad, float)
        self._q_target = self.home_rad.copy()

    # --- Protocol ----------------------------------------------------------------------------------
    def connect(self, timeout_s: float = 5.0) -> None:
        if not pb.isConnected(self.client):
            raise ConnectionError(f"PyBullet client {self.client} is not connected")
        self._connected = True

    def enable(self) -> None:
        if not self._connected:
            raise RuntimeError("connect() before enable()")
        c = self.client
        pb.setGravity(0, 0, -9.81, physicsClientId=c)
        pb.setTimeStep(DT_S, physicsClientId=c)
        for link in self.finger_links:
            pb.changeDynamics(self.body, link, lateralFriction=FRICTION, spinningFriction=0.01, physicsClientId=c)
        for body in self.cell.objects.values():
            pb.changeDynamics(body, -1, lateralFriction=FRICTION, spinningFriction=0.01, physicsClientId=c)
        self._enabled = True
        self._hold(self.joint_state().q_rad)
        self._set_fingers(self.spec.gripper.stroke_m / 2, self.spec.gripper.finger_force_N)

    def move_joints(self, trajectory: JointTrajectory) -> None:
        self._require_enabled()
        for q, qd in zip(trajectory.q_rad, trajectory.qd_rad_s, strict=True):
            self._command(q, qd)
            self.step()
        self._q_target = trajectory.q_rad[-1].copy()

    def open_gripper(self, width_m: float | None = None) -> None:
        """Open to width_m between the pads (m, within the stroke; None: fully), then wait 0.5 s."""
        self._require_enabled()
        stroke = self.spec.gripper.stroke_m
        width = stroke if width_m is None else min(max(float(width_m), 0.0), stroke)
        self._set_fingers(width / 2, self.spec.gripper.finger_force_N)
        self.wait(0.5)

    def close_gripper(self, force_N: float) -> float:
        """Close with at most force_N per finger; returns the final opening (m) once the fingers stop."""
        self._require_enabled()
        if not (0 < force_N <= self.spec.gripper.finger_force_N):
            raise ValueError(f"grip force must be in (0, {self.spec.gripper.finger_force_N}] N, got {force_N}")
        self._set_fingers(0.0, force_N)
        for i in range(int(1.0 / DT_S)):
            self.step()
            vel = [pb.getJointState(self.body, j, physicsClientId=self.client)[1] for j in self.fingers]
            if i > 24 and max(abs(v) for v in vel) < 1e-3:  # stopped: on the object, or fully closed
                break
        self.wait(0.25)
        return self._finger_sum()

    def joint_state(self) -> JointState:
        st = pb.getJointStates(self.body, self.joints, physicsClientId=self.client)
        return JointState(np.array([s[0] for s in st]), np.array([s[1] for s in st]), self._finger_sum())

    def reset(self) -> None:
        """Home (home_rad), gripper open, controller targets cleared (the SDK's reinitialise: in the
        simulation the joints are set, not driven there)."""
        c = self.client
        for j, a in zip(self.joints, self.home_rad, strict=True):
            pb.resetJointState(self.body, j, float(a), 0.0, physicsClientId=c)
        for j in self.other:
            pb.resetJointState(self.body, j, 0.0, 0.0, physicsClientId=c)
        for j in self.fingers:
            pb.resetJointState(self.body, j, self.spec.gripper.stroke_m / 2, 0.0, physicsClientId=c)
        self._q_target = self.home_rad.copy()
        if self._enabled:
            self._hold(self._q_target)
            self._set_fingers(self.spec.gripper.stroke_m / 2, self.spec.gripper.finger_force_N)

    # --- simulation helpers ------------------------------------------------------------------------
    def step(self) -> None:
        pb.stepSimulation(physicsClientId=self.client)
        self._steps += 1
        self.t_s = self._steps * DT_S
        if self.observer is not None and self._steps % self.observe_every == 0:
            self.observer(self.t_s)

    def wait(self, seconds: float) -> None:
        """Hold the last targets for a while (settling, the hold phase)."""
        self._hold(self._q_target)
        for _ in range(round(seconds / DT_S)):
            self.step()

    def X_WG(self) -> np.ndarray:
        """The TCP's pose in the world, from the simulation."""
        from edgegrasp.frames import X_from_pybullet

        ls = pb.getLinkState(self.body, self.tcp_link, computeForwardKinematics=True, physicsClientId=self.client)
        return X_from_pybullet(ls[4], ls[5])

    def X_BG(self) -> np.ndarray:
        """The TCP in the arm's base B (X_BW X_WG)."""
        from edgegrasp.frames import inv_X

        return inv_X(self.cell.scenario.X_WB) @ self.X_WG()

    def finger_contacts(self, target: object | None = None) -> tuple[bool, bool]:
        """Whether each finger pad touches the body ``target`` (a PyBullet body id; None: any body but
        the torso itself)."""
        c = self.client

        def touching(link: int) -> bool:
            if target is None:
                pts = pb.getContactPoints(self.body, linkIndexA=link, physicsClientId=c)
                return any(pt[2] != self.body for pt in pts)
            return len(pb.getContactPoints(self.body, int(target), linkIndexA=link, physicsClientId=c)) > 0  # type: ignore[call-overload]

        return touching(self.finger_links[0]), touching(self.finger_links[1])

    def _require_enabled(self) -> None:
        if not self._enabled:
            raise RuntimeError("the arm is not enabled: connect() and enable() first")

    def _command(self, q: np.ndarray, qd: np.ndarray) -> None:
        pb.setJointMotorControlArray(
            self.body, self.joints, pb.POSITION_CONTROL, targetPositions=list(q), targetVelocities=list(qd),
            forces=[ARM_TORQUE_NM] * 6, positionGains=[POSITION_GAIN] * 6, velocityGains=[VELOCITY_GAIN] * 6,
            physicsClientId=self.client,
        )  # fmt: skip

    def _hold(self, q: np.ndarray) -> None:
        self._command(q, np.zeros(6))
        if not self.hold_other:
            return
        pb.setJointMotorControlArray(
            self.body, self.other, pb.POSITION_CONTROL, targetPositions=[0.0] * 6, forces=[ARM_TORQUE_NM] * 6,
            physicsClientId=self.client,
        )  # fmt: skip

    def _set_fingers(self, each_m: float, force_N: float) -> None:
        for j in self.fingers:
            pb.setJointMotorControl2(
                self.body, j, pb.POSITION_CONTROL, targetPosition=each_m, force=force_N,
                maxVelocity=self.spec.gripper.finger_velocity_m_s, physicsClientId=self.client,
            )  # fmt: skip

    def _finger_sum(self) -> float:
        return float(sum(pb.getJointState(self.body, j, physicsClientId=self.client)[0] for j in self.fingers))
