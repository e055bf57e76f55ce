"""The recording layer: run directories, MCAP write-then-read of every message type, crash recovery."""

import json
import shutil
import time

import numpy as np
import pytest
from foxglove import messages as fm

from edgegrasp.frames import make_X, rpy_to_R
from edgegrasp.recording import tables
from edgegrasp.recording.layout import RunDir
from edgegrasp.recording.mcap_io import (
    Recorder,
    decode,
    image_array,
    image_view,
    read_messages,
    recover,
    scan,
    summary_counts,
)


def test_run_dir_contract(tmp_path):
    run = RunDir.create(tmp_path / "r", {"seed": 3})
    (tmp_path / "r" / "a.bin").write_bytes(b"abc")
    run.register("stage1", ["a.bin"])
    again = RunDir.open(tmp_path / "r")
    assert again.info["scenario"] == {"seed": 3} and again.info["stages"]["stage1"][0]["bytes"] == 3
    assert again.verify() == []
    (tmp_path / "r" / "a.bin").write_bytes(b"abd")
    assert "changed" in again.verify()[0]
    info = json.loads((tmp_path / "r" / "meta" / "info.json").read_text())
    info["format_version"] = 99
    (tmp_path / "r" / "meta" / "info.json").write_text(json.dumps(info))
    with pytest.raises(ValueError, match="format version 99 is not supported"):
        RunDir.open(tmp_path / "r")
    with pytest.raises(ValueError, match="not an edgegrasp run"):
        RunDir.open(tmp_path / "nothing")


def _write_all(path, flush_every=64, compression="zstd"):
    rgb = np.random.default_rng(0).integers(0, 255, (48, 64, 3), dtype=np.uint8)
    depth = np.linspace(0.5, 1.5, 48 * 64, dtype=np.float32).reshape(48, 64)
    K = np.array([[60.0, 0, 32], [0, 60.0, 24], [0, 0, 1]])
    X = make_X(rpy_to_R(np.array([0.1, 0.2, 0.3])), np.array([1.0, 2.0, 3.0]))
    with Recorder(path, flush_every, compression=compression) as rec:
        for i in range(3):
            t = i * 100
            rec.image_rgb("/camera/image", rgb, "camera", t)
            rec.image_depth("/camera/depth", depth, "camera", t)
            rec.camera_calibration("/camera/calibration", K, np.array([0.1, 0, 0, 0, 0]), (64, 48), "camera", t)
            rec.transform("world", "camera", X, t)
            rec.point_cloud("/cloud", np.ones((5, 3)), "world", t)
            cube = fm.CubePrimitive(size=fm.Vector3(x=1, y=1, z=1))
            rec.scene("/scene", [fm.SceneEntity(frame_id="world", id="c", cubes=[cube])], t)
            circle = fm.CircleAnnotation(position=fm.Point2(x=3, y=4), diameter=5)
            rec.annotations("/camera/annotations", fm.ImageAnnotations(circles=[circle]), t)
            rec.record(
                "/capture/frame",
                {"index": i, "kind": "scene"},
                t,
                {"title": "edgegrasp.CaptureFrame", "type": "object"},
            )
    return rgb, depth, K, X


def test_every_message_type_round_trips(tmp_path):
    path = tmp_path / "a.mcap"
    rgb, depth, K, X = _write_all(path)
    assert not (tmp_path / "a.mcap.tmp").exists()
    counts = summary_counts(path)
    assert counts == {
        "/camera/image": ("foxglove.RawImage", 3), "/camera/depth": ("foxglove.RawImage", 3),
        "/camera/calibration": ("foxglove.CameraCalibration", 3), "/tf": ("foxglove.FrameTransform", 3),
        "/cloud": ("foxglove.PointCloud", 3), "/scene": ("foxglove.SceneUpdate", 3),
        "/camera/annotations": ("foxglove.ImageAnnotations", 3), "/capture/frame": ("edgegrasp.CaptureFrame", 3),
    }  # fmt: skip
    seen = {}
    for topic, _schema, _t, msg in read_messages(path):
        seen.setdefault(topic, msg)
    img = seen["/camera/image"]
    assert (img.width, img.height, img.encoding, img.frame_id) == (64, 48, "rgb8", "camera")
    assert np.array_equal(np.frombuffer(img.data, np.uint8).reshape(48, 64, 3), rgb)
    d = seen["/camera/depth"]
    assert d.encoding == "32FC1" and np.array_equal(np.frombuffer(d.data, "<f4").reshape(48, 64), depth)
    cal = seen["/camera/calibration"]
    assert (
        np.allclose(np.array(cal.K).reshape(3, 3), K)
        and cal.distortion_model == "plumb_bob"
        and cal.frame_id == "camera"
    )
    tf = seen["/tf"]
    assert (tf.parent_frame_id, tf.child_frame_id) == ("world", "camera")
    assert np.allclose([tf.translation.x, tf.translation.y, tf.translation.z], X[:3, 3])
    assert np.frombuffer(seen["/cloud"].data, "<f4").size == 15
    assert seen["/scene"].entities[0].id == "c" and seen["/camera/annotations"].circles[0].diameter == 5
    assert seen["/capture/frame"] == {"index": 0, "kind": "scene"}


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_the_lean_scan_reads_what_the_mcap_library_reads(tmp_path, compression):
    """scan (one read, views into the file) gives the library reader's messages, in order, byte for
    byte; decode gives its decoded messages; image_view gives the arrays without decoding."""
    path = tmp_path / "a.mcap"
    rgb, depth, _, _ = _write_all(path, flush_every=5, compression=compression)
    msgs, complete = scan(path)
    lib = list(read_messages(path, decode=False))
    assert complete and len(msgs) == len(lib) == 24
    assert [(m.topic, m.schema.name if m.schema else "", m.log_time_ns, bytes(m.data)) for m in msgs] == lib
    for m, (_, _, _, ref) in zip(msgs, read_messages(path), strict=True):
        got = decode(m)
        assert got == ref if isinstance(ref, dict) else got.SerializeToString() == ref.SerializeToString()
    images = {m.topic: image_view(m) for m in msgs if m.topic in ("/camera/image", "/camera/depth")}
    assert np.array_equal(images["/camera/image"], rgb) and np.array_equal(images["/camera/depth"], depth)
    assert np.array_equal(images["/camera/depth"], image_array(decode(msgs[1])))
    with pytest.raises(ValueError, match=r"not a foxglove\.RawImage"):
        image_view(next(m for m in msgs if m.topic == "/tf"))
    (tmp_path / "junk.mcap").write_bytes(b"not an mcap file at all")
    with pytest.raises(ValueError, match="not an MCAP file"):
        scan(tmp_path / "junk.mcap")


def test_crash_leaves_only_a_recoverable_temp_file(tmp_path):
    path = tmp_path / "crash.mcap"
    with pytest.raises(RuntimeError), Recorder(path, flush_every=1) as rec:
        for i in range(4):
            rec.record("/r", {"i": i}, i)
        raise RuntimeError("simulated crash")
    assert not path.exists() and (tmp_path / "crash.mcap.tmp").exists()
    msgs, _ = recover(tmp_path / "crash.mcap.tmp")
    assert [json.loads(m[3])["i"] for m in msgs] == [0, 1, 2, 3]


def test_killed_writer_loses_at_most_the_last_flush(tmp_path):
    path = tmp_path / "k.mcap"
    rec = Recorder(path, flush_every=1)  # flush after every message
    for i in range(10):
        rec.record("/r", {"i": i}, i)
    shutil.copy(rec.tmp, tmp_path / "snapshot.mcap")  # the file as a crash would leave it: no summary
    rec.close()
    with pytest.raises(ValueError, match="no summary"):
        summary_counts(tmp_path / "snapshot.mcap")
    msgs, complete = recover(tmp_path / "snapshot.mcap")
    assert len(msgs) == 10 and not complete


def test_truncated_mid_chunk_recovers_the_prefix(tmp_path):
    path = tmp_path / "t.mcap"
    _write_all(path, flush_every=1)  # a chunk per message: the granularity a crash loses
    blob = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(blob[: int(len(blob) * 0.6)])
    msgs, complete = recover(cut)
    assert not complete and 0 < len(msgs) < 24
    full, complete_full = recover(path)
    assert complete_full and len(full) == 24
    assert [m[:3] for m in msgs] == [m[:3] for m in full[: len(msgs)]]


def test_parquet_tables_round_trip_with_units(tmp_path):
    t = tables.table({"x_m": np.array([1.0, 2.0]), "name": ["a", "b"]}, units={"x_m": "m"}, metadata={"frame": "B"})
    p = tables.write(tmp_path / "t.parquet", t)
    import pyarrow.parquet as pq

    back = pq.read_table(p)
    assert back.equals(t) and tables.units_of(back) == {"x_m": "m"}
    assert back.schema.metadata[b"frame"] == b"B" and not list(tmp_path.glob(".*tmp"))


@pytest.mark.parametrize("compression", ["zstd", "none", "lz4"])
def test_the_same_messages_give_the_same_file_byte_for_byte(tmp_path, compression):
    """Chunks close by message count, not wall time: a rerun writes an identical file."""
    rgb = np.random.default_rng(1).integers(0, 255, (48, 64, 3), dtype=np.uint8)
    paths = []
    for k in range(2):
        path = tmp_path / f"{compression}_{k}.mcap"
        with Recorder(path, flush_every=5, compression=compression) as rec:
            for i in range(23):
                rec.image_rgb("/camera/image", rgb, "camera", i)
                rec.record("/r", {"i": i}, i)
                if k == 1 and i == 11 and compression == "zstd":
                    time.sleep(1.1)  # a pause that a wall-clock flush would turn into a chunk boundary
        paths.append(path)
    assert paths[0].read_bytes() == paths[1].read_bytes()
    assert summary_counts(paths[0])["/r"] == ("edgegrasp.r", 23)


def test_an_unknown_compression_is_refused(tmp_path):
    with pytest.raises(ValueError, match="unknown MCAP compression 'gzip'"):
        Recorder(tmp_path / "x.mcap", compression="gzip")
    assert not list(tmp_path.iterdir())
