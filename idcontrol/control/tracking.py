"""Steady states along a time-varying reference: what a tracking controller aims at, stage by stage.

A tracking task (``Task.reference``) asks the state to follow ``x_ref(t)``.  At each
preview point ``r_k = x_ref(t_k)`` the controllers aim at the *target*

* ``x_t(r_k)``: the model's steady state for ``r_k`` (:func:`idcontrol.models.steady.steady_state`)
  with the tracked components set to ``r_k`` itself, so that the stage cost is taken about
  the reference (a moving reference is not an equilibrium: the cart's velocity reference
  of a sinusoidal position is not zero, the steady state's is);
* ``u_t(r_k)``: the model's steady-state input there (the feed-forward), or the task's
  fixed ``u_ref`` when ``task.input_reference == "fixed"``.

:class:`SteadyStates` computes them for a whole preview window at once:

* for a **linear** model (``model.is_linear``, or the affine prediction model of a linear
  MPC) the weighted least-squares steady state is affine in the reference, so the map
  ``r -> (x_s, u_s)`` is computed once, from ``n_x + 1`` steady-state solves, and a window
  costs one matrix product;
* for a **nonlinear** model each point is solved by ``model.steady_state`` and cached: a
  window slides one step per sample, so a step costs one new solve (a periodic reference
  sampled on the control grid costs none after its first period).  Solving for the
  steady state inside the NMPC's NLP instead would add ``(N + 1)(n_x + n_u)`` variables
  and equality constraints to every solve for values that do not depend on the measured
  state; the cache keeps the NLP as it is.

An offset-free controller (:mod:`idcontrol.control.offset_free`) changes only the
constant input disturbance ``d`` of its model from one step to the next.  For an affine
map that is a shift (:meth:`SteadyStates.input_shifted`): with ``v = u + d`` the
steady-state problem of ``f(x, u + d)`` with ``u_ref`` is that of ``f(x, v)`` with
``u_ref + d``, so the targets move by the map's derivative with respect to ``u_ref``
(:func:`input_sensitivity`) and the rest of the map stays.
"""

from __future__ import annotations

import numpy as np

from ..errors import ModelError
from ..models.steady import steady_state
from .offset_free import input_disturbance

__all__ = ["SteadyStates", "AffineModel", "input_sensitivity", "moved_far", "RELINEARIZE_TOL"]

# A nonlinear model's cache is emptied when it holds this many points (a long non-periodic run).
_CACHE_SIZE = 20000

#: A new input disturbance keeps the linearisation of a nonlinear model at a steady state (its
#: Jacobians, and what is built on them: the sensitivity, the Riccati solution, the QP matrices)
#: while the linearisation point ``(x_s, u_s + d)`` has moved by at most this much relative to
#: ``1 +`` its norm; the Jacobians then differ by about this relative amount, below the solvers'
#: tolerances.  On the tracking presets the point does not move (to rounding): the
#: equilibrium and the tracked states fix it, whatever ``d`` is.
RELINEARIZE_TOL = 1e-9


def moved_far(x, v, x_l, v_l):
    """True when the point ``(x, v)`` is more than :data:`RELINEARIZE_TOL` (relative) from ``(x_l, v_l)``;
    for rows of points (arrays of shape (n, n_x) and (n, n_u)), one answer per row."""
    moved = np.sqrt(np.sum((x - x_l) ** 2, axis=-1) + np.sum((v - v_l) ** 2, axis=-1))
    scale = 1.0 + np.sqrt(np.sum(x_l ** 2, axis=-1) + np.sum(v_l ** 2, axis=-1))
    return ~(moved <= RELINEARIZE_TOL * scale)


class AffineModel:
    """``f(x, u) = x_0 + A (x - x_0) + B (u - u_0) + c``: a linearisation, as a model for ``steady_state``."""

    is_linear = True

    def __init__(self, A, B, x0, u0, c):
        self.A, self.B = np.asarray(A, dtype=float), np.asarray(B, dtype=float)
        self.x0, self.u0, self.c = (np.asarray(v, dtype=float) for v in (x0, u0, c))
        self.n_x, self.n_u = self.B.shape

    def predict(self, x, u):
        return self.x0 + self.A @ (np.asarray(x) - self.x0) + self.B @ (np.asarray(u) - self.u0) + self.c

    def linearize(self, x, u):
        return self.A, self.B


def input_sensitivity(model, task, r=None) -> tuple[np.ndarray, np.ndarray]:
    """``(Kx (n_x, n_u), Ku (n_u, n_u))``: the derivative of an affine model's steady state for the
    reference ``r`` (default ``task.x_ref``) with respect to ``task.u_ref``.

    The weighted least-squares steady state (:func:`~idcontrol.models.steady.steady_state`)
    of an affine model is an affine function of ``u_ref``, so ``n_u + 1`` solves give its
    derivative exactly (to rounding).  With it, the steady state of the model with a
    constant input disturbance ``d`` changed by ``dd`` (``f(x, u + d + dd)``) is the old one
    with ``x_s + Kx dd`` and ``u_s + (Ku - I) dd``: the problem in ``v = u + d`` has its
    ``u_ref`` moved by ``dd``.

    Parameters
    ----------
    model : Model
        Affine (an :class:`AffineModel` of a linearisation, or a linear model).
    task : Task
        Gives ``x_ref``, ``u_ref`` and ``tracked``.
    r : array-like, shape (n_x,), optional
        The reference point (default ``task.x_ref``).
    """
    where = "input_sensitivity"
    r = task.x_ref if r is None else np.asarray(r, dtype=float)
    x0, u0 = _solve(model, task, r, task.u_ref, where)
    n_u = u0.size
    Kx, Ku = np.zeros((x0.size, n_u)), np.zeros((n_u, n_u))
    for j in range(n_u):
        xj, uj = _solve(model, task, r, task.u_ref + np.eye(n_u)[j], where)
        Kx[:, j], Ku[:, j] = xj - x0, uj - u0
    return Kx, Ku


def _solve(model, task, r, u_ref, where):
    x_s, u_s, res = steady_state(model, r, u_ref, selector=task.tracked)
    x_s, u_s = np.asarray(x_s, dtype=float), np.asarray(u_s, dtype=float)
    if not (np.all(np.isfinite(x_s)) and np.all(np.isfinite(u_s)) and np.isfinite(res)):
        raise ModelError(f"{where}: the model has no finite steady state near the reference "
                         f"{np.round(r, 6).tolist()}")
    return x_s, u_s


class SteadyStates:
    """The targets ``(x_t, u_t)`` of a model along reference points.

    Parameters
    ----------
    model : Model
        Anything ``steady_state`` takes (``n_x``, ``n_u``, ``predict``, ``linearize``).
    task : Task
        Gives ``u_ref`` (the input the steady state is drawn towards), ``tracked`` and
        the nominal ``x_ref`` the affine map is expanded about.
    linear : bool, optional
        Use the affine map; default ``model.is_linear``.
    where : str
        Prefix of error messages.
    """

    def __init__(self, model, task, *, linear: bool | None = None, where: str = "steady state"):
        self.model, self.task, self._where = model, task, where
        self.linear = bool(getattr(model, "is_linear", False)) if linear is None else bool(linear)
        self._tracked = np.asarray(task.tracked, dtype=bool)
        self._cache: dict[bytes, tuple | list] = {}
        # a nonlinear model with a constant input disturbance: its points carry their sensitivity, so a
        # new disturbance moves them (input_shifted) instead of solving them again
        self._d = None if self.linear else input_disturbance(model)
        if self.linear:
            r0 = np.asarray(task.x_ref, dtype=float)
            x0, u0 = self._solve(r0)
            n_x = r0.shape[0]
            Mx, Mu = np.zeros((x0.size, n_x)), np.zeros((u0.size, n_x))
            for i in range(n_x):
                xi, ui = self._solve(r0 + np.eye(n_x)[i])
                Mx[:, i], Mu[:, i] = xi - x0, ui - u0
            self._affine = (r0, x0, u0, Mx, Mu)

    def _solve(self, r: np.ndarray):
        return _solve(self.model, self.task, r, self.task.u_ref, self._where)

    def input_shifted(self, model, dx, du) -> "SteadyStates | None":
        """This map for ``model``, the map's model with another constant input disturbance; or None.

        The steady-state problem of ``f(x, u + d)`` is that of ``f(x, v)`` with ``u_ref + d``
        (``v = u + d``), so a change ``dd`` of ``d`` moves each steady state by the derivative
        with respect to ``u_ref`` (:func:`input_sensitivity`): ``(Kx dd, (Ku - I) dd)``.

        * An affine map (``linear``): the derivative with respect to the reference stays and
          the steady state at the nominal reference moves by ``(dx, du)`` (the caller's,
          from the target's sensitivity; the new map's ``model`` stays this one's, what the
          map was computed from).
        * A per-point map of a nonlinear model with an input disturbance: the new map shares
          the cached points, each with its own sensitivity; a point is moved when it is
          looked up, and solved again (with a new linearisation) when it would move more
          than :data:`RELINEARIZE_TOL` from where it was linearised.

        None for a per-point map of a model without an input disturbance.
        """
        out = object.__new__(SteadyStates)
        out.task, out._where, out.linear, out._tracked = self.task, self._where, self.linear, self._tracked
        if self.linear:
            out.model, out._cache, out._d = self.model, {}, None
            r0, x0, u0, Mx, Mu = self._affine
            out._affine = (r0, x0 + dx, u0 + du, Mx, Mu)
            return out
        d = input_disturbance(model)
        if self._d is None or d is None:
            return None
        out.model, out._cache, out._d = model, self._cache, d
        return out

    def _disturbed_points(self, refs, X, U) -> None:
        """``X``, ``U`` at ``refs`` for a nonlinear model with an input disturbance: the cached points of
        another disturbance moved together (one batched shift), the others solved."""
        d, cache = self._d, self._cache
        keys = [r.tobytes() for r in refs]
        hits = [cache.get(key) for key in keys]
        move = [k for k, hit in enumerate(hits) if hit is not None and hit[2] is not d]
        if move:
            x, u, d_hit, Kx, Ku, x_l, v_l = (np.array([hits[k][i] for k in move]) for i in range(7))
            dd = d - d_hit
            x2 = x + np.einsum("kij,kj->ki", Kx, dd)
            u2 = u - dd + np.einsum("kij,kj->ki", Ku, dd)
            near = ~moved_far(x2, u2 + d, x_l, v_l)
            for j, k in enumerate(move):
                if near[j]:
                    hit = hits[k]
                    hit[0], hit[1], hit[2] = x2[j], u2[j], d
                else:
                    hits[k] = None          # moved too far from its linearisation: solved again below
        for k, hit in enumerate(hits):
            if hit is None or hit[2] is not d:
                hit = hits[k] = cache[keys[k]] = self._point(refs[k])
            X[k], U[k] = hit[0], hit[1]

    def _point(self, r: np.ndarray):
        """The cache entry ``[x, u, d, Kx, Ku, x_l, v_l]`` of point ``r``, solved for the current disturbance
        ``d``: the steady state, its sensitivity to ``u_ref`` and its linearisation point ``(x, u + d)``."""
        d = self._d
        x, u = self._solve(r)
        A, B = self.model.linearize(x, u)
        c = np.asarray(self.model.predict(x, u), dtype=float) - x
        Kx, Ku = input_sensitivity(AffineModel(A, B, x, u, c), self.task, r)
        return [x, u, d, Kx, Ku, x.copy(), u + d]

    def __call__(self, refs) -> tuple[np.ndarray, np.ndarray]:
        """``(X_t (n, n_x), U_t (n, n_u))`` for reference points ``refs`` (n, n_x).

        With ``task.input_reference == "fixed"`` every ``U_t`` is the task's ``u_ref``.
        """
        X, U = self._targets(refs)
        if self.task.input_reference == "fixed":
            U[:] = self.task.u_ref
        return X, U

    def _targets(self, refs) -> tuple[np.ndarray, np.ndarray]:
        refs = np.atleast_2d(np.asarray(refs, dtype=float))
        if self.linear:
            r0, x0, u0, Mx, Mu = self._affine
            d = refs - r0
            X, U = x0 + d @ Mx.T, u0 + d @ Mu.T
        else:
            if len(self._cache) > _CACHE_SIZE:
                self._cache.clear()
            X, U = np.empty((refs.shape[0], self.model.n_x)), np.empty((refs.shape[0], self.model.n_u))
            if self._d is not None:
                self._disturbed_points(refs, X, U)
                X[:, self._tracked] = refs[:, self._tracked]
                return X, U
            for k, r in enumerate(refs):
                key = r.tobytes()
                hit = self._cache.get(key)
                if hit is None:
                    hit = self._cache[key] = self._solve(r)
                X[k], U[k] = hit
        X[:, self._tracked] = refs[:, self._tracked]
        return X, U
