"""Scene suites (edgegrasp.suites): seeded, valid, each the hard world it names; bad names refused."""

import math

import numpy as np
import pytest

from edgegrasp.arm.spec import default_arm
from edgegrasp.scenario import Scenario
from edgegrasp.stages.online import trial_scenario
from edgegrasp.suites import SUITES, footprint_xy, footprints_overlap, partly_visible, suite_scenario

SEEDS = range(8)


def _scenes(name: str, n: int = 3) -> list[Scenario]:
    out = []
    for seed in SEEDS:
        sc = suite_scenario(name, seed, n)
        out += [sc, *(trial_scenario(sc, k, n) for k in range(2))]
    return out


def _gap_m(a, b) -> float:  # type: ignore[no-untyped-def]
    """The smallest gap between two footprints (m): bisection on footprints_overlap's gap."""
    pa, pb = footprint_xy(a), footprint_xy(b)
    lo, hi = 0.0, 0.5
    if footprints_overlap(pa, pb, 0.0):
        return 0.0
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if footprints_overlap(pa, pb, mid) else (mid, hi)
    return hi


@pytest.mark.parametrize("name", SUITES)
def test_every_suite_is_seeded_valid_and_its_footprints_never_overlap(name):
    a, b = suite_scenario(name, 3), suite_scenario(name, 3)
    assert a == b and a.suite == name and a.sensor.model == "active_stereo"
    assert suite_scenario(name, 4).objects != a.objects
    t = a.table
    lo = np.array(t.centre_xy_B_m) - np.array(t.size_xy_m) / 2
    hi = lo + np.array(t.size_xy_m)
    for sc in _scenes(name):
        sc.validate()
        assert sc.objects, name
        for i, o in enumerate(sc.objects):
            assert np.all(np.array(o.xy_B_m) > lo) and np.all(np.array(o.xy_B_m) < hi)  # centre on the table
            for p in sc.objects[i + 1 :]:
                assert not footprints_overlap(footprint_xy(o), footprint_xy(p), -1e-9), (o.name, p.name)


def test_clutter_has_6_to_10_objects_of_2_to_8_cm_and_some_touch():
    touching = 0
    for sc in _scenes("clutter"):
        assert 6 <= len(sc.objects) <= 10
        assert all(0.02 <= s <= 0.08 for o in sc.objects for s in o.size_m)
        objs = sc.objects
        touching += sum(_gap_m(a, b) < 0.003 for i, a in enumerate(objs) for b in objs[i + 1 :])
    assert touching >= len(SEEDS)  # about one touching pair per scene or more


def test_dark_is_dim_and_dark_reflective_is_glossy_large_is_wider_than_the_stroke():
    for sc in _scenes("dark"):
        assert 0.1 <= sc.lighting.intensity <= 0.3
        assert all(np.mean(o.rgba[:3]) < 0.2 for o in sc.objects)
    for sc in _scenes("reflective"):
        assert sc.lighting.intensity > 1.0 and all(o.gloss >= 0.6 for o in sc.objects)
    stroke = default_arm("right").gripper.stroke_m
    for sc in _scenes("large"):
        assert all(min(o.size_m[:2]) > stroke for o in sc.objects)


def test_edge_puts_objects_beyond_reach_and_partly_out_of_the_image():
    reach = default_arm("right").reach_m
    far, cut = 0, 0
    for sc in _scenes("edge"):
        for o in sc.objects:
            cut += partly_visible(sc, o)
            far += math.hypot(*o.xy_B_m) > reach - 0.05
    assert not any(partly_visible(sc, o) for sc in _scenes("easy") for o in sc.objects)
    assert far > 0 and cut > 0, (far, cut)


def test_unknown_suite_and_suite_with_a_scenario_file_are_refused(tmp_path, capsys):
    from edgegrasp.cli import main

    with pytest.raises(ValueError, match="unknown suite 'glossy'"):
        suite_scenario("glossy", 0)
    assert main(["run", "--suite", "glossy", "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown suite 'glossy'" in err[0]
    (tmp_path / "s.json").write_text('{"format": 3, "seed": 1}')
    assert main(["run", "--suite", "dark", "--scenario", str(tmp_path / "s.json"), "--out", str(tmp_path / "r")]) == 2
    assert "give one" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_a_small_dark_suite_run_replays_identically_with_its_depth_holes(tmp_path):
    """End to end through the CLI on a small camera: a suite's run (active-stereo sensor, NaN depth
    recorded in MCAP) calibrates, perceives and grasps, and its replay reproduces every stage."""
    import dataclasses
    import json

    from edgegrasp.cli import main
    from edgegrasp.recording.mcap_io import read_topics

    sc = suite_scenario("dark", 2)
    cam = dataclasses.replace(sc.camera, width_px=320, height_px=240, fx_px=300.0, fy_px=300.0, cx_px=161.25,
                              cy_px=118.0)  # fmt: skip
    sc = dataclasses.replace(sc, camera=cam, calibration_views=8, handeye_views=8)
    (tmp_path / "s.json").write_text(json.dumps(sc.to_json_dict()))
    run, again = tmp_path / "run", tmp_path / "replayed"
    assert main(["run", "--scenario", str(tmp_path / "s.json"), "--trials", "1", "--out", str(run)]) == 0
    info = json.loads((run / "meta" / "info.json").read_text())
    assert info["scenario"]["sensor"]["model"] == "active_stereo" and info["scenario"]["suite"] == "dark"
    msgs, _ = read_topics(run / "capture.mcap", ["/camera/depth"])
    depth = next(m for _, _, m in msgs if isinstance(m, np.ndarray))
    assert np.isnan(depth).any() and np.isfinite(depth).mean() > 0.5  # holes, recorded as NaN
    assert main(["replay", str(run), "--out", str(again), "--no-figures"]) == 0
    rep = json.loads((again / "replay.json").read_text())
    assert all(d["identical"] for d in rep["diff"].values()), rep["diff"]
