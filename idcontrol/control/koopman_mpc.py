"""Koopman MPC: linear MPC in the lifted space of a DMDc/EDMDc model (Korda & Mezic 2018).

The model predicts with ``z+ = A z + B u``, ``x = C z`` from ``z_0 = lift(x)``.  Because
that predictor is linear, the lifted states can be condensed out: with deviations
``dz = z - z_s``, ``du = u - u_s`` from the model's steady state (``z_s = lift(x_s)``,
see :meth:`~idcontrol.control.base.Controller._set_target`),

    dZ = Phi dz_0 + Gamma dU + rho,     dX = (I_N kron C) dZ,

with the prediction matrices ``Phi``, ``Gamma``, ``rho`` built once.  The QP then has
only the inputs (and the slacks of the soft state bounds) as variables::

    min  dU' H dU + 2 dU' (F dz_0 + f_0) + sum l1 s + l2 s^2
    s.t. u_min - u_s <= du_k <= u_max - u_s                    (hard)
         x_min - x_s - s_k <= C dz_k <= x_max - x_s + s_k      (soft, k = 1..N)

``H`` (N n_u x N n_u) is dense and fixed; an ``act`` costs one lift, a few products
with ``dz_0`` and an OSQP solve whose size does not depend on the lift dimension.
Stage cost on the outputs ``C z``, terminal cost ``dz_N' P_z dz_N`` with ``P_z`` the
Riccati solution for ``(A, B, C'QC, R)`` (or ``C' task.P C``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import IncompatibleError
from ._osqp import OSQPOptions, PatternedMatrix, osqp_settings, run_osqp, shift_blocks
from .base import Controller, Plan, soft_bounded
from .lifted import is_lifted

__all__ = ["KoopmanMPC", "KoopmanMPCOptions"]


@dataclass(frozen=True)
class KoopmanMPCOptions(OSQPOptions):
    """Options of ``"koopman_mpc"``: the OSQP settings of :class:`~idcontrol.control._osqp.OSQPOptions`."""


class KoopmanMPC(Controller):
    """Condensed linear MPC on the lifted predictor of a :class:`~idcontrol.models.LiftedLinearModel`.

    Attributes
    ----------
    P : ndarray, shape (n_z, n_z)
        Terminal weight on the lifted state.
    H : ndarray, shape (N n_u, N n_u)
        Hessian of the condensed QP (without the factor 2).
    solver : osqp.OSQP
    """

    name = "koopman_mpc"
    Options = KoopmanMPCOptions

    def _lifted_space(self) -> bool:
        if not is_lifted(self.model):
            name = getattr(self.model, "name", type(self.model).__name__)
            raise IncompatibleError(
                f"koopman_mpc needs a model that is linear in a lifted space (dmdc, edmdc: a LiftedLinearModel "
                f"with A, B, C and lift); {name!r} ({type(self.model).__name__}) is not. Use 'mpc' or 'nmpc' for it")
        return True

    def _solver_errors(self):
        import osqp
        return super()._solver_errors() + (osqp.OSQPException,)

    def _setup(self) -> None:
        import osqp
        task, opts = self.task, self.options
        A, B, C = (np.asarray(getattr(self.model, k), dtype=float) for k in ("A", "B", "C"))
        N, n_u, n_z = task.horizon, task.n_u, A.shape[0]
        bidx = soft_bounded(task)
        n_b = bidx.size
        self.P = C.T @ task.P @ C if task.P is not None else np.array(self._backup.P)
        # z_s = lift(x_s) is generally not an equilibrium of the lifted recursion; its residual
        # A z_s + B u_s - z_s is left out of the prediction on purpose (see Controller._set_target).
        r_s = np.zeros(n_z)

        # --- prediction matrices: dZ_k = Phi_k dz0 + sum_j Gamma_kj du_j + rho_k, k = 1..N
        Phi = np.empty((N, n_z, n_z))
        rho = np.empty((N, n_z))
        Gamma = np.zeros((N, n_z, N, n_u))
        Ak, r = np.eye(n_z), np.zeros(n_z)
        for k in range(N):
            Ak = A @ Ak
            r = A @ r + r_s
            Phi[k], rho[k] = Ak, r
        AjB = [B]
        for _ in range(1, N):
            AjB.append(A @ AjB[-1])
        for k in range(N):          # dZ_{k+1} depends on du_j, j <= k, through A^{k-j} B
            for j in range(k + 1):
                Gamma[k, :, j, :] = AjB[k - j]
        Gamma = Gamma.reshape(N * n_z, N * n_u)
        Phi = Phi.reshape(N * n_z, n_z)
        rho = rho.reshape(N * n_z)

        # --- cost: stage weight C'QC on dz_1..dz_{N-1}, P on dz_N, R on every du
        Qz = C.T @ task.Q @ C
        Wdiag = [Qz] * (N - 1) + [self.P]
        QG = np.vstack([W @ Gamma[k * n_z:(k + 1) * n_z] for k, W in enumerate(Wdiag)])   # Qbar Gamma
        self.H = Gamma.T @ QG + np.kron(np.eye(N), task.R)
        self.H = 0.5 * (self.H + self.H.T)
        self._F = QG.T @ Phi          # q_u = 2 (F dz0 + f0)
        self._f0 = QG.T @ rho

        # --- output predictions of the bounded components, k = 1..N
        Cb = C[bidx]
        Cbar_b = np.kron(np.eye(N), Cb)                     # (N n_b, N n_z)
        self._G = Cbar_b @ Gamma                            # (N n_b, N n_u)
        self._Gz = Cbar_b @ Phi                             # (N n_b, n_z)
        self._g0 = Cbar_b @ rho
        self._Cbar = np.kron(np.eye(N), C)
        self._Gamma, self._Phi, self._rho = Gamma, Phi, rho
        self._x_hi = np.tile(task.x_max[bidx] - self.x_s[bidx], N)
        self._x_lo = np.tile(task.x_min[bidx] - self.x_s[bidx], N)

        # --- QP: variables v = [dU (N n_u), s (N n_b)]
        nU, nS = N * n_u, N * n_b
        Pm = PatternedMatrix((nU + nS, nU + nS))
        Pm.add(0, 0, 2.0 * self.H, upper=True)
        if nS:
            Pm.add_diag(nU, nU, np.full(nS, 2.0 * opts.slack_l2))
        self._q = np.zeros(nU + nS)
        self._q[nU:] = opts.slack_l1
        # rows [inputs (nU) | upper soft (nS) | lower soft (nS) | slack >= 0 (nS)]
        Am = PatternedMatrix((nU + 3 * nS, nU + nS))
        Am.add_diag(0, 0, np.ones(nU))
        if nS:
            Am.add(nU, 0, self._G)
            Am.add_diag(nU, nU, -np.ones(nS))
            Am.add(nU + nS, 0, self._G)
            Am.add_diag(nU + nS, nU, np.ones(nS))
            Am.add_diag(nU + 2 * nS, nU, np.ones(nS))
        self._lo = np.concatenate([np.tile(task.u_min - self.u_s, N), np.full(nS, -np.inf), np.zeros(nS),
                                   np.zeros(nS)])
        self._hi = np.concatenate([np.tile(task.u_max - self.u_s, N), np.zeros(nS), np.full(nS, np.inf),
                                   np.full(nS, np.inf)])
        self.solver = osqp.OSQP()
        self.solver.setup(Pm.build(), self._q, Am.build(), self._lo, self._hi, **osqp_settings(opts, self._where))
        self._dims = (N, n_u, n_b, n_z)
        self._vblocks = [(0, N, n_u), (nU, N, n_b)]
        self._yblocks = [(0, N, n_u), (nU, N, n_b), (nU + nS, N, n_b), (nU + 2 * nS, N, n_b)]

    def _reset(self) -> None:
        self._warm = None

    def _solve(self, x: np.ndarray) -> Plan:
        N, n_u, n_b, n_z = self._dims
        nU, nS = N * n_u, N * n_b
        dz0 = self._regulated_state(x) - self.z_s
        if not np.all(np.isfinite(dz0)):
            raise ArithmeticError(f"{self.name}: lift(x) is not finite at x = {x.tolist()}")
        self._q[:nU] = 2.0 * (self._F @ dz0 + self._f0)
        if nS:
            off = self._Gz @ dz0 + self._g0
            self._hi[nU:nU + nS] = self._x_hi - off
            self._lo[nU + nS:nU + 2 * nS] = self._x_lo - off
        self.solver.update(q=self._q, l=self._lo, u=self._hi)
        if self.options.warm_start and self._warm is not None:
            steps = self._age + 1
            self.solver.warm_start(x=shift_blocks(self._warm[0], self._vblocks, steps),
                                   y=shift_blocks(self._warm[1], self._yblocks, steps))
        res, success, status, iters, t_solver = run_osqp(self.solver)
        v = np.asarray(res.x, dtype=float)
        self._last = (v, np.asarray(res.y, dtype=float))
        dU = v[:nU]
        dX = (self._Cbar @ (self._Phi @ dz0 + self._Gamma @ dU + self._rho)).reshape(N, -1)
        X = np.vstack([x, self.x_s + dX])
        return Plan(u=self.u_s + dU.reshape(N, n_u), x=X, status=status, success=success, iterations=iters,
                    solver_time=t_solver)

    def _accepted(self, plan: Plan) -> None:
        self._warm = self._last
