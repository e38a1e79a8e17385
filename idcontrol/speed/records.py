"""What one speed run found: per-controller timings, same-answer checks, fit and grid times, goals."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from .config import SAME_ANSWER_TOL, SpeedConfig
from .report import render_markdown


@dataclass(frozen=True)
class Timing:
    """Per-step times of one peer on one kind of state of one closed loop.

    Attributes
    ----------
    section, task : str
    noise : float
        Measurement noise of the closed loop the states come from (fraction of each
        state's scale).
    kind : str
        The states timed (:data:`~idcontrol.speed.config.STATE_KINDS`): ``"all"``,
        ``"transient"`` (before the loop first comes near the target), ``"near target"``,
        ``"bounds active"`` (an input or state bound active in the reference plan).
    controller : str
        The peer's label (its options are in :class:`PeerRecord`).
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
    build_ms : float or None
        Construction time of the peer (median over the passes, each of which builds it
        afresh), ms.
    fallbacks : int
        Kept for readers of older ``speed.json`` files; 0 (fallbacks count as failures).
    failures : int
        Steps of the first timed pass at which the solver reported failure or
        idcontrol applied a fallback instead of the solver's answer.
    parts : tuple of (str, float)
        Named parts of a step, median ms each (the naive rebuild: Python assembly,
        OSQP setup + solve).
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
    noise: float = 0.0
    kind: str = "all"
    solver_median_ms: float | None = None
    iterations_median: float | None = None
    iterations_p95: float | None = None
    build_ms: float | None = None
    fallbacks: int = 0
    failures: int = 0
    parts: tuple = ()
    note: str = ""


@dataclass(frozen=True)
class PeerRecord:
    """One peer of a section: what it is, the options it got, the objects its passes used.

    Attributes
    ----------
    section, task : str
    noise : float
    controller : str
        The label of its rows.
    options : str
        Every option it was given, as text (``name=value, ...``).
    object_ids : tuple of int
        ``id()`` of the solver object of each pass (warm-up included), all alive until
        the passes ended: distinct ids are distinct objects, a fresh one per pass.
    """

    section: str
    task: str
    noise: float
    controller: str
    options: str
    object_ids: tuple


@dataclass(frozen=True)
class SameAnswer:
    """Agreement of a peer's first inputs with the reference's on the same states.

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
    noise: float = 0.0


@dataclass(frozen=True)
class Ratio:
    """One peer's step time over a reference peer's, on the same states (pooled passes).

    ``median`` is median over median, ``p95`` 95th percentile over 95th percentile.
    """

    section: str
    task: str
    noise: float
    kind: str
    peer: str
    reference: str
    median: float
    p95: float


@dataclass(frozen=True)
class StateKinds:
    """How many of the states of one closed loop are of each kind (:data:`~idcontrol.speed.config.STATE_KINDS`)."""

    section: str
    task: str
    noise: float
    counts: tuple


@dataclass(frozen=True)
class PhaseTime:
    """Where a benchmark grid's time goes: one phase, summed over the grid's rows.

    Attributes
    ----------
    phase : str
    seconds : float
        Summed over the rows (worker time, not wall time of the run).
    share : float
        Fraction of the rows' summed wall time.
    source : str
        ``"stored"`` (the rows' own ``fit_time``, ``solve_time``, ``wall_time``) or
        ``"measured"`` (one instrumented re-run of a representative cell per group of
        cells, scaled to the group's stored wall time).
    """

    phase: str
    seconds: float
    share: float
    source: str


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
    command: str = ""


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
    states: str = ""

    def verdict(self) -> str:
        if self.met is None:
            return f"not measured ({self.detail})"
        if self.met:
            return f"met, {self.margin:.3g}x to spare"
        return f"MISSED by {1 / self.margin:.3g}x"


@dataclass(frozen=True)
class SpeedResult:
    """Everything one speed run measured (see :func:`run_speed`); ``direct`` holds the DeePC section's closed-loop
    costs (:class:`~idcontrol.speed.direct.DirectCost`)."""

    config: SpeedConfig
    machine: dict
    timings: tuple[Timing, ...]
    checks: tuple[SameAnswer, ...]
    fits: tuple[FitTiming, ...]
    grids: tuple[GridTiming, ...]
    goals: tuple[Goal, ...]
    notes: tuple[str, ...]
    wall_time: float
    peers: tuple[PeerRecord, ...] = ()
    kinds: tuple[StateKinds, ...] = ()
    phases: tuple[PhaseTime, ...] = ()
    command: str = "idcontrol speed"
    ratios: tuple[Ratio, ...] = ()
    direct: tuple = ()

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
    if not a.size:
        return float("nan"), float("nan"), float("nan")
    return float(np.median(a)), float(np.percentile(a, 95)), float(np.max(a))


def make_timing(section, task, controller, wall, cpu, *, noise=0.0, kind="all", solver=None, iters=None,
                build=None, fallbacks=0, failures=0, parts=(), note="") -> Timing:
    """A :class:`Timing` from the wall-clock and CPU times (s) of the timed steps (``build``: s, per pass)."""
    med, p95, mx = _stats(wall)
    cmed, cp95, _ = _stats(cpu)
    solver = None if solver is None else [v for v in solver if v is not None]
    iters = None if iters is None else [v for v in iters if v is not None]
    return Timing(section=section, task=task, controller=controller, n=len(wall), median_ms=med, p95_ms=p95,
                  max_ms=mx, cpu_median_ms=cmed, cpu_p95_ms=cp95, noise=float(noise), kind=kind,
                  solver_median_ms=float(np.median(solver) * 1e3) if solver else None,
                  iterations_median=float(np.median(iters)) if iters else None,
                  iterations_p95=float(np.percentile(iters, 95)) if iters else None,
                  build_ms=float(np.median(build) * 1e3) if build else None, fallbacks=int(fallbacks),
                  failures=int(failures), parts=tuple((k, float(np.median(v) * 1e3)) for k, v in parts), note=note)


def same_answer(section, task, a, b, ua, ub, u_range, noise=0.0) -> SameAnswer:
    """A :class:`SameAnswer` of the first inputs ``ua`` of ``a`` and ``ub`` of ``b``, scaled by ``u_range``."""
    du = np.abs(np.asarray(ua, dtype=float) - np.asarray(ub, dtype=float)) / u_range
    m = float(np.max(du)) if du.size else float("nan")
    return SameAnswer(section=section, task=task, a=a, b=b, n_states=len(ua), max_du=m,
                      passed=bool(np.isfinite(m) and m <= SAME_ANSWER_TOL), noise=float(noise))
