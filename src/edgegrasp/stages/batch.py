"""Batch reprocessing: a dataset is a folder of recorded runs; each is replayed (edgegrasp.stages.replay)
into out/<name>/ and summarised in one row of ``batch_summary.parquet``. A recording that fails is
listed with its reason and does not stop the others.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from edgegrasp.recording import tables

BATCH_UNITS = {"seconds": "s", "calibration_rms_px": "px", "handeye_rms_px": "px", "pos_err_median_mm": "mm"}


def list_recordings(dataset: str | Path) -> list[Path]:
    """The run directories in a dataset folder (each with meta/info.json), sorted; ValueError if none."""
    d = Path(dataset)
    if not d.is_dir():
        raise ValueError(f"dataset folder {d} does not exist")
    runs = sorted(p for p in d.iterdir() if (p / "meta" / "info.json").is_file())
    if not runs:
        raise ValueError(f"dataset folder {d} holds no recordings (folders with meta/info.json)")
    return runs


def replay_one(src: str, out: str, sets: dict[str, dict[str, Any]], execute: bool, figures: bool = True) -> dict:
    """One recording's row: replayed, or failed with the reason (never raises)."""
    import cv2
    import numpy as np

    from edgegrasp.stages.replay import replay
    from edgegrasp.stages.run import Run
    from edgegrasp.stages.trial import read_summary

    cv2.setNumThreads(1)  # one worker, one core: the pool provides the parallelism
    t0 = time.perf_counter()
    row: dict[str, Any] = {"recording": Path(src).name, "ok": False, "reason": "", "partial": False, "trials": 0,
                           "planned": 0, "calibration_rms_px": float("nan"), "handeye_rms_px": float("nan"),
                           "pos_err_median_mm": float("nan"), "identical_to_source": False, "seconds": 0.0}  # fmt: skip
    try:
        rep = replay(src, out, sets, execute, figures)
        run = Run.open(out)
        trials = read_summary(run) if run.path("summary.parquet").is_file() else []
        errs = [t.pos_err_mm for t in trials if t.pos_err_mm is not None]
        row |= {
            "ok": True,
            "partial": bool(rep["partial"]),
            "trials": int(rep["trials"]),  # every recorded trial, replayed or failed (a damaged capture)
            "planned": sum(t.planned for t in trials),
            "calibration_rms_px": float(run.intrinsics().rms_px),
            "handeye_rms_px": float(run.handeye().reprojection_rms_px),
            "pos_err_median_mm": float(np.nanmedian(errs)) if errs else float("nan"),
            "identical_to_source": all(d.get("identical", False) for d in rep["diff"].values()),
        }
    except (ValueError, OSError, KeyError) as exc:
        row["reason"] = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    except Exception as exc:  # a bug on one recording must not stop the batch: listed with its reason
        row["reason"] = f"{type(exc).__name__}: {exc}".splitlines()[0]
    row["seconds"] = time.perf_counter() - t0
    return row


def write_batch_summary(out: str | Path, rows: list[dict]) -> Path:
    cols = {k: [r.get(k) for r in rows] for k in rows[0]}
    return tables.write(Path(out) / "batch_summary.parquet", tables.table(cols, BATCH_UNITS))
