"""The stored results as strict JSON: :func:`to_json_value` writes a value, the ``read_*`` functions read one back.

The rows of ``results.jsonl`` and the record in ``run.json`` are frozen dataclasses
written as strict JSON: non-finite numbers become the strings ``"inf"``, ``"-inf"`` and
``"nan"``, so any tool can read them.  Reading one back checks every value against the
type annotation of its field (:func:`read_value`, :func:`read_dataclass`): a missing field,
an unknown one or a value of the wrong type is a :class:`ResultsError` that names the
file, the line and the field, in the form "expected ..., received ...".
"""

from __future__ import annotations

import dataclasses
import math
import typing

import numpy as np

from ..errors import DataError

__all__ = ["ResultsError", "StaleResultsError", "to_json_value", "schema_error", "read_float", "read_int",
           "read_bool", "read_str", "read_list", "read_value", "check_keys", "read_dataclass"]

_NON_FINITE = {"inf": math.inf, "-inf": -math.inf, "nan": math.nan}


class ResultsError(DataError):
    """A stored result that does not follow the schema (names the field, the file and the line)."""


class StaleResultsError(ResultsError):
    """Stored rows computed by other code than the running one (names the options that reuse or recompute them)."""


def to_json_value(obj):
    """A strict-JSON-ready copy: numpy to Python, tuples to lists, non-finite floats to "inf" / "-inf" / "nan"."""
    if isinstance(obj, dict):
        return {str(k): to_json_value(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_json_value(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_json_value(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        if math.isfinite(v):
            return v
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")
    if obj is None or isinstance(obj, str):
        return obj
    return str(obj)


def schema_error(where: str, path: str, expected: str, value) -> ResultsError:
    """The :class:`ResultsError` for a value at ``path`` (a field, ``metrics.cost``) of ``where`` (a file and line)."""
    return ResultsError(f"{where}: {path}: expected {expected}, received {value!r}")


def read_float(value, where: str, path: str) -> float:
    """A number, or one of the strings ``"inf"``, ``"-inf"``, ``"nan"``, as a float."""
    if isinstance(value, str) and value in _NON_FINITE:
        return _NON_FINITE[value]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise schema_error(where, path, 'a number (or "inf", "-inf", "nan")', value)
    return float(value)


def read_int(value, where: str, path: str) -> int:
    """An int (a bool or a float is refused)."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise schema_error(where, path, "an int", value)
    return value


def read_bool(value, where: str, path: str) -> bool:
    """``true`` or ``false``."""
    if not isinstance(value, bool):
        raise schema_error(where, path, "true or false", value)
    return value


def read_str(value, where: str, path: str) -> str:
    """A string."""
    if not isinstance(value, str):
        raise schema_error(where, path, "a str", value)
    return value


def read_list(value, where: str, path: str) -> list:
    """A JSON list."""
    if not isinstance(value, list):
        raise schema_error(where, path, "a list", value)
    return value


def read_value(value, hint, where: str, path: str):
    """``value`` checked (and converted) against the type annotation ``hint``."""
    args = typing.get_args(hint)
    if type(None) in args:  # X | None
        if value is None:
            return None
        (inner,) = [a for a in args if a is not type(None)]
        return read_value(value, inner, where, path)
    origin = typing.get_origin(hint) or hint
    if hint is float:
        return read_float(value, where, path)
    if hint is int:
        return read_int(value, where, path)
    if hint is bool:
        return read_bool(value, where, path)
    if hint is str:
        return read_str(value, where, path)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise schema_error(where, path, "a list", value)
        inner = args[0] if args else float  # a bare ``tuple`` in this package's results holds numbers
        return tuple(read_value(v, inner, where, f"{path}[{i}]") for i, v in enumerate(value))
    if origin is dict:
        if not isinstance(value, dict):
            raise schema_error(where, path, "a table", value)
        if not args:
            return dict(value)
        return {read_str(k, where, path): read_value(v, args[1], where, f"{path}.{k}") for k, v in value.items()}
    if dataclasses.is_dataclass(hint):
        return read_dataclass(hint, value, where, path)
    raise ResultsError(f"{where}: {path}: the schema has a field of type {hint!r} that cannot be read")


def check_keys(doc, known, where: str, path: str, required=()) -> None:
    """Refuse a ``doc`` that is not a JSON object, has a key not in ``known`` or lacks one of ``required``."""
    if not isinstance(doc, dict):
        raise schema_error(where, path or "row", "a JSON object", doc)
    unknown = sorted(set(doc) - set(known))
    if unknown:
        raise ResultsError(f"{where}: {path + '.' if path else ''}{unknown[0]}: unknown field; valid fields: "
                           f"{', '.join(known)}")
    for name in required:
        if name not in doc:
            raise ResultsError(f"{where}: {path + '.' if path else ''}{name}: missing field")


def read_dataclass(cls, doc, where: str, path: str):
    """An instance of the flat dataclass ``cls`` from its ``asdict``-like JSON form, every field checked."""
    hints = typing.get_type_hints(cls)
    fields = [f for f in dataclasses.fields(cls) if f.init]
    required = [f.name for f in fields if f.default is dataclasses.MISSING
                and f.default_factory is dataclasses.MISSING]
    check_keys(doc, [f.name for f in fields], where, path, required)
    return cls(**{name: read_value(value, hints[name], where, f"{path}.{name}") for name, value in doc.items()})
