"""The fuzz suite's shared pieces: example counts (fast in `make test`, many in `make test-slow`) and the
property every input must meet: success, or one line naming the problem, never another exception."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from hypothesis import HealthCheck, settings

FAST = 200  # examples per property in `make test` (the suite runs >= 1,000 in all)
SLOW = 4000  # per property in `make test-slow` (>= 20,000 in all)


def profile(n: int) -> settings:
    """Derandomized (the same cases every run: CI is deterministic), no example database on disk."""
    return settings(
        max_examples=n,
        derandomize=True,
        database=None,
        deadline=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.function_scoped_fixture],
    )


def one_line_or_ok(fn: Callable[[], Any]) -> Any:
    """fn()'s result, or None when it raised a ValueError of one non-empty line (a user's error). Any
    other exception propagates: that is a traceback a user would see, and the property fails."""
    try:
        return fn()
    except ValueError as exc:
        msg = str(exc)
        assert msg and "\n" not in msg and len(msg) < 600, f"not a one-line message: {msg!r}"
        return None
