"""Scene suites: seeded presets of hard worlds, each a Scenario factory (tests, benchmarks, the CLI's
``--suite``, the grasp flow's ``suite``).

A suite's scenario records its name (Scenario.suite) and uses the active-stereo sensor (sim/sensor.py);
scene s of a run (0: the scenario's own objects, 1 + k: trial k) is drawn from streams.SUITE_PLACEMENT,
so a trial's objects and light depend on the seed, the suite and the trial alone.

- easy: today's placements (3-6 cm boxes and cylinders, 2 cm apart, where the grasp family reaches).
- clutter: 6-10 objects of 2-8 cm, random yaw, about a third pushed against another (0.5-2 mm gaps).
- shapes: 3-5 of pybullet_data's random_urdfs (procedurally generated shapes nobody here designed), each
  at rest where PyBullet's physics laid it (sim/shapes.py), scaled so its footprint's longer side is
  4-8 cm (1.5-9 cm tall), 2 cm apart: the held-back part (shapes 500-999, reported, never tuned on); ``shapes_tune``
  draws from shapes 0-499 (tune on these).
- dark: light x0.1-x0.3 and dark materials (black, navy, dark brown).
- reflective: glossy and metallic materials (gloss 0.6-1.0) under a bright key light.
- edge: objects near and beyond the arm's reach and the camera's view, some partly out of the image.
- large: objects wider than the gripper's stroke (single-arm grasping must refuse them).
Footprints never overlap (boxes as rotated rectangles, cylinders as 16-gons, a separating-axis test).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import replace

import numpy as np

from edgegrasp import streams
from edgegrasp.arm.spec import default_arm
from edgegrasp.scenario import SUITE_NAMES, Lighting, ObjectSpec, Scenario, SensorSpec, TableSpec
from edgegrasp.scenes import PALETTE, grasp_reachable, place_objects

__all__ = ["SUITES", "footprint_xy", "footprints_overlap", "partly_visible", "suite_scenario", "suite_scene"]

SUITES = SUITE_NAMES
RGBA = tuple[float, float, float, float]
DARK: dict[str, RGBA] = {
    "black": (0.04, 0.04, 0.05, 1.0), "navy": (0.06, 0.08, 0.24, 1.0), "dark_brown": (0.24, 0.14, 0.08, 1.0),
}  # fmt: skip
METAL: dict[str, RGBA] = {
    "silver": (0.78, 0.78, 0.80, 1.0), "gold": (0.83, 0.69, 0.30, 1.0), "copper": (0.72, 0.45, 0.30, 1.0),
    "chrome": (0.62, 0.64, 0.68, 1.0),
}  # fmt: skip
TABLE_MARGIN_M = 0.01  # every footprint keeps this far inside the table top (except the edge suite's)


def footprint_xy(o: ObjectSpec, n_circle: int = 16) -> np.ndarray:
    """(k, 2) convex polygon of an object's footprint in B (m), counter-clockwise (a URDF object's: the
    convex hull of its vertical projection)."""
    if o.kind == "urdf":
        local = o.geometry().footprint_O_m
    elif o.kind == "cylinder":
        a = np.linspace(0, 2 * math.pi, n_circle, endpoint=False)
        local = 0.5 * o.size_m[0] * np.stack([np.cos(a), np.sin(a)], axis=1) / math.cos(math.pi / n_circle)
    else:
        hx, hy = o.size_m[0] / 2, o.size_m[1] / 2
        local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
    c, s = math.cos(o.yaw_rad), math.sin(o.yaw_rad)
    return local @ np.array([[c, s], [-s, c]]) + np.array(o.xy_B_m)


def footprints_overlap(a: np.ndarray, b: np.ndarray, gap_m: float = 0.0) -> bool:
    """Whether two convex polygons come closer than gap_m (separating-axis test on their edge normals)."""
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=0) - poly
        normals = np.stack([edges[:, 1], -edges[:, 0]], axis=1)
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        pa, pb = a @ normals.T, b @ normals.T
        if np.any((pa.max(axis=0) + gap_m < pb.min(axis=0)) | (pb.max(axis=0) + gap_m < pa.min(axis=0))):
            return False
    return True


def partly_visible(sc: Scenario, o: ObjectSpec) -> bool:
    """Whether the object's top face projects partly outside the image (the true camera and lens)."""
    from edgegrasp.frames import inv_X
    from edgegrasp.sim.camera import project

    fp = footprint_xy(o)
    top = np.column_stack([fp, np.full(len(fp), sc.table.top_z_B_m + o.size_m[2])])
    cam = sc.camera
    uv = project(cam.K, np.array(cam.dist), inv_X(sc.X_BC), top)
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < cam.width_px) & (uv[:, 1] >= 0) & (uv[:, 1] < cam.height_px)
    return bool(inside.any() and not inside.all())


def _on_table(o: ObjectSpec, table: TableSpec, margin_m: float = TABLE_MARGIN_M) -> bool:
    fp = footprint_xy(o)
    lo = np.array(table.centre_xy_B_m) - np.array(table.size_xy_m) / 2 + margin_m
    hi = np.array(table.centre_xy_B_m) + np.array(table.size_xy_m) / 2 - margin_m
    return bool(np.all(fp >= lo) and np.all(fp <= hi))


def _free(o: ObjectSpec, placed: list[ObjectSpec], gap_m: float) -> bool:
    fp = footprint_xy(o)
    return not any(footprints_overlap(fp, footprint_xy(p), gap_m) for p in placed)


def _push_against(o: ObjectSpec, other: ObjectSpec, direction_rad: float, gap_m: float,
                  placed: list[ObjectSpec]) -> ObjectSpec | None:  # fmt: skip
    """o moved along direction from other's centre to gap_m of contact with it (bisection), or None
    when that place collides with another object."""
    u = np.array([math.cos(direction_rad), math.sin(direction_rad)])
    c = np.array(other.xy_B_m)
    near, far = 0.0, 0.5 * (math.hypot(*o.size_m[:2]) + math.hypot(*other.size_m[:2])) + gap_m + 0.01
    fo = footprint_xy(other)
    for _ in range(30):
        mid = 0.5 * (near + far)
        if footprints_overlap(footprint_xy(replace(o, xy_B_m=tuple(c + mid * u))), fo, gap_m):
            near = mid
        else:
            far = mid
    moved = replace(o, xy_B_m=(float(c[0] + far * u[0]), float(c[1] + far * u[1])))
    return moved if _free(moved, [p for p in placed if p is not other], 0.0) else None


def _draw(rng: np.random.Generator, i: int, side_m: tuple[float, float], colours: Mapping[str, RGBA],
          xy: tuple[float, float], gloss: tuple[float, float] = (0.0, 0.0)) -> ObjectSpec:  # fmt: skip
    kind = "box" if rng.random() < 0.6 else "cylinder"
    if kind == "box":
        size = (rng.uniform(*side_m), rng.uniform(*side_m), rng.uniform(*side_m))
    else:
        d = rng.uniform(*side_m)
        size = (d, d, rng.uniform(*side_m))
    names = list(colours)
    colour = names[int(rng.integers(len(names)))]
    return ObjectSpec(f"{colour}_{kind}_{i}", kind, size, colours[colour], xy, float(rng.uniform(0, math.pi)),
                      float(rng.uniform(*gloss)))  # fmt: skip


def _clutter(rng: np.random.Generator, table: TableSpec) -> tuple[ObjectSpec, ...]:
    n = int(rng.integers(6, 11))
    placed: list[ObjectSpec] = []
    tries = 0
    while len(placed) < n and tries < 4000:
        tries += 1
        o = _draw(rng, len(placed), (0.02, 0.08), PALETTE, (rng.uniform(0.16, 0.40), rng.uniform(-0.32, 0.12)))
        if placed and rng.random() < 0.35:  # pushed against a neighbour
            pushed = _push_against(o, placed[int(rng.integers(len(placed)))], float(rng.uniform(0, 2 * math.pi)),
                                   float(rng.uniform(0.0005, 0.002)), placed)  # fmt: skip
            if pushed is None:
                continue
            o = pushed
        if _on_table(o, table) and _free(o, placed, 0.0):
            placed.append(o)
    return tuple(placed)


def _apart(rng: np.random.Generator, table: TableSpec, n: int, side_m: tuple[float, float],
           colours: Mapping[str, RGBA], gloss: tuple[float, float] = (0.0, 0.0),
           region: tuple[float, float, float, float] = (0.15, 0.35, -0.30, 0.10),
           margin_m: float = TABLE_MARGIN_M) -> tuple[ObjectSpec, ...]:  # fmt: skip
    """n objects 2 cm apart, uniform in region (x0, x1, y0, y1) of B."""
    placed: list[ObjectSpec] = []
    for _ in range(4000):
        if len(placed) == n:
            break
        xy = (rng.uniform(region[0], region[1]), rng.uniform(region[2], region[3]))
        o = _draw(rng, len(placed), side_m, colours, xy, gloss)
        if _on_table(o, table, margin_m) and _free(o, placed, 0.02):
            placed.append(o)
    return tuple(placed)


SHAPES_SPLIT = {"shapes_tune": (0, 500), "shapes": (500, 1000)}  # random_urdfs index ranges


def _shape(rng: np.random.Generator, i: int, split: tuple[int, int], xy: tuple[float, float]) -> ObjectSpec:
    """A random_urdfs shape of the split, at rest (sim/shapes.py), scaled so its footprint's longer side
    is 4-8 cm, standing 1.5-9 cm tall (a shape too flat for that is drawn again), a palette colour, a
    random yaw."""
    from edgegrasp.meshes import object_geometry
    from edgegrasp.sim.shapes import rest_rpy

    while True:
        index = int(rng.integers(*split))
        drop = (float(rng.uniform(-math.pi, math.pi)), float(rng.uniform(-math.pi / 2, math.pi / 2)), 0.0)
        ref = f"random_urdfs/{index}"
        rest = rest_rpy(ref, drop)
        unit = object_geometry(ref, 1.0, rest).size_m
        scale = min(float(rng.uniform(0.04, 0.08)) / max(unit[:2]), 0.09 / unit[2])
        if scale * unit[2] >= 0.015:
            break
    names = list(PALETTE)
    colour = names[int(rng.integers(len(names)))]
    size = object_geometry(ref, scale, rest).size_m
    yaw = float(rng.uniform(0, 2 * math.pi))
    return ObjectSpec(f"{colour}_shape{index:03d}_{i}", "urdf", size, PALETTE[colour], xy, yaw, urdf=ref,
                      scale=scale, rest_rpy_rad=rest)  # fmt: skip


def _shapes(rng: np.random.Generator, table: TableSpec, split: tuple[int, int]) -> tuple[ObjectSpec, ...]:
    n = int(rng.integers(3, 6))
    placed: list[ObjectSpec] = []
    for _ in range(400):
        if len(placed) == n:
            break
        o = _shape(rng, len(placed), split, (rng.uniform(0.15, 0.35), rng.uniform(-0.30, 0.10)))
        if _on_table(o, table) and _free(o, placed, 0.02):
            placed.append(o)
    return tuple(placed)


def suite_scene(sc: Scenario, scene: int, n_objects: int = 3) -> Scenario:
    """The scenario with scene ``scene``'s objects (and light, for dark) of its suite (sc.suite)."""
    name = sc.suite
    if name not in SUITES:
        raise ValueError(f"unknown suite {name!r}; expected one of {', '.join(SUITES)}")
    rng = streams.SUITE_PLACEMENT.rng(sc.seed, scene)
    table = sc.table
    if name == "easy":
        return replace(sc, objects=place_objects(sc.seed, scene, n_objects, table, grasp_reachable()))
    if name == "clutter":
        return replace(sc, objects=_clutter(rng, table))
    if name in SHAPES_SPLIT:
        return replace(sc, objects=_shapes(rng, table, SHAPES_SPLIT[name]))
    if name == "dark":
        light = replace(sc.lighting, intensity=float(rng.uniform(0.1, 0.3)))
        return replace(sc, lighting=light, objects=_apart(rng, table, n_objects, (0.03, 0.06), DARK))
    if name == "reflective":
        return replace(sc, objects=_apart(rng, table, n_objects, (0.03, 0.06), METAL, gloss=(0.6, 1.0)))
    if name == "large":
        stroke = default_arm("right").gripper.stroke_m
        wide = (stroke + 0.01, stroke + 0.06)
        objs = _apart(rng, table, max(1, n_objects - 1), wide, PALETTE, region=(0.18, 0.40, -0.30, 0.10))
        return replace(sc, objects=tuple(replace(o, size_m=(*o.size_m[:2], min(o.size_m[2], 0.06))) for o in objs))
    # edge: the table's rim outside the easy region (beyond the arm's reach, past the camera's view);
    # a footprint may overhang the table by 1 cm (its centre stays on it)
    rim: list[ObjectSpec] = []
    for _ in range(4000):
        if len(rim) == n_objects:
            break
        lo = np.array(table.centre_xy_B_m) - np.array(table.size_xy_m) / 2
        xy = rng.uniform(lo, lo + np.array(table.size_xy_m))
        if 0.15 <= xy[0] <= 0.35 and -0.30 <= xy[1] <= 0.10:
            continue
        o = _draw(rng, len(rim), (0.03, 0.06), PALETTE, (float(xy[0]), float(xy[1])))
        if _on_table(o, table, -0.01) and _free(o, rim, 0.02):
            rim.append(o)
    return replace(sc, objects=tuple(rim))


def suite_scenario(name: str, seed: int, n_objects: int = 3) -> Scenario:
    """The run's scenario of suite ``name`` (scene 0's objects), validated; ValueError naming an
    unknown suite."""
    if name not in SUITES:
        raise ValueError(f"unknown suite {name!r}; expected one of {', '.join(SUITES)}")
    light = Lighting()
    if name == "dark":
        light = replace(light, intensity=0.2)
    if name == "reflective":
        light = replace(light, intensity=1.5, diffuse=0.55, specular=0.4)
    base = Scenario(seed=seed, suite=name, lighting=light, sensor=SensorSpec(model="active_stereo"))
    return suite_scene(base, 0, n_objects).validate()
