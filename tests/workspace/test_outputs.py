"""The written analysis: files, schemas with units, determinism, atomicity, the full cloud."""

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from edgegrasp.workspace.run import ReachConfig, run_workspace
from edgegrasp.workspace.sampling import WorkspaceConfig
from edgegrasp.workspace.store import ChunkStore

SMALL_REACH = ReachConfig(x_range_m=(0.2, 0.3), y_range_m=(-0.1, 0.0), step_m=0.05, object_yaw_samples=2)
DETERMINISTIC = ["boundary.parquet", "fit.json", "voxels.parquet", "reachability.parquet", "layers.png", "layer_12.png"]


def _summary_without_run(folder: Path) -> dict:
    s = json.loads((folder / "summary.json").read_text())
    s.pop("run")
    return s


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("ws")
    cfg = WorkspaceConfig(samples=400_000, seed=5)
    store = ChunkStore(root / "cache")
    first = run_workspace("right", cfg, root / "a", store, reach=SMALL_REACH)
    second = run_workspace("right", cfg, root / "b", store, reach=SMALL_REACH)
    fresh = run_workspace("right", cfg, root / "c", None, workers=1, reach=SMALL_REACH)
    return root, first, second, fresh


def test_files_and_schema(runs):
    root, first, *_ = runs
    folder = root / "a"
    for name in [*DETERMINISTIC, "summary.json", "cloud_projections.png", "reachability.png"]:
        assert (folder / name).is_file(), name
    t = pq.read_table(folder / "boundary.parquet")
    assert t.column_names == ["layer", "sector", "kind", "x_m", "y_m", "z_m", "rho_m", "angle_rad", "pseudo"]
    assert t.schema.field("x_m").metadata[b"unit"] == b"m"
    assert t.schema.field("angle_rad").metadata[b"unit"] == b"rad"
    assert set(t.column("kind").to_pylist()) == {"inner", "outer"}
    s = json.loads((folder / "summary.json").read_text())
    assert s["samples"] == 400_000 and s["seed"] == 5 and len(s["area_m2"]) == 25
    assert s["volume_m3"] > 0.3 and s["checks"]["inside_shell"] is True
    assert len(s["layer_z_ranges_m"]) == 25 and "timings_s" in s["run"]
    fit = json.loads((folder / "fit.json").read_text())
    assert len(fit["layers"]) == 25 and fit["layers"][12]["outer"]["pieces"]
    r = pq.read_table(folder / "reachability.parquet")
    assert r.num_rows == 3 * 3 and r.schema.field("x_m").metadata[b"unit"] == b"m"
    assert first["right"]["chunks_computed"] == 4


def test_rerun_reuses_chunks_and_is_bit_identical(runs):
    root, _, second, _ = runs
    assert second["right"]["chunks_reused"] == 4 and second["right"]["chunks_computed"] == 0
    for other in ("b", "c"):
        for name in DETERMINISTIC:
            assert (root / "a" / name).read_bytes() == (root / other / name).read_bytes(), (other, name)
        assert _summary_without_run(root / "a") == _summary_without_run(root / other)


def test_unwritable_output_leaves_nothing(tmp_path):
    blocked = tmp_path / "file"
    blocked.write_text("x")
    with pytest.raises(OSError):
        run_workspace("right", WorkspaceConfig(samples=1000), blocked / "out", None, reach=None, plots=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


def test_failure_midway_leaves_no_partial_folder(tmp_path, monkeypatch):
    import edgegrasp.workspace.run as run_mod

    def boom(*a, **k):
        raise RuntimeError("disk full")

    monkeypatch.setattr(run_mod, "write_summary", boom)
    with pytest.raises(RuntimeError):
        run_workspace("right", WorkspaceConfig(samples=1000), tmp_path / "out", None, reach=None, plots=False)
    assert list(tmp_path.iterdir()) == []


def test_keep_points_writes_parquet_and_mcap(tmp_path):
    from mcap.reader import make_reader

    cfg = WorkspaceConfig(samples=40_000)
    run_workspace("left", cfg, tmp_path / "out", None, keep_points=True, reach=None, plots=False)
    cloud = pq.read_table(tmp_path / "out" / "cloud.parquet")
    assert cloud.num_rows == 40_000 and cloud.schema.field("x_m").type == "float"
    r = np.linalg.norm(np.stack([cloud.column(n).to_numpy() for n in ("x_m", "y_m", "z_m")], axis=1), axis=1)
    assert r.max() <= 0.518 + 1e-6
    with open(tmp_path / "out" / "cloud.mcap", "rb") as f:
        reader = make_reader(f)
        msgs = list(reader.iter_messages())
        assert reader.get_summary() is not None
    assert len(msgs) == cfg.n_chunks
    schema, channel, message = msgs[0]
    assert schema.name == "foxglove.PointCloud" and channel.topic == "/workspace/cloud"
    assert len(message.data) > 10_000 * 12  # a chunk's points, 12 bytes each


def test_dual_run_layout(tmp_path):
    rep = run_workspace("dual", WorkspaceConfig(samples=200_000), tmp_path / "d", None, reach=None, plots=True)
    for sub in ("right", "left", "dual"):
        assert (tmp_path / "d" / sub / "summary.json").is_file()
    assert (tmp_path / "d" / "dual" / "dual.png").is_file()
    s = json.loads((tmp_path / "d" / "dual" / "summary.json").read_text())
    assert s["frame"] == "T" and s["volume_m3"] == pytest.approx(rep["cooperative_volume_m3"])
