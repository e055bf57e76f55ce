"""Clearing the table (edgegrasp.stages.clear) in PyBullet on a calibrated run: objects end in the bin,
one row per attempt with units, the same attempts on the same inputs, bad input refused before anything
is written."""

import itertools
import json
from dataclasses import replace

import numpy as np
import pyarrow.parquet as pq
import pytest

from edgegrasp.recording.tables import units_of
from edgegrasp.stages.clear import Attempt, ClearConfig, clear_table, drop_configuration

TIMES = ("perceive_ms", "plan_ms", "motion_ms", "execute_s", "carry_plan_ms")


@pytest.fixture(scope="module")
def cleared(online_run, tmp_path_factory):
    run = online_run["run"]
    folder = tmp_path_factory.mktemp("clear")
    first = clear_table(run, folder / "a", ClearConfig(), echo=lambda s: None)
    again = clear_table(run, folder / "b", ClearConfig(), echo=lambda s: None)
    return run, folder, first, again


def test_objects_end_in_the_bin_and_every_attempt_is_a_row(cleared):
    run, folder, summary, _ = cleared
    assert summary.objects == len(run.scenario().objects) == 3
    assert summary.removed >= 2 and summary.attempts >= summary.removed  # 3 of 3 here on 2026-12-17
    t = pq.read_table(folder / "a" / "attempts.parquet")
    assert t.num_rows == summary.attempts
    assert units_of(t)["pos_err_mm"] == "mm" and units_of(t)["execute_s"] == "s"
    rows = [Attempt.from_row(r) for r in t.to_pylist()]
    assert [r.attempt for r in rows] == list(range(len(rows)))
    assert all(r.outcome in ("removed", "dropped", "missed", "refused", "pushed") and r.reason for r in rows)
    assert sum(r.outcome == "removed" for r in rows) >= summary.removed
    saved = json.loads((folder / "a" / "summary.json").read_text())
    assert saved["removed"] == summary.removed and saved["stopped"] == summary.stopped
    assert summary.removed + len(summary.left) <= summary.objects  # each object in the bin, left, or fallen off
    assert all(reason for reason in summary.left.values())
    assert (folder / "a" / "execution.mcap").is_file() and (folder / "a" / "attempt_000.png").is_file()
    assert summary.arm_contacts_with_others == sum(r.arm_contacts for r in rows)
    assert summary.carry_contacts_with_others == sum(r.carry_contacts for r in rows)
    # every executed attempt ends with a planned return to the ready pose, not a reset of the joints
    executed = [r for r in rows if r.outcome in ("removed", "dropped", "missed")]
    for r in executed:  # each executed attempt's joint curves (the paper's Figure 6)
        assert (folder / "a" / f"attempt_{r.attempt:03d}_joints.png").is_file()
        assert pq.read_table(folder / "a" / f"attempt_{r.attempt:03d}_joints.parquet").num_rows > 10
    # the grasp check's two widths: as planned, and the fingers' opening once they stopped on it
    assert all(0 < r.closing_width_mm < 85 and 0 <= r.opening_mm <= 85 for r in executed)  # type: ignore[operator]
    assert executed and all(r.return_planner in ("straight", "ompl") for r in executed), [
        r.return_planner for r in rows
    ]


def test_the_same_inputs_give_the_same_attempts(cleared):
    _, folder, first, again = cleared

    def untimed(name):
        return [
            {k: v for k, v in r.items() if k not in TIMES}
            for r in pq.read_table(folder / name / "attempts.parquet").to_pylist()
        ]

    assert untimed("a") == untimed("b")
    assert (first.removed, first.attempts, first.left) == (again.removed, again.attempts, again.left)


def test_a_bin_out_of_reach_and_bad_counts_are_refused():
    with pytest.raises(ValueError, match="outside the arm's reach"):
        drop_configuration(ClearConfig(bin_xy_B_m=(0.60, 0.25)), -0.33)
    with pytest.raises(ValueError, match="retries must be >= 0"):
        ClearConfig(retries=-1)
    with pytest.raises(ValueError, match="pushes must be >= 0"):
        ClearConfig(pushes=-1)
    with pytest.raises(ValueError, match="push_m"):
        ClearConfig(push_m=0.5)


def test_cli_refuses_bad_input_with_one_line_and_writes_nothing(tmp_path, capsys):
    from edgegrasp.cli import main

    out = tmp_path / "run"
    for args, needle in (
        (["--suite", "kitchen"], "unknown suite 'kitchen'"),
        (["--retries", "-2"], "--retries must be >= 0"),
        (["--pushes", "-1"], "--pushes must be >= 0"),
        (["--bin", "0.60,0.25"], "--bin: the bin's drop point"),
        (["--bin", "0.5"], "--bin: expected 2 numbers"),
    ):
        assert main(["clear", "--out", str(out), *args]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and needle in err, err
        assert not out.exists()


def test_the_oracle_reports_each_named_object_where_it_is():
    import math

    import numpy as np

    from edgegrasp.scenes import default_scenario
    from edgegrasp.sim.cell import object_pose_W
    from edgegrasp.stages.clear import oracle_detections

    sc = default_scenario(0, 3)
    X_WO = {o.name: object_pose_W(sc, o) for o in sc.objects}
    names = {o.name for o in sc.objects[:2]}
    dets = oracle_detections(sc, X_WO, names)
    assert len(dets) == 2
    for d, o in zip(dets, sc.objects[:2], strict=True):
        p_B = (np.linalg.inv(sc.X_WB) @ X_WO[o.name])[:3, 3]
        assert np.allclose(d.p_BO_m, p_B) and d.flags == () and d.round == (o.kind == "cylinder")
        assert d.size_m[0] >= d.size_m[1] and sorted(d.size_m[:2]) == sorted(o.size_m[:2])
        assert abs(d.yaw_rad) <= math.pi / 2


def test_drops_go_to_the_freest_point_of_the_bin():
    from edgegrasp.stages.clear import drop_configurations, drops_by_freedom, freest_drop

    cfg = ClearConfig()
    points = cfg.drop_points_B_m()
    assert points[0] == cfg.bin_xy_B_m and len(points) == 5
    assert freest_drop(points, []) == points[0]  # empty: the centre
    pick = freest_drop(points, [np.array([*cfg.bin_xy_B_m, -0.3])])
    assert pick != points[0] and pick in points[1:]  # something at the centre: a corner
    corner = np.array([*points[1], -0.3])
    assert np.hypot(*(np.array(freest_drop(points, [corner])) - corner[:2])) > 0.1  # the opposite corner
    # every point, freest first (the carry tries them in turn around what the bin holds)
    order = drops_by_freedom(points, [corner])
    assert sorted(order) == sorted(points) and order[0] == freest_drop(points, [corner]) and order[-1] == points[1]
    assert drops_by_freedom(points, []) == points
    reach = drop_configurations(cfg, -0.33)
    assert points[0] in reach and len(reach) >= 3  # the centre and the corners the arm reaches
    with pytest.raises(ValueError, match="drop_spread_m"):
        ClearConfig(drop_spread_m=(0.08, 0.0))


def test_a_long_held_object_is_dropped_where_it_fits_inside_the_walls_away_from_the_pile():
    from edgegrasp.arm.model import ArmModel
    from edgegrasp.arm.spec import default_arm
    from edgegrasp.frames import make_X
    from edgegrasp.planning.world import TRAY_WALL_M
    from edgegrasp.stages.clear import (
        drop_configurations,
        fitted_drop_configurations,
        fitting_drops,
        hull_points_B_m,
    )

    cfg, top = ClearConfig(), -0.33
    arm = ArmModel(default_arm("right"))
    fits = fitted_drop_configurations(cfg, top)
    assert len(fits) >= 10 and all(abs(arm.fk(q)[2, 3] - (top + cfg.drop_above_table_m)) < 1e-4 for q in fits.values())
    # a 6 x 3 x 5 cm box held 1 cm below its top, closed across its 3 cm: its 6 cm lie along x_G (across
    # the 12 cm bin: x_G points along -x_B over it)
    size = (0.06, 0.03, 0.05)
    X_GO = make_X(np.diag([1.0, -1.0, -1.0]), np.array([0.0, 0.0, 0.015]))
    half = np.array(cfg.bin_size_m[:2]) / 2
    lo = np.array(cfg.bin_xy_B_m) - half + TRAY_WALL_M + cfg.drop_fit_margin_m
    hi = np.array(cfg.bin_xy_B_m) + half - TRAY_WALL_M - cfg.drop_fit_margin_m

    def inside(q: np.ndarray) -> bool:
        xy = hull_points_B_m("box", size, arm.fk(q) @ X_GO)[:, :2]
        return bool(np.all(xy >= lo) and np.all(xy <= hi))

    # the old corners (3.5 cm from the bin's centre) put this box over a wall at some of them
    assert not all(inside(q) for q in drop_configurations(cfg, top).values())
    empty = fitting_drops(fits, arm.fk, "box", size, X_GO, lo, hi, [], [])
    assert 0 < len(empty) < len(fits) and all(inside(fits[k]) for k in empty)
    # a pile at the bin's centre: the drops whose box would come down on it come last
    pile = [(np.array(cfg.bin_xy_B_m) - 0.02, np.array(cfg.bin_xy_B_m) + 0.02, top + 0.06)]
    ranked = fitting_drops(fits, arm.fk, "box", size, X_GO, lo, hi, pile, [np.array([*cfg.bin_xy_B_m, top])])
    assert set(ranked) == set(empty)

    def over_pile(key: tuple[float, float, float]) -> bool:
        xy = hull_points_B_m("box", size, arm.fk(fits[key]) @ X_GO)[:, :2]
        return bool(np.all(xy.min(axis=0) <= pile[0][1] + 0.01) and np.all(xy.max(axis=0) >= pile[0][0] - 0.01))

    over = [over_pile(k) for k in ranked]
    assert not over[0] and over[-1] and over == sorted(over)
    with pytest.raises(ValueError, match="drop_grid"):
        ClearConfig(drop_grid=(0, 5))


def test_the_oracle_gives_a_urdf_object_its_true_footprint():
    import math

    from edgegrasp.sim.cell import object_pose_W
    from edgegrasp.stages.clear import oracle_detections
    from edgegrasp.stages.online import OnlineConfig, scenario_for

    sc = scenario_for(0, OnlineConfig(trials=0), None, "shapes")
    o = next(x for x in sc.objects if x.kind == "urdf")
    X_WO = {x.name: object_pose_W(sc, x) for x in sc.objects}
    (d,) = oracle_detections(sc, X_WO, {o.name})
    assert d.irregular and d.outline_B_m is not None and len(d.outline_B_m) >= 3
    fp = o.geometry().footprint_O_m
    x, y = d.outline_B_m.T
    area = 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))
    fx, fy = fp.T
    assert area == pytest.approx(0.5 * abs(float(np.dot(fx, np.roll(fy, -1)) - np.dot(fy, np.roll(fx, -1)))))
    reach = float(np.max(np.hypot(x - d.p_BO_m[0], y - d.p_BO_m[1])))  # about O, as the footprint is
    assert reach == pytest.approx(float(np.max(np.hypot(fx, fy))))
    X_BO = np.linalg.inv(sc.X_WB) @ X_WO[o.name]
    yaw = math.atan2(X_BO[1, 0], X_BO[0, 0])
    R = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
    assert np.allclose(d.outline_B_m, fp @ R.T + X_BO[:2, 3])  # turned by the object's yaw, placed at O


def test_a_recorded_clear_run_replans_to_the_same_choices_and_paths(cleared):
    from edgegrasp.recording.mcap_io import read_topics
    from edgegrasp.stages.clear import replan_clear

    run, folder, _, _ = cleared
    rows = [Attempt.from_row(r) for r in pq.read_table(folder / "a" / "attempts.parquet").to_pylist()]
    plans = [m for _, _, m in read_topics(folder / "a" / "execution.mcap", ["/plan/approach"])[0]]
    executed = [r for r in rows if r.outcome in ("removed", "dropped", "missed")]
    assert [p["attempt"] for p in plans] == [r.attempt for r in executed]  # each executed plan, recorded
    for p in plans:  # the free motion's waypoints start the timed path and end at its pre-grasp
        assert np.allclose(p["waypoints_rad"][0], p["q_rad"][0]) and len(p["waypoints_rad"]) >= 2
    again = replan_clear(folder / "a", run)
    assert len(again.attempts) == len(rows) and again.identical, again.attempts
    with pytest.raises(ValueError, match="no attempt recordings"):
        replan_clear(folder, run)


def test_replay_of_a_run_that_cleared_the_table_replans_its_attempts(cleared, tmp_path):
    import shutil

    from edgegrasp.stages.replay import replay

    run, folder, _, _ = cleared
    src = tmp_path / "src"
    shutil.copytree(run.root, src)
    shutil.copytree(folder / "a", src / "clear")
    same = replay(src, tmp_path / "same", figures=False)
    assert same.diff["clear"]["identical"] and same.diff["clear"]["attempts"] >= 1
    changed = replay(src, tmp_path / "changed", {"plan": {"approach_m": 0.06}}, figures=False)
    assert not changed.diff["clear"]["identical"] and changed.diff["clear"]["changed"]


def test_the_bin_s_parts_stand_where_the_cell_s_bin_stands():
    """Site.bin_parts (the floor and walls a held object must clear) span the cell's bin body, and the
    bin's inside is free: a held object may go down into it, not through a wall."""
    import pybullet as pb

    from edgegrasp.frames import make_X
    from edgegrasp.planning.world import ShapeAt
    from edgegrasp.scenes import default_scenario
    from edgegrasp.sim.cell import Cell
    from edgegrasp.stages.clear import Site

    sc, cfg = default_scenario(0, 0), ClearConfig()
    site = Site.of(sc, cfg)
    assert len(site.bin_parts) == 5
    corners = []
    for part in site.bin_parts.values():
        half = np.array(part.size_m) / 2
        corners += [np.array(part.position_W_m) + s * half for s in (-1, 1)]  # axis-aligned: B's axes are W's
    with Cell(sc) as cell:
        body = cell.add_bin(cfg.bin_xy_B_m, cfg.bin_size_m)
        lo, hi = (np.array(v) for v in pb.getAABB(body, physicsClientId=cell.client))
        assert np.allclose(np.min(corners, axis=0), lo, atol=2e-3)
        assert np.allclose(np.max(corners, axis=0), hi, atol=2e-3)
        inside = ShapeAt.at("box", (0.04, 0.04, 0.04), sc.X_WB @ make_X(np.eye(3), np.array(
            [*cfg.bin_xy_B_m, sc.table.top_z_B_m + 0.03])))  # fmt: skip
        probe = pb.createMultiBody(0.0, pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[0.02] * 3,
                                   physicsClientId=cell.client), -1, list(inside.position_W_m),
                                   physicsClientId=cell.client)  # fmt: skip
        assert not pb.getClosestPoints(probe, body, 0.003, physicsClientId=cell.client)


def test_what_the_bin_holds_is_seen_in_the_depth_over_it(online_run):
    """bin_content: an empty bin holds nothing; an object put in a corner of it is one box over that
    cell, up to the object's top (within 1 cm), seen through the run's estimated calibration."""
    import pybullet as pb

    from edgegrasp import streams
    from edgegrasp.sim.cell import Cell, add_noise
    from edgegrasp.stages.clear import Site, bin_content, clear_scenario
    from edgegrasp.stages.trial import TrialInputs

    run = online_run["run"]
    inp, cfg = TrialInputs.load(run), ClearConfig()
    sc, _ = clear_scenario(run.scenario(), cfg, 0)
    site, top = Site.of(sc, cfg), sc.table.top_z_B_m
    with Cell(sc) as cell:
        cell.add_bin(cfg.bin_xy_B_m, cfg.bin_size_m)
        frame = add_noise(cell.render(), sc, streams.TRIAL_NOISE.rng(sc.seed, 1))
        assert bin_content(frame.depth_m, inp.intr, inp.X_BC, site, top, sc.X_WB) == {}
        name, body = next(iter(cell.objects.items()))
        p_W = sc.X_WB @ np.array([cfg.bin_xy_B_m[0] + 0.03, cfg.bin_xy_B_m[1] + 0.07, top + 0.03, 1.0])
        pb.resetBasePositionAndOrientation(body, p_W[:3].tolist(), [0, 0, 0, 1], physicsClientId=cell.client)
        for _ in range(240):
            pb.stepSimulation(physicsClientId=cell.client)
        frame = add_noise(cell.render(), sc, streams.TRIAL_NOISE.rng(sc.seed, 1))
        X_BO = np.linalg.inv(sc.X_WB) @ cell.object_poses_W()[name]
        size = next(o.size_m for o in sc.objects if o.name == name)
        seen = bin_content(frame.depth_m, inp.intr, inp.X_BC, site, top, sc.X_WB)
    assert list(seen) == ["in the bin (1, 2)"]
    box = seen["in the bin (1, 2)"]
    top_seen = (np.linalg.inv(sc.X_WB) @ np.array([*box.position_W_m, 1.0]))[2] + box.size_m[2] / 2
    assert abs(top_seen - (X_BO[2, 3] + size[2] / 2)) < 0.01, (top_seen, X_BO[2, 3], size)


def test_what_depth_shows_and_no_detection_explains_stays_an_obstacle(online_run):
    """unexplained_occupancy on a frame of the run's scene, through its estimated calibration: with
    every detection, nothing is left over (no phantom boxes from flying pixels or object edges: with the
    3 x 3 range surface test and with the 8-neighbour one); with one detection dropped (an object
    segmentation missed), boxes cover that object's footprint (each within a cell of it) up to its top
    (within 1 cm), and nothing stands anywhere else."""
    from edgegrasp import streams
    from edgegrasp.sim.cell import Cell, add_noise
    from edgegrasp.stages.clear import Site, clear_scenario, unexplained_occupancy
    from edgegrasp.stages.trial import TrialInputs, perceive
    from edgegrasp.suites import footprint_xy

    run = online_run["run"]
    inp, cfg, settings = TrialInputs.load(run), ClearConfig(), run.settings()
    sc, _ = clear_scenario(run.scenario(), cfg, 0)
    site, top = Site.of(sc, cfg), sc.table.top_z_B_m
    with Cell(sc) as cell:
        cell.add_bin(cfg.bin_xy_B_m, cfg.bin_size_m)
        frame = add_noise(cell.render(), sc, streams.TRIAL_NOISE.rng(sc.seed, 1))
    dets, _ = perceive(inp, frame.rgb, frame.depth_m, settings.perceive)
    assert len(dets) == len(sc.objects) >= 2
    X_BW = np.linalg.inv(sc.X_WB)
    for o, nb in itertools.product(sc.objects, (0, cfg.occupancy_surface_neighbours)):  # both surface tests
        kw = {"surface_neighbours": nb}
        assert unexplained_occupancy(frame.depth_m, inp.table, inp.X_BC, site, top, sc.X_WB, dets, **kw) == {}
        d = min(range(len(dets)), key=lambda i, o=o: float(np.hypot(*(dets[i].p_BO_m[:2] - o.xy_B_m))))
        others = dets[:d] + dets[d + 1 :]
        left = unexplained_occupancy(frame.depth_m, inp.table, inp.X_BC, site, top, sc.X_WB, others, **kw)
        assert left, o.name
        fp = footprint_xy(o)
        lo, hi = fp.min(axis=0) - 0.012, fp.max(axis=0) + 0.012
        for box in left.values():
            c = (X_BW @ np.array([*box.position_W_m, 1.0]))[:3]
            assert np.all(c[:2] - np.array(box.size_m[:2]) / 2 >= lo - 1e-9), (o.name, c, lo)
            assert np.all(c[:2] + np.array(box.size_m[:2]) / 2 <= hi + 1e-9), (o.name, c, hi)
        highest = max((X_BW @ np.array([*b.position_W_m, 1.0]))[2] + b.size_m[2] / 2 for b in left.values())
        assert abs(highest - (top + o.size_m[2])) < 0.01, (o.name, highest - top, o.size_m)


def test_a_strip_of_surface_beside_a_depth_edge_is_an_obstacle(online_run):
    """What is left in view of an object mostly hidden behind a taller one is a strip along the
    taller one's depth edge (clutter scene 19: a grey box perception missed, brushed by the fingers).
    On a depth frame of the table with a 7 cm block and a 3.3 cm strip 6 px wide against its side, the
    8-neighbour surface test keeps the strip (boxes up to 3.3 cm stand there); the 3 x 3 range test,
    whose window straddles the edge at every strip pixel, kept nothing of it."""
    from edgegrasp.stages.clear import Site, clear_scenario, unexplained_occupancy
    from edgegrasp.stages.trial import TrialInputs

    run = online_run["run"]
    inp, cfg = TrialInputs.load(run), ClearConfig()
    sc, _ = clear_scenario(run.scenario(), cfg, 0)
    site, top = Site.of(sc, cfg), sc.table.top_z_B_m
    table = inp.table
    level = table.height_m(np.ones(table.gain.shape, np.float32))  # the height of depth 1 m: h = z g + d
    d = float(table.plane_C[3])
    height = np.zeros(table.gain.shape, np.float32)
    height[200:240, 300:340] = 0.070  # the block
    height[200:240, 340:346] = 0.033  # the strip against its side
    depth = ((height - d) / (level - d)).astype(np.float32)  # each pixel's depth at that height
    X_BW = np.linalg.inv(sc.X_WB)

    def strip_tops(nb: int) -> list[float]:
        boxes = unexplained_occupancy(depth, table, inp.X_BC, site, top, sc.X_WB, [], surface_neighbours=nb)
        tops = [float((X_BW @ np.array([*b.position_W_m, 1.0]))[2] + b.size_m[2] / 2 - top) for b in boxes.values()]
        return [t for t in tops if 0.025 < t < 0.04]

    assert strip_tops(cfg.occupancy_surface_neighbours)
    assert not strip_tops(0)


def test_a_cluster_no_grasp_enters_is_pushed_apart_then_cleared_and_replayed(online_run, tmp_path):
    """Clutter scene 4's three touching boxes alone (the run's own objects) in the calibrated cell (the
    clutter suite shares its camera and table), the bin and grasps planned as when this test was made
    (held at the centre's height only, tilted_hold_m 0: near their tops the fingers pass above the
    neighbours; the last approach not checked against the target): no grasp of the three plans, one is
    pushed clear, and the table is cleared; the replay re-plans the push from the recording, bit for
    bit. (The cluster alone, not the scene's seven objects: so the test does not hang on how the four
    free objects' grasps leave it; with the gripper's fingers coupled, an experiment since reverted, a
    miss on the cluster's edge parted it before any push.)"""
    import shutil

    from edgegrasp.stages.clear import replan_clear
    from edgegrasp.stages.run import Run
    from edgegrasp.suites import suite_scenario, suite_scene

    root = tmp_path / "run"
    shutil.copytree(online_run["run"].root, root)
    info = json.loads((root / "meta" / "info.json").read_text())
    scene = suite_scene(suite_scenario("clutter", 0, 3), 4)
    cluster = tuple(o for o in scene.objects if o.name in {"red_box_2", "wood_box_4", "yellow_box_6"})
    info["scenario"] = replace(scene, suite="", objects=cluster).to_json_dict()
    info["settings"]["plan"] |= {"tilted_hold_m": 0.0, "approach_clears_target": False}
    (root / "meta" / "info.json").write_text(json.dumps(info))
    run = Run.open(root)
    old_bin = ClearConfig(bin_xy_B_m=(0.52, -0.08), bin_size_m=(0.14, 0.24, 0.08), drop_grid=(3, 5))  # as then
    summary = clear_table(run, tmp_path / "clear", old_bin, echo=lambda s: None)
    rows = [Attempt.from_row(r) for r in pq.read_table(tmp_path / "clear" / "attempts.parquet").to_pylist()]
    pushed = [r for r in rows if r.outcome == "pushed"]
    said = [(r.target, r.outcome, r.reason[:90]) for r in rows]
    assert len(pushed) == 1 and pushed[0].planner.startswith("push") and "moved" in pushed[0].reason, said
    assert rows[0].outcome == "pushed", said  # no grasp of the three planned before it
    assert summary.removed == summary.objects == 3, said
    assert summary.arm_contacts_with_others == 0
    replanned = replan_clear(tmp_path / "clear", run)
    assert replanned.identical and [a["pushed"] for a in replanned.attempts].count(True) == 1


def test_the_hidden_part_of_a_half_seen_object_stays_an_obstacle(online_run):
    """Clutter scene 47's first frame through the run's calibration: a 26 x 43 mm box stands behind a
    56 mm cylinder, and perception sees 20-30 mm of its length; hidden_beside covers the part behind the
    cylinder (0.48 of the true footprint outside what was seen: the rest is in view, cut off by the
    segmentation) with boxes up to its top, within 6 cm of it. With the
    cylinder moved away the box is seen whole and what is added beside it shrinks to under a third (a
    strip in another neighbour's shadow); a detection's own hidden squares are not its obstacle
    (_others_hidden)."""
    import cv2
    import pybullet as pb

    from edgegrasp import streams
    from edgegrasp.sim.cell import Cell, add_noise
    from edgegrasp.stages.clear import Site, _others_hidden, clear_scenario, hidden_beside
    from edgegrasp.stages.trial import TrialInputs, perceive
    from edgegrasp.suites import footprint_xy, suite_scenario

    run = online_run["run"]
    inp, cfg, settings = TrialInputs.load(run), ClearConfig(), run.settings()
    sc, _ = clear_scenario(suite_scenario("clutter", 0, 3), cfg, 47)
    site, top = Site.of(sc, cfg), sc.table.top_z_B_m
    box = next(o for o in sc.objects if o.name == "green_box_0")
    X_BW = np.linalg.inv(sc.X_WB)

    def look(cell):  # type: ignore[no-untyped-def]
        frame = add_noise(cell.render(), sc, streams.TRIAL_NOISE.rng(sc.seed, 1))
        dets, _ = perceive(inp, frame.rgb, frame.depth_m, settings.perceive)
        i = min(range(len(dets)), key=lambda k: float(np.hypot(*(dets[k].p_BO_m[:2] - box.xy_B_m))))
        hidden = hidden_beside(frame.depth_m, inp.intr, inp.X_BC, site, top, sc.X_WB, dets, cfg.hidden_beside_m)
        return dets[i], {n: b for n, b in hidden.items() if n.startswith(f"detection {i} (")}, hidden, i

    with Cell(sc) as cell:
        cell.add_bin(cfg.bin_xy_B_m, cfg.bin_size_m)
        det, mine, hidden, i = look(cell)
        pb.resetBasePositionAndOrientation(cell.objects["green_cylinder_3"], [5.0, 5.0, 0.1], [0, 0, 0, 1],
                                           physicsClientId=cell.client)  # fmt: skip
        whole, nearby, _, _ = look(cell)
    assert max(det.size_m[:2]) < 0.032 and mine
    assert not any(n.startswith(f"detection {i} (") for n in _others_hidden(hidden, f"detection {i}"))
    # points of the true footprint outside the seen box: most lie in the hidden boxes
    fp = footprint_xy(box).astype(np.float32).reshape(-1, 1, 2)
    lo, hi = fp.reshape(-1, 2).min(axis=0), fp.reshape(-1, 2).max(axis=0)
    g = np.stack(np.meshgrid(np.arange(lo[0], hi[0], 0.002), np.arange(lo[1], hi[1], 0.002)), -1).reshape(-1, 2)
    g = g[[cv2.pointPolygonTest(fp, (float(x), float(y)), False) > 0 for x, y in g]]
    c, s = np.cos(det.yaw_rad), np.sin(det.yaw_rad)
    d = g - det.p_BO_m[:2]
    seen = (np.abs(d @ [c, s]) <= det.size_m[0] / 2) & (np.abs(d @ [-s, c]) <= det.size_m[1] / 2)
    rest = g[~seen]
    covered = np.zeros(len(rest), bool)
    for b in mine.values():
        p = (X_BW @ np.array([*b.position_W_m, 1.0]))[:3]
        covered |= np.all(np.abs(rest - p[:2]) <= np.array(b.size_m[:2]) / 2, axis=1)
        assert abs(p[2] + b.size_m[2] / 2 - (top + box.size_m[2])) < 0.005  # up to the box's top
        assert np.hypot(*(p[:2] - det.p_BO_m[:2])) < cfg.hidden_beside_m + max(det.size_m[:2])
    assert len(rest) > 50 and covered.mean() > 0.4, covered.mean()

    def area(boxes):  # type: ignore[no-untyped-def]
        return sum(b.size_m[0] * b.size_m[1] for b in boxes.values())

    assert max(whole.size_m[:2]) > 0.038 and area(nearby) < area(mine) / 3


def test_a_thin_cylinder_against_a_box_is_two_detections(online_run):
    """Clutter scene 60's first frame through the run's calibration: a 23 mm yellow cylinder 69 mm tall
    touches a 79 x 27 x 61 mm wood box far from the camera; its top is ~18 px, under the min_area_px / 4
    a top face needs to split a region, and the pair was one 117 x 62 mm detection (a finger grasping
    the box touched the cylinder in 35 samples). A small top 8 mm above the box's splits it
    (SegmentConfig.small_top_step_m): each is seen at its size."""
    from dataclasses import replace

    from edgegrasp import streams
    from edgegrasp.sim.cell import Cell, add_noise
    from edgegrasp.stages.clear import clear_scenario
    from edgegrasp.stages.trial import TrialInputs, perceive
    from edgegrasp.suites import suite_scenario

    run = online_run["run"]
    inp, cfg, settings = TrialInputs.load(run), ClearConfig(), run.settings()
    sc, _ = clear_scenario(suite_scenario("clutter", 0, 3), cfg, 60)
    truth = {o.name: o for o in sc.objects}
    cyl, box = truth["yellow_cylinder_3"], truth["wood_box_9"]
    with Cell(sc) as cell:
        cell.add_bin(cfg.bin_xy_B_m, cfg.bin_size_m)
        frame = add_noise(cell.render(), sc, streams.TRIAL_NOISE.rng(sc.seed, 10_000))

    def near(dets, o):  # type: ignore[no-untyped-def]
        return min(dets, key=lambda d: float(np.hypot(*(d.p_BO_m[:2] - o.xy_B_m))))

    dets, _ = perceive(inp, frame.rgb, frame.depth_m, settings.perceive)
    c, b = near(dets, cyl), near(dets, box)
    assert c is not b and max(c.size_m[:2]) < 0.03 and abs(max(b.size_m[:2]) - max(box.size_m[:2])) < 0.005
    assert np.hypot(*(c.p_BO_m[:2] - cyl.xy_B_m)) < 0.005 and np.hypot(*(b.p_BO_m[:2] - box.xy_B_m)) < 0.01
    before, _ = perceive(inp, frame.rgb, frame.depth_m, replace(settings.perceive, small_top_step_m=0.0))
    assert near(before, cyl) is near(before, box) and max(near(before, box).size_m[:2]) > 0.1
