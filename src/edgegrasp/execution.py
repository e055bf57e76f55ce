"""Executing a grasp plan on any arm that implements the Robot protocol (edgegrasp.robot.interface):
open, follow the approach, close force-limited, lift, hold, then judge the grasp.

The grasp succeeded when the object rose at least ``success_lift_m`` and both finger pads touch it
after the hold. Fingers that stop within ``stroke_clearance_m`` of the gripper's stroke hold an object
spanning the whole stroke (a pad landed on its edge and tilted it, or it is wider than seen), which
opening them can never release: lifted, it stays jammed between the open fingers. Nothing is lifted
then: the fingers reopen and the hand backs out along the last approach (backing out first, still
squeezing, pulled the object along more often: clutter scene 89). The object's height comes
from the caller (``object_z_m``: the simulation's body in PyBullet; on a real cell, a re-perception or a
scale). Nothing here knows a simulator.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from edgegrasp.planning.grasp import GraspPlan
from edgegrasp.robot.interface import JointTrajectory, Robot


@dataclass(frozen=True)
class ExecutionConfig:
    grip_force_N: float = 20.0  # per finger, the gripper's force limit while closing
    settle_s: float = 0.3  # objects settle on the table before the trial's frame
    hold_s: float = 1.0  # held at the lift pose before the grasp is judged
    success_lift_m: float = 0.08  # the object must have risen this much
    # the fingers must stop at least this far inside the stroke, else the grasp is not lifted (module doc;
    # an 80 mm disc grasped across with 2.5 mm a side: pipeline clutter scene 93's rode in the open hand
    # through four more attempts); 0: lift regardless (recordings before)
    stroke_clearance_m: float = 0.001

    def __post_init__(self) -> None:
        if not self.grip_force_N > 0:
            raise ValueError(f"grip_force_N must be > 0, got {self.grip_force_N}")
        if self.settle_s < 0 or self.hold_s < 0:
            raise ValueError(f"settle_s and hold_s must be >= 0, got {self.settle_s}, {self.hold_s}")
        if not 0 < self.success_lift_m <= 1.0:
            raise ValueError(f"success_lift_m must be in (0, 1] m, got {self.success_lift_m}")
        if not 0 <= self.stroke_clearance_m <= 0.02:
            raise ValueError(f"stroke_clearance_m must be within [0, 0.02] m, got {self.stroke_clearance_m}")


@dataclass(frozen=True)
class ExecutionResult:
    """What the arm did: the object's rise (m), each finger's contact after the hold (after the back-out
    when the fingers stopped at the stroke), the final gripper opening (m), the wall time (s), success, and why
    not; closed: the fingers stopped inside the stroke (stroke_clearance_m), so the object was lifted."""

    success: bool
    lift_m: float
    contacts: tuple[bool, bool]
    opening_m: float
    execute_s: float
    reason: str
    closed: bool = True


def execute_grasp(
    robot: Robot,
    plan: GraspPlan,
    cfg: ExecutionConfig,
    object_z_m: Callable[[], float],
    target: object = None,
    stroke_m: float = math.inf,
) -> ExecutionResult:
    """Run a complete plan (``plan.ok``) on the robot; ``target`` is passed to finger_contacts; stroke_m:
    the gripper's full opening (m between the pads; inf: no stroke check)."""
    if not plan.ok or plan.approach is None or plan.lift is None:
        raise ValueError(f"cannot execute a plan that is not complete: {plan.reason}")
    t0 = time.perf_counter()
    z0 = object_z_m()
    robot.open_gripper(None if math.isnan(plan.open_width_m) else plan.open_width_m)  # the plan's pre-shape
    robot.move_joints(plan.approach)
    opening = robot.close_gripper(cfg.grip_force_N)
    if cfg.stroke_clearance_m > 0 and opening > stroke_m - cfg.stroke_clearance_m:
        robot.open_gripper(None if math.isnan(plan.open_width_m) else plan.open_width_m)  # the squeeze eases
        robot.move_joints(back_out(plan.approach, plan.q_pre_rad))
        why = (f"the fingers stopped at the stroke ({opening * 1000:.1f} mm of {stroke_m * 1000:.1f}: the object "
               f"spans it, never released): backed out, not lifted")  # fmt: skip
        contacts = robot.finger_contacts(target)
        return ExecutionResult(False, 0.0, contacts, float(opening), time.perf_counter() - t0, why, closed=False)
    robot.move_joints(plan.lift)
    robot.wait(cfg.hold_s)
    lift = object_z_m() - z0
    contacts = robot.finger_contacts(target)
    seconds = time.perf_counter() - t0
    success = lift >= cfg.success_lift_m and all(contacts)
    why = ""
    if not success:
        why = f"object lifted {lift * 100:.1f} cm (needs >= {cfg.success_lift_m * 100:.0f}); "
        why += f"finger contacts {contacts}; opening {opening * 1000:.0f} mm"
        if not math.isnan(plan.closing_width_m):
            why += f" (the object {plan.closing_width_m * 1000:.0f} mm across, as planned)"
    return ExecutionResult(bool(success), float(lift), contacts, float(opening), seconds, why)


def back_out(approach: JointTrajectory, q_pre_rad: np.ndarray | None) -> JointTrajectory:
    """The approach's last segment backwards: from its end (the grasp) to its sample nearest q_pre_rad (the
    pre-grasp; None: the whole approach), at the same speeds."""
    i = 0 if q_pre_rad is None else int(np.argmin(np.linalg.norm(approach.q_rad - q_pre_rad, axis=1)))
    i = min(i, len(approach.t_s) - 2)
    t = approach.t_s[i:]
    return JointTrajectory((t[-1] - t)[::-1].copy(), approach.q_rad[i:][::-1].copy(), -approach.qd_rad_s[i:][::-1])
