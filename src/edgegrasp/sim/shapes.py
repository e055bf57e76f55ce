"""How a URDF object comes to rest on a table: dropped in PyBullet (its collision geometry, the inertia
PyBullet computes from it) and simulated until it stops (edgegrasp/meshes.py uses the orientation).
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pybullet as pb

from edgegrasp.meshes import resolve_urdf

STEP_S = 1 / 240
MAX_STEPS = 2400  # 10 s
STILL_M_S, STILL_RAD_S = 1e-4, 1e-3


@functools.lru_cache(maxsize=2048)
def rest_rpy(urdf: str, drop_rpy_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> tuple[float, float, float]:
    """(roll, pitch, yaw) rad of the URDF object ``urdf`` (meshes.resolve_urdf's forms) at rest on a
    horizontal plane after a drop from 2 cm above it turned by drop_rpy_rad (fixed axes); yaw carries
    no meaning (a suite sets its own). Deterministic: one DIRECT client, fixed steps."""
    c = pb.connect(pb.DIRECT)
    try:
        pb.setGravity(0, 0, -9.81, physicsClientId=c)
        pb.setTimeStep(STEP_S, physicsClientId=c)
        plane = pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=c)
        pb.createMultiBody(0, plane, -1, [0, 0, 0], physicsClientId=c)
        q0 = pb.getQuaternionFromEuler(drop_rpy_rad)
        body = pb.loadURDF(str(resolve_urdf(urdf)), [0, 0, 1.0], q0, physicsClientId=c)
        lo, _ = pb.getAABB(body, physicsClientId=c)
        pb.resetBasePositionAndOrientation(body, [0, 0, 1.0 - lo[2] + 0.02], q0, physicsClientId=c)
        for i in range(MAX_STEPS):
            pb.stepSimulation(physicsClientId=c)
            if i > 60 and i % 10 == 0:
                v, w = pb.getBaseVelocity(body, physicsClientId=c)
                if math.hypot(*v) < STILL_M_S and math.hypot(*w) < STILL_RAD_S:
                    break
        _, q = pb.getBasePositionAndOrientation(body, physicsClientId=c)
        rpy = pb.getEulerFromQuaternion(q)
    finally:
        pb.disconnect(c)
    return (float(rpy[0]), float(rpy[1]), 0.0) if np.all(np.isfinite(rpy)) else (0.0, 0.0, 0.0)
