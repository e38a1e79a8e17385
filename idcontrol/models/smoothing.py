"""State smoothing of noisy training data before a regression (``identify("edmdc", denoise=...)``).

Least squares on noisy snapshots is biased because the *regressors* carry the
measurement noise (errors in variables); the bias grows with the noise variance.
Replacing the measured states by smoothed ones shrinks that variance, hence the bias.

* :func:`rts_smooth` -- the Rauch-Tung-Striebel (fixed-interval Kalman) smoother of each
  trajectory on a one-step model ``x_{k+1} = f(x_k, u_k) + w_k`` with the whole state
  measured, ``y_k = x_k + v_k``.  With a linear ``f`` it is the exact RTS smoother (the
  minimiser of the Gaussian negative log-likelihood of the states given all
  measurements); with a nonlinear one it is the extended smoother, linearised at the
  filtered estimates.  The recorded inputs enter as known: closed-loop inputs are
  functions of past measurements and an independent dither, so the filter stays the
  conditional mean.  The prior of the first state is the data's mean and spread.  A
  transition flagged ``clipped`` (the plant hit a limit) is not the smooth dynamics:
  the prediction across it is dropped and the state restarts from that prior.
* :func:`savgol_smooth` -- a Savitzky-Golay filter (``scipy.signal.savgol_filter``) of
  each state, a model-free baseline.

:func:`noise_covariances` estimates the smoother's ``R`` (measurement noise) and ``Q``
(process noise) from the data and the model, the way
:mod:`idcontrol.estimation.covariance` does for an estimator (that module is a layer up
and cannot be imported here).  ``R`` comes from the lag-one autocovariance of the
one-step residuals ``r_k = y_{k+1} - f(y_k, u_k) = w_k + v_{k+1} - A_k v_k``:
``E[r_{k+1} r_k'] = -A R``.  ``Q`` is the residuals' second moment less the measurement
noise they carry, ``R + A R A'``.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.linalg

from ..data import Trajectory, as_trajectories

__all__ = ["SmootherNoise", "noise_covariances", "rts_smooth", "savgol_smooth", "second_difference_noise_std"]

# 1 / Phi^-1(3/4): the MAD of a Gaussian sample times this is its standard deviation
_MAD_TO_STD = 1.482602218505602
# the floor of Q's diagonal, relative to the residuals' second moment
_Q_FLOOR = 1e-3
# ... and at least this, relative to the largest variance of a state in the data
_Q_ABS_FLOOR = 1e-12
# at most this many Jacobians per trajectory for the mean one-step Jacobian
_N_JACOBIANS = 50


@dataclasses.dataclass(frozen=True, eq=False)
class SmootherNoise:
    """The noise covariances a smoother runs with.

    Attributes
    ----------
    Q : ndarray, shape (n_x, n_x)
        Process noise of the one-step model.
    R : ndarray, shape (n_x, n_x)
        Measurement noise of the state (diagonal, positive semidefinite).
    """

    Q: np.ndarray
    R: np.ndarray


def second_difference_noise_std(data) -> np.ndarray:
    """Per-state measurement-noise standard deviation from second differences (MAD).

    For a signal sampled fast compared with its dynamics, ``y_{k+1} - 2 y_k + y_{k-1}``
    is almost only noise, of variance ``6 sigma^2`` (an upper bound when the input
    switches every step).

    Parameters
    ----------
    data : Trajectory or list of Trajectory

    Returns
    -------
    ndarray, shape (n_x,)
        Zeros when no trajectory has 3 samples.
    """
    trajs = as_trajectories(data)
    diffs = [np.diff(tr.x, n=2, axis=0) for tr in trajs if tr.x.shape[0] >= 3]
    if not diffs:
        return np.zeros(trajs[0].n_x)
    d2 = np.concatenate(diffs)
    mad = np.median(np.abs(d2 - np.median(d2, axis=0)), axis=0)
    return _MAD_TO_STD * mad / np.sqrt(6.0)


def noise_covariances(data, step, jacobian, *, max_noise_std=None) -> SmootherNoise:
    """``Q`` and ``R`` of a smoother on the one-step model ``step``, estimated from ``data``.

    ``R = diag(R_j)`` solves ``Gamma_1 = -A diag(R)`` column by column in the least
    squares sense (``Gamma_1`` the lag-one covariance of the one-step residuals over
    consecutive transitions that did not hit a limit, ``A`` the mean Jacobian).  A state
    whose estimate is not positive shows no measurement noise and gets ``R_j = 0``: it is
    not smoothed (noise-free data stays as it is).  ``Q`` is the residuals' second moment
    ``M`` less ``R + mean_k A_k R A_k'``, made positive semidefinite, plus a floor on its
    diagonal: ``1e-3 M_ii``, at least ``1e-12`` times the largest variance of a state.

    Parameters
    ----------
    data : Trajectory or list of Trajectory
        The measured data.
    step : callable
        ``step(X (N, n_x), U (N, n_u)) -> (N, n_x)``, the model's one-step prediction.
    jacobian : callable
        ``jacobian(x (n_x,), u (n_u,)) -> (n_x, n_x)``, its Jacobian in ``x``.
    max_noise_std : array-like, shape (n_x,), optional
        An upper bound on each state's measurement-noise standard deviation (for instance
        the second-difference estimate, :func:`second_difference_noise_std`): a lag-one
        estimate above it is refuted (a model error correlated in time can inflate it) and
        replaced by the bound.

    Returns
    -------
    SmootherNoise
    """
    trajs = as_trajectories(data)
    n_x = trajs[0].n_x
    lag, n_pairs, res, jac = np.zeros((n_x, n_x)), 0, [], []
    for tr in trajs:
        r = tr.x[1:] - step(tr.x[:-1], tr.u)
        ok = ~tr.clipped
        res.append(r[ok])
        pair = ok[1:] & ok[:-1]
        lag += r[1:][pair].T @ r[:-1][pair]
        n_pairs += int(pair.sum())
        idx = np.flatnonzero(ok)
        if len(idx):
            for k in idx[np.unique(np.linspace(0, len(idx) - 1, min(len(idx), _N_JACOBIANS)).astype(int))]:
                jac.append(jacobian(tr.x[k], tr.u[k]))
    r = np.concatenate(res)
    A_mean = np.mean(jac, axis=0) if jac else np.eye(n_x)
    var = np.zeros(n_x)
    if n_pairs:
        G = lag / n_pairs
        var = -np.einsum("ij,ij->j", A_mean, G) / np.maximum(np.einsum("ij,ij->j", A_mean, A_mean), 1e-300)
    var = np.maximum(var, 0.0)
    if max_noise_std is not None:
        var = np.minimum(var, np.square(np.asarray(max_noise_std, dtype=float)))
    R = np.diag(var)
    M = r.T @ r / max(len(r), 1)
    carried = R + (np.mean([J @ R @ J.T for J in jac], axis=0) if jac else R)
    w, V = np.linalg.eigh(0.5 * ((M - carried) + (M - carried).T))
    # the floor keeps a little trust in the measurements; its absolute part (relative to the
    # states' spread) keeps Q definite when the model reproduces noise-free data exactly
    spread = np.var(np.concatenate([tr.x for tr in trajs]), axis=0)
    floor = np.maximum(_Q_FLOOR * np.diag(M), _Q_ABS_FLOOR * max(float(np.max(spread)), 1e-300))
    Q = (V * np.maximum(w, 0.0)) @ V.T + np.diag(floor)
    return SmootherNoise(Q=0.5 * (Q + Q.T), R=R)


def rts_smooth(data, step, jacobian, noise: SmootherNoise) -> list[Trajectory]:
    """The Rauch-Tung-Striebel smoothed states of each trajectory (module docstring).

    Parameters
    ----------
    data : Trajectory or list of Trajectory
        The measured states ``y_k = x_k + v_k`` and the inputs.
    step : callable
        ``step(X (N, n_x), U (N, n_u)) -> (N, n_x)``, the one-step model.
    jacobian : callable
        ``jacobian(x (n_x,), u (n_u,)) -> (n_x, n_x)``, its Jacobian in ``x``.
    noise : SmootherNoise
        Process and measurement noise (:func:`noise_covariances`).  ``Q`` must be
        positive definite.

    Returns
    -------
    list of Trajectory
        The trajectories with their states replaced by the smoothed ones (inputs,
        flags, names and metadata kept).
    """
    trajs = as_trajectories(data)
    X = np.concatenate([tr.x for tr in trajs])
    prior = (X.mean(axis=0), np.diag(X.var(axis=0) + np.diag(noise.R)))
    return [dataclasses.replace(tr, x=_rts_one(tr, step, jacobian, noise.Q, noise.R, prior)) for tr in trajs]


def _rts_one(tr, step, jacobian, Q, R, prior):
    n, n_x = tr.x.shape
    eye = np.eye(n_x)
    xf, Pf = np.empty((n, n_x)), np.empty((n, n_x, n_x))
    xp, Pp = np.empty((n, n_x)), np.empty((n, n_x, n_x))
    F = np.zeros((max(n - 1, 0), n_x, n_x))
    for k in range(n):
        if k == 0 or tr.clipped[k - 1]:
            xp[k], Pp[k] = prior
        else:
            F[k - 1] = jacobian(xf[k - 1], tr.u[k - 1])
            xp[k] = step(xf[k - 1][None], tr.u[k - 1][None])[0]
            Pp[k] = F[k - 1] @ Pf[k - 1] @ F[k - 1].T + Q
        K = scipy.linalg.solve(Pp[k] + R, Pp[k], assume_a="pos").T
        xf[k] = xp[k] + K @ (tr.x[k] - xp[k])
        IK = eye - K
        Pf[k] = IK @ Pp[k] @ IK.T + K @ R @ K.T          # Joseph form
    xs = xf.copy()
    for k in range(n - 2, -1, -1):
        if tr.clipped[k]:
            continue  # no prediction across a limit: the filtered estimate stands
        G = scipy.linalg.solve(Pp[k + 1], F[k] @ Pf[k], assume_a="pos").T
        xs[k] = xf[k] + G @ (xs[k + 1] - xp[k + 1])
    return xs


def savgol_smooth(data, window: int, polyorder: int = 2) -> list[Trajectory]:
    """Each state filtered by a Savitzky-Golay filter of ``window`` samples.

    Parameters
    ----------
    data : Trajectory or list of Trajectory
        Every trajectory has at least ``window`` samples (checked by the caller).
    window : int
        Odd window length, greater than ``polyorder``.
    polyorder : int
        Degree of the local polynomial.

    Returns
    -------
    list of Trajectory
    """
    from scipy.signal import savgol_filter
    return [dataclasses.replace(tr, x=savgol_filter(tr.x, window, polyorder, axis=0, mode="interp"))
            for tr in as_trajectories(data)]
