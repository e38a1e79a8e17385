"""Steady-state target calculation: the model's (x_s, u_s) that realise a reference.

A controller that regulates ``x - x_ref`` with ``u`` about ``u_ref`` settles off target
on a model whose equilibrium is not exactly at the reference (a small bias, a small
steady-state gain error).  Regulating about the model's own steady state removes that
offset with respect to the model.

The target solves, in order of priority (weighted least squares, Gauss-Newton on the
model's linearisation):

1. ``x_s = f(x_s, u_s)`` (an equilibrium of the model),
2. ``S x_s = S x_ref`` (the tracked components are on the reference),
3. ``(x_s, u_s)`` as close as possible to ``(x_ref, u_ref)``.
"""

from __future__ import annotations

import numpy as np

from ..errors import as_array

_W_EQUILIBRIUM = 1e9
_W_TRACK = 1e6


def steady_state(model, x_ref, u_ref=None, *, selector=None, max_iter: int = 30, tol: float = 1e-10):
    """Return ``(x_s, u_s, residual)`` where ``residual = ||x_s - f(x_s, u_s)||``."""
    n_x, n_u = model.n_x, model.n_u
    x_ref = as_array("x_ref", x_ref, shape=(n_x,))
    u_ref = np.zeros(n_u) if u_ref is None else as_array("u_ref", u_ref, shape=(n_u,))
    S = np.eye(n_x) if selector is None else np.eye(n_x)[np.asarray(selector, dtype=bool)]
    x, u = x_ref.copy(), u_ref.copy()
    eye = np.eye(n_x)
    for _ in range(max_iter):
        A, B = model.linearize(x, u)
        f = model.predict(x, u)
        # Unknowns d = [dx; du].  Rows: equilibrium, tracking, proximity.
        M = np.vstack([
            _W_EQUILIBRIUM * np.hstack([A - eye, B]),
            _W_TRACK * np.hstack([S, np.zeros((S.shape[0], n_u))]),
            np.eye(n_x + n_u),
        ])
        rhs = np.concatenate([
            _W_EQUILIBRIUM * (x - f),
            _W_TRACK * (S @ (x_ref - x)),
            np.concatenate([x_ref - x, u_ref - u]),
        ])
        d = np.linalg.lstsq(M, rhs, rcond=None)[0]
        x, u = x + d[:n_x], u + d[n_x:]
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(u))):
            return x_ref.copy(), u_ref.copy(), float("inf")
        if np.linalg.norm(d) < tol * (1 + np.linalg.norm(np.concatenate([x, u]))):
            break
    residual = float(np.linalg.norm(x - model.predict(x, u)))
    return x, u, residual
