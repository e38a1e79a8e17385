"""How a closed-loop run is scored: :class:`ClosedLoopMetrics` and the functions that compute it.

Every controller is scored the same way, from the true plant's states and the inputs
actually applied, never from its own predictions: :func:`stage_costs` is the task's
stage cost at each step (about the reference in force there), :func:`compute_metrics`
the whole :class:`ClosedLoopMetrics` of a run, :func:`estimation_metrics` its estimation
fields, and :func:`cost_ratio` a run's cost against its oracle's.  Whether a run succeeded
is :func:`idcontrol.verdict.judge`'s to say (:attr:`ClosedLoopMetrics.success`).
"""

from __future__ import annotations

import dataclasses
from collections import Counter
from dataclasses import dataclass

import numpy as np

from .. import verdict
from ..errors import ShapeError
from ..verdict import VIOLATION_TOL

__all__ = ["ClosedLoopMetrics", "compute_metrics", "stage_costs", "estimation_metrics", "cost_ratio",
           "VIOLATION_TOL"]


@dataclass(frozen=True)
class ClosedLoopMetrics:
    """Scores of one closed-loop run, computed the same way for every controller.

    Attributes
    ----------
    cost : float
        Sum over applied steps of the task's stage cost on true states and applied inputs
        (on the true outputs, for a task on outputs).
    cost_ratio : float or None
        ``cost / oracle.cost`` when an oracle run was given; ``inf`` when this run
        terminated early and the oracle's did not (a fallen pole is not cheap).
    rmse : tuple of float
        Root-mean-square error to the reference, per state, over the run.
    settling_time : float or None
        Time after which every tracked state with a nonzero reference step stays within
        ``settle_band`` (2 %) of the step size of its reference, s; None if never.
    overshoot : float
        Largest overshoot past the reference, in % of the reference step.
    n_violations : int
        Number of time steps at which a state bound of the task is violated.
    max_violation, total_violation : float
        Largest violation (state units) and its sum over steps.
    terminated : bool
        The plant ended the episode (pole fell, cart left the track).
    effort : float
        Control effort sum_k ||u_k||^2 dt.
    solve_time_median, solve_time_p95, solve_time_max : float
        Wall time of ``controller.act`` per step, s.
    realtime_share : float
        Share of steps whose ``act`` took less than the sampling period.
    n_fallbacks, n_solver_failures, n_invalid_actions : int
        Steps where the controller used a fallback, reported a failed solve, or
        returned a non-finite input (replaced by the clipped reference input).
    success : bool
        The verdict of :func:`idcontrol.verdict.judge`: not terminated, finite cost, no
        action had to be replaced, no state bound of the task violated by more than
        ``VIOLATION_TOL`` (a cart that reaches its goal by hitting the wall -- which
        stops it for free -- has not succeeded, even if its quadratic cost is low), the
        task's own rule passed, and a fallback used in at most
        :data:`~idcontrol.verdict.FALLBACK_SHARE` (5 %) of the steps.
    n_steps : int
        Steps run.
    estimation_rmse : tuple of float or None
        With an estimator: root-mean-square error of the estimate ``x_hat_k - x_k`` per
        state over the steps an input was applied; None without one, or when the
        estimator's state is not the plant's (a latent state).
    measurement_rmse : tuple of float or None
        With an estimator: the same of the raw measurement ``y_k - C x_k`` (what the
        controller would have seen without the estimator), for comparison.
    estimate_time_median, estimate_time_max : float
        Wall time of ``estimator.update`` per step, s (0 without an estimator), apart
        from the ``solve_time_*`` of ``controller.act``.
    n_estimator_fallbacks : int
        Steps at which the estimator's own update failed and a fallback was returned.
    time_to_upright : float or None
        With a task that carries a ``success_rule`` (the swing-up): the time from which
        the pole stays upright to the end of the run, s; None if it never does (or the
        task has no rule).  ``success`` then also requires the rule to pass.
    rule_passed : bool or None
        The task's own success rule passed; None for a task without one.
    rule : str
        What that rule asks (:func:`idcontrol.verdict.describe_rule`), "" without one.
    solver : str
        The controller's solver (``controller.solver_name``: "osqp", "daqp", "ipopt",
        ...), "" where it has none.
    failed_statuses : dict
        The status of each failed solve as the solver gave it -> the number of steps
        that ended so (empty when every solve succeeded).
    """

    cost: float
    cost_ratio: float | None
    rmse: tuple
    settling_time: float | None
    overshoot: float
    n_violations: int
    max_violation: float
    total_violation: float
    terminated: bool
    effort: float
    solve_time_median: float
    solve_time_p95: float
    solve_time_max: float
    realtime_share: float
    n_fallbacks: int
    n_solver_failures: int
    n_invalid_actions: int
    success: bool
    n_steps: int
    estimation_rmse: tuple | None = None
    measurement_rmse: tuple | None = None
    estimate_time_median: float = 0.0
    estimate_time_max: float = 0.0
    n_estimator_fallbacks: int = 0
    time_to_upright: float | None = None
    rule_passed: bool | None = None
    rule: str = ""
    solver: str = ""
    failed_statuses: dict[str, int] = dataclasses.field(default_factory=dict)

    def to_dict(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(self).items()}


def stage_costs(task, x, u, x_ref=None, u_ref=None) -> np.ndarray:
    """Per-step cost ``(x_k - r_k)' Q (x_k - r_k) + (u_k - u_r,k)' R (u_k - u_r,k)``.

    Parameters
    ----------
    task : Task
    x : ndarray, shape (n, n_x)
        True states at the steps an input was applied.
    u : ndarray, shape (n, n_u)
        Applied inputs.
    x_ref : ndarray, shape (n, n_x), or None
        Reference in force at each step; None: the task's constant ``x_ref``.
    u_ref : ndarray, shape (n, n_u), or None
        Input reference at each step; None: the task's constant ``u_ref``.

    Returns
    -------
    ndarray, shape (n,)
    """
    if x_ref is None and u_ref is None:
        return np.asarray(task.stage_cost(x, u), dtype=float).reshape(len(x))
    x_ref = task.x_ref if x_ref is None else x_ref
    u_ref = task.u_ref if u_ref is None else u_ref
    dx, du = np.asarray(x, dtype=float) - x_ref, np.asarray(u, dtype=float) - u_ref
    return np.einsum("ki,ij,kj->k", dx, task.Q, dx) + np.einsum("ki,ij,kj->k", du, task.R, du)


def compute_metrics(X, U, dt, task, solve_times, infos=(), terminated=False, invalid=0,
                    settle_band: float = 0.02, x_ref=None, u_ref=None, solver: str = "",
                    states=None) -> ClosedLoopMetrics:
    """Metrics of a run from true states ``X`` (n+1, n_x) and applied inputs ``U`` (n, n_u).

    For a task on outputs ``X`` holds the true outputs and ``task`` is
    :meth:`~idcontrol.task.Task.as_state_task`; ``states`` (n+1, n_x) are then the true
    states a task's ``success_rule`` judges (default ``X``).

    ``x_ref`` (n+1, n_x) is the reference in force at each step (a reference schedule,
    a tracking task); None: the task's ``x_ref`` throughout.  ``u_ref`` (n, n_u) is the
    input reference of each step's cost; None: the task's ``u_ref``.  The settling time and the overshoot are
    those of the last reference step: from the initial state to ``x_ref`` without a
    schedule; with one, the last change of the reference, judged from its switching
    time on (the settling time still counted from t = 0).  ``infos`` are the
    controller's per-step records (``StepInfo``: their ``fallback``, ``success`` and
    ``status`` are counted), ``solver`` the name of its solver; ``success`` is
    :func:`idcontrol.verdict.judge`'s.
    """
    n = U.shape[0]
    refs = np.broadcast_to(task.x_ref, X.shape) if x_ref is None else np.asarray(x_ref, dtype=float)
    if refs.shape != X.shape:
        raise ShapeError(f"compute_metrics: x_ref: expected shape {X.shape}, received {refs.shape}")
    cost = float(np.sum(stage_costs(task, X[:n], U, None if x_ref is None else refs[:n], u_ref))) if n else 0.0
    err = X - refs
    rmse = tuple(float(v) for v in np.sqrt(np.mean(err**2, axis=0)))
    # settling and overshoot on the tracked components whose (last) reference is a real step
    changes = np.flatnonzero(np.any(refs[1:] != refs[:-1], axis=1)) + 1
    s = int(changes[-1]) if changes.size else 0
    tracked = np.ones(task.n_x, bool) if task.tracked is None else np.asarray(task.tracked, bool)
    step = refs[s] - (X[0] if s == 0 else refs[s - 1])
    comps = [i for i in range(task.n_x) if tracked[i] and abs(step[i]) > 1e-9]
    settling, overshoot = None, 0.0
    if comps:
        seg = err[s:]
        band = np.array([settle_band * abs(step[i]) for i in comps])
        inside = np.all(np.abs(seg[:, comps]) <= band, axis=1)
        outside = np.flatnonzero(~inside)
        if not terminated:
            settling = float(s * dt) if outside.size == 0 else (
                float((s + outside[-1] + 1) * dt) if outside[-1] + 1 < len(seg) else None)
        over = [np.max(seg[:, i] * np.sign(step[i])) / abs(step[i]) for i in comps]
        overshoot = float(max(0.0, 100.0 * max(over)))
    lo = np.full(task.n_x, -np.inf) if task.x_min is None else task.x_min
    hi = np.full(task.n_x, np.inf) if task.x_max is None else task.x_max
    viol = np.max(np.maximum(0.0, np.maximum(X - hi, lo - X)), axis=1)
    tol = 1e-9
    fallbacks = sum(1 for i in infos if i is not None and getattr(i, "fallback", None))
    failed = [str(getattr(i, "status", "?")) for i in infos if i is not None and not getattr(i, "success", True)]
    st = np.asarray(solve_times, dtype=float)
    # A task may state its own success rule (the swing-up's UprightRule): it judges the true states.
    rule = getattr(task, "success_rule", None)
    judged = X if states is None else np.asarray(states, dtype=float)
    rule_passed = None if rule is None else bool(rule.passed(judged, dt))
    metrics = ClosedLoopMetrics(
        cost=cost, cost_ratio=None, rmse=rmse, settling_time=settling, overshoot=overshoot,
        n_violations=int(np.sum(viol > tol)), max_violation=float(viol.max(initial=0.0)),
        total_violation=float(viol.sum()), terminated=bool(terminated),
        effort=float(np.sum(U**2) * dt),
        solve_time_median=float(np.median(st)) if st.size else 0.0,
        solve_time_p95=float(np.percentile(st, 95)) if st.size else 0.0,
        solve_time_max=float(st.max(initial=0.0)),
        realtime_share=float(np.mean(st < dt)) if st.size else 1.0,
        n_fallbacks=int(fallbacks), n_solver_failures=len(failed), n_invalid_actions=int(invalid),
        success=False, n_steps=int(n), time_to_upright=None if rule is None else rule.time_to_upright(judged, dt),
        rule_passed=rule_passed, rule=verdict.describe_rule(rule), solver=str(solver or ""),
        failed_statuses=dict(Counter(failed)))
    return dataclasses.replace(metrics, success=verdict.judge(metrics).success)


def estimation_metrics(X, Y, X_hat, estimate_times, history=(), *, C=None, comparable: bool = True) -> dict:
    """The estimation fields of :class:`ClosedLoopMetrics` from true states ``X`` (n+1, n_x),
    measurements ``Y`` (n+1, n_y) and estimates ``X_hat`` (n, n_x).

    ``C`` (n_y, n_x) is the plant's measurement map (default the identity: the plant measures
    its state); the measurement error is ``Y - X C'``.  ``comparable`` False (the estimator's
    model has a state of its own, such as N4SID's latent one): no estimation error.
    """
    n = X_hat.shape[0]
    X = np.asarray(X, dtype=float)
    Y_true = X if C is None else X @ np.asarray(C, dtype=float).T
    meas = Y[:n] - Y_true[:n]
    st = np.asarray(estimate_times, dtype=float)
    rms = (lambda e: tuple(float(v) for v in np.sqrt(np.mean(e**2, axis=0)))) if n else (lambda e: ())
    est = rms(X_hat - X[:n]) if comparable and X_hat.shape[1:] == X.shape[1:] else None
    return {"estimation_rmse": est, "measurement_rmse": rms(meas),
            "estimate_time_median": float(np.median(st)) if st.size else 0.0,
            "estimate_time_max": float(st.max(initial=0.0)),
            "n_estimator_fallbacks": int(sum(1 for i in history if getattr(i, "fallback", None)))}


def cost_ratio(result, oracle) -> float:
    """``result.cost / oracle.cost``; ``inf`` if only ``result`` terminated early (the rule of
    :func:`idcontrol.verdict.cost_ratio`).

    ``result`` and ``oracle`` are :class:`~idcontrol.closed_loop.ClosedLoopResult` runs, or
    anything else with their ``cost`` and ``terminated`` (a stored oracle's summary).
    """
    return verdict.cost_ratio(result.cost, result.terminated, oracle.cost, oracle.terminated)
