"""Scenarios ``episodic``, ``online`` and ``experiment_design``: learning-based control.

* ``episodic``: the model is refitted on all data between episodes.  Two runs: from a
  deliberately poor data set (100 samples with a small dither) on the nominal plant,
  and from a good data set of the nominal plant with the episodes on a plant whose
  pole is three times heavier (mismatch).
* ``online``: the model is updated inside the closed loop (recursive least squares
  for DMDc with forgetting + linear MPC updated in place; SINDYc refitted on a
  sliding window + NMPC with the coefficients as solver parameters) while the plant
  changes in the middle of a repetitive task; against the fixed model and an oracle
  that knows the plant.
* ``experiment_design``: PRBS amplitude and hold time for a fixed data budget and a
  bound on the excitation, chosen by the log-determinant of the identifier's
  information matrix; every candidate judged in closed loop.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import IdcontrolError
from .common import UsageError, default_out, fmt, parser, resolve_config, table, write_json

_STATE_SCALES = (3.0, 2.0, 0.42, 2.0)


def _save(fig, path):
    import matplotlib.pyplot as plt
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _no_workers(args, name):
    if args.workers is not None:
        raise UsageError(f"--workers does not apply to scenario {name!r} (its runs depend on each other)")


def _x0(cfg):
    from ..experiment import TASK_X0
    return tuple(cfg.x0) if cfg.x0 is not None else TASK_X0.get(cfg.task)


# =====================================================================================
# episodic
# =====================================================================================

@dataclass(frozen=True)
class EpisodicConfig:
    """Settings of the ``episodic`` scenario.

    Attributes
    ----------
    task : str
        Task preset ("pendulum_hard" by default: on the gentle "pendulum" task a model
        from 100 samples is poor (ratio 1.3-3) but one episode of data already makes it
        as good as the oracle, so there is little to watch; on the hard task the first
        model loses the pole).
    identifier, controller : str
    signal, signal_options
        Dither of the closed-loop excitation that records the initial (poor) data.
    n_initial : int
        Samples of the initial data set (deliberately few).
    n_episodes, n_steps : int
        Episodes, and closed-loop steps per episode.
    dither_signal, dither_options
        Dither added to the controller in every episode (default ``dither_options = {}``:
        none, so that every episode -- and the oracle's -- is deterministic and the
        ratios differ only by the model; e.g. ``{amplitude = 0.5, min_hold = 3}`` for a
        0.5 N PRBS, which the oracle then gets too, sequence for sequence).
    mismatch : dict
        Plant parameters of the mismatch run's episodes (its initial data comes from
        the nominal plant); ``{}`` skips that run.
    mismatch_n_initial, mismatch_signal_options
        Its initial data set (a good one: the point is the plant, not the data).
    data_window : int or None
        Refit on the latest ``data_window`` data sets only (None: all).
    x0 : list or None
        Initial state of every episode (default: the task preset's).
    seed : int
    identifier_options, controller_options : dict
    """

    task: str = "pendulum_hard"
    identifier: str = "sindyc"
    controller: str = "nmpc"
    signal: str = "prbs"
    signal_options: dict = field(default_factory=lambda: {"amplitude": 1.0, "min_hold": 3})
    n_initial: int = 100
    n_episodes: int = 6
    n_steps: int = 250
    dither_signal: str = "prbs"
    dither_options: dict = field(default_factory=dict)
    mismatch: dict = field(default_factory=lambda: {"masspole": 0.3})
    mismatch_n_initial: int = 500
    mismatch_signal_options: dict = field(default_factory=lambda: {"amplitude": 3.0, "min_hold": 3})
    data_window: int | None = None
    x0: list[float] | None = None
    seed: int = 0
    identifier_options: dict = field(default_factory=dict)
    controller_options: dict = field(default_factory=dict)

    def __post_init__(self):
        _check_names(self, task=self.task, identifier=self.identifier, controller=self.controller,
                     signal=self.signal, dither_signal=self.dither_signal)
        for name in ("n_initial", "n_episodes", "n_steps", "mismatch_n_initial"):
            _check_positive_int(name, getattr(self, name))
        _check_signal("signal_options", self.signal, self.signal_options)
        _check_signal("mismatch_signal_options", self.signal, self.mismatch_signal_options)
        if self.dither_options:
            _check_signal("dither_options", self.dither_signal, self.dither_options)
        _check_params("mismatch", self.mismatch)


# The reduced run uses linear MPC on the gentle task (OSQP needs hundreds of iterations a step on
# the hard one, NMPC some milliseconds) and a mismatch the gentle task feels (a pole twice as
# long: the nominal model loses it); the full run's heavier pole hardly matters there.
EPISODIC_SMOKE = {"task": "pendulum", "controller": "mpc", "n_episodes": 3, "n_steps": 150,
                  "mismatch": {"length": 2.0}}

EPISODE_COLUMNS = [("episode", "episode"), ("n_train", "samples"), ("cost", "cost"), ("oracle_cost", "oracle cost"),
                   ("cost_ratio", "cost ratio"), ("terminated", "pole fell"), ("violations", "violations"),
                   ("fit_ms", "fit [ms]"), ("error", "refit error")]


def run_episodic(argv=None):
    """Run the ``episodic`` scenario; returns the results document (also in results.json)."""
    from .. import signals
    from ..control import TASKS
    from ..data import collect
    from ..envs import make_env
    from ..learning import learn_episodic
    from ..learning.plots import plot_cost_ratios
    args = parser("idcontrol run episodic", __doc__.splitlines()[0]).parse_args(argv)
    _no_workers(args, "episodic")
    cfg = resolve_config(EpisodicConfig(), args, smoke_overrides=EPISODIC_SMOKE)
    out = Path(args.out) if args.out else default_out("episodic")
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    task = TASKS[cfg.task]()
    x0 = _x0(cfg)
    dither = signals.make_signal(cfg.dither_signal, **cfg.dither_options) if cfg.dither_options else None
    common = dict(dither=dither, n_steps=cfg.n_steps, x0=x0, seed=cfg.seed, identifier_options=cfg.identifier_options,
                  controller_options=cfg.controller_options, data_window=cfg.data_window)

    def initial(env, n, opts):
        exc = signals.closed_loop_excitation(env, dither=signals.make_signal(cfg.signal, **opts))
        return collect(make_env("pendulum", max_steps=n), exc, n_steps=n, seed=cfg.seed)

    runs = {}
    env = make_env("pendulum", max_steps=max(cfg.n_steps, 1))
    runs["poor data"] = learn_episodic(env, cfg.identifier, cfg.controller, task, cfg.n_episodes,
                                       initial_data=initial(env, cfg.n_initial, cfg.signal_options), **common)
    if cfg.mismatch:
        env_m = make_env("pendulum", max_steps=max(cfg.n_steps, 1), **cfg.mismatch)
        nominal = make_env("pendulum")
        runs["mismatch"] = learn_episodic(env_m, cfg.identifier, cfg.controller, task, cfg.n_episodes,
                                          initial_data=initial(nominal, cfg.mismatch_n_initial,
                                                               cfg.mismatch_signal_options), **common)
    labels = {"poor data": f"poor data: {cfg.n_initial} samples, dither amplitude "
                           f"{cfg.signal_options.get('amplitude', '?')}",
              "mismatch": f"mismatch: data from the nominal plant, episodes with {_fmt_changes(cfg.mismatch)}"}
    doc = {"config": dataclasses.asdict(cfg), "runs": {}}
    print(f"episodic: {cfg.identifier} + {cfg.controller} on task {cfg.task!r}, refitted on all data "
          f"{'so far' if cfg.data_window is None else f'of the last {cfg.data_window} data sets'} after each of "
          f"{cfg.n_episodes} episodes of {cfg.n_steps} steps "
          f"(dither {_fmt_signal(cfg.dither_signal, cfg.dither_options)}); cost ratio against "
          f"{cfg.controller} on the true model of the episodes' plant\n")
    for name, res in runs.items():
        rows = res.rows()
        print(f"{labels[name]}\n" + table(rows, EPISODE_COLUMNS) + "\n")
        ratios = res.cost_ratios
        doc["runs"][name] = {"label": labels[name], "rows": rows, "cost_ratios": ratios.tolist(),
                             "first_ratio": float(ratios[0]), "last_ratio": float(ratios[-1]),
                             "best_ratio": float(np.min(ratios))}
        print(f"  -> cost ratio {fmt(float(ratios[0]))} in episode 0, {fmt(float(ratios[-1]))} in episode "
              f"{len(ratios) - 1} (best {fmt(float(np.min(ratios)))})\n")
    _save(plot_cost_ratios({labels[k]: v for k, v in runs.items()},
                           title=f"episodic learning: {cfg.identifier} + {cfg.controller}, task {cfg.task}"),
          out / "cost_ratio.png")
    _episode_figure(runs["poor data"], out / "episodes.png", cfg)
    doc["wall_time"] = time.perf_counter() - t_start
    write_json(out / "results.json", doc)
    print(f"results and figures in {out}/ (wall time {doc['wall_time']:.1f} s)")
    return doc


def _fmt_signal(name: str, options: dict) -> str:
    return f"{name}({_fmt_changes(options).replace(' = ', '=')})" if options else "none"


def _fmt_changes(changes: dict) -> str:
    return ", ".join(f"{k} = {v:g}" if isinstance(v, (int, float)) else f"{k} = {v}" for k, v in changes.items())


def _episode_figure(res, path, cfg):
    from ..plotting import plot_closed_loop
    eps = res.episodes
    pair = {f"episode 0 ({eps[0].n_train} samples)": eps[0].result,
            f"episode {len(eps) - 1} ({eps[-1].n_train} samples)": eps[-1].result,
            "oracle": eps[-1].oracle}
    pair = {k: v for k, v in pair.items() if v is not None}
    _save(plot_closed_loop(pair, title=f"{cfg.identifier} + {cfg.controller}: first and last episode"), path)


# =====================================================================================
# online
# =====================================================================================

@dataclass(frozen=True)
class OnlineConfig:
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
    x0: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0, 0.0])
    seed: int = 0

    def __post_init__(self):
        _check_names(self, task=self.task, signal=self.signal)
        from ..errors import ConfigError
        for ident in self.identifiers:
            if ident not in ONLINE_VARIANTS:
                raise ConfigError(f"identifiers: expected entries from {sorted(ONLINE_VARIANTS)}, received {ident!r}")
        if not 0 < self.change_time < self.duration:
            raise ConfigError(f"change_time: expected 0 < change_time < duration = {self.duration}, "
                              f"received {self.change_time!r}")
        if not self.period > 0 or not self.positions:
            raise ConfigError(f"period, positions: expected period > 0 and at least one position, received "
                              f"{self.period!r}, {self.positions!r}")
        for name in ("n_initial", "window", "every"):
            _check_positive_int(name, getattr(self, name))
        _check_signal("signal_options", self.signal, self.signal_options)
        if self.dither_options:
            _check_signal("dither_options", "prbs", self.dither_options)
        _check_params("changes", self.changes)
        if not (0 < self.forgetting <= 1):
            raise ConfigError(f"forgetting: expected a number in (0, 1], received {self.forgetting!r}")


#: identifier -> (estimator, controller) of the online scenario
ONLINE_VARIANTS = {"dmdc": ("RecursiveDMDc", "AdaptiveMPC"), "sindyc": ("SlidingWindowSINDYc", "ParametricNMPC")}
ONLINE_SMOKE = {"identifiers": ["dmdc"], "duration": 8.0, "change_time": 2.0, "period": 2.0, "n_initial": 300}

ONLINE_COLUMNS = [("variant", "model + controller"), ("run", "run"), ("pole_fell", "pole fell"),
                  ("cost_before", "cost before"), ("cost_after", "cost after"), ("ratio_after", "ratio after"),
                  ("ratio_last", "ratio last third"), ("n_updates", "updates"), ("update_p50_ms", "update p50 [ms]"),
                  ("update_p95_ms", "update p95 [ms]"), ("solve_p50_ms", "solve p50 [ms]"),
                  ("solve_p95_ms", "solve p95 [ms]")]


def run_online(argv=None):
    """Run the ``online`` scenario; returns the results document (also in results.json)."""
    import warnings
    from .. import signals
    from ..control import TASKS
    from ..data import collect
    from ..envs import make_env
    from ..learning import (AdaptiveMPC, ParameterChange, ParametricNMPC, RecursiveDMDc,
                            ReferenceSchedule, SlidingWindowSINDYc, Switched, as_parametric, run_online as online)
    from ..learning.plots import plot_online_parameters, plot_online_runs
    from ..models import identify
    args = parser("idcontrol run online", __doc__.splitlines()[0]).parse_args(argv)
    _no_workers(args, "online")
    cfg = resolve_config(OnlineConfig(), args, smoke_overrides=ONLINE_SMOKE)
    out = Path(args.out) if args.out else default_out("online")
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    task = TASKS[cfg.task]()
    nominal = make_env("pendulum")
    dt = nominal.unwrapped.dt
    n = int(round(cfg.duration / dt))
    k_change = int(round(cfg.change_time / dt))
    exc = signals.closed_loop_excitation(nominal, dither=signals.make_signal(cfg.signal, **cfg.signal_options))
    data = collect(make_env("pendulum", max_steps=cfg.n_initial), exc, n_steps=cfg.n_initial, seed=cfg.seed)
    n_x = task.n_x
    refs = [[p] + [0.0] * (n_x - 1) for p in cfg.positions]
    reference = ReferenceSchedule.shuttle(refs[0], refs[1 % len(refs)], cfg.period, cfg.duration) \
        if len(refs) > 1 else ReferenceSchedule((0.0,), (tuple(refs[0]),))
    dither = signals.PRBS(**cfg.dither_options).sample(n, dt, cfg.seed + 1) if cfg.dither_options else None
    true_before = identify("true", plant=nominal)
    true_after = identify("true", plant=make_env("pendulum", **cfg.changes))
    truth = [(0.0, cfg.change_time, np.hstack(true_before.linearize(np.zeros(n_x), np.zeros(task.n_u)))),
             (cfg.change_time, cfg.duration, np.hstack(true_after.linearize(np.zeros(n_x), np.zeros(task.n_u))))]

    def plant():
        return ParameterChange(make_env("pendulum", max_steps=n + 1), k_change, cfg.changes)

    rows, runs, stats = [], {}, {}
    for ident in cfg.identifiers:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            m0 = identify(ident, data)
        Ctrl = AdaptiveMPC if ident == "dmdc" else ParametricNMPC
        kind = f"{ident} + {Ctrl.__name__}"

        def estimator():
            if ident == "dmdc":
                return RecursiveDMDc(m0, forgetting=cfg.forgetting, max_trace=cfg.max_trace, data=data)
            return SlidingWindowSINDYc(m0, window=cfg.window, every=cfg.every, data=data)

        variant = {}
        run_kw = dict(reference=reference, dither=dither, x0=cfg.x0, seed=cfg.seed)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            oracle_ctrl = Switched([0, k_change], [Ctrl(true_before, task), Ctrl(true_after, task)], name="oracle")
            variant["oracle (knows the change)"] = online(plant(), oracle_ctrl, task, n, **run_kw,
                                                          labels={"run": "oracle"})
            variant["fixed model"] = online(plant(), Ctrl(as_parametric(m0), task), task, n, **run_kw,
                                            labels={"run": "fixed"})
            variant["online updates"] = online(plant(), Ctrl(as_parametric(m0), task), task, n, estimator=estimator(),
                                               **run_kw, labels={"run": "online"})
        oracle = variant["oracle (knows the change)"]
        t_last = cfg.change_time + 2.0 / 3.0 * (cfg.duration - cfg.change_time)
        for run_name, r in variant.items():
            ut, st = r.update_time_stats(), r.solve_time_stats()
            row = {"variant": kind, "run": run_name, "pole_fell": r.terminated,
                   "cost_before": r.window_cost(0.0, cfg.change_time), "cost_after": r.window_cost(cfg.change_time),
                   "ratio_after": _ratio(r.window_cost(cfg.change_time), oracle.window_cost(cfg.change_time)),
                   "ratio_last": _ratio(r.window_cost(t_last), oracle.window_cost(t_last)),
                   "n_updates": ut["n"], "update_p50_ms": 1e3 * ut["median"] if ut["n"] else None,
                   "update_p95_ms": 1e3 * ut["p95"] if ut["n"] else None,
                   "solve_p50_ms": 1e3 * st["median"], "solve_p95_ms": 1e3 * st["p95"], "steps": r.n_steps}
            rows.append(row)
        runs[ident] = variant
        stats[ident] = {r["run"]: r for r in rows if r["variant"] == kind}
    print(f"online: pendulum, task {cfg.task!r} weights, the cart shuttling between {cfg.positions} m every "
          f"{cfg.period:g} s for {cfg.duration:g} s; at t = {cfg.change_time:g} s the plant changes "
          f"({_fmt_changes(cfg.changes)}).  Initial model from {cfg.n_initial} samples of the nominal plant; "
          f"dither {cfg.dither_options or 'none'} on every run.  'ratio' = cost / oracle cost over the same window "
          f"(after the change; last third of the run)\n")
    print(table(rows, ONLINE_COLUMNS))
    print("\nupdate time = the estimator's update plus the controller's update_model (new values into the same "
          "solver), per step that changed the model; solve time = controller.act")
    for ident, variant in runs.items():
        _save(plot_online_runs(variant, change_time=cfg.change_time, colors=_RUN_COLORS,
                               title=f"online: {ident} + {ONLINE_VARIANTS[ident][1]}, plant changes at "
                                     f"t = {cfg.change_time:g} s"), out / f"online_{ident}_states.png")
        est = {k: v for k, v in variant.items() if k != "oracle (knows the change)"}
        _save(plot_online_parameters(est, _PARAMETER_ENTRIES, truth, change_time=cfg.change_time, colors=_RUN_COLORS,
                                     title=f"{ident}: controller's model, [A B] at the upright, across the change"),
              out / f"online_{ident}_parameters.png")
    doc = {"config": dataclasses.asdict(cfg), "rows": rows, "wall_time": time.perf_counter() - t_start,
           "true_linearization": {"before": truth[0][2].tolist(), "after": truth[1][2].tolist()}}
    write_json(out / "results.json", doc)
    print(f"\nresults and figures in {out}/ (wall time {doc['wall_time']:.1f} s)")
    return doc


_RUN_COLORS = {"oracle (knows the change)": "C0", "fixed model": "C1", "online updates": "C2"}

# entries of the discrete [A B] at the upright that the pole's mass and length change
_PARAMETER_ENTRIES = [(1, 2, "A[x_dot, theta]"), (3, 2, "A[theta_dot, theta]"), (1, 4, "B[x_dot]"),
                      (3, 4, "B[theta_dot]")]


def _ratio(cost, oracle_cost):
    if not np.isfinite(cost):
        return float("inf")
    return float(cost / oracle_cost) if oracle_cost > 0 else float("nan")


# =====================================================================================
# experiment design
# =====================================================================================

@dataclass(frozen=True)
class DesignConfig:
    """Settings of the ``experiment_design`` scenario.

    Attributes
    ----------
    task, identifier, controller : str
        The closed loop that judges the designs (DMDc + linear MPC on the pendulum task).
    signal : str
        The excitation family (the dither of the closed-loop excitation).
    grid : dict
        Candidate option values (every combination).
    default_options : dict
        idcontrol's default for the pendulum (PRBS amplitude 3 N, hold 3), the baseline.
    n_train : int
        Data budget, samples.
    u_bound : float
        Bound on the excitation signal, N (the feedback needs the rest of the 10 N).
    noise : float
        Measurement noise on the recorded data, as a fraction of each state's range
        (3 m, 2 m/s, 0.42 rad, 2 rad/s): 0.002 is 6 mm, 4 mm/s, 0.8 mrad, 4 mrad/s.
        Without noise a linear model is recovered exactly from any full-rank data, and
        no criterion can matter.
    criterion : {"logdet", "min_eig", "pe_order"}
    features : {"auto", "dmdc", "sindyc"}
        The regression the criterion is computed on ("auto": the identifier's for
        "dmdc" and "sindyc", ``[X U]`` for any other identifier).
    design_seeds : list of int
        Seeds of the design runs (the median score counts).
    n_seeds : int
        Evaluation seeds (0 .. n_seeds-1) per candidate.
    n_steps : int
        Closed-loop steps of each evaluation.
    x0 : list or None
    seed : int
        Offset of the evaluation seeds.
    """

    task: str = "pendulum"
    identifier: str = "dmdc"
    controller: str = "mpc"
    signal: str = "prbs"
    grid: dict = field(default_factory=lambda: {"amplitude": [1.0, 2.0, 3.0, 5.0], "min_hold": [1, 2, 3, 5, 10, 20]})
    default_options: dict = field(default_factory=lambda: {"amplitude": 3.0, "min_hold": 3})
    n_train: int = 200
    u_bound: float = 5.0
    noise: float = 0.002
    criterion: str = "logdet"
    features: str = "auto"
    design_seeds: list[int] = field(default_factory=lambda: [100, 101, 102])
    n_seeds: int = 10
    n_steps: int = 250
    x0: list[float] | None = None
    seed: int = 0

    def __post_init__(self):
        from ..errors import ConfigError
        from ..learning.design import CRITERIA
        _check_names(self, task=self.task, identifier=self.identifier, controller=self.controller, signal=self.signal)
        if self.criterion not in CRITERIA:
            raise ConfigError(f"criterion: expected one of {list(CRITERIA)}, received {self.criterion!r}")
        if self.features not in ("auto", "dmdc", "sindyc"):
            raise ConfigError(f"features: expected 'auto', 'dmdc' or 'sindyc', received {self.features!r}")
        for name in ("n_train", "n_seeds", "n_steps"):
            _check_positive_int(name, getattr(self, name))
        if not self.design_seeds:
            raise ConfigError("design_seeds: expected at least one seed, received []")
        _check_signal("default_options", self.signal, self.default_options)
        from ..learning.design import candidate_grid
        try:
            grid = candidate_grid(self.signal, **self.grid)
        except IdcontrolError as exc:
            raise ConfigError(f"grid: {exc}") from None
        for cand in grid:
            _check_signal("grid", self.signal, cand.options)


DESIGN_SMOKE = {"grid": {"amplitude": [1.0, 5.0], "min_hold": [1, 10]}, "n_seeds": 3, "design_seeds": [100],
                "n_steps": 150, "n_train": 150}

DESIGN_COLUMNS = [("rank", "rank"), ("candidate", "excitation"), ("score", "score"), ("ratio_median", "ratio median"),
                  ("ratio_p75", "ratio p75"), ("ratio_max", "ratio max"), ("fails", "pole fell"), ("note", "")]


def _design_job(job):
    """One candidate's closed-loop evaluation (a process-pool job)."""
    from ..learning.design import evaluate_excitation
    cfg, cand, oracle = job
    env, plant, task = _design_plants(cfg)
    return evaluate_excitation(env, cand, cfg.n_train, cfg.identifier, cfg.controller, task,
                               range(cfg.seed, cfg.seed + cfg.n_seeds), plant=plant, oracle=oracle,
                               u_bound=cfg.u_bound, n_closed_loop=cfg.n_steps, x0=_x0(cfg))


def _design_plants(cfg):
    """(data plant with measurement noise, noise-free closed-loop plant, task)."""
    from ..control import TASKS
    from ..envs import make_env
    env = make_env("pendulum", max_steps=cfg.n_train, measurement_noise=cfg.noise * np.asarray(_STATE_SCALES))
    plant = make_env("pendulum", max_steps=max(cfg.n_steps, 1))
    return env, plant, TASKS[cfg.task]()


def run_experiment_design(argv=None):
    """Run the ``experiment_design`` scenario; returns the results document (also in results.json)."""
    import warnings
    from ..closed_loop import run_closed_loop
    from ..control import make_controller
    from ..learning.design import Candidate, candidate_grid, design_excitation
    from ..learning.plots import plot_informativity
    from ..models import identify
    args = parser("idcontrol run experiment_design", __doc__.splitlines()[0]).parse_args(argv)
    cfg = resolve_config(DesignConfig(), args, smoke_overrides=DESIGN_SMOKE)
    out = Path(args.out) if args.out else default_out("experiment_design")
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    env, plant, task = _design_plants(cfg)
    features = cfg.identifier if cfg.features == "auto" else cfg.features
    if features not in ("dmdc", "sindyc"):
        features = "dmdc"
    candidates = candidate_grid(cfg.signal, **cfg.grid)
    default = Candidate(cfg.signal, dict(cfg.default_options))
    if default not in candidates:
        candidates.append(default)
    design = design_excitation(env, candidates, cfg.n_train, criterion=cfg.criterion, features=features,
                               seeds=tuple(cfg.design_seeds), u_bound=cfg.u_bound)
    i_best, i_default = design.best_index, candidates.index(default)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        oracle = run_closed_loop(plant, make_controller(cfg.controller, identify("true", plant=plant), task), task,
                                 n_steps=cfg.n_steps, seed=cfg.seed, x0=_x0(cfg))
    jobs = [(cfg, c, oracle) for c in candidates]
    workers = args.workers or 1
    if workers > 1:
        from concurrent.futures import ProcessPoolExecutor
        with ProcessPoolExecutor(max_workers=workers) as pool:
            ratios = np.array(list(pool.map(_design_job, jobs)))
    else:
        ratios = np.array([_design_job(j) for j in jobs])
    scores = design.score
    rows = []
    for rank, i in enumerate(np.argsort(-scores), 1):
        r = ratios[i]
        note = " / ".join(n for n, j in (("designed", i_best), ("default", i_default)) if i == j)
        rows.append({"rank": rank, "candidate": candidates[i].label, "score": float(scores[i]),
                     "ratio_median": _q(r, 0.5), "ratio_p75": _q(r, 0.75),
                     "ratio_max": float(np.max(r)), "fails": f"{int(np.sum(~np.isfinite(r)))}/{len(r)}", "note": note})
    finite = np.isfinite(scores) & np.all(np.isfinite(ratios), axis=1)
    med = np.array([_q(r, 0.5) for r in ratios])
    corr = _spearman(scores, np.where(np.isfinite(med), med, np.nanmax(med[np.isfinite(med)], initial=1.0) * 10))
    summary = {}
    for name, i in (("designed", i_best), ("default", i_default)):
        r = ratios[i]
        summary[name] = {"candidate": candidates[i].label, "score": float(scores[i]),
                         "ratio_median": _q(r, 0.5), "ratio_mean": float(np.mean(r)),
                         "ratio_p75": _q(r, 0.75), "ratio_max": float(np.max(r)),
                         "fails": int(np.sum(~np.isfinite(r))), "ratios": r.tolist()}
    print(f"experiment_design: {cfg.identifier} + {cfg.controller} on task {cfg.task!r}; budget {cfg.n_train} samples "
          f"of closed-loop excitation, dither |u| <= {cfg.u_bound:g} N, measurement noise {cfg.noise:g} of each "
          f"state's range; criterion {cfg.criterion} of the {features} regression's information matrix "
          f"(median over design seeds {list(cfg.design_seeds)}); each candidate judged on {cfg.n_seeds} other seeds "
          f"by the closed-loop cost ratio to {cfg.controller} on the true model\n")
    print(table(rows, DESIGN_COLUMNS))
    d, b = summary["designed"], summary["default"]
    print(f"\ndesigned {d['candidate']}: score {fmt(d['score'])}, cost ratio median {fmt(d['ratio_median'])}, "
          f"p75 {fmt(d['ratio_p75'])}, max {fmt(d['ratio_max'])}, pole fell {d['fails']}/{cfg.n_seeds}")
    print(f"default  {b['candidate']}: score {fmt(b['score'])}, cost ratio median {fmt(b['ratio_median'])}, "
          f"p75 {fmt(b['ratio_p75'])}, max {fmt(b['ratio_max'])}, pole fell {b['fails']}/{cfg.n_seeds}")
    print(f"rank correlation (Spearman) between score and median cost ratio over the candidates: {fmt(corr)} "
          f"(negative: more informative data, cheaper closed loop)")
    _save(plot_informativity(scores, ratios, [c.label for c in candidates], designed=i_best, default=i_default,
                             criterion=cfg.criterion,
                             title=f"{cfg.identifier} + {cfg.controller}, {cfg.n_train} samples, |dither| <= "
                                   f"{cfg.u_bound:g} N"), out / "informativity.png")
    doc = {"config": dataclasses.asdict(cfg), "rows": rows, "designed": d, "default": b, "spearman": corr,
           "scores": design.scores.tolist(), "ratios": ratios.tolist(), "n_complete": int(np.sum(finite)),
           "wall_time": time.perf_counter() - t_start}
    write_json(out / "results.json", doc)
    print(f"\nresults and figures in {out}/ (wall time {doc['wall_time']:.1f} s)")
    return doc


def _q(values, q: float) -> float:
    """Quantile that is one of the values (no interpolation, so an ``inf`` -- a fallen pole -- stays ``inf``)."""
    return float(np.quantile(np.asarray(values, dtype=float), q, method="inverted_cdf"))


def _spearman(a, b) -> float:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < 3:
        return float("nan")
    ra = np.argsort(np.argsort(a[ok])).astype(float)
    rb = np.argsort(np.argsort(b[ok])).astype(float)
    return float(np.corrcoef(ra, rb)[0, 1])


# =====================================================================================
# shared checks
# =====================================================================================

def _check_names(cfg, **names):
    from ..control import CONTROLLERS, TASKS
    from ..errors import check_name
    from ..models import IDENTIFIERS
    from ..signals import SIGNALS
    valid = {"task": TASKS, "identifier": IDENTIFIERS, "controller": CONTROLLERS, "signal": SIGNALS,
             "dither_signal": SIGNALS}
    for field_name, value in names.items():
        check_name(field_name.replace("_", " "), value, valid[field_name])


def _check_signal(field_name, signal, options):
    """The options must build the signal (unknown keys and bad values named)."""
    from ..errors import ConfigError
    from ..signals import make_signal
    try:
        make_signal(signal, **options)
    except IdcontrolError as exc:
        raise ConfigError(f"{field_name}: {exc}") from None


def _check_params(field_name, changes):
    """Pendulum parameters to change must exist and be valid."""
    from ..envs import make_env
    from ..errors import ConfigError
    try:
        make_env("pendulum", **changes)
    except (IdcontrolError, ValueError) as exc:
        raise ConfigError(f"{field_name}: {exc}") from None


def _check_positive_int(name, value):
    from ..errors import ConfigError
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ConfigError(f"{name}: expected an int >= 1, received {value!r}")
