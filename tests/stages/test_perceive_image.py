"""`edgegrasp perceive-image` on a frame written as files the way RealSense tools write them (8-bit colour
PNG, 16-bit millimetre depth PNG, 0 = no depth): a dark-suite scene of the active-stereo sensor, so
some objects have no depth at all and are found by the outline route."""

from __future__ import annotations

import json
import subprocess
import sys

import cv2
import numpy as np
import pyarrow.parquet as pq
import pytest

CLI = [sys.executable, "-m", "edgegrasp.cli"]


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def frame_files(tmp_path_factory):
    from edgegrasp.camera.calibration import CameraIntrinsics
    from edgegrasp.sim.cell import Cell, add_noise
    from edgegrasp.suites import suite_scenario

    d = tmp_path_factory.mktemp("frame")
    sc = suite_scenario("dark", 0)
    with Cell(sc) as cell:
        frame = add_noise(cell.render(), sc, np.random.default_rng(0))
    cv2.imwrite(str(d / "color.png"), cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2BGR))
    mm = np.where(np.isfinite(frame.depth_m), np.round(frame.depth_m * 1000), 0).astype(np.uint16)
    cv2.imwrite(str(d / "depth.png"), mm)
    np.save(d / "depth.npy", frame.depth_m.astype(np.float32))
    cam = sc.camera
    CameraIntrinsics(cam.K, np.array(cam.dist), (cam.width_px, cam.height_px)).write_json(d / "intrinsics.json")
    (d / "X_BC.json").write_text(json.dumps({"X_BC": sc.X_BC.tolist()}))
    return d, sc, frame


def test_a_users_frame_is_perceived_in_the_base_frame(frame_files, tmp_path):
    d, sc, frame = frame_files
    out = tmp_path / "out"
    r = cli("perceive-image", "--rgb", str(d / "color.png"), "--depth", str(d / "depth.png"), "--intrinsics",
            str(d / "intrinsics.json"), "--X-BC", str(d / "X_BC.json"), "--out", str(out))  # fmt: skip
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert rep["frame"] == "B" and rep["depth_scale_m"] == 0.001 and rep["missing_depth_fraction"] > 0
    t = pq.read_table(out / "detections.parquet")
    assert t.schema.field("x_m").metadata[b"unit"] == b"m" and set(t.column("frame").to_pylist()) == {"B"}
    rows = t.to_pylist()
    # every object of the scene, within 1 cm (the millimetre PNG and the true calibration)
    for o in sc.objects:
        truth = np.array([*o.xy_B_m, sc.table.top_z_B_m + o.size_m[2] / 2])
        err = min(np.linalg.norm(np.array([r["x_m"], r["y_m"], r["z_m"]]) - truth) for r in rows)
        assert err < 0.01, (o.name, err)
    assert len(rows) == len(sc.objects)
    assert "outline" in rep["routes"]  # the black cylinder returns no depth: located from its outline
    assert cv2.imread(str(out / "overlay.png")).shape == frame.rgb.shape
    assert json.loads((out / "table.json").read_text())["image_size_px"] == [640, 480]


def test_float_metres_and_no_X_BC_give_the_camera_frame(frame_files, tmp_path):
    from edgegrasp.frames import inv_X

    d, sc, _ = frame_files
    args = ["--rgb", str(d / "color.png"), "--intrinsics", str(d / "intrinsics.json")]
    b = cli("perceive-image", *args, "--depth", str(d / "depth.npy"), "--X-BC", str(d / "X_BC.json"),
            "--out", str(tmp_path / "b"))  # fmt: skip
    c = cli("perceive-image", *args, "--depth", str(d / "depth.npy"), "--out", str(tmp_path / "c"))
    assert b.returncode == 0 and c.returncode == 0, b.stderr + c.stderr
    assert json.loads(b.stdout)["depth_scale_m"] == 1.0
    tb, tc = pq.read_table(tmp_path / "b" / "detections.parquet"), pq.read_table(tmp_path / "c" / "detections.parquet")
    assert tc.column("frame").to_pylist() == ["C"] * tc.num_rows and tb.num_rows == tc.num_rows
    X_CB = inv_X(sc.X_BC)
    for rb, rc in zip(tb.to_pylist(), tc.to_pylist(), strict=True):
        p_C = X_CB[:3, :3] @ np.array([rb["x_m"], rb["y_m"], rb["z_m"]]) + X_CB[:3, 3]
        assert np.allclose(p_C, [rc["x_m"], rc["y_m"], rc["z_m"]], atol=1e-6)  # the same centre, in C
        assert rb["route"] == rc["route"]


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (["--depth-scale", "1"], "median depth"),
        (["--depth", "nope.png"], "no such file"),
        (["--X-BC", "bad_X.json"], "not a rigid transform"),
        (["--rgb", "small.png"], "px, the intrinsics are for 640x480"),
    ],
)
def test_bad_input_is_one_line_exit_2_and_nothing_written(frame_files, tmp_path, change, message):
    d, _, frame = frame_files
    (d / "bad_X.json").write_text(json.dumps(np.diag([2.0, 1, 1, 1]).tolist()))
    cv2.imwrite(str(d / "small.png"), cv2.resize(frame.rgb, (320, 240)))
    opts = {"--rgb": "color.png", "--depth": "depth.png", "--intrinsics": "intrinsics.json"}
    opts |= dict(zip(change[::2], change[1::2], strict=True))
    args = [a for k, v in opts.items() for a in (k, v if k == "--depth-scale" else str(d / v))]
    out = tmp_path / "out"
    r = cli("perceive-image", *args, "--out", str(out))
    assert r.returncode == 2 and message in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "Traceback" not in r.stderr and not out.exists()
