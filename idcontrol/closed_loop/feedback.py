"""What a controller acts on in a closed loop: the measurement, an estimate, or a window of the recent past.

A plant measures its state or some outputs (``make_env(plant, observe=...)``,
:class:`~idcontrol.envs.Observe`); a controller acts on its model's state.  The closed
loop (:func:`~idcontrol.closed_loop.run_closed_loop`) puts one of three feeds between them,
chosen by :func:`choose_feedback` from the model and the plant:

* :class:`MeasuredState` -- the measurement itself, when it is the model's state (a
  full-state model on a plant that measures its state);
* :class:`EstimatedState` -- a state estimator (an ``estimator=`` given to the loop; or,
  for a model that carries the noise covariances of its own latent state, such as an
  N4SID model's ``noise``, a Kalman filter on it made by the loop): the controller acts on
  the estimate.  Its prior at the first measurement is the measured state on a plant that
  measures its state; on a plant that measures outputs, the model at rest there: its
  steady state whose outputs are the first measurement (the unmeasured rates at rest, a
  latent state or a delay state consistent with it);
* :class:`DelayState` -- for a model on delay coordinates
  (:mod:`idcontrol.models.delays`), the recent outputs and inputs, kept step by step:
  ``z_k = [y_k ... y_{k-d}, u_{k-1} ... u_{k-d}]``.  **Warm-up**: before ``d`` inputs have
  been applied the window is not full; its missing past is taken as the plant at rest
  before the run, the first measurement ``y_0`` repeated and the controller's steady-state
  target input ``u_s`` (clipped to the input bounds) as the earlier inputs, so the
  controller acts from the first step on.

Any other combination (a model whose state the plant does not measure, with no estimator
and no noise model) is refused with what to pass instead.
"""

from __future__ import annotations

import numpy as np

from ..envs.observe import measures_state
from ..errors import NUMERICAL_ERRORS, IncompatibleError
from ..estimation import make_estimator

__all__ = ["MeasuredState", "EstimatedState", "DelayState", "choose_feedback", "delay_coordinates_of"]


class MeasuredState:
    """The controller acts on the measurement."""

    kind = "measured"
    estimator = None

    def reset(self, y: np.ndarray) -> None:
        """Start an episode at the first measurement (nothing to keep)."""

    def state(self, y: np.ndarray, u_prev: np.ndarray | None) -> np.ndarray:
        """What the controller acts on after measuring ``y_k`` (``u_prev``: the input applied since ``y_{k-1}``)."""
        return y


class EstimatedState:
    """The controller acts on ``estimator.update(y_k, u_{k-1})``.

    Parameters
    ----------
    estimator : Estimator
    measure : ndarray of shape (n_y, n_obs) or None
        Applied to the plant's observation before the estimator sees it: the estimator's
        ``C`` on a plant that measures its whole state (``C x``), None on a plant that
        measures the estimator's outputs already.
    automatic : bool
        The loop made the estimator (from the model's own noise model).
    """

    kind = "estimated"

    def __init__(self, estimator, measure: np.ndarray | None, *, automatic: bool = False):
        self.estimator, self.measure, self.automatic = estimator, measure, automatic

    def _measured(self, y: np.ndarray) -> np.ndarray:
        return y if self.measure is None else self.measure @ y

    def reset(self, y: np.ndarray) -> None:
        """The prior at the first measurement (module docstring)."""
        C = np.asarray(self.estimator.C, dtype=float)
        y = self._measured(y)
        est = self.estimator
        if self.measure is not None:
            est.reset(np.linalg.pinv(C) @ y)
            return
        x0 = _at_rest(est.model, C, y)
        est.reset(x0)
        if est.options.P0 is not None:
            return
        # a prior taken from one noisy measurement is as uncertain as that measurement: the default
        # prior covariance plus the measurement noise carried into the state at rest (J = d x0 / d y)
        eps = 1e-6 * (1.0 + np.abs(y))
        J = np.column_stack([(_at_rest(est.model, C, y + e) - x0) / h for e, h in zip(np.diag(eps), eps)])
        if est.lifted:
            J = np.linalg.pinv(np.asarray(est.model.C, dtype=float)) @ J
        P0 = est.P
        P0[:est.n_z, :est.n_z] += J @ est.R @ J.T
        est.reset(x0, P0)

    def state(self, y: np.ndarray, u_prev: np.ndarray | None) -> np.ndarray:
        return np.asarray(self.estimator.update(self._measured(y), u_prev), dtype=float)


class DelayState:
    """The controller of a delay model acts on the window of the recent outputs and inputs.

    Parameters
    ----------
    coords : DelayCoordinates
        The model's layout (``model.delays``).
    u_fill : ndarray, shape (n_u,)
        The input taken as applied before the run (the warm-up of the module docstring).
    """

    kind = "delays"
    estimator = None

    def __init__(self, coords, u_fill: np.ndarray):
        self.coords, self.u_fill = coords, np.asarray(u_fill, dtype=float)

    def reset(self, y: np.ndarray) -> None:
        d = self.coords.delays
        self._y = [np.asarray(y, dtype=float)] * (d + 1)
        self._u = [self.u_fill] * d
        self._first = True

    def state(self, y: np.ndarray, u_prev: np.ndarray | None) -> np.ndarray:
        d = self.coords.delays
        if self._first:
            self._first = False        # y_0: the window of reset
        else:
            self._y = (self._y + [np.asarray(y, dtype=float)])[-(d + 1):]
            if d:
                self._u = (self._u + [np.asarray(u_prev, dtype=float)])[-d:]
        u = np.array(self._u) if d else np.zeros((0, self.coords.n_u))
        return self.coords.state(np.array(self._y), u)


def _at_rest(model, C: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The model's steady state whose outputs ``C x`` are ``y``; the least-norm state with them when ``C``
    does not select states or there is no finite steady state."""
    x0 = np.linalg.pinv(C) @ y
    nonzero = C != 0
    if not (np.all(nonzero.sum(axis=1) == 1) and np.all(C[nonzero] == 1.0)):
        return x0
    selector = nonzero.any(axis=0)
    try:
        with np.errstate(all="ignore"):
            x_s, _, res = model.steady_state(x0, selector=selector)
    except NUMERICAL_ERRORS:
        return x0
    x_s = np.asarray(x_s, dtype=float)
    if not (np.all(np.isfinite(x_s)) and np.isfinite(res)):
        return x0
    x_s[selector] = x0[selector]
    return x_s


def delay_coordinates_of(model):
    """The :class:`~idcontrol.models.delays.DelayCoordinates` of a delay model (also inside an
    offset-free controller's disturbance family), else None."""
    for m in (model, getattr(getattr(model, "family", None), "base", None)):
        coords = getattr(m, "delays", None)
        if coords is not None and hasattr(coords, "window"):
            return coords
    return None


def _noise_model_of(model):
    for m in (model, getattr(getattr(model, "family", None), "base", None)):
        noise = getattr(m, "noise", None)
        if isinstance(noise, dict) and "Q" in noise and "R" in noise:
            return m
    return None


def _identity_output(model, n_obs: int) -> bool:
    C = getattr(model, "output_matrix", None)
    return C is None or (np.shape(C) == (n_obs, n_obs) and np.array_equal(C, np.eye(n_obs)))


def choose_feedback(controller, env, estimator, u_low: np.ndarray, u_high: np.ndarray):
    """The feed of the module docstring for ``controller`` on ``env`` (``estimator`` given or None).

    Raises
    ------
    IncompatibleError
        The controller's model has a state the plant does not measure, and neither an
        estimator, delay coordinates nor a noise model to get it from.
    """
    n_obs = int(np.prod(env.observation_space.shape))
    full = measures_state(env)
    if estimator is not None:
        measure = np.asarray(estimator.C, dtype=float) if full and estimator.n_x == n_obs else None
        return EstimatedState(estimator, measure)
    model = getattr(controller, "model", None)
    if not hasattr(model, "n_x"):
        return MeasuredState()     # a controller of its own: it acts on what the plant measures
    coords = delay_coordinates_of(model)
    if coords is not None and coords.n_y == n_obs:
        return DelayState(coords, np.clip(np.asarray(controller.u_s, dtype=float), u_low, u_high))
    if model.n_x == n_obs and (full or _identity_output(model, n_obs)):
        return MeasuredState()
    noisy = _noise_model_of(model)
    if noisy is not None and noisy.n_y == n_obs:
        kind = "kf" if bool(getattr(noisy, "is_linear", False)) else "ekf"
        return EstimatedState(make_estimator(kind, noisy), None, automatic=True)
    name = getattr(model, "name", type(model).__name__)
    raise IncompatibleError(
        f"run_closed_loop: the controller's model {name!r} has n_x={model.n_x} states but the plant measures "
        f"{n_obs} signal(s) ({'its state' if full else 'outputs'}); expected estimator=ic.make_estimator('ekf' or "
        f"'kf', model, data=...) for a model on the plant's state, a model on delay coordinates of the measured "
        f"outputs (identify(..., delays=d)), or one with its own noise model (identify('n4sid', ...))")
