"""Linear MPC, built once and only updated in the loop: sparse or condensed, solved by DAQP or OSQP.

The optimal control problem, in deviations ``dz = z - z_s``, ``du = u - u_s`` from the
model's steady state (offset-free with respect to the model; ``z = x`` for a model
linearised at its steady state, ``z = lift(x)`` in the lifted space of a DMDc/EDMDc
model, see :mod:`idcontrol.control.koopman_mpc`)::

    min   sum_{k<N} dz_k' C'QC dz_k + du_k' R du_k  +  dz_N' P dz_N  +  sum_k l1 s_k + l2 s_k^2
    s.t.  dz_0 = z - z_s                                    (measured state)
          dz_{k+1} = A_k dz_k + B_k du_k + c_k              (model, linearised)
          u_min - u_s <= du_k <= u_max - u_s                (hard)
          x_min - x_s - s_k <= C dz_k <= x_max - x_s + s_k,  s_k >= 0,  k = 1..N   (soft)

``C = I`` outside the lifted space.

On a tracking task (``task.reference``) the stage costs are about the targets of the
preview instead, ``(C dz_k - dx_t,k)' Q (C dz_k - dx_t,k) + (du_k - du_t,k)' R (du_k - du_t,k)``
and ``(dz_N - dz_t,N)' P (dz_N - dz_t,N)``, with ``x_t,k``, ``u_t,k`` the steady states of
the prediction model along ``task.reference.window(k dt, N, dt)`` (tracked components
on the reference; :class:`~idcontrol.control.tracking.SteadyStates`: an affine map of the
reference, computed once, for the linearisation; per point and cached for a nonlinear
lifted model) and ``dz_t,N = lift(x_t,N) - z_s`` in the lifted space.  The deviations
stay about the nominal ``(z_s, u_s)``, so only the linear cost ``q`` changes from step
to step (condensed: ``q = q_0 + F dz_0 + T' q_ref``): the matrices and the bounds are
those of the regulation problem.

There is one builder, :class:`LinearMPC`: it
assembles this problem with states, inputs and slacks as decision variables
(*sparse*: the KKT matrix grows linearly with the horizon) and, for a subclass with
``condensed = True``, eliminates the states through the dynamics rows (*condensed*:
only the inputs and the slacks stay, so the QP size does not depend on the state or
lift dimension).  The slack scaling, the OSQP accuracy settings and the warm start
are the same in both.

``P`` is the Riccati solution of the linearisation at ``(x_s, u_s)`` (or ``task.P``),
so without active bounds the first input equals the LQR input.  The QP is set up
once in ``__init__`` on a fixed sparsity pattern; each ``act`` only updates the
initial-state bounds (condensed: the linear cost and the bounds; with
``relinearize=True`` also the dynamics values in place), warm-starts from the
shifted previous solution and solves.  :meth:`~idcontrol.control.base.Controller.update_model`
and :meth:`~idcontrol.control.base.Controller.set_reference` write a new model or
target into the same OSQP problem (``OSQP.update(Px=, Ax=, l=, u=)``), and
:meth:`LinearMPC.qp_data` returns the QP as OSQP saw it at the last step (so a test
can solve the very same QP exactly).

The QP solver (option ``qp_solver``): **DAQP** (a dual active-set method, the default
for condensed problems of up to :data:`DAQP_MAX_VARIABLES` variables) solves the
condensed QP -- for ``"mpc"`` too -- exactly, set up once with the dense condensed
Hessian and rows, then per step updated with the linear term and the bounds and
started from the previous solve's active set (:mod:`idcontrol.control.daqp_qp`);
**OSQP** (ADMM) solves the controller's own formulation (sparse for ``"mpc"``) with the
accuracy settings of :class:`LinearMPCOptions`, and is the one that takes
``relinearize=True`` and large problems.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from ..errors import ControllerWarning, ModelError, OptionError, check_bool, check_choice, check_fraction, check_int
from ._osqp import FixedPattern, OSQPLoop, OSQPOptions, PatternedMatrix, osqp_settings
from .base import Controller, Plan, Shift, soft_bounded, terminal_weight
from .daqp_qp import DAQP_WARM_STARTS, DAQPLoop, active_set, daqp_settings
from .tracking import AffineModel, SteadyStates

__all__ = ["LinearMPC", "MPCOptions", "LinearMPCOptions", "QPData", "QP_SOLVERS", "DAQP_MAX_VARIABLES"]

#: values of the option ``qp_solver``
QP_SOLVERS = ("auto", "osqp", "daqp")

#: ``qp_solver="auto"`` takes DAQP up to this many condensed variables, OSQP above.  DAQP
#: factorises the dense condensed Hessian (n^3 at setup and after a model change, up to n^2
#: per change of the active set).  Measured per ``act`` on the presets (90-120 variables) and
#: on pendulum_hard with horizons 100 and 150 (300, 450 variables), DAQP was the faster at
#: every size; above this bound the sparse OSQP problem,
#: whose cost grows linearly with the horizon, is the safer default.
DAQP_MAX_VARIABLES = 500

# The slack columns are scaled: the QP's variable is s / _SLACK_SCALE, so its linear cost
# is slack_l1 * _SLACK_SCALE (1e3, not 1e4).  Same problem, same solution; but OSQP's
# relative dual tolerance is eps_rel * max(||Px||, ||A'y||, ||q||), and with the exact
# penalty's 1e4 in q it was 1e4 * eps_rel even with every state bound inactive.  A much
# smaller scale makes the cost scaling of OSQP no longer normalise the penalty: when a
# soft bound is active (a start outside it) ADMM then needs thousands of iterations.
# Measured (on 6 closed loops each of the cart and the pendulum, first input against the
# exact QP solution from active-set DAQP, and the cart started 0.2 m outside its bound):
# 1e-1 is accurate to 6.5e-3 of the input range and never hits max_iter; 1e-2 and 1 each
# hit it once from the start outside.
_SLACK_SCALE = 1e-1


@dataclass(frozen=True)
class LinearMPCOptions(OSQPOptions):
    """The accuracy settings every linear MPC shares (``"mpc"``, ``"koopman_mpc"``, AdaptiveMPC).

    The defaults differ from OSQP's where the answer needs it: ``eps_abs = 1e-4``,
    ``eps_rel = 3e-4``, ``polishing = True`` and a refinement where polishing fails.  With
    them the applied input is within 1 % of the input range of the exact QP solution
    (active-set DAQP) at every step of closed loops on the ``cart``, ``pendulum`` and
    ``pendulum_hard`` tasks, for the sparse and the condensed formulation, and no step
    of the tests' OSQP loops takes more than half of ``max_iter``
    (``tests/test_mpc_accuracy.py`` checks both).  Polishing is what makes the answer
    exact: the slack penalty puts 1e3 in the linear cost, so OSQP's relative dual
    tolerance is ``1e3 * eps_rel`` even when no state bound is active, and with the
    cart's small input weight an unpolished answer is tens of percents of the input range
    off near the braking point (the test of the refinement checks that it misses the
    contract without it).  A tighter ``eps_rel`` buys little accuracy and costs
    iterations: at 1e-4 the worst step of the cart loops takes about 45 % of
    ``max_iter`` (``python examples/osqp_iterations.py --option eps_rel=1e-4``).

    Attributes
    ----------
    refine : float
        When polishing fails (OSQP's guess of the active set was wrong), solve on from
        the iterate with the tolerances ``eps * refine`` and polish again; 0 turns it
        off.  Costs iterations only at those steps.
    refine_max_iter : int
        Iterations the refinement may take; when it does not converge within them the
        first answer stands.  ADMM converges slowly to tight tolerances, and a refinement
        allowed ``max_iter`` iterations was what took steps past ``max_iter``; with the
        budget a step whose polishing failed takes at most ``max_iter + refine_max_iter``.
    qp_solver : {"auto", "osqp", "daqp"}
        ``"daqp"``: the condensed QP (inputs and slacks only) solved by DAQP, a dual
        active-set method, set up once and warm-started from the previous plan's active
        set shifted one step: exact (no tolerance settings), and on small problems
        several times faster than OSQP.  ``"osqp"``: OSQP on the formulation of the
        controller (sparse for ``"mpc"``, condensed for ``"koopman_mpc"``), with the
        settings above.  ``"auto"`` (default): DAQP when the condensed QP has at most
        ``DAQP_MAX_VARIABLES`` variables (``horizon * (n_u + number of bounded states)``)
        and the model is not relinearised (``relinearize=True`` needs OSQP), else OSQP.
        The OSQP settings (``eps_*``, ``polishing``, ``refine``, ``osqp_settings``,
        ``max_iter``, ``adaptive_rho_interval``) do not apply to DAQP.
    daqp_settings : dict
        DAQP settings by DAQP's names (for example ``{"primal_tol": 1e-8}``); default
        DAQP's, with ``iter_limit`` 2000.
    daqp_warm_start : {"previous", "shifted"}
        The active set DAQP starts from (with ``warm_start=True``): the last solve's,
        kept in DAQP's workspace with its factorisation (default), or the last plan's
        shifted one step (factorised anew every step); see
        :mod:`idcontrol.control.daqp_qp`.  After a fallback (a plan more than one step
        old) the shifted one is used either way; after :meth:`reset`, none (a cold start).
    """

    eps_abs: float = 1e-4
    eps_rel: float = 3e-4
    polishing: bool = True
    refine: float = 1e-2
    refine_max_iter: int = 500
    qp_solver: str = "auto"
    daqp_settings: dict = field(default_factory=dict)
    daqp_warm_start: str = "previous"

    def _validate(self, where: str) -> None:
        super()._validate(where)
        check_fraction(where, "refine", self.refine, 0.0, 1.0, low_open=False)
        check_int(where, "refine_max_iter", self.refine_max_iter, 1)
        check_choice(where, "qp_solver", self.qp_solver, QP_SOLVERS)
        check_choice(where, "daqp_warm_start", self.daqp_warm_start, DAQP_WARM_STARTS)
        if not isinstance(self.daqp_settings, dict):
            raise OptionError(f"{where}: daqp_settings: expected a dict, received {type(self.daqp_settings).__name__}")


@dataclass(frozen=True)
class MPCOptions(LinearMPCOptions):
    """Options of ``"mpc"``: the settings of :class:`LinearMPCOptions`, plus:

    Attributes
    ----------
    relinearize : bool
        Re-linearise a nonlinear model along the previous plan every step (a real-time
        iteration); default: one linearisation at the steady state.  Ignored for a
        model that is linear (``model.is_linear``).
    """

    relinearize: bool = False

    def _validate(self, where: str) -> None:
        super()._validate(where)
        check_bool(where, "relinearize", self.relinearize)


@dataclass(frozen=True)
class QPData:
    """The QP ``min 1/2 v'Pv + q'v subject to l <= A v <= u`` as OSQP saw it at the last step.

    Attributes
    ----------
    P : scipy.sparse.csc_matrix, shape (n, n)
        Upper triangle of the Hessian (what OSQP takes); :meth:`P_full` is the whole.
    q : ndarray, shape (n,)
    A : scipy.sparse.csc_matrix, shape (m, n)
    l, u : ndarray, shape (m,)
        Bounds (+-inf where OSQP has +-``OSQP_INFTY``).
    u_index : slice
        Where ``du_0`` lies in ``v``.
    u_s : ndarray, shape (n_u,)
        The target input: the applied input is ``u_s + v[u_index]`` (before clipping).
    """

    P: object
    q: np.ndarray
    A: object
    l: np.ndarray
    u: np.ndarray
    u_index: slice
    u_s: np.ndarray

    def P_full(self):
        """The whole symmetric Hessian (CSC)."""
        import scipy.sparse as sp
        return (self.P + sp.triu(self.P, k=1).T).tocsc()

    def first_input(self, v) -> np.ndarray:
        """The first input of a solution ``v`` of this QP."""
        return self.u_s + np.asarray(v, dtype=float)[self.u_index]


class LinearMPC(Controller):
    """Linear MPC (DAQP or OSQP).  See the module docstring for the problem solved.

    Attributes
    ----------
    P : ndarray, shape (n_z, n_z)
        Terminal weight in use.
    solver : daqp.Model or osqp.OSQP
        The QP solver, set up once.
    qp_solver : {"daqp", "osqp"}
        The solver in use (the option ``qp_solver`` with ``"auto"`` resolved).
    condensed : bool
        The states are eliminated (``"koopman_mpc"``, and any controller solved by
        DAQP), or kept as variables (``"mpc"`` with OSQP).
    """

    name = "mpc"
    Options: ClassVar[type] = MPCOptions
    condensed: ClassVar[bool] = False

    def _solver_errors(self):
        return self._errors

    def _choose_solver(self, n_v: int) -> str:
        """The QP solver in use: the option, with ``"auto"`` resolved by the problem's size."""
        opts = self.options
        if opts.qp_solver == "daqp" and self._relin:
            raise OptionError(f"{self._where}: qp_solver='daqp' solves the condensed QP of one linearisation; "
                              f"relinearize=True needs qp_solver='osqp' (or 'auto')")
        if opts.qp_solver != "auto":
            return opts.qp_solver
        return "daqp" if n_v <= DAQP_MAX_VARIABLES and not self._relin else "osqp"

    @property
    def P(self) -> np.ndarray:
        return terminal_weight(self)

    # --- build once -------------------------------------------------------------------------
    def _setup(self) -> None:
        import osqp
        task, opts = self.task, self.options
        N, n_u = task.horizon, task.n_u
        n_z = self.A_s.shape[0]
        self._bidx = bidx = soft_bounded(task)
        n_b = bidx.size
        self._written_key = self._matrix_key()      # the matrices this setup writes into the solver
        self._relin = bool(getattr(opts, "relinearize", False)) and not self.lifted \
            and not bool(getattr(self.model, "is_linear", False))
        self.qp_solver = self._choose_solver(N * (n_u + n_b))
        # DAQP solves the condensed QP: "mpc" with DAQP condenses too (an instance attribute
        # over the class's default formulation)
        self.condensed = type(self).condensed or self.qp_solver == "daqp"
        self._errors = Controller._solver_errors(self) + (osqp.OSQPException,)

        # decision variables: w = [dz_0..dz_N, du_0..du_{N-1}, s_1..s_N]
        ix, iu = 0, (N + 1) * n_z
        is_ = iu + N * n_u
        n_w = is_ + N * n_b
        self._layout = dict(N=N, n_z=n_z, n_x=task.n_x, n_u=n_u, n_b=n_b, ix=ix, iu=iu, is_=is_, n_w=n_w)
        C = self._output_matrix()

        # --- objective (OSQP minimises 1/2 w'Hw + q'w, hence the factors 2)
        H = PatternedMatrix((n_w, n_w))
        Qz = self._stage_weight(C)
        self._slot_Q = [H.add(ix + k * n_z, ix + k * n_z, 2.0 * Qz, upper=True) for k in range(N)]
        for k in range(N):
            H.add(iu + k * n_u, iu + k * n_u, 2.0 * task.R, upper=True)
        self._slot_P = H.add(ix + N * n_z, ix + N * n_z, 2.0 * self.P, upper=True)
        if n_b:
            H.add_diag(is_, is_, np.full(N * n_b, 2.0 * opts.slack_l2 * _SLACK_SCALE ** 2))
        q = np.zeros(n_w)
        q[is_:] = opts.slack_l1 * _SLACK_SCALE

        # --- constraints: rows [initial | dynamics | inputs | soft upper | soft lower | slack >= 0]
        r_dyn = n_z
        r_u = r_dyn + N * n_z
        r_up = r_u + N * n_u
        r_lo = r_up + N * n_b
        r_s = r_lo + N * n_b
        m = r_s + N * n_b
        Acon = PatternedMatrix((m, n_w))
        Acon.add_diag(0, ix, np.ones(n_z))
        blk_A, blk_B = [], []
        for k in range(N):
            r = r_dyn + k * n_z
            blk_A.append(Acon.add(r, ix + k * n_z, self.A_s))
            blk_B.append(Acon.add(r, iu + k * n_u, self.B_s))
            Acon.add_diag(r, ix + (k + 1) * n_z, -np.ones(n_z))
        Acon.add_diag(r_u, iu, np.ones(N * n_u))
        self._slot_C = []
        for j in range(N):  # bound on the output C dz_{j+1}
            for b, i in enumerate(bidx):
                col_z, col_s = ix + (j + 1) * n_z, is_ + j * n_b + b
                for row in (r_up + j * n_b + b, r_lo + j * n_b + b):
                    if C is None:
                        Acon.add(row, col_z + i, 1.0)
                    else:
                        self._slot_C.append((Acon.add(row, col_z, C[i]), i))
                Acon.add(r_up + j * n_b + b, col_s, -_SLACK_SCALE)
                Acon.add(r_lo + j * n_b + b, col_s, _SLACK_SCALE)
        if n_b:
            Acon.add_diag(r_s, is_, np.ones(N * n_b))
        self._H, self._Acon = H, Acon
        self._relin_active = False   # the solver holds a linearisation other than the steady one
        self._idx_A = np.concatenate([np.arange(b.start, b.stop) for b in blk_A])
        self._idx_B = np.concatenate([np.arange(b.start, b.stop) for b in blk_B])
        self._lin_map = self._linearisation_map(N) if self._relin else None
        self._rows = dict(r_dyn=r_dyn, r_u=r_u, r_up=r_up, r_lo=r_lo, r_s=r_s, m=m)
        self._l, self._u = np.zeros(m), np.zeros(m)
        self._q = q
        self._reference_weights()
        self._fill_bounds()
        Hm, Am = H.build(), Acon.build()
        self._steady_values = Acon.values.copy()

        self._qp_vectors = None
        if self.qp_solver == "daqp":
            self._condense()
            try:
                self._setup_daqp()
                return
            except ValueError as exc:
                if opts.qp_solver != "auto":
                    raise
                # An unstable model over a long horizon can make the condensed Hessian numerically
                # indefinite (its entries grow like A^N); the sparse QP does not condense, so OSQP on it
                # still solves. Chosen automatically, the solver falls back instead of refusing.
                warnings.warn(f"{self._where}: {exc}; solving the sparse QP with OSQP instead (qp_solver='auto')",
                              ControllerWarning, stacklevel=3)
                self.qp_solver = "osqp"
                self.condensed = type(self).condensed
        settings = osqp_settings(opts, self._where)
        self.solver = osqp.OSQP()
        if self.condensed:
            self._condense()
            Pc, Ac = self._pat_P.matrix(self._Hc), self._pat_A.matrix(self._Ac)
            self.solver.setup(Pc, self._qc0.copy(), Ac, self._lc0.copy(), self._uc0.copy(), **settings)
            nU, nS = N * n_u, N * n_b
            xblocks = [(0, N, n_u), (nU, N, n_b)]
            yblocks = [(0, N, n_u), (nU, N, n_b), (nU + nS, N, n_b), (nU + 2 * nS, N, n_b)]
            self._shift = Shift((xblocks, nU + nS), (yblocks, nU + 3 * nS))
            self._qp_last = (Pc.data.copy(), Ac.data.copy())
        else:
            self.solver.setup(Hm, q, Am, self._l, self._u, **settings)
            xblocks = [(ix, N + 1, n_z), (iu, N, n_u), (is_, N, n_b)]
            yblocks = [(r_dyn, N, n_z), (r_u, N, n_u), (r_up, N, n_b), (r_lo, N, n_b), (r_s, N, n_b)]
            self._shift = Shift((xblocks, n_w), (yblocks, m))
            self._qp_last = (Hm.data.copy(), Am.data.copy())
        self._qp_vectors = None
        self._loop = OSQPLoop(self.solver)
        if opts.polishing and opts.refine > 0:
            tight = (opts.eps_abs * opts.refine, opts.eps_rel * opts.refine)
            self._loop.set_refine((opts.eps_abs, opts.eps_rel), tight, opts.refine_max_iter)

    # --- DAQP on the condensed QP ------------------------------------------------------------
    def _setup_daqp(self) -> None:
        """The condensed QP in DAQP's row order (simple bounds of ``v = [du, s]`` first), set up once.

        The builder's condensed rows are ``[inputs | soft upper | soft lower | slacks >= 0]``;
        the input and slack rows are the identity on ``du`` and ``s``, so they become DAQP's
        simple bounds and the soft rows its general rows.  ``G``, the bounds of setup and
        the warm-start shift are kept in that order, so a step permutes nothing.
        """
        L = self._layout
        N, n_u, n_b = L["N"], L["n_u"], L["n_b"]
        nU, nS = N * n_u, N * n_b
        n_v = nU + nS
        self._dperm = np.concatenate([np.arange(nU), np.arange(nU + 2 * nS, nU + 3 * nS), np.arange(nU, nU + 2 * nS)])
        self._daqp_rows()
        self._dloop = DAQPLoop(self._Hc, self._dA, self._qc0, self._dl0, self._du0,
                               daqp_settings(self.options.daqp_settings, self._where))
        self.solver = self._dloop.model
        blocks = [(0, N, n_u), (nU, N, n_b), (nU + nS, N, n_b), (nU + 2 * nS, N, n_b)]
        self._shift = Shift((blocks[:2], n_v), (blocks, nU + 3 * nS))
        self._dcold = np.zeros(nU + 3 * nS, dtype=np.int32)
        # outside the lifted space a DAQP step is products of finite matrices with the checked
        # state (and a preview of finite targets): no floating-point warning to silence
        self._quiet_solve = self.lifted
        self._daqp_previous = self.options.daqp_warm_start == "previous"
        self._qp_last = (self._pat_P.data(self._Hc), self._pat_A.data(self._Ac))

    def _daqp_rows(self) -> None:
        """``G``, bounds and general rows of the condensed QP permuted into DAQP's order."""
        perm, n_v = self._dperm, self._Hc.shape[0]
        simple = self._Ac[perm[:n_v]]
        if not np.array_equal(simple, np.eye(n_v)):
            raise ModelError(f"{self._where}: the condensed input and slack rows are not the identity "
                             f"(max deviation {np.max(np.abs(simple - np.eye(n_v))):.3g})")
        self._dA = np.ascontiguousarray(self._Ac[perm[n_v:]])
        L = self._layout
        self._dims_daqp = (L["N"], L["n_z"], L["n_u"])
        # C-ordered copies for the products of every step (the condensing leaves strided views:
        # a matrix-vector product on them takes several times as long)
        self._dF, self._dZV, self._dZ0 = (np.ascontiguousarray(M) for M in (self._F, self._ZV, self._Z0))
        self._dG = np.ascontiguousarray(self._G[perm])
        self._daqp_vectors()

    def _daqp_vectors(self) -> None:
        """DAQP's bounds (its row order) and the plan's absolute constant, from the condensed vectors."""
        self._zc_abs = self._zc + np.tile(self.z_s, self._layout["N"] + 1)
        self._dl0, self._du0 = self._lc0[self._dperm], self._uc0[self._dperm]

    def _solve_daqp(self, x: np.ndarray) -> Plan:
        N, n_z, n_u = self._dims_daqp
        if self.lifted:
            dz0 = self._regulated_state(x) - self.z_s
            if not np.isfinite(dz0).all():
                raise ArithmeticError(f"{self.name}: the lifted state is not finite at x = {x.tolist()}")
        else:
            dz0 = x - self.z_s      # x is finite (act checked it)
        f = self._dF @ dz0
        f += self._qc0
        pre = self._preview(N)
        if pre is not None:
            q_ref = self._reference_cost(pre)
            iu = self._layout["iu"]
            f += self._dZV.T @ q_ref[:iu] + q_ref[iu:]
        shift = self._dG @ dz0
        warm = self._warm_start()
        if warm is None:
            sense = self._dcold         # an empty active set, not the one DAQP kept from the last episode
        else:
            (_, lam), steps = warm
            sense = None if steps == 1 and self._daqp_previous else active_set(lam)[self._shift.index(steps)[1]]
        v, lam, success, status, iters, t_solver = self._dloop.solve(f, self._dl0 - shift, self._du0 - shift, sense)
        self._qp_vectors = (dz0, f)
        Z = self._dZV @ v
        Z += self._dZ0 @ dz0
        Z += self._zc_abs           # zc + z_s: the absolute (lifted) states of the plan
        Z = Z.reshape(N + 1, n_z)
        X = Z if not self.lifted else (Z - self.z_s) @ self._C_out.T + self.x_s
        return Plan(u=self.u_s + v[:N * n_u].reshape(N, n_u), x=X, status=status, success=success,
                    iterations=iters, solver_time=t_solver, warm=(v, lam))

    def _tracking_for(self, model, task, x_s, u_s, A_s, B_s) -> SteadyStates:
        """Targets along the reference: those of the QP's own prediction model.

        Outside the lifted space that is the affine model ``x_s + A_s dx + B_s du + c``
        (the linearisation at the nominal target), whose steady states are an affine map
        of the reference computed once; in the lifted space, the model's own (affine for
        DMDc, per point and cached for EDMDc).
        """
        if self.lifted:
            return super()._tracking_for(model, task, x_s, u_s, A_s, B_s)
        c = np.asarray(model.predict(x_s, u_s), dtype=float) - x_s
        return SteadyStates(AffineModel(A_s, B_s, x_s, u_s, c), task, linear=True, where=self._where)

    def _reference_weights(self) -> None:
        """The matrices of the tracking term of the linear cost (from the current model and P)."""
        C = self._output_matrix()
        self._C_out = C
        self._QC2 = 2.0 * (self.task.Q if C is None else self.task.Q @ C)
        self._R2, self._P2 = 2.0 * self.task.R, 2.0 * self.P
        self._q_ref = np.zeros(self._layout["n_w"])

    def _reference_cost(self, pre) -> np.ndarray:
        """``q_ref`` (n_w,): the linear cost that puts the stage costs about the preview's targets.

        OSQP's ``1/2 w'Hw + q'w`` with ``H = 2 blockdiag(C'QC, ..., P, R, ...)``: the quadratic
        ``(C dz - dx_t)' Q (C dz - dx_t)`` adds ``-2 C'Q dx_t`` to ``q`` (its constant drops out).
        """
        L = self._layout
        N, n_z, ix, iu, is_ = L["N"], L["n_z"], L["ix"], L["iu"], L["is_"]
        _, X, U = pre
        dX = X - self.x_s
        q = self._q_ref
        q[ix:ix + N * n_z] = -(dX[:N] @ self._QC2).ravel()
        dz_N = dX[N] if not self.lifted else np.asarray(self.model.lift(X[N]), dtype=float).reshape(-1) - self.z_s
        q[ix + N * n_z:iu] = -self._P2 @ dz_N
        q[iu:is_] = -((U[:N] - self.u_s) @ self._R2).ravel()
        return q

    def _output_matrix(self):
        """``C`` of the lifted space (n_x, n_z), or None for the identity."""
        return np.asarray(self.model.C, dtype=float) if self.lifted else None

    def _stage_weight(self, C) -> np.ndarray:
        return self.task.Q if C is None else C.T @ self.task.Q @ C

    def _drift(self) -> np.ndarray:
        """Constant ``c`` of the dynamics rows: the target's own residual ``f(x_s, u_s) - x_s``.

        Zero in the lifted space: ``z_s = lift(x_s)`` is regulated with the lifted recursion
        as it is (see :meth:`Controller._set_target`)."""
        if self.lifted:
            return np.zeros(self.A_s.shape[0])
        return self._target_prediction() - self.x_s

    def _fill_bounds(self) -> None:
        """Bounds that depend on the target: the drift of an inexact equilibrium and the shifted boxes."""
        task, N, r, bidx = self.task, self._layout["N"], self._rows, self._bidx
        c_s = self._drift()
        if not np.all(np.isfinite(c_s)):
            raise ModelError(f"{self._where}: the model's prediction at its steady state is not finite")
        self._c_s = c_s
        l, u = self._l, self._u
        l[r["r_dyn"]:r["r_u"]] = u[r["r_dyn"]:r["r_u"]] = np.tile(-c_s, N)
        l[r["r_u"]:r["r_up"]] = np.tile(task.u_min - self.u_s, N)
        u[r["r_u"]:r["r_up"]] = np.tile(task.u_max - self.u_s, N)
        l[r["r_up"]:r["r_lo"]], u[r["r_up"]:r["r_lo"]] = -np.inf, np.tile(task.x_max[bidx] - self.x_s[bidx], N)
        l[r["r_lo"]:r["r_s"]], u[r["r_lo"]:r["r_s"]] = np.tile(task.x_min[bidx] - self.x_s[bidx], N), np.inf
        l[r["r_s"]:], u[r["r_s"]:] = 0.0, np.inf

    # --- condensing: the states eliminated through the dynamics rows ---------------------------
    def _condense(self) -> None:
        """``w = T v + W dz_0 + t_0`` from the initial-state and dynamics rows, and the QP in ``v``.

        ``v = [du, s]`` are the columns after the states.  With ``E_Z dZ + E_V v = b``
        (the equality rows, ``E_Z`` square and triangular) ``dZ = E_Z^-1 (b - E_V v)``;
        the cost and the inequality rows are then rewritten in ``v``, with the part
        that depends on the measured ``dz_0`` kept apart (``q = q_0 + F dz_0``, bounds
        shifted by ``G dz_0``).  The sparsity pattern of the condensed matrices is
        structural (every state may depend on every input), so a new model changes
        only values.
        """
        import scipy.sparse as sp
        import scipy.sparse.linalg as spla
        L, r = self._layout, self._rows
        iu, n_z, n_w, r_u = L["iu"], L["n_z"], L["n_w"], r["r_u"]
        H = self._H.matrix()
        Acon = self._Acon.matrix().tocsr()
        Hfull = (H + sp.triu(H, k=1).T).tocsc()
        E = Acon[:r_u]
        E_Z, E_V = E[:, :iu].tocsc(), E[:, iu:].toarray()
        S = np.zeros((r_u, n_z))
        S[:n_z] = np.eye(n_z)
        lu = spla.splu(E_Z)
        sol = lu.solve(np.hstack([-E_V, S]))
        n_v = n_w - iu
        M_V, M_0 = sol[:, :n_v], sol[:, n_v:]
        T = np.vstack([M_V, np.eye(n_v)])
        W = np.vstack([M_0, np.zeros((n_v, n_z))])
        HT = Hfull @ T
        self._Hc = 0.5 * (T.T @ HT + HT.T @ T)
        self._F = HT.T @ W
        Ai = Acon[r_u:]
        self._Ac = np.asarray(Ai @ T)
        self._G = np.asarray(Ai @ W)
        # the plan's states from v and dz_0
        self._ZV, self._Z0 = M_V, M_0
        # what the vectors need, now and for a new target with the same matrices
        self._cond_parts = (lu, T, Hfull, Ai)
        self._condense_vectors()
        if not hasattr(self, "_pat_P"):
            # structure: every state may depend on every input (not on the slacks)
            touched = np.zeros(n_v, dtype=bool)
            touched[:L["N"] * L["n_u"]] = True
            Ts = np.vstack([np.repeat(touched[None, :], iu, axis=0), np.eye(n_v, dtype=bool)]).astype(float)
            Hs = abs(Hfull).astype(bool).astype(float)
            mask_P = np.triu((Ts.T @ (Hs @ Ts)) > 0)
            mask_A = (abs(Ai).astype(bool).astype(float) @ Ts) > 0
            self._pat_P, self._pat_A = FixedPattern(mask_P), FixedPattern(mask_A)
        if not (np.all(np.isfinite(self._Hc)) and np.all(np.isfinite(self._Ac))):
            raise ModelError(f"{self._where}: the condensed QP of the model is not finite")
        if not (self._pat_P.covers(np.triu(self._Hc)) and self._pat_A.covers(self._Ac)):
            raise ModelError(f"{self._where}: the condensed QP of the model has entries outside the pattern of setup")

    def _condense_vectors(self) -> None:
        """The condensed vectors (``q_0``, bounds, the plan's constant) for the bounds and drift in use,
        from the condensing matrices of :meth:`_condense`: one triangular solve."""
        lu, T, Hfull, Ai = self._cond_parts
        L, r = self._layout, self._rows
        n_z, r_u, n_v = L["n_z"], r["r_u"], L["n_w"] - L["iu"]
        b_c = self._l[:r_u].copy()
        b_c[:n_z] = 0.0
        m_c = lu.solve(b_c)
        t0 = np.concatenate([m_c, np.zeros(n_v)])
        self._qc0 = T.T @ (Hfull @ t0 + self._q)
        shift0 = Ai @ t0
        self._lc0, self._uc0 = self._l[r_u:] - shift0, self._u[r_u:] - shift0
        self._lc, self._uc, self._qc = self._lc0.copy(), self._uc0.copy(), self._qc0.copy()
        self._zc = m_c

    # --- a new model or target into the same problem ---------------------------------------------
    def _accept_model(self, model):
        model = super()._accept_model(model)
        if model is None:
            return None
        if self.lifted:
            A, B, C = (np.shape(getattr(model, k, None)) for k in ("A", "B", "C"))
            n_z = self._layout["n_z"]
            if A != (n_z, n_z) or B != (n_z, self.task.n_u) or C != (self.task.n_x, n_z) \
                    or not callable(getattr(model, "lift", None)):
                return None
        return model

    def _write(self) -> None:
        """New model values into the same pattern: dynamics, stage and terminal blocks, bounds.

        When the matrices are those already in the solver (the same linearisation, terminal
        weight, weights and output map: a new target of the same model, such as an
        offset-free controller's new disturbance estimate), only the vectors that depend on
        the target are rewritten (:meth:`_write_vectors`): no new condensing and no new
        factorisation of DAQP's Hessian.
        """
        key = self._matrix_key()
        if getattr(self, "_written_key", None) is not None and not self._relin \
                and self._same_matrices(key, self._written_key):
            self._write_vectors()
            return
        self._written_key = key
        N = self._layout["N"]
        C = self._output_matrix()
        if C is not None:
            Qz = 2.0 * self._stage_weight(C)
            for slot in self._slot_Q:
                self._H.values[slot] = Qz[np.triu_indices(Qz.shape[0])]
        P = 2.0 * self.P
        self._H.values[self._slot_P] = P[np.triu_indices(P.shape[0])]
        v = self._Acon.values
        v[:] = self._steady_values          # (drops a relinearisation)
        v[self._idx_A] = np.tile(self.A_s.ravel(), N)
        v[self._idx_B] = np.tile(self.B_s.ravel(), N)
        for slot, i in self._slot_C:
            v[slot] = C[i]
        self._steady_values = v.copy()
        self._relin_active = False
        if self._relin:      # the relinearisation follows the new model
            self._lin_map = self._linearisation_map(N)
        self._fill_bounds()
        self._reference_weights()
        if self.qp_solver == "daqp":
            self._condense()
            self._daqp_rows()
            self._dloop.set_matrices(self._Hc, self._dA)
            self._qp_last = (self._pat_P.data(self._Hc), self._pat_A.data(self._Ac))
            return
        if self.condensed:
            self._condense()
            Px, Ax = self._pat_P.data(self._Hc), self._pat_A.data(self._Ac)
            self._loop.update(Px=Px, Ax=Ax, q=self._qc0, l=self._lc0, u=self._uc0)
        else:
            Px, Ax = self._H.csc_data(), self._Acon.csc_data()
            self._loop.update(Px=Px, Ax=Ax, l=self._l, u=self._u)
        self._qp_last = (Px, Ax)

    def _matrix_key(self):
        """What the QP matrices are made of: linearisation, terminal weight, weights, output map."""
        C = self._output_matrix()
        return (self.A_s, self.B_s, self.P, self.task.Q, self.task.R, C)

    @staticmethod
    def _same_matrices(a, b) -> bool:
        return all(x is y or (x is not None and y is not None and np.array_equal(x, y)) for x, y in zip(a, b))

    def _write_vectors(self) -> None:
        """A new target with the matrices in the solver: the bounds and the condensed vectors only.

        The same values as a full :meth:`_write` (the condensed vectors are computed by the
        same formulas from the stored condensing), without the condensing's matrix products
        and DAQP's refactorisation of the Hessian.
        """
        self._fill_bounds()
        if not self.condensed:
            self._loop.update(l=self._l, u=self._u)
            return
        self._condense_vectors()
        if self.qp_solver == "daqp":
            self._daqp_vectors()
            return
        self._loop.update(q=self._qc0, l=self._lc0, u=self._uc0)

    def _reset(self) -> None:
        if self._relin_active:
            self._set_linearisation(None)
            self._loop.update(l=self._l, u=self._u, Ax=self._Acon.csc_data())
            self._qp_last = (self._qp_last[0], self._Acon.csc_data())

    # --- relinearisation ---------------------------------------------------------------------
    def _set_linearisation(self, points):
        """Write the dynamics of every step into the constraint matrix and bounds.

        ``points``: ``(x_bar (N, n_x), u_bar (N, n_u))`` to linearise at, or None for the
        steady-state linearisation of setup.
        """
        N = self._layout["N"]
        r_dyn, r_u = self._rows["r_dyn"], self._rows["r_u"]
        if points is None:
            self._Acon.values[:] = self._steady_values
            self._l[r_dyn:r_u] = self._u[r_dyn:r_u] = np.tile(-self._c_s, N)
            self._relin_active = False
            return
        x_bar, u_bar = points
        n_x, n_u = self.task.n_x, self.task.n_u
        if self._lin_map is not None:
            F, JA, JB = self._lin_map(x_bar.T, u_bar.T)
            f_bar = np.asarray(F, dtype=float).T                                            # (N, n_x)
            A_all = np.asarray(JA, dtype=float).reshape(n_x, N, n_x).transpose(1, 0, 2)     # (N, n_x, n_x)
            B_all = np.asarray(JB, dtype=float).reshape(n_x, N, n_u).transpose(1, 0, 2)     # (N, n_x, n_u)
        else:
            f_bar = np.asarray(self.model.predict(x_bar, u_bar), dtype=float)
            AB = [self.model.linearize(x_bar[k], u_bar[k]) for k in range(N)]
            A_all, B_all = np.array([a for a, _ in AB]), np.array([b for _, b in AB])
        if not (np.all(np.isfinite(f_bar)) and np.all(np.isfinite(A_all)) and np.all(np.isfinite(B_all))):
            raise ModelError(f"{self.name}: the model's prediction or Jacobian along the previous plan is not finite")
        self._Acon.values[self._idx_A] = A_all.ravel()
        self._Acon.values[self._idx_B] = B_all.ravel()
        c = (f_bar - self.x_s - np.einsum("kij,kj->ki", A_all, x_bar - self.x_s)
             - np.einsum("kij,kj->ki", B_all, u_bar - self.u_s))
        self._l[r_dyn:r_u] = self._u[r_dyn:r_u] = -c.ravel()
        self._relin_active = True

    def _linearisation_map(self, N: int):
        """``(f, df/dx, df/du)`` at N points in one CasADi call (None if the model has no CasADi form)."""
        import casadi as ca
        try:
            f = self.model.casadi_step()
        except (NotImplementedError, RuntimeError):
            return None
        x, u = ca.SX.sym("x", self.task.n_x), ca.SX.sym("u", self.task.n_u)
        fx = f(x, u)
        lin = ca.Function("linearisation", [x, u], [fx, ca.jacobian(fx, x), ca.jacobian(fx, u)])
        return lin.map(N)

    # --- every step --------------------------------------------------------------------------
    def _solve(self, x: np.ndarray) -> Plan:
        if self.qp_solver == "daqp":
            return self._solve_daqp(x)
        L = self._layout
        N, n_z, n_u = L["N"], L["n_z"], L["n_u"]
        dz0 = self._regulated_state(x) - self.z_s
        if not np.all(np.isfinite(dz0)):
            raise ArithmeticError(f"{self.name}: the regulated state is not finite at x = {x.tolist()}")
        pre = self._preview(N)
        q_ref = None if pre is None else self._reference_cost(pre)
        if self.condensed:
            np.matmul(self._F, dz0, out=self._qc)
            self._qc += self._qc0
            if q_ref is not None:
                iu = L["iu"]
                self._qc += self._ZV.T @ q_ref[:iu] + q_ref[iu:]
            shift = self._G @ dz0
            np.subtract(self._lc0, shift, out=self._lc)
            np.subtract(self._uc0, shift, out=self._uc)
            update = dict(q=self._qc, l=self._lc, u=self._uc)
            self._qp_vectors = (self._qc.copy(), self._lc.copy(), self._uc.copy())
        else:
            self._l[:n_z] = self._u[:n_z] = dz0
            update = dict(l=self._l, u=self._u)
            q = self._q
            if q_ref is not None:
                q = update["q"] = self._q + q_ref
            if self._relin:
                points = self._shifted_plan(x)
                if points is not None:
                    self._set_linearisation(points)
                    update["Ax"] = self._Acon.csc_data()
                elif self._relin_active:
                    self._set_linearisation(None)
                    update["Ax"] = self._Acon.csc_data()
                if "Ax" in update:
                    self._qp_last = (self._qp_last[0], update["Ax"])
            self._qp_vectors = (q.copy(), self._l.copy(), self._u.copy())
        self._loop.update(**update)
        warm = self._warm_start()
        if warm is not None:
            (w0, y0), steps = warm
            self._loop.warm_start(*self._shift.shift((w0, y0), steps))
        w, y, success, status, iters, t_solver = self._loop.solve()
        if self.condensed:
            dU = w[:N * n_u]
            dZ = (self._ZV @ w + self._Z0 @ dz0 + self._zc).reshape(N + 1, n_z)
        else:
            dZ = w[L["ix"]:L["iu"]].reshape(N + 1, n_z)
            dU = w[L["iu"]:L["is_"]]
        dX = dZ if not self.lifted else dZ @ np.asarray(self.model.C, dtype=float).T
        return Plan(u=self.u_s + dU.reshape(N, n_u), x=self.x_s + dX, status=status, success=success,
                    iterations=iters, solver_time=t_solver, warm=(w, y))

    def qp_data(self) -> QPData:
        """The QP solved at the last ``act`` (before the first: the QP of setup at ``z = z_s``).

        With DAQP it is the condensed QP in the builder's row order (DAQP sees the same
        rows permuted, the input and slack rows as simple bounds).

        Solving it exactly (e.g. with DAQP) and taking :meth:`QPData.first_input` gives
        the first input this controller should have applied, up to clipping.
        """
        if self.qp_solver == "daqp":
            # the step kept only dz_0 and the linear term; the bounds follow from them
            dz0, f = self._qp_vectors if self._qp_vectors is not None else (np.zeros(self._F.shape[1]), self._qc0)
            shift = self._G @ dz0
            vecs = (f, self._lc0 - shift, self._uc0 - shift)
        elif self._qp_vectors is None:
            if self.condensed:
                vecs = (self._qc0.copy(), self._lc0.copy(), self._uc0.copy())
            else:
                l, u = self._l.copy(), self._u.copy()
                n_z = self._layout["n_z"]
                l[:n_z] = u[:n_z] = 0.0
                vecs = (self._q.copy(), l, u)
        else:
            vecs = self._qp_vectors
        q, l, u = vecs
        Px, Ax = self._qp_last
        if self.condensed:
            Pm, Am = self._pat_P.matrix(data=Px), self._pat_A.matrix(data=Ax)
            u_index = slice(0, self.task.n_u)
        else:
            Pm, Am = self._H.matrix(Px), self._Acon.matrix(Ax)
            iu = self._layout["iu"]
            u_index = slice(iu, iu + self.task.n_u)
        return QPData(P=Pm, q=np.array(q), A=Am, l=np.array(l), u=np.array(u), u_index=u_index,
                      u_s=np.array(self.u_s))
