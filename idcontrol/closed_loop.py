"""Closed-loop runs on the true plant: :func:`run_closed_loop` and :class:`ClosedLoopResult`.

The verdict on an identified model is given here: its controller runs on the true
plant, and every controller is scored the same way from the true states and the
inputs actually applied (``ClosedLoopResult.cost``), never from its own predictions.
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import DataError, IdcontrolError, as_array, check_options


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
        from .storage import atomic_write_text, json_default
        path = Path(path)
        stem = path.with_suffix("") if path.suffix in (".json", ".npz") else path
        arrays = {k: getattr(self, k) for k in ("x", "y", "u", "x_ref", "u_ref", "solve_times")}
        for k in ("x_min", "x_max", "u_min", "u_max"):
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
        with np.load(stem.with_suffix(".npz")) as f:
            arrays = {k: f[k] for k in f.files}
        return cls(dt=doc["dt"], cost=doc["cost"], terminated=doc["terminated"],
                   constraint_violations=doc["constraint_violations"], metrics=ClosedLoopMetrics(**m),
                   state_names=tuple(doc["state_names"]), input_names=tuple(doc["input_names"]),
                   labels=doc["labels"], **{k: arrays.get(k) for k in
                                            ("x", "y", "u", "x_ref", "u_ref", "solve_times", "x_min", "x_max",
                                             "u_min", "u_max")})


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

_RUN_OPTIONS = {"x0", "reset_options", "measurement_noise", "disturbance", "plant_params", "oracle", "settle_band", "labels"}


def run_closed_loop(env, controller, task, n_steps: int = 300, seed: int | None = 0, **options) -> ClosedLoopResult:
    """Run ``controller`` on the true plant ``env`` and score it with ``task``.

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
    if not isinstance(n_steps, (int, np.integer)) or n_steps < 1:
        raise DataError(f"run_closed_loop: n_steps: expected an int >= 1, received {n_steps!r}")
    from .data import _check_box_env, _env_dt
    _check_box_env(env)
    env = _with_params(env, options.get("plant_params"))
    dt = _env_dt(env, None)
    unwrapped = getattr(env, "unwrapped", env)
    n_x = int(np.prod(env.observation_space.shape))
    n_u = int(np.prod(env.action_space.shape))
    if (task.n_x, task.n_u) != (n_x, n_u):
        raise DataError(f"run_closed_loop: task has n_x={task.n_x}, n_u={task.n_u}; the plant has n_x={n_x}, n_u={n_u}")
    rng = np.random.default_rng([0 if seed is None else seed, 7])
    noise = np.broadcast_to(as_array("measurement_noise", options.get("measurement_noise", 0.0)), (n_x,))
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

    xs, ys, us, times, infos = [true_state(obs, info)], [], [], [], []
    invalid = 0
    terminated = False
    controller.reset()
    for k in range(n_steps):
        y = np.asarray(obs, dtype=float).ravel() + (noise * rng.standard_normal(n_x) if np.any(noise > 0) else 0.0)
        ys.append(y)
        t0 = time.perf_counter()
        u = controller.act(y)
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
        if terminated or truncated:
            break
    ys.append(np.asarray(obs, dtype=float).ravel())
    X, Y, U = np.array(xs), np.array(ys), np.array(us)
    labels = {"controller": getattr(controller, "name", type(controller).__name__),
              "model": getattr(getattr(controller, "model", None), "name", "?"),
              "plant": getattr(unwrapped, "plant_name", getattr(getattr(env, "spec", None), "id", "?")),
              "seed": seed, **dict(options.get("labels") or {})}
    metrics = compute_metrics(X, U, dt, task, np.array(times), infos, terminated, invalid,
                              settle_band=float(options.get("settle_band", 0.02)))
    result = ClosedLoopResult(x=X, y=Y, u=U, dt=dt, x_ref=task.x_ref, u_ref=task.u_ref, cost=metrics.cost,
                              terminated=bool(terminated), constraint_violations=metrics.n_violations,
                              solve_times=np.array(times), metrics=metrics, step_info=tuple(infos),
                              x_min=task.x_min, x_max=task.x_max, u_min=task.u_min, u_max=task.u_max,
                              state_names=tuple(getattr(unwrapped, "state_names", ())) or tuple(
                                  f"x{i}" for i in range(n_x)),
                              input_names=tuple(getattr(unwrapped, "input_names", ())) or tuple(
                                  f"u{i}" for i in range(n_u)),
                              labels=labels)
    if options.get("oracle") is not None:
        result = result.with_oracle(options["oracle"])
    return result


def _with_params(env, plant_params):
    if not plant_params:
        return env
    unwrapped = getattr(env, "unwrapped", env)
    if not hasattr(unwrapped, "params"):
        raise DataError("run_closed_loop: plant_params needs an idcontrol plant (make_env); for another "
                        "gymnasium env, build it with the parameters you want")
    from .envs import make_env
    params = {**dataclasses.asdict(unwrapped.params), **dict(plant_params)}
    return make_env(unwrapped.plant_name, process_noise=unwrapped.process_noise,
                    measurement_noise=unwrapped.measurement_noise, noise_seed=unwrapped.noise_seed, **params)


def compute_metrics(X, U, dt, task, solve_times, infos=(), terminated=False, invalid=0,
                    settle_band: float = 0.02) -> ClosedLoopMetrics:
    """Metrics of a run from true states ``X`` (n+1, n_x) and applied inputs ``U`` (n, n_u)."""
    n = U.shape[0]
    cost = float(np.sum(task.stage_cost(X[:n], U))) if n else 0.0
    err = X - task.x_ref
    rmse = tuple(float(v) for v in np.sqrt(np.mean(err**2, axis=0)))
    # settling and overshoot on the tracked components whose reference is a real step
    tracked = np.ones(task.n_x, bool) if task.tracked is None else np.asarray(task.tracked, bool)
    step = task.x_ref - X[0]
    comps = [i for i in range(task.n_x) if tracked[i] and abs(step[i]) > 1e-9]
    settling, overshoot = None, 0.0
    if comps:
        band = np.array([settle_band * abs(step[i]) for i in comps])
        inside = np.all(np.abs(err[:, comps]) <= band, axis=1)
        outside = np.flatnonzero(~inside)
        if not terminated:
            settling = 0.0 if outside.size == 0 else (float((outside[-1] + 1) * dt) if outside[-1] + 1 < len(X) else None)
        over = [np.max(err[:, i] * np.sign(step[i])) / abs(step[i]) for i in comps]
        overshoot = float(max(0.0, 100.0 * max(over)))
    lo = np.full(task.n_x, -np.inf) if task.x_min is None else task.x_min
    hi = np.full(task.n_x, np.inf) if task.x_max is None else task.x_max
    viol = np.max(np.maximum(0.0, np.maximum(X - hi, lo - X)), axis=1)
    tol = 1e-9
    fallbacks = sum(1 for i in infos if i is not None and getattr(i, "fallback", None))
    failures = sum(1 for i in infos if i is not None and not getattr(i, "success", True))
    st = np.asarray(solve_times, dtype=float)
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
        success=bool(not terminated and np.isfinite(cost) and invalid == 0 and viol.max(initial=0.0) <= VIOLATION_TOL),
        n_steps=int(n))


__all__ = ["run_closed_loop", "ClosedLoopResult", "ClosedLoopMetrics", "Disturbance", "cost_ratio",
           "compute_metrics", "IdcontrolError"]
