"""Hand-eye calibration on real data: Tabb & Ahmad Yousef's dataset 1 (eye-in-hand, 88 views)."""

import json
import subprocess
import sys

import numpy as np
import pytest

from edgegrasp.camera.board import BoardSpec
from edgegrasp.camera.calibration import CameraIntrinsics
from edgegrasp.frames import inv_X
from edgegrasp.handeye.solve import HandEyeConfig, HandEyeView, opencv_methods, pose_difference, solve
from edgegrasp.handeye.views import read_poses, views_from_images, write_poses

BOARD = BoardSpec.parse("chessboard:8x6:0.0285")
# Tabb's intrinsics (shared/data/README.md)
K = np.array([[1081.59, 0, 317.249], [0, 1083.49, 245.791], [0, 0, 1]])
DIST = np.array([-0.223875, 0.164635, 1.35341e-4, 9.67829e-4, -0.0108216])


@pytest.fixture(scope="module")
def tabb(shared_data, tmp_path_factory):
    """The dataset converted to our inputs: robot_cali.txt holds B_i = X_GB in mm -> X_BG in metres."""
    d = shared_data / "tabb_rwhec_ds1"
    vals = [float(x) for x in (d / "robot_cali.txt").read_text().split()]
    n = int(vals[0])
    mats = np.array(vals[1:]).reshape(n, 4, 4)
    poses = {}
    for i in range(n):
        B = mats[i].copy()
        B[:3, 3] /= 1000.0
        poses[f"image{i:02d}.png"] = inv_X(B)
    tmp = tmp_path_factory.mktemp("tabb")
    write_poses(tmp / "poses.csv", poses)
    intr = CameraIntrinsics(K, DIST, (640, 480))
    intr.write_json(tmp / "intrinsics.json")
    ref = (d / "reference_opencv_extra" / "rwhe_AA_RPI" / "transformations.txt").read_text().split()
    X = np.array([float(v) for v in ref[1:17]]).reshape(4, 4)  # base -> world(board): X_KB, mm
    Z = np.array([float(v) for v in ref[19:35]]).reshape(4, 4)  # hand -> camera: X_CG, mm
    X[:3, 3] /= 1000
    Z[:3, 3] /= 1000
    views, rejected, _ = views_from_images(d, read_poses(tmp / "poses.csv"), intr, BOARD, "eye-in-hand")
    rep = solve(views, K, DIST, HandEyeConfig(setup="eye-in-hand"), rejected)
    return {"dir": d, "tmp": tmp, "views": views, "rep": rep, "X_GC": inv_X(Z), "X_BK": inv_X(X)}


def test_refined_result_is_closer_to_tabb_than_plain_opencv(tabb):
    rep = tabb["rep"]
    assert rep.chosen.startswith("refined")
    rot, trans = pose_difference(rep.X_MC, tabb["X_GC"])
    assert rot < 0.1 and trans < 0.010, (rot, trans)  # measured: 0.04 deg, 4.2 mm
    w_rot, w_trans = pose_difference(rep.X_NK, tabb["X_BK"])
    assert w_rot < 0.3 and w_trans < 0.010
    by_name = {m.name: m for m in rep.methods}
    for name in ("shah", "li"):
        assert trans < pose_difference(by_name[name].X_MC, tabb["X_GC"])[1]
    assert rep.reprojection_rms_px < min(m.reprojection_rms_px for m in rep.methods if not m.name.startswith("refined"))


def test_every_reported_method_within_opencv_tolerance_or_flagged(tabb):
    """OpenCV's regression tolerance (1 deg, 50 mm) for the methods that are accurate here; the two
    whose linear formulations land further away with our detections are reported with their distance
    (Andreff ~52 mm, Li ~68 mm): we assert what we measured, not the tolerance. Every method carries its
    own leave-one-out spread, and the linear methods' distance to Tabb is several times that spread: a
    bias of the formulation, not noise, which is why the refined result is the one to use."""
    for m in tabb["rep"].methods:
        rot, trans = pose_difference(m.X_MC, tabb["X_GC"])
        limit = 0.075 if m.name in ("andreff", "li") else 0.050
        assert m.failed or (rot < 1.0 and trans < limit), (m.name, rot, trans)
        assert np.isfinite(m.loo_spread_deg) and 0 < m.loo_spread_m < 0.05, (m.name, m.loo_spread_m)
        if not m.name.startswith("refined"):
            assert trans > 2 * m.loo_spread_m, (m.name, trans, m.loo_spread_m)


def test_linear_methods_on_tabbs_own_camera_poses(tabb):
    """The same OpenCV methods fed Tabb's per-image camera poses (cali.txt) instead of our detections:
    the spread of answers is a property of the linear formulations (measured with OpenCV 5.1: Andreff
    ~50 mm, Daniilidis ~51 mm, Li ~55 mm from Tabb's solution), not of our corner detection."""
    cali = {}
    for line in (tabb["dir"] / "reference_opencv_extra" / "cali.txt").read_text().splitlines()[1:]:
        f = line.split()
        if len(f) < 22:
            continue
        v = np.array([float(x) for x in f[1:]])
        X = np.eye(4)
        X[:3, :3] = v[9:18].reshape(3, 3)
        X[:3, 3] = v[18:21] / 1000.0
        cali[f"image{int(f[0][5:-4]):02d}.png"] = X
    views = [HandEyeView(v.name, v.X_BG, cali[v.name], v.corners_px, v.board_pts_m) for v in tabb["views"]]
    ours = {v.name: v.X_CK for v in tabb["views"]}
    d = np.array([pose_difference(ours[v.name], v.X_CK) for v in views])
    assert np.median(d[:, 0]) < 0.1 and np.median(d[:, 1]) < 0.001  # our PnP agrees with Tabb's per-image poses
    sols = opencv_methods(views, "eye-in-hand")
    dist_mm = {n: pose_difference(H, tabb["X_GC"])[1] * 1000 for n, (H, _) in sols.items()}
    assert all(30 < t < 60 for t in dist_mm.values()), dist_mm
    assert max(dist_mm.values()) > 50  # OpenCV's tolerance does not hold for every method even on Tabb's poses


def test_daniilidis_failure_in_millimetres_is_detected(tabb):
    """The known failure: OpenCV's Daniilidis on this set with translations in mm (27 deg, 2.3 m)."""
    mm = [
        HandEyeView(v.name, np.block([[v.X_BG[:3, :3], v.X_BG[:3, 3:] * 1000], [np.zeros((1, 3)), np.ones((1, 1))]]),
                    np.block([[v.X_CK[:3, :3], v.X_CK[:3, 3:] * 1000], [np.zeros((1, 3)), np.ones((1, 1))]]),
                    v.corners_px, v.board_pts_m * 1000)
        for v in tabb["views"]
    ]  # fmt: skip
    H, _ = opencv_methods(mm, "eye-in-hand")["daniilidis"]
    H[:3, 3] /= 1000
    assert pose_difference(H, tabb["X_GC"])[0] > 10  # it really fails
    rep = solve(mm, K, DIST, HandEyeConfig(setup="eye-in-hand"))
    dan = next(m for m in rep.methods if m.name == "daniilidis")
    assert dan.failed and "failed" in dan.note and not rep.chosen.startswith("daniilidis")
    assert any("millimetres" in w for w in rep.warnings)


def test_sample_order_does_not_change_the_result(tabb):
    views = list(tabb["views"])[:30]
    a = solve(views, K, DIST, HandEyeConfig(setup="eye-in-hand", loo_groups=5))
    rng = np.random.default_rng(0)
    b = solve(
        [views[i] for i in rng.permutation(len(views))], K, DIST, HandEyeConfig(setup="eye-in-hand", loo_groups=5)
    )
    assert a.chosen == b.chosen and np.allclose(a.X_MC, b.X_MC, atol=1e-12)


def test_inverted_poses_are_flagged(tabb):
    views = list(tabb["views"])[:30]
    inverted = [HandEyeView(v.name, inv_X(v.X_BG), v.X_CK, v.corners_px, v.board_pts_m) for v in views]
    with pytest.raises(ValueError, match="inverted, the poses fit"):
        solve(inverted, K, DIST, HandEyeConfig(setup="eye-in-hand", loo_groups=3))


def test_degenerate_motion_is_refused(tabb):
    v0 = tabb["views"][0]
    from edgegrasp.frames import make_X, rot_z

    same_axis = [
        HandEyeView(f"v{i}", v0.X_BG @ make_X(rot_z(0.2 * i), np.zeros(3)), v0.X_CK, v0.corners_px, v0.board_pts_m)
        for i in range(6)
    ]
    with pytest.raises(ValueError, match="degenerate motion"):
        solve(same_axis, K, DIST, HandEyeConfig(setup="eye-in-hand"))
    with pytest.raises(ValueError, match="at least 3"):
        solve(tabb["views"][:2], K, DIST)


def test_cli_and_bad_input(tabb, tmp_path):
    cli = [sys.executable, "-m", "edgegrasp.cli", "calibrate-handeye"]
    base = [
        "--images",
        str(tabb["dir"]),
        "--intrinsics",
        str(tabb["tmp"] / "intrinsics.json"),
        "--board",
        "chessboard:8x6:0.0285",
        "--setup",
        "eye-in-hand",
    ]
    # a subset of images as its own folder keeps the CLI run short
    sub = tmp_path / "imgs"
    sub.mkdir()
    lines = (tabb["tmp"] / "poses.csv").read_text().splitlines()
    keep = lines[:1] + lines[1:41:2]
    for ln in keep[1:]:
        (sub / ln.split(",")[0]).symlink_to(tabb["dir"] / ln.split(",")[0])
    (tmp_path / "poses.csv").write_text("\n".join(keep) + "\n")
    args = [*base, "--poses", str(tmp_path / "poses.csv")]
    args[1] = str(sub)
    r = subprocess.run([*cli, *args, "--out", str(tmp_path / "out")], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    out = json.loads((tmp_path / "out" / "handeye.json").read_text())
    assert out["setup"] == "eye-in-hand" and np.array(out["X_GC"]).shape == (4, 4) and len(out["methods"]) == 8
    assert (tmp_path / "out" / "views.parquet").is_file() and (tmp_path / "out" / "handeye.mcap").is_file()

    def bad(poses_text: str, needle: str, images: str | None = None) -> None:
        p = tmp_path / "bad.csv"
        p.write_text(poses_text)
        a = [*args]
        a[a.index("--poses") + 1] = str(p)
        if images:
            a[1] = images
        r = subprocess.run([*cli, *a, "--out", str(tmp_path / "o2")], capture_output=True, text=True, timeout=120)
        assert r.returncode == 2 and r.stderr.count("\n") == 1 and needle in r.stderr, r.stderr
        assert not (tmp_path / "o2").exists()

    header = lines[0]
    bad("\n".join(keep[:-1]) + "\n", "count mismatch")
    bad("\n".join([*keep, "nosuch.png,0,0,0,0,0,0,1"]) + "\n", "not in")
    bad(header + "\n" + keep[1].rsplit(",", 1)[0] + ",nan\n", "NaN")
    bad(header + "\n" + ",".join([*keep[1].split(",")[:4], "0.5", "0.5", "0.5", "0.9"]) + "\n", "not a rigid pose")
    bad("a,b\n1,2\n", "header")
