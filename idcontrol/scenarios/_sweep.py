"""What the sweep scenarios (``signals``, ``data_efficiency``, ``robustness``) share.

Each sweep is a small benchmark grid -- run by :func:`idcontrol.benchmark.run_benchmark`,
so it runs in parallel, stores one :class:`~idcontrol.results.CellResult` per cell and
resumes when interrupted -- followed by a table of :class:`Summary` rows over seeds and
the figure that answers its question.  Whether a cell succeeded is its stored verdict
(:mod:`idcontrol.verdict`), the rule of the benchmark and the report.
"""

from __future__ import annotations

import dataclasses
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .. import verdict
from ..benchmark import BenchmarkConfig, load_results, run_benchmark
from ..control import CONTROLLERS, TASKS
from ..envs import PLANTS
from ..errors import ConfigError, check_int, check_name
from ..models import IDENTIFIERS
from ..results import CellResult
from ..signals import SIGNALS
from .common import cli_main

__all__ = ["Summary", "summarize", "run_grid", "group", "check_seeds", "check_names", "check_registered",
           "sweep_main"]

#: the registry each named setting of a sweep's config is checked against
_REGISTRIES = {"plant": PLANTS, "task": TASKS, "signal": SIGNALS, "controller": CONTROLLERS,
               "identifier": IDENTIFIERS}


@dataclass(frozen=True)
class Summary:
    """One row of a sweep's table: the cells of one group (seeds), summarised.

    A cell that failed, or whose plant terminated early while its oracle did not,
    counts as infinitely costly (``inf``) in the quantiles: it is the worst result, not a
    gap.  A cell without a yardstick (its oracle failed or terminated) is left out of
    them.

    Attributes
    ----------
    n : int
        Cells in the group.
    median_ratio, p25, p75 : float or None
        Quantiles of the cost ratio to the oracle (nearest rank; None when no cell has
        a ratio).
    success_pct : float or None
        Share of cells that succeeded (their verdict: ran, did not terminate, kept every
        bound, passed the task's rule, used a fallback in at most 5 % of the steps), %.
    kept_up_pct : float or None
        Share of cells that ran and whose plant did not terminate (pole kept up), %.
    failed : int
        Cells that raised (their reason is in the grid's store).
    violations : float or None
        Mean number of steps outside a state bound, over the cells that ran.
    why_not : str or None
        Why the cells that did not succeed did not, each reason with its count
        (:func:`idcontrol.verdict.main_reason`); None when every cell succeeded.
    """

    n: int
    median_ratio: float | None
    p25: float | None
    p75: float | None
    success_pct: float | None
    failed: int
    violations: float | None
    kept_up_pct: float | None = None
    why_not: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def _quantile(values: np.ndarray, q: float) -> float | None:
    """Quantile that keeps inf as the largest value (interpolating between infs gives nan)."""
    if not values.size:
        return None
    big = np.where(np.isinf(values), 1e300, values)
    v = float(np.quantile(big, q, method="nearest"))
    return float("inf") if v >= 1e300 else v


def summarize(rows: list[CellResult]) -> Summary:
    """The :class:`Summary` of a group of cells."""
    ratios = np.array([r.ranking_ratio() for r in rows], dtype=float)
    known = ratios[~np.isnan(ratios)]
    ran = [r for r in rows if r.ok]
    kept_up = [r for r in ran if not r.terminated]
    return Summary(
        n=len(rows), median_ratio=_quantile(known, 0.5), p25=_quantile(known, 0.25), p75=_quantile(known, 0.75),
        success_pct=100.0 * sum(r.success for r in rows) / len(rows) if rows else None,
        kept_up_pct=100.0 * len(kept_up) / len(rows) if rows else None, failed=len(rows) - len(ran),
        violations=float(np.mean([r.metrics.n_violations for r in ran])) if ran else None,
        why_not=verdict.main_reason(r.judged for r in rows))


def group(rows: list[CellResult], key: Callable[[CellResult], tuple]) -> dict[tuple, list[CellResult]]:
    """Rows by ``key(row)``, in the order the keys first appear."""
    groups: dict[tuple, list[CellResult]] = {}
    for r in rows:
        groups.setdefault(key(r), []).append(r)
    return groups


def run_grid(*, plant: str, task: str, n_steps: int, seeds, out: Path | None, workers: int,
             plant_extra: dict | None = None, **grid) -> list[CellResult]:
    """The cells of a one-plant benchmark grid (``grid``: BenchmarkConfig fields) on ``workers`` processes,
    stored under ``out/grid`` (a resumable store: a second run computes only what is missing).

    Without ``out`` the grid's store lives in a temporary folder (nothing resumes then).
    """
    seeds = seeds if isinstance(seeds, int) else tuple(seeds)
    config = BenchmarkConfig(plants=(plant,), seeds=seeds, save_trajectories=False,
                             plant_options={plant: {"task": task, "n_steps": n_steps, **(plant_extra or {})}}, **grid)
    if out is None:
        with tempfile.TemporaryDirectory(prefix="idcontrol-sweep-") as tmp:
            return _cells(config, Path(tmp), workers)
    return _cells(config, Path(out) / "grid", workers)


def _cells(config: BenchmarkConfig, folder: Path, workers: int) -> list[CellResult]:
    run = run_benchmark(config, folder, workers=workers, progress=True)
    return [r for r in load_results(run.results) if r.role == "cell"]


# --- configuration checks ----------------------------------------------------------------------------

def check_seeds(where: str, seeds) -> None:
    """``seeds``: a count >= 1 or a non-empty list of distinct ints >= 0."""
    if isinstance(seeds, int) and not isinstance(seeds, bool):
        check_int(where, "seeds", seeds, 1, error=ConfigError)
        return
    if (not isinstance(seeds, (list, tuple)) or not seeds or len(set(seeds)) != len(seeds)
            or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds)):
        raise ConfigError(f"{where}: seeds: expected a count >= 1 or a list of distinct ints >= 0, "
                          f"received {seeds!r}")


def check_registered(where: str, **names: str) -> None:
    """Each ``kind=value`` (plant, task, signal, controller, identifier) a registered name; a
    :class:`~idcontrol.errors.ConfigError` naming ``where`` otherwise."""
    for kind, value in names.items():
        try:
            check_name(kind, value, _REGISTRIES[kind])
        except Exception as exc:  # UnknownNameError: a configuration error naming the field
            raise ConfigError(f"{where}: {exc}") from None


def check_names(where: str, kind: str, names, valid) -> None:
    """Every name of ``names`` registered in ``valid``, at least one."""
    if isinstance(names, str) or not isinstance(names, (list, tuple)) or not names:
        raise ConfigError(f"{where}: expected a non-empty list of {kind} names, received {names!r}")
    for name in names:
        try:
            check_name(kind, name, valid)
        except Exception as exc:  # UnknownNameError: a configuration error naming the field
            raise ConfigError(f"{where}: {exc}") from None


# --- the command line --------------------------------------------------------------------------------

def sweep_main(name: str, description: str, base, run: Callable, argv=None, *, smoke: dict) -> int:
    """A sweep's ``main(argv)``: every scenario's :func:`~idcontrol.scenarios.common.cli_main`, on 2 workers
    by default (a sweep's cells are independent)."""
    return cli_main(name, description, base, run, argv, smoke=smoke, default_workers=2)
