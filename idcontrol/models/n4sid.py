"""Subspace identification (N4SID): a latent-state model and its Kalman gain from (u, y) data.

The model is the innovation form

    s_{k+1} = A s_k + B u_k + K e_k,    y_k = C s_k + D u_k + e_k,

with a latent state ``s`` of order ``n`` (van Overschee & De Moor 1994).  From ``i``
block rows of past and future inputs and outputs of every window of the data
(``U_p, Y_p, U_f, Y_f``, each ``i`` samples), the LQ factorisation of
``[U_f; W_p; Y_f]`` (``W_p = [U_p; Y_p]``) gives the oblique projection of the future
outputs along the future inputs onto the past, ``O = L32 L22^+ W_p``, which is the
extended observability matrix times the Kalman-filter state sequence.  Its singular
values give the order (the largest gap between consecutive ones, or ``order=``), its
dominant right singular vectors the state sequence, and ``(A, B, C, D)`` follow by
least squares on consecutive states; the residuals give the noise covariances and the
stationary Kalman gain ``K`` (the filter's Riccati equation, ``scipy.linalg.solve_discrete_are``).

The implementation is here, in numpy and scipy, rather than a wrapper of ``nfoursid``
(PyPI) or SIPPY: a data set of several episodes is one regression (the windows of each
episode are columns of one Hankel matrix), windows across a transition flagged
``clipped`` are left out, ``D`` is zero by default (a sampled plant has no feedthrough:
``y_k`` is measured before ``u_k`` acts), inputs and outputs are scaled per channel
before the factorisation, and the order is chosen from the singular values.
``tests/test_n4sid.py`` checks that on noise-free data of a linear system it finds the
same poles as ``nfoursid`` 1.0.2 to 1e-6.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import scipy.linalg

from ..data import as_trajectories, require_informative
from ..errors import DataError, ModelError, check_bool, check_int
from .base import LinearModel, options_check, options_from

__all__ = ["N4SIDModel", "N4SIDOptions", "fit_n4sid"]


class N4SIDModel(LinearModel):
    """``s_{k+1} = A s_k + B u_k``, ``y_k = C s_k + D u_k``: a latent-state model with its Kalman gain.

    Attributes
    ----------
    A, B : ndarray, shapes (n, n), (n, n_u)
    C : ndarray, shape (n_y, n)
        The output map (also ``output_matrix``).
    D : ndarray, shape (n_y, n_u)
        Zero unless identified with ``feedthrough=True``; ``output(s)`` is ``C s``.
    K : ndarray, shape (n, n_y)
        Stationary Kalman (innovation) gain: the one-step predictor
        ``s_{k+1} = A s_k + B u_k + K (y_k - C s_k - D u_k)`` is stable (``A - K C``).
    noise : dict
        ``Q`` (n, n), ``R`` (n_y, n_y), ``S`` (n, n_y): covariances of the process noise,
        of the measurement noise and between them, estimated from the residuals.
    """

    name = "n4sid"

    def __init__(self, A, B, C, D, K, *, dt: float, noise: dict, output_names=None, **kwargs):
        super().__init__(A, B, dt=dt, **kwargs)
        self.C = np.asarray(C, dtype=float)
        self.D = np.asarray(D, dtype=float)
        self.K = np.asarray(K, dtype=float)
        self.noise = {k: np.asarray(v, dtype=float) for k, v in noise.items()}
        self.set_output_map(self.C, output_names)

    def state_noise_covariance(self) -> tuple[np.ndarray, np.ndarray]:
        """``(Q, R)``: the process noise of the latent state and the measurement noise of the outputs, as
        estimated from the subspace residuals (the one-step error covariance :func:`~idcontrol.models.identify`
        attaches: a latent state has no measurements to take residuals against)."""
        Q = 0.5 * (self.noise["Q"] + self.noise["Q"].T)
        w, V = np.linalg.eigh(Q)
        return (V * np.clip(w, 0.0, None)) @ V.T, self.noise["R"]

    def equations(self) -> str:
        with np.printoptions(precision=5, suppress=True):
            return (f"N4SID (order {self.n_x}): s[k+1] = A s[k] + B u[k] + K e[k], y[k] = C s[k] + D u[k] + e[k]\n"
                    f"outputs {self.output_names}, inputs {self.input_names}\nA =\n{self.A}\nB =\n{self.B}\n"
                    f"C =\n{self.C}\nD =\n{self.D}\nK =\n{self.K}")


@dataclass(frozen=True, eq=False)
class N4SIDOptions:
    """Options of ``identify("n4sid")`` (see :func:`fit_n4sid`).

    Attributes
    ----------
    order : int, optional
        The state dimension; default the largest gap between consecutive singular
        values of the oblique projection (among the first ``max_order``).
    block_rows : int
        ``i``, the samples in each past and future window (>= 1, default 10); the order
        is at most ``i n_y``.
    max_order : int, optional
        The largest order the gap is looked for at (default ``i n_y``).
    feedthrough : bool
        Identify ``D`` (default False: ``D = 0``).
    keep_clipped : bool
        Keep the windows that span a transition where the plant reported an active
        limit (default: leave them out).
    basis : {"outputs", "projection"}
        The coordinates of the latent state (any invertible change of them is the same
        model).  ``"outputs"`` (default): the first ``n_y`` states are the model's
        noise-free outputs, ``C = [I 0]``, the others orthogonal to them in the
        projection's coordinates -- so a task on outputs, their bounds and their
        references are those of states (:meth:`Task.for_output_map
        <idcontrol.task.Task.for_output_map>`); kept in the projection's basis when the
        order is below ``n_y`` or ``C`` has not full row rank.  ``"projection"``: the
        basis of the dominant singular vectors, ``C`` dense.
    """

    where: ClassVar[str] = "identify('n4sid')"

    order: int | None = None
    block_rows: int = 10
    max_order: int | None = None
    feedthrough: bool = False
    keep_clipped: bool = False
    basis: str = "outputs"

    def __post_init__(self):
        where = self.where
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731  (frozen dataclass)
        set_("block_rows", check_int(where, "block_rows", self.block_rows, 1, error=DataError))
        for name in ("order", "max_order"):
            if getattr(self, name) is not None:
                set_(name, check_int(where, name, getattr(self, name), 1, error=DataError))
        check_bool(where, "feedthrough", self.feedthrough, error=DataError)
        check_bool(where, "keep_clipped", self.keep_clipped, error=DataError)
        if self.basis not in ("outputs", "projection"):
            raise DataError(f"{where}: basis: expected 'outputs' or 'projection', received {self.basis!r}")


def _windows(tr, i, keep_clipped):
    """Start indices ``j`` of the 2i-sample windows of one trajectory that the fit may use."""
    n = tr.n_steps                                     # samples with both u_k and y_k
    starts = np.arange(0, n - 2 * i + 1)
    if keep_clipped or not tr.clipped.any():
        return starts
    hit = np.concatenate([[0], np.cumsum(tr.clipped)])
    # window j uses transitions j .. j + 2i - 1 (the last one to the sample after it)
    return starts[hit[np.minimum(starts + 2 * i, n)] - hit[starts] == 0]


def _hankel(a, starts, i):
    """Rows ``[a_{j}; a_{j+1}; ...; a_{j+i-1}]`` for every start ``j``: shape (i * a.shape[1], len(starts))."""
    return np.vstack([a[starts + r].T for r in range(i)])


def fit_n4sid(data, **options) -> N4SIDModel:
    """Identify a latent-state model and its Kalman gain from inputs and outputs (module docstring).

    Parameters
    ----------
    data : Trajectory or list of Trajectory
        Outputs ``y`` (a full-state trajectory's ``y`` is its ``x``) and inputs.
    **options
        The fields of :class:`N4SIDOptions` (``order``, ``block_rows``, ``max_order``,
        ``feedthrough``, ``keep_clipped``); an unknown one raises
        :class:`~idcontrol.errors.OptionError`.

    Returns
    -------
    N4SIDModel
        Latent states ``s0, s1, ...``; ``info`` holds the singular values, the order and
        how it was chosen, the block rows and the number of windows used.

    Raises
    ------
    DataError
        Too few windows for the regression, or an order above ``i n_y``.
    """
    opts = options_from(N4SIDOptions, options)
    trajs = as_trajectories(data)
    require_informative(trajs, N4SIDOptions.where)
    i = opts.block_rows
    n_y, n_u = trajs[0].n_y, trajs[0].n_u
    limit = i * n_y
    max_order = limit if opts.max_order is None else opts.max_order
    if max_order > limit or (opts.order is not None and opts.order > limit):
        raise DataError(f"{N4SIDOptions.where}: order: expected at most block_rows * n_y = {limit}, received "
                        f"{opts.order if opts.order is not None else max_order}; raise block_rows")
    t0 = time.perf_counter()
    y_all = np.concatenate([tr.y[:-1] for tr in trajs])
    u_all = np.concatenate([tr.u for tr in trajs])
    y_scale, u_scale = _scale(y_all), _scale(u_all)
    blocks, spans = [], []
    for tr in trajs:
        starts = _windows(tr, i, opts.keep_clipped)
        if starts.size:
            ys, us = tr.y[:-1] / y_scale, tr.u / u_scale
            blocks.append((_hankel(us, starts, i), _hankel(us, starts + i, i),
                           _hankel(ys, starts, i), _hankel(ys, starts + i, i)))
            spans.append((tr, starts))
    n_cols = sum(len(s) for _, s in spans)
    need = 2 * i * (n_u + n_y)
    if n_cols < need:
        raise DataError(f"{N4SIDOptions.where}: expected at least {need} windows of {2 * i} samples (the rows of the "
                        f"Hankel matrix) with block_rows={i}, received {n_cols}; record longer episodes or lower "
                        f"block_rows")
    U_p, U_f, Y_p, Y_f = (np.hstack([b[r] for b in blocks]) for r in range(4))
    W_p = np.vstack([U_p, Y_p])
    # LQ factorisation of [U_f; W_p; Y_f] (the R of the QR of its transpose)
    L = scipy.linalg.qr(np.vstack([U_f, W_p, Y_f]).T, mode="r")[0].T
    a, b = i * n_u, i * n_u + W_p.shape[0]
    L22, L32 = L[a:b, a:b], L[b:, a:b]
    O = L32 @ np.linalg.pinv(L22, rcond=1e-12) @ W_p
    U_svd, sv, Vt = np.linalg.svd(O, full_matrices=False)
    sv_all = sv.copy()
    if opts.order is not None:
        n, how = opts.order, "given"
    else:
        head = sv[:max_order + 1]
        ratios = head[:-1] / np.maximum(head[1:], 1e-300 * head[0])
        n, how = int(np.argmax(ratios[:max_order])) + 1, "singular-value gap"
    if sv[n - 1] <= 1e-12 * sv[0]:
        raise DataError(f"{N4SIDOptions.where}: order {n}: expected singular values of the projection above "
                        f"1e-12 of the largest, received {sv[:n + 1].tolist()}; the data shows a lower order")
    X = np.sqrt(sv[:n])[:, None] * Vt[:n]                      # the state sequence, one column per window
    # consecutive states of each episode: window j holds s_{j+i}, window j + 1 holds s_{j+i+1}
    cur, nxt, offset = [], [], 0
    for tr, starts in spans:
        ok = np.flatnonzero(np.diff(starts) == 1)
        cur.append(offset + ok)
        nxt.append(offset + ok + 1)
        offset += len(starts)
    cur, nxt = np.concatenate(cur), np.concatenate(nxt)
    k_idx = np.concatenate([starts[np.flatnonzero(np.diff(starts) == 1)] + i for _, starts in spans])
    ep_idx = np.concatenate([np.full(int(np.sum(np.diff(starts) == 1)), e) for e, (_, starts) in enumerate(spans)])
    if cur.size < n + n_u:
        raise DataError(f"{N4SIDOptions.where}: expected at least {n + n_u} consecutive windows to fit A and B, "
                        f"received {cur.size}")
    Ys = np.array([spans[e][0].y[k] / y_scale for e, k in zip(ep_idx, k_idx)]).T
    Us = np.array([spans[e][0].u[k] / u_scale for e, k in zip(ep_idx, k_idx)]).T
    Xk, Xn = X[:, cur], X[:, nxt]
    AB = scipy.linalg.lstsq(np.vstack([Xk, Us]).T, Xn.T)[0].T
    A, B = AB[:, :n], AB[:, n:]
    if opts.feedthrough:
        CD = scipy.linalg.lstsq(np.vstack([Xk, Us]).T, Ys.T)[0].T
        C, D = CD[:, :n], CD[:, n:]
    else:
        C, D = scipy.linalg.lstsq(Xk.T, Ys.T)[0].T, np.zeros((n_y, n_u))
    W = Xn - A @ Xk - B @ Us
    V = Ys - C @ Xk - D @ Us
    N = W.shape[1]
    Q, R, S = W @ W.T / N, V @ V.T / N, W @ V.T / N
    K, kalman = _kalman_gain(A, C, Q, R, S)
    fit_time = time.perf_counter() - t0
    if not all(np.all(np.isfinite(M)) for M in (A, B, C, D)):
        raise ModelError(f"{N4SIDOptions.where}: the regression gave non-finite matrices; check the data's "
                         f"excitation (informativity) or lower the order")
    # back to the units of the data: u~ = u / u_scale, y~ = y / y_scale
    B = B / u_scale
    C = y_scale[:, None] * C
    D = y_scale[:, None] * D / u_scale
    K = K / y_scale
    R = y_scale[:, None] * R * y_scale
    S = S * y_scale
    basis = "projection"
    if opts.basis == "outputs" and n >= n_y and np.linalg.matrix_rank(C) == n_y:
        A, B, C, K, Q, S = _output_basis(A, B, C, K, Q, S)
        basis = "outputs"
    first = trajs[0]
    info = {"order": int(n), "order_from": how, "singular_values": sv_all.tolist(), "block_rows": i,
            "n_windows": int(n_cols), "kalman": kalman, "basis": basis,
            "spectral_radius": float(np.max(np.abs(np.linalg.eigvals(A))))}
    return N4SIDModel(A, B, C, D, K, dt=first.dt, noise={"Q": Q, "R": R, "S": S}, output_names=first.output_names,
                      state_names=tuple(f"s{j}" for j in range(n)), input_names=first.input_names,
                      fit_time=fit_time, info=info)


fit_n4sid.check_options = options_check(N4SIDOptions)   # its options checked without data


fit_n4sid.reads_outputs = True       # identify() gives it output-only data as it is


def _output_basis(A, B, C, K, Q, S):
    """The model in the coordinates ``s' = T s``, ``T = [C; N']`` (``N`` an orthonormal basis of the null
    space of ``C``): the first ``n_y`` states are the outputs, ``C' = [I 0]``."""
    T = np.vstack([C, scipy.linalg.null_space(C).T])
    T_inv = np.linalg.inv(T)
    n_y = C.shape[0]
    C_new = np.zeros_like(C)
    C_new[:, :n_y] = np.eye(n_y)
    return T @ A @ T_inv, T @ B, C_new, T @ K, T @ Q @ T.T, T @ S


def _scale(a):
    s = a.std(axis=0)
    return np.where(s > 1e-12 * np.maximum(1.0, np.abs(a).max(axis=0)), s, 1.0)


def _kalman_gain(A, C, Q, R, S):
    """Stationary predictor gain ``K = (A P C' + S)(C P C' + R)^-1`` of the filter Riccati equation.

    The covariances get a floor (``1e-9`` of the scaled signals' unit variance), so
    noise-free data still gives a well-posed equation (then ``K`` is the gain of a
    filter that trusts the measurements).
    """
    n, n_y = A.shape[0], C.shape[0]
    floor = 1e-9
    Qf, Rf = 0.5 * (Q + Q.T) + floor * np.eye(n), 0.5 * (R + R.T) + floor * np.eye(n_y)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            P = scipy.linalg.solve_discrete_are(A.T, C.T, Qf, Rf, s=S)
        K = (A @ P @ C.T + S) @ np.linalg.inv(C @ P @ C.T + Rf)
        if np.all(np.isfinite(K)) and np.max(np.abs(np.linalg.eigvals(A - K @ C))) < 1.0:
            return K, "stationary Kalman gain (filter Riccati equation)"
    except (np.linalg.LinAlgError, ValueError):
        pass
    return np.zeros((n, n_y)), "none: the Riccati equation has no stabilising solution (K = 0)"
