"""edgegrasp: vision-guided grasping with a 6-DOF humanoid arm, in simulation, measured."""

__version__ = "0.1.0"
