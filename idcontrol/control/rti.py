"""Real-time iteration (RTI) for the NMPC: one Gauss-Newton SQP step per sample on the shifted plan.

The NLP of :class:`~idcontrol.control.nonlinear_mpc.NonlinearMPC` (multiple shooting,
quadratic tracking cost, soft state bounds) is solved approximately each sample, as in
Diehl, Bock & Schlöder (2005):

1. **Linearise** the dynamics along the previous plan shifted one step (``x_0`` the
   measured state): ``x_{k+1} ~ f_k + A_k (x_k - xb_k) + B_k (u_k - ub_k)`` with the
   CasADi Jacobians of the model's one-step map, all N stages in one mapped call
   (``Function.map``).
2. **Condense** the QP in the step ``(du, ds)``: the state steps follow from the
   linearised dynamics (including the multiple-shooting defects ``f_k - xb_{k+1}``),
   so only the inputs and the slacks are variables, as in the condensed linear MPC.
   The cost is exactly quadratic, so its Hessian (``2 Q``, ``2 R``, ``2 P``, ``2 l2``)
   is the Gauss-Newton Hessian of the Lagrangian (the dynamics' curvature dropped).
3. **Solve** the dense QP with DAQP (:mod:`idcontrol.control.daqp_qp`), warm-started
   from the previous sample's active set shifted one step (the Hessian changes every
   sample, so DAQP factorises anyway).

Safeguards, each recorded in the step's status:

* **more iterations where the step is large**: while the input step exceeds
  ``rti_step_tol`` of the input range, linearise again at the new iterate and take
  another step, up to ``rti_max_iter`` steps (a sample where the reference, a
  disturbance or noise moved the optimum far);
* **IPOPT where the QP fails** (infeasible, iteration limit) or the iterate is not
  finite: the full NLP, built once alongside, is solved from the current iterate;
* **IPOPT for the first sample** after :meth:`~idcontrol.control.base.Controller.reset`
  (no plan to shift): RTI starts from a converged solution.
"""

from __future__ import annotations

import numpy as np

from .base import shift_index
from .daqp_qp import DAQPLoop, active_set, daqp_settings

__all__ = ["RealTimeIteration"]


class RealTimeIteration:
    """The RTI solver of one :class:`~idcontrol.control.nonlinear_mpc.NonlinearMPC`.

    Parameters
    ----------
    ctrl : NonlinearMPC
        Provides the task, the options, ``_dims``, the soft-bounded indices and the
        IPOPT solver of the same NLP (``ctrl.solver``).
    f : callable
        ``f(x, u, theta)`` on CasADi symbols: the NLP's one-step map.
    n_theta : int
        Length of ``theta``.
    jit : bool
        Compile the stage function of the linearisation (CasADi code generation).
    """

    def __init__(self, ctrl, f, n_theta: int, *, jit: bool = False):
        import casadi as ca
        task, opts = ctrl.task, ctrl.options
        N, n_x, n_u, n_b = ctrl._dims
        self.ctrl, self.N, self.n_x, self.n_u, self.n_b = ctrl, N, n_x, n_u, n_b
        self.bidx = ctrl._bidx
        x, u, th = ca.SX.sym("x", n_x), ca.SX.sym("u", n_u), ca.SX.sym("theta", n_theta)
        fx = f(x, u, th)
        # with jit, CasADi generates C for the stage function (value and Jacobians) and compiles it
        jit_opts = {"jit": True, "compiler": "shell", "jit_name": "idcontrol_rti_stage",
                    "jit_options": {"flags": ["-O2"], "verbose": False}} if jit else {}
        one = ca.Function("rti_stage", [x, u, th],
                          [ca.densify(fx), ca.densify(ca.jacobian(fx, x)), ca.densify(ca.jacobian(fx, u))], jit_opts)
        self.lin = one.map(N)                  # all N stages in one call
        # called through a buffer: numpy arrays in and out without DM conversions (CasADi's
        # column-major (n_x, N) is numpy's row-major (N, n_x))
        self._in = [np.zeros((N, n_x)), np.zeros((N, n_u)), np.zeros((N, n_theta))]
        self._out = [np.zeros((N, n_x)), np.zeros((N, n_x, n_x)), np.zeros((N, n_u, n_x))]
        self._buf, self._eval = self.lin.buffer()
        for i, a in enumerate(self._in):
            self._buf.set_arg(i, memoryview(a))
        for i, a in enumerate(self._out):
            self._buf.set_res(i, memoryview(a))
        self._R_bar = np.kron(np.eye(N), 2.0 * np.asarray(task.R, dtype=float))
        self._G = np.zeros((N + 1, n_x, N * n_u))
        self._h = np.zeros((N + 1, n_x))
        self._W = np.empty((N + 1, n_x, n_x))
        self._W[:N] = np.asarray(task.Q, dtype=float)
        self.Q, self.R = np.asarray(task.Q, dtype=float), np.asarray(task.R, dtype=float)
        self.l1, self.l2 = float(opts.slack_l1), float(opts.slack_l2)
        self.u_lo, self.u_hi = task.u_min, task.u_max
        self.span = np.where(np.isfinite(task.u_max - task.u_min), task.u_max - task.u_min, 1.0)
        self.x_lo, self.x_hi = task.x_min[self.bidx], task.x_max[self.bidx]
        self.step_tol, self.max_iter = float(opts.rti_step_tol), int(opts.rti_max_iter)
        nU, nS = N * n_u, N * n_b
        # DAQP rows: simple bounds on du, then the soft rows of the bounded states (stages 1..N)
        self._qp = None
        self._settings = daqp_settings(opts.daqp_settings, ctrl._where)
        self._blocks = [(0, N, n_u), (nU, N, n_b)]
        self._cold = np.zeros(nU + nS, dtype=np.int32)
        self._x_lo_all, self._x_hi_all = np.tile(self.x_lo, N), np.tile(self.x_hi, N)
        self._index_cache: dict[int, np.ndarray] = {}

    # --- one QP ------------------------------------------------------------------------------
    def _qp_step(self, X, U, Xt, Ut, P, theta, sense):
        """Linearise at ``(X, U)`` and solve the condensed QP; ``(dX, dU, lam, ok, status, iters)``."""
        N, n_x, n_u, n_b = self.N, self.n_x, self.n_u, self.n_b
        self._in[0][:] = X[:N]
        self._in[1][:] = U
        self._in[2][:] = theta
        self._eval()
        F, At, Bt = self._out                 # At[k] = A_k', Bt[k] = B_k'
        d = F - X[1:]                          # defects of the multiple shooting
        nU = N * n_u
        # dx_k = G_k du + h_k  (dx_0 = 0: x_0 is the measured state); G_k has columns < k n_u only
        G, h = self._G, self._h
        for k in range(N):
            c = k * n_u
            if c:
                np.matmul(At[k].T, G[k, :, :c], out=G[k + 1, :, :c])
            G[k + 1, :, c:c + n_u] = Bt[k].T
            h[k + 1] = At[k].T @ h[k] + d[k]
        # cost: sum_k |x_k + dx_k - xt_k|_W^2 + |u_k + du_k - ut_k|_R^2 (+ the soft rows' penalty)
        E = X + h - Xt                                                              # (N+1, n_x)
        W = self._W
        W[N] = P
        WG = np.matmul(W, G)                                                        # (N+1, n_x, nU)
        Gs, WGs = G.reshape(-1, nU), WG.reshape(-1, nU)
        H_uu = Gs.T @ WGs
        H_uu *= 2.0
        H_uu += self._R_bar
        f_u = 2.0 * (WGs.T @ E.ravel()) + 2.0 * ((U - Ut[:N]) @ self.R).ravel()
        # soft rows x_min <= x_b + dx_b <= x_max (stages 1..N), relaxed by DAQP with the NLP's
        # exact penalty l1 s + l2 s^2: the slacks are not QP variables
        nS = N * n_b
        Gb = G[1:, self.bidx, :].reshape(nS, nU)
        xb = (X[1:, self.bidx] + h[1:, self.bidx]).ravel()
        bl = np.concatenate([(self.u_lo - U).ravel(), self._x_lo_all - xb])
        bu = np.concatenate([(self.u_hi - U).ravel(), self._x_hi_all - xb])
        if self._qp is None:
            rows = np.arange(nU, nU + nS)
            self._qp = DAQPLoop(H_uu, Gb, f_u, bl, bu, self._settings,
                                soft=(rows, np.full(nS, 0.5 / self.l2) if self.l2 > 0 else np.full(nS, 1e12),
                                      np.full(nS, self.l1)))
        else:
            self._qp.set_matrices(H_uu, Gb)
        v, lam, ok, status, iters, _ = self._qp.solve(f_u, bl, bu, sense)
        dU = v.reshape(N, n_u)
        dX = (Gs @ v).reshape(N + 1, n_x) + h
        return dX, dU, lam, ok, status, iters

    # --- one sample ------------------------------------------------------------------------------
    def solve(self, x: np.ndarray, p: np.ndarray, warm):
        """The plan at measured state ``x`` for NLP parameters ``p``, from ``warm = (w, lam, steps)``: the
        previous plan's NLP vector already shifted, its QP multipliers (None after an IPOPT solve)
        and its age in samples.

        Returns ``(X (N+1, n_x), U (N, n_u), w, lam, status, iterations, success)``.
        """
        N, n_x, n_u = self.N, self.n_x, self.n_u
        Xt = p[n_x:n_x + n_x * (N + 1)].reshape(N + 1, n_x)
        Ut = p[n_x + n_x * (N + 1):n_x + n_x * (N + 1) + n_u * N].reshape(N, n_u)
        off = n_x + n_x * (N + 1) + n_u * N
        P = p[off:off + n_x * n_x].reshape(n_x, n_x).T
        theta = p[off + n_x * n_x:]
        w, lam_prev, steps = warm
        X = w[:n_x * (N + 1)].reshape(N + 1, n_x).copy()
        U = w[n_x * (N + 1):n_x * (N + 1) + n_u * N].reshape(N, n_u).copy()
        X[0] = x
        sense = active_set(lam_prev)[self._shift_index(steps)] if lam_prev is not None else self._cold
        total, lam, status = 0, None, "rti"
        for it in range(self.max_iter):
            dX, dU, lam, ok, qp_status, iters = self._qp_step(X, U, Xt, Ut, P, theta, sense)
            total += iters
            if not ok or not (np.all(np.isfinite(dU)) and np.all(np.isfinite(dX))):
                return X, U, None, None, f"qp failed ({qp_status})", total, False
            X, U = X + dX, U + dU
            X[0] = x
            sense = active_set(lam)          # the next iteration starts where this one ended
            if np.max(np.abs(dU) / self.span) <= self.step_tol:
                status = "rti" if it == 0 else f"rti ({it + 1} iterations)"
                break
        else:
            status = f"rti ({self.max_iter} iterations, last step above rti_step_tol)"
        # the NLP's slacks at the new plan: the violations of the soft bounds
        Xb = X[1:, self.bidx]
        S = np.maximum(0.0, np.maximum(Xb - self.x_hi, self.x_lo - Xb))
        w_new = np.concatenate([X.ravel(), U.ravel(), S.ravel()])
        return X, U, w_new, lam, status, total, True

    def _shift_index(self, steps: int) -> np.ndarray:
        """Gather index shifting the DAQP rows' active set ``steps`` samples forward (cached)."""
        idx = self._index_cache.get(steps)
        if idx is None:
            idx = self._index_cache[steps] = shift_index(self._blocks, self._cold.size, steps)
        return idx

