"""The CLI's temporary Prefect server (pipelines/temporary_server.py): started before Prefect is
imported, used by the flow, stopped after; never started over an API the user's settings name."""

import json
import os
import subprocess
import sys
import textwrap
import urllib.request
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]

SCRIPT = textwrap.dedent(
    """
    import json, sys
    from pipelines.temporary_server import prefect_api

    with prefect_api(lambda line: print(line, file=sys.stderr)) as api:
        imported_early = "prefect" in sys.modules
        from prefect import flow

        @flow
        def answer():
            return 41 + 1

        with api.ready():
            value = answer()
            from prefect.client.orchestration import get_client

            with get_client(sync_client=True) as client:
                states = [r.state.type.value for r in client.read_flow_runs()]
                client_url = str(client.api_url)
        server = api.server
    print(json.dumps({"value": value, "states": states, "client_url": client_url, "url": server.api_url,
                      "exit": server.process.poll(), "imported_early": imported_early}))
    """
)


@pytest.mark.service  # a flow on the temporary server: `make test-services`
def test_a_flow_runs_on_the_temporary_server_which_is_stopped_after(prefect_harness):
    env = {k: v for k, v in os.environ.items() if not k.startswith("PREFECT_API")}
    env.update(PYTHONPATH=str(REPO), PREFECT_HOME=str(prefect_harness), PREFECT_SERVER_ANALYTICS_ENABLED="false")
    proc = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, timeout=300,
                          cwd=REPO)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    assert res["value"] == 42 and not res["imported_early"]
    assert res["client_url"].rstrip("/") == res["url"]  # the flow talked to our server, not one of Prefect's
    assert "COMPLETED" in res["states"]
    assert res["exit"] is not None  # the server process ended with the block
    with pytest.raises(OSError):
        urllib.request.urlopen(res["url"] + "/health", timeout=2)
    assert "temporary API server" in proc.stderr


def test_no_server_is_started_over_an_api_in_the_environment(monkeypatch):
    from pipelines.temporary_server import prefect_api

    monkeypatch.setenv("PREFECT_API_URL", "http://127.0.0.1:9/api")
    with prefect_api() as api:
        assert api.server is None


@pytest.mark.service  # a real Prefect API (the session's harness): `make test-services`
def test_an_api_named_by_prefect_settings_wins_and_ours_is_stopped(prefect_harness, monkeypatch):
    """The session harness sets Prefect's API in its settings, not in the environment: only Prefect
    can tell, at ready(); the speculative server is stopped and the flow uses the harness's API."""
    from prefect.settings import PREFECT_API_URL

    from pipelines.temporary_server import prefect_api

    monkeypatch.delenv("PREFECT_API_URL", raising=False)
    with prefect_api() as api:
        started = api.server
        assert started is not None
        with api.ready():
            assert api.server is None and started.process.poll() is not None
            assert PREFECT_API_URL.value() and str(started.port) not in PREFECT_API_URL.value()
