"""Comparing outputs against the committed sample, which another machine made: the same code on another
CPU (its vector units) rounds differently in the last bits, so numbers are compared within
edgegrasp.stages.replay.ROUNDING_REL and everything else exactly. Bit-for-bit determinism is tested
where both sides are made on one machine. An uncertainty (a key named std_*: OpenCV's standard
deviations of the intrinsics, through the inverse of a near-singular normal matrix) amplifies the
rounding ~1e4 times (6e-8 relative on the sample): it is compared within STD_REL."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from edgegrasp.stages.replay import ROUNDING_REL

STD_REL = 1e-6
# OpenCV's closed-form hand-eye methods (cv2.calibrateHandEye: Tsai, Park, ... Daniilidis) move in
# their 8th digit between OpenCV builds (5.1.0.95 against the sample's: X_BC 2e-8, their reprojection
# RMS 5e-6 relative), and with them the diagnostics that start from them (each method's consistency,
# the leave-one-out spread); the hand-eye answer itself (X_BC, X_GK, its RMS) stays within rounding.
# Those keys of handeye.json are compared within LIBRARY_REL.
LIBRARY_REL = 1e-5
LIBRARY_KEYS = frozenset({"methods", "loo_spread_deg", "loo_spread_m"})


def differences(a: Any, b: Any, at: str = "", rel: float = ROUNDING_REL) -> list[str]:
    """Where two JSON values differ beyond rounding (paths), empty when they agree."""
    if isinstance(a, dict) and isinstance(b, dict):
        if set(a) != set(b):
            return [f"{at}: keys {sorted(set(a) ^ set(b))}"]
        return [d for k in a for d in differences(a[k], b[k], f"{at}.{k}", _rel(k, at, rel))]
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{at}: {len(a)} against {len(b)} items"]
        return [d for i, (x, y) in enumerate(zip(a, b, strict=True)) for d in differences(x, y, f"{at}[{i}]", rel)]
    numbers = (int, float)
    if isinstance(a, numbers) and isinstance(b, numbers) and not isinstance(a, bool) and not isinstance(b, bool):
        if math.isnan(a) and math.isnan(b):
            return []
        ok = abs(a - b) <= rel * max(1.0, abs(a), abs(b))
        return [] if ok else [f"{at}: {a!r} against {b!r}"]
    return [] if a == b else [f"{at}: {a!r} against {b!r}"]


def same_json(path_a: Path, path_b: Path) -> list[str]:
    """differences() of two JSON files."""
    return differences(json.loads(path_a.read_text()), json.loads(path_b.read_text()))


def _rel(key: str, at: str, rel: float) -> float:
    """The tolerance under a dict key: STD_REL for std_*, LIBRARY_REL for the top level's LIBRARY_KEYS."""
    if key.startswith("std_"):
        return STD_REL
    return LIBRARY_REL if not at and key in LIBRARY_KEYS else rel
