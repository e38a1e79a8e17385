"""A row of a benchmark store: :class:`CellResult`, validated when read back, and :func:`read_results`.

A benchmark writes one JSON line per finished cell (``results.jsonl``); the report and the
sweep scenarios read them.  :class:`CellResult` states the schema of a row once, so that
writer and readers cannot drift apart: a cell's key and role, its
:class:`~idcontrol.experiment.Experiment` (the axes: plant, task, signal, identifier,
controller, condition, seed, ...), fit time, open-loop
:class:`~idcontrol.evaluation.ModelScores`, closed-loop
:class:`~idcontrol.closed_loop.ClosedLoopMetrics`, :class:`SolveTimeStats`, the cost ratio
to its oracle, failure and reason, the path of its stored trajectory, and its
:class:`~idcontrol.verdict.Verdict` (success, reasons, fallbacks), stored when the cell is
computed.  A row written before rows stored a verdict is judged from its stored metrics
when it is read (:attr:`CellResult.judged`), never by rebuilding its task.

On disk a row is flat JSON: the Experiment's fields sit beside the cell's own, the layout
of the oldest stores, which still load.  Reading a row checks every field
(:mod:`idcontrol.results.json_values`).
"""

from __future__ import annotations

import dataclasses
import json
import math
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..closed_loop import ClosedLoopMetrics
from ..errors import DataError
from ..evaluation import ModelScores
from ..experiment import Experiment, identifier_label
from ..provenance import Provenance
from ..verdict import JUDGED_FROM_METRICS, Verdict, judge_failure, judge_stored, ranking_ratio
from .json_values import (
    ResultsError,
    check_keys,
    read_dataclass,
    read_float,
    read_int,
    read_list,
    read_str,
    read_value,
    schema_error,
    to_json_value,
)

__all__ = ["CellResult", "SolveTimeStats", "read_results", "RESULTS_FILE", "ROLES", "STATUSES"]

#: the file of a benchmark's rows inside its output directory
RESULTS_FILE = "results.jsonl"

#: a cell is compared with its oracle (the same controller kind on the true model); a "horizon_check" row
#: is an oracle run again with its horizon doubled (how close to optimal the oracle is)
ROLES = ("cell", "oracle", "horizon_check")
STATUSES = ("ok", "failed")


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
        return read_dataclass(cls, doc, where, path)


def _metrics_from_dict(doc, where: str, path: str = "metrics") -> ClosedLoopMetrics:
    return read_dataclass(ClosedLoopMetrics, doc, where, path)


_SCORE_PER_STATE = ("one_step_mse_per_state", "one_step_nrmse_per_state", "r2_per_state", "free_run_mse_per_state",
                    "free_run_nrmse_per_state", "fit_percent_per_state")
_SCORE_FLOATS = ("one_step_mse", "free_run_mse", "prediction_horizon_s", "spectral_radius")


def _scores_from_dict(doc, where: str, path: str = "scores") -> ModelScores:
    """The inverse of :meth:`ModelScores.to_dict` (per-state tables in ``state_names`` order; None -> NaN)."""
    names = [f.name for f in dataclasses.fields(ModelScores)]
    check_keys(doc, names, where, path, names)
    state_names = tuple(read_str(s, where, f"{path}.state_names[{i}]")
                        for i, s in enumerate(read_list(doc["state_names"], where, f"{path}.state_names")))

    def number(value, p):
        return math.nan if value is None else read_float(value, where, p)

    def per_state(table, p):
        if not isinstance(table, dict) or set(table) != set(state_names):
            raise schema_error(where, p, f"a table with one number per state {list(state_names)}", table)
        return tuple(number(table[n], f"{p}.{n}") for n in state_names)

    horizons = tuple(read_int(k, where, f"{path}.horizons[{i}]")
                     for i, k in enumerate(read_list(doc["horizons"], where, f"{path}.horizons")))
    k_step = doc["k_step_nrmse"]
    if not isinstance(k_step, dict) or set(k_step) != {str(k) for k in horizons}:
        raise schema_error(where, f"{path}.k_step_nrmse", f"a table with one entry per horizon {list(horizons)}",
                           k_step)
    warnings = read_list(doc["warnings"], where, f"{path}.warnings")
    return ModelScores(
        model=read_str(doc["model"], where, f"{path}.model"), state_names=state_names,
        dt=read_float(doc["dt"], where, f"{path}.dt"),
        n_trajectories=read_int(doc["n_trajectories"], where, f"{path}.n_trajectories"),
        n_transitions=read_int(doc["n_transitions"], where, f"{path}.n_transitions"),
        **{k: number(doc[k], f"{path}.{k}") for k in _SCORE_FLOATS},
        **{k: per_state(doc[k], f"{path}.{k}") for k in _SCORE_PER_STATE},
        horizons=horizons,
        k_step_nrmse=tuple(per_state(k_step[str(k)], f"{path}.k_step_nrmse.{k}") for k in horizons),
        prediction_horizon=read_int(doc["prediction_horizon"], where, f"{path}.prediction_horizon"),
        tolerance=read_float(doc["tolerance"], where, f"{path}.tolerance"),
        warnings=tuple(read_str(w, where, f"{path}.warnings[{i}]") for i, w in enumerate(warnings)))


#: the Experiment's fields: on disk they sit at the top level of a row
_EXPERIMENT_FIELDS = tuple(f.name for f in dataclasses.fields(Experiment))

#: Experiment fields added after rows were first written (a row without one gets the default)
_EXPERIMENT_ADDED = ("task_options",)

#: fields computed from the other rows when a store is loaded, never written
_DERIVED = ("absolute_ratio", "absolute_oracle")

#: nested dataclasses of a row, read by their own schema
_NESTED = ("metrics", "solve_time", "scores", "provenance", "verdict")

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
        every bound; :func:`~idcontrol.results.with_absolute_ratios`, which
        :func:`~idcontrol.benchmark.record.load_results` applies);
        inf when the cell failed or its plant terminated; None when there is no such
        oracle.  Not stored: it depends on the other rows of the grid.
    absolute_oracle : str or None
        The controller kind of that best oracle.
    verdict : Verdict or None
        The verdict on the cell (:func:`idcontrol.verdict.judge`), stored when it was
        computed; None in rows written before rows stored one (:attr:`judged` then
        judges it from the stored metrics).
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
    verdict: Verdict | None = None
    _judged: Verdict | None = dataclasses.field(default=None, init=False, repr=False, compare=False)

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
        judged = self.verdict
        if judged is None:
            judged = judge_stored(self.metrics, cost_ratio=self.cost_ratio) if self.ok and self.metrics is not None \
                else judge_failure(self.error, judged=JUDGED_FROM_METRICS)
        object.__setattr__(self, "_judged", judged)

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
    def judged(self) -> Verdict:
        """The cell's :class:`~idcontrol.verdict.Verdict`: the stored one, or for a row written before rows
        stored one, the verdict on its stored metrics (``judged == "stored metrics"``)."""
        return self._judged

    @property
    def success(self) -> bool:
        """The verdict's success (:mod:`idcontrol.verdict`): ran, did not terminate, kept every state bound,
        passed the task's rule, and used a fallback in at most 5 % of its steps."""
        return self._judged.success

    def ranking_ratio(self) -> float:
        """The cost ratio for ranking (:func:`idcontrol.verdict.ranking_ratio`): inf when the cell failed,
        NaN when unknown, else :attr:`cost_ratio` (inf when the plant terminated early)."""
        return ranking_ratio(self.ok, self.cost_ratio)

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
            "verdict": None if self.verdict is None else self.verdict.to_dict(),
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
        own = [f.name for f in dataclasses.fields(cls) if f.init and f.name not in ("experiment",) + _DERIVED]
        check_keys(doc, own + list(_EXPERIMENT_FIELDS), where, "", ("key", "role", "status"))
        hints = typing.get_type_hints(cls)
        plain = {}
        for name in own:
            if name in _NESTED or name not in doc:
                continue
            plain[name] = read_value(doc[name], hints[name], where, name)
        if plain.get("role") == "oracle":
            plain.setdefault("condition", "")
        elif "condition" not in plain:
            raise ResultsError(f"{where}: condition: missing field")
        status = plain["status"]
        if status not in STATUSES:
            raise schema_error(where, "status", f"one of {list(STATUSES)}", status)
        if plain["role"] not in ROLES:
            raise schema_error(where, "role", f"one of {list(ROLES)}", plain["role"])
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
            nested["provenance"] = read_dataclass(Provenance, doc["provenance"], where, "provenance")
        if doc.get("verdict") is not None:
            try:
                nested["verdict"] = read_dataclass(Verdict, doc["verdict"], where, "verdict")
            except ResultsError:
                raise
            except DataError as exc:
                raise ResultsError(f"{where}: verdict: {exc}") from None
        return cls(experiment=_experiment_from_dict(doc, where), **plain, **nested)


def _experiment_from_dict(doc: dict, where: str) -> Experiment:
    hints = typing.get_type_hints(Experiment)
    fields = {}
    for name in _EXPERIMENT_FIELDS:
        if name not in doc and (name in _EXPERIMENT_ADDED or name in ("estimator", "estimator_options")):
            continue  # a row written before the field existed: its default
        if name not in doc:
            raise ResultsError(f"{where}: {name}: missing field (the cell's experiment)")
        fields[name] = read_value(doc[name], hints[name], where, name)
    try:
        return Experiment(**fields)
    except (ValueError, TypeError) as exc:
        raise ResultsError(f"{where}: the cell's experiment is not valid: {exc}") from None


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
