"""Online learning: the model is updated during closed-loop operation.

:func:`run_online` is :func:`idcontrol.run_closed_loop` (the package's one step
loop) with its hooks set, each optional:

* an **estimator**, an online model learner (:mod:`idcontrol.learning.learners`; the loop's
  ``model_update``) takes every measured transition and, when its parameters change,
  hands the new model to the controller (``controller.update_model``: new values in
  the same solver);
* a **reference schedule** (:class:`ReferenceSchedule`, the loop's ``reference``): a
  repetitive task, whose moves after a change of the plant are what shows whether the
  model has followed;
* a **dither** added to the controller's input (:class:`~idcontrol.learning.Dithered`),
  the same sequence for every controller compared, so that the closed-loop data stays
  informative.

The plant may change during the run: :class:`ParameterChange` wraps an idcontrol plant
and replaces some of its parameters at a given step (the plant reads its parameters
every step).  Every step's controller time (``solve_times``) and model-update time
(``update_times``: the estimator's update plus the controller's
``update_model``) are recorded separately.

With a :class:`~idcontrol.learning.GatedUpdate` as the estimator, a learner's new
model reaches the controller only when it predicts recent held-back data better than
the model in use; the result counts the candidates accepted (``n_accepted``) and
rejected (``n_rejected``, the steps in ``rejected``), the returns to the initial
model (``n_reverted``), and keeps every decision (``decisions``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..closed_loop import ParameterChange, ReferenceSchedule, run_closed_loop, stage_costs
from ..errors import DataError, as_array, check_options
from .episodic import Dithered
from .learners import GateDecision

__all__ = ["ParameterChange", "ReferenceSchedule", "run_online", "OnlineResult", "Switched"]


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
    rejected : ndarray of bool, shape (n,)
        Steps after which a gate (:class:`~idcontrol.learning.GatedUpdate`) rejected a
        candidate model (all False without a gate).
    decisions : tuple of GateDecision
        The gate's decisions in this run, in order (empty without a gate).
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
    rejected: np.ndarray | None = None
    decisions: tuple[GateDecision, ...] = ()

    @property
    def n_accepted(self) -> int:
        """New models the learner produced that the controller received (with a gate: the ones it accepted)."""
        if self.decisions:
            return sum(d.outcome == "accepted" for d in self.decisions)
        return int(np.sum(self.updated))

    @property
    def n_rejected(self) -> int:
        """Candidate models a gate rejected (0 without one)."""
        return 0 if self.rejected is None else int(np.sum(self.rejected))

    @property
    def n_reverted(self) -> int:
        """Times a gate went back to the initial model (0 without one)."""
        return sum(d.outcome == "reverted" for d in self.decisions)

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

    The loop is :func:`idcontrol.run_closed_loop` with ``model_update=estimator``,
    ``reference=reference`` and the controller wrapped in a :class:`Dithered` (its
    input plus the dither, clipped to the plant's action bounds); this function adds
    the per-step record of the controller's model (``theta``, ``linearization``).

    Parameters
    ----------
    env : gymnasium.Env
        The true plant (for example a :class:`ParameterChange`-wrapped idcontrol plant).
    controller : object with ``reset()``, ``act(x)``
        With an estimator it must have ``update_model(model) -> bool``; with a
        reference schedule, ``set_reference(x_ref) -> bool`` (every
        :class:`~idcontrol.control.base.Controller` has both).
    task : Task
        Weights and bounds the run is scored with (its ``x_ref`` unless ``reference``).
    n_steps : int
    seed : int or None
        The plant's reset seed.

    Other Parameters
    ----------------
    estimator : RecursiveDMDc, SlidingWindowSINDYc, KnownModels, GatedUpdate or None
        Fed every measured transition; its new model goes to the controller.  A
        :class:`~idcontrol.learning.GatedUpdate`'s decisions are counted in the result.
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
                        f"{type(controller).__name__} (use an idcontrol controller, e.g. make_controller('mpc', ...) "
                        f"or make_controller('nmpc', ..., parametric=True))")
    if reference is not None and not hasattr(controller, "set_reference"):
        raise DataError(f"run_online: a reference schedule needs a controller with set_reference(x_ref), received "
                        f"{type(controller).__name__}")
    n_x, n_u = task.n_x, task.n_u
    dither = options.get("dither")
    dither = np.zeros((n_steps, n_u)) if dither is None else as_array("run_online: dither", dither,
                                                                      shape=(n_steps, n_u))
    low, high = env.action_space.low.astype(float), env.action_space.high.astype(float)
    x_lin, u_lin = options.get("linearize_at") or (np.zeros(n_x), np.zeros(n_u))
    x_lin, u_lin = np.asarray(x_lin, dtype=float), np.asarray(u_lin, dtype=float)
    thetas, lins, rejected = [], [], []
    decisions = getattr(estimator, "decisions", None)           # a GatedUpdate's record
    first = len(decisions) if decisions is not None else 0      # (it may have been used before)
    seen = [first]

    def readout(k, ctrl):
        A, B = controller.model.linearize(x_lin, u_lin)
        lins.append(np.hstack([A, B]))
        thetas.append(np.array(estimator.theta, dtype=float) if estimator is not None else np.zeros(0))
        if k > 0 and decisions is not None:                     # a gate judges at most once per step
            rejected.append(len(decisions) > seen[0] and not decisions[-1].changed)
            seen[0] = len(decisions)

    res = run_closed_loop(env, Dithered(controller, dither, low, high), task, n_steps, seed,
                          model_update=estimator, reference=reference, on_step=readout,
                          x0=options.get("x0"))
    n = res.n_steps
    mine = tuple(decisions[first:]) if decisions is not None else ()
    rejected = np.array(rejected, dtype=bool) if decisions is not None else np.zeros(n, dtype=bool)
    refs = res.references if reference is not None else np.tile(np.asarray(task.x_ref, dtype=float), (n + 1, 1))
    stage = stage_costs(task, res.x[:n], res.u, refs[:n])
    labels = {"controller": getattr(controller, "name", type(controller).__name__),
              "model": getattr(getattr(controller, "model", None), "name", "?"),
              "estimator": type(estimator).__name__ if estimator is not None else None,
              **dict(options.get("labels") or {})}
    return OnlineResult(x=res.x, u=res.u, x_ref=refs, stage_cost=stage, cost=float(stage.sum()),
                        terminated=res.terminated, solve_times=res.solve_times,
                        update_times=res.update_times if estimator is not None else np.zeros(n),
                        updated=res.updated if estimator is not None else np.zeros(n, dtype=bool),
                        theta=np.array(thetas), linearization=np.array(lins), dt=res.dt,
                        state_names=tuple(getattr(env.unwrapped, "state_names", ())),
                        input_names=tuple(getattr(env.unwrapped, "input_names", ())), labels=labels,
                        rejected=rejected, decisions=mine)
