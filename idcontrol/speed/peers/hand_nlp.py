"""Peer: the NLP of idcontrol's NMPC written by hand with ``casadi.nlpsol`` (what a user would write).

The same problem as :class:`idcontrol.control.nonlinear_mpc.NonlinearMPC` -- multiple
shooting over ``model.casadi_step()``, the tracking cost about ``(x_s, u_s)`` with the
controller's terminal weight ``P``, hard input bounds, soft state bounds on
``x_1..x_N`` with the exact penalty ``l1 s + l2 s^2`` -- in the labelled sections of
CasADi's own examples, built once with the measured state as the only parameter.  It
gets the IPOPT options idcontrol's NMPC gives IPOPT (:func:`ipopt_options`) and the
same warm start: the previous solution and its multipliers shifted one step (last
step repeated), the measured state as ``x_0``; the first step starts from the
measured state held over the horizon and ``u_s``.
"""

from __future__ import annotations

import numpy as np

from ...control.base import soft_bounded
from ..passes import PeerStep


def ipopt_options(ctrl) -> dict:
    """The ``casadi.nlpsol`` options idcontrol's ``"nmpc"`` (``solver="ipopt"``) gives IPOPT.

    Written out here from :class:`~idcontrol.control.nonlinear_mpc.NonlinearMPC`'s set-up
    (its IPOPT settings, tolerance, iteration cap and warm-start options), then the
    controller's own ``solver_options`` on top, as there.  ``tests/test_speed.py``
    checks that the hand-written NLP with these options takes the iterations idcontrol
    takes, so a change of the controller's settings shows up there.
    """
    return ipopt_settings(ctrl.options)


def ipopt_settings(opts) -> dict:
    """:func:`ipopt_options` from the NMPC's options dataclass itself (no controller needed)."""
    o = {"print_time": False, "record_time": True, "error_on_fail": False,
         "ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.max_iter": int(opts.max_iter), "ipopt.tol": float(opts.tol)}
    if opts.warm_start:
        o.update({"ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-7,
                  "ipopt.warm_start_bound_push": 1e-6, "ipopt.warm_start_mult_bound_push": 1e-6})
    o.update(opts.solver_options)
    return o


class HandNLP:
    """The NMPC problem as one ``casadi.nlpsol`` (IPOPT), shifted warm start, built once.

    Parameters
    ----------
    ctrl : NonlinearMPC
        The idcontrol controller whose problem this is (model, task, target, ``P``,
        slack penalty): only its data is read.
    options : dict
        ``casadi.nlpsol`` options (default: :func:`ipopt_options` of ``ctrl``).
    """

    def __init__(self, ctrl, options: dict | None = None):
        import casadi as ca
        task = ctrl.task
        N, n_x, n_u = task.horizon, task.n_x, task.n_u
        bidx = soft_bounded(task)
        n_b = bidx.size
        self.dims = (N, n_x, n_u, n_b)
        self.options = dict(ipopt_options(ctrl) if options is None else options)
        self.u_s = np.asarray(ctrl.u_s, dtype=float)
        f = ctrl.model.casadi_step()
        x_s, u_s = ca.DM(ctrl.x_s), ca.DM(ctrl.u_s)
        Q, R, P = ca.DM(task.Q), ca.DM(task.R), ca.DM(np.asarray(ctrl.P))
        l1, l2 = float(ctrl.options.slack_l1), float(ctrl.options.slack_l2)

        # --- decision variables: states x_0..x_N, inputs u_0..u_{N-1}, slacks of x_1..x_N
        X = ca.SX.sym("X", n_x, N + 1)
        U = ca.SX.sym("U", n_u, N)
        S = ca.SX.sym("S", n_b, N)
        x_meas = ca.SX.sym("x_meas", n_x)

        # --- objective: tracking cost, terminal cost, exact penalty on the slacks
        J = 0
        for k in range(N):
            dx, du = X[:, k] - x_s, U[:, k] - u_s
            J += ca.bilin(Q, dx, dx) + ca.bilin(R, du, du)
        J += ca.bilin(P, X[:, N] - x_s, X[:, N] - x_s)
        if n_b:
            J += l1 * ca.sum1(ca.vec(S)) + l2 * ca.sumsqr(S)

        # --- constraints: measured initial state, dynamics (multiple shooting), soft state bounds
        g, lbg, ubg = [X[:, 0] - x_meas], [np.zeros(n_x)], [np.zeros(n_x)]
        for k in range(N):
            g.append(X[:, k + 1] - f(X[:, k], U[:, k]))
            lbg.append(np.zeros(n_x)), ubg.append(np.zeros(n_x))
        if n_b:
            Xb = X[bidx.tolist(), 1:]
            g += [ca.vec(Xb - S), ca.vec(Xb + S)]
            lbg += [np.full(N * n_b, -np.inf), np.tile(task.x_min[bidx], N)]
            ubg += [np.tile(task.x_max[bidx], N), np.full(N * n_b, np.inf)]
        self.lbg, self.ubg = np.concatenate(lbg), np.concatenate(ubg)
        self.lbx = np.concatenate([np.full(n_x * (N + 1), -np.inf), np.tile(task.u_min, N), np.zeros(N * n_b)])
        self.ubx = np.concatenate([np.full(n_x * (N + 1), np.inf), np.tile(task.u_max, N), np.full(N * n_b, np.inf)])

        # --- solver, built once
        nlp = {"x": ca.vertcat(ca.vec(X), ca.vec(U), ca.vec(S)), "p": x_meas, "f": J, "g": ca.vertcat(*g)}
        self.solver = ca.nlpsol("hand_nmpc", "ipopt", nlp, self.options)
        self._last = None

    # --- the shifted warm start: each per-step block moves one step forward, the last is repeated
    def _shift_w(self, w):
        N, n_x, n_u, n_b = self.dims
        X = w[:n_x * (N + 1)].reshape(N + 1, n_x)
        U = w[n_x * (N + 1):n_x * (N + 1) + n_u * N].reshape(N, n_u)
        S = w[n_x * (N + 1) + n_u * N:].reshape(N, n_b)
        return np.concatenate([np.vstack([X[1:], X[-1:]]).ravel(), np.vstack([U[1:], U[-1:]]).ravel(),
                               np.vstack([S[1:], S[-1:]]).ravel()])

    def _shift_g(self, lam):
        N, n_x, _, n_b = self.dims
        dyn = lam[:n_x * (N + 1)].reshape(N + 1, n_x)
        parts = [dyn[0], np.vstack([dyn[2:], dyn[-1:]]).ravel()]
        for j in range(2):
            b = lam[n_x * (N + 1) + j * N * n_b:n_x * (N + 1) + (j + 1) * N * n_b].reshape(N, n_b)
            parts.append(np.vstack([b[1:], b[-1:]]).ravel())
        return np.concatenate(parts)

    def step(self, x):
        """``(u_0, info)`` for the measured state ``x``: one NLP solve from the shifted warm start."""
        N, n_x, n_u, n_b = self.dims
        x = np.asarray(x, dtype=float)
        args = dict(p=x, lbx=self.lbx, ubx=self.ubx, lbg=self.lbg, ubg=self.ubg)
        if self._last is None:
            args["x0"] = np.concatenate([np.tile(x, N + 1), np.tile(self.u_s, N), np.zeros(N * n_b)])
        else:
            w, lam_x, lam_g = self._last
            w0 = self._shift_w(w)
            w0[:n_x] = x
            args.update(x0=w0, lam_x0=self._shift_w(lam_x), lam_g0=self._shift_g(lam_g))
        sol = self.solver(**args)
        st = self.solver.stats()
        ok = bool(st.get("success", False))
        w = np.asarray(sol["x"], dtype=float).ravel()
        if ok:
            lam_x, lam_g = (np.asarray(sol[k], dtype=float).ravel() for k in ("lam_x", "lam_g"))
            self._last = (w, lam_x, lam_g)
        u = w[n_x * (N + 1):n_x * (N + 1) + n_u].copy()
        return u, PeerStep(ok=ok, iterations=int(st.get("iter_count", 0)),
                           solver_time=float(st.get("t_wall_total", 0.0)))
