"""Prefect flows ``replay`` (one recorded run through the downstream stages again, with settings) and
``batch`` (a dataset folder of recordings, replayed in parallel: a process pool here, or an existing
Dask cluster through prefect-dask; one failing recording is listed, not fatal)."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from prefect import flow, get_run_logger, task
from prefect.artifacts import create_markdown_artifact
from prefect.cache_policies import NO_CACHE
from prefect.futures import PrefectFuture
from prefect.task_runners import ProcessPoolTaskRunner

from edgegrasp.safety import check_output, claim_output, write_marker
from edgegrasp.stages.batch import BatchRow, list_recordings, replay_one, write_batch_summary
from edgegrasp.stages.replay import parse_sets, replay
from pipelines.temporary_server import drain_prefect_workers


@flow(name="replay")
def replay_flow(
    run_dir: str, out: str, sets: list[str] | None = None, execute: bool = False, figures: bool = True
) -> dict:
    """Replay run_dir into out with settings like ["perceive.min_height_m=0.01"]."""
    rep = replay(run_dir, out, parse_sets(sets or []), execute, figures)
    changed = rep.changed_stages
    create_markdown_artifact(
        f"# replay of `{run_dir}`\n\nout: `{out}`\n\nsettings: `{rep.settings}`\n\n"
        f"stages whose numbers changed: {', '.join(changed) or 'none'}\n",
        key="replay-summary",
    )
    get_run_logger().info("replayed %s -> %s; changed: %s", run_dir, out, changed or "nothing")
    return {"out": rep.out, "changed_stages": changed}


@task(cache_policy=NO_CACHE, task_run_name="replay-{name}")
def replay_task(src: str, out: str, sets: dict, execute: bool, figures: bool, name: str) -> BatchRow:
    return replay_one(src, out, sets, execute, figures)


def bounded_map(submit: Callable[[Any], PrefectFuture], items: list[Any], limit: int | None) -> list[Any]:
    """submit(item) for every item with at most `limit` futures in flight (None: no limit), results in
    the items' order. The window advances in order: item k + limit is submitted once item k is done."""
    if limit is not None and limit < 1:
        raise ValueError(f"the concurrency limit must be at least 1, got {limit}")
    window = len(items) if limit is None else limit
    futures = [submit(x) for x in items[:window]]
    results = []
    for k in range(len(items)):
        results.append(futures[k].result())
        if k + window < len(items):
            futures.append(submit(items[k + window]))
    return results


def batch_rows(
    dataset: str,
    out: str,
    sets: list[str] | None = None,
    execute: bool = False,
    figures: bool = True,
    limit: int | None = None,
) -> list[BatchRow]:
    """Map the replay over the dataset with the flow's task runner, at most `limit` recordings at once;
    rows in dataset order."""
    runs = list_recordings(dataset)
    parsed = parse_sets(sets or [])

    def submit(r: Path) -> PrefectFuture:
        return replay_task.submit(str(r), str(Path(out) / r.name), parsed, execute, figures, r.name)

    return bounded_map(submit, runs, limit)


@flow(name="batch")
def batch_flow(
    dataset: str,
    out: str,
    sets: list[str] | None = None,
    execute: bool = False,
    figures: bool = True,
    limit: int | None = None,
) -> dict:
    """Replay every recording of dataset into out/<name>/ (at most `limit` at once; None: as many as
    the task runner takes) and write out/batch_summary.parquet. Run it with_options(task_runner=...)
    to choose the pool (see edgegrasp.stages.batch / the CLI). ``out`` is held for the whole batch and
    must be new, empty or an earlier batch's output, outside the dataset (edgegrasp.safety)."""
    with claim_output(out, "batch", [dataset]):
        Path(out).mkdir(parents=True, exist_ok=True)
        write_marker(out, "batch")
        rows = batch_rows(dataset, out, sets, execute, figures, limit)
        path = write_batch_summary(out, rows)
    failed = [r for r in rows if not r.ok]
    lines = [f"# batch `{dataset}`", "", f"{len(rows) - len(failed)}/{len(rows)} recordings replayed", "",
             "| recording | ok | trials | planned | handeye rms (px) | reason |",
             "| --- | --- | --- | --- | --- | --- |"]  # fmt: skip
    for r in rows:
        rms = "-" if r.handeye_rms_px is None else f"{r.handeye_rms_px:.3f}"
        lines.append(f"| {r.recording} | {r.ok} | {r.trials} | {r.planned} | {rms} | {r.reason} |")
    create_markdown_artifact("\n".join(lines) + "\n", key="batch-summary")
    return {"summary": str(path), "recordings": len(rows), "failed": len(failed)}


def check_reachable(address: str, timeout_s: float = 5.0) -> None:
    """ValueError in one line unless a Dask scheduler address (tcp://host:port) accepts a connection."""
    import socket
    from urllib.parse import urlsplit

    try:
        parts = urlsplit(address if "://" in address else f"tcp://{address}")
        scheme, host, port = parts.scheme, parts.hostname, parts.port
    except ValueError:  # e.g. a port that is not a number
        scheme, host, port = "", None, None
    if scheme not in ("tcp", "tls") or not host or not port:
        raise ValueError(f"--dask-address {address!r}: expected tcp://HOST:PORT")
    try:
        socket.create_connection((host, port), timeout=timeout_s).close()
    except OSError as exc:
        why = exc.strerror or type(exc).__name__
        raise ValueError(f"--dask-address {address}: no Dask scheduler answers there ({why})") from None


def run_batch(dataset: str, out: str, workers: int = 2, dask_address: str | None = None,
              sets: list[str] | None = None, execute: bool = False, figures: bool = True) -> dict:  # fmt: skip
    """The batch flow on a local process pool of `workers`, or on the Dask cluster at dask_address with
    at most `workers` recordings in flight."""
    if workers < 1:
        raise ValueError(f"--workers must be at least 1, got {workers}")
    list_recordings(dataset)  # a clear error before Prefect starts
    parse_sets(sets or [])
    check_output(out, "batch", [dataset])
    runner: Any
    if dask_address:
        check_reachable(dask_address)  # before prefect-dask's import (seconds)
        from prefect_dask import DaskTaskRunner

        runner = DaskTaskRunner(address=dask_address)
    else:
        runner = ProcessPoolTaskRunner(max_workers=workers)
    # The workers keep the BLAS thread count a direct replay has: OpenBLAS's LAPACK (used by OpenCV's
    # calibration too) sums in a thread-count-dependent order, and one thread changed std_intrinsics
    # in the last bit, hence the hand-eye spread by 3.6e-11: a batch replay must equal a direct one.
    # (OpenCV's own pool is set to one thread per worker in replay_one: it does not change results.)
    # Not pipelines.temporary_server.prefect_api: measured with it, the process pool's worker started a
    # temporary server of its own (~10 s); the cause is not pinned down (perhaps ready() reading Prefect's
    # settings before it sets PREFECT_API_URL). This code sets the address before any setting is read.
    started = None
    if not dask_address and not os.environ.get("PREFECT_API_URL"):
        # without a server, every worker process would start its own temporary one (~10 s each):
        # start one here and let the workers inherit its address
        from prefect.server.api.server import SubprocessASGIServer

        started = SubprocessASGIServer()
        started.start()
        os.environ["PREFECT_API_URL"] = started.api_url
    try:
        # a local pool of `workers` is the limit itself; on a Dask cluster (shared, its size not ours)
        # --workers bounds the recordings in flight
        limit = workers if dask_address else None
        return batch_flow.with_options(task_runner=runner)(dataset, out, sets, execute, figures, limit)  # type: ignore[no-any-return]
    finally:
        if started is not None:
            drain_prefect_workers()  # before the server goes: else they retry against it for ~80 s at exit
            os.environ.pop("PREFECT_API_URL", None)
            started.stop()
