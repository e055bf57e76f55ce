"""The contour pipeline on simulated scene frames, through the estimated intrinsics and hand-eye."""

import math

import numpy as np
import pytest

from edgegrasp.frames import inv_X
from edgegrasp.perception.pose import locate
from edgegrasp.perception.segment import segment
from edgegrasp.recording.mcap_io import read_messages
from edgegrasp.stages.handeye import handeye_run


@pytest.fixture(scope="module")
def scene(sim_run):
    run, sc = sim_run["run"], sim_run["scenario"]
    rep, _ = handeye_run(str(run.root))  # the estimated X_BC, not the truth
    frames: dict[int, dict] = {}
    for topic, _, t, msg in read_messages(
        run.path("capture.mcap"), ["/camera/image", "/camera/depth", "/capture/frame"]
    ):
        frames.setdefault(t, {})[topic] = msg
    scenes = [f for f in frames.values() if f["/capture/frame"]["kind"] == "scene"]
    W, H = sc.camera.size_px
    out = []
    for f in scenes:
        rgb = np.frombuffer(f["/camera/image"].data, np.uint8).reshape(H, W, 3)
        depth = np.frombuffer(f["/camera/depth"].data, "<f4").reshape(H, W)
        truth = [(o, (inv_X(sc.X_WB) @ np.array(o["X_WO"]))[:3, 3]) for o in f["/capture/frame"]["objects"]]
        out.append((rgb, depth, truth))
    return out, sim_run["intrinsics"], rep.X_MC


def test_every_object_found_within_millimetres(scene):
    frames, intr, X_BC = scene
    for rgb, depth, truth in frames:
        dets = locate(segment(rgb, depth, intr), intr, X_BC)
        assert len(dets) == len(truth), [d.p_BO_m for d in dets]
        for obj, p_B in truth:
            err = min(np.linalg.norm(d.p_BO_m - p_B) for d in dets)
            assert err < 0.004, (obj["name"], err)  # measured ~1 mm, through estimated calibration
            best = min(dets, key=lambda d, p=p_B: np.linalg.norm(d.p_BO_m - p))
            assert best.round == (obj["kind"] == "cylinder")
            assert abs(best.size_m[2] - obj["size_m"][2]) < 0.004
            if obj["kind"] == "box":
                yaw_true = math.atan2(np.array(obj["X_WO"])[1][0], np.array(obj["X_WO"])[0][0])
                d = (best.yaw_rad - yaw_true) % (math.pi / 2)
                assert min(d, math.pi / 2 - d) < math.radians(3)


def test_empty_table_reports_nothing(sim_run):
    from dataclasses import replace

    from edgegrasp.sim.cell import Cell, add_noise

    sc = replace(sim_run["scenario"], objects=())
    with Cell(sc) as cell:
        f = add_noise(cell.render(), sc, np.random.default_rng(0))
    assert locate(segment(f.rgb, f.depth_m, sim_run["intrinsics"]), sim_run["intrinsics"], sc.X_BC) == []


def test_bad_frames_are_clear_errors(sim_run):
    intr = sim_run["intrinsics"]
    with pytest.raises(ValueError, match="colour image"):
        segment(np.zeros((10, 10, 3), np.uint8), np.ones((480, 640), np.float32), intr)
    with pytest.raises(ValueError, match="depth image"):
        segment(np.zeros((480, 640, 3), np.uint8), np.ones((480, 640), np.int32), intr)
    with pytest.raises(ValueError, match="mostly missing"):
        segment(np.zeros((480, 640, 3), np.uint8), np.full((480, 640), np.nan, np.float32), intr)


def test_object_sizes_follow_the_pixel_size_so_a_sharper_camera_finds_the_same_objects():
    """The same scene of two objects wider than the stroke, through the default camera and one with
    twice the resolution (fx 1200, 1280 x 960): both find both within 5 mm (at_pixel_scale). With
    the sizes left in the default camera's pixels (reference_mm_per_px 0) the sharp camera's objects
    exceed max_area_px and are lost: what happened on a real 1280 x 720 RealSense frame."""
    from dataclasses import replace

    from edgegrasp import streams
    from edgegrasp.camera.calibration import CameraIntrinsics
    from edgegrasp.perception.segment import SegmentConfig, table_model
    from edgegrasp.sim.cell import Cell, add_noise
    from edgegrasp.suites import suite_scenario, suite_scene

    base = suite_scenario("large", 0)
    c = base.camera
    sharp = replace(base, camera=replace(c, width_px=1280, height_px=960, fx_px=2 * c.fx_px, fy_px=2 * c.fy_px,
                                         cx_px=2 * c.cx_px + 0.5, cy_px=2 * c.cy_px + 0.5))  # fmt: skip
    found = {}
    for name, sc in (("default", base), ("sharp", sharp)):
        intr = CameraIntrinsics(sc.camera.K, np.array(sc.camera.dist), sc.camera.size_px)
        with Cell(replace(sc, objects=())) as cell:
            empty = add_noise(cell.render(), sc, np.random.default_rng(1))
            table = table_model(empty.rgb, empty.depth_m, intr)
            scene = suite_scene(sc, streams.evaluation_scene(0))
            cell.set_objects(scene.objects)
            cell.set_lighting(scene.lighting)
            frame = add_noise(cell.render(), scene, np.random.default_rng(2))
        for ref in (SegmentConfig().reference_mm_per_px, 0.0):
            dets = locate(segment(frame.rgb, frame.depth_m, intr, table, SegmentConfig(reference_mm_per_px=ref)),
                          intr, sc.X_BC)  # fmt: skip
            found[name, ref > 0] = sum(
                any(np.hypot(*(d.p_BO_m[:2] - np.array(o.xy_B_m))) < 0.005 for d in dets) for o in scene.objects
            )
    n = len(scene.objects)
    assert n == 2 and found["default", True] == found["default", False] == found["sharp", True] == n, found
    assert found["sharp", False] == 0, found


def test_an_object_partly_behind_a_nearer_one_is_flagged_and_one_beside_it_is_not():
    """A 4 cm cube with a 10 cm wall between it and the camera, shifted sideways: 59 % of the cube in
    view -> found and flagged 'partly hidden' (its centre comes from what is seen); the wall 6 cm aside
    (the cube all in view) or no wall -> not flagged."""
    import dataclasses

    from edgegrasp.camera.calibration import CameraIntrinsics
    from edgegrasp.perception.segment import table_model
    from edgegrasp.scenario import ObjectSpec, Scenario
    from edgegrasp.sim.cell import Cell, add_noise

    base = Scenario().validate()
    intr = CameraIntrinsics(base.camera.K, np.array(base.camera.dist), base.camera.size_px)
    xy = np.array([0.25, -0.10])
    u = (base.X_BC[:2, 3] - xy) / np.linalg.norm(base.X_BC[:2, 3] - xy)  # towards the camera, in the table
    cube = ObjectSpec("cube", "box", (0.04, 0.04, 0.04), (0.8, 0.2, 0.2, 1.0), tuple(xy), 0.0)
    flags = {}
    with Cell(dataclasses.replace(base, objects=())) as cell:
        empty = add_noise(cell.render(), base, np.random.default_rng(0))
        table = table_model(empty.rgb, empty.depth_m, intr)
        for name, aside_m in (("behind", 0.04), ("beside", 0.06), ("alone", None)):
            objects = (cube,)
            if aside_m is not None:
                wall_xy = xy + 0.055 * u + aside_m * np.array([-u[1], u[0]])
                objects += (ObjectSpec("wall", "box", (0.03, 0.08, 0.10), (0.2, 0.2, 0.8, 1.0), tuple(wall_xy),
                                       float(np.arctan2(u[1], u[0]))),)  # fmt: skip
            cell.set_objects(objects)
            frame = add_noise(cell.render(), cell.scenario, np.random.default_rng(1))
            dets = locate(segment(frame.rgb, frame.depth_m, intr, table), intr, base.X_BC)
            near = [d for d in dets if np.hypot(*(d.p_BO_m[:2] - xy)) < 0.02]
            assert len(near) == 1, (name, len(near))
            flags[name] = near[0].flags
    assert any("partly hidden" in f for f in flags["behind"]), flags
    assert flags["beside"] == () and flags["alone"] == (), flags


def test_a_wide_box_s_centre_does_not_lean_towards_the_camera():
    """The large suite's boxes (wider than the stroke) through the true camera model: the top face's area
    centroid lands within 2 mm of the truth on 4 scenes (median under 1.6 mm), where the plain mean of
    its pixels (area_weighted_centre False, as before) leaned ~3 mm or more towards the camera (+x_B here):
    the pixels are denser on the face's near side. The calibration's std widens position_std_m."""
    from dataclasses import replace

    from edgegrasp import streams
    from edgegrasp.camera.calibration import CameraIntrinsics
    from edgegrasp.perception.segment import SegmentConfig, table_model
    from edgegrasp.sim.cell import Cell, add_noise
    from edgegrasp.suites import suite_scenario, suite_scene

    sc = suite_scenario("large", 0)
    intr = CameraIntrinsics(sc.camera.K, np.array(sc.camera.dist), sc.camera.size_px)
    err = {True: [], False: []}
    with Cell(replace(sc, objects=())) as cell:
        empty = add_noise(cell.render(), sc, np.random.default_rng(1))
        table = table_model(empty.rgb, empty.depth_m, intr)
        for k in range(4):
            scene = suite_scene(sc, streams.evaluation_scene(k))
            cell.set_objects(scene.objects)
            frame = add_noise(cell.render(), scene, np.random.default_rng(2 + k))
            for weighted in (True, False):
                cfg = SegmentConfig(area_weighted_centre=weighted)
                dets = locate(segment(frame.rgb, frame.depth_m, intr, table, cfg), intr, sc.X_BC, cfg=cfg)
                for o in scene.objects:
                    d = min(dets, key=lambda d: float(np.hypot(*(d.p_BO_m[:2] - np.array(o.xy_B_m)))))
                    err[weighted].append(d.p_BO_m[:2] - np.array(o.xy_B_m))
            plain = locate(segment(frame.rgb, frame.depth_m, intr, table), intr, sc.X_BC)
            wide = locate(segment(frame.rgb, frame.depth_m, intr, table), intr, sc.X_BC, X_BC_std=(0.002, 0.002))
            assert all(w.position_std_m > max(p.position_std_m, 0.002) for p, w in zip(plain, wide, strict=True))
    new, old = np.array(err[True]) * 1e3, np.array(err[False]) * 1e3
    assert np.all(np.hypot(new[:, 0], new[:, 1]) < 2.0) and np.median(np.hypot(new[:, 0], new[:, 1])) < 1.6, new
    assert np.median(old[:, 0]) > 2.5 and np.median(old[:, 0]) > np.median(new[:, 0]) + 1.5, old


def test_a_box_s_length_and_width_are_its_own_under_depth_noise():
    """The easy suite's boxes (6 scenes) through the true camera model, with the suite's depth noise: their
    length and width within 1.5 mm of the truth (median; +1.2 measured) and 3.5 mm each (3.1); without the
    3 x 3 opening of the top face (face_open False, as before) single side-face pixels that noise lets into
    the top band lie beyond the edge and the hull takes them (+2.1 mm median); the raw render (no noise)
    has no such bias (+0.1 mm)."""
    from dataclasses import replace

    from edgegrasp import streams
    from edgegrasp.camera.calibration import CameraIntrinsics
    from edgegrasp.perception.segment import SegmentConfig, table_model
    from edgegrasp.sim.cell import Cell, add_noise
    from edgegrasp.suites import suite_scenario, suite_scene

    sc = suite_scenario("easy", 0)
    intr = CameraIntrinsics(sc.camera.K, np.array(sc.camera.dist), sc.camera.size_px)
    err: dict[tuple[bool, bool], list[float]] = {}
    with Cell(replace(sc, objects=())) as cell:
        empty_raw = cell.render()
        empty = add_noise(empty_raw, sc, np.random.default_rng(1))
        tables = {
            True: table_model(empty.rgb, empty.depth_m, intr),
            False: table_model(empty_raw.rgb, empty_raw.depth_m, intr),
        }
        for k in range(6):
            scene = suite_scene(sc, streams.evaluation_scene(k))
            cell.set_objects(scene.objects)
            raw = cell.render()
            noisy = add_noise(raw, scene, np.random.default_rng(2 + k))
            for with_noise, frame in ((True, noisy), (False, raw)):
                table = tables[with_noise]
                for opened in (True, False):
                    cfg = SegmentConfig(face_open=opened)
                    dets = locate(segment(frame.rgb, frame.depth_m, intr, table, cfg), intr, sc.X_BC, cfg=cfg)
                    for o in scene.objects:
                        if o.kind != "box":
                            continue
                        d = min(dets, key=lambda d: float(np.hypot(*(d.p_BO_m[:2] - np.array(o.xy_B_m)))))
                        got, true = sorted(d.size_m[:2]), sorted(o.size_m[:2])
                        mm = [1e3 * (g - t) for g, t in zip(got, true, strict=True)]
                        err.setdefault((with_noise, opened), []).extend(mm)
    now, before, clean = (np.array(err[key]) for key in ((True, True), (True, False), (False, True)))
    assert abs(np.median(now)) < 1.5 and np.all(np.abs(now) < 3.5), now
    assert np.median(before) > np.median(now) + 0.4, (np.median(before), np.median(now))
    assert abs(np.median(clean)) < 0.5, clean


def test_an_open_container_is_found_by_its_rim_around_its_floor():
    """A small open container (an 8 x 6 cm tray 4 cm high, 3 mm walls and floor: a cup's or a bowl's
    case) seen from above: its floor stands below the fine threshold, a hole in mask A inside the raised
    rim. The hole ringed by a rim of its own colour, as high all around, is the container's: its floor
    and walls are one region (the cut along its inner walls once left a real cup's rim a sliver, dropped:
    GraspNet's example frame), found and centred within 4 mm. The table seen through a gap between the
    default scene's objects is no container."""
    from dataclasses import replace

    from edgegrasp.camera.calibration import CameraIntrinsics
    from edgegrasp.frames import make_X, rot_z
    from edgegrasp.perception.segment import table_model
    from edgegrasp.planning.carry import CarryObject
    from edgegrasp.scenes import default_scenario
    from edgegrasp.sim.cell import Cell, add_noise

    base = default_scenario(0, 3)
    sc = replace(base, objects=())
    intr = CameraIntrinsics(sc.camera.K, np.array(sc.camera.dist), sc.camera.size_px)
    cup = CarryObject("tray", (0.06, 0.08, 0.04), wall_m=0.003, handle_out_m=0.0)
    p_B = np.array([0.30, -0.10, sc.table.top_z_B_m + 0.02])
    with Cell(sc) as cell:
        empty = add_noise(cell.render(), sc, np.random.default_rng(1))
        table = table_model(empty.rgb, empty.depth_m, intr)
        cell.add_carry_object("cup", cup, sc.X_WB @ make_X(rot_z(0.4), p_B), rgba=(0.2, 0.5, 0.9, 1.0))
        frame = add_noise(cell.render(), sc, np.random.default_rng(2))
    with Cell(base) as cell:
        others = add_noise(cell.render(), base, np.random.default_rng(3))
    seg = segment(frame.rgb, frame.depth_m, intr, table, debug=True)
    floor_B = np.array([*p_B[:2], sc.table.top_z_B_m + 0.003])  # the floor's centre, in view past the near wall
    p_C = inv_X(sc.X_BC) @ np.array([*floor_B, 1.0])
    u, v = (intr.K @ (p_C[:3] / p_C[2]))[:2]
    assert seg.debug["4_containers"][round(v), round(u)] == 255
    dets = [d for d in locate(seg, intr, sc.X_BC) if np.hypot(*(d.p_BO_m[:2] - p_B[:2])) < 0.02]
    assert len(dets) == 1 and np.hypot(*(dets[0].p_BO_m[:2] - p_B[:2])) < 0.004
    assert not segment(others.rgb, others.depth_m, intr, table, debug=True).debug["4_containers"].any()


YELLOW = (0.85, 0.75, 0.1, 1.0)


def _seen(specs):  # type: ignore[no-untyped-def]
    """A frame of the default cell holding these (name, kind, size_m, xy_B_m) yellow objects, yaw 0, with
    the table model of its empty frame: (objects, a locate(cfg) -> detections function)."""
    from dataclasses import replace

    from edgegrasp.camera.calibration import CameraIntrinsics
    from edgegrasp.perception.segment import table_model
    from edgegrasp.scenario import ObjectSpec
    from edgegrasp.scenes import default_scenario
    from edgegrasp.sim.cell import Cell, add_noise

    base = default_scenario(0, 3)
    objects = tuple(ObjectSpec(name, kind, size, YELLOW, xy, 0.0) for name, kind, size, xy in specs)
    empty_sc, sc = replace(base, objects=()), replace(base, objects=objects)
    intr = CameraIntrinsics(sc.camera.K, np.array(sc.camera.dist), sc.camera.size_px)
    with Cell(empty_sc) as cell:
        empty = add_noise(cell.render(), empty_sc, np.random.default_rng(1))
    table = table_model(empty.rgb, empty.depth_m, intr)
    with Cell(sc) as cell:
        frame = add_noise(cell.render(), sc, np.random.default_rng(2))
    return objects, lambda cfg: locate(segment(frame.rgb, frame.depth_m, intr, table, cfg), intr, sc.X_BC, cfg=cfg)


def _nearest(dets, o):  # type: ignore[no-untyped-def]
    return min(dets, key=lambda d: float(np.hypot(*(d.p_BO_m[:2] - np.array(o.xy_B_m)))))


def test_touching_objects_of_one_colour_and_height_are_told_apart():
    """Two yellow boxes side by side 1 mm apart and 1 mm different in height, and a yellow cylinder
    against a yellow box's end (48 and 50 mm high): no depth step nor hue edge between them, so one top
    face spans each pair (the clear task's clutter scenes 58 and 98 planned a grasp on such a pair and
    brushed the neighbour). The shadowed gap's dark crease cuts the boxes, the neck cuts the cylinder
    from the box: four detections, each within 4 mm of its object; with both cuts off, two."""
    from dataclasses import replace

    from edgegrasp.perception.segment import SegmentConfig

    objects, seen = _seen([
        ("box_a", "box", (0.05, 0.030, 0.040), (0.32, -0.160)),
        ("box_b", "box", (0.05, 0.036, 0.041), (0.32, -0.126)),
        ("cylinder", "cylinder", (0.038, 0.038, 0.048), (0.24, 0.03)),
        ("box_c", "box", (0.06, 0.020, 0.050), (0.29, 0.03)),
    ])  # fmt: skip
    cfg = SegmentConfig()
    dets = seen(cfg)
    assert len(dets) == 4, [d.p_BO_m for d in dets]
    for o in objects:
        assert np.hypot(*(_nearest(dets, o).p_BO_m[:2] - np.array(o.xy_B_m))) < 0.004, o.name
    assert len(seen(replace(cfg, seam_value=0, neck_depth_px=0.0))) == 2


def test_a_flat_top_over_a_wider_base_is_located_by_its_footprint():
    """Two shapes_tune objects whose flat tops stand off their footprints' centres (random_urdfs 60 and
    96, scaled): located as prisms (prism_gap_m 0, as before) their top faces' centres lie 5 mm or more
    from the truth (the footprint's area centroid); the footprint's centroid, 3 mm or more from the top
    face's, marks them irregular and puts them within 2.5 mm (prism_gap_m 3 mm; off by default). The easy
    suite's boxes and cylinders stay prisms (their two centres agree)."""
    from dataclasses import replace

    from edgegrasp import streams
    from edgegrasp.camera.calibration import CameraIntrinsics
    from edgegrasp.perception.segment import SegmentConfig, table_model
    from edgegrasp.sim.cell import Cell, add_noise
    from edgegrasp.suites import suite_scenario, suite_scene

    def located(suite: str, k: int, cfg: SegmentConfig):
        sc = suite_scenario(suite, 0)
        intr = CameraIntrinsics(sc.camera.K, np.array(sc.camera.dist), sc.camera.size_px)
        with Cell(replace(sc, objects=())) as cell:
            empty = add_noise(cell.render(), sc, np.random.default_rng(1))
            table = table_model(empty.rgb, empty.depth_m, intr)
            scene = suite_scene(sc, streams.evaluation_scene(k))
            cell.set_lighting(scene.lighting)
            cell.set_objects(scene.objects)
            frame = add_noise(cell.render(), scene, np.random.default_rng(2 + k))
        return scene.objects, locate(segment(frame.rgb, frame.depth_m, intr, table, cfg), intr, sc.X_BC, cfg=cfg)

    for k, name in ((1, "green_shape060_2"), (27, "green_shape096_1")):
        got = {}
        for gap in (0.003, 0.0):
            objs, dets = located("shapes_tune", k, SegmentConfig(prism_gap_m=gap))
            o = next(o for o in objs if o.name == name)
            d = min(dets, key=lambda d: float(np.hypot(*(d.p_BO_m[:2] - np.array(o.xy_B_m)))))
            got[gap] = (d.irregular, 1000 * float(np.hypot(*(d.p_BO_m[:2] - np.array(o.xy_B_m)))))
        assert got[0.003][0] and got[0.003][1] < 2.5, (name, got)
        assert not got[0.0][0] and got[0.0][1] > 5.0, (name, got)
    for k in range(3):
        objs, dets = located("easy", k, SegmentConfig(prism_gap_m=0.003))
        assert len(dets) == len(objs) and not any(d.irregular for d in dets), [d.irregular for d in dets]


def test_touching_boxes_of_one_colour_at_two_heights_stay_two_at_their_sizes():
    """A 70 mm yellow box against a 35 mm one, 1 mm apart, and a 60 mm yellow cylinder 2 mm from a
    30 mm yellow box: one region each pair (no hue edge; the taller one's side face continues the lower
    top), two without the watershed between top faces. Their top faces are regular (a rectangle, a
    disc), so it still parts each pair though they share a colour (SegmentConfig.same_colour_split_regular
    keeps only an irregular shape's ragged faces together): four detections, each within 5 mm of its
    object. With the footprint claim on (SegmentConfig.under_top_reach_m 6 mm; off by default) the
    taller one's side face, standing under its top's footprint, is its own: each is seen within 5 mm of
    its length and width; the watershed alone gives the low box the tall one's lower side face (61 x 49
    mm for 50 x 36)."""
    from dataclasses import replace

    from edgegrasp.perception.segment import SegmentConfig

    objects, seen = _seen([
        ("tall", "box", (0.05, 0.030, 0.070), (0.32, -0.160)),
        ("low", "box", (0.05, 0.036, 0.035), (0.32, -0.126)),
        ("cylinder", "cylinder", (0.036, 0.036, 0.060), (0.24, 0.03)),
        ("box", "box", (0.06, 0.025, 0.030), (0.29, 0.03)),
    ])  # fmt: skip
    cfg = SegmentConfig(under_top_reach_m=0.006)
    dets = seen(cfg)
    assert len(dets) == 4, [d.p_BO_m for d in dets]
    for o in objects:
        d = _nearest(dets, o)
        assert np.hypot(*(d.p_BO_m[:2] - np.array(o.xy_B_m))) < 0.005, o.name
        assert np.abs(np.sort(d.size_m[:2]) - np.sort(o.size_m[:2])).max() < 0.005, (o.name, d.size_m)
    low = _nearest(seen(replace(cfg, under_top_reach_m=0.0)), objects[1])
    assert max(np.sort(low.size_m[:2]) - np.sort(objects[1].size_m[:2])) > 0.008, low.size_m
