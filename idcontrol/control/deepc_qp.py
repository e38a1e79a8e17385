"""The DeePC problem as a small QP: ``g`` eliminated exactly (l2), or kept (l1, sparse, OSQP).

The full problem, for the window ``(u_ini, y_ini)`` and the targets ``r`` of the future
``w = (u_0..u_{N-1}, y_1..y_N)`` (see :mod:`idcontrol.control.deepc`)::

    min   (w - r)' W (w - r) + lambda_g ||g||^2 + lambda_y ||sigma||^2 + lambda_proj ||(I - Pi) g||^2
          + sum l1 s + l2 s^2
    s.t.  U_p g = u_ini,  Y_p g = y_ini + sigma,  [U_f; Y_f] g = w,
          u_min <= u_k <= u_max,  y_min - s <= y_b,k <= y_max + s,  s >= 0

with ``Pi`` the projector onto the row space of ``[U_p; Y_p; U_f]`` (Dörfler, Coulson &
Markovsky 2022) and ``y_b`` the outputs with a finite bound.  ``lambda_y = inf`` makes
``sigma = 0`` (hard), ``lambda_proj = inf`` keeps ``g`` in that row space: with both,
the problem is SPC's (the least-squares multi-step predictor ``Y_f [U_p; Y_p; U_f]^+``).

**Eliminating g (l2).** :func:`reduce_deepc` rewrites the problem exactly in

* ``v = (u, a)``: the inputs ``u`` (N m) and the ``a`` coordinates (``n_a`` of them) of the
  directions in which ``g`` moves the bounded outputs once ``u_ini`` and ``u`` are fixed
  (``n_a = N n_b`` on noisy data; 0 on noise-free data of a linear system, where the
  outputs follow from the window and the inputs, and 0 for SPC);

``g`` in every other direction appears in the cost only, so it is minimised out in
closed form.  Steps: ``g = V gamma`` (``V`` the right singular vectors of the whole data
Hankel; ``g`` outside its row space changes nothing but adds ``lambda_g ||g||^2``, so it
is 0), then ``gamma = T_p p + T_v v + Z w`` from the equality rows in order -- ``U_p``
(the parameter ``u_ini``), ``U_f`` (the decision ``u``), ``Y_p`` when hard (``y_ini``),
the bounded rows of ``Y_f`` (the decisions ``a``) -- each resolved by an SVD in the
remaining free space ``Z``, and finally ``w`` minimised out.  What remains is

    min  1/2 v'Hv + (F_p p + F_r r)'v   s.t.  u_min <= u <= u_max,  y_min <= G v + G_p p <= y_max (soft)

with ``p = (u_ini, y_ini)``: the matrices are computed once, each step computes two
matrix-vector products and solves.  The bounded outputs ``G v + G_p p`` do not depend on
the eliminated part, so the soft bounds are the full problem's: nothing is approximated
but the singular values below :data:`~idcontrol.control.hankel.RANK_TOL` of the largest
(``tests/test_deepc.py`` checks the first input against the full problem in
``(g, sigma, u, y)`` solved by OSQP, with an output bound active).

**Keeping g (l1).** ``lambda_g ||g||_1`` does not survive a rotation of ``g``:
:class:`SparseDeePC` keeps ``g`` (with ``t >= |g|``), ``sigma``, ``w`` and the slacks as
OSQP variables, the Hankel rows as constraint rows; each step updates the window's
bounds and the targets' linear cost.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import IncompatibleError
from .hankel import RANK_TOL, HankelData

__all__ = ["Reduced", "reduce_deepc", "gamma_space", "SparseDeePC", "future_index"]


def future_index(N: int, m: int, p: int):
    """Index of ``u_k`` (k = 0..N-1) and ``y_k`` (k = 1..N) in the future vector ``w``: two functions."""
    def iu(k):
        return np.arange(k * m, (k + 1) * m)

    def iy(k):
        return N * m + np.arange((k - 1) * p, k * p)
    return iu, iy


@dataclass(frozen=True)
class Reduced:
    """The DeePC QP in ``v = (u, a)`` (see the module docstring).

    ``f = F_p p + F_r r`` with ``p = (u_ini, y_ini)`` (T_ini m + T_ini p) and ``r`` the
    targets of ``w`` (N (m + p)); soft rows ``G v + G_p p`` are the bounded outputs
    ``y_b`` (step-major: step 1's bounded outputs first); the predicted outputs
    ``y_1..y_N`` (N p) are ``Y_v v + Y_p p + Y_r r``; ``g = g_v v + g_p p + g_r r``.
    """

    H: np.ndarray
    F_p: np.ndarray
    F_r: np.ndarray
    G: np.ndarray
    G_p: np.ndarray
    Y_v: np.ndarray
    Y_p: np.ndarray
    Y_r: np.ndarray
    g_v: np.ndarray
    g_p: np.ndarray
    g_r: np.ndarray
    n_u: int            # N m: v[:n_u] are the inputs
    n_a: int

    @property
    def n_v(self) -> int:
        return self.n_u + self.n_a


class _Space:
    """``gamma = T_p p + T_v v + Z w``: the equality rows resolved so far, ``Z`` orthonormal."""

    def __init__(self, k: int, n_p: int, tol: float):
        self.T_p, self.T_v, self.Z = np.zeros((k, n_p)), np.zeros((k, 0)), np.eye(k)
        self.tol = tol

    def _split(self, K):
        KZ = K @ self.Z
        if KZ.shape[1] == 0:
            return np.zeros((K.shape[0], 0)), np.zeros(0), np.zeros((0, 0)), np.zeros((0, 0))
        U, s, Vt = np.linalg.svd(KZ, full_matrices=True)
        r = int(np.sum(s > self.tol))
        return U[:, :r], s[:r], Vt[:r].T, Vt[r:].T

    def fix(self, K, sel=None):
        """Rows ``K gamma`` equal the parameters ``p[sel]`` (``sel`` given) or new decisions (``sel`` None);
        the rank of ``K`` in the free space (rows it cannot reach are met in the least-squares sense)."""
        U, s, V, V_perp = self._split(K)
        D = self.Z @ V @ (U.T / s[:, None])               # (k, rows): gamma change per unit of the rows' value
        KT_p, KT_v = K @ self.T_p, K @ self.T_v
        if sel is None:
            self.T_p = self.T_p - D @ KT_p
            self.T_v = np.hstack([self.T_v - D @ KT_v, D])
        else:
            E = np.zeros((K.shape[0], self.T_p.shape[1]))
            E[np.arange(K.shape[0]), sel] = 1.0
            self.T_p = self.T_p + D @ (E - KT_p)
            self.T_v = self.T_v - D @ KT_v
        self.Z = self.Z @ V_perp
        return s.size

    def free(self, K):
        """New decisions ``a``: the coordinates of the directions of the free space that ``K`` sees."""
        _, s, V, V_perp = self._split(K)
        self.T_v = np.hstack([self.T_v, self.Z @ V])
        self.Z = self.Z @ V_perp
        return s.size


def _orthonormal_rows(M, tol):
    """An orthonormal basis (columns) of the row space of ``M``."""
    _, s, Vt = np.linalg.svd(M, full_matrices=False)
    return Vt[s > tol].T


def gamma_space(data: HankelData):
    """``(V, M, tol)``: ``g = V gamma`` over the row space of the data Hankel ``[U_p; Y_p; U_f; Y_f]`` (``V`` its
    right singular vectors above :data:`~idcontrol.control.hankel.RANK_TOL`), ``M`` that Hankel times ``V``, and
    the absolute rank tolerance.  Independent of the weights and the regularisation: compute it once."""
    Hk = np.vstack([data.U_p, data.Y_p, data.U_f, data.Y_f])
    _, s_all, Vt = np.linalg.svd(Hk, full_matrices=False)
    tol = RANK_TOL * s_all[0]
    V = Vt[s_all > tol].T
    return V, Hk @ V, tol


def reduce_deepc(data: HankelData, W: np.ndarray, bounded: np.ndarray, lambda_g: float, lambda_y: float,
                 lambda_proj: float, *, where: str = "deepc", space=None, check_convex: bool = True) -> Reduced:
    """The exact reduction of the l2 DeePC problem to ``v = (u, a)``.

    Parameters
    ----------
    data : HankelData
    W : ndarray, shape (N (m + p), N (m + p))
        Weight of ``w - r`` (symmetric PSD).
    bounded : ndarray of int
        The outputs with a finite bound (their indices among the ``p`` outputs).
    lambda_g, lambda_y, lambda_proj : float
        ``lambda_y`` and ``lambda_proj`` may be ``inf`` (hard).
    where : str
        Prefix of error messages.
    space : tuple, optional
        :func:`gamma_space` of ``data``, when the caller reduces several problems on the same data.
    check_convex : bool
        Raise when the QP in ``v`` is not strictly convex (off for the predictor alone,
        ``W = 0``, as :func:`~idcontrol.control.deepc_tuning.tune` uses it).
    """
    Ti, N, m, p = data.T_ini, data.N, data.n_u, data.n_y
    V, M, tol = gamma_space(data) if space is None else space
    r_up, r_yp, r_uf = Ti * m, Ti * (m + p), Ti * (m + p) + N * m
    if np.isinf(lambda_proj):
        # g in the row space of [U_p; Y_p; U_f]: the SPC predictor when sigma = 0 too
        B1 = _orthonormal_rows(M[:r_uf], tol)
        V, M = V @ B1, M @ B1
    k = M.shape[1]
    M_up, M_yp, M_uf, M_yf = M[:r_up], M[r_up:r_yp], M[r_yp:r_uf], M[r_uf:]
    M_w = np.vstack([M_uf, M_yf])
    n_p = Ti * (m + p)

    # --- the cost 1/2 gamma' Hg gamma + (F_gp p + F_gr r)' gamma
    Hg = 2.0 * (M_w.T @ W @ M_w + lambda_g * np.eye(k))
    F_gp = np.zeros((k, n_p))
    if np.isfinite(lambda_y):
        Hg += 2.0 * lambda_y * (M_yp.T @ M_yp)
        F_gp[:, Ti * m:] = -2.0 * lambda_y * M_yp.T
    if np.isfinite(lambda_proj) and lambda_proj > 0:
        B1 = _orthonormal_rows(M[:r_uf], tol)
        Hg += 2.0 * lambda_proj * (np.eye(k) - B1 @ B1.T)
    F_gr = -2.0 * M_w.T @ W
    Hg = 0.5 * (Hg + Hg.T)

    # --- the equality rows, in order, and the bounded outputs' free directions
    sp = _Space(k, n_p, tol)
    sp.fix(M_up, sel=np.arange(Ti * m))
    rank_u = sp.fix(M_uf)
    if rank_u < N * m:
        raise IncompatibleError(f"{where}: the future inputs are not free given the past ones in the data (rank "
                                f"{rank_u} < N m = {N * m}): the input is not persistently exciting enough")
    if not np.isfinite(lambda_y):
        sp.fix(M_yp, sel=Ti * m + np.arange(Ti * p))
    rows_b = np.array([k_ * p + i for k_ in range(N) for i in bounded], dtype=int)
    C_b = M_yf[rows_b] if rows_b.size else np.zeros((0, k))
    n_a = sp.free(C_b) if rows_b.size else 0

    # --- minimise out the rest: w* = -(Z'HZ)^+ Z'(Hg (T_v v + T_p p) + F_g)
    Z, T_v, T_p = sp.Z, sp.T_v, sp.T_p
    if Z.shape[1]:
        ev, EV = np.linalg.eigh(Z.T @ Hg @ Z)
        keep = ev > RANK_TOL * max(ev.max(), 1e-300)
        E = Z @ (EV[:, keep] / ev[keep]) @ EV[:, keep].T @ Z.T
    else:
        E = np.zeros((k, k))
    A_op = np.eye(k) - E @ Hg                       # gamma* = A_op (T_v v + T_p p) - E (F_gp p + F_gr r)
    B_op = np.eye(k) - Hg @ E
    H = T_v.T @ Hg @ A_op @ T_v
    H = 0.5 * (H + H.T)
    F_p = T_v.T @ (Hg @ A_op @ T_p + B_op @ F_gp)
    F_r = T_v.T @ B_op @ F_gr
    ev_min = np.linalg.eigvalsh(H).min() if H.size and check_convex else 1.0
    if not ev_min > 1e-12 * max(1.0, np.abs(H).max()):
        raise IncompatibleError(f"{where}: the QP in the inputs is not strictly convex (smallest eigenvalue "
                                f"{ev_min:.3g}): some direction of g is free of cost; expected lambda_g > 0 (or "
                                f"lambda_proj > 0)")
    g_v, g_p, g_r = A_op @ T_v, A_op @ T_p - E @ F_gp, -E @ F_gr
    return Reduced(H=H, F_p=F_p, F_r=F_r, G=C_b @ T_v, G_p=C_b @ T_p, Y_v=M_yf @ g_v, Y_p=M_yf @ g_p,
                   Y_r=M_yf @ g_r, g_v=V @ g_v, g_p=V @ g_p, g_r=V @ g_r, n_u=N * m, n_a=n_a)


class SparseDeePC:
    """The l1 DeePC problem in ``g`` for OSQP, set up once; each step new window bounds and target cost.

    Variables ``x = (g, t, sigma, w, s, e, c)``: ``t >= |g|`` carries ``lambda_g 1't``;
    ``sigma`` the slack of ``Y_p g = y_ini + sigma`` (absent when ``lambda_y = inf``);
    ``w = [U_f; Y_f] g`` the future; ``s`` the slacks of the soft output bounds; with
    ``lambda_proj > 0``, ``c = B_1' g`` and ``e = g - B_1 c = (I - Pi) g`` (``B_1`` an
    orthonormal basis of the row space of ``[U_p; Y_p; U_f]``).

    Attributes
    ----------
    P, q, A, l, u
        The QP ``min 1/2 x'Px + q'x  s.t.  l <= A x <= u`` at setup (scipy CSC matrices).
    """

    def __init__(self, data: HankelData, W, bounded, lambda_g, lambda_y, lambda_proj, task, slack_l1, slack_l2):
        import scipy.sparse as sp
        Ti, N, m, p = data.T_ini, data.N, data.n_u, data.n_y
        n = data.n_col
        nw, nb = N * (m + p), len(bounded)
        ns = N * nb
        hard_y = not np.isfinite(lambda_y)
        n_sig = 0 if hard_y else Ti * p
        B1 = _orthonormal_rows(np.vstack([data.U_p, data.Y_p, data.U_f]),
                               RANK_TOL * np.linalg.norm(np.vstack([data.U, data.Y]), 2)) if lambda_proj > 0 else None
        n_c = 0 if B1 is None else B1.shape[1]
        n_e = 0 if B1 is None else n
        # offsets
        ig, it, isg = 0, n, 2 * n
        iw = isg + n_sig
        is_ = iw + nw
        ie = is_ + ns
        ic = ie + n_e
        nx = ic + n_c
        self.index = dict(g=ig, t=it, sigma=isg, w=iw, s=is_, e=ie, c=ic, n=nx)
        # --- objective
        Pd = sp.lil_matrix((nx, nx))
        Pd[iw:iw + nw, iw:iw + nw] = 2.0 * W
        q = np.zeros(nx)
        q[it:it + n] = lambda_g
        if n_sig:
            Pd[isg:isg + n_sig, isg:isg + n_sig] = 2.0 * lambda_y * np.eye(n_sig)
        if ns:
            Pd[is_:is_ + ns, is_:is_ + ns] = 2.0 * slack_l2 * np.eye(ns)
            q[is_:is_ + ns] = slack_l1
        if n_e:
            Pd[ie:ie + n_e, ie:ie + n_e] = 2.0 * lambda_proj * np.eye(n_e)
        self.P = sp.triu(Pd.tocsc(), format="csc")
        self.q = q
        # --- constraints
        I_n = sp.identity(n, format="csc")
        rows, lo, hi = [], [], []

        def block(cols_vals, nrows):
            M = sp.lil_matrix((nrows, nx))
            for c0, V_ in cols_vals:
                M[:, c0:c0 + V_.shape[1]] = V_
            return M.tocsc()

        rows.append(block([(ig, sp.csc_matrix(data.U_p))], Ti * m))                    # U_p g = u_ini
        lo.append(np.zeros(Ti * m)), hi.append(np.zeros(Ti * m))
        yp = [(ig, sp.csc_matrix(data.Y_p))] + ([(isg, -sp.identity(n_sig, format="csc"))] if n_sig else [])
        rows.append(block(yp, Ti * p))                                                # Y_p g - sigma = y_ini
        lo.append(np.zeros(Ti * p)), hi.append(np.zeros(Ti * p))
        rows.append(block([(ig, -sp.csc_matrix(np.vstack([data.U_f, data.Y_f]))),
                           (iw, sp.identity(nw, format="csc"))], nw))                 # w = [U_f; Y_f] g
        lo.append(np.zeros(nw)), hi.append(np.zeros(nw))
        rows.append(block([(iw, sp.identity(N * m, format="csc"))], N * m))           # input bounds
        lo.append(np.tile(task.u_min, N)), hi.append(np.tile(task.u_max, N))
        if ns:
            sel = np.array([N * m + k * p + i for k in range(N) for i in bounded])
            Sy = sp.csc_matrix((np.ones(ns), (np.arange(ns), sel)), shape=(ns, nw))
            I_s = sp.identity(ns, format="csc")
            rows.append(block([(iw, Sy), (is_, -I_s)], ns))                           # y_b - s <= y_max
            lo.append(np.full(ns, -np.inf)), hi.append(np.tile(task.x_max[bounded], N))
            rows.append(block([(iw, Sy), (is_, I_s)], ns))                            # y_b + s >= y_min
            lo.append(np.tile(task.x_min[bounded], N)), hi.append(np.full(ns, np.inf))
            rows.append(block([(is_, I_s)], ns))
            lo.append(np.zeros(ns)), hi.append(np.full(ns, np.inf))
        rows.append(block([(ig, I_n), (it, -I_n)], n))                                # g - t <= 0
        lo.append(np.full(n, -np.inf)), hi.append(np.zeros(n))
        rows.append(block([(ig, I_n), (it, I_n)], n))                                 # g + t >= 0
        lo.append(np.zeros(n)), hi.append(np.full(n, np.inf))
        if n_e:
            rows.append(block([(ie, I_n), (ig, -I_n), (ic, sp.csc_matrix(B1))], n))  # e = g - B_1 c
            lo.append(np.zeros(n)), hi.append(np.zeros(n))
            rows.append(block([(ic, sp.identity(n_c, format="csc")), (ig, -sp.csc_matrix(B1.T))], n_c))  # c = B_1'g
            lo.append(np.zeros(n_c)), hi.append(np.zeros(n_c))
        self.A = sp.vstack(rows, format="csc")
        self.l, self.u = np.concatenate(lo), np.concatenate(hi)
        self._r_up, self._r_yp = slice(0, Ti * m), slice(Ti * m, Ti * (m + p))
        self._W2 = 2.0 * W
        self.dims = (N, m, p, n)

    def vectors(self, p_vec, r):
        """``(q, l, u)`` for the window ``p = (u_ini, y_ini)`` and the targets ``r``."""
        N, m, p, n = self.dims
        Ti_m = self._r_up.stop
        l, u = self.l.copy(), self.u.copy()
        l[self._r_up] = u[self._r_up] = p_vec[:Ti_m]
        l[self._r_yp] = u[self._r_yp] = p_vec[Ti_m:]
        q = self.q.copy()
        iw = self.index["w"]
        q[iw:iw + self._W2.shape[0]] -= self._W2 @ r
        return q, l, u
