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


def differences(a: Any, b: Any, at: str = "", rel: float = ROUNDING_REL) -> list[str]:
    """Where two JSON values differ beyond rounding (paths), empty when they agree."""
    if isinstance(a, dict) and isinstance(b, dict):
        if set(a) != set(b):
            return [f"{at}: keys {sorted(set(a) ^ set(b))}"]
        return [d for k in a for d in differences(a[k], b[k], f"{at}.{k}", STD_REL if k.startswith("std_") else rel)]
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
