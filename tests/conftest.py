"""Shared fixtures: arm models (one per side, session scoped) and paths to the shared real data."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from edgegrasp.arm.model import ArmModel
from edgegrasp.arm.spec import default_arm

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.fail(f"shared data folder not found at {SHARED_DATA} (expected ../shared/data beside the repo)")
    return SHARED_DATA


@pytest.fixture(scope="session", params=["right", "left"])
def arm(request: pytest.FixtureRequest) -> ArmModel:
    return ArmModel(default_arm(request.param))


@pytest.fixture(scope="session")
def right_arm() -> ArmModel:
    return ArmModel(default_arm("right"))


def random_q(spec, n: int, seed: int) -> np.ndarray:  # type: ignore[no-untyped-def]
    """n configurations uniformly within the joint limits, (n, 6) rad."""
    return np.random.default_rng(seed).uniform(spec.lower_rad, spec.upper_rad, (n, 6))
