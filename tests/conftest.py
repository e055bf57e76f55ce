"""Shared fixtures: arm models (one per side, session scoped) and paths to the shared real data."""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest

from edgegrasp.arm.model import ArmModel
from edgegrasp.arm.spec import default_arm

REPO = Path(__file__).resolve().parents[1]
# every process a test starts inherits this: a fresh temporary Prefect server took 21 s to come up here
# (its database migrations), past Prefect's 20 s default
os.environ.setdefault("PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS", "180")
# hermetic: the workspace chunk cache of this test session (and of every process it starts), never the
# user's ~/.cache/edgegrasp
_CACHE = tempfile.mkdtemp(prefix="edgegrasp-test-cache-")
os.environ["EDGEGRASP_CACHE"] = _CACHE
atexit.register(shutil.rmtree, _CACHE, True)


def _find_shared_data() -> Path | None:
    """../shared/data beside the repo (as the data README says), or EDGEGRASP_SHARED_DATA, or the
    nearest ancestor holding shared/data (a clone may sit one level deeper)."""
    env = os.environ.get("EDGEGRASP_SHARED_DATA")
    candidates = [Path(env)] if env else []
    candidates += [parent / "shared" / "data" for parent in REPO.parents]
    return next((c for c in candidates if (c / "README.md").is_file()), None)


@pytest.fixture(scope="session")
def shared_data() -> Path:
    found = _find_shared_data()
    if found is None:
        pytest.fail("shared data not found: expected ../shared/data beside the repo or EDGEGRASP_SHARED_DATA")
    return found


@pytest.fixture(scope="session", params=["right", "left"])
def arm(request: pytest.FixtureRequest) -> ArmModel:
    return ArmModel(default_arm(request.param))


@pytest.fixture(scope="session")
def right_arm() -> ArmModel:
    return ArmModel(default_arm("right"))


def random_q(spec, n: int, seed: int) -> np.ndarray:  # type: ignore[no-untyped-def]
    """n configurations uniformly within the joint limits, (n, 6) rad."""
    return np.random.default_rng(seed).uniform(spec.lower_rad, spec.upper_rad, (n, 6))


@pytest.fixture(scope="session")
def prefect_harness(tmp_path_factory):
    """One real (temporary, local) Prefect API for the whole session, with its own PREFECT_HOME."""
    home = tmp_path_factory.mktemp("prefect_home")
    old = {k: os.environ.get(k) for k in ("PREFECT_HOME", "PREFECT_SERVER_ANALYTICS_ENABLED")}
    os.environ["PREFECT_HOME"] = str(home)
    os.environ["PREFECT_SERVER_ANALYTICS_ENABLED"] = "false"
    from prefect.testing.utilities import prefect_test_harness

    with prefect_test_harness(server_startup_timeout=120):
        yield home
    for k, v in old.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


@pytest.fixture(scope="session")
def sim_run(tmp_path_factory):
    """One simulated run shared by the sim and hand-eye tests: capture (20 board views, 2 scene
    frames), the calibrate stage, and the eye-to-hand capture (15 robot poses with the board)."""
    from edgegrasp.recording.layout import RunDir
    from edgegrasp.scenes import default_scenario
    from edgegrasp.sim.capture import capture
    from edgegrasp.sim.handeye_capture import capture_handeye
    from edgegrasp.stages.calibrate import calibrate_run

    sc = default_scenario(seed=0, n_objects=3)
    run = RunDir.create(tmp_path_factory.mktemp("simrun") / "run", sc.to_json_dict())
    capture(sc, run, scene_frames=2)
    intr, errors = calibrate_run(run.root)
    capture_handeye(sc, run)
    return {"run": run, "scenario": sc, "intrinsics": intr, "calibration_errors": errors}


@pytest.fixture(scope="session")
def online_run(tmp_path_factory):
    """The online pipeline run once (seed 0, 2 trials): capture, calibrate, hand-eye, workspace, trials."""
    from edgegrasp.stages.online import OnlineConfig, run_online

    out = tmp_path_factory.mktemp("online") / "run"
    lines: list[str] = []
    run, rows = run_online(out, 0, OnlineConfig(trials=2), echo=lines.append)
    return {"run": run, "rows": rows, "log": lines}
