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


def _arrow_type(tp: object) -> pa.DataType:
    """The Arrow type of a record field's annotation (X | None: X, nullable)."""
    import types
    import typing

    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        (inner,) = [a for a in args if a is not type(None)]
        return _arrow_type(inner)
    if origin in (list, tuple):
        return pa.list_(_arrow_type(args[0]))
    scalar = {float: pa.float64(), int: pa.int64(), bool: pa.bool_(), str: pa.string()}
    if tp in scalar:
        return scalar[tp]  # type: ignore[index]
    raise TypeError(f"no Arrow type for {tp!r}")


def records_table(cls: type, rows: list[dict], metadata: dict[str, str] | None = None) -> pa.Table:
    """A table of row records (edgegrasp.records.to_row of instances of cls): the schema comes from the
    class (every field a column, typed by its annotation, unit from its metadata), never from the rows."""
    import dataclasses

    from edgegrasp.records import row_fields, units

    u = units(cls)
    fields = [pa.field(n, _arrow_type(tp), metadata={"unit": u[n]} if n in u else None)
              for n, tp in row_fields(cls).items()]  # fmt: skip
    schema = pa.schema(fields, metadata=metadata)
    names = [f.name for f in dataclasses.fields(cls)]
    return pa.Table.from_pydict({n: [r[n] for r in rows] for n in names}, schema=schema)
