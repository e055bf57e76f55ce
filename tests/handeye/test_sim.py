"""Eye-to-hand calibration in the simulated cell against ground truth (the issue's acceptance)."""

import json

import numpy as np
import pytest

from edgegrasp.handeye.solve import pose_difference
from edgegrasp.handeye.transform import pixels_to_base_on_plane, pixels_to_base_with_depth
from edgegrasp.recording.mcap_io import summary_counts
from edgegrasp.stages.handeye import handeye_run


@pytest.fixture(scope="module")
def handeye(sim_run):
    rep, errors = handeye_run(str(sim_run["run"].root))
    return rep, errors


def test_handeye_against_ground_truth(handeye, sim_run):
    rep, err = handeye
    assert err["X_BC_rotation_deg"] < 0.1 and err["X_BC_translation_m"] < 0.001, err  # measured 0.073 deg, 0.70 mm
    assert len(rep.views_used) >= 12 and rep.reprojection_rms_px < 0.3
    # the reported spread is consistent with the true error
    assert err["X_BC_rotation_deg"] <= 3 * rep.loo_spread_deg and err["X_BC_translation_m"] <= 3 * rep.loo_spread_m
    assert rep.degeneracy["axis_spread"] > 0.2
    out = sim_run["run"].path("handeye")
    d = json.loads((out / "handeye.json").read_text())
    assert d["setup"] == "eye-to-hand" and np.allclose(d["X_BC"], rep.X_MC) and d["chosen_method"] == rep.chosen
    assert {m["name"] for m in d["methods"]} >= {"tsai", "park", "horaud", "andreff", "daniilidis", "shah", "li"}
    assert summary_counts(out / "handeye.mcap") == {"/tf": ("foxglove.FrameTransform", 1)}


def test_capture_topics(sim_run):
    counts = summary_counts(sim_run["run"].path("handeye_capture.mcap"))
    n = sim_run["scenario"].handeye_views
    assert counts["/camera/image"] == ("foxglove.RawImage", n) and counts["/robot/joint_state"] == (
        "edgegrasp.JointState",
        n,
    )


def test_pixels_to_base(handeye, sim_run):
    """A point on the table, seen by the camera, comes back in B within a millimetre or two."""
    rep, _ = handeye
    sc, intr = sim_run["scenario"], sim_run["intrinsics"]
    from edgegrasp.frames import inv_X
    from edgegrasp.sim.camera import project

    p_B = np.array([[0.25, -0.10, sc.table.top_z_B_m], [0.20, 0.05, sc.table.top_z_B_m]])
    X_CB = inv_X(sc.X_BC)
    uv = project(sc.camera.K, np.array(sc.camera.dist), X_CB, p_B)
    on_plane = pixels_to_base_on_plane(uv, intr, rep.X_MC, np.array([0, 0, 1.0]), sc.table.top_z_B_m)
    assert np.abs(on_plane - p_B).max() < 0.002
    depth = (p_B @ X_CB[:3, :3].T + X_CB[:3, 3])[:, 2]
    assert np.abs(pixels_to_base_with_depth(uv, depth, intr, rep.X_MC) - p_B).max() < 0.002
    assert pose_difference(rep.X_MC, sc.X_BC)[1] < 0.001
