"""Strict loading of scenario and benchmark configuration files (TOML).

Configuration is a frozen dataclass; a file may set any of its fields and nothing
else.  An unknown key, a wrong type or a bad value is a :class:`ConfigError` naming
the file, the key, what was expected and what was received.
"""

from __future__ import annotations

import dataclasses
import tomllib
import typing
from pathlib import Path
from typing import Any

from .errors import ConfigError


def _type_ok(value: Any, tp) -> bool:
    origin = typing.get_origin(tp)
    if tp is Any:
        return True
    if origin is typing.Union or str(origin) == "<class 'types.UnionType'>":
        return any(_type_ok(value, a) for a in typing.get_args(tp))
    if tp is type(None):
        return value is None
    if tp is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if tp is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if tp in (str, bool):
        return isinstance(value, tp)
    if origin in (list, tuple) or tp in (list, tuple):
        if not isinstance(value, (list, tuple)):
            return False
        args = typing.get_args(tp)
        if not args:
            return True
        inner = args[0]
        return all(_type_ok(v, inner) for v in value)
    if origin is dict or tp is dict:
        return isinstance(value, dict)
    return True


def _describe(tp) -> str:
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def from_mapping(cls, data: dict, where: str = "config"):
    """Build the dataclass ``cls`` from ``data``, strictly."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a table of settings, received {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(f"{where}: unknown key {unknown[0]!r}; valid keys: {', '.join(sorted(fields))}")
    kwargs = {}
    for key, value in data.items():
        tp = hints.get(key, Any)
        if not _type_ok(value, tp):
            raise ConfigError(f"{where}: {key}: expected {_describe(tp)}, received {value!r}")
        if isinstance(value, list) and typing.get_origin(tp) is tuple or (
                isinstance(value, list) and "tuple" in str(tp)):
            value = tuple(value)
        kwargs[key] = value
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"{where}: {exc}") from None


def read_toml(path) -> dict:
    """The table in a TOML file; a missing file or bad TOML is a :class:`ConfigError`."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"config file {str(path)!r} does not exist")
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None


def load_config(path, cls):
    """Read a TOML file into the dataclass ``cls`` (see :func:`from_mapping`)."""
    return from_mapping(cls, read_toml(path), where=str(path))
