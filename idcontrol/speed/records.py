"""What one speed run found: per-controller timings, same-answer checks, fit and grid times, goals."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from .config import SAME_ANSWER_TOL, SpeedConfig
from .report import render_markdown


@dataclass(frozen=True)
class Timing:
    """Per-step times of one controller on one task.

    Attributes
    ----------
    section, task, controller : str
    n : int
        Timed steps (all passes pooled).
    median_ms, p95_ms, max_ms : float
        Wall-clock time of one step (the whole call), ms.
    cpu_median_ms, cpu_p95_ms : float
        CPU time of the calling thread for the same steps, ms.
    solver_median_ms : float or None
        The solver's own time for the step (OSQP update + solve + polish; IPOPT
        ``t_wall_total``), median, ms.
    iterations_median, iterations_p95 : float or None
    build_s : float or None
        One-off construction time (solver set-up), s.
    fallbacks : int
        Steps at which idcontrol applied a fallback instead of the solver's answer.
    failures : int
        Steps at which a peer's solver reported failure.
    note : str
    """

    section: str
    task: str
    controller: str
    n: int
    median_ms: float
    p95_ms: float
    max_ms: float
    cpu_median_ms: float
    cpu_p95_ms: float
    solver_median_ms: float | None = None
    iterations_median: float | None = None
    iterations_p95: float | None = None
    build_s: float | None = None
    fallbacks: int = 0
    failures: int = 0
    note: str = ""


@dataclass(frozen=True)
class SameAnswer:
    """Agreement of two controllers' first inputs on the same states.

    ``max_du`` is ``max |u_a - u_b| / (u_max - u_min)`` over the states and inputs;
    ``passed`` when it is at most :data:`SAME_ANSWER_TOL`.
    """

    section: str
    task: str
    a: str
    b: str
    n_states: int
    max_du: float
    passed: bool


@dataclass(frozen=True)
class FitTiming:
    """Wall time of ``ic.identify(method, data)`` (median of ``repeats`` fits), s."""

    plant: str
    method: str
    n_samples: int
    n_episodes: int
    median_s: float
    min_s: float
    repeats: int


@dataclass(frozen=True)
class GridTiming:
    """Wall time of one benchmark run (``run_benchmark``, fresh store, no report)."""

    grid: str
    workers: int
    wall_s: float
    n_cells: int
    n_computed: int


@dataclass(frozen=True)
class Goal:
    """One goal of the issue, evaluated on a ratio of this run.

    ``margin`` > 1 means met with that factor to spare, < 1 missed by that factor
    (measured / target for an "at least" goal, target / measured for "at most").
    ``met`` is None when it could not be measured (``detail`` says why).
    """

    name: str
    task: str
    measured: float | None
    target: float
    at_least: bool
    met: bool | None
    margin: float | None
    detail: str = ""

    def verdict(self) -> str:
        if self.met is None:
            return f"not measured ({self.detail})"
        if self.met:
            return f"met, {self.margin:.3g}x to spare"
        return f"MISSED by {1 / self.margin:.3g}x"


@dataclass(frozen=True)
class SpeedResult:
    """Everything one speed run measured (see :func:`run_speed`)."""

    config: SpeedConfig
    machine: dict
    timings: tuple[Timing, ...]
    checks: tuple[SameAnswer, ...]
    fits: tuple[FitTiming, ...]
    grids: tuple[GridTiming, ...]
    goals: tuple[Goal, ...]
    notes: tuple[str, ...]
    wall_time: float

    @property
    def checks_passed(self) -> bool:
        """All same-answer checks passed."""
        return all(c.passed for c in self.checks)

    def to_dict(self) -> dict:
        doc = dataclasses.asdict(self)
        doc["checks_passed"] = self.checks_passed
        doc["markdown"] = self.markdown()
        return doc

    def markdown(self) -> str:
        """The tables and the machine, as Markdown (what the README shows)."""
        return render_markdown(self)


def _stats(x) -> tuple[float, float, float]:
    a = np.asarray(x, dtype=float) * 1e3
    return float(np.median(a)), float(np.percentile(a, 95)), float(np.max(a))


def make_timing(section, task, controller, wall, cpu, *, solver=None, iters=None, build=None, fallbacks=0,
                failures=0, note="") -> Timing:
    """A :class:`Timing` from the wall-clock and CPU times (s) of the timed steps."""
    med, p95, mx = _stats(wall)
    cmed, cp95, _ = _stats(cpu)
    return Timing(section=section, task=task, controller=controller, n=len(wall), median_ms=med, p95_ms=p95,
                  max_ms=mx, cpu_median_ms=cmed, cpu_p95_ms=cp95,
                  solver_median_ms=None if solver is None else float(np.median(solver) * 1e3),
                  iterations_median=None if iters is None else float(np.median(iters)),
                  iterations_p95=None if iters is None else float(np.percentile(iters, 95)),
                  build_s=build, fallbacks=int(fallbacks), failures=int(failures), note=note)


def same_answer(section, task, a, b, ua, ub, u_range) -> SameAnswer:
    """A :class:`SameAnswer` of the first inputs ``ua`` of ``a`` and ``ub`` of ``b``, scaled by ``u_range``."""
    du = np.abs(np.asarray(ua, dtype=float) - np.asarray(ub, dtype=float)) / u_range
    m = float(np.max(du)) if du.size else float("nan")
    return SameAnswer(section=section, task=task, a=a, b=b, n_states=len(ua), max_du=m,
                      passed=bool(np.isfinite(m) and m <= SAME_ANSWER_TOL))

