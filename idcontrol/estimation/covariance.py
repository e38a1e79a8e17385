"""Noise covariances of an estimator: validation and the default taken from data.

An estimator weighs the model against the measurement with two covariances: the
process noise ``Q_w`` (what the model gets wrong in one step, in the estimator's
state: the lifted state ``z`` for a Kalman filter on a DMDc/EDMDc model, else ``x``)
and the measurement noise ``R_v`` (of ``y = C x + v``).  Given as options they are
checked here (:func:`check_covariance`); left out, they are estimated from the data
the model was identified on (``data=``), because the models do not keep their
training residuals:

* ``R_v`` -- the measurement noise, from the **lag-one autocovariance of the model's
  one-step residuals** on the physical state.  With white measurement noise ``v`` of
  covariance ``R`` on the data, ``r_k = x_{k+1} - f(x_k, u_k) = w_k + v_{k+1} - A_k v_k``
  (to first order), so ``E[r_{k+1} r_k'] = -A R``: ``R`` is the diagonal of
  ``-A^-1 Gamma_1`` (``A`` the mean one-step Jacobian on the data, ``Gamma_1`` the
  residuals' lag-one covariance within each trajectory, over consecutive transitions
  that did not hit a limit).  Where that diagonal is not positive (a model error
  correlated in time outweighs the noise), the component falls back on the second
  differences of the measured state: for a signal sampled fast compared with its
  dynamics, ``y_{k+1} - 2 y_k + y_{k-1}`` is almost only noise, of variance
  ``6 sigma^2``, and its median absolute deviation gives ``sigma = 1.4826 MAD / sqrt(6)``
  (an upper bound when the input switches every step).  Either estimate is checked
  against the residuals, which it must fit in: an estimate above twice
  ``M_ii / (1 + A_ii^2)`` is refuted by the data and replaced by half that bound
  (:func:`_consistent_with_residuals`).  ``R_v = C diag(sigma^2) C'``.
* ``Q_w`` -- the model's **one-step residuals** ``r_k = s_{k+1} - f(s_k, u_k)`` on the
  data (``s = lift(x)`` for the lifted filter), whose second moment ``M = mean r r'``
  holds the model error *and* the measurement noise carried by ``s_k`` and ``s_{k+1}``,
  ``N = R_s + mean_k A_k R_s A_k'`` (``A_k`` the one-step Jacobian at the data point,
  ``R_s`` the measurement noise mapped into the estimator's state).  ``Q_w`` is ``M - N``
  made positive semidefinite (eigenvalues clipped at zero) plus a floor of
  ``1e-3 M_ii`` on its diagonal, so a perfect model still keeps a little trust in the
  measurements.
* ``Q_d`` -- the random-walk covariance of a disturbance state: ``(0.01 s_i)^2`` per
  channel, with ``s_i`` the standard deviation of the input (input disturbance) or of
  the measured output (output disturbance) in the data.

Without ``data`` the defaults are scale-based and documented as such: ``R_v =
1e-4 I`` (a measurement good to 0.01 state units), ``Q_w = 1e-6 I`` and ``Q_d = 1e-4 I``.
Pass the covariances (or ``data=``) for anything better.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..data import as_trajectories, stack_transitions
from ..errors import DataError, ShapeError, check_covariance
from ..models.delays import delay_trajectory
from ..models.reconstruct import ReconstructOptions, reconstruct_states
from ..models.smoothing import second_difference_noise_std

__all__ = ["check_covariance", "NoiseCovariances", "covariances_from_data", "default_covariances",
           "DEFAULT_R_V", "DEFAULT_Q_W", "DEFAULT_Q_D"]

#: scale-based defaults (no data): variance per component, in the model's units
DEFAULT_R_V = 1e-4
DEFAULT_Q_W = 1e-6
DEFAULT_Q_D = 1e-4

# the floor of Q_w's diagonal, relative to the residuals' second moment
_Q_FLOOR = 1e-3
# the disturbance random walk per step, relative to the signal's standard deviation
_D_SCALE = 1e-2


@dataclass(frozen=True, eq=False)
class NoiseCovariances:
    """Default noise covariances of an estimator and where they came from.

    Attributes
    ----------
    Q_w : ndarray, shape (n_z, n_z)
        Process noise of the model part of the estimator's state.
    R_x : ndarray, shape (n_x, n_x)
        Measurement noise of the full state (``R_v = C R_x C'``).
    Q_d : ndarray, shape (n_d, n_d)
        Random walk of the disturbance state (empty without a disturbance model).
    source : {"data", "default"}
    """

    Q_w: np.ndarray
    R_x: np.ndarray
    Q_d: np.ndarray
    source: str


def default_covariances(n_z: int, n_x: int, n_d: int) -> NoiseCovariances:
    """The scale-based defaults used without data (module docstring)."""
    return NoiseCovariances(Q_w=DEFAULT_Q_W * np.eye(n_z), R_x=DEFAULT_R_V * np.eye(n_x),
                            Q_d=DEFAULT_Q_D * np.eye(n_d), source="default")


def measurement_noise_std(data) -> np.ndarray:
    """Per-state standard deviation of the measurement noise in ``data`` (second differences, MAD).

    The same estimate as :func:`idcontrol.models.smoothing.second_difference_noise_std`
    (which EDMDc's ``denoise`` uses), with an error for data too short to give one.

    Returns
    -------
    ndarray, shape (n_x,)
    """
    if not any(tr.x.shape[0] >= 3 for tr in as_trajectories(data)):
        raise DataError("data: expected trajectories of at least 3 samples to estimate the measurement noise, "
                        "received shorter ones")
    return second_difference_noise_std(data)


def covariances_from_data(where: str, model, data, *, lifted: bool, disturbance: str | None,
                          C: np.ndarray, inputs=None, outputs=None) -> NoiseCovariances:
    """Noise covariances estimated from the data the model was identified on (module docstring).

    Parameters
    ----------
    where : str
        The caller, for error messages.
    model : Model
    data : Trajectory or list of Trajectory
        Measured like the plant will be (its states are measurements); for a model on
        delay coordinates or on reconstructed states, its outputs (turned into the delay
        states, or rebuilt as the model was fitted).
    lifted : bool
        Estimate ``Q_w`` in the lifted state of a ``LiftedLinearModel``.
    disturbance : {"input", "output", "input_output", None}
    C : ndarray, shape (n_y, n_x)
        Measurement matrix (for the output-disturbance scale).
    inputs, outputs : sequence of int, optional
        With ``"input_output"``: the inputs and the outputs that carry a disturbance.
    """
    try:
        trajs = as_trajectories(data)
    except DataError as exc:
        raise DataError(f"{where}: data: {exc}") from None
    first = trajs[0]
    coords = getattr(model, "delays", None)
    rebuilt = getattr(model, "info", {}).get("reconstructed")
    if not first.has_state and coords is not None and hasattr(coords, "window"):
        # a model on delay coordinates: its state is made of the measured outputs and the inputs
        trajs = [delay_trajectory(tr, coords.delays) for tr in trajs]
        first = trajs[0]
    elif not first.has_state and isinstance(rebuilt, dict):
        # a model on reconstructed states: the states rebuilt from the outputs as it was fitted on them
        opts = ReconstructOptions(window=rebuilt["window"], polyorder=rebuilt["polyorder"], rates=rebuilt["rates"],
                                  velocities=dict(rebuilt["names"]) or None)
        trajs = reconstruct_states(trajs, opts)
        first = trajs[0]
    if not first.has_state:
        raise DataError(f"{where}: data: expected trajectories of the model's state (n_x={model.n_x}) to estimate "
                        f"the noise covariances from, received outputs only ({', '.join(first.output_names)}); "
                        f"pass Q_w and R_v")
    if (first.n_x, first.n_u) != (model.n_x, model.n_u):
        raise ShapeError(f"{where}: data: expected trajectories with n_x={model.n_x}, n_u={model.n_u} like the "
                         f"model, received n_x={first.n_x}, n_u={first.n_u}")
    X, U, Y = stack_transitions(trajs, keep_clipped=False)
    if X.shape[0] < 3:
        raise DataError(f"{where}: data: expected at least 3 transitions to estimate the noise covariances, "
                        f"received {X.shape[0]}")
    A_mean = _mean_jacobian(model, X, U)
    R_x = np.diag(_noise_variance(model, trajs, A_mean))
    if lifted:
        Z, Zn = model.lift(X), model.lift(Y)
        resid = Zn - (Z @ model.A.T + U @ model.B.T)
        J = _lift_jacobians(model, X)
        R_s = np.einsum("kij,jl,kml->im", J, R_x, J) / len(J)
        A = np.asarray(model.A, dtype=float)
        noise = R_s + A @ R_s @ A.T
    else:
        resid = Y - model.predict(X, U)
        R_s = R_x
        noise = R_s + _mean_propagated(model, X, U, R_s)
    if not np.all(np.isfinite(resid)):
        raise DataError(f"{where}: data: the model's one-step prediction is not finite on the data; pass Q_w")
    M = resid.T @ resid / len(resid)
    w, V = np.linalg.eigh(0.5 * ((M - noise) + (M - noise).T))
    Q_w = (V * np.maximum(w, 0.0)) @ V.T + np.diag(_Q_FLOOR * np.diag(M))
    if disturbance == "input":
        inputs, outputs = range(model.n_u), ()
    elif disturbance == "output":
        inputs, outputs = (), range(C.shape[0])
    elif disturbance is None:
        inputs, outputs = (), ()
    u_std = np.std(np.concatenate([tr.u for tr in trajs]), axis=0)
    y_std = np.std(np.concatenate([tr.x for tr in trajs]) @ C.T, axis=0)
    scale = np.concatenate([u_std[list(inputs)], y_std[list(outputs)]])
    n_d = scale.size
    scale = np.where(scale > 0, scale, 1.0)
    Q_d = np.diag((_D_SCALE * scale) ** 2).reshape(n_d, n_d)
    return NoiseCovariances(Q_w=0.5 * (Q_w + Q_w.T), R_x=R_x, Q_d=Q_d, source="data")


def _noise_variance(model, trajs, A_mean) -> np.ndarray:
    """Per-state measurement noise variance: lag-one residual autocovariance, else second differences."""
    lag, n_pairs = np.zeros((model.n_x, model.n_x)), 0
    for tr in trajs:
        if tr.n_steps < 2:
            continue
        r = tr.x[1:] - model.predict(tr.x[:-1], tr.u)
        finite = np.all(np.isfinite(r), axis=1)
        # consecutive transitions, neither at a limit of the plant
        ok = ~tr.clipped[1:] & ~tr.clipped[:-1] & finite[1:] & finite[:-1]
        lag += r[1:][ok].T @ r[:-1][ok]
        n_pairs += int(ok.sum())
    var = np.full(model.n_x, -1.0)
    if n_pairs:
        try:
            var = np.diag(-np.linalg.solve(A_mean, lag / n_pairs)).copy()
        except np.linalg.LinAlgError:
            pass
    fallback = measurement_noise_std(trajs) ** 2
    var = np.where(var > 0, var, fallback)
    return _consistent_with_residuals(model, trajs, A_mean, var)


def _consistent_with_residuals(model, trajs, A_mean, var) -> np.ndarray:
    """``var`` capped where the model's one-step residuals are too small to hold that much noise.

    White measurement noise of variance ``R`` puts at least ``R_ii + A_ii^2 R_ii`` into the
    variance ``M_ii`` of the one-step residual ``r = w + v_{k+1} - A v_k`` of state ``i``,
    so ``R_ii <= b_i = M_ii / (1 + A_ii^2)``.  On noisy data a good estimate sits just
    below that bound (or a little above it, by sampling error); an estimate above
    ``2 b_i`` is refuted by the data.  That happens on noise-free data, where the
    second-difference fallback counts a fast-changing signal as noise (by a factor of
    about 1e6 on the pendulum's closed-loop data).  There the data cannot split the
    residual between model error and noise, and half of the bound is taken as noise,
    ``R_ii = b_i / 2``: the model error keeps about half of the residual, and the filter
    keeps following the measurement when the plant differs from the data's.
    """
    resid = []
    for tr in trajs:
        if tr.n_steps < 1:
            continue
        r = tr.x[1:] - model.predict(tr.x[:-1], tr.u)
        ok = ~tr.clipped & np.all(np.isfinite(r), axis=1)
        resid.append(r[ok])
    if not resid or not sum(len(r) for r in resid):
        return var
    r = np.concatenate(resid)
    M = np.mean(r * r, axis=0)
    bound = M / (1.0 + np.diag(A_mean) ** 2)
    return np.where(var > 2.0 * bound, 0.5 * bound, var)


def _mean_jacobian(model, X, U) -> np.ndarray:
    """The one-step map's Jacobian in ``x`` averaged over (at most 200 of) the data points."""
    idx = np.unique(np.linspace(0, len(X) - 1, min(len(X), 200)).astype(int))
    return np.mean([model.linearize(X[k], U[k])[0] for k in idx], axis=0)


def _mean_propagated(model, X, U, R):
    """``mean_k A_k R A_k'`` with ``A_k`` the one-step Jacobian at each data point."""
    A = getattr(model, "A", None)
    if getattr(model, "is_linear", False) and A is not None and np.shape(A) == (model.n_x, model.n_x):
        A = np.asarray(A, dtype=float)
        return A @ R @ A.T
    total = np.zeros_like(R)
    # the Jacobians at a subsample: the mean of a smooth function needs few points
    idx = np.unique(np.linspace(0, len(X) - 1, min(len(X), 200)).astype(int))
    for k in idx:
        Ak, _ = model.linearize(X[k], U[k])
        total += Ak @ R @ Ak.T
    return total / len(idx)


def _lift_jacobians(model, X):
    """Jacobians ``d lift / d x`` at (at most 200 of) the rows of ``X``, shape (n_points, n_z, n_x)."""
    import casadi as ca
    x = ca.SX.sym("x", model.n_x)
    jac = ca.Function("lift_jac", [x], [ca.jacobian(model.casadi_lift()(x), x)])
    idx = np.unique(np.linspace(0, len(X) - 1, min(len(X), 200)).astype(int))
    return np.array([np.array(jac(X[k]), dtype=float) for k in idx])
