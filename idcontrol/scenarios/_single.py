"""What the ``cart`` and ``pendulum`` scenarios share: collect, identify, control, compare with the oracle.

One identification method, one main controller (plus the other controllers named in
``compare``) on the same model; each controller is judged against the same
controller kind built on the true model.  :mod:`~idcontrol.scenarios.cart` and
:mod:`~idcontrol.scenarios.pendulum` differ only in their defaults.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from typing import Any

from .. import plotting
from ..experiment import Experiment, ExperimentResult, check_compatible, run_experiment
from ..verdict import judge, why_not
from .base import Result, Row
from .common import check_names, check_positive_ints, prepare_out


@dataclass(frozen=True)
class SingleConfig:
    """Settings of the cart / pendulum scenario (any field may be set in the TOML file).

    Attributes
    ----------
    plant, task : str
        Plant and task preset ("cart"/"cart", "pendulum"/"pendulum" or "pendulum_hard").
    identifier, controller, signal : str
        Identification method, main controller, excitation signal.
    compare : list of str
        Further controllers run on the same model (each against its own oracle).
    n_train, n_episodes : int
        Training samples and the episodes they are recorded in.
    n_steps : int
        Closed-loop steps.
    seed : int
    signal_options, identifier_options, controller_options : dict
    """

    plant: str = "cart"
    task: str = "cart"
    identifier: str = "dmdc"
    controller: str = "mpc"
    signal: str = "prbs"
    compare: list[str] = field(default_factory=lambda: ["lqr"])
    n_train: int = 500
    n_episodes: int = 1
    n_steps: int = 300
    seed: int = 0
    signal_options: dict = field(default_factory=dict)
    identifier_options: dict = field(default_factory=dict)
    controller_options: dict = field(default_factory=dict)

    def __post_init__(self):
        check_names(task=self.task, identifier=self.identifier, controller=self.controller, signal=self.signal)
        for ctrl in self.compare:
            check_names(controller=ctrl)
        check_positive_ints(self, "n_train", "n_episodes", "n_steps")


COLUMNS = [("identifier", "model"), ("controller", "controller"), ("cost", "cost"), ("oracle_cost", "oracle cost"),
           ("cost_ratio", "cost ratio"), ("success", "success"), ("violations", "violations"),
           ("fallback_pct", "fallback steps %"), ("settling_time", "settling [s]"), ("terminated", "terminated"),
           ("solve_p50_ms", "solve p50 [ms]"), ("solve_p95_ms", "solve p95 [ms]"), ("fit_ms", "fit [ms]"),
           ("error", "error")]


@dataclass(frozen=True)
class ControllerRow(Row):
    """One controller on the scenario's model, against the same controller on the true model.

    ``error`` says why a controller failed or was skipped (its other fields are None then,
    and left out of ``results.json``); ``success`` and ``why_not`` are its verdict
    (:mod:`idcontrol.verdict`), ``fallback_pct`` its share of steps on a fallback, %.
    """

    KEY = ("controller",)
    OMIT_NONE = True

    identifier: str
    controller: str
    cost: float | None = None
    oracle_cost: float | None = None
    cost_ratio: float | None = None
    success: bool | None = None
    why_not: str | None = None
    violations: int | None = None
    fallback_pct: float | None = None
    settling_time: float | None = None
    terminated: bool | None = None
    solve_p50_ms: float | None = None
    solve_p95_ms: float | None = None
    fit_ms: float | None = None
    oracle_terminated: bool | None = None
    error: str | None = None


@dataclass(frozen=True)
class SingleFindings:
    """What the run found beside its rows: the model's open-loop ``scores`` on validation data (None if
    no controller ran) and its ``equations`` (text)."""

    scores: Any
    equations: str | None


def run_single(name: str, config: SingleConfig, out=None) -> Result:
    """The cart / pendulum scenario ``name`` with ``config``; writes results and figures to ``out``.

    A :class:`~idcontrol.scenarios.base.Result` of :class:`ControllerRow` with
    :class:`SingleFindings`; ``result.runs`` maps each controller that ran to its
    :class:`~idcontrol.experiment.ExperimentResult` (closed loop, oracle run, model).
    """
    cfg = config
    out = prepare_out(out)
    controllers = [cfg.controller] + [c for c in cfg.compare if c != cfg.controller]
    check_compatible(cfg.identifier, cfg.controller)
    rows, runs = [], {}
    t0 = time.perf_counter()
    model = None
    for ctrl in controllers:
        try:
            check_compatible(cfg.identifier, ctrl)
        except Exception as exc:  # a compared controller that does not apply is skipped, with the reason
            rows.append(ControllerRow(identifier=cfg.identifier, controller=ctrl, error=f"skipped: {exc}"))
            continue
        exp = Experiment(plant=cfg.plant, task=cfg.task, signal=cfg.signal, signal_options=cfg.signal_options,
                         n_train=cfg.n_train, n_episodes=cfg.n_episodes, identifier=cfg.identifier,
                         identifier_options=cfg.identifier_options, controller=ctrl,
                         controller_options=cfg.controller_options if ctrl == cfg.controller else {},
                         n_steps=cfg.n_steps, seed=cfg.seed)
        print(f"[{len(rows) + 1}/{len(controllers)}] {cfg.identifier} + {ctrl}: identify, control, oracle ...",
              file=sys.stderr, flush=True)
        er = run_experiment(exp, evaluate=model is None)
        rows.append(_row(er))
        if er.ok:
            model = model or er.model
            runs[ctrl] = er
    first_ok = next((r for r in runs.values() if r.scores is not None), None)
    findings = SingleFindings(scores=first_ok.scores if first_ok else None,
                              equations=model.equations() if model is not None else None)
    result = Result(name, cfg, rows, findings, wall_time=time.perf_counter() - t0, columns=tuple(COLUMNS),
                    header=f"{name}: {cfg.identifier} identified from {cfg.n_train} samples of {cfg.signal} (seed "
                           f"{cfg.seed}); each controller against the same controller on the true model",
                    footer=_footer(findings), artifacts={"runs": runs})
    result.write(out, _figures(runs, name))
    if out is not None:
        for ctrl, er in runs.items():
            er.result.save(out / f"{ctrl}")
            er.oracle.save(out / f"{ctrl}_oracle")
    return result


def _footer(findings: SingleFindings) -> str:
    parts = []
    if findings.scores is not None and hasattr(findings.scores, "summary"):
        parts.append("open-loop scores on validation data:\n" + findings.scores.summary())
    if findings.equations is not None:
        parts.append("identified model:\n" + findings.equations)
    return "\n\n".join(parts)


def _row(er: ExperimentResult) -> ControllerRow:
    exp = er.experiment
    if not er.ok:
        return ControllerRow(identifier=exp.identifier, controller=exp.controller, error=er.error)
    m = er.result.metrics
    v = judge(m, cost_ratio=m.cost_ratio)
    return ControllerRow(identifier=exp.identifier, controller=exp.controller, cost=m.cost, oracle_cost=er.oracle.cost,
                         cost_ratio=m.cost_ratio, success=v.success, why_not=why_not(v), violations=m.n_violations,
                         fallback_pct=100 * v.fallback_share, settling_time=m.settling_time, terminated=m.terminated,
                         solve_p50_ms=1e3 * m.solve_time_median, solve_p95_ms=1e3 * m.solve_time_p95,
                         fit_ms=1e3 * er.fit_time, oracle_terminated=er.oracle.terminated)


def _figures(runs: dict[str, ExperimentResult], name: str) -> dict:
    if not runs:
        return {}
    main = next(iter(runs))
    er = runs[main]
    pair = {f"{er.experiment.identifier} + {main}": er.result,
            f"true model + {er.oracle.labels.get('controller')}": er.oracle}
    return {"closed_loop.png": lambda: plotting.plot_closed_loop(pair, title=f"{name}: {main} on the true plant"),
            "phase.png": lambda: plotting.plot_closed_loop_phase(pair, 0, 1),
            "solve_times.png": lambda: plotting.plot_solve_times({c: r.result for c, r in runs.items()})}
