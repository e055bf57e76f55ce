"""Deployments against a real Prefect server started here, on 127.0.0.1 with a temporary PREFECT_HOME."""

import json
import os
import shutil
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pyarrow.parquet as pq
import pytest

REPO = Path(__file__).resolve().parents[2]
PREFECT = str(Path(sys.executable).parent / "prefect")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_http(url: str, timeout_s: float) -> None:
    deadline = time.time() + timeout_s
    while time.time() < deadline:
        try:
            with urllib.request.urlopen(url, timeout=2) as r:
                if r.status == 200:
                    return
        except OSError:
            time.sleep(0.5)
    raise TimeoutError(f"{url} did not answer within {timeout_s} s")


def _stop(proc: subprocess.Popen) -> None:
    """Terminate a process we started; kill it if it does not exit within 30 s."""
    proc.terminate()
    try:
        proc.wait(30)
    except subprocess.TimeoutExpired:
        proc.kill()


def _deploy(env: dict, name: str, params: list[str], timeout_s: int) -> None:
    """`prefect deployment run NAME --param P ... --watch`; it must succeed."""
    args = [a for p in params for a in ("--param", p)]
    run = subprocess.run([PREFECT, "deployment", "run", name, *args, "--watch"], env=env, capture_output=True,
                         text=True, timeout=timeout_s)  # fmt: skip
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]


@pytest.fixture(scope="module")
def prefect_server(tmp_path_factory):
    home = tmp_path_factory.mktemp("server_home")
    port = _free_port()
    env = dict(os.environ, PREFECT_HOME=str(home), PREFECT_SERVER_ANALYTICS_ENABLED="false", PYTHONPATH=str(REPO))
    env.pop("PREFECT_API_URL", None)
    log = open(home / "server.log", "w")
    server = subprocess.Popen(
        [PREFECT, "server", "start", "--host", "127.0.0.1", "--port", str(port)],
        env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
    )  # fmt: skip
    api = f"http://127.0.0.1:{port}/api"
    try:
        _wait_http(f"{api}/health", 120)
        yield dict(env, PREFECT_API_URL=api)
    finally:
        _stop(server)
        log.close()


@pytest.mark.service  # a prefect server and every deployment: `make test-services`
def test_the_served_deployments_run(prefect_server, online_run, tmp_path):
    """The deployments served by pipelines/serve.py (workspace, grasp, clear, carry, replay, batch), run with
    `prefect deployment run ... --watch`. The grasp run reuses the online fixture's run directory: its
    calibrated stages and two trials are skipped, the third trial is computed (perceive, plan,
    execute) under the deployment."""
    env = prefect_server
    serve_log = open(tmp_path / "serve.log", "w")
    serving = subprocess.Popen(
        [sys.executable, str(REPO / "pipelines" / "serve.py")], env=env, cwd=REPO, stdout=serve_log,
        stderr=subprocess.STDOUT, start_new_session=True,
    )  # fmt: skip
    try:
        out, cache = tmp_path / "ws", tmp_path / "cache"
        deadline = time.time() + 120
        while True:  # wait until the deployment is registered
            ls = subprocess.run([PREFECT, "deployment", "ls"], env=env, capture_output=True, text=True)
            if (
                all(f"{d}/default" in ls.stdout for d in ("workspace", "clear", "carry", "batch"))
                or time.time() > deadline
            ):
                break
            time.sleep(1)
        _deploy(env, "workspace/default", ["samples=100000", f"out={out}", f"cache={cache}", "reach=false"], 300)
        summary = json.loads((out / "summary.json").read_text())
        assert summary["samples"] == 100_000 and summary["run"]["chunks_computed"] == 4
        grasp_out = tmp_path / "grasp"  # its own copy: the shared run must keep its two trials for other tests
        shutil.copytree(online_run["run"].root, grasp_out)
        _deploy(env, "grasp/default", ["trials=3", f"out={grasp_out}"], 400)
        rows = pq.read_table(grasp_out / "summary.parquet").to_pylist()
        assert len(rows) == 3 and (grasp_out / "trials" / "trial_002" / "execution.mcap").is_file()
        clear_out = tmp_path / "clear"  # a scene suite's scenario: calibrated afresh under the deployment
        _deploy(env, "clear/default", ["suite=easy", "objects=2", f"out={clear_out}"], 400)
        cleared = json.loads((clear_out / "clear" / "summary.json").read_text())
        attempts = pq.read_table(clear_out / "clear" / "attempts.parquet").num_rows
        assert cleared["objects"] == 2 and cleared["attempts"] == attempts >= 1 and cleared["removed"] >= 1
        carry_out = tmp_path / "carry"
        # a box wider than the stroke, seen by the carry cell's camera, squeezed between the hands
        _deploy(env, "carry/default", ["trials=1", "kind=box", "perceive=true", f"out={carry_out}"], 300)
        (carried,) = pq.read_table(carry_out / "summary.parquet").to_pylist()
        assert carried["planned"] and carried["success"] and carried["perceived"], carried
        assert carried["kind"] == "box" and carried["squeeze_force_N"] >= 15, carried
        assert (carry_out / "carry.mcap").is_file() and (carry_out / "trial_000_joints.png").is_file()
        replay_out = tmp_path / "replayed"
        _deploy(
            env,
            "replay/default",
            [f"out={replay_out}", f"run_dir={REPO / 'recordings' / 'samples' / 'sim_320x240'}"],
            300,
        )
        from edgegrasp.stages.replay import ReplayReport

        report = ReplayReport.read(replay_out / "replay.json")
        assert report.within_rounding and report.source == str(REPO / "recordings" / "samples" / "sim_320x240")
        batch_out = tmp_path / "batch"
        _deploy(
            env,
            "batch/default",
            [f"out={batch_out}", f"dataset={REPO / 'recordings' / 'samples'}", "figures=false"],
            300,
        )
        rows = pq.read_table(batch_out / "batch_summary.parquet").to_pylist()
        assert [r["recording"] for r in rows] == ["sim_320x240"]
        assert rows[0]["ok"] and rows[0]["within_rounding_of_source"]
    finally:
        _stop(serving)
        serve_log.close()
