"""Scenario ``swingup``: every identifier's verdict on the cart-pole swing-up.

For each model in ``identifiers`` and each of ``n_seeds`` seeds: record ``n_train``
energy-pumping samples on ``pendulum_swingup`` (the pole driven from small swings to turns
over the top), identify, and swing the true plant up from hanging with NMPC on the model
(horizon 120 at 0.02 s, ``max_iter=1000`` for the cold first solve).  Each run is judged
against the oracle of its seed, NMPC on the true model from the same start.  Per model the
table gives the success rate (the task's upright rule), the median cost ratio to the oracle
over the successful seeds, the median time to upright, the samples used and the per-step
CPU time of the solving thread (``StepInfo.cpu_time``, the NMPC's) and wall time, p50 / p95,
against the 20 ms control period.  A run longer than ``time_limit`` is stopped and failed.
From Python::

    from idcontrol.scenarios import swingup
    result = swingup.run(swingup.Config(identifiers=["sindyc", "true"], n_seeds=2))
    result.row("sindyc")["success_rate"]

The models (:data:`MODELS`): ``sindyc`` (rational circle library, the form of the
cart-pole's accelerations), ``sindyc_trig`` (circle library of degree 3, no denominator),
``sindyc_rti`` (the rational model under NMPC's real-time iteration, IPOPT for the first
sample), ``sindyc_rt`` (the real-time NMPC :data:`REAL_TIME`: RTI on 60 stages of 2 plant
steps), ``dmdc``, ``edmdc`` (default observables: sin / cos of the angle and their products with the
angular velocity), ``edmdc_koopman`` (the same model under linear Koopman MPC), ``mlp`` (under
:data:`MLP_REAL_TIME`, one Gauss-Newton step a sample on 30 stages of 4 steps: IPOPT through
the network's graph takes minutes a run), ``residual`` (sparse correction of the linearised
physics) and ``true``.
"""

from __future__ import annotations

import signal
import sys
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from .. import plotting
from ..benchmark.executors import map_jobs
from ..errors import ConfigError, check_name
from ..experiment import Experiment, ExperimentResult, run_experiment
from ..verdict import Verdict, judge, judge_failure, main_reason, why_not
from .base import Result, Row
from .common import check_names, check_positive_ints, check_signal_options, cli_main, prepare_out

NAME = "swingup"
DESCRIPTION = "cart-pole swing-up from hanging: every identifier + NMPC against the oracle, over seeds"
PLANT = "pendulum_swingup"
TASK = "pendulum_swingup"

_RATIONAL = {"library": "circle", "degree": 2, "denominator": "circle", "discrete": True}

#: the real-time NMPC: real-time iteration (one Gauss-Newton SQP step a sample, more while the
#: step is large) on 60 stages of 2 plant steps (2.4 s ahead, as the 120-step IPOPT NMPC)
REAL_TIME = {"solver": "rti", "stage_steps": 2, "horizon": 60}
#: the MLP's: one SQP step a sample on 30 stages of 4 steps (its Jacobians cost ~11 ms a
#: sample; IPOPT through its graph needs its Hessian too and takes minutes a run)
MLP_REAL_TIME = {"solver": "rti", "stage_steps": 4, "horizon": 30, "rti_max_iter": 1}

#: model label -> (identifier, identifier options, controller or None for the scenario's ``controller``,
#: controller options added to the scenario's ``controller_options``)
MODELS: dict[str, tuple[str, dict, str | None, dict]] = {
    "sindyc": ("sindyc", _RATIONAL, None, {}),
    "sindyc_rti": ("sindyc", _RATIONAL, None, {"solver": "rti"}),
    "sindyc_rt": ("sindyc", _RATIONAL, None, REAL_TIME),
    "sindyc_trig": ("sindyc", {"library": "circle", "degree": 3, "discrete": True}, None, {}),
    "dmdc": ("dmdc", {}, None, {}),
    "edmdc": ("edmdc", {}, None, {}),
    "edmdc_koopman": ("edmdc", {}, "koopman_mpc", {}),
    "mlp": ("mlp", {}, None, MLP_REAL_TIME),
    "residual": ("residual", {}, None, {}),
    "true": ("true", {}, None, {}),
}


@dataclass(frozen=True)
class Config:
    """Settings of the ``swingup`` scenario (any field may be set in the TOML file).

    Attributes
    ----------
    identifiers : list of str
        Models to judge, labels of :data:`MODELS` (``--identifier`` picks one).  Default:
        all of them.
    controller : str
        Controller built on each model (``edmdc_koopman`` keeps its own).
    controller_options : dict
        Its options; the default ``max_iter=1000`` lets IPOPT converge on the first
        solve from hanging (about 200 iterations).
    signal, signal_options
        Excitation of the training data.
    n_train : int
        Training samples per seed (one episode).
    n_seeds : int
        Seeds ``seed, seed + 1, ...``: each a new data set and a new fit.
    n_steps : int
        Closed-loop steps (350 = 7 s; the upright rule asks for upright by 5 s).
    seed : int
        The first seed.
    time_limit : float
        Wall time allowed to one (model, seed) run, s: data, fit, controller build and
        closed loop (0: none).  A run over it is stopped (a POSIX alarm, checked between
        solver calls, so a single long solve finishes first) and recorded as failed,
        with this reason.
    """

    identifiers: list[str] = field(default_factory=lambda: list(MODELS))
    controller: str = "nmpc"
    controller_options: dict = field(default_factory=lambda: {"max_iter": 1000})
    signal: str = "energy_pumping"
    signal_options: dict = field(default_factory=dict)
    n_train: int = 1000
    n_seeds: int = 10
    n_steps: int = 350
    seed: int = 0
    time_limit: float = 900.0

    def __post_init__(self):
        if not isinstance(self.identifiers, list) or not self.identifiers:
            raise ConfigError(f"identifiers: expected a non-empty list of {', '.join(MODELS)}, "
                              f"received {self.identifiers!r}")
        for label in self.identifiers:
            check_name("identifier", label, MODELS)
        check_names(controller=self.controller, signal=self.signal)
        check_signal_options("signal_options", self.signal, self.signal_options)
        if not isinstance(self.controller_options, dict):
            raise ConfigError(f"controller_options: expected a table, received {self.controller_options!r}")
        check_positive_ints(self, "n_train", "n_seeds", "n_steps")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError(f"seed: expected an int >= 0, received {self.seed!r}")
        if isinstance(self.time_limit, bool) or not isinstance(self.time_limit, (int, float)) or \
                not self.time_limit >= 0:
            raise ConfigError(f"time_limit: expected a number of seconds >= 0 (0: none), received "
                              f"{self.time_limit!r}")


#: what ``--smoke`` changes: two models, one seed, a short data set, a 5.5 s run
SMOKE = {"identifiers": ["sindyc", "true"], "n_seeds": 1, "n_train": 500, "n_steps": 280}

COLUMNS = [("identifier", "model"), ("controller", "controller"), ("n_seeds", "seeds"),
           ("successes", "success"), ("cost_ratio", "cost ratio (median)"),
           ("cost_ratio_max", "cost ratio (max)"), ("time_to_upright", "upright [s] (median)"),
           ("n_train", "samples"), ("cpu_p50_ms", "CPU p50 [ms]"), ("cpu_p95_ms", "CPU p95 [ms]"),
           ("solve_p50_ms", "wall p50 [ms]"), ("solve_p95_ms", "wall p95 [ms]"),
           ("period_ms", "period [ms]"), ("failure", "why not")]


@dataclass(frozen=True)
class SeedRecord(Row):
    """One (model, seed) run: its verdict, cost, cost ratio, time to upright and times (None where it failed:
    ``error`` says why, and the other fields are left out of ``results.json``)."""

    KEY = ("identifier", "seed")
    OMIT_NONE = True

    identifier: str
    controller: str
    seed: int
    n_train: int
    success: bool
    error: str | None = None
    why_not: str | None = None
    cost: float | None = None
    cost_ratio: float | None = None
    time_to_upright: float | None = None
    terminated: bool | None = None
    n_fallbacks: int | None = None
    n_solver_failures: int | None = None
    cpu_p50_ms: float | None = None
    cpu_p95_ms: float | None = None
    solve_p50_ms: float | None = None
    solve_p95_ms: float | None = None
    period_ms: float | None = None
    wall_time: float | None = None


@dataclass(frozen=True)
class ModelRow(Row):
    """One model over the seeds: success, median cost ratio over the successful seeds, median time to upright,
    CPU and wall time per step (p50 / p95 over the seeds' medians), and why the seeds that failed did
    (``failure``, :func:`idcontrol.verdict.main_reason`)."""

    KEY = ("identifier",)

    identifier: str
    controller: str
    n_seeds: int
    success_rate: float
    successes: str
    cost_ratio: float | None
    cost_ratio_max: float | None
    time_to_upright: float | None
    n_train: int
    cpu_p50_ms: float | None
    cpu_p95_ms: float | None
    solve_p50_ms: float | None
    solve_p95_ms: float | None
    period_ms: float | None
    failure: str | None


@dataclass(frozen=True)
class Findings:
    """Beside the rows: ``runs``, one :class:`SeedRecord` per (model, seed), and ``filmstrip``, the label of
    the run drawn (the first successful swing-up on an identified model, else the oracle's)."""

    runs: tuple[SeedRecord, ...]
    filmstrip: str | None


def _experiment(cfg: Config, label: str, seed: int) -> Experiment:
    identifier, options, controller, extra = MODELS[label]
    controller = controller or cfg.controller
    return Experiment(plant=PLANT, task=TASK, signal=cfg.signal, signal_options=cfg.signal_options,
                      n_train=cfg.n_train, identifier=identifier, identifier_options=dict(options),
                      controller=controller,
                      controller_options={**(cfg.controller_options if controller == cfg.controller else {}), **extra},
                      n_steps=cfg.n_steps, seed=seed)


def _record(label: str, seed: int, er: ExperimentResult, n_train: int) -> tuple[SeedRecord, Verdict]:
    common = dict(identifier=label, controller=er.experiment.controller, seed=seed,
                  n_train=0 if label == "true" else n_train)
    if not er.ok:
        v = judge_failure(er.error)
        return SeedRecord(**common, success=False, error=er.error), v
    m = er.result.metrics
    ratio = 1.0 if label == "true" else m.cost_ratio       # the oracle against itself
    v = judge(m, cost_ratio=ratio)
    # the solving thread's CPU time a step (StepInfo.cpu_time, measured by the NMPC; 0 elsewhere)
    cpu = np.array([getattr(i, "cpu_time", 0.0) for i in er.result.step_info or ()], dtype=float)
    measured = cpu.size > 0 and bool(np.all(cpu > 0))
    return SeedRecord(**common, success=v.success, why_not=why_not(v), cost=m.cost, cost_ratio=ratio,
                      time_to_upright=m.time_to_upright, terminated=bool(m.terminated), n_fallbacks=int(m.n_fallbacks),
                      n_solver_failures=int(m.n_solver_failures),
                      cpu_p50_ms=1e3 * float(np.median(cpu)) if measured else None,
                      cpu_p95_ms=1e3 * float(np.percentile(cpu, 95)) if measured else None,
                      solve_p50_ms=1e3 * m.solve_time_median, solve_p95_ms=1e3 * m.solve_time_p95,
                      period_ms=1e3 * er.result.dt, wall_time=er.wall_time), v


class RunTimeLimitExceeded(BaseException):
    """A (model, seed) run took longer than ``Config.time_limit``.

    A ``BaseException`` (like ``KeyboardInterrupt``): the timer may fire anywhere in the
    run, also inside a controller's solve, whose ``except Exception`` would otherwise take
    it for a solver failure, fall back and run on.
    """


@contextmanager
def _time_limit(seconds: float):
    """Raise :class:`RunTimeLimitExceeded` in this thread after ``seconds`` of wall time (a POSIX
    interval timer; where there is none, or off the main thread, no limit)."""
    if not seconds or not hasattr(signal, "setitimer") or threading.current_thread() is not threading.main_thread():
        yield
        return

    message = f"over the time limit of {seconds:g} s a run"
    expired = []

    def _stop(signum, frame):
        expired.append(True)
        f = frame
        while f is not None:
            if f.f_code.co_filename.startswith("<frozen importlib"):
                # an exception inside an import leaves the module half made for the rest of the process:
                # raise once the import is done
                signal.setitimer(signal.ITIMER_REAL, 0.01)
                return
            f = f.f_back
        raise RunTimeLimitExceeded(message)

    previous = signal.signal(signal.SIGALRM, _stop)
    signal.setitimer(signal.ITIMER_REAL, float(seconds))
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, previous)
    # The handler runs wherever the main thread is when the timer fires; inside a finaliser (a CasADi
    # object's __del__) Python prints the exception and drops it, and the run goes on to its end.  The flag
    # keeps such a run over the limit a failure all the same.
    if expired:
        raise RunTimeLimitExceeded(message)


def _run_seed(cfg: Config, seed: int) -> tuple[list[SeedRecord], list[Verdict], object, str | None]:
    """Every model on one seed: the oracle first (NMPC on the true model), then each model against it.

    Returns the records, their verdicts and the first successful identified-model run (for the filmstrip)."""
    oracle_exp = _experiment(cfg, "true", seed)
    print(f"seed {seed}: oracle (true model + {cfg.controller}) ...", file=sys.stderr, flush=True)
    oracle = run_experiment(oracle_exp, evaluate=False)
    records, verdicts, best, best_label = [], [], None, None
    for label in cfg.identifiers:
        if label == "true":
            er = oracle
        else:
            print(f"seed {seed}: {label} ...", file=sys.stderr, flush=True)
            exp = _experiment(cfg, label, seed)
            t0 = time.perf_counter()
            try:
                with _time_limit(cfg.time_limit):
                    er = run_experiment(exp, oracle=oracle.result if oracle.ok else None, evaluate=False)
            except RunTimeLimitExceeded as exc:
                er = ExperimentResult(experiment=exp, error=f"RunTimeLimitExceeded: {exc}",
                                      wall_time=time.perf_counter() - t0)
        rec, v = _record(label, seed, er, cfg.n_train)
        records.append(rec)
        verdicts.append(v)
        told = "success" if v.success else f"failed ({why_not(v)})"
        print(f"seed {seed}: {label}: {told}, cost ratio {rec.cost_ratio}, "
              f"upright at {rec.time_to_upright} s", file=sys.stderr, flush=True)
        if v.success and best is None and label != "true":
            best, best_label = er.result, f"{label}, seed {seed}"
    if best is None and oracle.ok:
        best, best_label = oracle.result, f"true, seed {seed}"
    return records, verdicts, best, best_label


def _median(values) -> float | None:
    vals = [v for v in values if v is not None and np.isfinite(v)]
    return float(np.median(vals)) if vals else None


def _aggregate(cfg: Config, records: list[SeedRecord], verdicts: list[Verdict]) -> list[ModelRow]:
    rows = []
    for label in cfg.identifiers:
        mine = [(r, v) for r, v in zip(records, verdicts) if r.identifier == label]
        recs = [r for r, _ in mine]
        ok = [r for r in recs if r.success]
        ran = [r for r in recs if r.error is None]
        ratios = [r.cost_ratio for r in ok]
        rows.append(ModelRow(
            identifier=label, controller=recs[0].controller, n_seeds=len(recs), success_rate=len(ok) / len(recs),
            successes=f"{len(ok)}/{len(recs)}", cost_ratio=_median(ratios),
            cost_ratio_max=max(ratios) if ratios else None, time_to_upright=_median(r.time_to_upright for r in ok),
            n_train=recs[0].n_train, cpu_p50_ms=_median(r.cpu_p50_ms for r in ran),
            cpu_p95_ms=_median(r.cpu_p95_ms for r in ran), solve_p50_ms=_median(r.solve_p50_ms for r in ran),
            solve_p95_ms=_median(r.solve_p95_ms for r in ran), period_ms=_median(r.period_ms for r in ran),
            failure=main_reason(v for _, v in mine)))
    return rows


def run(config: Config = Config(), *, out=None, workers: int = 1) -> Result:
    """Run the ``swingup`` scenario: a :class:`~idcontrol.scenarios.base.Result` of :class:`ModelRow` with
    :class:`Findings` (``result.best`` is the run drawn); with ``out``, write ``results.json``,
    ``swingup_filmstrip.png`` and ``swingup_states.png`` there.  ``workers`` processes run seeds in parallel
    (the benchmark's executors)."""
    cfg = config
    out = prepare_out(out)
    t0 = time.perf_counter()
    seeds = [cfg.seed + i for i in range(cfg.n_seeds)]
    per_seed = map_jobs(_run_seed, [(cfg, s) for s in seeds], workers)
    records = [r for recs, _, _, _ in per_seed for r in recs]
    verdicts = [v for _, vs, _, _ in per_seed for v in vs]
    drawn = [(b, lab) for _, _, b, lab in per_seed if b is not None]     # an identified model's swing-up first
    drawn.sort(key=lambda pair: pair[1].startswith("true"))
    best, best_label = drawn[0] if drawn else (None, None)
    result = Result(NAME, cfg, _aggregate(cfg, records, verdicts), Findings(runs=tuple(records), filmstrip=best_label),
                    wall_time=time.perf_counter() - t0, columns=tuple(COLUMNS), artifacts={"best": best},
                    header=f"swingup: {len(cfg.identifiers)} models x {cfg.n_seeds} seeds, {cfg.n_train} samples of "
                           f"{cfg.signal} each, {cfg.controller} from hanging on the true plant ({cfg.n_steps} steps); "
                           f"cost ratio to NMPC on the true model, over the successful seeds",
                    footer=f"wall time {time.perf_counter() - t0:.0f} s")
    figures = {} if best is None else {
        "swingup_filmstrip.png": lambda: plotting.plot_filmstrip(best, title=f"swing-up: {best_label}"),
        "swingup_states.png": lambda: plotting.plot_closed_loop({best_label: best}, title=f"swing-up: {best_label}")}
    result.write(out, figures)
    return result


def main(argv=None) -> int:
    """``idcontrol run swingup [options]``: the exit status (2 with one line for a bad option or config)."""
    return cli_main(NAME, DESCRIPTION, Config(), run, argv, smoke=SMOKE)
