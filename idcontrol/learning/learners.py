"""Online model learners: the model refitted from every measured transition inside the closed loop.

They learn the model's parameters, not the plant's state (state estimators are in
:mod:`idcontrol.estimation`).  Every learner has the same small protocol, which the closed
loop (:func:`idcontrol.run_closed_loop` with ``model_update=learner``, or
:func:`~idcontrol.learning.online.run_online` with ``estimator=learner``) calls once per
sampling period:

* ``update(x, u, x_next) -> bool`` -- take one measured transition; True when the
  parameters changed (the controller is then given the new model);
* ``model`` -- the current :class:`~idcontrol.models.parametric.ParametricModel`;
* ``theta`` -- its parameter vector (recorded every step for the figures).

:class:`RecursiveDMDc` is recursive least squares on ``x_{k+1} = A x_k + B u_k`` with
exponential forgetting; :class:`SlidingWindowSINDYc` refits SINDYc's coefficients on
the last ``window`` transitions every ``every`` steps; :class:`KnownModels` is the
oracle's "estimator": it switches to the true model of the changed plant at the
step the change happens.

:class:`GatedUpdate` wraps any of them (any object with the protocol) so that an
update can never make things worse by the one measure available in the loop: the
learner is fed every transition ``holdout`` steps late, so the most recent
``holdout`` transitions are data its fit has never seen, and a new model is handed
on only when its ``horizon``-step prediction error on them is at least a fraction
``margin`` below that of the model in use.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from ..data import as_trajectories, stack_transitions
from ..errors import DataError, IncompatibleError, as_array, check_bool, check_fraction, check_int, check_positive
from ..models.parametric import LinearFamily, ParametricModel, SINDyCFamily, as_parametric
from ..models.sparse_regression import stlsq

__all__ = ["RecursiveDMDc", "SlidingWindowSINDYc", "KnownModels", "GatedUpdate", "GateDecision",
           "prediction_error"]


def _check_fraction(where, name, value, low, high, *, low_open=True):
    return check_fraction(where, name, value, low, high, low_open=low_open, error=DataError)


def _check_int(where, name, value, minimum):
    return check_int(where, name, value, minimum, error=DataError)


class RecursiveDMDc:
    """Recursive least squares for DMDc, ``x_{k+1} = A x_k + B u_k``, with forgetting.

    With ``phi_k = [x_k; u_k]`` and ``Theta = [A B]'`` the update is the textbook RLS::

        g     = P phi / (lam + phi' P phi)
        Theta = Theta + g (x_{k+1}' - phi' Theta)
        P     = (P - g phi' P) / lam

    which minimises ``sum_j lam^(k-j) ||x_{j+1} - A x_j - B u_j||^2`` (plus the prior):
    data older than about ``1 / (1 - lam)`` steps is forgotten, so the estimate follows
    a plant that changes.  In closed loop the regressor is poorly excited (``u`` is
    nearly ``-K x``); forgetting then inflates ``P`` in the unexcited directions
    ("wind-up") until one noisy sample throws the estimate off.  ``P`` is therefore
    kept below ``max_trace`` times its initial trace (covariance limiting).

    Parameters
    ----------
    model : Model
        The initial model: a DMDc / linear model (or a ParametricModel of the
        :class:`~idcontrol.models.parametric.LinearFamily`).
    forgetting : float in (0, 1]
        ``lam``; 1 is ordinary recursive least squares (no forgetting).
    P0 : float, ndarray (n_x + n_u, n_x + n_u) or None
        Initial covariance (per unit of the residual variance).  Default: the inverse
        information matrix ``(Phi' Phi)^-1`` of ``data`` when given (RLS then continues
        the batch fit exactly), else ``1e3 I``.
    data : Trajectory or list, optional
        The data the initial model was fitted on (sets the default ``P0``).
    max_trace : float
        Cap on ``trace(P)`` as a multiple of ``trace(P0)``.
    """

    def __init__(self, model, *, forgetting: float = 0.98, P0=None, data=None, max_trace: float = 10.0):
        where = "RecursiveDMDc"
        self.forgetting = _check_fraction(where, "forgetting", forgetting, 0.0, 1.0)
        if not (isinstance(max_trace, (int, float)) and max_trace >= 1):
            raise DataError(f"{where}: max_trace: expected a number >= 1, received {max_trace!r}")
        self._model = as_parametric(model) if not isinstance(model, ParametricModel) else model
        if not isinstance(self._model.family, LinearFamily):
            raise IncompatibleError(f"{where}: expected a linear (DMDc) model, received "
                                    f"{getattr(model, 'name', type(model).__name__)!r}; use SlidingWindowSINDYc "
                                    "for SINDYc models")
        fam = self._model.family
        n_phi = fam.n_x + fam.n_u
        self._Theta = np.hstack([self._model.A, self._model.B]).T.copy()       # (n_phi, n_x)
        if P0 is None and data is not None:
            X, U, _ = stack_transitions(data)
            Phi = np.hstack([X, U])
            info = Phi.T @ Phi
            P0 = np.linalg.pinv(info) if np.linalg.cond(info) > 1e12 else np.linalg.inv(info)
        if P0 is None:
            P0 = 1e3
        P0 = np.asarray(P0, dtype=float)
        self.P = P0 * np.eye(n_phi) if P0.ndim == 0 else as_array(f"{where}: P0", P0, shape=(n_phi, n_phi)).copy()
        self._trace_cap = float(max_trace) * float(np.trace(self.P))
        self.n_updates = 0

    @property
    def model(self) -> ParametricModel:
        return self._model

    @property
    def theta(self) -> np.ndarray:
        return self._model.theta

    def update(self, x, u, x_next) -> bool:
        """One RLS step with the measured transition ``(x, u) -> x_next``; returns True."""
        phi = np.concatenate([np.asarray(x, dtype=float).ravel(), np.asarray(u, dtype=float).ravel()])
        y = np.asarray(x_next, dtype=float).ravel()
        if not (np.all(np.isfinite(phi)) and np.all(np.isfinite(y))):
            return False
        lam = self.forgetting
        Pphi = self.P @ phi
        g = Pphi / (lam + phi @ Pphi)
        self._Theta += np.outer(g, y - phi @ self._Theta)
        self.P = (self.P - np.outer(g, Pphi)) / lam
        self.P = 0.5 * (self.P + self.P.T)
        tr = np.trace(self.P)
        if tr > self._trace_cap:
            self.P *= self._trace_cap / tr
        fam = self._model.family
        self._model = ParametricModel(fam, self._Theta.T.reshape(-1))
        self.n_updates += 1
        return True


class SlidingWindowSINDYc:
    """Refit SINDYc's coefficients on the last ``window`` transitions every ``every`` steps.

    The library, the integrator and the threshold are those of the initial model (the
    structure stays, the coefficients move), and each refit is the same sequentially
    thresholded least squares as :func:`~idcontrol.models.sindyc.fit_sindyc` on the
    same regression rows: the forward difference ``(x_{k+1} - x_k) / dt`` against the
    library at the interval midpoint (continuous models) or the increment against the
    library at ``x_k`` (discrete ones).  No threshold search in the loop: that is what
    keeps a refit in the order of a millisecond.

    Parameters
    ----------
    model : SINDyCModel or ParametricModel of a SINDyCFamily
        The initial model.
    window : int
        Transitions in the sliding window.
    every : int
        Steps between refits.
    data : Trajectory or list, optional
        Pre-fills the window with the last transitions of the initial data, so that the
        first refits are not made on a handful of closed-loop samples.
    threshold, alpha : float, optional
        STLSQ threshold and ridge penalty (scaled problem); default the initial model's.
    """

    def __init__(self, model, *, window: int = 250, every: int = 25, data=None, threshold: float | None = None,
                 alpha: float | None = None):
        where = "SlidingWindowSINDYc"
        self.window = _check_int(where, "window", window, 2)
        self.every = _check_int(where, "every", every, 1)
        self._model = as_parametric(model)
        fam = self._model.family
        if not isinstance(fam, SINDyCFamily):
            raise IncompatibleError(f"{where}: expected a SINDYc model, received "
                                    f"{getattr(model, 'name', type(model).__name__)!r}; use RecursiveDMDc for DMDc")
        info = getattr(model, "info", {}) or {}
        thr = info.get("threshold", 0.002) if threshold is None else threshold
        self.threshold = float(thr) if np.isfinite(thr) else 0.002
        opts = info.get("options", {}) or {}
        self.alpha = float(opts.get("alpha", 0.05) if alpha is None else alpha)
        if fam.n_features > self.window:
            raise DataError(f"{where}: window: expected at least the library's {fam.n_features} terms, "
                            f"received {self.window}")
        self._F = np.zeros((self.window, fam.n_features))
        self._Y = np.zeros((self.window, fam.n_x))
        self._n = 0          # rows filled (<= window)
        self._head = 0       # next row to write
        self._since = 0
        self.n_refits = 0
        if data is not None:
            rows = [self._rows(tr.x[:-1][~tr.clipped], tr.u[~tr.clipped], tr.x[1:][~tr.clipped])
                    for tr in as_trajectories(data)]
            F = np.concatenate([r[0] for r in rows])[-self.window:]
            Y = np.concatenate([r[1] for r in rows])[-self.window:]
            self._F[:len(F)], self._Y[:len(Y)] = F, Y
            self._n = len(F)
            self._head = len(F) % self.window

    @property
    def model(self) -> ParametricModel:
        return self._model

    @property
    def theta(self) -> np.ndarray:
        return self._model.theta

    def _rows(self, x, u, x_next):
        fam = self._model.family
        x, u, x_next = np.atleast_2d(x), np.atleast_2d(u), np.atleast_2d(x_next)
        if fam.discrete:
            return fam.features(x, u), x_next - x
        return fam.features(0.5 * (x + x_next), u), (x_next - x) / fam.dt

    def update(self, x, u, x_next) -> bool:
        """Add one transition; refit every ``every`` steps.  True when a refit changed the model."""
        F, Y = self._rows(x, u, x_next)
        if not (np.all(np.isfinite(F)) and np.all(np.isfinite(Y))):
            return False
        self._F[self._head], self._Y[self._head] = F[0], Y[0]
        self._head = (self._head + 1) % self.window
        self._n = min(self._n + 1, self.window)
        self._since += 1
        if self._since < self.every or self._n < self._F.shape[1]:
            return False
        self._since = 0
        return self._refit()

    def _refit(self) -> bool:
        F, Y = self._F[:self._n], self._Y[:self._n]
        cs = np.sqrt(np.mean(F * F, axis=0))
        cs = np.where(cs > 0, cs, 1.0)
        ts = np.sqrt(np.mean(Y * Y, axis=0))
        ts = np.where(ts > 0, ts, 1.0)
        coef = stlsq(F / cs, Y / ts, self.threshold, self.alpha) * ts[:, None] / cs[None, :]
        if not np.all(np.isfinite(coef)):
            return False
        self._model = ParametricModel(self._model.family, coef.reshape(-1))
        self.n_refits += 1
        return True


class KnownModels:
    """The oracle's estimator: the true model of the plant at every step, given in advance.

    Parameters
    ----------
    schedule : dict int -> Model
        Step at which each model becomes the plant's (step 0 must be present).
    """

    def __init__(self, schedule: dict):
        if 0 not in schedule:
            raise DataError(f"KnownModels: schedule: expected a model for step 0, received steps {sorted(schedule)}")
        self.schedule = dict(schedule)
        self._model = schedule[0]
        self._k = 0

    @property
    def model(self):
        return self._model

    @property
    def theta(self) -> np.ndarray:
        return np.zeros(0)

    def update(self, x, u, x_next) -> bool:
        self._k += 1
        if self._k in self.schedule:
            self._model = self.schedule[self._k]
            return True
        return False


# --- the gate ------------------------------------------------------------------------------------------

def prediction_error(model, x, u, x_next, horizon: int, weights=None, *, max_starts: int | None = None) -> float:
    """Mean weighted squared k-step prediction error, k = 1 to ``horizon``, of ``model`` on a run of transitions.

    From every transition ``i`` at which ``horizon`` consecutive transitions start
    (``x_next[j] == x[j + 1]`` within them), the model is run ``horizon`` steps on the
    recorded inputs; the error is the mean over those starts, over the steps ahead
    ``1 .. horizon`` and over the states of ``w * (x_hat - x_true)**2``.

    Parameters
    ----------
    model : Model
        Anything with a batched ``predict(x, u)``.
    x, u, x_next : ndarray, shapes (m, n_x), (m, n_u), (m, n_x)
        The transitions, oldest first.
    horizon : int
        Steps ahead (1: the one-step error).
    weights : ndarray (n_x,) or None
        Per-state weights; default the inverse variance of each state over ``x_next``
        (floored at ``1e-9`` of the largest variance), so that every state counts in
        its own units.
    max_starts : int or None
        At most this many starts, evenly spaced (bounds the cost on a long data set).

    Returns
    -------
    float
        ``inf`` when the prediction is not finite or no start has ``horizon``
        consecutive transitions after it.
    """
    x, u, x_next = (np.asarray(a, dtype=float) for a in (x, u, x_next))
    m = x.shape[0]
    if weights is None:
        var = np.var(x_next, axis=0)
        weights = 1.0 / np.maximum(var, 1e-9 * max(float(var.max()), 1e-300))
    breaks = np.r_[0, np.cumsum(np.any(x_next[:-1] != x[1:], axis=1))]     # breaks before transition j
    starts = np.arange(m - horizon + 1)
    starts = starts[breaks[starts + horizon - 1] == breaks[starts]]
    if starts.size == 0:
        return float("inf")
    if max_starts is not None and starts.size > max_starts:
        starts = starts[np.linspace(0, starts.size - 1, max_starts).round().astype(int)]
    xh, total = x[starts], 0.0
    with np.errstate(all="ignore"):
        for j in range(horizon):
            xh = np.asarray(model.predict(xh, u[starts + j]), dtype=float).reshape(xh.shape)
            err = float(np.mean(weights * (xh - x_next[starts + j]) ** 2))
            if not np.isfinite(err):
                return float("inf")
            total += err
    return total / horizon


#: starts of the k-step prediction on the gate's reference data (evenly spaced): keeps a judgement within
#: a fraction of a sampling period on a data set of any length
_REFERENCE_STARTS = 100


@dataclass(frozen=True)
class GateDecision:
    """One candidate model judged by a :class:`GatedUpdate`.

    Attributes
    ----------
    step : int
        Transitions the gate had received when it judged (the candidate was fitted on
        the first ``step - holdout``).
    error_current, error_candidate, error_initial : float
        :func:`prediction_error` of the model in use, of the learner's candidate and
        of the initial model on the held-back transitions (``error_initial`` is nan
        when the initial model is the one in use or is not kept).
    outcome : str
        ``"accepted"``: the candidate's error is at most ``(1 - margin) *
        error_current`` and at most the tolerance, so is its ``error_reference``, and
        the initial model does not predict better; ``"reverted"``: the initial model's
        error is at most ``(1 - margin) * error_current`` and the candidate is not
        accepted; ``"rejected"``: the model in use stays.
    error_reference : float
        The candidate's error on the gate's reference data (nan when not computed: no
        reference data, or the candidate already failed on the held-back data).
    """

    step: int
    error_current: float
    error_candidate: float
    error_initial: float
    outcome: str
    error_reference: float = float("nan")

    @property
    def accepted(self) -> bool:
        """The candidate replaced the model in use."""
        return self.outcome == "accepted"

    @property
    def changed(self) -> bool:
        """The model in use changed (accepted or reverted)."""
        return self.outcome != "rejected"


class GatedUpdate:
    """Hand a learner's new model on only when it predicts recent, held-back data better (and well).

    A safeguard for any online learner (:class:`RecursiveDMDc`,
    :class:`SlidingWindowSINDYc`, :class:`KnownModels` or any object with
    ``update(x, u, x_next) -> bool`` and ``model``), used in its place::

        gate = GatedUpdate(SlidingWindowSINDYc(model, data=data), holdout=30, horizon=30, margin=0.2,
                           reference=data)
        run_online(env, ctrl, task, n, estimator=gate)

    **Held-back data.**  The gate keeps the last ``holdout`` transitions and feeds the
    learner each one only once it has left that window, so the learner's fits never
    contain them: they are a validation set drawn from the plant as it is now.  The
    price is that the learner's information is ``holdout`` steps old.

    **The test.**  Whenever the learner reports a new model, the gate computes the
    ``horizon``-step :func:`prediction_error` of the candidate and of the model in use
    on the held-back transitions, and accepts the candidate only when its error is at
    most ``(1 - margin)`` times the current one *and* at most ``tolerance`` (a
    rejected candidate changes nothing; the learner goes on, and its next model is
    judged afresh).  Several steps ahead, because a model for a controller that looks
    ahead must be right beyond one step; a margin, because a candidate that is better
    by less than the noise of the comparison is not worth a change of the controller;
    a tolerance, because a candidate that is merely less wrong than a model that no
    longer fits the plant is not yet one to control with.  With the default weights
    the error is in units of each state's variance over the window, so the default
    ``tolerance`` of 1 is the error of predicting every state by its mean.  With
    ``holdout == horizon`` (the default) the error is that of one free-run simulation
    over the whole window: the longest look ahead for the shortest delay.

    **Reverting.**  Closed-loop data excites only the directions the loop moves in: a
    candidate fitted and validated on it can predict it well and still be wrong
    elsewhere, and the controller built on it then takes the plant there.  With
    ``keep_initial`` (the default) the initial model stays in the comparison: when it
    predicts the held-back data better (by the margin) than the model in use, and
    better than the candidate or the candidate fails the test, the gate goes back to
    it.  The model in use is therefore never one
    that the newest data shows to be worse than the one the run started with.

    **Reference data.**  Reverting comes late: the plant is already where the model
    is wrong.  Given ``reference`` data (typically the well-excited data the initial
    model was fitted on), a candidate must also still predict it: its error there, in
    units of that data's own variance, at most ``tolerance`` (on at most 100 evenly
    spaced starts).  This keeps a model of a
    changed plant (which predicts the old data imperfectly) and refuses one that has
    lost the dynamics outside the closed loop's narrow data (its prediction of the
    well-excited data diverges).

    None of this proves that the controller will do better with the candidate
    (prediction error is not closed-loop cost); it keeps out the candidates the data
    at hand shows to be wrong.

    Parameters
    ----------
    learner : object with ``update(x, u, x_next) -> bool`` and ``model``
    holdout : int
        Held-back transitions (at least ``horizon``).
    horizon : int
        Steps ahead of the prediction error.
    margin : float in [0, 1)
        Relative improvement a candidate must show.
    weights : array-like (n_x,) or None
        Per-state weights of the error (default: inverse variance over the window).
    keep_initial : bool
        Keep the learner's initial model as a fall-back (see "Reverting").
    reference : Trajectory, list of Trajectory, or None
        Data a candidate must still predict (see "Reference data").
    tolerance : float
        Largest error a candidate may have on the held-back data and on ``reference``
        (default weights: in units of the data's variance).

    Attributes
    ----------
    decisions : list of GateDecision
        Every candidate judged, in order.
    n_accepted, n_rejected, n_reverted : int
    """

    def __init__(self, learner, *, holdout: int = 30, horizon: int = 30, margin: float = 0.2, weights=None,
                 keep_initial: bool = True, reference=None, tolerance: float = 1.0):
        where = "GatedUpdate"
        if not (callable(getattr(learner, "update", None)) and hasattr(learner, "model")):
            raise DataError(f"{where}: learner: expected an object with update(x, u, x_next) -> bool and .model, "
                            f"received {type(learner).__name__}")
        self.learner = learner
        self.horizon = _check_int(where, "horizon", horizon, 1)
        self.holdout = _check_int(where, "holdout", holdout, self.horizon)
        self.margin = check_fraction(where, "margin", margin, 0.0, 1.0, low_open=False, error=DataError)
        if self.margin >= 1.0:
            raise DataError(f"{where}: margin: expected a number in [0, 1), received {margin!r}")
        self.weights = None if weights is None else as_array(f"{where}: weights", weights, ndim=1)
        if self.weights is not None and not (np.all(np.isfinite(self.weights)) and np.all(self.weights >= 0)):
            raise DataError(f"{where}: weights: expected finite numbers >= 0, received {self.weights!r}")
        self.keep_initial = check_bool(where, "keep_initial", keep_initial, error=DataError)
        self.tolerance = check_positive(where, "tolerance", tolerance, error=DataError)
        self._reference = None
        if reference is not None:
            X, U, Xn = stack_transitions(reference)
            if X.shape[0] < self.horizon:
                raise DataError(f"{where}: reference: expected at least horizon = {self.horizon} transitions, "
                                f"received {X.shape[0]}")
            self._reference = (X, U, Xn)
        self._model = self._initial = learner.model
        self._window = deque()
        self._k = 0
        self.decisions: list[GateDecision] = []

    @property
    def model(self):
        """The model in use: the last accepted one (the learner's initial model at first)."""
        return self._model

    @property
    def theta(self) -> np.ndarray:
        return np.asarray(getattr(self._model, "theta", np.zeros(0)), dtype=float)

    @property
    def n_accepted(self) -> int:
        return sum(d.outcome == "accepted" for d in self.decisions)

    @property
    def n_rejected(self) -> int:
        return sum(d.outcome == "rejected" for d in self.decisions)

    @property
    def n_reverted(self) -> int:
        return sum(d.outcome == "reverted" for d in self.decisions)

    def held_back(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The held-back transitions ``(x, u, x_next)``, oldest first."""
        if not self._window:
            return np.zeros((0, 0)), np.zeros((0, 0)), np.zeros((0, 0))
        x, u, x_next = (np.array(a) for a in zip(*self._window))
        return x, u, x_next

    def judge(self, candidate) -> GateDecision:
        """Compare ``candidate`` (and the initial model) with the model in use on the held-back data.

        Changes nothing; :meth:`update` acts on the returned decision.
        """
        x, u, x_next = self.held_back()

        def error(model):
            return prediction_error(model, x, u, x_next, self.horizon, self.weights)

        def beats_current(e):
            return bool(np.isfinite(e) and (e <= (1.0 - self.margin) * e_cur or not np.isfinite(e_cur)))

        e_cur, e_new = error(self._model), error(candidate)
        e_init = error(self._initial) if self.keep_initial and self._model is not self._initial else float("nan")
        candidate_ok = beats_current(e_new) and e_new <= self.tolerance
        e_ref = float("nan")
        if candidate_ok and self._reference is not None:
            e_ref = prediction_error(candidate, *self._reference, self.horizon, max_starts=_REFERENCE_STARTS)
            candidate_ok = bool(e_ref <= self.tolerance)
        initial_ok = beats_current(e_init)          # the fall-back needs only to be better than what is in use
        if candidate_ok and not (initial_ok and e_init < e_new):
            outcome = "accepted"
        elif initial_ok:
            outcome = "reverted"
        else:
            outcome = "rejected"
        return GateDecision(step=self._k, error_current=e_cur, error_candidate=e_new, error_initial=e_init,
                            outcome=outcome, error_reference=e_ref)

    def update(self, x, u, x_next) -> bool:
        """Hold the transition back, feed the learner the one leaving the window.

        Returns True when the model in use changed (a candidate accepted, or a reversion).
        """
        x, u, x_next = (np.asarray(a, dtype=float).ravel().copy() for a in (x, u, x_next))
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(u)) and np.all(np.isfinite(x_next))):
            return False
        self._k += 1
        self._window.append((x, u, x_next))
        if len(self._window) <= self.holdout:
            return False
        if not self.learner.update(*self._window.popleft()):
            return False
        decision = self.judge(self.learner.model)
        self.decisions.append(decision)
        if decision.outcome == "accepted":
            self._model = self.learner.model
        elif decision.outcome == "reverted":
            self._model = self._initial
        return decision.changed
