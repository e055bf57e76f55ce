"""Chunked Monte Carlo: validation, determinism, exact merges, cache keys."""

import numpy as np
import pytest

from edgegrasp.arm.spec import default_arm
from edgegrasp.workspace.analysis import run_chunks
from edgegrasp.workspace.sampling import (
    ChunkExtrema,
    WorkspaceConfig,
    chunk_key,
    compute_chunk,
    make_grids,
    reduce_points,
    sample_joint_angles,
    sample_points,
)
from edgegrasp.workspace.store import ChunkStore


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"samples": 0}, "samples"),
        ({"samples": -5}, "samples"),
        ({"layers": 0}, "layers"),
        ({"sectors": 0}, "sectors"),
        ({"chunk_size": -1}, "chunk_size"),
        ({"point": "elbow"}, "point"),
        ({"fit": "spline"}, "fit"),
        ({"pseudo_factor": 0.0}, "pseudo_factor"),
    ],
)
def test_config_rejects_bad_values(kwargs, needle):
    with pytest.raises(ValueError, match=needle):
        WorkspaceConfig(**kwargs)


@pytest.mark.parametrize("n", [1, 7, 1000, 499_999, 500_000, 4_000_001, 12_000_000])
def test_auto_chunks_cover_the_samples(n):
    cfg = WorkspaceConfig(samples=n)
    sizes = [cfg.chunk_samples(i) for i in range(cfg.n_chunks)]
    assert sum(sizes) == n and min(sizes) > 0 and max(sizes) <= 1_000_000
    if n >= 8:
        assert cfg.n_chunks % 4 == 0  # N/4 and N/2 fall on chunk boundaries


def test_joint_samples_within_limits_and_per_chunk_streams():
    spec = default_arm()
    q = sample_joint_angles(spec, 100_000, seed=1, chunk_index=0)
    assert q.dtype == np.float32 and q.shape == (100_000, 6)
    assert np.all(q >= spec.lower_rad.astype(np.float32)) and np.all(q <= spec.upper_rad.astype(np.float32))
    # uniform over each range: means near the middle
    assert np.allclose(q.mean(axis=0), 0.5 * (spec.lower_rad + spec.upper_rad), atol=0.02)
    assert not np.array_equal(q, sample_joint_angles(spec, 100_000, seed=1, chunk_index=1))
    assert np.array_equal(q, sample_joint_angles(spec, 100_000, seed=1, chunk_index=0))


def test_merge_equals_reduce_of_the_union():
    spec = default_arm()
    cfg = WorkspaceConfig(samples=200_000, chunk_size=100_000)
    g = make_grids(spec, cfg)
    a, b = sample_points(spec, cfg, 0), sample_points(spec, cfg, 1)
    whole = reduce_points(*(np.concatenate([u, v]) for u, v in zip(a, b, strict=True)), g)
    merged = reduce_points(*a, g).merge(reduce_points(*b, g))
    for name in ("outer_rho", "inner_rho", "count", "cells", "voxels"):
        assert np.array_equal(getattr(whole, name), getattr(merged, name)), name
    assert np.array_equal(whole.outer_xyz, merged.outer_xyz, equal_nan=True)
    assert np.array_equal(whole.inner_xyz, merged.inner_xyz, equal_nan=True)
    assert whole.samples == merged.samples == 200_000


def test_extreme_points_are_the_extremes():
    spec = default_arm()
    cfg = WorkspaceConfig(samples=50_000)
    g = make_grids(spec, cfg)
    x, y, z = sample_points(spec, cfg, 0)
    ext = reduce_points(x, y, z, g)
    k = np.flatnonzero(np.isfinite(ext.outer_rho))
    assert np.allclose(np.hypot(ext.outer_xyz[k, 0], ext.outer_xyz[k, 1]), ext.outer_rho[k], atol=1e-6)
    assert ext.outer_rho[k].max() == pytest.approx(np.hypot(x, y).max())
    assert ext.count.sum() == len(x)


def test_chunks_are_deterministic_across_workers_and_serialise(tmp_path):
    spec = default_arm()
    cfg = WorkspaceConfig(samples=400_000)
    one, _ = run_chunks(spec, cfg, None, workers=1)
    two, _ = run_chunks(spec, cfg, None, workers=2)
    assert [c.to_bytes() for c in one] == [c.to_bytes() for c in two]
    back = ChunkExtrema.from_bytes(one[0].to_bytes())
    assert back.to_bytes() == one[0].to_bytes()
    store = ChunkStore(tmp_path)
    _, stats = run_chunks(spec, cfg, store, workers=2)
    assert stats == {"computed": 4, "reused": 0}
    again, stats = run_chunks(spec, cfg, store, workers=2)
    assert stats == {"computed": 0, "reused": 4}
    assert [c.to_bytes() for c in again] == [c.to_bytes() for c in one]


def test_corrupt_chunk_file_is_recomputed(tmp_path):
    spec = default_arm()
    cfg = WorkspaceConfig(samples=40_000)
    store = ChunkStore(tmp_path)
    run_chunks(spec, cfg, store)
    store.path(chunk_key(spec, cfg, 0)).write_bytes(b"not a chunk")
    good = store.path(chunk_key(spec, cfg, 1)).read_bytes()
    store.path(chunk_key(spec, cfg, 1)).write_bytes(good[: len(good) // 2])  # a write cut short: BadZipFile
    chunks, stats = run_chunks(spec, cfg, store)
    assert stats == {"computed": 2, "reused": 2}
    assert chunks[0].to_bytes() == compute_chunk(spec, cfg, 0).to_bytes()
    assert chunks[1].to_bytes() == good and store.path(chunk_key(spec, cfg, 1)).read_bytes() == good


def test_chunk_key_depends_on_what_matters():
    right, left = default_arm("right"), default_arm("left")
    cfg = WorkspaceConfig(samples=1_000_000, seed=1)
    k = chunk_key(right, cfg, 0)
    assert k == chunk_key(right, WorkspaceConfig(samples=1_000_000, seed=1), 0)
    assert k != chunk_key(left, cfg, 0)
    assert k != chunk_key(right, cfg, 1)
    assert k != chunk_key(right, WorkspaceConfig(samples=1_000_000, seed=2), 0)
    assert k != chunk_key(right, WorkspaceConfig(samples=1_000_000, seed=1, chunk_size=500_000), 0)
    assert k != chunk_key(right, WorkspaceConfig(samples=1_000_000, seed=1, point="tcp"), 0)
    # fit and pseudo settings act after the merge: same chunks
    assert k == chunk_key(right, WorkspaceConfig(samples=1_000_000, seed=1, fit="paper", pseudo_factor=5), 0)


def test_chunk_index_out_of_range():
    with pytest.raises(ValueError, match="chunk index"):
        compute_chunk(default_arm(), WorkspaceConfig(samples=10), 99)
