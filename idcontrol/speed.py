"""``idcontrol speed``: controller speed against the peers, measured side by side.

One run, one process, one machine.  On each task (cart and pendulum by default) with
the true model, the same weights, bounds and horizon:

* **linear MPC** -- idcontrol's ``"mpc"`` (OSQP, set up once, updated every step)
  against python-control's MPC (``control.optimal.OptimalControlProblem`` on the same
  discrete linear system, built once, ``compute_trajectory`` every step -- what
  ``create_mpc_iosystem`` calls), against the naive pattern that builds the same sparse
  QP with scipy.sparse and calls OSQP ``setup`` + ``solve`` every step, and against
  the exact solution of that QP (active-set DAQP through CasADi, the reference of the
  answers); and idcontrol's ``act`` wall time against OSQP's own time for the same
  step (the Python overhead);
* **nonlinear MPC** -- idcontrol's ``"nmpc"`` (IPOPT) against do-mpc's MPC on the same
  discrete model (``model.casadi_step()``) and horizon (do-mpc is the optional
  ``peers`` extra: ``pip install -e ".[peers]"``), and IPOPT against the
  ``solver="sqpmethod"`` option;
* **fit time** of each identification method on 500 and 5000 samples;
* **the benchmark grid** on 1 and 2 worker processes.

Every controller solves the same sequence of problems: the states of the oracle closed
loop (idcontrol's controller of that kind on the true model, from the task preset's
start), in order, so that warm starts see what they would see in closed loop.  The
controllers are interleaved state by state, so a load change on the machine hits all
of them alike.  python-control is slow (seconds a step): it solves a subset of the
states (``peer_states``, evenly spaced), each warm-started from idcontrol's plan at the
previous state shifted one step (what ``create_mpc_iosystem`` does with its own plan),
and its ratio is taken against idcontrol's times at the same states.

At every compared state the first inputs must agree within ``1e-2`` of the input range
(:data:`SAME_ANSWER_TOL`), so that speed is compared on the same answer; a failed check
is printed and makes the exit status 1.  The goals of the issue are evaluated on ratios
measured in this run, never on absolute times, and a goal that is not met says by how
much.  Step times are wall-clock (``perf_counter``) around the call; the thread's CPU
time is recorded beside it, which a busy machine does not inflate (its preemptions
show up as 4 ms steps in the wall-clock p95).

Output: the tables (Markdown) on stdout and in ``speed.md``, everything in
``speed.json`` (config, machine, load average, per-controller timings, checks, goals).
"""

from __future__ import annotations

import dataclasses
import os
import platform
import shutil
import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import ConfigError, IdcontrolError, check_name
from .scenarios.common import UsageError, _Parser, default_out, fmt, table, write_json

__all__ = ["SpeedConfig", "SpeedResult", "Timing", "SameAnswer", "FitTiming", "GridTiming", "Goal", "run_speed",
           "main", "SECTIONS", "SAME_ANSWER_TOL"]

#: the parts of a run, in order
SECTIONS = ("linear", "nmpc", "fit", "benchmark")
#: compared first inputs must agree within this fraction of the input range
SAME_ANSWER_TOL = 1e-2
#: packages whose versions the run records
_VERSIONED = ("idcontrol", "numpy", "scipy", "osqp", "casadi", "control", "do-mpc", "pysindy", "pykoopman",
              "scikit-learn", "torch", "gymnasium")


# --- configuration ---------------------------------------------------------------------------------

@dataclass(frozen=True)
class SpeedConfig:
    """What one speed run measures.

    Attributes
    ----------
    tasks : tuple of str
        Task presets (``ic.control.TASKS``); the plant follows from the name.
    sections : tuple of str
        Parts to run, a subset of :data:`SECTIONS`.
    n_states : int
        Closed-loop states per task (the oracle's first ``n_states`` steps).
    repeats : int
        Timed passes over the states of the fast controllers (after one untimed
        warm-up pass); do-mpc gets the same number of passes.
    peer_states : int
        States (evenly spaced, never the cold first one) python-control solves.
    fit_plants : tuple of str
        Plants whose data the identification methods are fitted on.
    fit_methods : tuple of str
        Identification methods timed (``ic.models.IDENTIFIERS``).
    fit_sizes : tuple of int
        Training samples; episodes of 500 samples each (one episode below 500).
    fit_repeats : int
        Fits per method and size; the median is reported.  One untimed fit on a small
        data set first takes each method's one-off imports out of the timing.
    grid : str
        The benchmark grid: ``"default"`` (``default_config()``: the benchmark itself,
        about 15 minutes for both worker counts on 2 cores), ``"smoke"``
        (``default_config(smoke=True)``, about 30 s; too small to show a parallel
        speed-up: the worker processes' start-up, imports and shut-down take about 4 s),
        ``"tiny"`` (what ``--smoke`` uses) or the path of a TOML grid.
    workers : tuple of int
        Worker counts the grid is run with (the first is the baseline).
    seed : int
        Seed of the closed loops and the training data.
    """

    tasks: tuple[str, ...] = ("cart", "pendulum")
    sections: tuple[str, ...] = SECTIONS
    n_states: int = 200
    repeats: int = 3
    peer_states: int = 12
    fit_plants: tuple[str, ...] = ("cart", "pendulum")
    fit_methods: tuple[str, ...] = ("sindyc", "dmdc", "edmdc", "mlp", "residual")
    fit_sizes: tuple[int, ...] = (500, 5000)
    fit_repeats: int = 3
    grid: str = "default"
    workers: tuple[int, ...] = (1, 2)
    seed: int = 0

    def __post_init__(self):
        from .control import TASKS
        from .envs import PLANTS
        from .models import IDENTIFIERS
        for name in ("tasks", "sections", "fit_plants", "fit_methods", "fit_sizes", "workers"):
            value = getattr(self, name)
            if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple)) or not value:
                raise ConfigError(f"SpeedConfig.{name}: expected a non-empty list, received {value!r}")
            object.__setattr__(self, name, tuple(value))
        for t in self.tasks:
            check_name("task", t, TASKS)
        for s in self.sections:
            check_name("section", s, SECTIONS)
        for p in self.fit_plants:
            check_name("plant", p, PLANTS)
        for m in self.fit_methods:
            check_name("identifier", m, [k for k in IDENTIFIERS if k != "true"])
        for name, minimum in (("n_states", 2), ("repeats", 1), ("peer_states", 1), ("fit_repeats", 1),
                              ("seed", 0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
                raise ConfigError(f"SpeedConfig.{name}: expected an int >= {minimum}, received {v!r}")
        for name, minimum in (("fit_sizes", 50), ("workers", 1)):
            for v in getattr(self, name):
                if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
                    raise ConfigError(f"SpeedConfig.{name}: expected ints >= {minimum}, received {v!r}")
        if not isinstance(self.grid, str) or not self.grid:
            raise ConfigError(f"SpeedConfig.grid: expected 'smoke', 'default', 'tiny' or a TOML path, "
                              f"received {self.grid!r}")
        if self.grid not in ("smoke", "default", "tiny") and not Path(self.grid).is_file():
            raise ConfigError(f"SpeedConfig.grid: expected 'smoke', 'default', 'tiny' or an existing TOML file, "
                              f"received {self.grid!r}")


#: what ``--smoke`` changes: every code path, a few states, a tiny grid (well under 30 s)
SMOKE = dict(n_states=6, repeats=1, peer_states=1, fit_methods=("dmdc", "sindyc"), fit_plants=("cart",),
             fit_sizes=(100, 300), fit_repeats=1, grid="tiny")


# --- results ---------------------------------------------------------------------------------------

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


# --- helpers -----------------------------------------------------------------------------------------

def _plant_of(task_name: str) -> str:
    return "cart" if task_name.startswith("cart") else "pendulum"


def _stats(x) -> tuple[float, float, float]:
    a = np.asarray(x, dtype=float) * 1e3
    return float(np.median(a)), float(np.percentile(a, 95)), float(np.max(a))


def _timing(section, task, controller, wall, cpu, *, solver=None, iters=None, build=None, fallbacks=0,
            failures=0, note="") -> Timing:
    med, p95, mx = _stats(wall)
    cmed, cp95, _ = _stats(cpu)
    return Timing(section=section, task=task, controller=controller, n=len(wall), median_ms=med, p95_ms=p95,
                  max_ms=mx, cpu_median_ms=cmed, cpu_p95_ms=cp95,
                  solver_median_ms=None if solver is None else float(np.median(solver) * 1e3),
                  iterations_median=None if iters is None else float(np.median(iters)),
                  iterations_p95=None if iters is None else float(np.percentile(iters, 95)),
                  build_s=build, fallbacks=int(fallbacks), failures=int(failures), note=note)


def _same(section, task, a, b, ua, ub, u_range) -> SameAnswer:
    du = np.abs(np.asarray(ua, dtype=float) - np.asarray(ub, dtype=float)) / u_range
    m = float(np.max(du)) if du.size else float("nan")
    return SameAnswer(section=section, task=task, a=a, b=b, n_states=len(ua), max_du=m,
                      passed=bool(np.isfinite(m) and m <= SAME_ANSWER_TOL))


def _clock():
    return time.perf_counter(), time.thread_time()


def _oracle_states(kind: str, model, task, task_name: str, n_states: int, seed: int):
    """States at which idcontrol's ``kind`` on the true model computed its inputs, in order."""
    from .closed_loop import run_closed_loop
    from .control import make_controller
    from .envs import make_env
    from .experiment import TASK_X0
    env = make_env(_plant_of(task_name))
    res = run_closed_loop(env, make_controller(kind, model, task), task, n_steps=n_states, seed=seed,
                          x0=TASK_X0.get(task_name))
    return np.array(res.x[:len(res.u)], dtype=float)


def _input_range(task) -> np.ndarray:
    r = np.asarray(task.u_max - task.u_min, dtype=float)
    return np.where(np.isfinite(r) & (r > 0), r, 1.0)


# --- the QP of the linear MPC, rebuilt outside the controller ----------------------------------------

class _SparseQP:
    """The QP that idcontrol's ``LinearMPC`` solves, rebuilt from scratch with scipy.sparse.

    The same variables (``[dx_0..dx_N, du_0..du_{N-1}, s_1..s_N / scale]``), rows and
    values as :class:`idcontrol.control.linear_mpc.LinearMPC`; built the way OSQP's own
    MPC example builds it (``kron``, ``block_diag``, ``vstack``).  Used by the naive
    rebuild-every-step pattern (the whole build is in its timing) and by the exact
    reference solve.
    """

    def __init__(self, ctrl):
        from .control.base import soft_bounded
        from .control.linear_mpc import _SLACK_SCALE
        task = ctrl.task
        self.N, self.n_x, self.n_u = task.horizon, task.n_x, task.n_u
        self.A, self.B = np.asarray(ctrl.A_s, dtype=float), np.asarray(ctrl.B_s, dtype=float)
        self.Q, self.R, self.P = np.asarray(task.Q), np.asarray(task.R), np.asarray(ctrl.P)
        self.x_s, self.u_s = np.asarray(ctrl.x_s), np.asarray(ctrl.u_s)
        self.c = np.asarray(ctrl.model.predict(ctrl.x_s, ctrl.u_s), dtype=float) - self.x_s
        self.bidx = soft_bounded(task)
        self.du_lo, self.du_hi = task.u_min - self.u_s, task.u_max - self.u_s
        self.db_lo = task.x_min[self.bidx] - self.x_s[self.bidx]
        self.db_hi = task.x_max[self.bidx] - self.x_s[self.bidx]
        self.l1, self.l2, self.scale = float(ctrl.options.slack_l1), float(ctrl.options.slack_l2), _SLACK_SCALE
        self.iu = (self.N + 1) * self.n_x

    def build(self, x):
        """``(P_upper, q, A, l, u)`` for the measured state ``x`` (CSC matrices)."""
        import scipy.sparse as sp
        N, n_x, n_u, n_b, sc = self.N, self.n_x, self.n_u, self.bidx.size, self.scale
        eye = sp.identity
        H = sp.block_diag([sp.kron(eye(N), 2 * self.Q), 2 * self.P, sp.kron(eye(N), 2 * self.R),
                           2 * self.l2 * sc ** 2 * eye(N * n_b)], format="csc")
        q = np.concatenate([np.zeros(self.iu + N * n_u), np.full(N * n_b, self.l1 * sc)])
        Z = lambda r, c: sp.csc_matrix((r, c))  # noqa: E731
        # initial state: dx_0 = x - x_s;  dynamics: A dx_k + B du_k - dx_{k+1} = -c
        Ax = sp.vstack([sp.hstack([eye(n_x), Z(n_x, N * n_x)]),
                        sp.kron(sp.eye(N, N + 1), self.A) - sp.kron(sp.eye(N, N + 1, k=1), eye(n_x))])
        Bu = sp.vstack([Z(n_x, N * n_u), sp.kron(eye(N), self.B)])
        Aeq = sp.hstack([Ax, Bu, Z((N + 1) * n_x, N * n_b)])
        beq = np.concatenate([np.asarray(x, dtype=float) - self.x_s, np.tile(-self.c, N)])
        Ain = sp.hstack([Z(N * n_u, self.iu), eye(N * n_u), Z(N * n_u, N * n_b)])
        Sel = sp.csc_matrix((np.ones(n_b), (np.arange(n_b), self.bidx)), shape=(n_b, n_x))
        Xb = sp.hstack([Z(N * n_b, n_x), sp.kron(eye(N), Sel), Z(N * n_b, N * n_u)])
        Es = sc * eye(N * n_b)
        A = sp.vstack([Aeq, Ain, sp.hstack([Xb, -Es]), sp.hstack([Xb, Es]),
                       sp.hstack([Z(N * n_b, self.iu + N * n_u), eye(N * n_b)])], format="csc")
        inf = np.full(N * n_b, np.inf)
        lo = np.concatenate([beq, np.tile(self.du_lo, N), -inf, np.tile(self.db_lo, N), np.zeros(N * n_b)])
        hi = np.concatenate([beq, np.tile(self.du_hi, N), np.tile(self.db_hi, N), inf, inf])
        return sp.triu(H, format="csc"), q, A, lo, hi

    def first_input(self, w) -> np.ndarray:
        return np.asarray(w, dtype=float)[self.iu:self.iu + self.n_u] + self.u_s


class _NaiveOSQP:
    """Build the QP and call ``OSQP().setup(...)`` + ``solve()`` from scratch every step."""

    def __init__(self, qp: _SparseQP, settings: dict):
        self.qp, self.settings = qp, dict(settings)

    def step(self, x):
        import osqp
        H, q, A, lo, hi = self.qp.build(x)
        solver = osqp.OSQP()
        solver.setup(H, q, A, lo, hi, **self.settings)
        res = solver.solve(raise_error=False)
        ok = res.info.status_val == osqp.SolverStatus.OSQP_SOLVED
        return self.qp.first_input(res.x), {"ok": bool(ok), "iterations": int(res.info.iter)}


class _ExactQP:
    """The same QP solved exactly by an active-set method (DAQP through ``casadi.conic``)."""

    def __init__(self, qp: _SparseQP):
        import casadi as ca
        import scipy.sparse as sp
        self.qp = qp
        H, q, A, lo, hi = qp.build(qp.x_s)
        H_full = H + H.T - sp.diags(H.diagonal())      # conic takes the whole Hessian, OSQP its upper triangle
        self._H, self._A = self._dm(H_full), self._dm(A)
        self.solver = ca.conic("exact_qp", "daqp", {"h": self._H.sparsity(), "a": self._A.sparsity()},
                               {"error_on_fail": False, "print_time": False})

    @staticmethod
    def _dm(M):
        import casadi as ca
        M = M.tocsc()
        M.sort_indices()
        return ca.DM(ca.Sparsity(M.shape[0], M.shape[1], M.indptr.tolist(), M.indices.tolist()), M.data)

    def step(self, x):
        _, q, _, lo, hi = self.qp.build(x)
        sol = self.solver(h=self._H, g=q, a=self._A, lba=lo, uba=hi)
        ok = bool(self.solver.stats().get("success", False))
        return self.qp.first_input(np.asarray(sol["x"]).ravel()), ok


class _PythonControlMPC:
    """python-control's optimal control problem on the same discrete linear system.

    In deviations from idcontrol's target ``(x_s, u_s)`` (as idcontrol's QP): cost
    ``sum_k dx' Q dx + du' R du`` over the horizon plus ``dx_N' P dx_N``
    (``quadratic_cost``), input bounds and the finite state bounds as linear trajectory
    constraints.  python-control has no soft constraints: the state bounds are hard,
    which gives the same solution as idcontrol's exact penalty wherever the hard
    problem is feasible (every oracle state here).  Built once; every step is one
    ``compute_trajectory`` (scipy SLSQP over the N + 1 inputs, shooting), with the
    default solver settings.
    """

    def __init__(self, ctrl, dt: float):
        import control as ct
        import control.optimal as opt
        from scipy.optimize import LinearConstraint
        from .control.base import soft_bounded
        task = ctrl.task
        n_x, n_u, N = task.n_x, task.n_u, task.horizon
        self.n_u, self.x_s, self.u_s = n_u, np.asarray(ctrl.x_s), np.asarray(ctrl.u_s)
        sys_ = ct.ss(np.asarray(ctrl.A_s), np.asarray(ctrl.B_s), np.eye(n_x), np.zeros((n_x, n_u)), dt=dt)
        cons = [LinearConstraint(np.hstack([np.zeros((n_u, n_x)), np.eye(n_u)]), task.u_min - self.u_s,
                                 task.u_max - self.u_s)]
        bidx = soft_bounded(task)
        if bidx.size:
            E = np.zeros((bidx.size, n_x + n_u))
            E[np.arange(bidx.size), bidx] = 1.0
            cons.append(LinearConstraint(E, task.x_min[bidx] - self.x_s[bidx], task.x_max[bidx] - self.x_s[bidx]))
        self.ocp = opt.OptimalControlProblem(
            sys_, np.arange(N + 1) * dt, opt.quadratic_cost(sys_, task.Q, task.R), trajectory_constraints=cons,
            terminal_cost=opt.quadratic_cost(sys_, np.asarray(ctrl.P), None))

    def step(self, x, previous_plan):
        guess = None
        if previous_plan is not None:
            p = np.asarray(previous_plan, dtype=float)
            guess = (np.vstack([p[1:], p[-1:], p[-1:]]) - self.u_s).T      # (n_u, N + 1), shifted
        res = self.ocp.compute_trajectory(np.asarray(x, dtype=float) - self.x_s, initial_guess=guess,
                                          print_summary=False)
        u0 = np.reshape(np.asarray(res.inputs, dtype=float), (self.n_u, -1))[:, 0] + self.u_s
        return u0, bool(res.success)


# --- the timed passes ----------------------------------------------------------------------------

@dataclass
class _Record:
    """What one controller did over the timed passes."""

    wall: list = dataclasses.field(default_factory=list)       # s, every timed step
    cpu: list = dataclasses.field(default_factory=list)
    infos: list = dataclasses.field(default_factory=list)      # step info of every timed step
    per_state: list = dataclasses.field(default_factory=list)  # wall times of state k over the passes
    u: list = dataclasses.field(default_factory=list)          # first inputs of the first timed pass
    first: list = dataclasses.field(default_factory=list)      # step infos of the first timed pass


def _passes(runners: dict, X, repeats: int) -> dict[str, _Record]:
    """Run every controller over the states ``X`` in order, ``repeats`` timed passes after a warm-up.

    ``runners`` maps a label to ``(reset, step)``, ``step(x) -> (u, info)``.  Each pass
    runs one controller over all the states, then the next (alternating the order from
    pass to pass), rather than interleaving them state by state: a solver that builds
    a new problem every step evicts the caches of the one that keeps its problem,
    which a controller running alone in its loop does not suffer (measured: 0.13 ms
    instead of 0.05 ms of Python overhead a step for the OSQP controller).
    """
    n = len(X)
    rec = {label: _Record(per_state=[[] for _ in range(n)], u=[None] * n, first=[None] * n) for label in runners}
    labels = list(runners)
    for rep in range(repeats + 1):               # pass 0 warms up (not timed)
        for label in (labels if rep % 2 else labels[::-1]):
            reset, step = runners[label]
            r = rec[label]
            reset()
            for k, x in enumerate(X):
                a, b = _clock()
                u, info = step(x)
                w, c = time.perf_counter() - a, time.thread_time() - b
                if rep >= 1:
                    r.wall.append(w), r.cpu.append(c), r.infos.append(info), r.per_state[k].append(w)
                if rep == 1:
                    r.u[k], r.first[k] = u, info
    return rec


def _act(ctrl):
    """``(reset, step)`` of an idcontrol controller: the step info is its ``last_info``."""
    def step(x):
        u = ctrl.act(x)
        return u, ctrl.last_info
    return ctrl.reset, step


def _no_reset():
    pass


# --- section: linear MPC -------------------------------------------------------------------------------

def _linear_section(cfg: SpeedConfig, task_name: str, log):
    from .control import TASKS, make_controller
    from .control._osqp import osqp_settings
    from .models import identify
    task = TASKS[task_name]()
    plant = _plant_of(task_name)
    model = identify("true", plant=plant)
    X = _oracle_states("mpc", model, task, task_name, cfg.n_states, cfg.seed)
    n = len(X)
    log(f"linear MPC, {task_name}: {n} oracle states")
    t0 = time.perf_counter()
    ctrl = make_controller("mpc", model, task)
    build_idc = time.perf_counter() - t0
    qp = _SparseQP(ctrl)
    naive = _NaiveOSQP(qp, osqp_settings(ctrl.options, "speed"))
    exact = _ExactQP(qp)
    from .envs import make_env
    dt = float(make_env(plant).unwrapped.dt)
    t0 = time.perf_counter()
    pc = _PythonControlMPC(ctrl, dt)
    build_pc = time.perf_counter() - t0

    rec = _passes({"idc": _act(ctrl), "naive": (_no_reset, naive.step)}, X, cfg.repeats)
    idc, nv = rec["idc"], rec["naive"]
    u_idc, plans = idc.u, [i.predicted_u for i in idc.first]
    fb = sum(i.fallback is not None for i in idc.first)
    s_idc = [i.solver_time for i in idc.infos]
    # exact reference: every state once
    w_ex, c_ex, u_ex, ex_fail = [], [], [], 0
    for x in X:
        a, b = _clock()
        ue, ok = exact.step(x)
        w_ex.append(time.perf_counter() - a), c_ex.append(time.thread_time() - b), u_ex.append(ue)
        ex_fail += not ok
    # python-control: a subset, warm-started from idcontrol's plan at the previous state
    sub = np.unique(np.linspace(1, n - 1, min(cfg.peer_states, n - 1)).round().astype(int))
    log(f"linear MPC, {task_name}: python-control on {len(sub)} states (seconds each)")
    w_pc, c_pc, u_pc, pc_fail = [], [], [], 0
    for k in sub:
        a, b = _clock()
        up, ok = pc.step(X[k], plans[k - 1])
        w_pc.append(time.perf_counter() - a), c_pc.append(time.thread_time() - b), u_pc.append(up)
        pc_fail += not ok
    idc_sub = [float(np.median(idc.per_state[k])) for k in sub]

    sec = "linear MPC"
    timings = [
        _timing(sec, task_name, "idcontrol mpc (OSQP, set up once)", idc.wall, idc.cpu, solver=s_idc,
                iters=[i.iterations for i in idc.infos], build=build_idc, fallbacks=fb),
        _timing(sec, task_name, "naive OSQP (build + setup + solve every step)", nv.wall, nv.cpu,
                iters=[i["iterations"] for i in nv.infos], failures=sum(not i["ok"] for i in nv.first),
                note="same QP and OSQP settings, built with scipy.sparse each step"),
        _timing(sec, task_name, "python-control MPC (OptimalControlProblem)", w_pc, c_pc, build=build_pc,
                failures=pc_fail, note=f"{len(sub)} of {n} states; warm-started from the shifted previous plan"),
        _timing(sec, task_name, "exact QP (DAQP active set, reference)", w_ex, c_ex, failures=ex_fail,
                note="the same QP via casadi.conic; the reference of the answers"),
    ]
    u_range = _input_range(task)
    checks = [
        _same(sec, task_name, "idcontrol mpc", "naive OSQP", u_idc, nv.u, u_range),
        _same(sec, task_name, "idcontrol mpc", "python-control", [u_idc[k] for k in sub], u_pc, u_range),
        _same(sec, task_name, "idcontrol mpc", "exact QP (DAQP)", u_idc, u_ex, u_range),
    ]
    overhead = np.asarray(idc.wall) / np.maximum(np.asarray(s_idc), 1e-12)
    extra = dict(pc_ratio=float(np.median(w_pc) / np.median(idc_sub)),
                 naive_ratio=float(np.median(nv.wall) / np.median(idc.wall)),
                 overhead_ratio=float(np.median(overhead)),
                 overhead_ms=float(np.median(np.asarray(idc.wall) - np.asarray(s_idc)) * 1e3),
                 idc_subset_median_ms=float(np.median(idc_sub) * 1e3))
    return timings, checks, extra


# --- section: nonlinear MPC ----------------------------------------------------------------------------

class _DoMPC:
    """do-mpc's MPC on the same discrete model, horizon, weights and bounds as idcontrol's NMPC.

    ``do_mpc.model.Model("discrete")`` with ``x+ = model.casadi_step()(x, u)``; stage
    cost ``(x - x_s)' Q (x - x_s) + (u - u_s)' R (u - u_s)`` (``lterm``), terminal
    cost with idcontrol's ``P`` (``mterm``), no input-change penalty (``rterm`` 0),
    input bounds, and the finite state bounds as hard bounds (do-mpc's soft
    constraints are nonlinear constraints on x_0..x_{N-1}, not idcontrol's x_1..x_N;
    hard bounds give the same solution wherever they can be met).  do-mpc's own
    defaults otherwise (IPOPT with MUMPS, its warm start from the previous solution);
    IPOPT's output is silenced.
    """

    def __init__(self, ctrl, dt: float, x0):
        import casadi as ca
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")      # do-mpc warns about its optional ONNX / OPC UA parts
            import do_mpc
        task = ctrl.task
        f = ctrl.model.casadi_step()
        m = do_mpc.model.Model("discrete", "SX")
        x = m.set_variable("_x", "x", shape=(task.n_x, 1))
        u = m.set_variable("_u", "u", shape=(task.n_u, 1))
        m.set_rhs("x", f(x, u))
        m.setup()
        mpc = do_mpc.controller.MPC(m)
        mpc.set_param(n_horizon=task.horizon, t_step=dt, store_full_solution=False,
                      nlpsol_opts={"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": 0})
        dx, du = x - ca.DM(ctrl.x_s), u - ca.DM(ctrl.u_s)
        Q, R, P = ca.DM(task.Q), ca.DM(task.R), ca.DM(np.asarray(ctrl.P))
        mpc.set_objective(lterm=ca.bilin(Q, dx, dx) + ca.bilin(R, du, du), mterm=ca.bilin(P, dx, dx))
        mpc.set_rterm(u=0.0)
        mpc.bounds["lower", "_u", "u"] = task.u_min
        mpc.bounds["upper", "_u", "u"] = task.u_max
        mpc.bounds["lower", "_x", "x"] = task.x_min
        mpc.bounds["upper", "_x", "x"] = task.x_max
        mpc.setup()
        mpc.x0 = np.asarray(x0, dtype=float).reshape(-1, 1)
        mpc.set_initial_guess()
        self.mpc = mpc

    def step(self, x):
        u = self.mpc.make_step(np.asarray(x, dtype=float).reshape(-1, 1))
        ok = bool(self.mpc.solver_stats.get("success", False))
        return np.asarray(u, dtype=float).ravel(), ok


def _dompc_available() -> str:
    """Empty if do-mpc imports, else why not."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            import do_mpc  # noqa: F401
    except ImportError as exc:
        return f"do-mpc is not installed (pip install -e \".[peers]\"): {exc}"
    return ""


def _nmpc_section(cfg: SpeedConfig, task_name: str, log):
    from .control import TASKS, make_controller
    from .envs import make_env
    from .models import identify
    task = TASKS[task_name]()
    plant = _plant_of(task_name)
    model = identify("true", plant=plant)
    X = _oracle_states("nmpc", model, task, task_name, cfg.n_states, cfg.seed)
    n = len(X)
    dt = float(make_env(plant).unwrapped.dt)
    log(f"nonlinear MPC, {task_name}: {n} oracle states")
    ctrls = {}
    for label, opts in (("idcontrol nmpc (IPOPT)", {}), ("idcontrol nmpc (sqpmethod)", {"solver": "sqpmethod"})):
        t0 = time.perf_counter()
        ctrls[label] = (make_controller("nmpc", model, task, **opts), time.perf_counter() - t0)
    missing = _dompc_available()
    dm = None
    if not missing:
        t0 = time.perf_counter()
        dm = _DoMPC(ctrls["idcontrol nmpc (IPOPT)"][0], dt, X[0])
        build_dm = time.perf_counter() - t0
    runners = {label: _act(c) for label, (c, _) in ctrls.items()}
    if dm is not None:
        runners["do-mpc"] = (_no_reset, dm.step)     # do-mpc has no reset; it warm-starts from its last solution
    rec = _passes(runners, X, cfg.repeats)
    sec = "nonlinear MPC"
    timings = [_timing(sec, task_name, label, rec[label].wall, rec[label].cpu,
                       solver=[i.solver_time for i in rec[label].infos],
                       iters=[i.iterations for i in rec[label].infos], build=ctrls[label][1],
                       fallbacks=sum(i.fallback is not None for i in rec[label].first)) for label in ctrls]
    u_range = _input_range(task)
    ipopt, sqp = rec["idcontrol nmpc (IPOPT)"], rec["idcontrol nmpc (sqpmethod)"]
    checks = [_same(sec, task_name, "idcontrol nmpc (IPOPT)", "idcontrol nmpc (sqpmethod)", ipopt.u, sqp.u,
                    u_range)]
    extra = dict(dt_ms=dt * 1e3, ipopt_p95_ms=float(np.percentile(ipopt.wall, 95) * 1e3),
                 ipopt_cpu_p95_ms=float(np.percentile(ipopt.cpu, 95) * 1e3),
                 sqp_ratio=float(np.median(ipopt.wall) / np.median(sqp.wall)),
                 sqp_p95_ms=float(np.percentile(sqp.wall, 95) * 1e3))
    if dm is not None:
        d = rec["do-mpc"]
        timings.append(_timing(sec, task_name, "do-mpc MPC (IPOPT)", d.wall, d.cpu, build=build_dm,
                               failures=sum(not ok for ok in d.first),
                               note="same discrete model and horizon; do-mpc defaults"))
        checks.append(_same(sec, task_name, "idcontrol nmpc (IPOPT)", "do-mpc", ipopt.u, d.u, u_range))
        extra["dompc_ratio"] = float(np.median(d.wall) / np.median(ipopt.wall))
        extra["dompc_sqp_ratio"] = float(np.median(d.wall) / np.median(sqp.wall))
    else:
        extra["dompc_missing"] = missing
    return timings, checks, extra


# --- section: fit times --------------------------------------------------------------------------------

def _fit_section(cfg: SpeedConfig, log):
    from .experiment import Experiment, collect_training_data
    from .models import identify
    fits = []
    for plant in cfg.fit_plants:
        task = "cart" if plant == "cart" else "pendulum"
        data = {}
        for size in sorted(set(cfg.fit_sizes) | {min(100, min(cfg.fit_sizes))}):
            episodes = max(1, size // 500)
            data[size] = (collect_training_data(Experiment(plant=plant, task=task, n_train=size,
                                                           n_episodes=episodes, seed=cfg.seed)), episodes)
        small = data[min(data)][0]
        for method in cfg.fit_methods:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                identify(method, small)          # one-off imports (pysindy, pykoopman/torch, sklearn) not timed
            for size in cfg.fit_sizes:
                trajs, episodes = data[size]
                times = []
                for _ in range(cfg.fit_repeats):
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")
                        t0 = time.perf_counter()
                        identify(method, trajs)
                        times.append(time.perf_counter() - t0)
                fits.append(FitTiming(plant=plant, method=method, n_samples=sum(t.n_steps for t in trajs),
                                      n_episodes=episodes, median_s=float(np.median(times)),
                                      min_s=float(np.min(times)), repeats=cfg.fit_repeats))
                log(f"fit {method} on {plant}, {size} samples: {np.median(times):.3g} s")
    return fits


# --- section: benchmark grid ---------------------------------------------------------------------------

def _grid_config(name: str):
    from . import benchmark as bm
    if name == "smoke":
        return bm.default_config(smoke=True)
    if name == "default":
        return bm.default_config()
    if name == "tiny":
        return bm.BenchmarkConfig(name="speed tiny grid", plants=("cart",), identifiers=("sindyc",),
                                  controllers=("lqr",), seeds=3, conditions=({"name": "nominal", "n_steps": 30,
                                                                              "n_train": 100},),
                                  evaluate=False, save_trajectories=False)
    from .config import load_config
    return load_config(Path(name), bm.BenchmarkConfig)


_GRID_CHILD = """
import json, sys, time
t0 = time.perf_counter()
from idcontrol.benchmark import run_benchmark
from idcontrol.speed import _grid_config
run = run_benchmark(_grid_config(sys.argv[1]), sys.argv[2], workers=int(sys.argv[3]), executor="process",
                    progress=False, report=False, command=sys.argv[4])
print(json.dumps({"wall_s": time.perf_counter() - t0, "n_cells": run.n_cells, "n_computed": run.n_computed,
                  "n_failed": run.n_failed}))
"""


def _grid_section(cfg: SpeedConfig, out: Path, log):
    """Each worker count in a fresh Python process, as ``idcontrol benchmark --workers N`` would run.

    In this process every heavy module is already imported by the other sections, and
    ``run_benchmark`` runs one worker in-process: the 1-worker time would leave out the
    imports that the 2-worker run pays in each worker.  A fresh process per run makes
    both pay them, as a user's command does.  The time is ``run_benchmark``'s call in
    the child (interpreter start-up excluded), with a fresh store so every cell is
    computed and no report.
    """
    import json
    import subprocess
    _grid_config(cfg.grid)                       # a bad TOML grid fails here, with its own message
    grids = []
    for w in cfg.workers:
        where = out / f"benchmark-{w}-workers"
        if where.exists():
            shutil.rmtree(where)
        log(f"benchmark grid {cfg.grid!r} on {w} worker(s), in a fresh process")
        cmd = [sys.executable, "-c", _GRID_CHILD, cfg.grid, str(where), str(w),
               f"idcontrol speed (grid {cfg.grid}, {w} workers)"]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            tail = (proc.stderr.strip().splitlines() or ["(no output)"])[-1]
            raise IdcontrolError(f"speed: the benchmark run on {w} worker(s) failed: {tail}")
        doc = json.loads(proc.stdout.strip().splitlines()[-1])
        grids.append(GridTiming(grid=cfg.grid, workers=w, wall_s=float(doc["wall_s"]), n_cells=int(doc["n_cells"]),
                                n_computed=int(doc["n_computed"])))
    return grids


# --- goals -------------------------------------------------------------------------------------------

def _goal(name, task, measured, target, at_least, detail="") -> Goal:
    if measured is None or not np.isfinite(measured) or measured <= 0:
        return Goal(name, task, None, target, at_least, None, None, detail or "not measured")
    margin = measured / target if at_least else target / measured
    return Goal(name, task, float(measured), float(target), at_least, bool(margin >= 1), float(margin), detail)


def _goals(extras: dict, grids) -> list[Goal]:
    goals = []
    for task, e in extras.get("linear", {}).items():
        goals.append(_goal("linear MPC step: python-control / idcontrol (median)", task, e["pc_ratio"], 100, True,
                           f"on the {task} states python-control solved"))
        goals.append(_goal("linear MPC step: naive OSQP rebuild / idcontrol (median)", task, e["naive_ratio"], 3,
                           True))
        goals.append(_goal("linear MPC step: idcontrol act / OSQP's own time (median per step)", task,
                           e["overhead_ratio"], 2, False, f"Python overhead {e['overhead_ms']:.3f} ms a step"))
    for task, e in extras.get("nmpc", {}).items():
        if "dompc_ratio" in e:
            goals.append(_goal("NMPC step: do-mpc / idcontrol (median)", task, e["dompc_ratio"], 3, True,
                               "idcontrol's default solver, IPOPT, as do-mpc's"))
            goals.append(_goal("NMPC step: do-mpc / idcontrol solver='sqpmethod' (median)", task,
                               e["dompc_sqp_ratio"], 3, True, "the SQP option"))
        else:
            for name in ("NMPC step: do-mpc / idcontrol (median)",
                         "NMPC step: do-mpc / idcontrol solver='sqpmethod' (median)"):
                goals.append(_goal(name, task, None, 3, True, e["dompc_missing"]))
        if _plant_of(task) == "pendulum":
            goals.append(_goal("NMPC step p95 / control period", task, e["ipopt_p95_ms"] / e["dt_ms"], 0.25, False,
                               f"IPOPT: p95 {e['ipopt_p95_ms']:.2f} ms wall ({e['ipopt_cpu_p95_ms']:.2f} ms CPU) "
                               f"against a {e['dt_ms']:.0f} ms period"))
    if len(grids) >= 2:
        base = grids[0]
        for g in grids[1:]:
            goals.append(_goal(f"benchmark grid: {base.workers} / {g.workers} workers (wall)", g.grid,
                               base.wall_s / g.wall_s, 1.7 if (base.workers, g.workers) == (1, 2) else 1.0, True,
                               f"{base.wall_s:.1f} s against {g.wall_s:.1f} s, {g.n_computed} cells"))
    return goals


# --- machine -------------------------------------------------------------------------------------

def machine_description() -> dict:
    """CPU model, cores, OS, Python and library versions of this machine."""
    from importlib import metadata

    from .benchmark import machine_info
    info = machine_info()
    versions = {}
    for pkg in _VERSIONED:
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            versions[pkg] = None
    return {"cpu": info["cpu"], "cpu_count": info["cpu_count"], "usable_cpus": info["usable_cpus"],
            "platform": info["platform"], "python": platform.python_version(), "versions": versions}


def _loadavg():
    try:
        return [float(v) for v in os.getloadavg()]
    except (AttributeError, OSError):
        return None


# --- the run -------------------------------------------------------------------------------------

def run_speed(config: SpeedConfig | None = None, out=None, *, log=None) -> SpeedResult:
    """Measure everything ``config`` asks for; write ``speed.json`` and ``speed.md`` to ``out``.

    Parameters
    ----------
    config : SpeedConfig, optional
        Default: the full run (``SpeedConfig()``).
    out : path-like, optional
        Output folder (default ``out/speed``); the benchmark runs use sub-folders.
    log : callable, optional
        Progress messages (default: stderr).

    Returns
    -------
    SpeedResult
    """
    config = config or SpeedConfig()
    out = Path(out) if out is not None else default_out("speed")
    out.mkdir(parents=True, exist_ok=True)
    log = log or (lambda msg: print(f"[speed] {msg}", file=sys.stderr, flush=True))
    t_start = time.perf_counter()
    machine = machine_description()
    load = {"start": _loadavg()}
    timings, checks, fits, grids, notes = [], [], [], [], []
    extras: dict[str, dict] = {"linear": {}, "nmpc": {}}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")          # fallbacks are counted in the tables instead
        if "linear" in config.sections:
            for t in config.tasks:
                tm, ck, ex = _linear_section(config, t, log)
                timings += tm
                checks += ck
                extras["linear"][t] = ex
        if "nmpc" in config.sections:
            for t in config.tasks:
                tm, ck, ex = _nmpc_section(config, t, log)
                timings += tm
                checks += ck
                extras["nmpc"][t] = ex
                if "dompc_missing" in ex and ex["dompc_missing"] not in notes:
                    notes.append(ex["dompc_missing"])
    load["after_controllers"] = _loadavg()
    if "fit" in config.sections:
        fits = _fit_section(config, log)
    if "benchmark" in config.sections:
        grids = _grid_section(config, out, log)
    load["end"] = _loadavg()
    machine["loadavg"] = load
    goals = _goals(extras, grids)
    result = SpeedResult(config=config, machine=machine, timings=tuple(timings), checks=tuple(checks),
                         fits=tuple(fits), grids=tuple(grids), goals=tuple(goals), notes=tuple(notes),
                         wall_time=time.perf_counter() - t_start)
    doc = result.to_dict()
    doc["ratios"] = extras
    write_json(out / "speed.json", doc)
    (out / "speed.md").write_text(result.markdown() + "\n")
    return result


# --- rendering -----------------------------------------------------------------------------------

def render_markdown(r: SpeedResult) -> str:
    m = r.machine
    v = m.get("versions", {})
    lines = [f"Machine: {m.get('cpu')}, {m.get('usable_cpus')} usable of {m.get('cpu_count')} CPUs, "
             f"{m.get('platform')}, Python {m.get('python')}; "
             + ", ".join(f"{k} {v[k]}" for k in v if v[k]) + "."]
    la = (m.get("loadavg") or {}).get("start")
    if la:
        lines.append(f"Load average at the start: {la[0]:.2f} (1 min), {la[1]:.2f} (5 min) on {m.get('cpu_count')} "
                     f"CPUs.")
    if r.timings:
        rows = []
        for t in r.timings:
            rows.append({"section": t.section, "task": t.task, "controller": t.controller, "n": t.n,
                         "med": t.median_ms, "p95": t.p95_ms, "cpu": t.cpu_median_ms,
                         "solver": t.solver_median_ms, "it": t.iterations_median, "build": t.build_s,
                         "fb": t.fallbacks + t.failures})
        lines += ["", "Per-step times (ms; wall clock unless marked CPU):", "",
                  table(rows, [("section", "section"), ("task", "task"), ("controller", "controller"),
                               ("n", "steps"), ("med", "median"), ("p95", "p95"), ("cpu", "CPU median"),
                               ("solver", "solver's own"), ("it", "iterations"), ("build", "build [s]"),
                               ("fb", "fallbacks/failures")])]
    if r.checks:
        rows = [{"task": c.task, "pair": f"{c.a} vs {c.b}", "n": c.n_states, "du": c.max_du,
                 "ok": "yes" if c.passed else "NO"} for c in r.checks]
        lines += ["", f"Same first input (max |du| / input range, must be <= {SAME_ANSWER_TOL:g}):", "",
                  table(rows, [("task", "task"), ("pair", "compared"), ("n", "states"), ("du", "max |du|/range"),
                               ("ok", "same")])]
    if r.fits:
        sizes = sorted({f.n_samples for f in r.fits})
        by = {}
        for f in r.fits:
            by.setdefault((f.plant, f.method), {})[f.n_samples] = f.median_s
        rows = [{"plant": p, "method": mth, **{f"s{s}": d.get(s) for s in sizes}} for (p, mth), d in by.items()]
        lines += ["", f"Fit time (s, median of {r.fits[0].repeats}; one-off imports excluded):", "",
                  table(rows, [("plant", "plant"), ("method", "method")] + [(f"s{s}", f"{s} samples") for s in sizes])]
    if r.grids:
        rows = [{"grid": g.grid, "workers": g.workers, "wall": g.wall_s, "cells": g.n_computed} for g in r.grids]
        lines += ["", "Benchmark grid (fresh store, no report):", "",
                  table(rows, [("grid", "grid"), ("workers", "workers"), ("wall", "wall [s]"), ("cells", "cells")])]
    if r.goals:
        rows = [{"goal": g.name, "task": g.task, "measured": g.measured,
                 "target": f"{'>=' if g.at_least else '<='} {fmt(g.target)}", "verdict": g.verdict()} for g in r.goals]
        lines += ["", "Goals (ratios from this run):", "",
                  table(rows, [("goal", "goal"), ("task", "task"), ("measured", "measured"), ("target", "target"),
                               ("verdict", "verdict")])]
    for note in r.notes:
        lines += ["", f"Note: {note}"]
    return "\n".join(lines)


# --- command line ---------------------------------------------------------------------------------

def _csv(kind, cast=str):
    def parse(text):
        try:
            values = tuple(cast(v.strip()) for v in text.split(",") if v.strip())
        except ValueError:
            raise UsageError(f"--{kind}: expected a comma-separated list, received {text!r}") from None
        if not values:
            raise UsageError(f"--{kind}: expected a comma-separated list, received {text!r}")
        return values
    return parse


def main(argv=None) -> int:
    """``idcontrol speed [options]``: returns the exit status (0; 1 if a same-answer check failed; 2 bad options)."""
    p = _Parser(prog="idcontrol speed", description="controller speed against the peers, measured side by side")
    p.add_argument("--smoke", action="store_true", help="a few states, a tiny grid: every code path in seconds")
    p.add_argument("--out", type=Path, default=None, help="output folder (default out/speed)")
    p.add_argument("--tasks", type=_csv("tasks"), default=None, help="task presets (default cart,pendulum)")
    p.add_argument("--sections", type=_csv("sections"), default=None,
                   help=f"parts to run (default all: {','.join(SECTIONS)})")
    p.add_argument("--states", type=int, default=None, help="closed-loop states per task (default 200)")
    p.add_argument("--repeats", type=int, default=None, help="timed passes over the states (default 3)")
    p.add_argument("--peer-states", type=int, default=None, help="states python-control solves (default 12)")
    p.add_argument("--fit-sizes", type=_csv("fit-sizes", int), default=None, help="training samples (default 500,5000)")
    p.add_argument("--fit-repeats", type=int, default=None, help="fits per method and size (default 3)")
    p.add_argument("--grid", default=None, help="benchmark grid: default (the default), smoke, tiny or a TOML file")
    p.add_argument("--workers", type=_csv("workers", int), default=None, help="worker counts (default 1,2)")
    try:
        args = p.parse_args(argv)
        overrides = dict(SMOKE) if args.smoke else {}
        for flag, name in (("tasks", "tasks"), ("sections", "sections"), ("states", "n_states"),
                           ("repeats", "repeats"), ("peer_states", "peer_states"), ("fit_sizes", "fit_sizes"),
                           ("fit_repeats", "fit_repeats"), ("grid", "grid"), ("workers", "workers")):
            value = getattr(args, flag)
            if value is not None:
                overrides[name] = value
        config = SpeedConfig(**overrides)
    except (UsageError, ConfigError, IdcontrolError) as exc:
        print(f"idcontrol speed: error: {exc}", file=sys.stderr)
        return 2
    result = run_speed(config, args.out)
    print(result.markdown())
    out = args.out or default_out("speed")
    print(f"\nwritten: {out / 'speed.json'}, {out / 'speed.md'} ({result.wall_time:.0f} s)")
    if not result.checks_passed:
        bad = [f"{c.task}: {c.a} vs {c.b} ({c.max_du:.3g})" for c in result.checks if not c.passed]
        print("same-answer check FAILED: " + "; ".join(bad), file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main(sys.argv[1:]))
