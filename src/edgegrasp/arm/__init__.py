"""The humanoid arm: spec (design/arm.md), screw-theory kinematics, URDF, Pinocchio model, IK."""

from edgegrasp.arm.spec import ArmSpec, GripperSpec, default_arm

__all__ = ["ArmSpec", "GripperSpec", "default_arm"]
