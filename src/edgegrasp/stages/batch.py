"""Batch reprocessing: a dataset is a folder of recorded runs; each is replayed (edgegrasp.stages.replay)
into out/<name>/ and summarised in one row of ``batch_summary.parquet``. A recording that fails is
listed with its reason and does not stop the others.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from edgegrasp.recording import tables
from edgegrasp.records import from_row, to_row


@dataclass(frozen=True)
class BatchRow:
    """One recording of a batch (batch_summary.parquet): replayed, or failed with the reason."""

    recording: str
    ok: bool = False
    reason: str = ""
    partial: bool = False
    trials: int = 0  # every recorded trial, replayed or failed (a damaged capture)
    planned: int = 0
    calibration_rms_px: float | None = field(default=None, metadata={"unit": "px"})
    handeye_rms_px: float | None = field(default=None, metadata={"unit": "px"})
    pos_err_median_mm: float | None = field(default=None, metadata={"unit": "mm"})
    identical_to_source: bool = False
    # the same but for floating-point rounding (a recording made on another machine: replay.ROUNDING_REL)
    within_rounding_of_source: bool = False
    seconds: float = field(default=0.0, metadata={"unit": "s"})

    def to_row(self) -> dict:
        return to_row(self)

    @staticmethod
    def from_row(row: dict) -> BatchRow:
        return from_row(BatchRow, row)


def list_recordings(dataset: str | Path) -> list[Path]:
    """The run directories in a dataset folder (each with meta/info.json), sorted; ValueError if none."""
    d = Path(dataset)
    if not d.is_dir():
        raise ValueError(f"dataset folder {d} does not exist")
    runs = sorted(p for p in d.iterdir() if (p / "meta" / "info.json").is_file())
    if not runs:
        raise ValueError(f"dataset folder {d} holds no recordings (folders with meta/info.json)")
    return runs


def replay_one(src: str, out: str, sets: dict[str, dict[str, Any]], execute: bool, figures: bool = True) -> BatchRow:
    """One recording's row: replayed, or failed with the reason (never raises)."""
    import cv2
    import numpy as np

    from edgegrasp.stages.replay import replay
    from edgegrasp.stages.run import Run
    from edgegrasp.stages.trial import read_summary

    cv2.setNumThreads(1)  # one worker, one core: the pool provides the parallelism
    t0 = time.perf_counter()
    row = BatchRow(Path(src).name)
    try:
        rep = replay(src, out, sets, execute, figures)
        run = Run.open(out)
        trials = read_summary(run) if run.path("summary.parquet").is_file() else []
        errs = [t.pos_err_mm for t in trials if t.pos_err_mm is not None]
        row = replace(row, ok=True, partial=rep.partial, trials=rep.trials, planned=sum(t.planned for t in trials),
                      calibration_rms_px=float(run.intrinsics().rms_px),
                      handeye_rms_px=float(run.handeye().reprojection_rms_px),
                      pos_err_median_mm=float(np.median(errs)) if errs else None,
                      identical_to_source=rep.identical, within_rounding_of_source=rep.within_rounding)  # fmt: skip
    except (ValueError, OSError, KeyError) as exc:
        row = replace(row, reason=str(exc).splitlines()[0] if str(exc) else type(exc).__name__)
    except Exception as exc:  # a bug on one recording must not stop the batch: listed with its reason
        row = replace(row, reason=f"{type(exc).__name__}: {exc}".splitlines()[0])
    return replace(row, seconds=time.perf_counter() - t0)


def write_batch_summary(out: str | Path, rows: list[BatchRow]) -> Path:
    """batch_summary.parquet: one BatchRow per recording (the schema from the class)."""
    return tables.write(Path(out) / "batch_summary.parquet", tables.records_table(BatchRow, [r.to_row() for r in rows]))
