"""What the grasp planner needs from the world, declared here and implemented elsewhere: collision
queries of one arm's motion against primitives (``ShapeAt``: boxes and cylinders at poses in W).

``CollisionWorld`` is the protocol; ``edgegrasp.sim.collision.PyBulletCollisionWorld`` implements it on
the PyBullet cell (a real cell could implement it on its own geometry). The planner never imports a
simulator.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from contextlib import AbstractContextManager
from dataclasses import dataclass
from typing import Literal, Protocol

import numpy as np

from edgegrasp.perception.pose import Detection
from edgegrasp.scenario import ObjectSpec, TableSpec


@dataclass(frozen=True)
class ShapeAt:
    """An obstacle given as a primitive at a pose in the world W rather than as a body: a box of full
    size_m (x, y, z), or a cylinder (diameter size_m[0], height size_m[2], along its z). Placing one
    costs nothing (a PyBullet body ~0.15 ms); the checker makes the shapes it needs."""

    kind: Literal["box", "cylinder"]
    size_m: tuple[float, float, float]
    position_W_m: tuple[float, float, float]
    quat_W_xyzw: tuple[float, float, float, float]

    @staticmethod
    def at(kind: Literal["box", "cylinder"], size_m: tuple[float, ...], X_W: np.ndarray) -> ShapeAt:
        from edgegrasp.frames import X_to_pybullet

        pos, quat = X_to_pybullet(X_W)
        return ShapeAt(kind, tuple(float(v) for v in size_m), tuple(pos), tuple(quat))  # type: ignore[arg-type]


Obstacle = ShapeAt | int  # a primitive at a pose, or a handle the world already holds (a PyBullet body id)


def _box_size(o: ObjectSpec) -> tuple[float, float, float]:
    """A box's or cylinder's size; a URDF object's extents about O (twice its footprint's reach from O
    along x and y: O is the footprint's centroid, not its box's centre)."""
    if o.kind != "urdf":
        return o.size_m
    fp = o.geometry().footprint_O_m
    rx, ry = np.abs(fp).max(axis=0)
    return (2 * float(rx), 2 * float(ry), o.size_m[2])


def scene_obstacles(
    objects: Sequence[ObjectSpec], X_WO: Mapping[str, np.ndarray], table: TableSpec, X_WB: np.ndarray
) -> tuple[dict[str, ShapeAt], ShapeAt]:
    """A scene's collision primitives in W: each ObjectSpec at its pose X_WO (4, 4) by name (a box, a
    cylinder; a URDF object as the box of its extents about O, which holds its footprint and height),
    and the TableSpec's top as a box (axes along B). The online trial (poses read from the simulation)
    and its replay (the same poses, recorded) check against the same primitives."""
    from edgegrasp.frames import make_X

    placed = {
        o.name: ShapeAt.at("cylinder" if o.kind == "cylinder" else "box", _box_size(o), X_WO[o.name])
        for o in objects
        if o.name in X_WO
    }
    return placed, ShapeAt.at("box", table.box_size_m, X_WB @ make_X(np.eye(3), np.array(table.box_centre_B_m)))


TRAY_WALL_M = 0.005
Vec3 = tuple[float, float, float]


def tray_parts(size_m: Vec3, wall_m: float = TRAY_WALL_M) -> list[tuple[Vec3, Vec3]]:
    """An open tray of outer size (lx, ly, height) m as boxes: (centre, full size) of its floor and four
    walls (wall_m thick), in a frame at the middle of its bottom face, axes along its sides."""
    lx, ly, h = size_m
    parts = [((0.0, 0.0, wall_m / 2), (lx, ly, wall_m))]
    parts += [((sx * (lx - wall_m) / 2, 0.0, h / 2), (wall_m, ly, h)) for sx in (-1, 1)]
    parts += [((0.0, sy * (ly - wall_m) / 2, h / 2), (lx, wall_m, h)) for sy in (-1, 1)]
    return parts


MIN_SHAPE_M = 0.001  # detection_shape's smallest extent


def detection_shape(det: Detection, X_WB: np.ndarray, pad_m: float = 0.0) -> ShapeAt:
    """A detection as the planner's primitive in W: a round one as an upright cylinder of its larger
    horizontal size, any other (boxes; irregular shapes by their principal-axis extents, which hold
    their outline) as a box at its yaw; p_BO is its centre, grown by pad_m on every side (a negative
    pad shrinks it, each size to 1 mm at least: a collision shape needs a positive extent)."""
    from edgegrasp.frames import make_X, rot_z

    lx, ly, lz = (max(float(v) + 2 * pad_m, MIN_SHAPE_M) for v in det.size_m)
    X_W = X_WB @ make_X(rot_z(det.yaw_rad), np.asarray(det.p_BO_m, float))
    if det.round:
        d = max(lx, ly)
        return ShapeAt.at("cylinder", (d, d, lz), X_W)
    return ShapeAt.at("box", (lx, ly, lz), X_W)


class CollisionWorld(Protocol):
    """Clearance queries for one arm: where along a joint path it first comes too close to an obstacle."""

    step_rad: float  # the path is checked wherever some joint has moved this much since the last check

    def first_collision(self, q_path: np.ndarray, obstacles: Mapping[str, Obstacle]) -> tuple[int, str] | None:
        """(sample index, obstacle name) of the first sample of q_path (n, 6) rad closer than the world's
        margin to an obstacle (the first in the mapping's order there), or None when the path is clear."""
        ...

    def fingers_open(self, width_m: float) -> AbstractContextManager[None]:
        """Within the block, paths are checked with the gripper open width_m (m between the pads)."""
        ...


def check_indices(q_path: np.ndarray, step_rad: float) -> list[int]:
    """Indices of q_path (n, 6) about step_rad of path apart (path length measured as the sum of the
    largest joint step per sample), plus the last: a resolution in joint space, independent of the
    sampling rate."""
    moved = np.concatenate([[0.0], np.cumsum(np.max(np.abs(np.diff(q_path, axis=0)), axis=1))])
    marks = np.arange(0.0, moved[-1], step_rad)
    idx = np.unique(np.concatenate([np.searchsorted(moved, marks), [len(q_path) - 1]]))
    return [int(i) for i in idx]
