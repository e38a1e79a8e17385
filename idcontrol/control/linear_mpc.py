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

There is one controller, :class:`LinearMPC`, and two formulations of this problem, each
in its own module, set up once in ``__init__``; the controller chooses one:

* the **sparse** QP (:class:`~idcontrol.control.qp_sparse.SparseQP`): states, inputs and
  slacks as decision variables, the KKT matrix growing linearly with the horizon; solved
  by OSQP, the only formulation that takes ``relinearize=True`` (the dynamics values
  rewritten along the previous plan every step);
* the **condensed** QP (:class:`~idcontrol.control.qp_condensed.CondensedQP`): the states
  eliminated from the sparse assembly through its dynamics rows, only the inputs and the
  slacks left, so its size does not depend on the state or lift dimension; solved by
  **DAQP** (a dual active-set method: exact, warm-started from the previous active set)
  or by OSQP.

The QP solver (option ``qp_solver``) decides: DAQP (the default for condensed problems
of up to :data:`DAQP_MAX_VARIABLES` variables) solves the condensed QP -- for ``"mpc"``
too; OSQP solves the controller's own formulation (sparse for ``"mpc"``, condensed for a
subclass with ``condensed = True``, such as ``"koopman_mpc"``).  The slack scaling, the
OSQP accuracy settings of :class:`LinearMPCOptions` and the warm start are the same in both.

``P`` is the Riccati solution of the linearisation at ``(x_s, u_s)`` (or ``task.P``),
so without active bounds the first input equals the LQR input.  Each ``act`` only
updates the vectors that depend on the measured state (and the preview), warm-starts
and solves.  :meth:`~idcontrol.control.base.Controller.update_model` and
:meth:`~idcontrol.control.base.Controller.set_reference` write a new model or target
into the same solver, and :meth:`LinearMPC.qp_data` returns the QP as the solver saw it
at the last step (so a test can solve the very same QP exactly).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from ..errors import ControllerWarning, OptionError, check_bool, check_choice, check_fraction, check_int
from ._osqp import OSQPOptions
from .base import Controller, Plan, soft_bounded, terminal_weight
from .daqp_qp import DAQP_WARM_STARTS
from .qp_condensed import CondensedQP
from .qp_sparse import SparseQP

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


@dataclass(frozen=True)
class LinearMPCOptions(OSQPOptions):
    """The accuracy settings every linear MPC shares (``"mpc"``, ``"koopman_mpc"``).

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
    qp : SparseQP or CondensedQP
        The formulation in use (:mod:`idcontrol.control.qp_sparse`,
        :mod:`idcontrol.control.qp_condensed`), set up once.
    solver : daqp.Model or osqp.OSQP
        Its QP solver.
    qp_solver : {"daqp", "osqp"}
        The solver in use (the option ``qp_solver`` with ``"auto"`` resolved).
    condensed : bool
        The states are eliminated (``"koopman_mpc"``, and any controller solved by
        DAQP), or kept as variables (``"mpc"`` with OSQP).
    """

    name = "mpc"
    Options: ClassVar[type] = MPCOptions
    #: the formulation OSQP solves: sparse, or condensed (DAQP always solves the condensed one)
    condensed: ClassVar[bool] = False
    # the targets along a reference are those of the QP's own prediction model: outside the lifted space
    # the affine model x_s + A_s dx + B_s du + c (an affine map of the reference, computed once)
    _tracking = "linearisation"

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

    @property
    def solver_name(self) -> str:
        return self.qp_solver

    # --- build once -------------------------------------------------------------------------
    def _setup(self) -> None:
        import osqp
        task, opts = self.task, self.options
        self._written_key = self._matrix_key()      # the matrices this setup writes into the solver
        self._relin = bool(getattr(opts, "relinearize", False)) and not self.lifted \
            and not bool(getattr(self.model, "is_linear", False))
        self.qp_solver = self._choose_solver(task.horizon * (task.n_u + soft_bounded(task).size))
        # DAQP solves the condensed QP: "mpc" with DAQP condenses too (an instance attribute
        # over the class's default formulation)
        self.condensed = type(self).condensed or self.qp_solver == "daqp"
        self._errors = Controller._solver_errors(self) + (osqp.OSQPException,)
        sparse = SparseQP(self, relinearize=self._relin)
        if self.qp_solver == "daqp":
            try:
                self.qp = CondensedQP(sparse, "daqp")
                self.solver = self.qp.solver
                # outside the lifted space a DAQP step is products of finite matrices with the checked
                # state (and a preview of finite targets): no floating-point warning to silence
                self._quiet_solve = self.lifted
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
        if self.condensed:
            self.qp = CondensedQP(sparse, "osqp")
        else:
            sparse.setup_solver()
            self.qp = sparse
        self.solver = self.qp.solver

    # --- what the formulations read of the model ---------------------------------------------------
    def _output_matrix(self):
        """``C`` of the lifted space (n_x, n_z), or None for the identity."""
        return np.asarray(self.model.C, dtype=float) if self.lifted else None

    def _stage_weight(self, C) -> np.ndarray:
        return self.task.Q if C is None else C.T @ self.task.Q @ C

    def _drift(self) -> np.ndarray:
        """Constant ``c`` of the dynamics rows: the target's own residual ``f(x_s, u_s) - x_s``.

        Zero in the lifted space: ``z_s = lift(x_s)`` is regulated with the lifted recursion
        as it is (see :meth:`Target.compute <idcontrol.control.target.Target.compute>`); with a
        fixed input reference (``task.input_reference == "fixed"``, a target that need not be
        a steady state) the lifted recursion's own ``A z_s + B u_s - z_s``."""
        if self.lifted:
            if self.task.input_reference == "fixed":
                return self.A_s @ self.z_s + self.B_s @ self.u_s - self.z_s
            return np.zeros(self.A_s.shape[0])
        return self.target.prediction() - self.x_s

    # --- a new model or target into the same problem ---------------------------------------------
    def _accept_model(self, model):
        model = super()._accept_model(model)
        if model is None:
            return None
        if self.lifted:
            A, B, C = (np.shape(getattr(model, k, None)) for k in ("A", "B", "C"))
            n_z = self.qp.sparse.layout["n_z"]
            if A != (n_z, n_z) or B != (n_z, self.task.n_u) or C != (self.task.n_x, n_z) \
                    or not callable(getattr(model, "lift", None)):
                return None
        return model

    def _write(self) -> None:
        """New model values into the same pattern: dynamics, stage and terminal blocks, bounds.

        When the matrices are those already in the solver (the same linearisation, terminal
        weight, weights and output map: a new target of the same model, such as an
        offset-free controller's new disturbance estimate), only the vectors that depend on
        the target are rewritten (``write_vectors``): no new condensing and no new
        factorisation of DAQP's Hessian.
        """
        key = self._matrix_key()
        if getattr(self, "_written_key", None) is not None and not self._relin \
                and self._same_matrices(key, self._written_key):
            self.qp.write_vectors()
            return
        self._written_key = key
        self.qp.write()

    def _matrix_key(self):
        """What the QP matrices are made of: linearisation, terminal weight, weights, output map."""
        C = self._output_matrix()
        return (self.A_s, self.B_s, self.P, self.task.Q, self.task.R, C)

    @staticmethod
    def _same_matrices(a, b) -> bool:
        return all(x is y or (x is not None and y is not None and np.array_equal(x, y)) for x, y in zip(a, b))

    def _reset(self) -> None:
        self.qp.reset()

    # --- every step --------------------------------------------------------------------------
    def _solve(self, x: np.ndarray) -> Plan:
        return self.qp.solve(x)

    def qp_data(self) -> QPData:
        """The QP solved at the last ``act`` (before the first: the QP of setup at ``z = z_s``).

        With DAQP it is the condensed QP in the builder's row order (DAQP sees the same
        rows permuted, the input and slack rows as simple bounds).

        Solving it exactly (e.g. with DAQP) and taking :meth:`QPData.first_input` gives
        the first input this controller should have applied, up to clipping.
        """
        P, q, A, l, u, u_index = self.qp.qp_data()
        return QPData(P=P, q=np.array(q), A=A, l=np.array(l), u=np.array(u), u_index=u_index,
                      u_s=np.array(self.u_s))
