"""The results schema: one :class:`CellResult` per benchmark cell, validated when read back.

A benchmark writes one JSON line per finished cell (``results.jsonl``); the report and the
sweep scenarios read them.  The package states the schema of a row once, as frozen
dataclasses, so that writer and readers cannot drift apart:

* :mod:`.cell` -- :class:`CellResult` (a cell's key and role, its
  :class:`~idcontrol.experiment.Experiment`, open-loop scores, closed-loop metrics,
  :class:`SolveTimeStats`, the cost ratio to its oracle, failure and reason) and
  :func:`read_results`;
* :mod:`.ratios` -- the second ratio of a row, to the best controller on the true model
  (:func:`with_absolute_ratios`);
* :mod:`.json_values` -- strict JSON (non-finite numbers as the strings ``"inf"``,
  ``"-inf"``, ``"nan"``) and the checked reading of every field: a missing field, an
  unknown one or a value of the wrong type is a :class:`ResultsError` naming the field and
  the file and line.

What a benchmark run records beside its rows (``run.json``) and the rows of a benchmark's
folder in the order of its grid are :mod:`idcontrol.benchmark.record`'s
(:class:`~idcontrol.benchmark.record.RunRecord`, :func:`~idcontrol.benchmark.record.load_results`).

Example
-------
>>> from idcontrol.results import read_results
>>> rows = read_results("out/benchmark/results.jsonl")  # doctest: +SKIP
>>> [(r.identifier, r.cost_ratio) for r in rows.values() if r.role == "cell"]  # doctest: +SKIP
"""

from __future__ import annotations

from ..provenance import Provenance
from .cell import RESULTS_FILE, ROLES, STATUSES, CellResult, SolveTimeStats, read_results
from .json_values import ResultsError, StaleResultsError, to_json_value
from .ratios import closed_loop_group, with_absolute_ratios

__all__ = ["CellResult", "SolveTimeStats", "Provenance", "with_absolute_ratios", "closed_loop_group", "ResultsError",
           "StaleResultsError", "read_results", "to_json_value", "RESULTS_FILE", "ROLES", "STATUSES"]
