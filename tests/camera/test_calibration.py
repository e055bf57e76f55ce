"""Camera calibration on real images (OpenCV's left*.jpg) against OpenCV's published reference."""

import json
import shutil
import subprocess
import sys

import cv2
import numpy as np
import pytest
import yaml

from edgegrasp.camera.board import BoardSpec, Detection, detect
from edgegrasp.camera.calibration import CameraIntrinsics, View, calibrate, mean_distortion_difference_px
from edgegrasp.camera.images import calibrate_images

# ../shared/data/README.md: OpenCV's regression reference for these 13 views
REF_RMS = 0.196334638034
REF_K = np.array([[532.80992189, 0, 342.4952186], [0, 532.93346422, 233.8879292], [0, 0, 1]])
REF_DIST = np.array([-0.281325576, 0.0291130406, 0.00121234330, -0.000140825372, 0.154865844])
BOARD = BoardSpec.parse("chessboard:9x6:1")


@pytest.fixture(scope="module")
def left(shared_data, tmp_path_factory):
    out = tmp_path_factory.mktemp("calib") / "out"
    intr = calibrate_images(shared_data / "opencv_left_chessboard", BOARD, out)
    return intr, out


def test_matches_opencv_reference(left):
    intr, _ = left
    assert abs(intr.rms_px - REF_RMS) < 0.01
    assert abs(intr.K[0, 0] - REF_K[0, 0]) < 0.5 and abs(intr.K[1, 1] - REF_K[1, 1]) < 0.5
    assert abs(intr.K[0, 2] - REF_K[0, 2]) < 1.0 and abs(intr.K[1, 2] - REF_K[1, 2]) < 1.0
    assert np.abs(intr.dist - REF_DIST).sum() < 0.05
    assert len(intr.views_used) == 13 and intr.views_rejected == ()
    assert set(intr.std_intrinsics) == {"fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"}
    assert 0 < intr.std_intrinsics["fx"] < 2.0  # a real uncertainty, not zero
    assert 0.3 < intr.coverage["fraction_of_cells"] <= 1.0


def test_report_files(left):
    intr, out = left
    d = json.loads((out / "intrinsics.json").read_text())
    for key in ("camera_matrix", "dist_coeffs", "image_size_px", "rms_px", "per_view_rms_px", "std_intrinsics",
                "views_used", "views_rejected"):  # fmt: skip
        assert key in d, key
    back = CameraIntrinsics.read(out / "intrinsics.json")
    assert np.array_equal(back.K, intr.K) and np.array_equal(back.dist, intr.dist)
    fs = cv2.FileStorage(str(out / "intrinsics_opencv.yaml"), cv2.FILE_STORAGE_READ)
    assert np.allclose(fs.getNode("camera_matrix").mat(), intr.K)
    assert np.allclose(fs.getNode("distortion_coefficients").mat().ravel(), intr.dist)
    fs.release()
    ros = yaml.safe_load((out / "camera_info.yaml").read_text())
    assert ros["distortion_model"] == "plumb_bob" and ros["image_width"] == 640
    assert np.allclose(np.array(ros["camera_matrix"]["data"]).reshape(3, 3), intr.K)
    assert len(list((out / "corners").glob("*.png"))) == 13
    assert (out / "reprojection_errors.png").stat().st_size > 10_000
    import pyarrow.parquet as pq

    views = pq.read_table(out / "views.parquet").to_pylist()
    assert len(views) == 13 and all(v["used"] for v in views)


def test_undistortion_maps_agree_with_undistort_points(left):
    intr, _ = left
    m1, m2 = intr.undistort_maps()
    # the map sends each undistorted pixel to where it lies in the distorted image
    u, v = 100, 80
    src = np.array([[[m1[v, u], m2[v, u]]]], np.float64)
    back = cv2.undistortPoints(src, intr.K, intr.dist, P=intr.K).ravel()
    assert np.allclose(back, (u, v), atol=0.01)
    assert intr.undistort(np.zeros((480, 640), np.uint8)).shape == (480, 640)
    assert mean_distortion_difference_px(intr, intr) == 0.0


def _folder_with(shared_data, tmp_path, extra: dict[str, bytes], keep: int = 13):
    d = tmp_path / "imgs"
    d.mkdir()
    for f in sorted((shared_data / "opencv_left_chessboard").glob("*.jpg"))[:keep]:
        shutil.copy(f, d / f.name)
    for name, blob in extra.items():
        (d / name).write_bytes(blob)
    return d


def test_views_without_board_and_unreadable_files_are_listed(shared_data, tmp_path):
    blank = cv2.imencode(".png", np.full((480, 640), 128, np.uint8))[1].tobytes()
    d = _folder_with(shared_data, tmp_path, {"zz_blank.png": blank, "zz_broken.jpg": b"not an image"})
    intr = calibrate_images(d, BOARD, None)
    reasons = dict(intr.views_rejected)
    assert reasons["zz_blank.png"] == "board not found" and reasons["zz_broken.jpg"] == "unreadable image"
    assert len(intr.views_used) == 13


def test_outlier_view_is_dropped(shared_data):
    from edgegrasp.camera.images import detect_folder, list_images

    views, rejected, size, _ = detect_folder(list_images(shared_data / "opencv_left_chessboard"), BOARD)
    rng = np.random.default_rng(0)
    bad = views[3]
    noisy = Detection(
        bad.detection.corners_px + rng.normal(0, 3.0, bad.detection.corners_px.shape).astype(np.float32),
        bad.detection.ids,
    )
    views[3] = View(bad.name, noisy)
    intr = calibrate(views, BOARD, size, rejected=rejected)
    assert bad.name in dict(intr.views_rejected) and "outlier" in dict(intr.views_rejected)[bad.name]
    assert abs(intr.rms_px - REF_RMS) < 0.02


def test_too_few_views_and_empty_folder(shared_data, tmp_path):
    d = _folder_with(shared_data, tmp_path, {}, keep=2)
    with pytest.raises(ValueError, match="only 2 usable views"):
        calibrate_images(d, BOARD, None)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ValueError, match="no images"):
        calibrate_images(empty, BOARD, None)
    with pytest.raises(ValueError, match="found in none"):
        calibrate_images(d, BoardSpec.parse("chessboard:4x11:1"), None)


@pytest.mark.parametrize(
    "spec",
    [
        "chessboard:9x6",
        "chessboard:9by6:1",
        "chessboard:9x6:-1",
        "charuco:8x6:0.03:0.04:DICT_5X5_100",
        "charuco:8x6:0.03:0.02:DICT_NOPE",
        "circles:4x11:0.02",
        "chessboard:1x6:1",
    ],
)
def test_malformed_specs(spec):
    with pytest.raises(ValueError):
        BoardSpec.parse(spec)


def test_spec_round_trip_and_object_points():
    b = BoardSpec.parse("charuco:8x6:0.03:0.022:DICT_5X5_100")
    assert str(b) == "charuco:8x6:0.03:0.022:DICT_5X5_100" and b.n_corners == 7 * 5
    assert np.allclose(b.object_points()[0], (0.03, 0.03, 0))
    c = BoardSpec.parse("chessboard:9x6:0.025")
    assert c.object_points().shape == (54, 3) and np.allclose(c.object_points()[9], (0, 0.025, 0))


def test_charuco_partial_detection():
    b = BoardSpec.parse("charuco:8x6:0.03:0.022:DICT_5X5_100")
    img = b.charuco_board().generateImage((800, 600), marginSize=20)
    H = np.array([[0.9, 0.1, 30], [-0.05, 0.95, 20], [1e-4, 5e-5, 1]])
    warped = cv2.warpPerspective(img, H, (800, 600), borderValue=255)
    warped[:, 550:] = 255  # hide the right part of the board: a partial view
    det = detect(warped, b)
    assert det is not None and 4 <= len(det.ids) < b.n_corners
    assert len(set(det.ids.tolist())) == len(det.ids) and det.ids.max() < b.n_corners


def test_calibrate_camera_cli(shared_data, tmp_path):
    cli = [sys.executable, "-m", "edgegrasp.cli", "calibrate-camera"]
    r = subprocess.run([*cli, "--images", str(shared_data / "opencv_left_chessboard"), "--board", "chessboard:9x6:1",
                        "--out", str(tmp_path / "o")], capture_output=True, text=True, timeout=120)  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert abs(json.loads(r.stdout)["rms_px"] - REF_RMS) < 0.01
    for args, needle in [
        (["--images", str(tmp_path / "nope"), "--board", "chessboard:9x6:1"], "does not exist"),
        (["--images", str(shared_data / "opencv_left_chessboard"), "--board", "chessboard:9x6"], "malformed"),
    ]:
        r = subprocess.run([*cli, *args, "--out", str(tmp_path / "x")], capture_output=True, text=True, timeout=120)
        assert r.returncode == 2 and r.stderr.count("\n") == 1 and needle in r.stderr, r.stderr
    assert not (tmp_path / "x").exists()
