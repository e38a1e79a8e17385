"""The results schema: one :class:`CellResult` per benchmark cell, validated when read back.

A benchmark writes one JSON line per finished cell (``results.jsonl``) and a
``run.json`` beside it; the report and the sweep scenarios read them.  This module
states the schema of both once, as frozen dataclasses, so that writer and readers
cannot drift apart:

* :class:`CellResult` -- a cell's key and role, its :class:`~idcontrol.experiment.Experiment`
  (the axes: plant, task, signal, identifier, controller, condition, seed, ...), fit
  time, open-loop :class:`~idcontrol.evaluation.ModelScores`, closed-loop
  :class:`~idcontrol.closed_loop.ClosedLoopMetrics`, :class:`SolveTimeStats`, the cost
  ratio to its oracle, failure and reason, the path of its stored trajectory;
* :class:`RunRecord` -- what ``run.json`` holds: the grid's cells, the skipped
  combinations, the configuration, command, library versions and machine.

On disk a row is flat JSON: the Experiment's fields sit beside the cell's own (the
layout rows had before this module existed, so stores written then still load).
Non-finite numbers are written as the strings ``"inf"``, ``"-inf"``, ``"nan"``
(strict JSON, readable by any tool).  Reading a row checks every field: a missing
field, an unknown one or a value of the wrong type is a :class:`ResultsError` naming
the field and the file and line.

Example
-------
>>> from idcontrol.results import load_results
>>> cells = [r for r in load_results("out/benchmark") if r.role == "cell"]  # doctest: +SKIP
>>> cells[0].experiment.identifier, cells[0].cost_ratio  # doctest: +SKIP
"""

from __future__ import annotations

import dataclasses
import json
import math
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .closed_loop import ClosedLoopMetrics
from .errors import DataError
from .evaluation import ModelScores
from .experiment import Experiment, identifier_label
from .provenance import Provenance

__all__ = ["CellResult", "SolveTimeStats", "Provenance", "with_absolute_ratios", "closed_loop_group", "RunRecord",
           "GridEntry", "GridSummary", "SkippedCombination", "ResultsError", "StaleResultsError", "load_results",
           "read_results", "read_run", "to_json_value", "RESULTS_FILE", "RUN_FILE", "ROLES", "STATUSES"]

#: file names inside a benchmark's output directory
RESULTS_FILE = "results.jsonl"
RUN_FILE = "run.json"

#: a cell is compared with its oracle (the same controller kind on the true model); a "horizon_check" row
#: is an oracle run again with its horizon doubled (how close to optimal the oracle is)
ROLES = ("cell", "oracle", "horizon_check")
STATUSES = ("ok", "failed")

_NON_FINITE = {"inf": math.inf, "-inf": -math.inf, "nan": math.nan}


class ResultsError(DataError):
    """A stored result that does not follow the schema (names the field, the file and the line)."""


class StaleResultsError(ResultsError):
    """Stored rows computed by other code than the running one (names the options that reuse or recompute them)."""


# --- JSON values -------------------------------------------------------------------------------------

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


def _bad(where: str, path: str, expected: str, value) -> ResultsError:
    return ResultsError(f"{where}: {path}: expected {expected}, received {value!r}")


def _as_float(value, where: str, path: str) -> float:
    if isinstance(value, str) and value in _NON_FINITE:
        return _NON_FINITE[value]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _bad(where, path, 'a number (or "inf", "-inf", "nan")', value)
    return float(value)


def _as_int(value, where: str, path: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise _bad(where, path, "an int", value)
    return value


def _as_bool(value, where: str, path: str) -> bool:
    if not isinstance(value, bool):
        raise _bad(where, path, "true or false", value)
    return value


def _as_str(value, where: str, path: str) -> str:
    if not isinstance(value, str):
        raise _bad(where, path, "a str", value)
    return value


def _as_hint(value, hint, where: str, path: str):
    """``value`` checked (and converted) against the type annotation ``hint``."""
    args = typing.get_args(hint)
    if type(None) in args:  # X | None
        if value is None:
            return None
        (inner,) = [a for a in args if a is not type(None)]
        return _as_hint(value, inner, where, path)
    origin = typing.get_origin(hint) or hint
    if hint is float:
        return _as_float(value, where, path)
    if hint is int:
        return _as_int(value, where, path)
    if hint is bool:
        return _as_bool(value, where, path)
    if hint is str:
        return _as_str(value, where, path)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise _bad(where, path, "a list", value)
        inner = args[0] if args else float  # a bare ``tuple`` in this package's results holds numbers
        return tuple(_as_hint(v, inner, where, f"{path}[{i}]") for i, v in enumerate(value))
    if origin is dict:
        if not isinstance(value, dict):
            raise _bad(where, path, "a table", value)
        return dict(value)
    if dataclasses.is_dataclass(hint):
        return _read_dataclass(hint, value, where, path)
    raise ResultsError(f"{where}: {path}: the schema has a field of type {hint!r} that cannot be read")


def _check_keys(doc, known, where: str, path: str, required=()) -> None:
    if not isinstance(doc, dict):
        raise _bad(where, path or "row", "a JSON object", doc)
    unknown = sorted(set(doc) - set(known))
    if unknown:
        raise ResultsError(f"{where}: {path + '.' if path else ''}{unknown[0]}: unknown field; valid fields: "
                           f"{', '.join(known)}")
    for name in required:
        if name not in doc:
            raise ResultsError(f"{where}: {path + '.' if path else ''}{name}: missing field")


def _read_dataclass(cls, doc, where: str, path: str):
    """An instance of the flat dataclass ``cls`` from its ``asdict``-like JSON form, every field checked."""
    hints = typing.get_type_hints(cls)
    fields = [f for f in dataclasses.fields(cls) if f.init]
    required = [f.name for f in fields if f.default is dataclasses.MISSING
                and f.default_factory is dataclasses.MISSING]
    _check_keys(doc, [f.name for f in fields], where, path, required)
    return cls(**{name: _as_hint(value, hints[name], where, f"{path}.{name}") for name, value in doc.items()})


# --- nested parts of a row ---------------------------------------------------------------------------

@dataclass(frozen=True)
class SolveTimeStats:
    """Distribution of a cell's per-step ``controller.act`` wall times.

    Attributes
    ----------
    mean, p05, p25, p50, p75, p95, max : float
        Mean, percentiles and maximum over the steps, s (0 when no step ran).
    n : int
        Steps timed.
    dt : float
        Sampling period, s (the real-time budget of one step).
    """

    mean: float
    p05: float
    p25: float
    p50: float
    p75: float
    p95: float
    max: float
    n: int
    dt: float

    @classmethod
    def from_times(cls, times, dt: float) -> "SolveTimeStats":
        """The statistics of ``times`` (s, one per step) for sampling period ``dt``."""
        st = np.asarray(times, dtype=float)
        q = np.percentile(st, [5, 25, 50, 75, 95]) if st.size else np.zeros(5)
        return cls(mean=float(st.mean()) if st.size else 0.0, p05=float(q[0]), p25=float(q[1]), p50=float(q[2]),
                   p75=float(q[3]), p95=float(q[4]), max=float(st.max(initial=0.0)), n=int(st.size), dt=float(dt))

    def quartiles(self) -> np.ndarray:
        """``(p05, p25, p50, p75, p95)`` as an array, s."""
        return np.array([self.p05, self.p25, self.p50, self.p75, self.p95], float)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, doc, where: str = "row", path: str = "solve_time") -> "SolveTimeStats":
        return _read_dataclass(cls, doc, where, path)


def _metrics_from_dict(doc, where: str, path: str = "metrics") -> ClosedLoopMetrics:
    return _read_dataclass(ClosedLoopMetrics, doc, where, path)


_SCORE_PER_STATE = ("one_step_mse_per_state", "one_step_nrmse_per_state", "r2_per_state", "free_run_mse_per_state",
                    "free_run_nrmse_per_state", "fit_percent_per_state")
_SCORE_FLOATS = ("one_step_mse", "free_run_mse", "prediction_horizon_s", "spectral_radius")


def _scores_from_dict(doc, where: str, path: str = "scores") -> ModelScores:
    """The inverse of :meth:`ModelScores.to_dict` (per-state tables in ``state_names`` order; None -> NaN)."""
    names = [f.name for f in dataclasses.fields(ModelScores)]
    _check_keys(doc, names, where, path, names)
    state_names = tuple(_as_str(s, where, f"{path}.state_names[{i}]")
                        for i, s in enumerate(_as_list(doc["state_names"], where, f"{path}.state_names")))

    def number(value, p):
        return math.nan if value is None else _as_float(value, where, p)

    def per_state(table, p):
        if not isinstance(table, dict) or set(table) != set(state_names):
            raise _bad(where, p, f"a table with one number per state {list(state_names)}", table)
        return tuple(number(table[n], f"{p}.{n}") for n in state_names)

    horizons = tuple(_as_int(k, where, f"{path}.horizons[{i}]")
                     for i, k in enumerate(_as_list(doc["horizons"], where, f"{path}.horizons")))
    k_step = doc["k_step_nrmse"]
    if not isinstance(k_step, dict) or set(k_step) != {str(k) for k in horizons}:
        raise _bad(where, f"{path}.k_step_nrmse", f"a table with one entry per horizon {list(horizons)}", k_step)
    warnings = _as_list(doc["warnings"], where, f"{path}.warnings")
    return ModelScores(
        model=_as_str(doc["model"], where, f"{path}.model"), state_names=state_names,
        dt=_as_float(doc["dt"], where, f"{path}.dt"),
        n_trajectories=_as_int(doc["n_trajectories"], where, f"{path}.n_trajectories"),
        n_transitions=_as_int(doc["n_transitions"], where, f"{path}.n_transitions"),
        **{k: number(doc[k], f"{path}.{k}") for k in _SCORE_FLOATS},
        **{k: per_state(doc[k], f"{path}.{k}") for k in _SCORE_PER_STATE},
        horizons=horizons,
        k_step_nrmse=tuple(per_state(k_step[str(k)], f"{path}.k_step_nrmse.{k}") for k in horizons),
        prediction_horizon=_as_int(doc["prediction_horizon"], where, f"{path}.prediction_horizon"),
        tolerance=_as_float(doc["tolerance"], where, f"{path}.tolerance"),
        warnings=tuple(_as_str(w, where, f"{path}.warnings[{i}]") for i, w in enumerate(warnings)))


def _as_list(value, where: str, path: str) -> list:
    if not isinstance(value, list):
        raise _bad(where, path, "a list", value)
    return value


# --- one row -----------------------------------------------------------------------------------------

#: the Experiment's fields: on disk they sit at the top level of a row
_EXPERIMENT_FIELDS = tuple(f.name for f in dataclasses.fields(Experiment))

#: Experiment fields added after rows were first written (a row without one gets the default)
_EXPERIMENT_ADDED = ("task_options",)

#: fields computed from the other rows when a store is loaded, never written
_DERIVED = ("absolute_ratio", "absolute_oracle")

#: a row that ran (status "ok") has these
_REQUIRED_WHEN_OK = ("cost", "terminated", "metrics", "solve_time")


@dataclass(frozen=True)
class CellResult:
    """One row of a benchmark store: a finished cell (or an oracle run).

    Attributes
    ----------
    key : str
        ``experiment.key()``: the cell's name in the store.
    role : {"cell", "oracle"}
        An oracle is the same controller kind on the true model, shared by the cells
        that differ only in their training data.
    condition : str
        Name of the grid's condition ("" for an oracle shared by several).
    experiment : Experiment
        What ran: plant, task, signal, identifier, controller, n_train, noise,
        mismatch, seed, ... (the cell's axes).
    status : {"ok", "failed"}
    oracle_key : str or None
        Key of the cell's oracle (None for an oracle).
    error : str or None
        Why the cell failed.
    fit_time, wall_time, cpu_time : float or None
        Identification time, the experiment's wall time and the worker's CPU time, s.
    started, finished : float or None
        Unix times.
    worker : str or None
        ``host:pid`` of the process that computed it.
    warnings : tuple of str
        The cell's first distinct warnings ("Category: message").
    cost : float or None
        Closed-loop cost on the true plant (None when the cell failed).
    terminated : bool or None
        The plant ended the episode early (pole fell, cart left the track).
    cost_ratio : float or None
        ``cost / oracle_cost``; ``inf`` when only this cell's plant terminated; 1 for
        an oracle; None when unknown (failed cell, failed or terminated oracle:
        ``oracle_error`` says why).
    metrics : ClosedLoopMetrics or None
    solve_time : SolveTimeStats or None
    scores : ModelScores or None
        Open-loop scores on validation data (None: not evaluated, or an oracle).
    oracle_cost : float or None
        The oracle's cost (NaN when the oracle failed).
    oracle_terminated : bool or None
    oracle_error : str or None
        Why there is no cost ratio.
    trajectory : str or None
        Path of the stored closed-loop trajectory (``.npz``), relative to the store's
        folder.
    provenance : Provenance or None
        The code that computed the row (idcontrol version, code fingerprint, library
        versions); None in rows written before it was recorded.
    absolute_ratio : float or None
        ``cost`` divided by the cost of the best controller on the true model for the
        same task and closed-loop conditions (the cheapest oracle of the grid that kept
        every bound; :func:`with_absolute_ratios`, which :func:`load_results` applies);
        inf when the cell failed or its plant terminated; None when there is no such
        oracle.  Not stored: it depends on the other rows of the grid.
    absolute_oracle : str or None
        The controller kind of that best oracle.
    """

    key: str
    role: str
    condition: str
    experiment: Experiment
    status: str
    oracle_key: str | None = None
    error: str | None = None
    fit_time: float | None = None
    wall_time: float | None = None
    cpu_time: float | None = None
    started: float | None = None
    finished: float | None = None
    worker: str | None = None
    warnings: tuple[str, ...] = ()
    cost: float | None = None
    terminated: bool | None = None
    cost_ratio: float | None = None
    metrics: ClosedLoopMetrics | None = None
    solve_time: SolveTimeStats | None = None
    scores: ModelScores | None = None
    oracle_cost: float | None = None
    oracle_terminated: bool | None = None
    oracle_error: str | None = None
    trajectory: str | None = None
    provenance: Provenance | None = None
    absolute_ratio: float | None = dataclasses.field(default=None, compare=False)
    absolute_oracle: str | None = dataclasses.field(default=None, compare=False)

    def __post_init__(self):
        if self.role not in ROLES:
            raise ResultsError(f"CellResult.role: expected one of {list(ROLES)}, received {self.role!r}")
        if self.status not in STATUSES:
            raise ResultsError(f"CellResult.status: expected one of {list(STATUSES)}, received {self.status!r}")
        if not isinstance(self.experiment, Experiment):
            raise ResultsError(f"CellResult.experiment: expected an Experiment, received "
                               f"{type(self.experiment).__name__}")
        if self.ok:
            missing = [name for name in _REQUIRED_WHEN_OK if getattr(self, name) is None]
            if missing:
                raise ResultsError(f"CellResult.{missing[0]}: expected a value in a row with status 'ok', "
                                   f"received None")
        object.__setattr__(self, "warnings", tuple(self.warnings))

    # the axes, read often enough to deserve a name of their own
    @property
    def ok(self) -> bool:
        """The cell ran (it may still have terminated early)."""
        return self.status == "ok"

    @property
    def plant(self) -> str:
        return self.experiment.plant

    @property
    def identifier_label(self) -> str:
        """The identifier as reports show it: ``"true (mass ×1.3)"`` for a ruler, else the name."""
        return identifier_label(self.experiment)

    @property
    def is_ruler(self) -> bool:
        """The true model with deliberately wrong parameters (a cell, not an oracle)."""
        return self.role == "cell" and self.experiment.identifier == "true"

    @property
    def task(self) -> str:
        return self.experiment.task

    @property
    def signal(self) -> str:
        return self.experiment.signal

    @property
    def identifier(self) -> str:
        return self.experiment.identifier

    @property
    def controller(self) -> str:
        return self.experiment.controller

    @property
    def seed(self) -> int:
        return self.experiment.seed

    @property
    def n_train(self) -> int:
        return self.experiment.n_train

    @property
    def n_steps(self) -> int:
        return self.experiment.n_steps

    @property
    def clean(self) -> bool:
        """Noise-free training data and closed loop, nominal plant."""
        e = self.experiment
        return not e.mismatch and e.noise == 0.0 and e.train_noise == 0.0

    @property
    def success(self) -> bool:
        """Ran, kept every state bound, did not terminate (``ClosedLoopMetrics.success``)."""
        return self.metrics is not None and bool(self.metrics.success)

    def ranking_ratio(self) -> float:
        """The cost ratio for ranking: inf when the cell failed (a method that breaks is never cheap),
        NaN when unknown, else :attr:`cost_ratio` (inf when the plant terminated early)."""
        if not self.ok:
            return math.inf
        return math.nan if self.cost_ratio is None else float(self.cost_ratio)

    # --- (de)serialisation ---

    def to_dict(self) -> dict[str, Any]:
        """The row as written to the store (flat: the Experiment's fields at the top level).

        Floats stay floats (inf and NaN included); :func:`to_json_value` makes it strict JSON.
        """
        exp = dataclasses.asdict(self.experiment)
        for name in _EXPERIMENT_ADDED:
            if not exp[name]:
                del exp[name]  # written only when set, as rows had it before the field existed
        return {
            "key": self.key, "role": self.role, "condition": self.condition, "oracle_key": self.oracle_key, **exp,
            "trajectory": self.trajectory, "status": self.status, "error": self.error, "fit_time": self.fit_time,
            "wall_time": self.wall_time, "cpu_time": self.cpu_time, "started": self.started,
            "finished": self.finished, "worker": self.worker, "warnings": list(self.warnings), "cost": self.cost,
            "terminated": self.terminated,
            "metrics": None if self.metrics is None else self.metrics.to_dict(),
            "cost_ratio": self.cost_ratio,
            "solve_time": None if self.solve_time is None else self.solve_time.to_dict(),
            "scores": None if self.scores is None else self.scores.to_dict(),
            "oracle_cost": self.oracle_cost, "oracle_terminated": self.oracle_terminated,
            "oracle_error": self.oracle_error,
            "provenance": None if self.provenance is None else self.provenance.to_dict(),
        }

    def to_json(self) -> str:
        """One strict-JSON line (no newline)."""
        return json.dumps(to_json_value(self.to_dict()), allow_nan=False, separators=(",", ":"))

    @classmethod
    def from_dict(cls, doc: dict, where: str = "row") -> "CellResult":
        """A row read back, every field checked.

        Parameters
        ----------
        doc : dict
            What :meth:`to_dict` wrote (after a JSON round trip; rows written before
            this schema existed have the same layout and load too).
        where : str
            Where the row came from, for the error message (``"results.jsonl:12"``).

        Raises
        ------
        ResultsError
            A field missing, unknown or of the wrong type (the message names it and
            ``where``).
        """
        own = [f.name for f in dataclasses.fields(cls) if f.name not in ("experiment",) + _DERIVED]
        _check_keys(doc, own + list(_EXPERIMENT_FIELDS), where, "", ("key", "role", "status"))
        hints = typing.get_type_hints(cls)
        plain = {}
        for name in own:
            if name in ("metrics", "solve_time", "scores", "provenance") or name not in doc:
                continue
            plain[name] = _as_hint(doc[name], hints[name], where, name)
        if plain.get("role") == "oracle":
            plain.setdefault("condition", "")
        elif "condition" not in plain:
            raise ResultsError(f"{where}: condition: missing field")
        status = plain["status"]
        if status not in STATUSES:
            raise _bad(where, "status", f"one of {list(STATUSES)}", status)
        if plain["role"] not in ROLES:
            raise _bad(where, "role", f"one of {list(ROLES)}", plain["role"])
        if status == "ok":
            for name in _REQUIRED_WHEN_OK:
                if doc.get(name) is None:
                    raise ResultsError(f"{where}: {name}: missing field (a row with status 'ok' has it)")
        nested = {}
        if doc.get("metrics") is not None:
            nested["metrics"] = _metrics_from_dict(doc["metrics"], where)
        if doc.get("solve_time") is not None:
            nested["solve_time"] = SolveTimeStats.from_dict(doc["solve_time"], where)
        if doc.get("scores") is not None:
            nested["scores"] = _scores_from_dict(doc["scores"], where)
        if doc.get("provenance") is not None:
            nested["provenance"] = _read_dataclass(Provenance, doc["provenance"], where, "provenance")
        return cls(experiment=_experiment_from_dict(doc, where), **plain, **nested)


def _experiment_from_dict(doc: dict, where: str) -> Experiment:
    hints = typing.get_type_hints(Experiment)
    fields = {}
    for name in _EXPERIMENT_FIELDS:
        if name not in doc and (name in _EXPERIMENT_ADDED or name in ("estimator", "estimator_options")):
            continue  # a row written before the field existed: its default
        if name not in doc:
            raise ResultsError(f"{where}: {name}: missing field (the cell's experiment)")
        fields[name] = _as_hint(doc[name], hints[name], where, name)
    try:
        return Experiment(**fields)
    except (ValueError, TypeError) as exc:
        raise ResultsError(f"{where}: the cell's experiment is not valid: {exc}") from None


# --- the second ratio: to the best controller on the true model --------------------------------------

def closed_loop_group(exp: Experiment) -> tuple:
    """What two runs must share to be compared in closed loop, the controller aside.

    The plant, task, initial state, closed-loop noise, plant mismatch, number of steps
    and seed: a cell and every oracle with the same group ran the same closed loop.
    """
    return (exp.plant, exp.task, exp.x0, float(exp.noise), json.dumps(exp.mismatch, sort_keys=True),
            exp.n_steps, exp.seed)


def with_absolute_ratios(rows: list[CellResult]) -> list[CellResult]:
    """The rows with :attr:`CellResult.absolute_ratio` filled in from the oracles among them.

    For each closed-loop group (:func:`closed_loop_group`) the reference is the cheapest
    oracle (a controller kind on the true model) that ran, did not terminate and kept
    every state bound; a row's absolute ratio is its cost divided by that oracle's
    (``inf`` for a row that failed or terminated; None when the group has no such
    oracle).  Horizon-check rows are left as they are.
    """
    best: dict[tuple, CellResult] = {}
    for r in rows:
        if r.role == "oracle" and r.ok and not r.terminated and r.success and np.isfinite(r.cost):
            g = closed_loop_group(r.experiment)
            if g not in best or r.cost < best[g].cost:
                best[g] = r
    out = []
    for r in rows:
        if r.role == "horizon_check":
            out.append(r)
            continue
        b = best.get(closed_loop_group(r.experiment))
        if b is None:
            value = None
        elif not r.ok or r.terminated:
            value = math.inf
        else:
            value = float(r.cost) / float(b.cost) if b.cost > 0 else math.nan
        out.append(dataclasses.replace(r, absolute_ratio=value, absolute_oracle=None if b is None else b.controller))
    return out


# --- run.json ----------------------------------------------------------------------------------------

@dataclass(frozen=True)
class GridEntry:
    """A cell of the grid a run recorded: its key, role, condition and oracle."""

    key: str
    role: str
    condition: str
    oracle_key: str | None = None


@dataclass(frozen=True)
class SkippedCombination:
    """An identifier x controller pair the experiment refuses on a plant, and why."""

    plant: str
    identifier: str
    controller: str
    reason: str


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
            raise _bad(where, "config", "a table", config)

        def names(key):
            value = config.get(key, [])  # a config written by a version without this axis
            if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
                raise _bad(where, f"config.{key}", "a list of str", value)
            return tuple(value)

        conditions = config.get("conditions", [])
        if not isinstance(conditions, list) or not all(
                isinstance(c, dict) and isinstance(c.get("name"), str) for c in conditions):
            raise _bad(where, "config.conditions", "a list of tables with a name", conditions)
        name = config.get("name", cls.name)
        return cls(name=_as_str(name, where, "config.name"), plants=names("plants"), signals=names("signals"),
                   identifiers=names("identifiers"), controllers=names("controllers"), tasks=names("tasks"),
                   conditions=tuple(conditions), settings={k: config[k] for k in GRID_SETTINGS if config.get(k)})


@dataclass(frozen=True)
class RunRecord:
    """What ``run.json`` records about a benchmark run.

    Attributes
    ----------
    status : {"running", "complete", "incomplete"}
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
        """A record read back, checked like a :class:`CellResult`."""
        fields = {f.name: f for f in dataclasses.fields(cls)}
        _check_keys(doc, list(fields), where, "")
        hints = typing.get_type_hints(cls)
        kwargs: dict[str, Any] = {}
        for name, value in doc.items():
            if name == "cells":
                kwargs[name] = tuple(_read_dataclass(GridEntry, c, where, f"cells[{i}]") for i, c in
                                     enumerate(_as_list(value, where, name)))
            elif name == "skipped":
                kwargs[name] = tuple(_read_dataclass(SkippedCombination, s, where, f"skipped[{i}]") for i, s in
                                     enumerate(_as_list(value, where, name)))
            else:
                kwargs[name] = _as_hint(value, hints[name], where, name)
        record = cls(**kwargs)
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


# --- reading a store ---------------------------------------------------------------------------------

def read_results(path) -> dict[str, CellResult]:
    """Every row of a ``results.jsonl`` by key (the last row of a key wins).

    A line that is not JSON (cut by a kill in the middle of a write) is skipped: the
    benchmark computes that cell again.  A JSON line that does not follow the schema
    is an error.

    Raises
    ------
    ResultsError
        Naming the file, the line and the field.
    """
    path = Path(path)
    rows: dict[str, CellResult] = {}
    if not path.exists():
        return rows
    data = path.read_bytes()
    for lineno, line in enumerate(data.split(b"\n"), start=1):
        if not line.strip():
            continue
        try:
            doc = json.loads(line)
        except (json.JSONDecodeError, UnicodeDecodeError):
            continue
        row = CellResult.from_dict(doc, where=f"{path}:{lineno}")
        rows[row.key] = row
    return rows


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
        (:func:`with_absolute_ratios`).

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
