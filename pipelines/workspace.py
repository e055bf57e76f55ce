"""Prefect flow ``workspace``: the offline Monte Carlo workspace analysis as cached, resumable tasks.

Two caches, both plain files, neither a pickle:
- the output folder: when ``out`` already holds this analysis (its ``manifest.json`` names the same
  inputs key and every file matches its sha256; edgegrasp.workspace.run), the flow returns the
  recorded report at once, with no task;
- the chunk store (``edgegrasp.workspace.store``: NumPy ``.npz`` loaded with ``allow_pickle=False``,
  keyed by arm spec hash, seed, chunk index and size, reference point, grid geometry, code version):
  a few large tasks per arm (``chunk_tasks``, a contiguous share of the chunks each) find each chunk
  there or compute and store it as it finishes, and return small records (path, sha256, counts).
Nothing goes through Prefect's result storage (every task has ``persist_result=False``: its default
serializer is a pickle), so nothing in a shared folder can make a worker run code. A killed run
started again reuses every finished chunk and produces the same bytes. Each arm's analysis, the
dual-arm intersection and the final atomic rename are thin tasks over ``edgegrasp.workspace``.

Running the chunks elsewhere: the tasks only need the chunk store path, so a Dask cluster runs them
with ``workspace_flow.with_options(task_runner=DaskTaskRunner(address=...))`` from prefect-dask, given a
store folder that every worker and the flow can reach, e.g. a shared mount (tests/pipelines: a
LocalCluster of 2 worker processes writes the same bytes as a local run).
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from prefect import flow, get_run_logger, task
from prefect.artifacts import create_markdown_artifact
from prefect.cache_policies import NO_CACHE
from prefect.task_runners import ThreadPoolTaskRunner

from edgegrasp.arm.spec import ArmSpec, default_arm
from edgegrasp.safety import check_output, output_folder
from edgegrasp.workspace.analysis import WorkspaceAnalysis, analyse, merge_chunks
from edgegrasp.workspace.dual import cooperative
from edgegrasp.workspace.outputs import write_dual, write_summary
from edgegrasp.workspace.run import (
    ReachConfig,
    arm_specs,
    outputs_key,
    up_to_date,
    write_arm_folder,
    write_manifest,
)
from edgegrasp.workspace.sampling import ChunkExtrema, WorkspaceConfig, chunk_key, compute_chunk, make_grids
from edgegrasp.workspace.store import ChunkStore, default_store_dir


@dataclass(frozen=True)
class ChunkRecord:
    """What a chunk task returns: where the chunk's extrema are (not the arrays), whether the store
    already held them. Never persisted by Prefect: the chunk store is the cache (arrays in npz,
    loaded without pickle), so nothing in a shared folder can make a worker run code."""

    key: str
    path: str
    sha256: str
    samples: int
    reused: bool


@task(cache_policy=NO_CACHE, persist_result=False, task_run_name="chunks-{side}-{first}-{last}")
def chunks_task(side: str, cfg: WorkspaceConfig, first: int, last: int, store: str) -> list[ChunkRecord]:
    """Chunks first .. last - 1 of one arm, each found in the store (checked: it loads, has the grid's
    shapes and sample count) or computed and stored as soon as it is done; returns their records."""
    st = ChunkStore(store)
    spec = default_arm(side)
    grids = make_grids(spec, cfg)
    records = []
    for index in range(first, last):
        key = chunk_key(spec, cfg, index)
        hit = st.get_valid(key, grids, cfg.chunk_samples(index))
        if hit is not None:
            sha = hashlib.sha256(st.path(key).read_bytes()).hexdigest()
            records.append(ChunkRecord(key, str(st.path(key)), sha, hit.samples, True))
            continue
        ch = compute_chunk(spec, cfg, index)
        path, sha = st.put(key, ch)
        records.append(ChunkRecord(key, str(path), sha, ch.samples, False))
    return records


def chunk_ranges(n_chunks: int, tasks: int) -> list[tuple[int, int]]:
    """Contiguous [first, last) shares of n_chunks for ``tasks`` tasks (at most one per chunk)."""
    k = max(1, min(tasks, n_chunks))
    bounds = [round(i * n_chunks / k) for i in range(k + 1)]
    return [(bounds[i], bounds[i + 1]) for i in range(k)]


def _load(record: ChunkRecord, spec: ArmSpec, cfg: WorkspaceConfig, index: int) -> tuple[ChunkExtrema, bool]:
    """The chunk behind a record; recomputed if its file vanished or changed since the task ran."""
    try:
        blob = Path(record.path).read_bytes()
        if hashlib.sha256(blob).hexdigest() == record.sha256:
            return ChunkExtrema.from_bytes(blob), True
    except Exception:  # unreadable in any way: recomputed
        pass
    return compute_chunk(spec, cfg, index), False


@task(task_run_name="analyse-{side}", cache_policy=NO_CACHE, persist_result=False)
def analyse_task(side: str, cfg: WorkspaceConfig, records: list[ChunkRecord]) -> WorkspaceAnalysis:
    """Merge the chunks one at a time (memory flat in N), then analyse."""
    spec = default_arm(side)

    def chunks() -> Iterator[ChunkExtrema]:
        for i, rec in enumerate(records):
            ch, ok = _load(rec, spec, cfg, i)
            if not ok:
                get_run_logger().warning("chunk %d of the %s arm changed in the store; recomputed it", i, side)
            yield ch

    return analyse(spec, cfg, merge_chunks(cfg, chunks()))


@task(task_run_name="write-{side}", cache_policy=NO_CACHE, persist_result=False)
def write_task(
    side: str,
    cfg: WorkspaceConfig,
    an: WorkspaceAnalysis,
    folder: str,
    run: dict,
    reach: ReachConfig | None,
    keep_points: bool,
    plots: bool,
) -> dict:
    timings = write_arm_folder(default_arm(side), cfg, an, Path(folder), reach, keep_points, plots)
    run = {**run, "timings_s": {**run["timings_s"], **timings}}
    write_summary(an, Path(folder), run)
    return run


@task(cache_policy=NO_CACHE, persist_result=False)
def dual_task(right: WorkspaceAnalysis, left: WorkspaceAnalysis, folder: str, plots: bool) -> float:
    from edgegrasp.arm.urdf import LinkGeometry

    torso = LinkGeometry().torso_size_m
    d = cooperative(right, left, default_arm("right"), default_arm("left"))
    write_dual(d, Path(folder), (torso[0], torso[1]), plots)
    return d.volume_m3


def _artifact(report: dict, analyses: dict[str, WorkspaceAnalysis]) -> None:
    lines = [f"# Workspace analysis: {report['arm']} arm, {report['samples']:,} samples, seed {report['seed']}", ""]
    lines.append(f"Output folder: `{report['out']}`")
    lines.append("")
    for side, an in analyses.items():
        r = report[side]
        lines += [
            f"## {side} arm",
            f"- volume {an.volume_fit_m3:.4f} m³ (fits), {an.volume_voxel_m3:.4f} m³ (voxels)",
            f"- chunks computed {r['chunks_computed']}, reused {r['chunks_reused']}",
            f"- inside the analytic shell: {an.checks.get('inside_shell')}",
            f"- outer boundary's distance to the sphere (mm): {an.checks.get('outer_distance_to_sphere_mm')}",
            "",
            "| layer | z_lo (m) | z_hi (m) | area fit (m²) | area grid (m²) | outer RMS (mm) |",
            "| --- | --- | --- | --- | --- | --- |",
        ]
        for L in an.layers:
            rms = f"{1e3 * L.outer_fit.rms_m:.2f}" if L.outer_fit else "-"
            lines.append(
                f"| {L.index} | {L.z_lo_m:.3f} | {L.z_hi_m:.3f} | {L.area_fit_m2:.4f} | {L.area_grid_m2:.4f} | {rms} |"
            )
        lines.append("")
    if "cooperative_volume_m3" in report:
        lines.append(f"Cooperative (dual-arm) volume: {report['cooperative_volume_m3']:.4f} m³")
    create_markdown_artifact("\n".join(lines), key="workspace-summary", description="Workspace analysis summary")


def _up_to_date_artifact(report: dict) -> None:
    lines = [f"# Workspace analysis: {report['arm']} arm, {report['samples']:,} samples, seed {report['seed']}", "",
             f"Output folder: `{report['out']}` was up to date (its manifest names the same inputs and every "
             "file matches its digest): nothing was recomputed.", ""]  # fmt: skip
    for side in ("right", "left"):
        if isinstance(report.get(side), dict):
            lines.append(f"- {side} arm: volume {report[side]['volume_m3']:.4f} m³")
    create_markdown_artifact("\n".join(lines), key="workspace-summary", description="Workspace analysis summary")


@flow(name="workspace", task_runner=ThreadPoolTaskRunner(max_workers=2), persist_result=False)
def workspace_flow(
    samples: int = 500_000,
    seed: int = 0,
    out: str = "recordings/workspace",
    arm: str = "right",
    point: str = "wrist",
    layers: int = 25,
    sectors: int = 120,
    fit: str = "auto",
    pseudo_factor: float = 3.0,
    chunk_size: int = 0,
    cache: str | None = None,
    keep_points: bool = False,
    reach: bool = True,
    plots: bool = True,
    chunk_tasks: int = 2,
) -> dict:
    """The workspace analysis of design/arm.md's arm(s); writes ``out`` atomically, returns a report.
    chunk_tasks: tasks per arm sharing its chunks (the task runner's parallelism; more on a cluster)."""
    cfg = WorkspaceConfig(
        samples=samples, seed=seed, point=point, layers=layers, sectors=sectors,  # type: ignore[arg-type]
        chunk_size=chunk_size, pseudo_factor=pseudo_factor, fit=fit,  # type: ignore[arg-type]
    )  # fmt: skip
    specs = arm_specs(arm)
    store = str(Path(cache) if cache else default_store_dir())
    check_output(out, "workspace", [store])  # before any chunk is submitted
    reach_cfg = ReachConfig() if reach else None
    key = outputs_key(arm, cfg, reach_cfg, keep_points, plots)
    if (done := up_to_date(out, key)) is not None:
        get_run_logger().info("%s is up to date: nothing recomputed", out)
        _up_to_date_artifact(done)
        return done
    t0 = time.perf_counter()
    futures = {
        s.side: [chunks_task.submit(s.side, cfg, a, b, store) for a, b in chunk_ranges(cfg.n_chunks, chunk_tasks)]
        for s in specs
    }
    report: dict = {"out": out, "arm": arm, "samples": samples, "seed": seed}
    analyses: dict[str, WorkspaceAnalysis] = {}
    with output_folder(out, "workspace", [store]) as tmp:
        for spec in specs:
            records = [r for f in futures[spec.side] for r in f.result()]
            reused = sum(1 for r in records if r.reused)
            t1 = time.perf_counter()
            an = analyse_task(spec.side, cfg, records)
            run = {
                "chunks_computed": len(records) - reused,
                "chunks_reused": reused,
                "timings_s": {"chunks": t1 - t0, "analyse": time.perf_counter() - t1, **an.timings_s},
            }
            folder = tmp / spec.side if arm == "dual" else tmp
            run = write_task(spec.side, cfg, an, str(folder), run, reach_cfg, keep_points, plots)
            analyses[spec.side] = an
            report[spec.side] = {
                "volume_m3": an.volume_fit_m3,
                **{k: run[k] for k in ("chunks_computed", "chunks_reused")},
            }
        if arm == "dual":
            report["cooperative_volume_m3"] = dual_task(analyses["right"], analyses["left"], str(tmp / "dual"), plots)
        write_manifest(tmp, key, report)
    _artifact(report, analyses)
    return report
