"""The Prefect flow `workspace`: real Prefect, cached chunk tasks, resumption after a kill."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from edgegrasp.workspace.run import run_workspace
from edgegrasp.workspace.sampling import WorkspaceConfig

FILES = ["boundary.parquet", "fit.json", "voxels.parquet"]


def _same_outputs(a: Path, b: Path) -> None:
    for name in FILES:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    sa, sb = (json.loads((p / "summary.json").read_text()) for p in (a, b))
    sa.pop("run"), sb.pop("run")
    assert sa == sb


@pytest.mark.service  # a real Prefect API (the session's harness): `make test-services`
def test_flow_caches_chunks_and_matches_the_engine(prefect_harness, tmp_path):
    from prefect.client.orchestration import get_client

    from pipelines.workspace import workspace_flow

    kw = dict(samples=400_000, seed=2, cache=str(tmp_path / "cache"), reach=False, plots=False)
    first = workspace_flow(out=str(tmp_path / "one"), **kw)
    second = workspace_flow(out=str(tmp_path / "two"), **kw)
    assert first["right"]["chunks_computed"] == 4 and first["right"]["chunks_reused"] == 0
    assert second["right"]["chunks_reused"] == 4 and second["right"]["chunks_computed"] == 0
    run_workspace("right", WorkspaceConfig(samples=400_000, seed=2), tmp_path / "engine", None, reach=None, plots=False)
    _same_outputs(tmp_path / "one", tmp_path / "two")
    _same_outputs(tmp_path / "one", tmp_path / "engine")
    with get_client(sync_client=True) as client:
        arts = client.read_artifacts()
    assert any(a.key == "workspace-summary" and "volume" in (a.data or "") for a in arts)


@pytest.mark.service  # a real Prefect API (the session's harness): `make test-services`
def test_flow_survives_a_vanished_chunk_file(prefect_harness, tmp_path):
    from pipelines.workspace import workspace_flow

    kw = dict(samples=200_000, seed=4, cache=str(tmp_path / "cache"), reach=False, plots=False)
    workspace_flow(out=str(tmp_path / "one"), **kw)
    victim = sorted((tmp_path / "cache").glob("*.npz"))[0]
    victim.unlink()  # Prefect's cached record now points at a missing file
    workspace_flow(out=str(tmp_path / "two"), **kw)
    _same_outputs(tmp_path / "one", tmp_path / "two")


SCRIPT = """
import json, sys
from pipelines.workspace import workspace_flow
r = workspace_flow(samples=6_400_000, seed=9, chunk_size=100_000, out=sys.argv[1], cache=sys.argv[2],
                   reach=False, plots=False)
print("REPORT " + json.dumps(r))
"""


def _env(home: Path) -> dict[str, str]:
    """A flow process against the session's running Prefect server (as against a user's `prefect server`)."""
    from prefect.settings import PREFECT_API_URL

    env = dict(os.environ)
    env.update(
        PREFECT_HOME=str(home),
        PREFECT_SERVER_ANALYTICS_ENABLED="false",
        PYTHONPATH=str(Path(__file__).resolve().parents[2]),
        PREFECT_API_URL=str(PREFECT_API_URL.value()),
    )
    return env


@pytest.mark.service  # a real Prefect API (the session's harness): `make test-services`
def test_killed_run_resumes_with_identical_outputs(prefect_harness, tmp_path):
    """kill -9 of the flow's process mid-run (the server lives on, as a user's does), then the same run:
    every chunk stored before the kill is reused and the outputs are the bytes of an uninterrupted run."""
    out, cache, home = tmp_path / "out", tmp_path / "cache", tmp_path / "home"
    home.mkdir()
    proc = subprocess.Popen(
        [sys.executable, "-c", SCRIPT, str(out), str(cache)],
        env=_env(home), start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
    )  # fmt: skip
    deadline = time.time() + 180
    done_at_kill = 0
    while time.time() < deadline:
        done_at_kill = len(list(cache.glob("*.npz"))) if cache.exists() else 0
        if done_at_kill >= 4 or proc.poll() is not None:
            break
        time.sleep(0.01)
    os.killpg(proc.pid, signal.SIGKILL)  # the flow, mid-run
    proc.wait()
    assert 4 <= done_at_kill < 64, f"kill did not land mid-run ({done_at_kill} chunks finished)"
    assert not out.exists()  # nothing half-written
    finished = len(list(cache.glob("*.npz")))  # every chunk stored before the kill (written atomically)
    res = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(out), str(cache)],
        env=_env(home),
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    report = json.loads(next(ln for ln in res.stdout.splitlines() if ln.startswith("REPORT "))[7:])
    r = report["right"]
    assert r["chunks_computed"] + r["chunks_reused"] == 64
    assert r["chunks_reused"] == finished  # every finished chunk, not only those Prefect saw complete
    cfg = WorkspaceConfig(samples=6_400_000, seed=9, chunk_size=100_000)
    run_workspace("right", cfg, tmp_path / "engine", None, reach=None, plots=False)
    _same_outputs(out, tmp_path / "engine")


@pytest.mark.service  # a real Prefect API (the session's harness): `make test-services`
def test_an_up_to_date_folder_is_returned_without_work_and_a_damaged_one_is_redone(prefect_harness, tmp_path):
    from pipelines.workspace import workspace_flow

    kw = dict(samples=200_000, seed=5, out=str(tmp_path / "out"), cache=str(tmp_path / "cache"), reach=False,
              plots=False)  # fmt: skip
    first = workspace_flow(**kw)
    before = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "out").iterdir()}
    again = workspace_flow(**kw)
    assert again["up_to_date"] is True and "up_to_date" not in first
    assert again["right"]["volume_m3"] == first["right"]["volume_m3"]
    assert {p.name: p.stat().st_mtime_ns for p in (tmp_path / "out").iterdir()} == before  # not rewritten
    (tmp_path / "out" / "fit.json").write_text("{}")  # damaged: its digest no longer matches
    redone = workspace_flow(**kw)
    assert "up_to_date" not in redone and redone["right"]["chunks_reused"] == 4
    assert json.loads((tmp_path / "out" / "fit.json").read_text()) != {}
    other = workspace_flow(**{**kw, "pseudo_factor": 4.0})  # another input: recomputed from the chunks
    assert "up_to_date" not in other and other["right"]["chunks_computed"] == 0


@pytest.mark.service  # a real Prefect API (the session's harness): `make test-services`
def test_the_flow_on_a_local_dask_cluster_writes_the_local_bytes(prefect_harness, tmp_path):
    """prefect-dask's DaskTaskRunner on a LocalCluster of 2 worker processes (started here), the chunk
    store a folder both see: every chunk computed on the cluster, the outputs those of a local run."""
    from distributed import LocalCluster
    from prefect_dask import DaskTaskRunner

    from pipelines.workspace import workspace_flow

    kw = dict(samples=400_000, seed=6, reach=False, plots=False, chunk_tasks=4)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                      host="127.0.0.1") as cluster:  # fmt: skip
        flow = workspace_flow.with_options(task_runner=DaskTaskRunner(address=cluster.scheduler_address))
        report = flow(out=str(tmp_path / "dask"), cache=str(tmp_path / "shared_store"), **kw)
    assert report["right"]["chunks_computed"] == 4
    local = workspace_flow(out=str(tmp_path / "local"), cache=str(tmp_path / "own_store"), **kw)
    assert local["right"]["chunks_computed"] == 4
    _same_outputs(tmp_path / "dask", tmp_path / "local")


def test_chunk_ranges_cover_every_chunk_once():
    from pipelines.workspace import chunk_ranges

    for n, k in ((24, 2), (5, 8), (1, 2), (7, 3)):
        ranges = chunk_ranges(n, k)
        assert [i for a, b in ranges for i in range(a, b)] == list(range(n)) and len(ranges) == min(n, k)


@pytest.mark.service  # a real Prefect API (the session's harness): `make test-services`
@pytest.mark.parametrize("bad", [{"samples": 0}, {"arm": "both"}, {"layers": -1}])
def test_flow_rejects_bad_parameters(prefect_harness, tmp_path, bad):
    from pipelines.workspace import workspace_flow

    with pytest.raises(ValueError):
        workspace_flow(**{"out": str(tmp_path / "o"), "cache": str(tmp_path / "c"), **bad})
    assert not (tmp_path / "o").exists()
