"""Running a benchmark grid: :func:`run_benchmark` schedules the cells, stores each row, resumes.

Oracles start first; a cell starts when its oracle is stored.  Cells are scheduled
longest first, a few more in flight than there are workers; a worker that dies is
replaced and the cells it held are tried again (at most ``_MAX_CRASHES`` times).
``run.json`` records the grid, the command, the library versions and the machine, and how
the run ended (:data:`~idcontrol.benchmark.record.RUN_STATUSES`): an executor that does not
start is one line (:class:`~idcontrol.errors.ExecutorError`) and a "failed" run with the reason.
"""

from __future__ import annotations

import dataclasses
import json
import shlex
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError, ExecutorError, OptionError, check_name
from ..provenance import current_provenance, library_versions, machine_info
from ..results import RESULTS_FILE, CellResult, StaleResultsError, to_json_value
from ..storage import atomic_write_text
from .compute import ComputedCell, OracleSummary, compute_cell
from .config import BenchmarkConfig, default_config
from .executors import EXECUTORS, make_executor
from .grid import Cell, expand_grid
from .progress import Progress
from .record import RUN_FILE, GridEntry, RunRecord, SkippedCombination, load_results
from .store import ResultStore, save_arrays

__all__ = ["BenchmarkRun", "run_benchmark", "CONFIG_FILE", "TRAJECTORY_DIR", "STALE_CHOICES"]

CONFIG_FILE = "config.toml"
TRAJECTORY_DIR = "trajectories"


@dataclass(frozen=True)
class BenchmarkRun:
    """What :func:`run_benchmark` did.

    Attributes
    ----------
    out : Path
        Output directory.
    results : Path
        The store (``results.jsonl``).
    run_file : Path
        ``run.json``: grid, command, versions, machine, timing.
    report : object or None
        What the ``report`` hook of :func:`run_benchmark` returned (the report's
        paths; None when not asked for or the grid is incomplete).
    n_cells : int
        Cells in the grid, oracles included.
    n_computed : int
        Cells computed by this run.
    n_reused : int
        Cells found in the store and not computed again.
    n_failed : int
        Cells of the grid whose row is a failure.
    n_skipped : int
        Combinations refused by the experiment (e.g. koopman_mpc on a non-lifted model).
    wall_time : float
        s.
    complete : bool
        Every cell of the grid is in the store.
    """

    out: Path
    results: Path
    run_file: Path
    report: Any
    n_cells: int
    n_computed: int
    n_reused: int
    n_failed: int
    n_skipped: int
    wall_time: float
    complete: bool

    def rows(self) -> list[CellResult]:
        """The stored rows of this grid."""
        return load_results(self.results)

    def summary(self) -> str:
        """Two lines for the command line."""
        state = "complete" if self.complete else "INCOMPLETE (run the same command again to resume)"
        text = (f"benchmark {state}: {self.n_cells} cells ({self.n_computed} computed, {self.n_reused} already "
                f"stored, {self.n_failed} failed, {self.n_skipped} combinations skipped) in {self.wall_time:.1f} s; "
                f"results in {self.results}")
        if self.report is not None:
            text += f"\n{self.report}"
        return text


def run_benchmark(config: BenchmarkConfig | None, out, workers: int = 2, executor: str = "process",
                  smoke: bool = False, progress: bool = True, *, scheduler_address: str | None = None,
                  report: Callable[[Path], Any] | None = None, command: str | None = None,
                  max_cells: int | None = None, stale: str = "refuse") -> BenchmarkRun:
    """Run (or resume) a benchmark grid.

    Parameters
    ----------
    config : BenchmarkConfig or None
        The grid; None: :func:`default_config` (the smoke grid when ``smoke``).
    out : path-like
        Output directory: ``results.jsonl``, ``run.json``, ``config.toml`` and
        ``trajectories/``.  Cells already stored there are not computed again.
    workers : int
        Parallel worker processes (one BLAS thread each).
    executor : {"process", "serial", "dask"}
        Local processes, this process, or Dask distributed (optional extra
        ``pip install -e ".[distributed]"``; a local cluster of ``workers`` processes
        unless ``scheduler_address`` is given).
    smoke : bool
        Reduce ``config`` with :meth:`BenchmarkConfig.smoke` (2 seeds, ...).
    progress : bool
        A progress bar on stderr when it is a terminal, and a one-line summary at the end.

    Other Parameters
    ----------------
    scheduler_address : str, optional
        Address of a running Dask scheduler (``"tcp://host:8786"``), executor "dask".
    report : callable, optional
        Called with the output directory when the grid is complete, its return kept as
        :attr:`BenchmarkRun.report`: ``report=idcontrol.report.write_report`` writes the
        report (the ``idcontrol benchmark`` command does).  False or None: no report.
    command : str, optional
        The command line to record as the way to reproduce the run (default: this
        process's command line when it is the ``idcontrol`` command).
    max_cells : int, optional
        Stop after this many cells were computed (the store then resumes the rest).
    stale : {"refuse", "recompute", "reuse"}
        What to do with stored rows of this grid that other code produced (another
        idcontrol version or other package sources, :class:`~idcontrol.provenance.Provenance`;
        rows written before provenance was recorded count as other code), or that this
        code computed on another numerical stack (other versions of the numerical
        libraries, another BLAS kernel: :meth:`~idcontrol.provenance.Provenance.stack_differences`):
        refuse to run (default, :class:`~idcontrol.results.StaleResultsError` naming what
        differs and the options), compute them again (the new row replaces the old), or
        reuse them as they are (``idcontrol benchmark --recompute-stale`` / ``--reuse-stale``).
        Rows from another stack are refused like rows from other code because they can
        differ beyond rounding: a warm-started solver's iteration count or a fallback step
        depends on the last bits, so a store mixing two stacks holds numbers that neither
        machine reproduces.

    Returns
    -------
    BenchmarkRun

    Raises
    ------
    StaleResultsError
        With ``stale="refuse"``, when the store holds rows of this grid from other code or
        from another numerical stack.
    ExecutorError
        The executor did not start (Dask not installed, no scheduler at
        ``scheduler_address``, ...); ``run.json`` then says ``"failed"`` with the reason.
    """
    t_start = time.perf_counter()
    if config is None:
        config = default_config(smoke=smoke)
    elif smoke:
        config = config.smoke()
    if not isinstance(config, BenchmarkConfig):
        raise ConfigError(f"run_benchmark: config: expected a BenchmarkConfig, received {type(config).__name__}")
    check_name("executor", executor, EXECUTORS)
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise OptionError(f"run_benchmark: workers: expected an int >= 1, received {workers!r}")
    if max_cells is not None and (not isinstance(max_cells, int) or max_cells < 1):
        raise OptionError(f"run_benchmark: max_cells: expected an int >= 1 or None, received {max_cells!r}")
    if report is True or (report not in (None, False) and not callable(report)):
        raise OptionError(f"run_benchmark: report: expected a function of the output directory (such as "
                          f"idcontrol.report.write_report) or None, received {report!r}; the benchmark does not "
                          f"import the report")
    check_name("stale", stale, STALE_CHOICES)
    if scheduler_address is not None and executor != "dask":
        raise OptionError(f"run_benchmark: scheduler_address is for executor 'dask', received executor {executor!r}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    grid = expand_grid(config)
    store = ResultStore(out / RESULTS_FILE)
    store.repair()
    stored = store.load()
    here = current_provenance()
    old = [c.key for c in grid.all if c.key in stored and not here.same_code(stored[c.key].provenance)]
    other_stack = {c.key: diff for c in grid.all if c.key in stored and c.key not in old
                   for diff in [here.stack_differences(stored[c.key].provenance)] if diff}
    if (old or other_stack) and stale == "refuse":
        raise StaleResultsError(_stale_message(old, other_stack, stored, here, out))
    recompute = set(old) | set(other_stack) if stale == "recompute" else set()

    def finished(key):
        row = stored.get(key)
        return row is not None and key not in recompute and (row.ok or not config.retry_failed)

    record = _run_record(config, grid, out, workers, executor, smoke, command, scheduler_address)
    atomic_write_text(out / CONFIG_FILE, config.to_toml())
    _write_record(out, record)

    todo_oracles = [c for c in grid.oracles if not finished(c.key)]
    todo_cells = [c for c in grid.cells if not finished(c.key)]
    n_reused = len(grid) - len(todo_oracles) - len(todo_cells)
    waiting: dict[str, list[Cell]] = {}
    ready: list[Cell] = list(todo_oracles)
    for c in todo_cells:
        if finished(c.oracle_key):
            ready.append(c)
        else:
            waiting.setdefault(c.oracle_key, []).append(c)
    total = len(todo_oracles) + len(todo_cells)
    bar = Progress(total, progress)
    n_computed = 0
    stop = False
    try:
        pool = make_executor(executor, workers, scheduler_address) if total else None
    except Exception as exc:  # noqa: BLE001 - any start-up failure: one line, and the run recorded as failed
        at = f" (scheduler {scheduler_address})" if scheduler_address else ""
        reason = f"executor {executor!r}{at} did not start: {_one_line(exc)}"
        _write_record(out, dataclasses.replace(record, status="failed", reason=reason, finished=time.time(),
                                               wall_time=time.perf_counter() - t_start))
        raise ExecutorError(f"run_benchmark: {reason} (recorded in {out / RUN_FILE})") from None
    running: dict[Any, Cell] = {}
    crashes: dict[str, int] = {}
    # a few cells in flight beyond the workers: the workers never wait for the main process, the
    # longest-first order still holds, and a crash involves only the cells that were in flight
    max_in_flight = 1 if executor == "serial" or (executor == "process" and workers == 1) else workers + 2
    try:
        while ready or running:
            ready.sort(key=_estimated_cost, reverse=True)  # longest first: the last cells are short
            while ready and not stop and len(running) < max_in_flight:
                cell = ready.pop(0)
                running[pool.submit(compute_cell, cell, _oracle_summary(stored, cell), config.evaluate,
                                    config.save_trajectories)] = cell
            if not running:
                break
            for fut in pool.wait_any(list(running)):
                cell = running.pop(fut)
                try:
                    computed = fut.result()
                except Exception as exc:  # noqa: BLE001 - compute_cell catches cell errors: this is the worker
                    pool.recover(exc)
                    crashes[cell.key] = crashes.get(cell.key, 0) + 1
                    if crashes[cell.key] < _MAX_CRASHES:
                        ready.append(cell)  # not stored: computed again
                        continue
                    computed = ComputedCell(CellResult(
                        key=cell.key, role=cell.role, condition=cell.condition, oracle_key=cell.oracle_key,
                        experiment=cell.experiment, status="failed", provenance=current_provenance(),
                        error=f"worker crashed {_MAX_CRASHES} times with this cell in flight: "
                              f"{type(exc).__name__}: {exc}"))
                row = _finish_row(computed, cell, out)
                store.append(row)
                stored[cell.key] = row
                n_computed += 1
                bar.update(not row.ok)
                if cell.role == "oracle":
                    ready.extend(waiting.pop(cell.key, []))
                if max_cells is not None and n_computed >= max_cells:
                    stop = True
            if stop:
                ready.clear()
    except BaseException as exc:
        if pool is not None:
            pool.close(cancel=True)
        bar.close()
        # interrupted, the run resumes; any other error stops it
        status, reason = ("incomplete", "interrupted") if isinstance(exc, KeyboardInterrupt) else \
            ("failed", _one_line(exc))
        _write_record(out, dataclasses.replace(record, status=status, reason=reason, finished=time.time(),
                                               wall_time=time.perf_counter() - t_start))
        raise
    if pool is not None:
        pool.close()
    bar.close()
    complete = all(c.key in stored for c in grid.all)
    wall = time.perf_counter() - t_start
    n_failed = sum(1 for c in grid.all if c.key in stored and not stored[c.key].ok)
    record = dataclasses.replace(
        record, status="complete" if complete else "incomplete", finished=time.time(), wall_time=wall,
        counts={"cells": len(grid), "computed": n_computed, "reused": n_reused, "failed": n_failed,
                "skipped": len(grid.skipped), "excluded": grid.n_excluded})
    _write_record(out, record)
    paths = report(out) if report and complete else None
    return BenchmarkRun(out=out, results=out / RESULTS_FILE, run_file=out / RUN_FILE, report=paths,
                        n_cells=len(grid), n_computed=n_computed, n_reused=n_reused, n_failed=n_failed,
                        n_skipped=len(grid.skipped), wall_time=wall, complete=complete)


def _one_line(exc: BaseException) -> str:
    """``"Type: first line of the message"``."""
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__


#: what run_benchmark may do with rows from other code (its ``stale`` option)
STALE_CHOICES = ("refuse", "recompute", "reuse")


def _stale_message(keys, other_stack, stored, here, out) -> str:
    """What is stale and why: rows of other code, then rows of this code on another numerical stack."""
    parts = []
    if keys:
        versions: dict[str, int] = {}
        for k in keys:
            p = stored[k].provenance
            label = p.label if p is not None else "unrecorded (written before rows carried their code version)"
            versions[label] = versions.get(label, 0) + 1
        listed = "; ".join(f"{n} row(s) from {v}" for v, n in sorted(versions.items(), key=lambda kv: -kv[1]))
        parts.append(f"{len(keys)} stored row(s) of this grid in {str(out)!r} were computed by other code "
                     f"({listed}); this is {here.label}")
    if other_stack:
        stacks: dict[str, int] = {}
        for diff in other_stack.values():
            label = ", ".join(diff)
            stacks[label] = stacks.get(label, 0) + 1
        listed = "; ".join(f"{n} row(s) with {v}" for v, n in sorted(stacks.items(), key=lambda kv: -kv[1]))
        parts.append(f"{len(other_stack)} stored row(s) of this grid in {str(out)!r} were computed by this code on "
                     f"another numerical stack ({listed}), where a solver's iterations or a fallback step can differ")
    return (f"run_benchmark: {'; and '.join(parts)}. Expected rows from this code on this stack: pass "
            f"--recompute-stale (stale='recompute') to compute them again, --reuse-stale (stale='reuse') to keep "
            f"them as they are, or choose a fresh --out")


#: a cell in flight during this many worker crashes is recorded as failed (and not tried again)
_MAX_CRASHES = 3

#: rough relative cost of a cell, for scheduling only (long cells first)
_CONTROLLER_COST = {"nmpc": 8.0, "mpc": 2.0, "koopman_mpc": 2.5, "lqr": 0.3}
_IDENTIFIER_COST = {"mlp": 3.0, "residual": 3.0, "sindyc": 1.5, "edmdc": 1.0, "dmdc": 0.3, "true": 0.0}


def _estimated_cost(cell: Cell) -> float:
    e = cell.experiment
    nmpc_like = 2.0 if e.controller == "nmpc" and e.identifier in ("mlp", "residual", "sindyc") else 1.0
    return (e.n_steps * _CONTROLLER_COST.get(e.controller, 1.0) * nmpc_like / 100.0
            + _IDENTIFIER_COST.get(e.identifier, 1.0) + (100.0 if cell.role == "oracle" else 0.0))


def _oracle_summary(stored: dict[str, CellResult], cell: Cell) -> OracleSummary | None:
    if cell.role != "cell":
        return None
    row = stored[cell.oracle_key]
    if not row.ok:
        return OracleSummary(cost=float("nan"), terminated=True, key=cell.oracle_key)
    return OracleSummary(cost=float(row.cost), terminated=bool(row.terminated), key=cell.oracle_key)


def _finish_row(computed: ComputedCell, cell: Cell, out: Path) -> CellResult:
    """The row to store: the trajectory written (before the row: a stored row always has its trajectory),
    and no cost ratio to an oracle that failed or terminated."""
    row = computed.result
    changes: dict[str, Any] = {}
    if computed.arrays is not None:
        save_arrays(out / TRAJECTORY_DIR / f"{cell.key}.npz", computed.arrays)
        changes["trajectory"] = f"{TRAJECTORY_DIR}/{cell.key}.npz"
    if cell.role == "cell" and row.oracle_cost is not None:
        if not np.isfinite(row.oracle_cost):
            changes.update(oracle_error="the oracle of this cell failed; no cost ratio", cost_ratio=None)
        elif row.oracle_terminated:
            # the oracle's cost is summed over fewer steps: a ratio to it would mean nothing
            changes.update(oracle_error="the oracle (same controller on the true model) terminated early; "
                                        "no cost ratio", cost_ratio=None)
    return dataclasses.replace(row, **changes) if changes else row


def _write_record(out: Path, record: RunRecord) -> None:
    atomic_write_text(out / RUN_FILE, json.dumps(to_json_value(record.to_dict()), indent=1))


def _run_record(config, grid, out, workers, executor, smoke, command, scheduler_address) -> RunRecord:
    argv0 = Path(sys.argv[0]).name if sys.argv else ""
    if command is None and argv0 == "idcontrol":
        command = shlex.join(["idcontrol", *sys.argv[1:]])
    reproduce = shlex.join(["idcontrol", "benchmark", "--config", str(out / CONFIG_FILE), "--out", str(out),
                            "--workers", str(workers)] + (["--executor", executor] if executor != "process" else []))
    return RunRecord(
        status="running", started=time.time(), command=command, reproduce=reproduce,
        python_call=f"idcontrol.benchmark.run_benchmark(load_config({str(out / CONFIG_FILE)!r}, BenchmarkConfig), "
                    f"{str(out)!r}, workers={workers}, executor={executor!r})",
        workers=workers, executor=executor, scheduler_address=scheduler_address, smoke=smoke,
        config=to_json_value(dataclasses.asdict(config)),
        cells=tuple(GridEntry.of(c)
                    for c in grid.all),
        skipped=tuple(SkippedCombination(**s) for s in grid.skipped), excluded=grid.n_excluded,
        versions=library_versions(), machine=machine_info())
