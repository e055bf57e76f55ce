"""A temporary Prefect API server for a CLI run, started before Prefect is imported.

Without ``PREFECT_API_URL`` Prefect starts its own temporary ("ephemeral") server when the first flow
runs, i.e. after this process has spent seconds importing Prefect, the flows and the libraries they
use; the server then spends ~10 s more importing Prefect's server stack in its subprocess (measured
on a 2-core machine: 7 s of imports, then the app's start-up). Started first, that subprocess boots on
the other core while this process imports, and the flow waits only for what is left.

The server is the one Prefect would start: the same uvicorn command, Prefect's app factory, the same
environment flags (UI off, ephemeral services), so runs, logs and artifacts land in the same database
(``PREFECT_HOME``). Nothing here imports Prefect until ``ready()``.
"""

from __future__ import annotations

import importlib.util
import os
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

__all__ = ["TemporaryServer", "drain_prefect_workers", "prefect_api"]

PORT_IN_USE_EXIT = 3  # uvicorn's exit status when it cannot bind its port
# the environment Prefect's SubprocessASGIServer gives its server (prefect.server.api.server)
SERVER_ENV = {"PREFECT_UI_ENABLED": "0", "PREFECT__SERVER_EPHEMERAL": "1", "PREFECT__SERVER_FINAL": "1"}


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _prefect_dir() -> Path:
    spec = importlib.util.find_spec("prefect")
    if spec is None or not spec.submodule_search_locations:
        raise RuntimeError("prefect is not installed in this environment")
    return Path(next(iter(spec.submodule_search_locations)))


class TemporaryServer:
    """A Prefect API server in a subprocess on 127.0.0.1 (a free port), started by the constructor;
    ``wait()`` blocks until it answers /health, ``stop()`` ends it."""

    def __init__(self) -> None:
        self.started_s = time.perf_counter()
        self.port = _free_port()
        self.process = self._spawn()

    @property
    def api_url(self) -> str:
        return f"http://127.0.0.1:{self.port}/api"

    def _spawn(self) -> subprocess.Popen[bytes]:
        args = [sys.executable, "-m", "uvicorn", "--app-dir", str(_prefect_dir().parent), "--factory",
                "prefect.server.api.server:create_app", "--host", "127.0.0.1", "--port", str(self.port),
                "--log-level", "error", "--lifespan", "on"]  # fmt: skip
        return subprocess.Popen(args, env={**os.environ, **SERVER_ENV}, stdin=subprocess.DEVNULL)

    def wait(self, timeout_s: float | None = None) -> float:
        """Block until the server answers; returns the seconds since it was started. Raises
        RuntimeError when it exits or does not answer within timeout_s (default: Prefect's
        PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS, else 180 s)."""
        if timeout_s is None:
            timeout_s = float(os.environ.get("PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS", "180"))
        deadline = time.perf_counter() + timeout_s
        while time.perf_counter() < deadline:
            code = self.process.poll()
            if code == PORT_IN_USE_EXIT:  # another process took the port between our probe and uvicorn's bind
                self.port = _free_port()
                self.process = self._spawn()
                continue
            if code is not None:
                raise RuntimeError(f"the temporary Prefect server exited with status {code} before it answered")
            try:
                with urllib.request.urlopen(f"{self.api_url}/health", timeout=2) as resp:
                    if resp.status == 200:
                        return time.perf_counter() - self.started_s
            except (urllib.error.URLError, ConnectionError, TimeoutError):
                pass
            time.sleep(0.05)
        self.stop()
        raise RuntimeError(f"the temporary Prefect server did not answer within {timeout_s:.0f} s")

    def stop(self) -> None:
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()


class _Api:
    def __init__(self, server: TemporaryServer | None, echo: Callable[[str], object]) -> None:
        self.server = server
        self.echo = echo
        self.startup_s = 0.0
        self.waited_s = 0.0

    @contextmanager
    def ready(self) -> Iterator[None]:
        """Point Prefect, and any child process, at the temporary server for the block, once it answers.
        When Prefect's own settings name an API after all (a profile, a .env or prefect.toml, a test
        harness: only Prefect can tell, and it is imported here), that one is used and ours is stopped."""
        from prefect.settings import PREFECT_API_URL, temporary_settings

        if self.server is not None and PREFECT_API_URL.value():
            self.server.stop()
            self.server = None
        if self.server is None:
            yield
            return
        t0 = time.perf_counter()
        self.startup_s = self.server.wait()
        self.waited_s = time.perf_counter() - t0
        self.echo(
            f"prefect: temporary API server {self.server.api_url} up {self.startup_s:.1f} s after it was started "
            f"(this process waited {self.waited_s:.1f} s of it)"
        )
        before = os.environ.get("PREFECT_API_URL")
        os.environ["PREFECT_API_URL"] = self.server.api_url  # for worker processes
        try:
            with temporary_settings(updates={PREFECT_API_URL: self.server.api_url}):
                try:
                    yield
                finally:
                    drain_prefect_workers()  # before the server goes: else they retry against it for ~80 s
        finally:
            if before is None:
                os.environ.pop("PREFECT_API_URL", None)
            else:
                os.environ["PREFECT_API_URL"] = before


@contextmanager
def prefect_api(echo: Callable[[str], object] = print) -> Iterator[_Api]:
    """The API server for the flows this block runs. A temporary server is started now, unless
    PREFECT_API_URL is in the environment; ``api.ready()`` keeps it only if Prefect's settings name no
    API, and the block's end stops it. Import the flows inside the block, run them inside ``ready()``."""
    server = None if os.environ.get("PREFECT_API_URL") else TemporaryServer()
    try:
        yield _Api(server, echo)
    finally:
        if server is not None:
            server.stop()


def drain_prefect_workers(timeout_s: float = 30.0) -> None:
    """Send what Prefect's log and event workers still hold to the API now (they would otherwise try at
    interpreter exit, when a temporary server this process started is already gone)."""
    from prefect.events.worker import EventsWorker
    from prefect.logging.handlers import APILogWorker

    for service in (APILogWorker, EventsWorker):
        service.drain_all(timeout=timeout_s, at_exit=False)
