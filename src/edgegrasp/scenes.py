"""Scene factories: seeded object placements on the cell's table and the default scenario.

``place_objects`` draws objects from the stream edgegrasp.streams.PLACEMENT and keeps
only those the arm can grasp (``grasp_reachable``: the closed-form grasp IK of design/arm.md); the
scenario records (``edgegrasp.scenario``) stay free of kinematics.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from edgegrasp import streams
from edgegrasp.arm.spec import default_arm
from edgegrasp.scenario import ObjectSpec, Scenario, TableSpec

PALETTE = {
    "red": (0.85, 0.15, 0.12, 1.0),
    "green": (0.15, 0.65, 0.25, 1.0),
    "blue": (0.15, 0.30, 0.85, 1.0),
    "yellow": (0.92, 0.80, 0.12, 1.0),
    "wood": (0.58, 0.48, 0.36, 1.0),  # close to the table's colour: found by depth edges, not colour
    "grey": (0.45, 0.45, 0.47, 1.0),
}


def place_objects(seed: int, scene: int, n: int, table: TableSpec, reachable=None) -> tuple[ObjectSpec, ...]:  # type: ignore[no-untyped-def]
    """n objects (3 to 6 cm boxes and cylinders) on the table, drawn from streams.PLACEMENT (scene: see
    edgegrasp.streams); each is accepted only if ``reachable(x_B, y_B, z_B, yaw_rad, kind)`` says the
    arm can grasp it there (the grasp-reachable zone of design/arm.md) and it keeps clear of the others."""
    rng = streams.PLACEMENT.rng(seed, scene)
    names = list(PALETTE)
    out: list[ObjectSpec] = []
    tries = 0
    while len(out) < n and tries < 2000:
        tries += 1
        x = rng.uniform(0.15, 0.35)
        y = rng.uniform(-0.30, 0.10)
        kind = "box" if rng.random() < 0.6 else "cylinder"
        if kind == "box":
            size = (rng.uniform(0.03, 0.06), rng.uniform(0.03, 0.06), rng.uniform(0.03, 0.06))
        else:
            d = rng.uniform(0.03, 0.06)
            size = (d, d, rng.uniform(0.03, 0.06))
        radius = 0.5 * math.hypot(size[0], size[1])
        if any(
            math.hypot(x - o.xy_B_m[0], y - o.xy_B_m[1]) < radius + 0.5 * math.hypot(*o.size_m[:2]) + 0.02 for o in out
        ):
            continue
        yaw = float(rng.uniform(0, math.pi))
        if reachable is not None and not reachable(x, y, table.top_z_B_m + size[2] / 2, yaw, kind):
            continue
        colour = names[int(rng.integers(len(names)))]
        out.append(ObjectSpec(f"{colour}_{kind}_{len(out)}", kind, size, PALETTE[colour], (x, y), yaw))
    return tuple(out)


def grasp_reachable():  # type: ignore[no-untyped-def]
    """A ``reachable`` test for place_objects: the grasp family of arm.md finds a feasible grasp at
    the object's centre (right arm, closed-form IK)."""
    from edgegrasp.arm.ik import grasp_feasible
    from edgegrasp.arm.model import ArmModel

    arm = ArmModel(default_arm("right"))

    def ok(x: float, y: float, z: float, yaw: float, kind: str) -> bool:
        symmetry = "cylinder" if kind == "cylinder" else "box"
        return grasp_feasible(arm, np.array([x, y, z]), yaw, symmetry)  # type: ignore[arg-type]

    return ok


def default_scenario(seed: int = 0, n_objects: int = 3) -> Scenario:
    """The default cell with n objects placed by seed where the arm can grasp them."""
    s = Scenario(seed=seed)
    return replace(s, objects=place_objects(seed, 0, n_objects, s.table, grasp_reachable()))
