"""The sparse regression behind SINDYc: sequentially thresholded least squares, scaled, per equation.

:func:`stlsq` is pysindy's ``STLSQ`` on the normal equations (``tests/test_sindyc.py`` checks
it against pysindy), :func:`sparse_fit` runs it (or a pysindy optimizer passed through) on
columns and targets scaled to unit RMS, and :func:`fit_coefficients` adds the rational
form's denominator terms.  :mod:`idcontrol.models.sindyc` builds the library and chooses the
threshold; this module only solves.
"""

from __future__ import annotations

import numpy as np

__all__ = ["stlsq", "sparse_fit", "fit_coefficients", "rms"]


def rms(a):
    s = np.sqrt(np.mean(a * a, axis=0))
    return np.where(s > 0, s, 1.0)


def stlsq(theta, Y, threshold, alpha=0.05, max_iter=20, unbias=True) -> np.ndarray:
    """Sequentially thresholded ridge regression, the algorithm of ``pysindy.STLSQ``.

    Each iteration solves, per equation, the ridge problem ``min |y - theta_S w|^2 +
    alpha |w|^2`` on the current support ``S`` and drops coefficients with
    ``|w| < threshold``; it stops when the support no longer changes.  With ``unbias``
    the surviving terms are refitted by ordinary least squares.  Written on the Gram
    matrix, so that the many fits of ``threshold="auto"`` stay cheap (pysindy's
    implementation spends most of its time in scikit-learn's input validation); a test
    checks it against ``pysindy.STLSQ``.

    Parameters
    ----------
    theta : ndarray, shape (N, n_features)
    Y : ndarray, shape (N, n_targets)
    threshold, alpha : float
    max_iter : int
    unbias : bool

    Returns
    -------
    ndarray, shape (n_targets, n_features)
    """
    n_t, n_f = Y.shape[1], theta.shape[1]
    gram, rhs = theta.T @ theta, theta.T @ Y
    # pysindy compares the first support with that of its least-squares initial guess,
    # which has no exact zeros: all features.
    prev = ind = np.ones((n_t, n_f), dtype=bool)
    coef = np.zeros((n_t, n_f))
    for _ in range(max_iter):
        coef = np.zeros((n_t, n_f))
        for i in range(n_t):
            S = np.flatnonzero(ind[i])
            if S.size == 0:
                continue
            w = _solve(gram[np.ix_(S, S)] + alpha * np.eye(S.size), rhs[S, i])
            w[np.abs(w) < threshold] = 0.0
            coef[i, S] = w
        ind = coef != 0
        if ind.all() or np.array_equal(ind, prev):
            break
        prev = ind
    if unbias:
        for i in range(n_t):
            S = np.flatnonzero(np.abs(coef[i]) > 1e-14)
            coef[i] = 0.0
            if S.size:
                coef[i, S] = _solve(gram[np.ix_(S, S)], rhs[S, i])
    return coef


def _solve(G, b):
    # Normal equations of the (RMS-scaled, hence well balanced) problem: a small dense
    # solve, far cheaper than an SVD least squares of the tall matrix; the minimum-norm
    # least-squares solution when the Gram matrix is singular (exactly collinear terms).
    try:
        if np.linalg.cond(G) < 1e12:
            return np.linalg.solve(G, b)
    except np.linalg.LinAlgError:
        pass
    return np.linalg.lstsq(G, b, rcond=None)[0]


def sparse_fit(theta, Y, threshold, opts, passthrough, members=None) -> np.ndarray:
    """Sparse regression on the RMS-scaled problem; coefficients (n_x, n_features) in data units.

    With a pysindy ``EnsembleOptimizer`` as the optimizer, the coefficients of each of its
    models (its ``coef_list``) are appended to ``members`` in data units too.
    """
    col_scale, tgt_scale = rms(theta), rms(Y)
    theta_s, Y_s = theta / col_scale, Y / tgt_scale
    opt = opts["optimizer"]
    if opt is None and not passthrough:
        coef_scaled = stlsq(theta_s, Y_s, threshold, opts["alpha"], opts["max_iter"], opts["unbias"])
    else:
        import copy
        import warnings

        import pysindy as ps
        if opt is None:
            opt = ps.STLSQ(threshold=threshold, alpha=opts["alpha"], max_iter=opts["max_iter"],
                           unbias=opts["unbias"], **passthrough)
        else:
            opt = copy.deepcopy(opt)  # leave the caller's optimizer unfitted
        with warnings.catch_warnings():
            # STLSQ warns when a threshold removes every term of an equation; the zero
            # equation is reported in the model's info instead.
            warnings.filterwarnings("ignore", message="Sparsity parameter is too big")
            opt.fit(theta_s, Y_s)
        coef_scaled = np.asarray(opt.coef_, dtype=float).reshape(Y.shape[1], theta.shape[1])
        if members is not None:
            members.extend(np.asarray(c, dtype=float).reshape(coef_scaled.shape) * tgt_scale[:, None]
                           / col_scale[None, :] for c in getattr(opt, "coef_list", ()))
    return coef_scaled * tgt_scale[:, None] / col_scale[None, :]


def fit_coefficients(theta, Y, G, threshold, opts, passthrough, members=None) -> np.ndarray:
    """Sparse coefficients ``[Xi | D]`` (n_x, n_features + n_denominator) in data units.

    Without a denominator (``G`` None) one multi-target fit.  With one, the rational
    model ``y_i = theta Xi_i / (1 + G D_i)`` is multiplied out, ``y_i = theta Xi_i -
    y_i G D_i``: linear in ``(Xi_i, D_i)``, so each equation is one sparse regression
    on ``[theta, -y_i G]``.
    """
    if G is None:
        return sparse_fit(theta, Y, threshold, opts, passthrough, members)
    out = np.zeros((Y.shape[1], theta.shape[1] + G.shape[1]))
    for i in range(Y.shape[1]):
        y = Y[:, i:i + 1]
        out[i] = sparse_fit(np.hstack([theta, -y * G]), y, threshold, opts, passthrough)[0]
    return out
