"""Perception against ground truth over seeded scenes, through the estimated calibration."""

import math

import pytest

from edgegrasp.perception.pose import yaw_error_rad
from edgegrasp.scenario import ObjectSpec
from edgegrasp.stages.evaluate import NOMINAL, SWEEP, evaluate, summarise
from edgegrasp.stages.handeye import handeye_run


@pytest.fixture(scope="module")
def calibrated(sim_run):
    rep, _ = handeye_run(str(sim_run["run"].root))
    return sim_run["scenario"], sim_run["intrinsics"], rep.X_MC


def test_seeded_scenes_meet_the_accuracy_targets(calibrated):
    """10 scenes (0-5 objects, one empty table) here; `make bench` runs the 100-scene version."""
    sc, intr, X_BC = calibrated
    objs, scenes = evaluate(sc, intr, X_BC, range(10), (NOMINAL,))
    (s,) = summarise(objs, scenes)
    assert s["objects"] >= 20 and s["empty_scenes"] == 1
    assert s["recall"] == 1.0
    assert s["pos_err_median_mm"] <= 2.0 and s["pos_err_p95_mm"] <= 5.0, s  # measured ~1.0 / 1.4
    assert s["yaw_err_median_deg"] <= 1.0, s  # measured ~0.2
    assert s["false_positives"] == 0 and s["false_positives_empty_table"] == 0


def test_dark_and_noisy_conditions_keep_recall(calibrated):
    sc, intr, X_BC = calibrated
    conds = [c for c in SWEEP if c.name in ("light x0.3", "noise x3", "specular")]
    objs, scenes = evaluate(sc, intr, X_BC, range(4), conds)
    for s in summarise(objs, scenes):
        assert s["recall"] >= 0.95, s
        assert s["pos_err_p95_mm"] <= 5.0, s  # noise x3 measured ~2.8


def test_yaw_error_uses_the_objects_symmetry():
    box = ObjectSpec("b", "box", (0.06, 0.03, 0.04), (1, 0, 0, 1), (0.3, 0.0), 0.1)
    assert yaw_error_rad(box, 0.1 + math.pi) == pytest.approx(0.0, abs=1e-12)  # a rectangle: modulo pi
    assert yaw_error_rad(box, 0.1 + math.pi / 2) == pytest.approx(math.pi / 2)
    square = ObjectSpec("s", "box", (0.04, 0.04, 0.04), (1, 0, 0, 1), (0.3, 0.0), 0.1)
    assert yaw_error_rad(square, 0.1 + math.pi / 2) == pytest.approx(0.0, abs=1e-12)
    tall = ObjectSpec("t", "box", (0.03, 0.06, 0.04), (1, 0, 0, 1), (0.3, 0.0), 0.1)  # long side along y_O
    assert yaw_error_rad(tall, 0.1 + math.pi / 2) == pytest.approx(0.0, abs=1e-12)
    cyl = ObjectSpec("c", "cylinder", (0.04, 0.04, 0.04), (1, 0, 0, 1), (0.3, 0.0), 0.0)
    assert yaw_error_rad(cyl, 1.0) is None
    assert yaw_error_rad(box, -3.0) == pytest.approx(math.pi - 3.1, abs=1e-12)  # (-3.0 - 0.1) mod pi
