"""Typed records to and from JSON / Parquet rows, driven by the dataclass's own field types.

``from_json(cls, d)`` builds a (nested) frozen dataclass from what ``to_json(record)`` wrote, checking
every value against its field's annotation (float, int, bool, str, Literal, tuples, ``X | None``,
nested dataclasses); an unknown or ill-typed field is a ValueError naming it. A missing field takes
its default. Units live in field metadata: ``field(metadata={"unit": "mm"})`` (``units(cls)``).
"""

from __future__ import annotations

import dataclasses
import json
import math
import types
import typing
from pathlib import Path
from typing import Any, Literal, TypeVar, Union, get_args, get_origin

T = TypeVar("T")


def to_json(record: Any) -> dict[str, Any]:
    """A dataclass as plain JSON values (tuples as lists, nested records as objects)."""
    return dataclasses.asdict(record)


def units(cls: type) -> dict[str, str]:
    """{field name: unit} of the fields that declare one (metadata "unit")."""
    return {f.name: f.metadata["unit"] for f in dataclasses.fields(cls) if "unit" in f.metadata}


def from_json(cls: type[T], d: object, where: str = "") -> T:
    """cls from a JSON object d (see the module docstring); where: the name used in errors."""
    where = where or cls.__name__
    if not isinstance(d, dict):
        raise ValueError(f"{where} must be an object, got {type(d).__name__}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(d) - set(fields))
    if unknown:
        raise ValueError(f"{where} has no field {unknown[0]!r} (has: {', '.join(fields)})"[:300])
    kwargs = {n: coerce(d[n], hints[n], f"{where}.{n}") for n in fields if n in d}
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}: {exc}") from None


def coerce(value: object, tp: Any, where: str) -> Any:
    """value checked against the type tp (see from_json)."""
    origin, args = get_origin(tp), get_args(tp)
    if dataclasses.is_dataclass(tp):
        return from_json(tp, value, where)  # type: ignore[arg-type]
    if origin in (Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for a in (a for a in args if a is not type(None)):
            try:
                return coerce(value, a, where)
            except ValueError as exc:
                errors.append(str(exc))
        raise ValueError(errors[0] if errors else f"{where}: {value!r} is not allowed")
    if origin is Literal:
        if value not in args:
            raise ValueError(f"{where} must be one of {', '.join(map(repr, args))}, got {value!r}"[:200])
        return value
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ValueError(f"{where} must be a list, got {value!r}"[:200])
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(coerce(v, args[0], f"{where}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ValueError(f"{where} must be a list of {len(args)} values, got {value!r}"[:200])
        return tuple(coerce(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, args, strict=True)))
    if origin is dict or tp is dict:
        if not isinstance(value, dict):
            raise ValueError(f"{where} must be an object, got {value!r}"[:200])
        return value
    if origin is list:
        if not isinstance(value, list | tuple):
            raise ValueError(f"{where} must be a list, got {value!r}"[:200])
        return [coerce(v, args[0], f"{where}[{i}]") for i, v in enumerate(value)] if args else list(value)
    if tp is float:
        if isinstance(value, int | float) and not isinstance(value, bool):
            return float(value)
        if value is None:  # NaN as JSON null
            return math.nan
    elif tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif tp in (bool, str):
        if isinstance(value, tp):
            return value
    elif tp is Any or tp is object:
        return value
    else:
        raise TypeError(f"{where}: no coercion for {tp!r}")  # a field type this module does not know: a bug here
    kind = {float: "a number", int: "an integer", bool: "true or false", str: "a string"}[tp]
    raise ValueError(f"{where} must be {kind}, got {value!r}"[:200])


def row_fields(cls: type) -> dict[str, Any]:
    """{field name: resolved type} of a row record, in field order."""
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls)}  # type: ignore[arg-type]


def to_row(record: Any) -> dict[str, Any]:
    """A flat record as one table row (tuples as lists)."""
    return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(record).items()}


def from_row(cls: type[T], row: dict[str, Any]) -> T:
    """A flat record from a table row or its JSON (extra columns are an error, missing ones default)."""
    return from_json(cls, row, cls.__name__)


def read_json_file(path: str | Path, what: str, writer: str) -> Any:
    """The JSON value in a file; ValueError in one line naming ``what`` (e.g. "intrinsics") and the
    problem (unreadable, not UTF-8 JSON: "as <writer> writes")."""
    try:
        return json.loads(Path(path).read_bytes().decode("utf-8"))
    except OSError as exc:
        raise ValueError(f"cannot read {what} {path}: {exc.strerror or exc}") from None
    except (UnicodeDecodeError, json.JSONDecodeError):
        raise ValueError(f"{what} {path} is not a JSON file (as {writer} writes)") from None
