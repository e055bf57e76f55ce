"""Parquet tables with units in the field metadata, zstd, written atomically."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from edgegrasp.atomic import temp_prefix


def table(
    columns: Mapping[str, object], units: dict[str, str] | None = None, metadata: dict[str, str] | None = None
) -> pa.Table:
    """A table from columns; ``units`` maps column -> unit (stored as field metadata 'unit')."""
    units = units or {}
    arrays = {
        k: pa.array(v if not isinstance(v, np.ndarray) else list(v) if v.ndim > 1 else v) for k, v in columns.items()
    }
    fields = [pa.field(k, a.type, metadata={"unit": units[k]} if k in units else None) for k, a in arrays.items()]
    return pa.Table.from_arrays(list(arrays.values()), schema=pa.schema(fields, metadata=metadata))


def write(path: str | Path, t: pa.Table) -> Path:
    """zstd Parquet, via a temporary name and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{temp_prefix(path.name)}parquet.tmp")
    try:
        pq.write_table(t, tmp, compression="zstd")
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def units_of(t: pa.Table) -> dict[str, str]:
    return {f.name: f.metadata[b"unit"].decode() for f in t.schema if f.metadata and b"unit" in f.metadata}
