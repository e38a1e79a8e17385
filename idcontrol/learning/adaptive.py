"""Controllers whose model changes in the loop without rebuilding their solver.

:class:`AdaptiveMPC` is the sparse linear MPC of :class:`idcontrol.control.linear_mpc.LinearMPC`
(the same problem; unlike LinearMPC it does not yet scale its slack columns and keeps
OSQP's eps 1e-3 without polishing, so its first input is less exact near active
bounds) set up so that a new model is *written into* the
existing OSQP problem: the sparsity pattern is fixed at setup (every entry of the
dynamics blocks ``A``, ``B`` and of the terminal block ``P`` keeps its slot, zeros
included), and :meth:`AdaptiveMPC.update_model` only changes values, through
``OSQP.update(Px=, Ax=, l=, u=)``.

:class:`ParametricNMPC` is the multiple-shooting NMPC of
:class:`idcontrol.control.nonlinear_mpc.NonlinearMPC` on a
:class:`~idcontrol.learning.parametric.ModelFamily`: the model's coefficients
``theta`` are parameters of the CasADi NLP, next to the measured state, the target
and the terminal weight, so a refit changes only the parameter vector passed to the
same solver object.

Both also take a new reference in place (:meth:`set_reference`): a repetitive task
moves the target, not the solver.  Updating recomputes what depends on the model --
its steady state for the reference, the linearisation there, the Riccati terminal
weight and the backup LQR -- exactly as the controller's construction does; the wall
time of the last update is ``last_update_time``.  A model that cannot be used
(non-finite prediction or Jacobian, no steady state) is refused: the controller keeps
the previous one and ``update_model`` returns False.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..control._osqp import OSQPOptions, PatternedMatrix, osqp_settings, run_osqp, shift_blocks
from ..control.base import Controller, Plan, check_bool, check_int, check_positive, soft_bounded
from ..errors import IdcontrolError, OptionError
from .parametric import ParametricModel, as_parametric

__all__ = ["AdaptiveMPC", "ParametricNMPC", "AdaptiveMPCOptions", "ParametricNMPCOptions"]


def _frozen(a):
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


def _lyapunov(Acl, M):
    """``P = Acl' P Acl + M`` (discrete Lyapunov), by a Kronecker solve for small systems."""
    n = Acl.shape[0]
    if n <= 12:
        K = np.eye(n * n) - np.kron(Acl.T, Acl.T)
        return np.linalg.solve(K, M.reshape(-1)).reshape(n, n)
    import scipy.linalg
    return scipy.linalg.solve_discrete_lyapunov(Acl.T, M)


def _stable(M) -> bool:
    return bool(np.max(np.abs(np.linalg.eigvals(M))) < 1.0)


def _riccati_update(A, B, Q, R, previous, *, where: str, max_iter: int = 20, tol: float = 1e-10,
                    max_value_iter: int = 300):
    """Stabilising Riccati solution by Hewer's iteration from ``previous.K``, else the full solver.

    When the previous gain does not stabilise the new model, Riccati value iterations
    from the previous ``P`` (each one a few 4x4 products) are run until the gain does;
    only if that fails too is :func:`idcontrol.control.riccati.riccati` called.

    Returns a :class:`~idcontrol.control.riccati.RiccatiSolution` or None (no finite solution).
    """
    from ..control.riccati import RiccatiSolution, riccati
    K = np.asarray(previous.K, dtype=float)
    P = np.asarray(previous.P, dtype=float)
    P_old = None
    usable = K.shape == (B.shape[1], A.shape[0]) and P.shape == A.shape
    if usable and not _stable(A - B @ K):
        usable = False
        for i in range(max_value_iter):
            K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
            P = Q + A.T @ P @ (A - B @ K)
            P = 0.5 * (P + P.T)
            if not np.all(np.isfinite(P)):
                break
            if i % 10 == 9 and _stable(A - B @ K):
                usable = True
                break
    if usable:
        for _ in range(max_iter):
            Acl = A - B @ K
            P = _lyapunov(Acl, Q + K.T @ R @ K)
            P = 0.5 * (P + P.T)
            K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
            if P_old is not None and np.max(np.abs(P - P_old)) <= tol * max(1.0, np.max(np.abs(P))):
                if np.all(np.isfinite(P)) and np.max(np.abs(np.linalg.eigvals(A - B @ K))) < 1.0:
                    return RiccatiSolution(P, K, "dare")
                break
            P_old = P
    sol = riccati(A, B, Q, R, where=where)
    return sol if np.all(np.isfinite(sol.P)) and np.all(np.isfinite(sol.K)) else None


class _Adaptive:
    """What both controllers share: a model and a reference that change in place."""

    last_update_time: float = 0.0
    n_model_updates: int = 0
    n_refused_updates: int = 0

    def _retarget(self, model, task) -> bool:
        """Target, linearisation and Riccati solution for ``(model, task)``; keep the old ones on failure.

        The same quantities as :meth:`Controller._set_target` (which the first build
        uses), computed for a refit: the Riccati equation is solved by Hewer's
        iteration (policy iteration: a Lyapunov solve per step, quadratic convergence)
        from the previous gain, which usually stabilises a slightly changed model (else
        value iterations from the previous ``P`` first find a gain that does); the full
        solver is the last resort.  (A full ``control.dare`` on a 4-state model costs
        0.7 ms single-threaded and, measured here, 10-30 ms with a multi-threaded BLAS
        on a busy two-core machine.)
        """
        try:
            with warnings.catch_warnings():
                # an inexact equilibrium or a Riccati fallback is recorded, not warned, at every refit
                warnings.simplefilter("ignore")
                x_s, u_s, res = model.steady_state(task.x_ref, task.u_ref, selector=task.tracked)
                x_s, u_s = np.asarray(x_s, dtype=float), np.asarray(u_s, dtype=float)
                if not (np.all(np.isfinite(x_s)) and np.all(np.isfinite(u_s)) and np.isfinite(res)):
                    return False
                A, B = model.linearize(x_s, u_s)
                sol = _riccati_update(A, B, task.Q, task.R, self._backup, where=self._where)
        except (IdcontrolError, ArithmeticError, ValueError, np.linalg.LinAlgError, RuntimeError):
            return False
        if sol is None:
            return False
        self.model, self.task = model, task
        self.x_s, self.u_s, self.z_s = _frozen(x_s), _frozen(u_s), _frozen(x_s)
        self.steady_residual = float(res)
        self.A_s, self.B_s, self._backup = A, B, sol
        return True

    def update_model(self, model) -> bool:
        """Use ``model`` from the next ``act`` on, without rebuilding the solver.

        Returns False (and keeps the previous model) when ``model`` cannot be used.
        """
        t0 = time.perf_counter()
        model = self._accept_model(model)
        ok = model is not None and self._retarget(model, self.task)
        if ok:
            self._write()
            self.n_model_updates += 1
        else:
            self.n_refused_updates += 1
        self.last_update_time = time.perf_counter() - t0
        return ok

    def set_reference(self, x_ref, u_ref=None) -> bool:
        """Track ``x_ref`` (and ``u_ref``) from the next ``act`` on; the solver stays."""
        changes = {"x_ref": x_ref} if u_ref is None else {"x_ref": x_ref, "u_ref": u_ref}
        ok = self._retarget(self.model, self.task.with_(**changes))
        if ok:
            self._write()
        return ok

    def _accept_model(self, model):
        return model


# --- linear MPC --------------------------------------------------------------------------------

@dataclass(frozen=True)
class AdaptiveMPCOptions(OSQPOptions):
    """Options of :class:`AdaptiveMPC`: the OSQP settings of :class:`~idcontrol.control._osqp.OSQPOptions`."""


class AdaptiveMPC(_Adaptive, Controller):
    """Sparse linear MPC (OSQP) whose model and reference are updated in place.

    The problem is that of :class:`~idcontrol.control.linear_mpc.LinearMPC` (deviations
    from the model's steady state ``(x_s, u_s)``, soft state bounds, Riccati terminal
    weight), on the model's linearisation at its steady state.  Built through
    ``AdaptiveMPC(model, task, **options)``.

    Attributes
    ----------
    P : ndarray, shape (n_x, n_x)
        Current terminal weight.
    solver : osqp.OSQP
        Set up once.
    last_update_time : float
        Wall time of the last :meth:`update_model`, s.
    """

    name = "adaptive_mpc"
    Options = AdaptiveMPCOptions

    def _solver_errors(self):
        import osqp
        return super()._solver_errors() + (osqp.OSQPException,)

    def _setup(self) -> None:
        import osqp
        task, opts = self.task, self.options
        N, n_x, n_u = task.horizon, task.n_x, task.n_u
        self._bidx = bidx = soft_bounded(task)
        n_b = bidx.size
        ix, iu = 0, (N + 1) * n_x
        is_ = iu + N * n_u
        n_w = is_ + N * n_b
        self._layout = dict(N=N, n_x=n_x, n_u=n_u, n_b=n_b, ix=ix, iu=iu, is_=is_)

        # --- objective 1/2 w'Hw + q'w; the terminal block keeps its slots for updates
        H = PatternedMatrix((n_w, n_w))
        for k in range(N):
            H.add(ix + k * n_x, ix + k * n_x, 2.0 * task.Q, upper=True)
            H.add(iu + k * n_u, iu + k * n_u, 2.0 * task.R, upper=True)
        self._slot_P = H.add(ix + N * n_x, ix + N * n_x, 2.0 * self._terminal(), upper=True)
        if n_b:
            H.add_diag(is_, is_, np.full(N * n_b, 2.0 * opts.slack_l2))
        q = np.zeros(n_w)
        q[is_:] = opts.slack_l1

        # --- constraints: [initial | dynamics | inputs | soft upper | soft lower | slack >= 0]
        r_dyn, r_u = n_x, n_x + N * n_x
        r_up = r_u + N * n_u
        r_lo = r_up + N * n_b
        r_s = r_lo + N * n_b
        m = r_s + N * n_b
        Acon = PatternedMatrix((m, n_w))
        Acon.add_diag(0, ix, np.ones(n_x))
        slots_A, slots_B = [], []
        for k in range(N):
            r = r_dyn + k * n_x
            slots_A.append(Acon.add(r, ix + k * n_x, self.A_s))
            slots_B.append(Acon.add(r, iu + k * n_u, self.B_s))
            Acon.add_diag(r, ix + (k + 1) * n_x, -np.ones(n_x))
        Acon.add_diag(r_u, iu, np.ones(N * n_u))
        for j in range(N):
            for b, i in enumerate(bidx):
                col_x, col_s = ix + (j + 1) * n_x + i, is_ + j * n_b + b
                Acon.add(r_up + j * n_b + b, col_x, 1.0)
                Acon.add(r_up + j * n_b + b, col_s, -1.0)
                Acon.add(r_lo + j * n_b + b, col_x, 1.0)
                Acon.add(r_lo + j * n_b + b, col_s, 1.0)
        if n_b:
            Acon.add_diag(r_s, is_, np.ones(N * n_b))
        self._slots_A = np.concatenate([np.arange(s.start, s.stop) for s in slots_A])
        self._slots_B = np.concatenate([np.arange(s.start, s.stop) for s in slots_B])
        self._rows = dict(r_dyn=r_dyn, r_u=r_u, r_up=r_up, r_lo=r_lo, r_s=r_s, m=m)
        self._l, self._u = np.zeros(m), np.zeros(m)
        self._H, self._Acon = H, Acon
        Hm, Am = H.build(), Acon.build()
        self._fill_bounds()
        self.solver = osqp.OSQP()
        self.solver.setup(Hm, q, Am, self._l, self._u, **osqp_settings(opts, self._where))
        self._xblocks = [(ix, N + 1, n_x), (iu, N, n_u), (is_, N, n_b)]
        self._yblocks = [(r_dyn, N, n_x), (r_u, N, n_u), (r_up, N, n_b), (r_lo, N, n_b), (r_s, N, n_b)]

    def _terminal(self) -> np.ndarray:
        return np.array(self.task.P if self.task.P is not None else self._backup.P)

    def _fill_bounds(self) -> None:
        """Bounds that depend on the target: the drift of an inexact equilibrium and the shifted boxes."""
        task, N = self.task, self._layout["N"]
        r, bidx = self._rows, self._bidx
        c_s = np.asarray(self.model.predict(self.x_s, self.u_s), dtype=float) - self.x_s
        self._l[r["r_dyn"]:r["r_u"]] = self._u[r["r_dyn"]:r["r_u"]] = np.tile(-c_s, N)
        self._l[r["r_u"]:r["r_up"]] = np.tile(task.u_min - self.u_s, N)
        self._u[r["r_u"]:r["r_up"]] = np.tile(task.u_max - self.u_s, N)
        self._l[r["r_up"]:r["r_lo"]] = -np.inf
        self._u[r["r_up"]:r["r_lo"]] = np.tile(task.x_max[bidx] - self.x_s[bidx], N)
        self._l[r["r_lo"]:r["r_s"]] = np.tile(task.x_min[bidx] - self.x_s[bidx], N)
        self._u[r["r_lo"]:r["r_s"]] = np.inf
        self._l[r["r_s"]:], self._u[r["r_s"]:] = 0.0, np.inf

    def _write(self) -> None:
        """New model values into the same pattern: dynamics blocks, terminal block, bounds."""
        N = self._layout["N"]
        self._Acon.values[self._slots_A] = np.tile(self.A_s.ravel(), N)
        self._Acon.values[self._slots_B] = np.tile(self.B_s.ravel(), N)
        P = 2.0 * self._terminal()
        self._H.values[self._slot_P] = P[np.triu_indices(P.shape[0])]
        self._fill_bounds()
        self.solver.update(Px=self._H.csc_data(), Ax=self._Acon.csc_data(), l=self._l, u=self._u)

    @property
    def P(self) -> np.ndarray:
        return self._terminal()

    def _reset(self) -> None:
        self._warm = None

    def _solve(self, x: np.ndarray) -> Plan:
        L = self._layout
        N, n_x, n_u = L["N"], L["n_x"], L["n_u"]
        self._l[:n_x] = self._u[:n_x] = x - self.x_s
        self.solver.update(l=self._l, u=self._u)
        if self.options.warm_start and self._warm is not None:
            steps = self._age + 1
            self.solver.warm_start(x=shift_blocks(self._warm[0], self._xblocks, steps),
                                   y=shift_blocks(self._warm[1], self._yblocks, steps))
        res, success, status, iters, t_solver = run_osqp(self.solver)
        w = np.asarray(res.x, dtype=float)
        dX = w[L["ix"]:L["iu"]].reshape(N + 1, n_x)
        dU = w[L["iu"]:L["is_"]].reshape(N, n_u)
        self._last = (w, np.asarray(res.y, dtype=float))
        return Plan(u=self.u_s + dU, x=self.x_s + dX, status=status, success=success, iterations=iters,
                    solver_time=t_solver)

    def _accepted(self, plan: Plan) -> None:
        self._warm = self._last


# --- nonlinear MPC ------------------------------------------------------------------------------

@dataclass(frozen=True)
class ParametricNMPCOptions:
    """Options of :class:`ParametricNMPC` (IPOPT).

    Attributes
    ----------
    max_iter : int
        IPOPT iteration cap; reaching it is a failed solve (the fallback is used).
    tol : float
        IPOPT ``tol``.
    warm_start : bool
        Start from the shifted previous solution (primal and dual).
    verbose : bool
        Let IPOPT print.
    slack_l1, slack_l2 : float
        Exact penalty ``l1 * s + l2 * s^2`` of the soft state bounds.
    solver_options : dict
        Extra ``casadi.nlpsol`` options; they override the defaults.
    """

    max_iter: int = 100
    tol: float = 1e-6
    warm_start: bool = True
    verbose: bool = False
    slack_l1: float = 1e4
    slack_l2: float = 1e2
    solver_options: dict[str, Any] = field(default_factory=dict)

    def _validate(self, where: str) -> None:
        check_int(where, "max_iter", self.max_iter, 1)
        check_positive(where, "tol", self.tol)
        check_bool(where, "warm_start", self.warm_start)
        check_bool(where, "verbose", self.verbose)
        check_positive(where, "slack_l1", self.slack_l1, allow_zero=True)
        check_positive(where, "slack_l2", self.slack_l2, allow_zero=True)
        if not isinstance(self.solver_options, dict):
            raise OptionError(f"{where}: solver_options: expected a dict, received "
                              f"{type(self.solver_options).__name__}")


class ParametricNMPC(_Adaptive, Controller):
    """Multiple-shooting NMPC (CasADi/IPOPT) with the model's coefficients as NLP parameters.

    The NLP is that of :class:`~idcontrol.control.nonlinear_mpc.NonlinearMPC` with
    ``f(x, u; theta)`` of the model's :class:`~idcontrol.learning.parametric.ModelFamily`
    as dynamics; its parameter vector is ``p = [x, x_s, u_s, vec(P), theta]``.  Any
    model is accepted: DMDc and SINDYc models get their natural family (``[A B]``,
    SINDYc's coefficients over its library), others a family with no parameters.
    :meth:`update_model` takes a model of the same family (or a parameter vector).

    Attributes
    ----------
    family : ModelFamily
    solver : casadi.Function
        The NLP solver, built once.
    last_update_time : float
        Wall time of the last :meth:`update_model`, s.
    """

    name = "parametric_nmpc"
    Options = ParametricNMPCOptions

    def __init__(self, model, task, **options):
        super().__init__(as_parametric(model), task, **options)

    def _accept_model(self, model):
        if isinstance(model, np.ndarray) or isinstance(model, (list, tuple)):
            return ParametricModel(self.family, model)
        try:
            return as_parametric(model, self.family)
        except IdcontrolError:
            return None

    @property
    def family(self):
        return self.model.family

    def _setup(self) -> None:
        import casadi as ca
        task, opts = self.task, self.options
        N, n_x, n_u = task.horizon, task.n_x, task.n_u
        bidx = soft_bounded(task)
        n_b = bidx.size
        f = self.family.functions()[0]
        n_th = self.family.n_theta

        # --- decision variables (per-step blocks, so the warm start can shift them)
        X = ca.SX.sym("X", n_x, N + 1)
        U = ca.SX.sym("U", n_u, N)
        S = ca.SX.sym("S", n_b, N)
        w = ca.vertcat(ca.vec(X), ca.vec(U), ca.vec(S))
        # --- parameters: measured state, target, terminal weight, model coefficients
        p = ca.SX.sym("p", 2 * n_x + n_u + n_x * n_x + n_th)
        x_meas, x_s, u_s = p[:n_x], p[n_x:2 * n_x], p[2 * n_x:2 * n_x + n_u]
        P = ca.reshape(p[2 * n_x + n_u:2 * n_x + n_u + n_x * n_x], n_x, n_x)
        theta = p[2 * n_x + n_u + n_x * n_x:]

        # --- objective
        from ..control.nonlinear_mpc import tracking_objective
        J = tracking_objective(X, U, S if n_b else None, x_s, u_s, task.Q, task.R, P, opts.slack_l1, opts.slack_l2)

        # --- constraints: initial state, dynamics f(x, u; theta), soft state bounds
        g = [X[:, 0] - x_meas]
        for k in range(N):
            g.append(X[:, k + 1] - f(X[:, k], U[:, k], theta))
        lbg, ubg = [np.zeros(n_x * (N + 1))], [np.zeros(n_x * (N + 1))]
        if n_b:
            Xb = X[bidx.tolist(), 1:]
            g.append(ca.vec(Xb - S))
            g.append(ca.vec(Xb + S))
            lbg += [np.full(N * n_b, -np.inf), np.tile(task.x_min[bidx], N)]
            ubg += [np.tile(task.x_max[bidx], N), np.full(N * n_b, np.inf)]
        g = ca.vertcat(*g)
        self._lbg, self._ubg = np.concatenate(lbg), np.concatenate(ubg)
        self._bidx = bidx

        # --- solver
        o: dict[str, Any] = {"print_time": False, "record_time": True, "error_on_fail": False,
                             "ipopt.print_level": 5 if opts.verbose else 0, "ipopt.sb": "yes",
                             "ipopt.max_iter": opts.max_iter, "ipopt.tol": opts.tol}
        if opts.warm_start:
            o.update({"ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-3,
                      "ipopt.warm_start_bound_push": 1e-6, "ipopt.warm_start_mult_bound_push": 1e-6})
        o.update(opts.solver_options)
        try:
            self.solver = ca.nlpsol(f"parametric_nmpc_{self.family.name}", "ipopt",
                                    {"x": w, "p": p, "f": J, "g": g}, o)
        except RuntimeError as exc:
            raise OptionError(f"{self._where}: casadi.nlpsol rejected the options ({exc})") from None
        self._wblocks = [(0, N + 1, n_x), (n_x * (N + 1), N, n_u), (n_x * (N + 1) + n_u * N, N, n_b)]
        rows_b = n_x * (N + 1)
        self._gblocks = [(n_x, N, n_x), (rows_b, N, n_b), (rows_b + N * n_b, N, n_b)]
        self._dims = (N, n_x, n_u, n_b)
        self._write()

    def _write(self) -> None:
        """The parameter values after a new model or reference (the solver stays)."""
        self._fill_box()
        P = np.array(self.task.P if self.task.P is not None else self._backup.P)
        self._p_rest = np.concatenate([self.x_s, self.u_s, P.T.ravel(), self.model.theta])

    def _fill_box(self) -> None:
        N, n_x, n_u, n_b = self._dims
        task = self.task
        self._lbx = np.concatenate([np.full(n_x * (N + 1), -np.inf), np.tile(task.u_min, N), np.zeros(N * n_b)])
        self._ubx = np.concatenate([np.full(n_x * (N + 1), np.inf), np.tile(task.u_max, N),
                                    np.full(N * n_b, np.inf)])

    def _reset(self) -> None:
        self._warm = None

    def _initial_guess(self, x: np.ndarray) -> np.ndarray:
        from ..control.nonlinear_mpc import lqr_rollout_guess
        return lqr_rollout_guess(self, x)

    def _solve(self, x: np.ndarray) -> Plan:
        N, n_x, n_u, _ = self._dims
        args = dict(p=np.concatenate([x, self._p_rest]), lbx=self._lbx, ubx=self._ubx, lbg=self._lbg,
                    ubg=self._ubg)
        if self.options.warm_start and self._warm is not None:
            steps = self._age + 1
            w0 = shift_blocks(self._warm[0], self._wblocks, steps)
            args.update(lam_x0=shift_blocks(self._warm[1], self._wblocks, steps),
                        lam_g0=shift_blocks(self._warm[2], self._gblocks, steps))
        else:
            w0 = self._initial_guess(x)
        w0[:n_x] = x
        args["x0"] = w0
        sol = self.solver(**args)
        st = self.solver.stats()
        status = str(st.get("return_status", "unknown"))
        success = bool(st.get("success", False)) and status == "Solve_Succeeded"
        w = np.asarray(sol["x"], dtype=float).ravel()
        self._last = (w, np.asarray(sol["lam_x"], dtype=float).ravel(), np.asarray(sol["lam_g"], dtype=float).ravel())
        X = w[:n_x * (N + 1)].reshape(N + 1, n_x)
        U = w[n_x * (N + 1):n_x * (N + 1) + n_u * N].reshape(N, n_u)
        t = st.get("t_wall_total", st.get("t_wall_solver", 0.0))
        return Plan(u=U, x=X, status=status, success=success, iterations=int(st.get("iter_count", 0)),
                    solver_time=float(t))

    def _accepted(self, plan: Plan) -> None:
        self._warm = self._last
