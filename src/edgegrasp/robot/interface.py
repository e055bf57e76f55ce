"""What planning and the flows need from an arm, as a Protocol: a real arm's driver implements the same.

The paper drives its arm through a vendor SDK: connect, wait for the connection, initialise, unlock,
move, grip, reinitialise after every task. Here: ``connect`` (returns once connected), ``enable``
(initialise + unlock), ``move_joints`` (follow a time-stamped joint trajectory), ``open_gripper`` /
``close_gripper`` (with a force limit), ``joint_state``, ``reset`` (home, gripper open, state cleared),
and what the executor checks a grasp with: ``wait`` (hold the last targets), ``X_BG`` (the TCP as the
arm reports it), ``finger_contacts`` (each finger touching the held object: a real gripper's contact or
current sensing). ``edgegrasp.sim.arm.PyBulletArm`` implements it on the simulated cell.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
class JointTrajectory:
    """Joint positions q (n, 6) rad at times t (n,) s from the start, with velocities qd (n, 6) rad/s."""

    t_s: np.ndarray
    q_rad: np.ndarray
    qd_rad_s: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.t_s)
        if self.q_rad.shape != (n, 6) or self.qd_rad_s.shape != (n, 6):
            raise ValueError(f"trajectory arrays must be (n, 6) for n = {n} times")
        if n < 2 or np.any(np.diff(self.t_s) <= 0) or not np.all(np.isfinite(self.q_rad)):
            raise ValueError("trajectory times must increase and positions be finite")

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0])


@dataclass(frozen=True)
class JointState:
    q_rad: np.ndarray  # (6,)
    qd_rad_s: np.ndarray  # (6,)
    gripper_opening_m: float  # distance between the finger pads


class Robot(Protocol):
    def connect(self, timeout_s: float = 5.0) -> None: ...
    def enable(self) -> None: ...
    def move_joints(self, trajectory: JointTrajectory) -> None: ...
    def open_gripper(self, width_m: float | None = None) -> None: ...  # to width_m (None: fully)
    def close_gripper(self, force_N: float) -> float: ...  # returns the final opening (m)
    def joint_state(self) -> JointState: ...
    def reset(self) -> None: ...
    def wait(self, seconds: float) -> None: ...  # hold the last targets (settling, the hold after a lift)
    def X_BG(self) -> np.ndarray: ...  # (4, 4) the TCP G in the arm's base B, as the arm measures it
    # each finger pad touches the object (target: the world's handle of it, where the driver knows one)
    def finger_contacts(self, target: object | None = None) -> tuple[bool, bool]: ...
