"""The one lookup behind every registry of named implementations.

Identifiers (:data:`idcontrol.models.IDENTIFIERS`), controllers
(:data:`idcontrol.control.CONTROLLERS`), estimators
(:data:`idcontrol.estimation.ESTIMATORS`) and scenarios
(:data:`idcontrol.scenarios.SCENARIOS`) are tables ``name -> (module, attribute,
description)``.  A bare module name is a module of the registry's own package; a dotted
one (``"mypackage.mymethod"``) is imported as it is, so an implementation may live
outside idcontrol.  Nothing is imported until a name is looked up, so a registry line
costs nothing at ``import idcontrol``.

For example :func:`idcontrol.models.identify` finds its fit function with
``registered("identifier", name, IDENTIFIERS, __name__)``.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from types import ModuleType
from typing import Any

from .errors import ConfigError, check_name

__all__ = ["registered_module", "registered"]


def _entry(kind: str, name: str, registry: Mapping[str, tuple]) -> tuple:
    check_name(kind, name, registry)
    entry = registry[name]
    if not (isinstance(entry, tuple) and len(entry) >= 2 and all(isinstance(e, str) for e in entry[:2])):
        raise ConfigError(f"{kind} registry entry {name!r}: expected (module, attribute, description) strings, "
                          f"received {entry!r}")
    return entry


def registered_module(kind: str, name: str, registry: Mapping[str, tuple], package: str) -> ModuleType:
    """The module registered under ``name`` in ``registry``, imported.

    Parameters
    ----------
    kind : str
        What the registry holds (``"identifier"``, ``"controller"``, ...), for the messages.
    name : str
        The registered name.
    registry : mapping
        ``name -> (module, attribute, description)``.
    package : str
        The package a bare module name belongs to (the registry's own, ``__name__``).

    Raises
    ------
    UnknownNameError
        ``name`` is not registered; the message lists the valid names.
    ConfigError
        The entry is not a tuple of strings.
    """
    module = _entry(kind, name, registry)[0]
    return importlib.import_module(module if "." in module else f"{package}.{module}")


def registered(kind: str, name: str, registry: Mapping[str, tuple], package: str) -> Any:
    """The object (function, class) registered under ``name``: attribute ``registry[name][1]`` of its module.

    As :func:`registered_module`; a module without that attribute raises :class:`ConfigError`.
    """
    attribute = _entry(kind, name, registry)[1]
    module = registered_module(kind, name, registry, package)
    try:
        return getattr(module, attribute)
    except AttributeError:
        raise ConfigError(f"{kind} {name!r}: expected module {module.__name__!r} to define {attribute!r}, "
                          f"received a module without it") from None
