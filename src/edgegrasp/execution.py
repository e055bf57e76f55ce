"""Executing a grasp plan on any arm that implements the Robot protocol (edgegrasp.robot.interface):
open, follow the approach, close force-limited, lift, hold, then judge the grasp.

The grasp succeeded when the object rose at least ``success_lift_m`` and both finger pads touch it
after the hold. The object's height comes from the caller (``object_z_m``: the simulation's body in
PyBullet; on a real cell, a re-perception or a scale). Nothing here knows a simulator.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

from edgegrasp.planning.grasp import GraspPlan
from edgegrasp.robot.interface import Robot


@dataclass(frozen=True)
class ExecutionConfig:
    grip_force_N: float = 20.0  # per finger, the gripper's force limit while closing
    settle_s: float = 0.3  # objects settle on the table before the trial's frame
    hold_s: float = 1.0  # held at the lift pose before the grasp is judged
    success_lift_m: float = 0.08  # the object must have risen this much

    def __post_init__(self) -> None:
        if not self.grip_force_N > 0:
            raise ValueError(f"grip_force_N must be > 0, got {self.grip_force_N}")
        if self.settle_s < 0 or self.hold_s < 0:
            raise ValueError(f"settle_s and hold_s must be >= 0, got {self.settle_s}, {self.hold_s}")
        if not 0 < self.success_lift_m <= 1.0:
            raise ValueError(f"success_lift_m must be in (0, 1] m, got {self.success_lift_m}")


@dataclass(frozen=True)
class ExecutionResult:
    """What the arm did: the object's rise (m), each finger's contact after the hold, the final gripper
    opening (m), the wall time (s), success, and why not."""

    success: bool
    lift_m: float
    contacts: tuple[bool, bool]
    opening_m: float
    execute_s: float
    reason: str


def execute_grasp(
    robot: Robot, plan: GraspPlan, cfg: ExecutionConfig, object_z_m: Callable[[], float], target: object = None
) -> ExecutionResult:
    """Run a complete plan (``plan.ok``) on the robot; ``target`` is passed to finger_contacts."""
    if not plan.ok or plan.approach is None or plan.lift is None:
        raise ValueError(f"cannot execute a plan that is not complete: {plan.reason}")
    t0 = time.perf_counter()
    z0 = object_z_m()
    robot.open_gripper(None if math.isnan(plan.open_width_m) else plan.open_width_m)  # the plan's pre-shape
    robot.move_joints(plan.approach)
    opening = robot.close_gripper(cfg.grip_force_N)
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
