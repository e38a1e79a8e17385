"""Discrete Riccati solutions that never crash: LQR gains and MPC terminal costs.

An identified model can have modes that no input reaches on or outside the unit
circle (a lifted model in redundant coordinates has a constant observable with
eigenvalue 1; a badly identified model may be unstabilisable).  Then the discrete
algebraic Riccati equation has no stabilising solution, and ``control.dare`` raises.
:func:`riccati` falls back, with a warning, to the Riccati solution of the discounted
problem (``sqrt(gamma) A``, ``sqrt(gamma) B``: every unit-circle mode becomes strictly
stable, so the solution exists), and as a last resort to a scaled ``Q`` with zero gain.

:func:`riccati_update` is the same solution for a slightly changed model (an online
refit): Hewer's iteration from the previous gain, with :func:`riccati` as the last
resort.  This module is the only Riccati solver of the package.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from ..errors import ControllerWarning

__all__ = ["RiccatiSolution", "riccati", "riccati_update", "lyapunov", "RiccatiWarning"]

_DISCOUNTS = (0.999, 0.99, 0.95, 0.9)
#: terminal weight of the last resort, in multiples of Q (a horizon's worth of stage cost)
_Q_SCALE = 10.0


class RiccatiWarning(ControllerWarning):
    """The model's linearisation has no stabilising Riccati solution; a fallback is used."""


@dataclass(frozen=True)
class RiccatiSolution:
    """Solution of ``min sum x'Qx + u'Ru`` for ``x+ = A x + B u``.

    Attributes
    ----------
    P : ndarray, shape (n, n)
        Cost-to-go matrix (symmetric PSD): the MPC terminal weight.
    K : ndarray, shape (n_u, n)
        Gain of ``u = -K x``.
    method : str
        ``"dare"`` (stabilising solution), ``"discounted(gamma)"`` or ``"scaled_Q"``.
    """

    P: np.ndarray
    K: np.ndarray
    method: str

    @property
    def exact(self) -> bool:
        """True when the stabilising solution of the undiscounted problem was found."""
        return self.method == "dare"


def _dare(A, B, Q, R):
    import control
    X, _, G = control.dare(A, B, Q, R)
    X, G = np.asarray(X, dtype=float), np.asarray(G, dtype=float)
    if not (np.all(np.isfinite(X)) and np.all(np.isfinite(G))):
        raise np.linalg.LinAlgError("non-finite Riccati solution")
    X = 0.5 * (X + X.T)
    if np.linalg.eigvalsh(X).min() < -1e-8 * max(1.0, np.abs(X).max()):
        raise np.linalg.LinAlgError("Riccati solution is not positive semidefinite")
    return X, G


def riccati(A, B, Q, R, *, where: str = "riccati") -> RiccatiSolution:
    """Stabilising solution of the discrete algebraic Riccati equation, or a fallback.

    Parameters
    ----------
    A : array-like, shape (n, n)
    B : array-like, shape (n, n_u)
    Q : array-like, shape (n, n), symmetric PSD
    R : array-like, shape (n_u, n_u), symmetric PD
    where : str
        Named in the warning when a fallback is used.

    Returns
    -------
    RiccatiSolution
    """
    A, B = np.asarray(A, dtype=float), np.asarray(B, dtype=float)
    Q, R = np.asarray(Q, dtype=float), np.asarray(R, dtype=float)
    Q, R = 0.5 * (Q + Q.T), 0.5 * (R + R.T)
    n_u = B.shape[1]
    try:
        X, G = _dare(A, B, Q, R)
        # python-control returns the stabilising solution; check it (it is what the MPC
        # equivalence with LQR rests on).
        if np.max(np.abs(np.linalg.eigvals(A - B @ G))) < 1.0:
            return RiccatiSolution(X, G, "dare")
        reason = "the closed loop A - B K is not stable"
    except (np.linalg.LinAlgError, ValueError, ArithmeticError) as exc:
        reason = str(exc) or type(exc).__name__
    for gamma in _DISCOUNTS:
        s = np.sqrt(gamma)
        try:
            X, G = _dare(s * A, s * B, Q, R)
        except (np.linalg.LinAlgError, ValueError, ArithmeticError):
            continue
        warnings.warn(f"{where}: no stabilising Riccati solution for the model's linearisation ({reason}), "
                      f"e.g. uncontrollable modes on the unit circle; using the discounted problem "
                      f"(gamma = {gamma}) for the terminal cost and gain", RiccatiWarning, stacklevel=3)
        return RiccatiSolution(X, G, f"discounted({gamma})")
    warnings.warn(f"{where}: no Riccati solution for the model's linearisation ({reason}), not even discounted; "
                  f"using {_Q_SCALE:g} Q as terminal cost and a zero LQR gain", RiccatiWarning, stacklevel=3)
    return RiccatiSolution(_Q_SCALE * Q, np.zeros((n_u, A.shape[0])), "scaled_Q")


def lyapunov(Acl, M) -> np.ndarray:
    """``P`` solving the discrete Lyapunov equation ``P = Acl' P Acl + M``.

    A Kronecker solve for small systems (n <= 12, faster than scipy's Schur method
    there), ``scipy.linalg.solve_discrete_lyapunov`` above.
    """
    Acl, M = np.asarray(Acl, dtype=float), np.asarray(M, dtype=float)
    n = Acl.shape[0]
    if n <= 12:
        K = np.eye(n * n) - np.kron(Acl.T, Acl.T)
        return np.linalg.solve(K, M.reshape(-1)).reshape(n, n)
    import scipy.linalg
    return scipy.linalg.solve_discrete_lyapunov(Acl.T, M)


def _stable(M) -> bool:
    return bool(np.max(np.abs(np.linalg.eigvals(M))) < 1.0)


def riccati_update(A, B, Q, R, previous: RiccatiSolution, *, where: str = "riccati", max_iter: int = 20,
                   tol: float = 1e-10, max_value_iter: int = 300) -> RiccatiSolution | None:
    """The Riccati solution of :func:`riccati` for a changed model, started from ``previous``.

    Hewer's iteration (policy iteration: one Lyapunov solve per step, quadratic
    convergence) from ``previous.K``, which usually stabilises a slightly changed
    model; when it does not, Riccati value iterations from ``previous.P`` first find a
    gain that does.  If both fail, :func:`riccati` (python-control's ``dare`` with its
    fallbacks) is the last resort.  A full ``control.dare`` costs about 0.7 ms on a
    4-state model, and much more with a multi-threaded BLAS on a busy machine; a
    refit every step makes that the dominant cost of an update.

    Parameters
    ----------
    A, B, Q, R : array-like
        As for :func:`riccati`.
    previous : RiccatiSolution
        The solution for the model before the change.
    where : str
        Named in the warning when :func:`riccati` falls back.

    Returns
    -------
    RiccatiSolution or None
        None when no finite solution was found.
    """
    A, B = np.asarray(A, dtype=float), np.asarray(B, dtype=float)
    Q, R = np.asarray(Q, dtype=float), np.asarray(R, dtype=float)
    K = np.asarray(previous.K, dtype=float)
    P = np.asarray(previous.P, dtype=float)
    P_old = None
    usable = K.shape == (B.shape[1], A.shape[0]) and P.shape == A.shape
    if usable and not _stable(A - B @ K):
        usable = False
        for i in range(max_value_iter):
            K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
            P = Q + A.T @ P @ (A - B @ K)
            P = 0.5 * (P + P.T)
            if not np.all(np.isfinite(P)):
                break
            if i % 10 == 9 and _stable(A - B @ K):
                usable = True
                break
    if usable:
        for _ in range(max_iter):
            P = lyapunov(A - B @ K, Q + K.T @ R @ K)
            P = 0.5 * (P + P.T)
            K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
            if P_old is not None and np.max(np.abs(P - P_old)) <= tol * max(1.0, np.max(np.abs(P))):
                if np.all(np.isfinite(P)) and _stable(A - B @ K):
                    return RiccatiSolution(P, K, "dare")
                break
            P_old = P
    sol = riccati(A, B, Q, R, where=where)
    return sol if np.all(np.isfinite(sol.P)) and np.all(np.isfinite(sol.K)) else None
