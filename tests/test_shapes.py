"""URDF objects (edgegrasp/meshes.py, sim/shapes.py) and the shapes suites: geometry against hand
computed shapes, scenario files naming any URDF, bad references refused, real PyBullet rest and
render, perception's footprint on irregular shapes nobody here designed."""

import json
import math

import numpy as np
import pytest

from edgegrasp.meshes import object_geometry, polygon_area, principal_axes, resolve_urdf
from edgegrasp.scenario import Scenario, load_scenario
from edgegrasp.suites import SHAPES_SPLIT, suite_scenario

BOX_URDF = """<robot name="b"><link name="l"><inertial><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0"
 iyy="1e-4" iyz="0" izz="1e-4"/></inertial><visual><origin xyz="0.01 0.005 0" rpy="0 0 0"/><geometry>
 <box size="0.04 0.02 0.03"/></geometry></visual><collision><origin xyz="0.01 0.005 0" rpy="0 0 0"/>
 <geometry><box size="0.04 0.02 0.03"/></geometry></collision></link></robot>"""

# an L of two unit-height blocks: [0, 4] x [0, 1] and [0, 1] x [1, 3] (cm): area 6, centroid (1.5, 1.0)
L_OBJ = "".join(f"v {x} {y} {z}\n" for x, y, z in [
    (0, 0, 0), (4, 0, 0), (4, 1, 0), (0, 1, 0), (0, 0, 1), (4, 0, 1), (4, 1, 1), (0, 1, 1),
    (0, 1, 0), (1, 1, 0), (1, 3, 0), (0, 3, 0), (0, 1, 1), (1, 1, 1), (1, 3, 1), (0, 3, 1),
]) + "".join(f"f {o + 1} {o + 2} {o + 3} {o + 4}\nf {o + 5} {o + 6} {o + 7} {o + 8}\n" for o in (0, 8))  # fmt: skip
L_URDF = """<robot name="l"><link name="l"><inertial><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0"
 iyy="1e-4" iyz="0" izz="1e-4"/></inertial><visual><geometry><mesh filename="l.obj" scale="0.01 0.01 0.01"/>
 </geometry></visual></link></robot>"""


def _write(tmp_path, name, text):  # type: ignore[no-untyped-def]
    p = tmp_path / name
    p.write_text(text)
    return p


def test_box_urdf_geometry_is_the_box_about_its_offset_centre(tmp_path):
    p = _write(tmp_path, "box.urdf", BOX_URDF)
    g = object_geometry(str(p), 1.0, (0.0, 0.0, 0.0))
    assert np.allclose(g.size_m, (0.04, 0.02, 0.03), atol=1e-12)
    assert np.allclose(g.X_OL[:3, 3], (-0.01, -0.005, 0.0), atol=2e-5)  # the raster's centroid, 0.25 mm cells
    assert polygon_area(g.footprint_O_m) == pytest.approx(0.04 * 0.02, rel=1e-9)
    turned = object_geometry(str(p), 2.0, (math.pi / 2, 0.0, 0.0))  # rolled onto its side, twice as big
    assert np.allclose(turned.size_m, (0.08, 0.06, 0.04), atol=1e-12)


def test_mesh_footprint_centroid_is_the_area_centroid_not_the_hull_centroid(tmp_path):
    _write(tmp_path, "l.obj", L_OBJ)
    p = _write(tmp_path, "l.urdf", L_URDF)
    g = object_geometry(str(p), 1.0, (0.0, 0.0, 0.0))
    c = -g.X_OL[:2, 3]  # O sits above the area centroid, in L's x, y
    assert np.allclose(c, (0.015, 0.010), atol=5e-5)  # its convex hull's centroid: (0.0167, 0.0122)
    assert g.size_m == pytest.approx((0.04, 0.03, 0.01))


def test_principal_axes_of_a_turned_rectangle():
    r = np.array([[-2, -0.5], [2, -0.5], [2, 0.5], [-2, 0.5]])
    for th in (0.0, 0.4, 2.0):
        R = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
        for poly in (r @ R.T + 3, (r @ R.T + 3)[::-1]):
            yaw, length, width = principal_axes(poly)
            assert yaw == pytest.approx(th % math.pi) and length == pytest.approx(4) and width == pytest.approx(1)


def test_bad_urdf_references_are_one_line_errors(tmp_path):
    with pytest.raises(ValueError, match=r"index 1000 out of range 0 \.\. 999"):
        resolve_urdf("random_urdfs/1000")
    with pytest.raises(ValueError, match="does not exist"):
        resolve_urdf(str(tmp_path / "nope.urdf"))
    with pytest.raises(ValueError, match="neither random_urdfs/N nor"):
        resolve_urdf("cube.stl")
    assert resolve_urdf("random_urdfs/7").name == "007.urdf"


def test_garbled_meshes_are_one_line_errors(tmp_path):
    _write(tmp_path, "l.obj", "v 0 0 zero\nf 1 2 3\n")
    p = _write(tmp_path, "l.urdf", L_URDF)
    with pytest.raises(ValueError, match="a vertex line is not three numbers"):
        object_geometry(str(p), 1.0, (0.0, 0.0, 0.0))
    _write(tmp_path, "l.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 two 3\n")
    with pytest.raises(ValueError, match="vertex indices are not integers"):
        object_geometry(str(p), 1.0, (0.0, 0.0, 0.0))
    _write(tmp_path, "g.urdf", "<robot><link name='l'>")
    with pytest.raises(ValueError, match="cannot be read"):
        object_geometry(str(tmp_path / "g.urdf"), 1.0, (0.0, 0.0, 0.0))


def _scenario_file(tmp_path, obj: dict):  # type: ignore[no-untyped-def]
    d = {"format": 4, "seed": 1, "objects": [obj]}
    return _write(tmp_path, "s.json", json.dumps(d))


def test_a_scenario_file_names_any_urdf_and_its_size_is_measured(tmp_path):
    box = _write(tmp_path, "box.urdf", BOX_URDF)
    obj = {"name": "mine", "kind": "urdf", "urdf": str(box), "scale": 1.5, "rgba": [0.2, 0.3, 0.9, 1.0],
           "xy_B_m": [0.25, -0.1], "yaw_rad": 0.3}  # fmt: skip
    sc = load_scenario(_scenario_file(tmp_path, obj))
    assert sc.objects[0].size_m == pytest.approx((0.06, 0.03, 0.045))
    assert Scenario.from_json_dict(json.loads(sc.to_json())) == sc  # what we write, we read
    with pytest.raises(ValueError, match="is not its mesh's"):
        load_scenario(_scenario_file(tmp_path, obj | {"size_m": [0.05, 0.05, 0.05]}))


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"urdf": "random_urdfs/1000"}, "random_urdfs index 1000 out of range"),
        ({"scale": -1.0}, "scale must be within"),
        ({"kind": "sphere"}, "kind must be box, cylinder or urdf"),
        ({"urdf": "nothing/here.urdf"}, "does not exist"),
    ],
)
def test_bad_urdf_objects_in_a_scenario_file_exit_2_with_one_line(tmp_path, capsys, change, message):
    from edgegrasp.cli import main

    obj = {"name": "o", "kind": "urdf", "urdf": "random_urdfs/3", "rgba": [1, 0, 0, 1], "xy_B_m": [0.25, -0.1],
           "yaw_rad": 0.0, "size_m": [0.05, 0.05, 0.05]} | change  # fmt: skip
    if change.get("kind") == "sphere":
        obj.pop("urdf")
    out = tmp_path / "r"
    assert main(["run", "--scenario", str(_scenario_file(tmp_path, obj)), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err
    assert not out.exists()


def test_the_shapes_split_is_fixed_and_the_held_back_part_is_never_drawn_for_tuning():
    tune, held = SHAPES_SPLIT["shapes_tune"], SHAPES_SPLIT["shapes"]
    assert tune[1] <= held[0]
    for seed in range(4):
        for name, (lo, hi) in (("shapes", held), ("shapes_tune", tune)):
            sc = suite_scenario(name, seed)
            assert 3 <= len(sc.objects) <= 5
            for o in sc.objects:
                assert o.kind == "urdf" and lo <= int(o.urdf.split("/")[1]) < hi
                assert 0.04 - 1e-9 <= max(o.size_m[:2]) <= 0.08 + 1e-9 and 0.015 <= o.size_m[2] <= 0.09 + 1e-9


def test_a_rested_shape_stays_where_the_scenario_puts_it_in_pybullet():
    import pybullet as pb

    from edgegrasp.sim.cell import Cell

    sc = suite_scenario("shapes", 5)
    with Cell(sc) as cell:
        cell.set_objects(sc.objects)
        before = cell.object_poses_W()
        for o in sc.objects:
            assert np.allclose(before[o.name], cell.object_pose_W(o), atol=1e-9)
        pb.setGravity(0, 0, -9.81, physicsClientId=cell.client)
        for _ in range(240):
            pb.stepSimulation(physicsClientId=cell.client)
        after = cell.object_poses_W()
    for o in sc.objects:  # at rest by construction: it neither sinks nor tips
        assert np.linalg.norm(after[o.name][:3, 3] - before[o.name][:3, 3]) < 0.003, o.name
        assert after[o.name][2, 2] > math.cos(math.radians(5)), o.name


def test_perception_reports_an_irregular_shape_by_its_footprint():
    """Real render of held-back shapes (the truth camera and X_BC: perception alone): most are found
    within 1 cm, the irregular ones carry their outline polygon in B around the true centre."""
    from edgegrasp.camera.calibration import CameraIntrinsics
    from edgegrasp.stages.evaluate import evaluate_suite

    sc = suite_scenario("shapes", 0)
    cam = sc.camera
    intr = CameraIntrinsics(cam.K, np.array(cam.dist), cam.size_px)
    rows, scenes = evaluate_suite(sc, intr, sc.X_BC, "shapes", range(3))
    found = [r for r in rows if r["found"]]
    assert len(found) >= 0.7 * len(rows), [(r["object"], r["found"]) for r in rows]
    assert np.median([r["err_m"] for r in found]) < 0.006
    assert sum(s["false_positives"] for s in scenes) <= 2


def test_a_small_shape_without_a_flat_top_is_found_when_nothing_was_cut_from_its_blob():
    """Tuning scenes 0 and 1 hold a shape whose top is curved (no flat or sloped patch): found as a
    whole blob (SegmentConfig.whole_blob_max_rest), lost with the rule off, and no phantom either way."""
    from dataclasses import replace

    from edgegrasp.camera.calibration import CameraIntrinsics
    from edgegrasp.perception.segment import SegmentConfig
    from edgegrasp.stages.evaluate import evaluate_suite

    sc = suite_scenario("shapes_tune", 0)
    intr = CameraIntrinsics(sc.camera.K, np.array(sc.camera.dist), sc.camera.size_px)
    found = {}
    for rest in (0.15, 0.0):
        rows, scenes = evaluate_suite(sc, intr, sc.X_BC, "shapes_tune", [0, 1], replace(SegmentConfig(),
                                      whole_blob_max_rest=rest))  # fmt: skip
        found[rest] = {r["object"] for r in rows if r["found"]}
        assert sum(s["false_positives"] for s in scenes) == 0
    assert len(found[0.15]) == 6, found
    assert found[0.0] < found[0.15], found


def test_one_shape_s_top_faces_of_one_colour_are_one_object():
    """Tuning scenes 3, 5, 18 and 39 each hold a shape with two or three flat top faces at different
    levels, one colour: the watershed between top faces (perception/segment.py, _split_by_tops) cut it
    into pieces, each a phantom detection beside the shape's. Ragged faces of one colour now stay one
    object (SegmentConfig.same_colour_split_regular): no phantom, every shape found; with the rule off
    (0.0) the phantoms come back."""
    from dataclasses import replace

    from edgegrasp.camera.calibration import CameraIntrinsics
    from edgegrasp.perception.segment import SegmentConfig
    from edgegrasp.stages.evaluate import evaluate_suite

    sc = suite_scenario("shapes_tune", 0)
    intr = CameraIntrinsics(sc.camera.K, np.array(sc.camera.dist), sc.camera.size_px)
    phantoms = {}
    for regular in (0.7, 0.0):
        cfg = replace(SegmentConfig(), same_colour_split_regular=regular)
        rows, scenes = evaluate_suite(sc, intr, sc.X_BC, "shapes_tune", [3, 5, 18, 39], cfg)
        phantoms[regular] = sum(s["false_positives"] for s in scenes)
        if regular:
            assert all(r["found"] for r in rows), [r["object"] for r in rows if not r["found"]]
    assert phantoms[0.7] == 0 and phantoms[0.0] >= 3, phantoms
