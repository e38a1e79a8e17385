"""Reference: the exact solution of the full DeePC problem in ``g``, by DAQP (no elimination, no tolerances to tune).

The problem of :mod:`idcontrol.control.deepc` written out in ``(g, [t,] sigma, s)``
(``u = U_f g`` and ``y = Y_f g`` substituted; ``t >= |g|`` for the l1 regulariser; ``sigma``
the slack of the initial outputs, absent when ``lambda_y = inf``; ``s`` the slacks of the
soft output bounds), with the equality rows as DAQP equality constraints.  The l2 problem
is strictly convex (``lambda_g > 0``); the l1 one is only semidefinite, and DAQP solves it
by proximal-point iterations.  A speed run checks every DeePC peer's applied input
against it; ``tests/test_deepc.py`` checks the controller's reduction against it.
"""

from __future__ import annotations

import numpy as np

__all__ = ["exact_deepc", "deepc_objective"]

_BIG = 1e30


def _bounded(task) -> np.ndarray:
    return np.flatnonzero(np.isfinite(task.x_min) | np.isfinite(task.x_max))


def exact_deepc(data, task, W, lam, p_vec, r, l1, l2, *, norm: str = "l2", eps_prox: float = 1e-3):
    """``(u_0 (m,), g (n_col,), objective, ok)`` of the full DeePC problem.

    Parameters
    ----------
    data : HankelData
    task : Task
        Input bounds (hard) and output bounds (soft).
    W : ndarray
        Weight of ``w - r`` (``ctrl.output_weight()``).
    lam : tuple
        ``(lambda_g, lambda_y, lambda_proj)``.
    p_vec, r : ndarray
        The window and the targets (``ctrl.last_problem()``).
    l1, l2 : float
        The exact penalty of the soft output bounds.
    norm : {"l2", "l1"}
    eps_prox : float
        DAQP's proximal weight for the l1 problem.
    """
    import daqp
    lam_g, lam_y, lam_proj = lam
    Ti, N, m, p = data.T_ini, data.N, data.n_u, data.n_y
    Up, Yp, Uf, Yf = data.U_p, data.Y_p, data.U_f, data.Y_f
    n = data.n_col
    b = _bounded(task)
    ns = N * len(b)
    nsig = Ti * p if np.isfinite(lam_y) else 0
    nt = n if norm == "l1" else 0
    it, isg, is_ = n, n + nt, n + nt + nsig
    nx = is_ + ns
    Mw = np.vstack([Uf, Yf])
    H, f = np.zeros((nx, nx)), np.zeros(nx)
    H[:n, :n] = 2 * Mw.T @ W @ Mw
    f[:n] = -2 * Mw.T @ W @ r
    if norm == "l2":
        H[:n, :n] += 2 * lam_g * np.eye(n)
    else:
        f[it:it + n] = lam_g
    if lam_proj > 0:
        H1 = np.vstack([Up, Yp, Uf])
        IP = np.eye(n) - np.linalg.pinv(H1) @ H1
        H[:n, :n] += 2 * lam_proj * IP.T @ IP
    if nsig:
        H[isg:is_, isg:is_] = 2 * lam_y * np.eye(nsig)
    H[is_:, is_:] = 2 * l2 * np.eye(ns)
    f[is_:] = l1
    A, lo, hi = [], [], []

    def row(blocks, lo_, hi_):
        M = np.zeros((len(lo_), nx))
        for c, B in blocks:
            M[:, c:c + B.shape[1]] = B
        A.append(M), lo.append(lo_), hi.append(hi_)

    row([(0, Up)], p_vec[:Ti * m], p_vec[:Ti * m])
    row([(0, Yp)] + ([(isg, -np.eye(nsig))] if nsig else []), p_vec[Ti * m:], p_vec[Ti * m:])
    row([(0, Uf)], np.tile(task.u_min, N), np.tile(task.u_max, N))
    if ns:
        Yb = Yf[[k * p + i for k in range(N) for i in b]]
        row([(0, Yb), (is_, -np.eye(ns))], np.full(ns, -_BIG), np.tile(task.x_max[b], N))
        row([(0, Yb), (is_, np.eye(ns))], np.tile(task.x_min[b], N), np.full(ns, _BIG))
    if nt:
        row([(0, np.eye(n)), (it, -np.eye(n))], np.full(n, -_BIG), np.zeros(n))
        row([(0, np.eye(n)), (it, np.eye(n))], np.zeros(n), np.full(n, _BIG))
    A, bl, bu = np.vstack(A), np.concatenate(lo), np.concatenate(hi)
    bl = np.concatenate([np.full(is_, -_BIG), np.zeros(ns), np.clip(bl, -_BIG, _BIG)])
    bu = np.concatenate([np.full(nx, _BIG), np.clip(bu, -_BIG, _BIG)])
    sense = np.zeros(bl.size, dtype=np.int32)
    sense[bl == bu] = 5                     # equality rows (DAQP: active and immutable)
    model = daqp.Model()
    settings = model.settings
    settings.update(iter_limit=100000, **({"eps_prox": eps_prox} if nt else {}))
    model.settings = settings
    model.setup(H, f, A, bu, bl, sense)
    x, _, flag, _ = model.solve()
    g = np.asarray(x[:n], dtype=float)
    return (Uf @ g)[:m], g, deepc_objective(data, task, W, lam, p_vec, r, l1, l2, g, norm), flag == 1


def deepc_objective(data, task, W, lam, p_vec, r, l1, l2, g, norm: str = "l2") -> float:
    """The full problem's objective at ``g`` (``sigma`` and the output slacks at their optimum for that ``g``)."""
    Ti, N, m, p = data.T_ini, data.N, data.n_u, data.n_y
    w = np.vstack([data.U_f, data.Y_f]) @ g
    cost = (w - r) @ W @ (w - r) + lam[0] * (np.abs(g).sum() if norm == "l1" else g @ g)
    if np.isfinite(lam[1]):
        sig = data.Y_p @ g - p_vec[Ti * m:]
        cost += lam[1] * sig @ sig
    if lam[2] > 0:
        H1 = np.vstack([data.U_p, data.Y_p, data.U_f])
        e = g - np.linalg.pinv(H1) @ (H1 @ g)
        cost += lam[2] * e @ e
    b = _bounded(task)
    yb = (data.Y_f @ g).reshape(N, p)[:, b]
    s = np.maximum(0.0, np.maximum(yb - task.x_max[b], task.x_min[b] - yb))
    return float(cost + l1 * s.sum() + l2 * (s * s).sum())
