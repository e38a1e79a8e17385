"""Closed-loop runs on the true plant: :func:`run_closed_loop` and :class:`ClosedLoopResult`.

The verdict on an identified model is given here: its controller runs on the true
plant, and every controller is scored the same way from the true states and the
inputs actually applied (``ClosedLoopResult.cost``), never from its own predictions.

There is one step loop in the package, :func:`run_closed_loop`.  What the other
runners need goes in through its keyword-only hooks: a ``model_update`` (an online
learner fed every measured transition, whose new model goes to
``controller.update_model``), a ``reference`` schedule (handed to
``controller.set_reference`` when it changes; the cost is taken about the reference in
force at each step) and an ``on_step`` callback (for per-step records).

A tracking task (``task.reference``) is scored about the reference at each step: the
stage cost is ``(x_k - r_k)' Q (x_k - r_k) + (u_k - u_r,k)' R (u_k - u_r,k)`` with
``r_k = task.reference.at(k dt)`` and ``u_r,k`` the **true plant's** steady-state input
at ``r_k`` (for an idcontrol plant; the task's ``u_ref`` for another env).  The input
reference comes from the plant, not from the controller's model, so that every model is
scored about the same references (a model with a wrong mass would otherwise be
charged about its own, wrong, feed-forward).
:func:`idcontrol.learning.run_online` is this loop with those hooks.
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from .control.offset_free import is_offset_free, set_disturbance
from .control.tracking import SteadyStates
from .data import _check_box_env, _env_dt
from .envs import make_env
from .envs.registry import PLANTS
from .errors import DataError, IdcontrolError, IncompatibleError, ShapeError, as_array, check_options
from .models.true import TrueModel
from .storage import atomic_write_text, json_default

# --- conditions a real system has ---------------------------------------------------------------

@dataclass(frozen=True)
class Disturbance:
    """A process disturbance, seeded by the run's seed.

    Attributes
    ----------
    kind : {"step", "impulse", "white"}
        ``step``: ``magnitude`` from ``start`` on; ``impulse``: ``magnitude`` during the
        single step at ``start``; ``white``: Gaussian with standard deviation
        ``magnitude`` at every step from ``start`` on.
    magnitude : float or array-like
        Size, in the units of the target (N for an input, state units for a state).
    start : float
        Time at which the disturbance begins, s.
    target : {"input", "state"}
        ``input``: added to the applied input before the plant's own limits (a push on
        the cart, works on any plant); ``state``: added to the state after the step
        (idcontrol plants only).
    index : int or None
        Which input/state component; ``None`` for all.
    """

    kind: str = "step"
    magnitude: Any = 1.0
    start: float = 0.0
    target: str = "input"
    index: int | None = None

    def __post_init__(self):
        if self.kind not in ("step", "impulse", "white"):
            raise DataError(f"Disturbance.kind: expected 'step', 'impulse' or 'white', received {self.kind!r}")
        if self.target not in ("input", "state"):
            raise DataError(f"Disturbance.target: expected 'input' or 'state', received {self.target!r}")
        as_array("Disturbance.magnitude", self.magnitude)

    def value(self, k: int, dt: float, n: int, rng: np.random.Generator) -> np.ndarray:
        t = k * dt
        mag = np.broadcast_to(np.asarray(self.magnitude, dtype=float), (n,)).copy()
        if self.index is not None:
            mask = np.zeros(n)
            mask[self.index] = 1.0
            mag = mag * mask
        if self.kind == "white":
            return mag * rng.standard_normal(n) if t >= self.start - 1e-12 else np.zeros(n)
        if self.kind == "impulse":
            return mag if abs(t - self.start) < dt / 2 else np.zeros(n)
        return mag if t >= self.start - 1e-12 else np.zeros(n)


class ParameterChange(gym.Wrapper):
    """An idcontrol plant whose parameters change at step ``at_step`` of every episode.

    The transition from step ``at_step`` to ``at_step + 1`` is the first made with the
    new parameters; :meth:`reset` restores the original ones.

    Parameters
    ----------
    env : idcontrol plant (``make_env``)
    at_step : int
        Step index of the change (``t = at_step * dt``).
    changes : dict
        Parameter name -> new value, e.g. ``{"masspole": 0.2, "length": 1.5}``.
    """

    def __init__(self, env, at_step: int, changes: dict):
        super().__init__(env)
        plant = env.unwrapped
        if not hasattr(plant, "params") or not dataclasses.is_dataclass(plant.params):
            raise DataError(f"ParameterChange: expected an idcontrol plant (make_env) with a params dataclass, "
                            f"received {type(plant).__name__}")
        if isinstance(at_step, bool) or not isinstance(at_step, (int, np.integer)) or at_step < 0:
            raise DataError(f"ParameterChange: at_step: expected an int >= 0, received {at_step!r}")
        check_options("ParameterChange", changes, [f.name for f in dataclasses.fields(plant.params)])
        self.at_step = int(at_step)
        self.before = plant.params
        self.after = dataclasses.replace(plant.params, **changes)   # validated by the params class
        self.changes = dict(changes)
        self._k = 0

    @property
    def dt(self) -> float:
        return float(self.env.unwrapped.dt)

    def reset(self, **kwargs):
        self.env.unwrapped.params = self.before
        self._k = 0
        return self.env.reset(**kwargs)

    def step(self, action):
        if self._k == self.at_step:
            self.env.unwrapped.params = self.after
        self._k += 1
        return self.env.step(action)


@dataclass(frozen=True)
class ReferenceSchedule:
    """A piecewise-constant reference: ``refs[i]`` from ``times[i]`` (s) on.

    Passed to :func:`run_closed_loop` as ``reference=``: the controller is given the new
    reference (``set_reference``) at each switch, and the cost is taken about the
    reference in force at each step.

    Attributes
    ----------
    times : tuple of float
        Switching times, s, increasing, ``times[0] == 0``.
    refs : tuple of tuple
        One reference state per switching time.
    """

    times: tuple
    refs: tuple

    def __post_init__(self):
        times = tuple(float(t) for t in self.times)
        refs = tuple(tuple(float(v) for v in r) for r in self.refs)
        if not times or times[0] != 0.0 or any(b <= a for a, b in zip(times, times[1:])):
            raise DataError(f"ReferenceSchedule.times: expected increasing times starting at 0, received {times}")
        if len(refs) != len(times) or len({len(r) for r in refs}) != 1:
            raise ShapeError(f"ReferenceSchedule.refs: expected {len(times)} references of one length, "
                             f"received {len(refs)} of lengths {sorted({len(r) for r in refs})}")
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "refs", refs)

    @classmethod
    def shuttle(cls, x_a, x_b, period: float, t_end: float) -> "ReferenceSchedule":
        """Alternate between ``x_a`` and ``x_b`` every ``period`` seconds until ``t_end``."""
        n = max(1, int(np.ceil(t_end / period)))
        return cls(times=tuple(i * period for i in range(n)), refs=tuple(x_a if i % 2 == 0 else x_b for i in range(n)))

    def at(self, t: float) -> np.ndarray:
        """The reference in force at time ``t`` (s), shape (n_x,)."""
        i = int(np.searchsorted(self.times, t + 1e-9, side="right")) - 1
        return np.array(self.refs[max(i, 0)])


# --- results -----------------------------------------------------------------------------------------

@dataclass(frozen=True)
class ClosedLoopMetrics:
    """Scores of one closed-loop run, computed the same way for every controller.

    Attributes
    ----------
    cost : float
        Sum over applied steps of the task's stage cost on true states and applied inputs.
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
        Not terminated, finite cost, no action had to be replaced, and no state bound
        of the task violated by more than ``VIOLATION_TOL`` (a cart that reaches its
        goal by hitting the wall -- which stops it for free -- has not succeeded, even
        if its quadratic cost is low).
    n_steps : int
        Steps run.
    estimation_rmse : tuple of float or None
        With an estimator: root-mean-square error of the estimate ``x_hat_k - x_k`` per
        state over the steps an input was applied; None without one.
    measurement_rmse : tuple of float or None
        With an estimator: the same of the raw measurement ``y_k - x_k`` (what the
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

    def to_dict(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(self).items()}


@dataclass(frozen=True, eq=False)
class ClosedLoopResult:
    """One closed-loop run on the true plant.

    Attributes
    ----------
    x : ndarray, shape (n + 1, n_x)
        True states (row 0 initial).
    y : ndarray, shape (n + 1, n_x)
        What the controller saw (measurement noise added).
    u : ndarray, shape (n, n_u)
        Inputs applied (after the controller's own saturation).
    dt : float
    x_ref, u_ref : ndarray
    cost : float
        See :class:`ClosedLoopMetrics`.
    terminated : bool
    constraint_violations : int
        Number of steps that violated a state bound.
    solve_times : ndarray, shape (n,)
        Wall time of each ``act`` call, s.
    step_info : tuple
        The controller's per-step info (``controller.last_info``), where it has one.
    metrics : ClosedLoopMetrics
    x_min, x_max, u_min, u_max : ndarray or None
        The task's bounds (for figures).
    labels : dict
        Controller, model, plant names and run options.
    references : ndarray, shape (n + 1, n_x), or None
        With a ``reference`` schedule: the reference in force at every step (the last
        row repeats the last step's); on a tracking task (``task.reference``, no
        schedule): ``task.reference.at(k dt)``, k = 0..n.  The cost and metrics are
        taken about it.  None for a run about the task's constant ``x_ref``.
    u_references : ndarray, shape (n, n_u), or None
        On a tracking task: the input reference of each step's stage cost, the true
        plant's steady-state input at ``references[k]`` (the task's ``u_ref`` for an env
        that is not an idcontrol plant).  None otherwise (the cost uses ``u_ref``).
    update_times : ndarray, shape (n,), or None
        With a ``model_update``: wall time of each step's model update (the learner's
        ``update`` plus the controller's ``update_model``), s, apart from
        ``solve_times``.  None without one.
    updated : ndarray of bool, shape (n,), or None
        With a ``model_update``: the steps after which the controller was given (and
        accepted) a new model.  None without one.
    x_hat : ndarray, shape (n, n_x), or None
        With an ``estimator``: ``x_hat[k]``, the estimate of ``x[k]`` the controller
        acted on at step k (from the measurements ``y[0] ... y[k]``).  None without one.
    estimate_times : ndarray, shape (n,), or None
        With an ``estimator``: wall time of each ``estimator.update``, s, apart from
        ``solve_times``.  None without one.
    """

    x: np.ndarray
    y: np.ndarray
    u: np.ndarray
    dt: float
    x_ref: np.ndarray
    u_ref: np.ndarray
    cost: float
    terminated: bool
    constraint_violations: int
    solve_times: np.ndarray
    metrics: ClosedLoopMetrics
    step_info: tuple = ()
    x_min: np.ndarray | None = None
    x_max: np.ndarray | None = None
    u_min: np.ndarray | None = None
    u_max: np.ndarray | None = None
    state_names: tuple = ()
    input_names: tuple = ()
    labels: dict = field(default_factory=dict)
    references: np.ndarray | None = None
    update_times: np.ndarray | None = None
    updated: np.ndarray | None = None
    x_hat: np.ndarray | None = None
    estimate_times: np.ndarray | None = None
    u_references: np.ndarray | None = None

    @property
    def t(self) -> np.ndarray:
        return np.arange(self.x.shape[0]) * self.dt

    @property
    def n_steps(self) -> int:
        return self.u.shape[0]

    def with_oracle(self, oracle: "ClosedLoopResult") -> "ClosedLoopResult":
        """The same result with ``metrics.cost_ratio`` against ``oracle``."""
        ratio = cost_ratio(self, oracle)
        return dataclasses.replace(self, metrics=dataclasses.replace(self.metrics, cost_ratio=ratio))

    def summary(self) -> str:
        m = self.metrics
        ratio = "" if m.cost_ratio is None else f", cost ratio {m.cost_ratio:.4f}"
        settle = "never" if m.settling_time is None else f"{m.settling_time:.2f} s"
        return (f"{self.labels.get('controller', '?')} on {self.labels.get('model', '?')}: cost {m.cost:.4g}{ratio}, "
                f"settling {settle}, violations {m.n_violations}, terminated {m.terminated}, "
                f"solve p50/p95 {1e3 * m.solve_time_median:.2f}/{1e3 * m.solve_time_p95:.2f} ms")

    # --- files --------------------------------------------------------------------------------------
    def save(self, path) -> tuple[Path, Path]:
        """Write ``<path>.json`` (metrics, labels) and ``<path>.npz`` (trajectories)."""
        path = Path(path)
        stem = path.with_suffix("") if path.suffix in (".json", ".npz") else path
        arrays = {k: getattr(self, k) for k in ("x", "y", "u", "x_ref", "u_ref", "solve_times")}
        for k in _OPTIONAL_ARRAYS:
            if getattr(self, k) is not None:
                arrays[k] = getattr(self, k)
        npz = stem.with_suffix(".npz")
        tmp = npz.with_name(npz.name + ".tmp.npz")
        np.savez(tmp, **arrays)
        tmp.replace(npz)
        doc = {"dt": self.dt, "cost": self.cost, "terminated": self.terminated,
               "constraint_violations": self.constraint_violations, "metrics": self.metrics.to_dict(),
               "state_names": list(self.state_names), "input_names": list(self.input_names),
               "labels": self.labels}
        js = stem.with_suffix(".json")
        atomic_write_text(js, json.dumps(doc, indent=2, default=json_default))
        return js, npz

    @classmethod
    def load(cls, path) -> "ClosedLoopResult":
        path = Path(path)
        stem = path.with_suffix("") if path.suffix in (".json", ".npz") else path
        doc = json.loads(stem.with_suffix(".json").read_text())
        m = doc["metrics"]
        m["rmse"] = tuple(m["rmse"])
        for key in ("estimation_rmse", "measurement_rmse"):
            if m.get(key) is not None:
                m[key] = tuple(m[key])
        with np.load(stem.with_suffix(".npz")) as f:
            arrays = {k: f[k] for k in f.files}
        return cls(dt=doc["dt"], cost=doc["cost"], terminated=doc["terminated"],
                   constraint_violations=doc["constraint_violations"], metrics=ClosedLoopMetrics(**m),
                   state_names=tuple(doc["state_names"]), input_names=tuple(doc["input_names"]),
                   labels=doc["labels"], **{k: arrays.get(k) for k in
                                            ("x", "y", "u", "x_ref", "u_ref", "solve_times", *_OPTIONAL_ARRAYS)})


#: arrays of a ClosedLoopResult that may be None (not written then; None when read back from a file without them)
_OPTIONAL_ARRAYS = ("x_min", "x_max", "u_min", "u_max", "references", "update_times", "updated", "x_hat",
                    "estimate_times", "u_references")


def cost_ratio(result: ClosedLoopResult, oracle: ClosedLoopResult) -> float:
    """``result.cost / oracle.cost``; ``inf`` if only ``result`` terminated early."""
    if result.terminated and not oracle.terminated:
        return float("inf")
    if oracle.cost <= 0:
        return 1.0 if result.cost <= 0 else float("inf")
    return float(result.cost / oracle.cost)


# --- the run --------------------------------------------------------------------------------------------

#: a state-bound violation up to this size (state units) still counts as success: soft-constrained
#: QPs are solved to ~1e-4 and the bounds themselves carry margins
VIOLATION_TOL = 1e-3

_RUN_OPTIONS = {"x0", "reset_options", "measurement_noise", "disturbance", "plant_params", "oracle", "settle_band",
                "labels"}


def run_closed_loop(env, controller, task, n_steps: int = 300, seed: int | None = 0, *, model_update=None,
                    reference=None, on_step=None, estimator=None, **options) -> ClosedLoopResult:
    """Run ``controller`` on the true plant ``env`` and score it with ``task``.

    Each step: the measurement ``y_k`` (the plant's observation plus any measurement
    noise) goes to ``controller.act``, whose input ``u_k`` is applied (plus any input
    disturbance) for one sampling period; the plant's true state is recorded and
    scored.  With a ``model_update``, the transition ``(y_k, u_k, y_{k+1})`` then goes
    to the learner and, when its model changed, the new model to the controller.
    With an ``estimator``, the controller acts on the estimate
    ``x_hat_k = estimator.update(C y_k, u_{k-1})`` instead of ``y_k``.

    Parameters
    ----------
    env : gymnasium.Env
        The true plant: an idcontrol plant or any env with Box spaces (its observation
        taken as the state).
    controller : object with ``reset()`` and ``act(x) -> u``
    task : Task
        Reference, weights and bounds the run is scored with.
    n_steps : int
        Inputs to apply; fewer if the plant terminates.
    seed : int or None
        Seeds the plant's reset, measurement noise and disturbances.
    model_update : object with ``update(x, u, x_next) -> bool`` and ``model``, optional
        An online learner (:class:`~idcontrol.learning.RecursiveDMDc`,
        :class:`~idcontrol.learning.SlidingWindowSINDYc`,
        :class:`~idcontrol.learning.KnownModels`): fed every measured transition after
        the plant's step; when ``update`` returns True, ``controller.update_model(
        model_update.model)`` is called (the controller must have it).  The wall time of
        both together is ``update_times``, apart from ``solve_times``.
    reference : ReferenceSchedule, optional
        A piecewise-constant reference (anything with ``at(t) -> x_ref``):
        ``controller.set_reference(x_ref)`` is called at step 0 and whenever it changes
        (the controller must have it), and the cost, RMSE, settling time and overshoot
        are taken about the reference in force at each step (``references``) instead
        of ``task.x_ref``.  ``u_ref`` stays the task's.  Without a schedule, a tracking
        task (``task.reference``) is scored about ``task.reference.at(k dt)`` and the
        true plant's steady-state input there (``u_references``; see the module
        docstring); the controller sees the reference itself, over its horizon.
    on_step : callable, optional
        ``on_step(k, controller)``, called after ``controller.reset()`` with ``k = 0``
        and after each step (model update included) with the number of steps done,
        for per-step records such as the controller's current model; not timed.
    estimator : Estimator, optional
        A state estimator (:func:`idcontrol.make_estimator`) for a model of the plant's
        sizes and sampling period.  It is reset at the first measurement (prior mean
        ``C^+ C y_0``, its default prior covariance), is given ``C y_k`` (its
        measurement matrix applied to the noisy measurement) and the input applied
        since the last step, and the controller acts on its estimate.  The result
        holds the estimates (``x_hat``) and their wall times (``estimate_times``,
        apart from ``solve_times``); the metrics, the estimation error
        (``estimation_rmse``, with ``measurement_rmse`` for comparison).

    Other Parameters
    ----------------
    x0 : array-like
        Initial state (idcontrol plants).
    reset_options : dict
        Passed to ``env.reset(options=...)`` (other Gymnasium envs).
    measurement_noise : float or array-like
        Standard deviation of Gaussian noise on what the controller sees (true
        states are scored).
    disturbance : Disturbance or list of Disturbance
    plant_params : dict
        Run on a copy of the idcontrol plant with these parameters changed (model
        mismatch: e.g. ``{"masspole": 0.13}``).
    oracle : ClosedLoopResult
        A run of the same controller kind on the true model: fills ``metrics.cost_ratio``.
    settle_band : float
        Relative band for the settling time (default 0.02).
    labels : dict
        Names recorded with the result (controller, model, plant, ...).

    Returns
    -------
    ClosedLoopResult
    """
    check_options("run_closed_loop", options, _RUN_OPTIONS)
    if isinstance(n_steps, bool) or not isinstance(n_steps, (int, np.integer)) or n_steps < 1:
        raise DataError(f"run_closed_loop: n_steps: expected an int >= 1, received {n_steps!r}")
    _check_hooks(controller, task, model_update, reference, on_step)
    _check_box_env(env)
    env = _with_params(env, options.get("plant_params"))
    dt = _env_dt(env, None)
    if estimator is not None:
        _check_estimator(estimator, controller, env, dt)
    offset_free = is_offset_free(controller)
    if offset_free and (estimator is None or getattr(estimator, "disturbance_model", None) != "input"):
        got = "no estimator" if estimator is None else \
            f"an estimator with disturbance={getattr(estimator, 'disturbance_model', None)!r}"
        raise IncompatibleError("run_closed_loop: an offset-free controller needs an estimator of its input "
                                "disturbance; expected estimator=ic.make_estimator(..., disturbance='input'), "
                                f"received {got}")
    unwrapped = getattr(env, "unwrapped", env)
    n_x = int(np.prod(env.observation_space.shape))
    n_u = int(np.prod(env.action_space.shape))
    if (task.n_x, task.n_u) != (n_x, n_u):
        raise DataError(f"run_closed_loop: task has n_x={task.n_x}, n_u={task.n_u}; the plant has n_x={n_x}, n_u={n_u}")
    rng = np.random.default_rng([0 if seed is None else seed, 7])
    noise = np.broadcast_to(as_array("measurement_noise", options.get("measurement_noise", 0.0)), (n_x,))
    noisy = bool(np.any(noise > 0))
    dists = options.get("disturbance") or []
    dists = [dists] if isinstance(dists, Disturbance) else list(dists)
    if any(d.target == "state" for d in dists) and not hasattr(unwrapped, "state"):
        raise DataError("run_closed_loop: a state disturbance needs an idcontrol plant (with a settable state)")
    x0 = options.get("x0")
    reset_opts = dict(options.get("reset_options") or {})
    if x0 is not None:
        reset_opts["state"] = as_array("x0", x0, shape=(n_x,))
    obs, info = env.reset(seed=seed, options=reset_opts or None)
    u_low, u_high = env.action_space.low.astype(float), env.action_space.high.astype(float)
    u_ref_safe = np.clip(task.u_ref, u_low, u_high)

    def true_state(obs, info):
        if isinstance(info, dict) and "state" in info:
            return np.asarray(info["state"], dtype=float).ravel()
        return np.asarray(obs, dtype=float).ravel()

    def measure(obs):
        y = np.asarray(obs, dtype=float).ravel()
        return y + noise * rng.standard_normal(n_x) if noisy else y

    xs, ys, us, times, infos = [true_state(obs, info)], [], [], [], []
    refs, update_times, updated = [], [], []
    x_hats, estimate_times = [], []
    invalid = 0
    terminated = False
    controller.reset()
    if on_step is not None:
        on_step(0, controller)
    y = measure(obs)
    if estimator is not None:
        C_est = np.asarray(estimator.C, dtype=float)
        estimator.reset(np.linalg.pinv(C_est) @ (C_est @ y))
    x_ref = None
    for k in range(n_steps):
        if reference is not None:
            r = np.asarray(reference.at(k * dt), dtype=float)
            if x_ref is None or not np.array_equal(r, x_ref):
                controller.set_reference(r)
            x_ref = r
            refs.append(r)
        ys.append(y)
        x_seen = y
        if estimator is not None:
            t0 = time.perf_counter()
            x_seen = np.asarray(estimator.update(C_est @ y, us[-1] if us else None), dtype=float)
            estimate_times.append(time.perf_counter() - t0)
            x_hats.append(x_seen)
        t0 = time.perf_counter()
        if offset_free:                 # the target calculation for the estimated disturbance is the controller's work
            set_disturbance(controller, estimator.disturbance)
        u = controller.act(x_seen)
        times.append(time.perf_counter() - t0)
        u = np.asarray(u, dtype=float).reshape(-1)
        if u.shape != (n_u,) or not np.all(np.isfinite(u)):
            invalid += 1
            u = u_ref_safe.copy()
        infos.append(getattr(controller, "last_info", None))
        us.append(u)
        u_plant = u.copy()
        for d in dists:
            if d.target == "input":
                u_plant = u_plant + d.value(k, dt, n_u, rng)
        obs, _, terminated, truncated, info = env.step(u_plant.astype(env.action_space.dtype))
        state_d = [d.value(k, dt, n_x, rng) for d in dists if d.target == "state"]
        if state_d:
            unwrapped.state = unwrapped.state + np.sum(state_d, axis=0)
            obs = unwrapped._observe()
            info = {**info, "state": unwrapped.state.copy()}
        xs.append(true_state(obs, info))
        done = terminated or truncated or k + 1 == n_steps
        # the last measurement is recorded without noise: the controller never sees it
        y_next = np.asarray(obs, dtype=float).ravel() if done else measure(obs)
        if model_update is not None:
            t0 = time.perf_counter()
            changed = bool(model_update.update(y, u, y_next)) and bool(controller.update_model(model_update.model))
            update_times.append(time.perf_counter() - t0)
            updated.append(changed)
        if on_step is not None:
            on_step(k + 1, controller)
        y = y_next
        if terminated or truncated:
            break
    ys.append(y)
    X, Y, U = np.array(xs), np.array(ys), np.array(us)
    R = None if reference is None else np.array(refs + refs[-1:])
    U_ref = None
    if reference is None and task.reference is not None:
        R = np.asarray(task.reference.at(dt * np.arange(X.shape[0])), dtype=float)
        U_ref = _plant_steady_inputs(unwrapped, task, R[:U.shape[0]])
    labels = {"controller": getattr(controller, "name", type(controller).__name__),
              "model": getattr(getattr(controller, "model", None), "name", "?"),
              "plant": getattr(unwrapped, "plant_name", getattr(getattr(env, "spec", None), "id", "?")),
              "seed": seed, **({} if estimator is None else {"estimator": getattr(estimator, "name", "?")}),
              **dict(options.get("labels") or {})}
    metrics = compute_metrics(X, U, dt, task, np.array(times), infos, terminated, invalid,
                              settle_band=float(options.get("settle_band", 0.02)), x_ref=R, u_ref=U_ref)
    X_hat = None
    if estimator is not None:
        X_hat = np.array(x_hats).reshape(len(x_hats), n_x)
        metrics = dataclasses.replace(metrics, **estimation_metrics(X, Y, X_hat, np.array(estimate_times),
                                                                    estimator.history))
    result = ClosedLoopResult(x=X, y=Y, u=U, dt=dt, x_ref=task.x_ref, u_ref=task.u_ref, cost=metrics.cost,
                              terminated=bool(terminated), constraint_violations=metrics.n_violations,
                              solve_times=np.array(times), metrics=metrics, step_info=tuple(infos),
                              x_min=task.x_min, x_max=task.x_max, u_min=task.u_min, u_max=task.u_max,
                              state_names=tuple(getattr(unwrapped, "state_names", ())) or tuple(
                                  f"x{i}" for i in range(n_x)),
                              input_names=tuple(getattr(unwrapped, "input_names", ())) or tuple(
                                  f"u{i}" for i in range(n_u)),
                              labels=labels, references=R,
                              update_times=None if model_update is None else np.array(update_times),
                              updated=None if model_update is None else np.array(updated, dtype=bool),
                              x_hat=X_hat, estimate_times=None if estimator is None else np.array(estimate_times),
                              u_references=U_ref)
    if options.get("oracle") is not None:
        result = result.with_oracle(options["oracle"])
    return result


def _check_hooks(controller, task, model_update, reference, on_step):
    """The hooks of :func:`run_closed_loop` and what each needs of the controller."""
    name = type(controller).__name__
    if model_update is not None:
        if not (callable(getattr(model_update, "update", None)) and hasattr(model_update, "model")):
            raise DataError(f"run_closed_loop: model_update: expected an object with update(x, u, x_next) -> bool "
                            f"and .model (e.g. idcontrol.learning.RecursiveDMDc), received "
                            f"{type(model_update).__name__}")
        if not callable(getattr(controller, "update_model", None)):
            raise DataError(f"run_closed_loop: model_update needs a controller with update_model(model), received "
                            f"{name} (use an idcontrol controller, e.g. make_controller('mpc', ...) or "
                            f"make_controller('nmpc', ..., parametric=True))")
    if reference is not None:
        if not callable(getattr(reference, "at", None)):
            raise DataError(f"run_closed_loop: reference: expected a ReferenceSchedule (an object with "
                            f"at(t) -> x_ref), received {type(reference).__name__}")
        shape = np.shape(reference.at(0.0))
        if shape != (task.n_x,):
            raise ShapeError(f"run_closed_loop: reference: expected references of shape ({task.n_x},), "
                             f"received {shape}")
        if not callable(getattr(controller, "set_reference", None)):
            raise DataError(f"run_closed_loop: a reference schedule needs a controller with set_reference(x_ref), "
                            f"received {name}")
    if on_step is not None and not callable(on_step):
        raise DataError(f"run_closed_loop: on_step: expected a callable on_step(k, controller), received "
                        f"{type(on_step).__name__}")


def _check_estimator(estimator, controller, env, dt):
    """What :func:`run_closed_loop` needs of an ``estimator``: the plant's sizes, its signals and its dt."""
    if not (callable(getattr(estimator, "update", None)) and callable(getattr(estimator, "reset", None))
            and hasattr(estimator, "C")):
        raise DataError(f"run_closed_loop: estimator: expected an idcontrol estimator (make_estimator) with "
                        f"reset(x0), update(y, u) and C, received {type(estimator).__name__}")
    unwrapped = getattr(env, "unwrapped", env)
    plant = getattr(unwrapped, "plant_name", getattr(getattr(env, "spec", None), "id", type(unwrapped).__name__))
    n_obs = int(np.prod(env.observation_space.shape))
    n_u = int(np.prod(env.action_space.shape))
    est = f"the estimator's model {getattr(estimator.model, 'name', '?')!r}"
    if estimator.n_x != n_obs:
        raise IncompatibleError(
            f"run_closed_loop: estimator: the plant {plant!r} gives {n_obs} measured signals (its observation) but "
            f"{est} has n_x={estimator.n_x}; expected an estimator on a model of the plant's observation (an "
            f"estimator measures y = C x of its model's state, so the plant must give that state)")
    if estimator.n_u != n_u:
        raise IncompatibleError(f"run_closed_loop: estimator: the plant {plant!r} has n_u={n_u} inputs but {est} "
                                f"has n_u={estimator.n_u}")
    model = getattr(controller, "model", None)
    if model is not None and getattr(model, "n_x", estimator.n_x) != estimator.n_x:
        raise IncompatibleError(f"run_closed_loop: estimator: {est} has n_x={estimator.n_x} but the controller's "
                                f"model {getattr(model, 'name', '?')!r} has n_x={model.n_x}; expected the same state")
    if not np.isclose(float(estimator.dt), dt, rtol=1e-9, atol=0.0):
        raise IncompatibleError(f"run_closed_loop: estimator: {est} steps dt={estimator.dt:g} s but the plant "
                                f"{plant!r} is sampled every {dt:g} s; expected the same sampling period")


def estimation_metrics(X, Y, X_hat, estimate_times, history=()) -> dict:
    """The estimation fields of :class:`ClosedLoopMetrics` from true states ``X`` (n+1, n_x),
    measurements ``Y`` (n+1, n_x) and estimates ``X_hat`` (n, n_x)."""
    n = X_hat.shape[0]
    err = X_hat - X[:n]
    meas = Y[:n] - X[:n]
    st = np.asarray(estimate_times, dtype=float)
    rms = (lambda e: tuple(float(v) for v in np.sqrt(np.mean(e**2, axis=0)))) if n else (lambda e: ())
    return {"estimation_rmse": rms(err), "measurement_rmse": rms(meas),
            "estimate_time_median": float(np.median(st)) if st.size else 0.0,
            "estimate_time_max": float(st.max(initial=0.0)),
            "n_estimator_fallbacks": int(sum(1 for i in history if getattr(i, "fallback", None)))}


def _plant_steady_inputs(plant, task, refs: np.ndarray) -> np.ndarray:
    """The true plant's steady-state input at each reference point (n, n_u); ``task.u_ref`` repeated
    for an env that is not an idcontrol plant."""
    name = getattr(plant, "plant_name", None)
    if name not in PLANTS or not hasattr(plant, "params"):
        return np.tile(task.u_ref, (refs.shape[0], 1))
    return SteadyStates(TrueModel(name, plant.params), task, where="run_closed_loop: the plant")(refs)[1]


def _with_params(env, plant_params):
    if not plant_params:
        return env
    unwrapped = getattr(env, "unwrapped", env)
    if not hasattr(unwrapped, "params"):
        raise DataError("run_closed_loop: plant_params needs an idcontrol plant (make_env); for another "
                        "gymnasium env, build it with the parameters you want")
    params = {**dataclasses.asdict(unwrapped.params), **dict(plant_params)}
    return make_env(unwrapped.plant_name, process_noise=unwrapped.process_noise,
                    measurement_noise=unwrapped.measurement_noise, noise_seed=unwrapped.noise_seed, **params)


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
                    settle_band: float = 0.02, x_ref=None, u_ref=None) -> ClosedLoopMetrics:
    """Metrics of a run from true states ``X`` (n+1, n_x) and applied inputs ``U`` (n, n_u).

    ``x_ref`` (n+1, n_x) is the reference in force at each step (a reference schedule,
    a tracking task); None: the task's ``x_ref`` throughout.  ``u_ref`` (n, n_u) is the
    input reference of each step's cost; None: the task's ``u_ref``.  The settling time and the overshoot are
    those of the last reference step: from the initial state to ``x_ref`` without a
    schedule; with one, the last change of the reference, judged from its switching
    time on (the settling time still counted from t = 0).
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
    failures = sum(1 for i in infos if i is not None and not getattr(i, "success", True))
    st = np.asarray(solve_times, dtype=float)
    # A task may state its own success rule (the swing-up's UprightRule): it judges the true states.
    rule = getattr(task, "success_rule", None)
    rule_passed = True if rule is None else bool(rule.passed(X, dt))
    return ClosedLoopMetrics(
        cost=cost, cost_ratio=None, rmse=rmse, settling_time=settling, overshoot=overshoot,
        n_violations=int(np.sum(viol > tol)), max_violation=float(viol.max(initial=0.0)),
        total_violation=float(viol.sum()), terminated=bool(terminated),
        effort=float(np.sum(U**2) * dt),
        solve_time_median=float(np.median(st)) if st.size else 0.0,
        solve_time_p95=float(np.percentile(st, 95)) if st.size else 0.0,
        solve_time_max=float(st.max(initial=0.0)),
        realtime_share=float(np.mean(st < dt)) if st.size else 1.0,
        n_fallbacks=int(fallbacks), n_solver_failures=int(failures), n_invalid_actions=int(invalid),
        success=bool(not terminated and np.isfinite(cost) and invalid == 0 and viol.max(initial=0.0) <= VIOLATION_TOL
                     and rule_passed),
        n_steps=int(n), time_to_upright=None if rule is None else rule.time_to_upright(X, dt))


__all__ = ["run_closed_loop", "ClosedLoopResult", "ClosedLoopMetrics", "Disturbance", "ParameterChange",
           "ReferenceSchedule", "cost_ratio", "compute_metrics", "estimation_metrics", "stage_costs", "IdcontrolError"]
