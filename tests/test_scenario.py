"""The Scenario record: frames, JSON round trip, validation, the memory estimate; the scene factories."""

import json

import numpy as np
import pytest

from edgegrasp.scenario import Scenario, load_scenario
from edgegrasp.scenes import default_scenario, place_objects


def test_the_scenario_frames_meet_at_adjacent_letters():
    sc = Scenario(seed=3)
    assert np.allclose(sc.X_WB @ sc.X_BC, sc.camera.X_WC, atol=1e-12)
    assert np.allclose(sc.X_BC[3], [0, 0, 0, 1]) and np.allclose(sc.X_BC[:3, :3].T @ sc.X_BC[:3, :3], np.eye(3))


def test_a_scenario_round_trips_through_its_file(tmp_path):
    sc = default_scenario(5, 3)
    p = tmp_path / "s.json"
    p.write_text(json.dumps(sc.to_json_dict()))
    back = load_scenario(p)
    assert back == sc and back.to_json_dict() == sc.to_json_dict()
    p.write_text(json.dumps({"format": 2, "seed": 9}))  # partial: the rest takes the defaults
    assert load_scenario(p) == Scenario(seed=9)
    p.write_text(json.dumps({"format": 1, "seed": 9}))  # format 1 was rendered before "composite" existed
    assert load_scenario(p).camera.renderer == "supersampled"
    p.write_text(json.dumps({"format": 2, "seed": 9}))  # formats 1-2 had the kind sensor and matte objects
    assert load_scenario(p).sensor.model == "gaussian"
    p.write_text(json.dumps({"format": 5, "seed": 9}))
    with pytest.raises(ValueError, match="unknown scenario format 5"):
        load_scenario(p)
    p.write_text(json.dumps({"format": 3, "seed": 9, "sensor": {"model": "active_stereo", "baseline_m": 0.06}}))
    assert load_scenario(p).sensor.baseline_m == 0.06


def test_validation_names_the_field_and_the_estimate_grows_with_the_camera():
    sc = Scenario()
    import dataclasses

    with pytest.raises(ValueError, match="supersample"):
        dataclasses.replace(sc, camera=dataclasses.replace(sc.camera, supersample=4)).validate()
    cam = dataclasses.replace(sc.camera, width_px=1280, height_px=960, fx_px=1200.0, fy_px=1200.0, cx_px=640.0,
                              cy_px=480.0)  # fmt: skip
    big = dataclasses.replace(sc, camera=cam).validate()
    assert big.memory_estimate_bytes() > sc.memory_estimate_bytes() + 100e6  # 4x the pixels of every frame


def test_placement_is_seeded_reachable_and_keeps_objects_apart():
    sc = Scenario(seed=0)
    a = place_objects(0, 4, 5, sc.table)
    assert a == place_objects(0, 4, 5, sc.table) and a != place_objects(0, 5, 5, sc.table)
    assert len(a) == 5 and len({o.name for o in a}) == 5
    for i, o in enumerate(a):
        for q in a[i + 1 :]:
            d = np.hypot(o.xy_B_m[0] - q.xy_B_m[0], o.xy_B_m[1] - q.xy_B_m[1])
            assert d > 0.5 * (np.hypot(*o.size_m[:2]) + np.hypot(*q.size_m[:2]))  # footprints apart
    assert default_scenario(0, 3).objects == place_objects(
        0, 0, 3, sc.table, __import__("edgegrasp.scenes").scenes.grasp_reachable()
    )
