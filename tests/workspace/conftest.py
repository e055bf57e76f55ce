"""Workspace fixtures: real analyses of both arms at a modest N, computed once per session."""

from __future__ import annotations

import pytest

from edgegrasp.arm.spec import default_arm
from edgegrasp.workspace.analysis import WorkspaceAnalysis, analyse, run_chunks
from edgegrasp.workspace.sampling import WorkspaceConfig

N_TEST = 2_000_000


def _analysis(side: str) -> WorkspaceAnalysis:
    spec = default_arm(side)
    cfg = WorkspaceConfig(samples=N_TEST, seed=3)
    chunks, _ = run_chunks(spec, cfg, None, workers=2)
    return analyse(spec, cfg, chunks)


@pytest.fixture(scope="session")
def right_analysis() -> WorkspaceAnalysis:
    return _analysis("right")


@pytest.fixture(scope="session")
def left_analysis() -> WorkspaceAnalysis:
    return _analysis("left")
