"""One cell of a benchmark, computed in a worker: :func:`compute_cell` returns its :class:`CellResult`,
with the cell's :class:`~idcontrol.verdict.Verdict` stored in it."""

from __future__ import annotations

import math
import os
import socket
import sys
import time
import warnings
from dataclasses import dataclass

import numpy as np

from ..evaluation import ModelScores
from ..experiment import run_experiment
from ..provenance import current_provenance
from ..results import CellResult, SolveTimeStats
from ..verdict import judge, judge_failure
from .executors import limit_threads
from .grid import Cell

__all__ = ["ComputedCell", "OracleSummary", "compute_cell"]


@dataclass(frozen=True)
class OracleSummary:
    """What a cell needs from its oracle (``closed_loop.cost_ratio`` reads ``cost`` and ``terminated``)."""

    cost: float
    terminated: bool
    key: str = ""


@dataclass(frozen=True)
class ComputedCell:
    """What a worker sends back: the row, and the trajectory arrays to store beside it (or None)."""

    result: CellResult
    arrays: dict | None = None


def compute_cell(cell: Cell, oracle: OracleSummary | None, evaluate: bool, trajectories: bool) -> ComputedCell:
    """Run one cell and return its row (and its trajectory arrays).

    Runs in a worker process; every exception of the experiment is caught into the
    row (status "failed" with the reason), so one cell never stops a benchmark.

    Parameters
    ----------
    cell : Cell
    oracle : OracleSummary or None
        The stored oracle's cost (None for an oracle cell).
    evaluate : bool
        Compute open-loop scores on validation data.
    trajectories : bool
        Return the closed-loop arrays, to be stored.
    """
    limit_threads()
    exp = cell.experiment
    started, cpu0 = time.time(), time.process_time()
    light = oracle
    if oracle is not None and not np.isfinite(oracle.cost):
        light = OracleSummary(cost=float("nan"), terminated=True)  # its ratio becomes nan, not recomputed
    # warnings (a fallback, an unreachable target) belong to the cell's row, not to the console of the run
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = run_experiment(exp, oracle=light, evaluate=evaluate, catch=True)
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)
    fields: dict = dict(
        key=cell.key, role=cell.role, condition=cell.condition, oracle_key=cell.oracle_key, experiment=exp,
        status="ok" if res.ok else "failed", error=res.error, fit_time=res.fit_time, wall_time=res.wall_time,
        cpu_time=time.process_time() - cpu0, started=started, finished=time.time(),
        worker=f"{socket.gethostname()}:{os.getpid()}", warnings=_unique_warnings(caught),
        provenance=current_provenance())
    arrays = None
    if res.ok:
        r = res.result
        ratio = res.cost_ratio
        if ratio is not None and isinstance(ratio, float) and math.isnan(ratio):
            ratio = None
        ratio = {"oracle": 1.0, "horizon_check": None}.get(cell.role, ratio)
        fields.update(cost=float(r.cost), terminated=bool(r.terminated), metrics=r.metrics, cost_ratio=ratio,
                      solve_time=SolveTimeStats.from_times(r.solve_times, r.dt), scores=_scores(res.scores),
                      verdict=judge(r.metrics, cost_ratio=ratio))
        if trajectories:
            arrays = {"x": r.x, "u": r.u, "y": r.y, "x_ref": r.x_ref, "u_ref": r.u_ref,
                      "solve_times": np.asarray(r.solve_times, dtype=float), "dt": np.array(r.dt),
                      **{k: getattr(r, k) for k in ("x_min", "x_max", "u_min", "u_max") if getattr(r, k) is not None},
                      "state_names": np.array(r.state_names, dtype=str),
                      "input_names": np.array(r.input_names, dtype=str)}
    else:
        fields.update(verdict=judge_failure(res.error))
    if oracle is not None:
        fields.update(oracle_cost=oracle.cost, oracle_terminated=oracle.terminated)
    return ComputedCell(result=CellResult(**fields), arrays=arrays)


def _scores(scores) -> ModelScores | None:
    if scores is None or isinstance(scores, ModelScores):
        return scores
    raise TypeError(f"compute_cell: expected ModelScores from the evaluation, received {type(scores).__name__}")


def _unique_warnings(caught, limit: int = 5) -> tuple[str, ...]:
    """The first few distinct warnings of a cell, as "Category: message" (shortened)."""
    out: list[str] = []
    for w in caught:
        text = f"{w.category.__name__}: {w.message}"
        text = text if len(text) <= 300 else text[:297] + "..."
        if text not in out:
            out.append(text)
        if len(out) >= limit:
            break
    return tuple(out)
