"""Online learning: the model is updated during closed-loop operation.

:func:`run_online` is a closed loop like :func:`idcontrol.run_closed_loop` with three
additions, each optional:

* an **estimator** (:mod:`idcontrol.learning.estimators`) takes every measured
  transition and, when its parameters change, hands the new model to the controller
  (``controller.update_model``: new values in the same solver);
* a **reference schedule** (:class:`ReferenceSchedule`): a repetitive task, whose
  moves after a change of the plant are what shows whether the model has followed;
* a **dither** added to the controller's input, the same sequence for every
  controller compared, so that the closed-loop data stays informative.

The plant may change during the run: :class:`ParameterChange` wraps an idcontrol plant
and replaces some of its parameters at a given step (the plant reads its parameters
every step).  Every step's controller time (``solve_times``) and model-update time
(``update_times``: the estimator's update plus the controller's
``update_model``) are recorded separately.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
import gymnasium as gym
import numpy as np

from ..errors import DataError, ShapeError, as_array, check_options

__all__ = ["ParameterChange", "ReferenceSchedule", "run_online", "OnlineResult", "Switched"]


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
        i = int(np.searchsorted(self.times, t + 1e-9, side="right")) - 1
        return np.array(self.refs[max(i, 0)])


class Switched:
    """A controller that is ``controllers[i]`` from step ``steps[i]`` on (an oracle that knows when the plant changes).

    Forwards ``set_reference`` to every controller it holds, so all of them follow
    the same schedule.
    """

    def __init__(self, steps, controllers, *, name: str | None = None):
        self.steps, self.controllers = list(steps), list(controllers)
        if not self.steps or self.steps[0] != 0 or len(self.steps) != len(self.controllers):
            raise DataError("Switched: expected steps starting at 0, one per controller")
        self.name = name or self.controllers[0].name
        self.model = self.controllers[0].model
        self._k, self._active = 0, self.controllers[0]

    def reset(self):
        self._k, self._active = 0, self.controllers[0]
        for c in self.controllers:
            c.reset()

    def act(self, x):
        i = int(np.searchsorted(self.steps, self._k, side="right")) - 1
        self._active = self.controllers[i]
        self.model = self._active.model
        self._k += 1
        return self._active.act(x)

    def set_reference(self, x_ref, u_ref=None) -> bool:
        return all([c.set_reference(x_ref, u_ref) for c in self.controllers])

    @property
    def last_info(self):
        return self._active.last_info


@dataclass(frozen=True, eq=False)
class OnlineResult:
    """One closed-loop run with online model updates.

    Attributes
    ----------
    x : ndarray, shape (n + 1, n_x)
        True states.
    u : ndarray, shape (n, n_u)
        Inputs applied (controller plus dither, clipped to the plant's bounds).
    x_ref : ndarray, shape (n + 1, n_x)
        Reference in force at every step.
    stage_cost : ndarray, shape (n,)
        ``(x_k - r_k)' Q (x_k - r_k) + (u_k - u_ref)' R (u_k - u_ref)`` on the true states.
    cost : float
        Sum of ``stage_cost``.
    terminated : bool
        The plant ended the episode (pole fell).
    solve_times : ndarray, shape (n,)
        Wall time of ``controller.act``, s.
    update_times : ndarray, shape (n,)
        Wall time of the estimator's update plus the controller's ``update_model``, s
        (0 without an estimator).
    updated : ndarray of bool, shape (n,)
        Steps after which the controller received a new model.
    theta : ndarray, shape (n + 1, n_theta)
        The estimator's parameters in force at every step (empty without an estimator).
    linearization : ndarray, shape (n + 1, n_x, n_x + n_u)
        ``[A B]`` of the controller's model at the upright/reference linearisation
        point ``(x_lin, u_lin)`` at every step (where the model changes this is what a
        reader can compare with the true plant's).
    dt : float
    state_names, input_names : tuple of str
    labels : dict
    """

    x: np.ndarray
    u: np.ndarray
    x_ref: np.ndarray
    stage_cost: np.ndarray
    cost: float
    terminated: bool
    solve_times: np.ndarray
    update_times: np.ndarray
    updated: np.ndarray
    theta: np.ndarray
    linearization: np.ndarray
    dt: float
    state_names: tuple = ()
    input_names: tuple = ()
    labels: dict = field(default_factory=dict)

    @property
    def t(self) -> np.ndarray:
        return np.arange(self.x.shape[0]) * self.dt

    @property
    def n_steps(self) -> int:
        return self.u.shape[0]

    def window_cost(self, t0: float, t1: float = np.inf) -> float:
        """Cost over the steps with ``t0 <= t_k < t1``; ``inf`` if the run ended (terminated) before ``t1``."""
        t = self.t[:self.n_steps]
        if self.terminated and self.t[-1] < t1 - 1e-9:
            return float("inf")
        sel = (t >= t0 - 1e-9) & (t < t1 - 1e-9)
        return float(np.sum(self.stage_cost[sel]))

    def update_time_stats(self) -> dict:
        """Median, 95th percentile and maximum update time (s) over the steps with an update."""
        ut = self.update_times[self.updated] if np.any(self.updated) else np.zeros(0)
        if ut.size == 0:
            return {"median": 0.0, "p95": 0.0, "max": 0.0, "n": 0}
        return {"median": float(np.median(ut)), "p95": float(np.percentile(ut, 95)), "max": float(ut.max()),
                "n": int(ut.size)}

    def solve_time_stats(self) -> dict:
        st = self.solve_times
        return {"median": float(np.median(st)), "p95": float(np.percentile(st, 95)), "max": float(st.max())}


_OPTIONS = {"estimator", "reference", "dither", "x0", "labels", "linearize_at"}


def run_online(env, controller, task, n_steps: int, seed: int | None = 0, **options) -> OnlineResult:
    """Run ``controller`` on ``env`` with online model updates and a reference schedule.

    Parameters
    ----------
    env : gymnasium.Env
        The true plant (for example a :class:`ParameterChange`-wrapped idcontrol plant).
    controller : object with ``reset()``, ``act(x)``
        With an estimator it must have ``update_model(model) -> bool``; with a
        reference schedule, ``set_reference(x_ref) -> bool`` (the controllers of
        :mod:`idcontrol.learning.adaptive` have both).
    task : Task
        Weights and bounds the run is scored with (its ``x_ref`` unless ``reference``).
    n_steps : int
    seed : int or None
        The plant's reset seed.

    Other Parameters
    ----------------
    estimator : RecursiveDMDc, SlidingWindowSINDYc, KnownModels or None
        Fed every measured transition; its new model goes to the controller.
    reference : ReferenceSchedule or None
    dither : ndarray, shape (n_steps, n_u), or None
        Added to the controller's input at each step.
    x0 : array-like
        Initial state.
    linearize_at : (x_lin, u_lin)
        Point at which the recorded ``linearization`` of the controller's model is
        taken (default the origin).
    labels : dict

    Returns
    -------
    OnlineResult
    """
    check_options("run_online", options, _OPTIONS)
    if isinstance(n_steps, bool) or not isinstance(n_steps, (int, np.integer)) or n_steps < 1:
        raise DataError(f"run_online: n_steps: expected an int >= 1, received {n_steps!r}")
    estimator, reference = options.get("estimator"), options.get("reference")
    if estimator is not None and not hasattr(controller, "update_model"):
        raise DataError(f"run_online: an estimator needs a controller with update_model(model), received "
                        f"{type(controller).__name__} (use idcontrol.learning.AdaptiveMPC or ParametricNMPC)")
    if reference is not None and not hasattr(controller, "set_reference"):
        raise DataError(f"run_online: a reference schedule needs a controller with set_reference(x_ref), received "
                        f"{type(controller).__name__}")
    from ..data import _check_box_env, _env_dt
    _check_box_env(env)
    dt = _env_dt(env, None)
    n_x, n_u = task.n_x, task.n_u
    dither = options.get("dither")
    dither = np.zeros((n_steps, n_u)) if dither is None else as_array("run_online: dither", dither,
                                                                      shape=(n_steps, n_u))
    low, high = env.action_space.low.astype(float), env.action_space.high.astype(float)
    x_lin, u_lin = options.get("linearize_at") or (np.zeros(n_x), np.zeros(n_u))
    x_lin, u_lin = np.asarray(x_lin, dtype=float), np.asarray(u_lin, dtype=float)
    reset_opts = {} if options.get("x0") is None else {"state": as_array("x0", options["x0"], shape=(n_x,))}
    obs, _ = env.reset(seed=seed, options=reset_opts or None)
    controller.reset()
    x_true = [np.asarray(env.unwrapped.state if hasattr(env.unwrapped, "state") else obs, dtype=float).copy()]
    y = np.asarray(obs, dtype=float).ravel()
    refs, us, costs, solve, upd, updated, thetas, lins = [], [], [], [], [], [], [], []

    def readout():
        model = controller.model
        A, B = model.linearize(x_lin, u_lin)
        lins.append(np.hstack([A, B]))
        thetas.append(np.array(estimator.theta, dtype=float) if estimator is not None else np.zeros(0))

    current_ref = None
    readout()
    terminated = False
    for k in range(n_steps):
        r = task.x_ref if reference is None else reference.at(k * dt)
        if reference is not None and (current_ref is None or not np.array_equal(r, current_ref)):
            controller.set_reference(r)
        current_ref = r
        refs.append(np.array(r, dtype=float))
        t0 = time.perf_counter()
        u = np.asarray(controller.act(y), dtype=float).reshape(n_u)
        solve.append(time.perf_counter() - t0)
        u = np.clip(u + dither[k], low, high)
        obs, _, terminated, truncated, info = env.step(u)
        y_next = np.asarray(obs, dtype=float).ravel()
        x_true.append(np.asarray(info.get("state", y_next), dtype=float).ravel())
        us.append(u)
        dx = x_true[k] - r
        du = u - task.u_ref
        costs.append(float(dx @ task.Q @ dx + du @ task.R @ du))
        t0 = time.perf_counter()
        changed = False
        if estimator is not None and estimator.update(y, u, y_next):
            changed = bool(controller.update_model(estimator.model))
        upd.append(time.perf_counter() - t0 if estimator is not None else 0.0)
        updated.append(changed)
        readout()
        y = y_next
        if terminated or truncated:
            break
    refs.append(refs[-1])
    unwrapped = env.unwrapped
    labels = {"controller": getattr(controller, "name", type(controller).__name__),
              "model": getattr(getattr(controller, "model", None), "name", "?"),
              "estimator": type(estimator).__name__ if estimator is not None else None,
              **dict(options.get("labels") or {})}
    stage = np.array(costs)
    return OnlineResult(x=np.array(x_true), u=np.array(us), x_ref=np.array(refs), stage_cost=stage,
                        cost=float(stage.sum()), terminated=bool(terminated), solve_times=np.array(solve),
                        update_times=np.array(upd), updated=np.array(updated, dtype=bool), theta=np.array(thetas),
                        linearization=np.array(lins), dt=dt,
                        state_names=tuple(getattr(unwrapped, "state_names", ())),
                        input_names=tuple(getattr(unwrapped, "input_names", ())), labels=labels)
