"""Online model updates inside the closed loop.

Every estimator has the same small protocol, which the closed loop
(:func:`idcontrol.run_closed_loop` with ``model_update=estimator``, or
:func:`~idcontrol.learning.online.run_online`) calls once per sampling period:

* ``update(x, u, x_next) -> bool`` -- take one measured transition; True when the
  parameters changed (the controller is then given the new model);
* ``model`` -- the current :class:`~idcontrol.learning.parametric.ParametricModel`;
* ``theta`` -- its parameter vector (recorded every step for the figures).

:class:`RecursiveDMDc` is recursive least squares on ``x_{k+1} = A x_k + B u_k`` with
exponential forgetting; :class:`SlidingWindowSINDYc` refits SINDYc's coefficients on
the last ``window`` transitions every ``every`` steps; :class:`KnownModels` is the
oracle's "estimator": it switches to the true model of the changed plant at the
step the change happens.
"""

from __future__ import annotations

import numpy as np

from ..data import as_trajectories, stack_transitions
from ..errors import DataError, IncompatibleError, as_array, check_fraction, check_int
from ..models.sindyc import stlsq
from .parametric import LinearFamily, ParametricModel, SINDyCFamily, as_parametric

__all__ = ["RecursiveDMDc", "SlidingWindowSINDYc", "KnownModels"]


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
        :class:`~idcontrol.learning.parametric.LinearFamily`).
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
