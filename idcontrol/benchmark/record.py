"""What a benchmark run records in ``run.json``, and reading a benchmark's rows back with it.

* :class:`RunRecord` -- the grid's cells (:class:`GridEntry`), the skipped combinations
  (:class:`SkippedCombination`), the configuration (:class:`GridSummary`, the part a report
  shows), the command, the library versions and the machine; :func:`read_run` reads it back,
  every field checked (:mod:`idcontrol.results.json_values`);
* :func:`load_results` -- the rows of a benchmark's store (:class:`~idcontrol.results.CellResult`)
  in the order, roles and condition names of the grid its ``run.json`` records.

A :class:`GridEntry` is a :class:`~idcontrol.benchmark.grid.Cell` without its experiment: its
fields are taken from the cell's, so the two cannot drift apart.

Example
-------
>>> from idcontrol.benchmark import load_results
>>> cells = [r for r in load_results("out/benchmark") if r.role == "cell"]  # doctest: +SKIP
>>> cells[0].experiment.identifier, cells[0].cost_ratio  # doctest: +SKIP
"""

from __future__ import annotations

import dataclasses
import json
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..results import RESULTS_FILE, CellResult, read_results, with_absolute_ratios
from ..results.json_values import (
    ResultsError,
    check_keys,
    read_dataclass,
    read_list,
    read_str,
    read_value,
    schema_error,
)
from .grid import Cell

__all__ = ["RunRecord", "GridEntry", "GridSummary", "SkippedCombination", "GRID_SETTINGS", "RUN_STATUSES", "read_run",
           "load_results", "RUN_FILE"]

#: the file of a run's record inside a benchmark's output directory, beside ``results.jsonl``
RUN_FILE = "run.json"


def _entry_fields() -> list[tuple]:
    """The fields of :class:`~idcontrol.benchmark.grid.Cell` but its experiment, with their types and defaults."""
    return [(f.name, f.type) if f.default is dataclasses.MISSING else (f.name, f.type, field(default=f.default))
            for f in dataclasses.fields(Cell) if f.name != "experiment"]


def _entry_of(cls, cell: Cell):
    """The entry of ``cell`` in the record of its grid."""
    return cls(**{f.name: getattr(cell, f.name) for f in dataclasses.fields(cls)})


GridEntry = dataclasses.make_dataclass("GridEntry", _entry_fields(), frozen=True,
                                       namespace={"__module__": __name__, "of": classmethod(_entry_of)})
GridEntry.__doc__ = """A cell of the grid a run recorded: a :class:`~idcontrol.benchmark.grid.Cell` but its experiment.

    Its fields are the cell's (``key``, ``role``, ``condition``, ``oracle_key``; see
    :class:`~idcontrol.benchmark.grid.Cell`); ``GridEntry.of(cell)`` makes the entry of a cell.
    """


@dataclass(frozen=True)
class SkippedCombination:
    """An identifier x controller pair the experiment refuses on a plant, and why."""

    plant: str
    identifier: str
    controller: str
    reason: str


#: what ``RunRecord.status`` may be: under way; every cell stored; stopped before (resumable); stopped by an error
#: that is not a cell's (the executor did not start, ...), with ``RunRecord.reason``
RUN_STATUSES = ("running", "complete", "incomplete", "failed")

#: the grid settings a report lists beyond the axes, in this order
GRID_SETTINGS = ("plant_options", "signal_options", "identifier_options", "controller_options", "n_train",
                 "train_noise", "noise", "mismatch", "rulers", "check_horizon", "exclude")


@dataclass(frozen=True)
class GridSummary:
    """The part of a run's configuration a report shows (``BenchmarkConfig`` as written to ``run.json``).

    Attributes
    ----------
    name : str
        Title of the report.
    plants, signals, identifiers, controllers, tasks : tuple of str
        The grid's axes, in their configured order (``tasks`` empty: one task per plant).
    conditions : tuple of dict
        The conditions, each with its ``name`` and its Experiment overrides.
    settings : dict
        The non-empty settings of :data:`GRID_SETTINGS`, in that order.
    """

    name: str = "idcontrol benchmark"
    plants: tuple[str, ...] = ()
    signals: tuple[str, ...] = ()
    identifiers: tuple[str, ...] = ()
    controllers: tuple[str, ...] = ()
    conditions: tuple[dict, ...] = ()
    settings: dict = field(default_factory=dict)
    tasks: tuple[str, ...] = ()

    @property
    def condition_names(self) -> tuple[str, ...]:
        return tuple(c["name"] for c in self.conditions)

    def condition(self, name: str) -> dict | None:
        """The overrides of condition ``name`` (without its name), None when not in the grid."""
        for c in self.conditions:
            if c["name"] == name:
                return {k: v for k, v in c.items() if k != "name"}
        return None

    @classmethod
    def from_config(cls, config: dict, where: str) -> "GridSummary":
        """From ``dataclasses.asdict(BenchmarkConfig)`` (checked; other keys of the config are not read)."""
        if not isinstance(config, dict):
            raise schema_error(where, "config", "a table", config)

        def names(key):
            value = config.get(key, [])  # a config written by a version without this axis
            if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
                raise schema_error(where, f"config.{key}", "a list of str", value)
            return tuple(value)

        conditions = config.get("conditions", [])
        if not isinstance(conditions, list) or not all(
                isinstance(c, dict) and isinstance(c.get("name"), str) for c in conditions):
            raise schema_error(where, "config.conditions", "a list of tables with a name", conditions)
        name = config.get("name", cls.name)
        return cls(name=read_str(name, where, "config.name"), plants=names("plants"), signals=names("signals"),
                   identifiers=names("identifiers"), controllers=names("controllers"), tasks=names("tasks"),
                   conditions=tuple(conditions), settings={k: config[k] for k in GRID_SETTINGS if config.get(k)})


@dataclass(frozen=True)
class RunRecord:
    """What ``run.json`` records about a benchmark run.

    Attributes
    ----------
    status : {"running", "complete", "incomplete", "failed"}
        :data:`RUN_STATUSES`: "failed" when the run stopped on an error that is not a
        cell's (a cell's error is stored in its row), such as an executor that did not start.
    reason : str or None
        Why a "failed" (or interrupted, "incomplete") run stopped, in one line.
    started, finished : float or None
        Unix times.
    wall_time : float or None
        s.
    command : str or None
        The command line that ran it.
    reproduce : str or None
        A command that runs the same grid from the configuration saved beside it.
    python_call : str or None
        The same as a Python call.
    workers : int or None
    executor : str or None
    scheduler_address : str or None
    smoke : bool
    config : dict
        ``dataclasses.asdict(BenchmarkConfig)``.
    cells : tuple of GridEntry
        The grid, oracles first.
    skipped : tuple of SkippedCombination
    excluded : int
        Cells left out by the grid's ``exclude``.
    versions : dict
        Library -> version (None: not installed).
    machine : dict
        ``provenance.machine_info()``.
    counts : dict
        Cells, computed, reused, failed, skipped, excluded (when finished).
    """

    status: str = "running"
    reason: str | None = None
    started: float | None = None
    finished: float | None = None
    wall_time: float | None = None
    command: str | None = None
    reproduce: str | None = None
    python_call: str | None = None
    workers: int | None = None
    executor: str | None = None
    scheduler_address: str | None = None
    smoke: bool = False
    config: dict = field(default_factory=dict)
    cells: tuple[GridEntry, ...] = ()
    skipped: tuple[SkippedCombination, ...] = ()
    excluded: int = 0
    versions: dict = field(default_factory=dict)
    machine: dict = field(default_factory=dict)
    counts: dict = field(default_factory=dict)

    @property
    def grid(self) -> GridSummary:
        """The configuration's axes and settings (empty when the record has no configuration)."""
        return GridSummary.from_config(self.config, "run.json") if self.config else GridSummary()

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, doc: dict, where: str = "run.json") -> "RunRecord":
        """A record read back, checked like a :class:`~idcontrol.results.CellResult`."""
        fields = {f.name: f for f in dataclasses.fields(cls)}
        check_keys(doc, list(fields), where, "")
        hints = typing.get_type_hints(cls)
        kwargs: dict[str, Any] = {}
        for name, value in doc.items():
            if name == "cells":
                kwargs[name] = tuple(read_dataclass(GridEntry, c, where, f"cells[{i}]") for i, c in
                                     enumerate(read_list(value, where, name)))
            elif name == "skipped":
                kwargs[name] = tuple(read_dataclass(SkippedCombination, s, where, f"skipped[{i}]") for i, s in
                                     enumerate(read_list(value, where, name)))
            else:
                kwargs[name] = read_value(value, hints[name], where, name)
        record = cls(**kwargs)
        if record.status not in RUN_STATUSES:
            raise schema_error(where, "status", f"one of {', '.join(RUN_STATUSES)}", record.status)
        record.grid  # noqa: B018 - checks the configuration's axes now, naming the file, not when first used
        return record


def read_run(path) -> RunRecord:
    """The :class:`RunRecord` in ``run.json`` (``path`` is the file or the benchmark's folder)."""
    path = Path(path)
    if path.is_dir():
        path = path / RUN_FILE
    try:
        doc = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ResultsError(f"{path}: not JSON ({exc})") from None
    return RunRecord.from_dict(doc, where=str(path))


def load_results(path, *, grid_only: bool = True) -> list[CellResult]:
    """The rows of a benchmark store.

    Parameters
    ----------
    path : path-like
        ``results.jsonl`` or the benchmark's output directory.
    grid_only : bool
        If a ``run.json`` lies beside the store, keep only the rows of the grid it
        records (a store may hold cells of earlier, larger grids) and label them with
        that grid's roles and condition names.

    Returns
    -------
    list of CellResult
        One per cell, in the grid's order when known, with their absolute ratios
        (:func:`~idcontrol.results.with_absolute_ratios`).

    Raises
    ------
    FileNotFoundError
        No store at ``path``.
    ResultsError
        A row (or ``run.json``) that does not follow the schema.
    """
    path = Path(path)
    if path.is_dir():
        path = path / RESULTS_FILE
    if not path.exists():
        raise FileNotFoundError(f"no benchmark results at {str(path)!r} (expected a {RESULTS_FILE} file)")
    rows = read_results(path)
    run_file = path.parent / RUN_FILE
    if grid_only and run_file.exists():
        out = []
        for entry in read_run(run_file).cells:
            row = rows.get(entry.key)
            if row is not None:
                out.append(dataclasses.replace(row, role=entry.role, condition=entry.condition))
        return with_absolute_ratios(out)
    return with_absolute_ratios(list(rows.values()))
