"""The extended Kalman filter on any model's one-step map (``make_estimator("ekf", ...)``).

The prediction is the model's own one-step map ``x_{k+1} = f(x_k, u_k)`` (with input
disturbances, ``f(x_k, u_k + E_in d_k)``), and the covariance is propagated with its
Jacobian, exact from CasADi (``model.casadi_step()``: every idcontrol model has one,
the lifted DMDc/EDMDc models as ``C (A lift(x) + B u)`` on the physical state).  The
measurement ``y = C x (+ d)`` is linear, so the correction is the Kalman one.  On a
linear model the EKF is the (time-varying) Kalman filter.
"""

from __future__ import annotations

import numpy as np

from ..errors import IncompatibleError
from .base import Estimate, Estimator, EstimatorOptions
from .kalman import _correct

__all__ = ["ExtendedKalmanFilter"]


class ExtendedKalmanFilter(Estimator):
    """Extended Kalman filter (module docstring); options: :class:`~idcontrol.estimation.EstimatorOptions`."""

    name = "ekf"
    Options = EstimatorOptions

    def _setup(self) -> None:
        import casadi as ca
        try:
            f = self.model.casadi_step()
        except (NotImplementedError, TypeError, ValueError, RuntimeError) as exc:
            raise IncompatibleError(f"{self._where}: the model has no CasADi one-step map (casadi_step: {exc}); "
                                    f"expected an idcontrol model") from None
        s, u = ca.SX.sym("s", self.n_s), ca.SX.sym("u", self.n_u)
        x, d = s[:self.n_x], s[self.n_x:]
        E_in = ca.DM(self.E_in)
        x_next = f(x, u + ca.mtimes(E_in, d)) if len(self.disturbance_inputs) else f(x, u)
        s_next = ca.vertcat(x_next, d)
        #: the augmented one-step map and its Jacobian, (s, u) -> (s_next, F)
        self.step_function = ca.Function(f"{self.name}_step", [s, u], [s_next, ca.jacobian(s_next, s)],
                                         ["s", "u"], ["s_next", "F"])
        self.gain = np.zeros((self.n_s, self.n_y))

    def _step(self, s, u):
        s_next, F = self.step_function(s, u)
        return np.array(s_next, dtype=float).reshape(-1), np.array(F, dtype=float).reshape(self.n_s, self.n_s)

    def _filter(self, s, P, y, u) -> tuple[Estimate, np.ndarray, np.ndarray]:
        """One EKF step from ``(s, P)``: the posterior and the prior ``(s_prior, P_prior)``."""
        if u is not None:
            s, F = self._step(s, u)
            P = F @ P @ F.T + self.Q
        return _correct(self, s, P, y, y - self.H @ s), s, P

    def _update(self, y, u) -> Estimate:
        return self._filter(self._s, self._P, y, u)[0]
