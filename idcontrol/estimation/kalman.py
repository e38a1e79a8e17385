"""The Kalman filter on a linear, lifted-linear or linearised model (``make_estimator("kf", ...)``).

The model the filter predicts with is

* a linear model's ``x_{k+1} = A x_k + B u_k + c`` as it is;
* a DMDc/EDMDc model (:class:`~idcontrol.models.LiftedLinearModel`) in its **lifted
  state**: ``z_{k+1} = A z_k + B u_k`` with the measurement ``y = C_meas C z`` (``C``
  the model's map from ``z`` to ``x``), so the filter runs on the same linear
  recursion a Koopman MPC predicts with, and ``x_hat = C z_hat``;
* any other model linearised once at ``(x_eq, u_eq)``, with its affine term
  ``f(x_eq, u_eq) - A x_eq - B u_eq`` kept (so ``x_eq`` need not be an equilibrium).

With ``steady_state=True`` the gain is the stationary one from python-control's
``dlqe`` (its predictor gain ``L = A K``; the filter uses ``K = P C'(C P C' + R)^-1``
with ``P`` the stationary prior covariance) and ``P`` stays the stationary posterior
covariance.  By default the covariance is propagated every step (the time-varying
filter, optimal from the prior ``P0`` on), which converges to that gain.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import IncompatibleError, check_bool
from ..models import LiftedLinearModel
from .base import Estimate, Estimator, EstimatorOptions

__all__ = ["KalmanFilter", "KalmanOptions"]


@dataclass(frozen=True, eq=False)
class KalmanOptions(EstimatorOptions):
    """Options of the Kalman filter: those of :class:`EstimatorOptions` and

    Attributes
    ----------
    steady_state : bool
        Use the stationary gain of ``control.dlqe`` instead of propagating the covariance.
    """

    steady_state: bool = False

    def _validate(self, where: str) -> None:
        super()._validate(where)
        check_bool(where, "steady_state", self.steady_state)


class KalmanFilter(Estimator):
    """Kalman filter (time-varying, or stationary with ``steady_state=True``); see the module docstring.

    Attributes
    ----------
    F, G : ndarray
        The augmented model ``s_{k+1} = F s_k + G u_k + c``.
    c : ndarray, shape (n_z + n_d,)
        Affine term (the linearisation's offset; zeros for a linear model without one).
    gain : ndarray, shape (n_z + n_d, n_y)
        The filter gain of the last update (the stationary one with ``steady_state``).
    """

    name = "kf"
    Options = KalmanOptions

    def _lifted_space(self) -> bool:
        return isinstance(self.model, LiftedLinearModel)

    def _setup(self) -> None:
        model = self.model
        self.F, self.G = self._linearised(self.x_eq, self.u_eq)
        c = np.zeros(self.n_s)
        if not self.lifted:
            A, B = self.F[:self.n_z, :self.n_z], self.G[:self.n_z]
            if getattr(model, "is_linear", False):
                c[:self.n_x] = np.asarray(getattr(model, "c", np.zeros(self.n_x)), dtype=float)
            else:
                f0 = np.asarray(model.predict(self.x_eq, self.u_eq), dtype=float)
                c[:self.n_x] = f0 - A @ self.x_eq - B @ self.u_eq
        if not np.all(np.isfinite(c)):
            raise IncompatibleError(f"{self._where}: the model's prediction at x_eq = {self.x_eq.tolist()}, "
                                    f"u_eq = {self.u_eq.tolist()} is not finite; choose another linearisation point")
        self.c = c
        self.gain = np.zeros((self.n_s, self.n_y))
        if self.options.steady_state:
            self._stationary()

    def _stationary(self) -> None:
        import control as ct
        try:
            L, P_prior, _ = ct.dlqe(self.F, np.eye(self.n_s), self.H, self.Q, self.R)
        except (ValueError, np.linalg.LinAlgError, ct.ControlArgument) as exc:
            raise IncompatibleError(f"{self._where}: steady_state=True: the stationary Kalman gain does not exist "
                                    f"for this model and these covariances (control.dlqe: {exc}); expected "
                                    f"(A, C) detectable and (A, Q^1/2) stabilisable, or use "
                                    f"steady_state=False") from None
        P_prior = np.asarray(P_prior, dtype=float)
        S = self.H @ P_prior @ self.H.T + self.R
        self.gain = np.linalg.solve(S, self.H @ P_prior).T
        self.predictor_gain = np.asarray(L, dtype=float)
        self.P_prior_stationary = P_prior
        I_KH = np.eye(self.n_s) - self.gain @ self.H
        self.P_stationary = I_KH @ P_prior @ I_KH.T + self.gain @ self.R @ self.gain.T

    def _step(self, s, u):
        return self.F @ s + self.G @ u + self.c, self.F

    def _prior_model(self, s0):
        return self.F

    def _update(self, y, u) -> Estimate:
        s, P = self._s, self._P
        if u is not None:
            s, F = self._step(s, u)
            P = F @ P @ F.T + self.Q
        innovation = y - self.H @ s
        if self.options.steady_state:
            return Estimate(s=s + self.gain @ innovation, P=self.P_stationary, innovation=innovation)
        return _correct(self, s, P, y, innovation)


def _correct(est: Estimator, s, P, y, innovation) -> Estimate:
    """Measurement update of ``(s, P)`` with the linear measurement ``y = H s + v`` (Joseph form)."""
    H, R = est.H, est.R
    S = H @ P @ H.T + R
    K = np.linalg.solve(S, H @ P).T
    est.gain = K
    I_KH = np.eye(est.n_s) - K @ H
    P_post = I_KH @ P @ I_KH.T + K @ R @ K.T
    return Estimate(s=s + K @ innovation, P=P_post, innovation=innovation)
