"""Capture a simulated run and calibrate its camera against the ground truth (the issue's acceptance)."""

import json
import subprocess
import sys

import numpy as np
import pytest

from edgegrasp.recording.layout import RunDir
from edgegrasp.recording.mcap_io import read_messages, summary_counts
from edgegrasp.scenario import Scenario

TOPICS = {
    "/meta/scenario": "edgegrasp.Scenario",
    "/capture/frame": "edgegrasp.CaptureFrame",
    "/camera/image": "foxglove.RawImage",
    "/camera/depth": "foxglove.RawImage",
    "/camera/calibration": "foxglove.CameraCalibration",
    "/sim/camera/calibration": "foxglove.CameraCalibration",
    "/tf": "foxglove.FrameTransform",
    "/scene": "foxglove.SceneUpdate",
}


@pytest.fixture(scope="module")
def run(sim_run):
    return sim_run["run"], sim_run["scenario"], None


def test_capture_recording_topics_schemas_counts(run):
    r, sc, _ = run
    counts = summary_counts(r.path("capture.mcap"))
    n = sc.calibration_views + 2
    expected = {t: (schema, 1 if t == "/meta/scenario" else 4 * n if t == "/tf" else n) for t, schema in TOPICS.items()}
    assert counts == expected
    assert RunDir.open(r.root).verify() == []
    assert RunDir.open(r.root).info["stages"]["capture"][0]["path"] == "capture.mcap"
    assert set(RunDir.open(r.root).info["stages"]) >= {"capture", "calibrate", "handeye_capture"}
    back = Scenario.from_json_dict(RunDir.open(r.root).info["scenario"])
    assert back == sc


def test_frames_share_a_frame_id_and_depth_is_metric(run):
    r, sc, _ = run
    last = {}
    for topic, _, _t, msg in read_messages(
        r.path("capture.mcap"), ["/camera/image", "/camera/depth", "/camera/calibration", "/capture/frame"]
    ):
        last[topic] = msg
    assert last["/camera/image"].frame_id == last["/camera/calibration"].frame_id == "camera"
    depth = np.frombuffer(last["/camera/depth"].data, "<f4").reshape(sc.camera.height_px, sc.camera.width_px)
    # the table centre is about 0.9 m from the camera
    assert 0.6 < float(np.median(depth)) < 1.4
    assert last["/capture/frame"]["kind"] == "scene" and len(last["/capture/frame"]["objects"]) == 3


def test_calibration_against_ground_truth(run, sim_run):
    r, _, _ = run
    intr, err = sim_run["intrinsics"], sim_run["calibration_errors"]
    assert abs(err["fx_rel"]) < 0.003 and abs(err["fy_rel"]) < 0.003
    assert abs(err["cx_px"]) < 1.0 and abs(err["cy_px"]) < 1.0
    assert err["distortion_mean_px"] < 0.3
    assert len(intr.views_used) >= 15 and intr.rms_px < 0.3
    files = {e["path"] for e in RunDir.open(r.root).info["stages"]["calibrate"]}
    assert {"calibration/intrinsics.json", "calibration/truth_errors.json", "calibration/views.parquet",
            "calibration/overlays.mcap"} <= files  # fmt: skip
    overlays = summary_counts(r.path("calibration/overlays.mcap"))
    assert overlays == {"/camera/annotations": ("foxglove.ImageAnnotations", len(intr.views_used) + sum(
        1 for _, why in intr.views_rejected if why != "board not found"))}  # fmt: skip
    assert json.loads(r.path("calibration/truth_errors.json").read_text()) == err


def test_noise_is_seeded():
    from edgegrasp.sim.cell import Frame, add_noise

    sc = Scenario()
    f = Frame(np.full((4, 5, 3), 100, np.uint8), np.ones((4, 5), np.float32), np.zeros((4, 5), np.int32))
    a = add_noise(f, sc, np.random.default_rng([1, 2]))
    b = add_noise(f, sc, np.random.default_rng([1, 2]))
    assert np.array_equal(a.rgb, b.rgb) and np.array_equal(a.depth_m, b.depth_m)
    assert not np.array_equal(a.rgb, f.rgb)


def test_stage_cli_errors(tmp_path):
    cli = [sys.executable, "-m", "edgegrasp.cli"]
    r = subprocess.run([*cli, "calibrate", "--run", str(tmp_path)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "not an edgegrasp run" in r.stderr and r.stderr.count("\n") == 1
    r = subprocess.run(
        [*cli, "capture", "--out", str(tmp_path / "x"), "--views", "2"], capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 2 and "--views" in r.stderr
