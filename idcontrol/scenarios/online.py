"""Scenario ``online``: the model updated inside the closed loop while the plant changes.

Recursive least squares for DMDc with forgetting + linear MPC updated in place, and
SINDYc refitted on a sliding window + NMPC with the coefficients as solver parameters,
on a repetitive task (the cart shuttles between positions) while the pole changes in
the middle of the run; against the fixed model and an oracle that knows the plant.
Each learner's updates go through a :class:`~idcontrol.learning.GatedUpdate`
(``gate = true``, the default): a new model reaches the controller only when it
predicts the most recent, held-back transitions better than the model in use, and the
table counts the updates accepted and rejected.  ``compare_ungated = true`` adds the
same learner without the gate; ``max_excess`` states the goal "online never worse
than the fixed model by more than this" (ratio after the change), which the exit
status reports.

This module is the *scenario*; the closed loop with model updates it runs is the
library function :func:`idcontrol.learning.run_online`.
"""

from __future__ import annotations

import functools
import time
import warnings
from dataclasses import dataclass, field

import numpy as np

from .. import signals
from ..control import TASKS
from ..control.linear_mpc import LinearMPC
from ..control.nonlinear_mpc import NonlinearMPC
from ..data import collect
from ..envs import make_env
from ..errors import ConfigError, check_bool, check_fraction, check_positive
from ..learning import (
    GatedUpdate,
    ParameterChange,
    RecursiveDMDc,
    ReferenceSchedule,
    SlidingWindowSINDYc,
    Switched,
    as_parametric,
    run_online,
)
from ..learning.plots import plot_online_parameters, plot_online_runs
from ..models import identify
from . import common
from ._learning import fmt_changes, window_ratio
from .base import Result, Row, plant_of

NAME = "online"
DESCRIPTION = ("model updated inside the loop (RLS DMDc + MPC in place; sliding-window SINDYc + NMPC parameters) "
               "across a plant change")

#: identifier -> (learner, controller) of the online scenario; the NMPC has the model's coefficients as NLP
#: parameters (``parametric=True``), so a refit is a new parameter vector for the same solver
VARIANTS = {"dmdc": ("RecursiveDMDc", "LinearMPC"), "sindyc": ("SlidingWindowSINDYc", "NonlinearMPC")}


@dataclass(frozen=True)
class Config:
    """Settings of the ``online`` scenario.

    Attributes
    ----------
    task : str
        Task preset whose weights and bounds score the run ("pendulum").
    identifiers : list of str
        Online variants to run: "dmdc" (recursive least squares + linear MPC updated in
        place) and "sindyc" (sliding-window refits + NMPC with the coefficients as
        solver parameters).  ``--identifier`` picks one.
    signal, signal_options, n_initial
        The initial data set (closed-loop excitation on the nominal plant); the fixed
        model and the starting point of the online ones are fitted on it.
    changes : dict
        Plant parameters from ``change_time`` on.  Default: a mass equal to the pole's
        added at its tip: the pole mass doubles (0.1 -> 0.2 kg) and its centre of mass
        moves from 1.0 to 1.5 m.  (The pole mass alone hardly matters to the cart-pole:
        doubling it changes the cost of the true model's own controller by 0.1 %.)
    change_time, duration : float
        s.
    positions, period : list of float, float
        Repetitive task: the cart shuttles between these positions (m), one every
        ``period`` seconds.
    dither_options : dict
        PRBS dither added to every controller compared (the same sequence), so that the
        closed-loop data stays informative; ``{}``: none.
    forgetting, max_trace
        Recursive least squares: forgetting factor and covariance cap (times the initial trace).
    window, every
        Sliding-window SINDYc: transitions per window and steps between refits.
    gate : bool
        Updates through a :class:`~idcontrol.learning.GatedUpdate`: accepted only when the
        new model predicts the last ``holdout`` transitions (held back from the learner)
        with a ``gate_horizon``-step error at least ``margin`` (a fraction) below the
        current model's.
    holdout, gate_horizon, margin, tolerance
        The gate's settings (:class:`~idcontrol.learning.GatedUpdate`); its reference
        data is the initial data set.
    compare_ungated : bool
        With the gate, also run the learner without it (row "online, ungated").
    max_excess : float or None
        Goal: the online run's ratio after the change at most the fixed model's plus
        this; :attr:`Findings.ok` (and the exit status) says whether it held.
    x0 : list
    seed : int
    """

    task: str = "pendulum"
    identifiers: list[str] = field(default_factory=lambda: ["dmdc", "sindyc"])
    signal: str = "prbs"
    signal_options: dict = field(default_factory=lambda: {"amplitude": 3.0, "min_hold": 3})
    n_initial: int = 500
    changes: dict = field(default_factory=lambda: {"masspole": 0.2, "length": 1.5})
    change_time: float = 5.0
    duration: float = 15.0
    positions: list[float] = field(default_factory=lambda: [1.0, 0.0])
    period: float = 3.0
    dither_options: dict = field(default_factory=lambda: {"amplitude": 0.5, "min_hold": 3})
    forgetting: float = 0.98
    max_trace: float = 10.0
    window: int = 250
    every: int = 10
    gate: bool = True
    holdout: int = 30
    gate_horizon: int = 30
    margin: float = 0.2
    tolerance: float = 1.0
    compare_ungated: bool = False
    max_excess: float | None = None
    x0: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0, 0.0])
    seed: int = 0

    def __post_init__(self):
        common.check_names(task=self.task, signal=self.signal)
        for ident in self.identifiers:
            if ident not in VARIANTS:
                raise ConfigError(f"identifiers: expected entries from {sorted(VARIANTS)}, received {ident!r}")
        if not 0 < self.change_time < self.duration:
            raise ConfigError(f"change_time: expected 0 < change_time < duration = {self.duration}, "
                              f"received {self.change_time!r}")
        if not self.period > 0 or not self.positions:
            raise ConfigError(f"period, positions: expected period > 0 and at least one position, received "
                              f"{self.period!r}, {self.positions!r}")
        common.check_positive_ints(self, "n_initial", "window", "every")
        common.check_signal_options("signal_options", self.signal, self.signal_options)
        if self.dither_options:
            common.check_signal_options("dither_options", "prbs", self.dither_options)
        common.check_plant_params("changes", self.changes, plant_of(self.task))
        check_fraction("Config", "forgetting", self.forgetting, 0.0, 1.0, error=ConfigError)
        check_bool("Config", "gate", self.gate, error=ConfigError)
        check_bool("Config", "compare_ungated", self.compare_ungated, error=ConfigError)
        common.check_positive_ints(self, "holdout", "gate_horizon")
        if self.gate_horizon > self.holdout:
            raise ConfigError(f"gate_horizon: expected at most holdout = {self.holdout}, "
                              f"received {self.gate_horizon!r}")
        check_fraction("Config", "margin", self.margin, 0.0, 1.0, low_open=False, error=ConfigError)
        if self.margin >= 1.0:
            raise ConfigError(f"margin: expected a number in [0, 1), received {self.margin!r}")
        check_positive("Config", "tolerance", self.tolerance, error=ConfigError)
        if self.compare_ungated and not self.gate:
            raise ConfigError("compare_ungated: expected false when gate is false (the online run is then ungated)")
        if self.max_excess is not None:
            check_positive("Config", "max_excess", self.max_excess, allow_zero=True, error=ConfigError)


SMOKE = {"identifiers": ["dmdc"], "duration": 8.0, "change_time": 2.0, "period": 2.0, "n_initial": 300}

COLUMNS = [("variant", "model + controller"), ("run", "run"), ("pole_fell", "pole fell"),
           ("cost_before", "cost before"), ("cost_after", "cost after"), ("ratio_after", "ratio after"),
           ("ratio_last", "ratio last third"), ("n_updates", "updates"), ("n_rejected", "rejected"),
           ("n_reverted", "reverted"),
           ("update_p50_ms", "update p50 [ms]"),
           ("update_p95_ms", "update p95 [ms]"), ("solve_p50_ms", "solve p50 [ms]"),
           ("solve_p95_ms", "solve p95 [ms]")]

ORACLE, FIXED, ONLINE = "oracle (knows the change)", "fixed model", "online updates"
UNGATED = "online, ungated"
_RUN_COLORS = {ORACLE: "C0", FIXED: "C1", ONLINE: "C2", UNGATED: "C3"}

# entries of the discrete [A B] at the upright that the pole's mass and length change
_PARAMETER_ENTRIES = [(1, 2, "A[x_dot, theta]"), (3, 2, "A[theta_dot, theta]"), (1, 4, "B[x_dot]"),
                      (3, 4, "B[theta_dot]")]


@dataclass(frozen=True)
class OnlineRow(Row):
    """One run of one variant (oracle, fixed model, online updates, online ungated): whether the pole fell,
    the cost before and after the change, the ratios to the oracle over the same windows (after the change;
    its last third), the updates accepted, rejected and reverted, update and solve times."""

    KEY = ("run", "identifier")

    variant: str
    run: str
    identifier: str
    pole_fell: bool
    cost_before: float
    cost_after: float
    ratio_after: float
    ratio_last: float
    n_updates: int
    n_rejected: int
    n_reverted: int
    update_p50_ms: float | None
    update_p95_ms: float | None
    solve_p50_ms: float
    solve_p95_ms: float
    steps: int


@dataclass(frozen=True)
class Findings:
    """What the run found beside its rows.

    Attributes
    ----------
    true_linearization : dict
        ``{"before": [A B], "after": [A B]}`` of the true plant at the upright.
    excess : dict
        Identifier -> online ratio after the change minus the fixed model's (> 0: online is worse).
    ok : bool
        The ``max_excess`` goal held for every identifier (True without a goal).
    """

    true_linearization: dict
    excess: dict
    ok: bool


def run(config: Config = Config(), *, out=None, workers: int = 1) -> Result:
    """Run the ``online`` scenario (a :class:`~idcontrol.scenarios.base.Result` of :class:`OnlineRow`, with
    :class:`Findings`; ``result.runs`` maps identifier -> run name -> :class:`~idcontrol.learning.OnlineResult`);
    with ``out``, write ``results.json`` and the figures there.

    The runs share one initial model and are compared step by step: ``workers`` must be 1.
    """
    common.check_workers(NAME, workers)
    cfg = config
    t_start = time.perf_counter()
    task = TASKS[cfg.task]()
    plant_name = plant_of(cfg.task)
    nominal = make_env(plant_name)
    dt = nominal.unwrapped.dt
    n = int(round(cfg.duration / dt))
    k_change = int(round(cfg.change_time / dt))
    exc = signals.closed_loop_excitation(nominal, dither=signals.make_signal(cfg.signal, **cfg.signal_options))
    data = collect(make_env(plant_name, max_steps=cfg.n_initial), exc, n_steps=cfg.n_initial, seed=cfg.seed)
    n_x = task.n_x
    refs = [[p] + [0.0] * (n_x - 1) for p in cfg.positions]
    reference = ReferenceSchedule.shuttle(refs[0], refs[1 % len(refs)], cfg.period, cfg.duration) \
        if len(refs) > 1 else ReferenceSchedule((0.0,), (tuple(refs[0]),))
    dither = signals.PRBS(**cfg.dither_options).sample(n, dt, cfg.seed + 1) if cfg.dither_options else None
    true_before = identify("true", plant=nominal)
    true_after = identify("true", plant=make_env(plant_name, **cfg.changes))
    truth = [(0.0, cfg.change_time, np.hstack(true_before.linearize(np.zeros(n_x), np.zeros(task.n_u)))),
             (cfg.change_time, cfg.duration, np.hstack(true_after.linearize(np.zeros(n_x), np.zeros(task.n_u))))]

    def plant():
        return ParameterChange(make_env(plant_name, max_steps=n + 1), k_change, cfg.changes)

    rows, runs = [], {}
    for ident in cfg.identifiers:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            m0 = identify(ident, data)
        Ctrl = LinearMPC if ident == "dmdc" else functools.partial(NonlinearMPC, parametric=True)
        kind = f"{ident} + {VARIANTS[ident][1]}"

        def estimator(gated: bool):
            if ident == "dmdc":
                learner = RecursiveDMDc(m0, forgetting=cfg.forgetting, max_trace=cfg.max_trace, data=data)
            else:
                learner = SlidingWindowSINDYc(m0, window=cfg.window, every=cfg.every, data=data)
            if not gated:
                return learner
            return GatedUpdate(learner, holdout=cfg.holdout, horizon=cfg.gate_horizon, margin=cfg.margin,
                               reference=data, tolerance=cfg.tolerance)

        variant = {}
        run_kw = dict(reference=reference, dither=dither, x0=cfg.x0, seed=cfg.seed)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            oracle_ctrl = Switched([0, k_change], [Ctrl(true_before, task), Ctrl(true_after, task)], name="oracle")
            variant[ORACLE] = run_online(plant(), oracle_ctrl, task, n, **run_kw, labels={"run": "oracle"})
            variant[FIXED] = run_online(plant(), Ctrl(as_parametric(m0), task), task, n, **run_kw,
                                        labels={"run": "fixed"})
            variant[ONLINE] = run_online(plant(), Ctrl(as_parametric(m0), task), task, n,
                                         estimator=estimator(cfg.gate), **run_kw, labels={"run": "online"})
            if cfg.compare_ungated:
                variant[UNGATED] = run_online(plant(), Ctrl(as_parametric(m0), task), task, n,
                                              estimator=estimator(False), **run_kw, labels={"run": "ungated"})
        oracle = variant[ORACLE]
        t_last = cfg.change_time + 2.0 / 3.0 * (cfg.duration - cfg.change_time)
        for run_name, r in variant.items():
            ut, st = r.update_time_stats(), r.solve_time_stats()
            rows.append(OnlineRow(
                variant=kind, run=run_name, identifier=ident, pole_fell=r.terminated,
                cost_before=r.window_cost(0.0, cfg.change_time), cost_after=r.window_cost(cfg.change_time),
                ratio_after=window_ratio(r.window_cost(cfg.change_time), oracle.window_cost(cfg.change_time)),
                ratio_last=window_ratio(r.window_cost(t_last), oracle.window_cost(t_last)),
                n_updates=ut["n"], n_rejected=r.n_rejected, n_reverted=r.n_reverted,
                update_p50_ms=1e3 * ut["median"] if ut["n"] else None,
                update_p95_ms=1e3 * ut["p95"] if ut["n"] else None,
                solve_p50_ms=1e3 * st["median"], solve_p95_ms=1e3 * st["p95"], steps=r.n_steps))
        runs[ident] = variant
    by = {(r.run, r.identifier): r for r in rows}
    excess = {ident: by[(ONLINE, ident)].ratio_after - by[(FIXED, ident)].ratio_after for ident in cfg.identifiers}
    findings = Findings(true_linearization={"before": truth[0][2].tolist(), "after": truth[1][2].tolist()},
                        excess=excess,
                        ok=cfg.max_excess is None or all(e <= cfg.max_excess for e in excess.values()))
    wall = time.perf_counter() - t_start
    result = Result(NAME, cfg, rows, findings, wall_time=wall, columns=tuple(COLUMNS), header=_header(cfg),
                    footer=_footer(cfg, findings) + f"\nwall time {wall:.1f} s", artifacts={"runs": runs})
    figures = {}
    for ident, variant in runs.items():
        est = {k: v for k, v in variant.items() if k != ORACLE}
        figures[f"online_{ident}_states.png"] = functools.partial(
            plot_online_runs, variant, change_time=cfg.change_time, colors=_RUN_COLORS,
            title=f"online: {ident} + {VARIANTS[ident][1]}, plant changes at t = {cfg.change_time:g} s")
        figures[f"online_{ident}_parameters.png"] = functools.partial(
            plot_online_parameters, est, _PARAMETER_ENTRIES, truth, change_time=cfg.change_time, colors=_RUN_COLORS,
            title=f"{ident}: controller's model, [A B] at the upright, across the change")
    result.write(out, figures)
    return result


def _header(cfg: Config) -> str:
    gate = (f"; updates gated: accepted only when the new model's {cfg.gate_horizon}-step prediction error on "
            f"the last {cfg.holdout} transitions (held back from the learner) is at least {cfg.margin:.0%} "
            f"below the current model's and at most {cfg.tolerance:g} (in units of the data's variance), and "
            f"so is its error on the initial data; 'reverted' = back to the initial model"
            if cfg.gate else "; updates not gated")
    return (f"online: {plant_of(cfg.task)}, task {cfg.task!r} weights, the cart shuttling between {cfg.positions} m "
            f"every {cfg.period:g} s for {cfg.duration:g} s; at t = {cfg.change_time:g} s the plant changes "
            f"({fmt_changes(cfg.changes)}).  Initial model from {cfg.n_initial} samples of the nominal plant; "
            f"dither {cfg.dither_options or 'none'} on every run.  'ratio' = cost / oracle cost over the same "
            f"window (after the change; last third of the run){gate}")


def _footer(cfg: Config, findings: Findings) -> str:
    goal = "" if cfg.max_excess is None else (
        "\ngoal: online ratio after <= fixed + " + f"{cfg.max_excess:g}: "
        + ", ".join(f"{k} {v:+.4f}" for k, v in findings.excess.items()) + (" (met)" if findings.ok else " (NOT met)"))
    return ("update time = the estimator's update plus the controller's update_model (new values into the same "
            "solver), per step that changed the model; solve time = controller.act" + goal)


def main(argv=None) -> int:
    """``idcontrol run online [options]``: the exit status (2 with one line for a bad option or config)."""
    return common.cli_main(NAME, DESCRIPTION, Config(), run, argv, smoke=SMOKE, workers=False)
