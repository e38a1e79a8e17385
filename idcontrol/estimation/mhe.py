"""Moving-horizon estimation with CasADi/IPOPT (``make_estimator("mhe", ...)``).

At step k the estimator solves, over the window of the last ``N`` measurements
``y_{k-N+1} ... y_k`` (fewer at the start of an episode), for the states
``s_{k-N+1} ... s_k`` of the augmented model (physical state and disturbance, as the
EKF's) that minimise::

    ||s_{k-N+1} - s_bar||^2_{P_bar^-1}                       arrival cost
  + sum_j ||s_{j+1} - f(s_j, u_j)||^2_{Q^-1}                 process noise (soft dynamics)
  + sum_j ||y_j - H s_j||^2_{R^-1}                           measurement noise


subject to ``x_min <= x_j <= x_max`` (the ``x_min``/``x_max`` options), and returns
``s_k``.  The arrival cost ``(s_bar, P_bar)`` is the prior of the window's first state
from an EKF run alongside (the "filtering" arrival cost): for a linear model without
active bounds the problem is then the full-information one and its solution at the
window end is the Kalman filter's estimate, while the whole window is the
Rauch-Tung-Striebel smoothed trajectory over it.  What the window adds is the bounds
(and the nonlinear model's re-linearisation over the window in IPOPT's iterations).

The NLP is built once with fixed size N; its parameters (arrival cost, measurements,
inputs, and weights that switch off the slots not yet filled at the start of an
episode) are updated each step and the previous solution, shifted, warm-starts IPOPT.
The solver's status is checked every step: a failure returns the alongside EKF's
estimate clipped to the bounds (``fallback="ekf"``), never NaN.  ``P`` is the EKF's
posterior covariance.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import DataError, as_array, check_int, check_positive
from .base import Estimate, EstimatorOptions
from .ekf import ExtendedKalmanFilter

__all__ = ["MovingHorizonEstimator", "MHEOptions"]

# Q and P_bar are inverted for the weights; a singular one is regularised by this share of its largest diagonal
_INV_REG = 1e-9


@dataclass(frozen=True, eq=False)
class MHEOptions(EstimatorOptions):
    """Options of the MHE: those of :class:`EstimatorOptions` and

    Attributes
    ----------
    horizon : int
        Number N of measurements in the window (>= 1).
    x_min, x_max : array-like or None
        Bounds on the physical state estimates, shape (n_x,) (``-inf``/``inf`` for none).
    max_iter : int
        IPOPT iteration limit per step.
    tol : float
        IPOPT convergence tolerance.
    """

    horizon: int = 10
    x_min: Any = None
    x_max: Any = None
    max_iter: int = 100
    tol: float = 1e-7

    def _validate(self, where: str) -> None:
        super()._validate(where)
        check_int(where, "horizon", self.horizon, 1)
        check_int(where, "max_iter", self.max_iter, 1)
        check_positive(where, "tol", self.tol)


class MovingHorizonEstimator(ExtendedKalmanFilter):
    """Moving-horizon estimator (module docstring).

    Attributes
    ----------
    horizon : int
    x_min, x_max : ndarray, shape (n_x,)
    window : ndarray, shape (m, n_z + n_d)
        The last solution over the window (m <= N slots filled), oldest first.
    """

    name = "mhe"
    Options = MHEOptions

    def _setup(self) -> None:
        super()._setup()
        import casadi as ca
        o, n_s, n_y, n_u = self.options, self.n_s, self.n_y, self.n_u
        N = self.horizon = int(o.horizon)
        inf = np.full(self.n_x, np.inf)
        self.x_min = -inf if o.x_min is None else as_array(f"{self._where}: x_min", o.x_min, shape=(self.n_x,),
                                                            finite=False)
        self.x_max = inf if o.x_max is None else as_array(f"{self._where}: x_max", o.x_max, shape=(self.n_x,),
                                                           finite=False)
        if np.any(np.isnan(self.x_min)) or np.any(np.isnan(self.x_max)) or np.any(self.x_min > self.x_max):
            raise DataError(f"{self._where}: expected x_min <= x_max, received x_min = {self.x_min.tolist()}, "
                            f"x_max = {self.x_max.tolist()}")
        Q_inv = _inverse(self.Q)

        # --- decision variables: the states of the window's slots, oldest first
        S = ca.SX.sym("S", n_s, N)
        # --- parameters: arrival cost, measurements, inputs, slot weights
        s_bar = ca.SX.sym("s_bar", n_s)
        W = ca.SX.sym("W", n_s, n_s)                 # P_bar^-1
        Y = ca.SX.sym("Y", n_y, N)
        U = ca.SX.sym("U", n_u, max(N - 1, 1))
        a = ca.SX.sym("a", N)                         # arrival weight (also pins the unfilled slots)
        b = ca.SX.sym("b", max(N - 1, 1))             # dynamics weight of link j -> j+1
        c = ca.SX.sym("c", N)                         # measurement weight
        # --- objective
        Qi, Ri, H = ca.DM(Q_inv), ca.DM(self._R_inv), ca.DM(self.H)
        J = 0
        for j in range(N):
            e = S[:, j] - s_bar
            v = Y[:, j] - ca.mtimes(H, S[:, j])
            J += a[j] * ca.mtimes([e.T, W, e]) + c[j] * ca.mtimes([v.T, Ri, v])
            if j + 1 < N:
                w = S[:, j + 1] - self.step_function(S[:, j], U[:, j])[0]
                J += b[j] * ca.mtimes([w.T, Qi, w])
        p = ca.vertcat(s_bar, ca.vec(W), ca.vec(Y), ca.vec(U), a, b, c)
        opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                "ipopt.max_iter": int(o.max_iter), "ipopt.tol": float(o.tol),
                # the bounds are the point of the MHE: no relaxation beyond them
                "ipopt.bound_relax_factor": 0.0}
        self._solver = ca.nlpsol(f"{self.name}_nlp", "ipopt", {"x": ca.vec(S), "p": p, "f": J}, opts)
        # --- bounds of the decision variables (x part bounded, d free)
        lo = np.concatenate([self.x_min, np.full(self.n_d, -np.inf)])
        hi = np.concatenate([self.x_max, np.full(self.n_d, np.inf)])
        self._lbx, self._ubx = np.tile(lo, N), np.tile(hi, N)
        self._n_links = max(N - 1, 1)

    def _reset(self) -> None:
        self._ys, self._us, self._priors = [], [], []
        self._guess: np.ndarray | None = None
        self.window = np.zeros((0, self.n_s))
        self._ekf: tuple[np.ndarray, np.ndarray] | None = None
        self._ekf_fresh = False

    def _clip(self, s: np.ndarray) -> np.ndarray:
        s = s.copy()
        s[:self.n_x] = np.clip(s[:self.n_x], self.x_min, self.x_max)
        return s

    def _update(self, y, u) -> Estimate:
        N, n_s = self.horizon, self.n_s
        # the EKF alongside: the arrival cost and the fallback
        self._ekf_fresh = False
        s_ekf, P_ekf = (self._s, self._P) if self._ekf is None else self._ekf
        post, s_prior, P_prior = self._filter(s_ekf, P_ekf, y, u)
        self._ekf, self._ekf_fresh = (post.s, post.P), True
        slid = len(self._ys) == N
        self._ys.append(y)
        self._priors.append((s_prior, P_prior))
        if u is not None:
            self._us.append(u)
        if slid:
            self._ys.pop(0)
            self._priors.pop(0)
            self._us.pop(0)
        m = len(self._ys)
        # --- parameters
        s_bar, P_bar = self._priors[0]
        Y = np.zeros((self.n_y, N))
        Y[:, :m] = np.array(self._ys).T
        U = np.zeros((self.n_u, self._n_links))
        if m > 1:
            U[:, :m - 1] = np.array(self._us).T
        a = np.r_[1.0, np.zeros(m - 1), np.ones(N - m)]
        b = np.r_[np.ones(m - 1), np.zeros(self._n_links - (m - 1))]
        c = np.r_[np.ones(m), np.zeros(N - m)]
        p = np.concatenate([s_bar, _inverse(P_bar).ravel(order="F"), Y.ravel(order="F"), U.ravel(order="F"),
                            a, b, c])
        # --- initial guess: the previous window shifted, the EKF's estimate in the new slot
        guess = np.tile(s_bar, (N, 1))
        if self._guess is not None:
            prev = self._guess[1:] if slid else self._guess
            guess[:len(prev)] = prev
        guess[m - 1] = post.s
        guess = np.clip(guess.ravel(), self._lbx, self._ubx)
        sol = self._solver(x0=guess, p=p, lbx=self._lbx, ubx=self._ubx)
        stats = self._solver.stats()
        S = np.array(sol["x"], dtype=float).reshape(N, n_s)
        ok = bool(stats.get("success", False)) and bool(np.all(np.isfinite(S[:m])))
        if ok:
            self._guess = S[:m].copy()
            self.window = S[:m].copy()
        return Estimate(s=S[m - 1], P=post.P, status=str(stats.get("return_status", "unknown")), success=ok,
                        iterations=int(stats.get("iter_count", 0)),
                        solver_time=float(stats.get("t_wall_total", 0.0)), innovation=post.innovation)

    def _fallback(self, y, u):
        if self._ekf_fresh and self._ekf is not None and np.all(np.isfinite(self._ekf[0])):
            return self._clip(self._ekf[0]), self._ekf[1].copy(), "ekf"
        return super()._fallback(y, u)


def _inverse(M: np.ndarray) -> np.ndarray:
    """``M^-1`` of a symmetric PSD matrix, regularised when it is singular."""
    n = M.shape[0]
    if n == 0:
        return M
    reg = _INV_REG * max(float(np.max(np.diag(M))), 1e-300)
    Mi = np.linalg.inv(M + reg * np.eye(n)) if np.linalg.eigvalsh(M).min() <= reg else np.linalg.inv(M)
    return 0.5 * (Mi + Mi.T)
