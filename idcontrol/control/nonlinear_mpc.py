"""Nonlinear MPC with CasADi: multiple shooting over the model's one-step map.

The optimal control problem (the model's own steady state ``(x_s, u_s)`` as target;
on a tracking task, the targets ``(x_t,k, u_t,k)`` along the reference's preview)::

    min   sum_{k<N} (x_k - x_t,k)' Q (x_k - x_t,k) + (u_k - u_t,k)' R (u_k - u_t,k)
          + (x_N - x_t,N)' P (x_N - x_t,N) + sum_k l1 s_k + l2 s_k^2
    s.t.  x_0 = x,   x_{k+1} = f(x_k, u_k)            (model.casadi_step(), multiple shooting)
          u_min <= u_k <= u_max                       (hard)
          x_min - s_k <= x_k <= x_max + s_k, s_k >= 0, k = 1..N   (soft)

The one-step map is that of a :class:`~idcontrol.models.parametric.ModelFamily`,
``f(x, u; theta)``.  By default ``theta`` is empty and ``f`` is the model's own
``casadi_step()`` (its coefficients are constants of the NLP); with
``parametric=True`` the model is
taken as a member of its natural family -- DMDc's ``[A B]``, SINDYc's coefficients
over its library -- and ``theta`` is a parameter of the NLP, so
:meth:`~idcontrol.control.base.Controller.update_model` writes a refit's
coefficients into the same solver (a larger NLP: about twice the time a step).

The NLP is built once (``__init__``) with the measured state, the target of every
stage, the terminal weight and ``theta`` as parameters, so ``act`` only sets parameter values
and the initial guess: the previous solution shifted one step, primal and dual
(IPOPT ``warm_start_init_point``).  The first guess is the backup LQR's rollout on
the model.  ``P`` is the Riccati solution of the linearisation at the target (or
``task.P``).

``solver="rti"`` solves the same NLP by the real-time iteration of
:mod:`idcontrol.control.rti` (one Gauss-Newton SQP step a sample on the shifted plan,
its condensed QP by DAQP), with the IPOPT solver of the same NLP for the first sample
and as the rescue of a failed QP.

Coarse stages (``stage_steps=k > 1``): each of the ``horizon`` stages is ``k`` steps of the
model under one held input, ``x_{j+1} = f^k(x_j, u_j)`` composed in the CasADi expression
(the NLP of NMPC on :func:`~idcontrol.models.composed.compose` ``(model, k)``, with the
stage cost at the stage boundaries and the terminal weight the Riccati solution of the
k-step map's linearisation ``(A_s^k, sum_{j<k} A_s^j B_s)``; ``tests/test_swingup_realtime.py``
checks the two give the same first input).  A look-ahead of ``horizon * k`` plant steps
then costs ``horizon`` stages of decision variables: the QP of the real-time iteration is
dense in the inputs, ``O(horizon^3)``.  The controller still acts every plant step, so the
previous plan is one plant step, a fraction ``1/k`` of a stage, old: the warm start (primal
and, for IPOPT, dual) interpolates linearly between the plan shifted by ``q`` and by
``q + 1`` stages, ``(1 - r) w[shift q] + r w[shift q + 1]`` for an age of ``s = (q + r) k``
plant steps (0 <= r < 1), and RTI's QP active set moves by the nearest whole number of
stages.  The stage grid moves with the sample and the warm start is as close to it as the
coarse plan gives; the alternative, a grid fixed in time whose first stage shrinks from k
steps to 1 and is shifted once every k samples, would need k NLPs.  The plan handed to
``act`` is at the plant's rate: each stage's input repeated ``k`` times (so the
shifted-plan fallback applies the input the plan holds at that plant step), the states
interpolated linearly between the stage boundaries (exact at every k-th).  The backup LQR
stays the plant-rate one.

CPU time: ``act`` records the calling thread's CPU time (``time.thread_time``) in
``StepInfo.cpu_time``, the cost of a step on one core whatever else shares the machine;
``solve_time`` is its wall time.

Tracking: the targets are ``x_t,k = x_s(r_k)`` (tracked components on ``r_k``) and
``u_t,k = u_s(r_k)`` at the preview points ``r_k`` of ``task.reference.window(k dt, N, dt)``,
the model's steady states (:class:`~idcontrol.control.tracking.SteadyStates`: an affine
map computed once for a linear model; ``model.steady_state`` per point and cached for a
nonlinear one, one new point a step as the window slides), passed as parameter values.
For a regulation task every stage's target is ``(x_s, u_s)``.  With coarse stages the
preview is sampled every ``k`` plant steps, at the stage boundaries.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import IdcontrolError, OptionError, check_bool, check_choice, check_int, check_positive
from ..models.parametric import FixedFamily, ParametricModel, as_parametric
from .base import Controller, Plan, Shift, soft_bounded, terminal_weight
from .riccati import riccati
from .rti import RealTimeIteration

__all__ = ["NonlinearMPC", "NMPCOptions"]


@dataclass(frozen=True)
class NMPCOptions:
    """Options of ``"nmpc"``.

    Attributes
    ----------
    solver : {"ipopt", "sqpmethod", "rti"}
        Interior point (IPOPT, default), CasADi's SQP method, or the real-time
        iteration (:mod:`idcontrol.control.rti`): one Gauss-Newton SQP step per sample
        on the shifted plan, its condensed QP solved by DAQP, more steps where the step
        is large, IPOPT for the first sample and where the QP fails.
    qpsol : {"qrqp", "osqp"}
        QP solver of ``sqpmethod`` (active-set qrqp, or OSQP).
    max_iter : int
        Iteration cap of the NLP solver; reaching it is a failed solve (fallback).
    tol : float
        Convergence tolerance (IPOPT ``tol``; sqpmethod ``tol_pr`` and ``tol_du``).
    warm_start : bool
        Start from the shifted previous solution (primal and dual).
    jit : bool
        Generate and compile C code for the NLP functions (needs a C compiler; the
        build takes seconds, then every iteration is cheaper); with ``solver="rti"``
        also for the stage function (value and Jacobians) of its linearisation.
    verbose : bool
        Let the solver print.
    slack_l1, slack_l2 : float
        Exact penalty ``l1 * s + l2 * s^2`` of the soft state bounds (as in ``"mpc"``).
    solver_options : dict
        Extra options for ``casadi.nlpsol`` (for example ``{"ipopt.linear_solver": "ma27"}``);
        they override the defaults above.
    rti_step_tol : float
        ``"rti"``: another SQP iteration while the input step exceeds this fraction of
        the input range (default 0.05).  A step that large means the optimum moved far
        since the last sample (a tilted start, a new reference), where one Gauss-Newton
        step on a linearisation is least accurate; 1 % measurement noise moves the inputs
        by about 1 % of the range, which one step follows (a tighter tolerance made
        nearly every noisy sample take two).
    rti_max_iter : int
        ``"rti"``: most SQP iterations per sample.
    daqp_settings : dict
        ``"rti"``: settings of its QP solver, DAQP, by DAQP's names.
    parametric : bool
        The model's coefficients as NLP parameters (its natural
        :func:`~idcontrol.models.parametric.family_of`), so that ``update_model`` takes
        a refit without a new solver; off, they are constants of the NLP and
        ``update_model`` accepts only the model the controller was built on.
    stage_steps : int
        Plant steps per NLP stage (default 1): each stage is ``stage_steps`` steps of the
        model under one held input, composed in the NLP's CasADi expression (as
        :func:`~idcontrol.models.composed.compose`), so the look-ahead is
        ``horizon * stage_steps * model.dt`` for ``horizon`` stages of decision
        variables.  The controller still acts every plant step.  See "Coarse stages"
        in the module docstring.
    horizon : int or None
        Number of NLP stages; None takes ``task.horizon``.  With ``stage_steps`` it is
        counted in stages: ``horizon=30, stage_steps=4`` sees 120 plant steps ahead.
    """

    solver: str = "ipopt"
    qpsol: str = "qrqp"
    max_iter: int = 100
    tol: float = 1e-6
    warm_start: bool = True
    jit: bool = False
    verbose: bool = False
    slack_l1: float = 1e4
    slack_l2: float = 1e2
    solver_options: dict[str, Any] = field(default_factory=dict)
    rti_step_tol: float = 0.05
    rti_max_iter: int = 3
    daqp_settings: dict[str, Any] = field(default_factory=dict)
    parametric: bool = False
    stage_steps: int = 1
    horizon: int | None = None

    def _validate(self, where: str) -> None:
        check_bool(where, "parametric", self.parametric)
        check_int(where, "stage_steps", self.stage_steps, 1)
        if self.horizon is not None:
            check_int(where, "horizon", self.horizon, 1)
        check_choice(where, "solver", self.solver, ("ipopt", "sqpmethod", "rti"))
        check_positive(where, "rti_step_tol", self.rti_step_tol)
        check_int(where, "rti_max_iter", self.rti_max_iter, 1)
        if not isinstance(self.daqp_settings, dict):
            raise OptionError(f"{where}: daqp_settings: expected a dict, received {type(self.daqp_settings).__name__}")
        check_choice(where, "qpsol", self.qpsol, ("qrqp", "osqp"))
        check_int(where, "max_iter", self.max_iter, 1)
        check_positive(where, "tol", self.tol)
        for name in ("warm_start", "jit", "verbose"):
            check_bool(where, name, getattr(self, name))
        check_positive(where, "slack_l1", self.slack_l1, allow_zero=True)
        check_positive(where, "slack_l2", self.slack_l2, allow_zero=True)
        if not isinstance(self.solver_options, dict):
            raise OptionError(f"{where}: solver_options: expected a dict, received "
                              f"{type(self.solver_options).__name__}")
        if self.jit and shutil.which("gcc") is None and shutil.which("cc") is None:
            raise OptionError(f"{where}: jit=True needs a C compiler (gcc or cc) on the PATH; none was found")


class NonlinearMPC(Controller):
    """Nonlinear MPC (CasADi, multiple shooting).  See the module docstring.

    Attributes
    ----------
    P : ndarray, shape (n_x, n_x)
        Terminal weight in use.
    family : ModelFamily
        The structure ``f(x, u; theta)`` of the NLP's dynamics.
    solver : casadi.Function
        The NLP solver, built once (with ``solver="rti"``: the IPOPT solver of the same
        NLP that starts the real-time iteration and rescues it).
    n_rescues : int
        ``solver="rti"``: samples since :meth:`reset` where the QP failed and IPOPT
        solved the NLP instead (the first sample is not counted).
    """

    name = "nmpc"
    Options = NMPCOptions

    def __init__(self, model, task, **options):
        if options.get("parametric", self.Options.parametric) is True and hasattr(model, "n_x"):
            model = as_parametric(model)
        super().__init__(model, task, **options)

    @property
    def P(self) -> np.ndarray:
        if self._stage_lqr is None:
            return terminal_weight(self)
        return np.array(self._stage_lqr.P)

    @property
    def solver_name(self) -> str:
        return self.options.solver

    def act(self, x) -> np.ndarray:
        """As :meth:`Controller.act`; also records the CPU time of the calling thread
        (``time.thread_time``) in ``last_info.cpu_time``."""
        t0 = time.thread_time()
        u = super().act(x)
        object.__setattr__(self.history[-1], "cpu_time", time.thread_time() - t0)   # StepInfo is frozen
        return u

    def _stage_riccati(self):
        """The Riccati solution of the stage map's linearisation at the target (``stage_steps > 1``):
        ``A_s^k`` and ``sum_{j<k} A_s^j B_s``, the k-step map under a held input; its ``P`` is the
        terminal weight (unless ``task.P``), its gain the cold start's rollout policy.  None for k = 1."""
        k = self.options.stage_steps
        if k == 1:
            return None
        A, B = np.asarray(self.A_s, dtype=float), np.asarray(self.B_s, dtype=float)
        Ak, Bk = np.eye(A.shape[0]), np.zeros_like(B)
        for _ in range(k):
            Bk = A @ Bk + B
            Ak = A @ Ak
        return riccati(Ak, Bk, self.task.Q, self.task.R, where=self._where)

    def _theta(self) -> np.ndarray:
        return self.model.theta if self.options.parametric else np.zeros(0)

    def _accept_model(self, model):
        if self.options.parametric and isinstance(model, (np.ndarray, list, tuple)):
            try:
                return ParametricModel(self.family, model)
            except IdcontrolError:
                return None
        if super()._accept_model(model) is None:
            return None
        if not self.options.parametric:
            return model if model is self.model else None
        try:
            return as_parametric(model, self.family)
        except IdcontrolError:
            return None

    def _setup(self) -> None:
        import casadi as ca
        task, opts = self.task, self.options
        N, n_x, n_u = opts.horizon or task.horizon, task.n_x, task.n_u
        self._bidx = bidx = soft_bounded(task)
        n_b = bidx.size
        m = self.model
        self.family = m.family if opts.parametric else FixedFamily(m)
        if isinstance(self.family, FixedFamily):
            step = m.casadi_step()
            f = lambda x, u, theta: step(x, u)   # noqa: E731 (no coefficients to pass)
        else:
            f = self.family.functions()[0]
        if opts.stage_steps > 1:
            f = _composed(f, opts.stage_steps)
        n_th = self.family.n_theta

        # --- decision variables (per-step blocks, so the warm start can shift them)
        X = ca.SX.sym("X", n_x, N + 1)      # states x_0..x_N
        U = ca.SX.sym("U", n_u, N)          # inputs u_0..u_{N-1}
        S = ca.SX.sym("S", n_b, N)          # slacks of the soft bounds on x_1..x_N
        w = ca.vertcat(ca.vec(X), ca.vec(U), ca.vec(S))
        # --- parameters: measured state, target state (N + 1) and input (N) of every stage,
        #     terminal weight, model coefficients
        n_t = n_x * (N + 1) + n_u * N
        p = ca.SX.sym("p", n_x + n_t + n_x * n_x + n_th)
        x_meas = p[:n_x]
        x_s = ca.reshape(p[n_x:n_x + n_x * (N + 1)], n_x, N + 1)
        u_s = ca.reshape(p[n_x + n_x * (N + 1):n_x + n_t], n_u, N)
        P = ca.reshape(p[n_x + n_t:n_x + n_t + n_x * n_x], n_x, n_x)
        theta = p[n_x + n_t + n_x * n_x:]

        # --- objective
        J = tracking_objective(X, U, S if n_b else None, x_s, u_s, task.Q, task.R, P, opts.slack_l1, opts.slack_l2)

        # --- constraints: initial state, dynamics f(x, u; theta) (multiple shooting), soft state bounds
        g = [X[:, 0] - x_meas]
        for k in range(N):
            g.append(X[:, k + 1] - f(X[:, k], U[:, k], theta))
        lbg = [np.zeros(n_x * (N + 1))]
        ubg = [np.zeros(n_x * (N + 1))]
        if n_b:
            Xb = X[bidx.tolist(), 1:]
            g.append(ca.vec(Xb - S))        # <= x_max
            g.append(ca.vec(Xb + S))        # >= x_min
            lbg += [np.full(N * n_b, -np.inf), np.tile(task.x_min[bidx], N)]
            ubg += [np.tile(task.x_max[bidx], N), np.full(N * n_b, np.inf)]
        g = ca.vertcat(*g)
        self._lbg, self._ubg = np.concatenate(lbg), np.concatenate(ubg)
        self._lbx = np.concatenate([np.full(n_x * (N + 1), -np.inf), np.tile(task.u_min, N), np.zeros(N * n_b)])
        self._ubx = np.concatenate([np.full(n_x * (N + 1), np.inf), np.tile(task.u_max, N), np.full(N * n_b, np.inf)])

        # --- solver
        nlp = {"x": w, "p": p, "f": J, "g": g}
        o: dict[str, Any] = {"print_time": False, "record_time": True, "error_on_fail": False,
                             "show_eval_warnings": opts.verbose}
        if opts.jit:
            o.update({"jit": True, "compiler": "shell", "jit_name": "idcontrol_nmpc",
                      "jit_options": {"flags": ["-O1"], "verbose": False}})
        nlp_solver = "ipopt" if opts.solver in ("ipopt", "rti") else opts.solver
        if nlp_solver == "ipopt":
            o.update({"ipopt.print_level": 5 if opts.verbose else 0, "ipopt.sb": "yes",
                      "ipopt.max_iter": opts.max_iter, "ipopt.tol": opts.tol})
            # RTI's IPOPT starts from a primal guess only (the first sample, a failed QP): IPOPT's
            # default barrier start, not the warm-start settings that trust a primal-dual guess
            if opts.warm_start and opts.solver == "ipopt":
                # Trust the shifted guess: small barrier parameter, no push off the bounds.
                # With mu_init 1e-7 a warm-started step takes about one IPOPT iteration on the
                # pendulum and the cart (1e-3 needs 3-5), and the first inputs stay within 2e-4
                # of the input range of a tol=1e-10 solve; 1e-8 is no faster and leaves the
                # state 1e-7 outside a bound it touches.
                o.update({"ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-7,
                          "ipopt.warm_start_bound_push": 1e-6, "ipopt.warm_start_mult_bound_push": 1e-6})
        else:
            quiet = not opts.verbose
            o.update({"qpsol": opts.qpsol, "max_iter": opts.max_iter, "tol_pr": opts.tol, "tol_du": opts.tol,
                      "print_header": not quiet, "print_iteration": not quiet, "print_status": not quiet,
                      # "regularize" stalls (inf_du stuck at 5e-2 on the cart-pole); clipping the
                      # eigenvalues of the Lagrangian Hessian blocks converges in 2-3 iterations
                      "convexify_strategy": "eigen-clip",
                      # A cold start that is already optimal (the LQR rollout, when no bound
                      # is active) gives a zero first step; with the default min_step_size
                      # sqpmethod then stops ("Search_Direction_Becomes_Too_Small") before it
                      # takes the QP's multipliers, every step.
                      "min_step_size": 0.0})
            if opts.qpsol == "qrqp":
                o["qpsol_options"] = {"print_iter": not quiet, "print_header": not quiet, "print_info": not quiet,
                                      "error_on_fail": False}
            else:
                o["qpsol_options"] = {"osqp": {"verbose": not quiet, "eps_abs": 1e-6, "eps_rel": 1e-6,
                                               "polishing": True, "max_iter": 10000}, "error_on_fail": False}
        o.update(opts.solver_options)
        # With jit, CasADi writes its generated C and object files into the working directory:
        # build in a temporary one so the user's folder stays clean (once, at construction).
        cwd = os.getcwd()
        try:
            if opts.jit:
                os.chdir(tempfile.mkdtemp(prefix="idcontrol_jit_"))
            self.solver = ca.nlpsol(f"nmpc_{getattr(self.model, 'name', 'model')}", nlp_solver, nlp, o)
        except RuntimeError as exc:
            raise OptionError(f"{self._where}: casadi.nlpsol rejected the options ({exc})") from None
        finally:
            os.chdir(cwd)
        self._n_w, self._n_g = w.shape[0], g.shape[0]
        wblocks = [(0, N + 1, n_x), (n_x * (N + 1), N, n_u), (n_x * (N + 1) + n_u * N, N, n_b)]
        rows_b = n_x * (N + 1)
        gblocks = [(n_x, N, n_x), (rows_b, N, n_b), (rows_b + N * n_b, N, n_b)]
        self._shift = Shift((wblocks, self._n_w), (gblocks, self._n_g))
        self._dims = (N, n_x, n_u, n_b)
        self._shift_fn: dict = {}   # steps -> casadi.Function shifting the warm start (see _shift_warm)
        # The bounds never change: converted to CasADi once (a numpy argument costs ~30 us a call).
        self._bounds_dm = {k: ca.DM(v) for k, v in (("lbx", self._lbx), ("ubx", self._ubx), ("lbg", self._lbg),
                                                     ("ubg", self._ubg))}
        self._rti = None
        if opts.solver == "rti":
            cwd = os.getcwd()
            try:
                if opts.jit:
                    os.chdir(tempfile.mkdtemp(prefix="idcontrol_jit_"))
                self._rti = RealTimeIteration(self, f, n_th, jit=opts.jit)
            finally:
                os.chdir(cwd)
        self._write()

    def _write(self) -> None:
        """The parameter values after a new model or reference (the solver stays)."""
        N = self._dims[0]
        self._stage_lqr = self._stage_riccati()
        self._p_tail = np.concatenate([self.P.T.ravel(), self._theta()])
        self._p_rest = np.concatenate([np.tile(self.x_s, N + 1), np.tile(self.u_s, N), self._p_tail])

    def _parameters(self, x: np.ndarray) -> np.ndarray:
        """The NLP's parameter vector at measured state ``x``: with the preview's targets on a tracking task."""
        N, k = self._dims[0], self.options.stage_steps
        if k == 1:
            pre = self._preview(N)
        elif self.target.along is None:
            pre = None
        else:                       # the reference at the stage boundaries, k plant steps apart
            dt = float(self.model.dt)
            X, U = self.target.along(self.task.reference.window(self._k * dt, N, k * dt))
            pre = None, X, U
        if pre is None:
            return np.concatenate([x, self._p_rest])
        _, X, U = pre
        return np.concatenate([x, X.ravel(), U[:-1].ravel(), self._p_tail])

    def _initial_guess(self, x: np.ndarray):
        return lqr_rollout_guess(self, x, steps=self.options.stage_steps,
                                 gain=None if self._stage_lqr is None else self._stage_lqr.K)

    def _stage_shift(self, steps: int) -> tuple[np.ndarray, np.ndarray, float]:
        """``(i0, i1, r)``: the warm start ``steps`` plant steps old, on coarse stages, is
        ``(1 - r) w[i0] + r w[i1]`` (the gather indices of :class:`~idcontrol.control.base.Shift`,
        shifts ``q = steps // k`` and ``q + 1`` stages, ``r = (steps % k) / k``)."""
        k = self.options.stage_steps
        q, r = divmod(int(steps), k)
        i0, i1 = self._shift.index(q), self._shift.index(q + 1)
        return i0, i1, r / k

    def _plant_rate(self, X: np.ndarray, U: np.ndarray):
        """The stage plan at the plant's rate: each stage input held ``k`` steps, the states
        linearly interpolated between the stage boundaries (exact at every k-th step)."""
        k = self.options.stage_steps
        if k == 1:
            return X, U
        a = (np.arange(k) / k)[None, :, None]
        Xp = ((1.0 - a) * X[:-1, None, :] + a * X[1:, None, :]).reshape(-1, X.shape[1])
        return np.vstack([Xp, X[-1:]]), np.repeat(U, k, axis=0)

    def _solve(self, x: np.ndarray) -> Plan:
        if self._rti is not None:
            return self._solve_rti(x)
        N, n_x, n_u, _ = self._dims
        args = dict(p=self._parameters(x), **self._bounds_dm)
        warm = self._warm_start()
        if warm is not None:
            w0, lam_x0, lam_g0 = self._shift_warm(warm[1])(*warm[0], x)
            args.update(x0=w0, lam_x0=lam_x0, lam_g0=lam_g0)
        else:
            w0 = self._initial_guess(x)
            w0[:n_x] = x
            args["x0"] = w0
        sol = self.solver(**args)
        st = self.solver.stats()
        status = str(st.get("return_status", "unknown"))
        # Strict success: an "acceptable" IPOPT point is inaccurate, hence a fallback.
        success = bool(st.get("success", False)) and status in ("Solve_Succeeded", "SUCCESS")
        w = np.asarray(sol["x"], dtype=float).ravel()
        X = w[:n_x * (N + 1)].reshape(N + 1, n_x)
        U = w[n_x * (N + 1):n_x * (N + 1) + n_u * N].reshape(N, n_u)
        t = st.get("t_wall_total", st.get("t_wall_solver", 0.0))
        X, U = self._plant_rate(X, U)
        # the warm start is kept as casadi.DM: shifted in CasADi and passed back without
        # converting three vectors to numpy and back (about 0.1 ms a step)
        return Plan(u=U, x=X, status=status, success=success, iterations=int(st.get("iter_count", 0)),
                    solver_time=float(t), warm=(sol["x"], sol["lam_x"], sol["lam_g"]))

    def _solve_rti(self, x: np.ndarray) -> Plan:
        """One real-time iteration from the shifted plan; IPOPT for a cold start or a failed QP."""
        t0 = time.perf_counter()
        p = self._parameters(x)
        warm = self._warm_start()
        rescue = "ipopt (first sample)"
        if warm is not None:
            (w, lam), steps = warm
            k = self.options.stage_steps
            if k == 1:
                w = w[self._shift.index(steps)[0]]
            else:
                i0, i1, r = self._stage_shift(steps)
                w = (1.0 - r) * w[i0[0]] + r * w[i1[0]] if r else w[i0[0]]
            # the QP's active set moves by whole stages: the nearest
            X, U, w_new, lam_new, status, iters, ok = self._rti.solve(x, p, (w, lam, int(round(steps / k))))
            if ok:
                X, U = self._plant_rate(X, U)
                return Plan(u=U, x=X, status=status, success=True, iterations=iters,
                            solver_time=time.perf_counter() - t0, warm=(w_new, lam_new))
            rescue, guess = f"ipopt ({status})", w
            guess[:x.size] = x
        else:
            guess = self._initial_guess(x)
            guess[:x.size] = x
        self.n_rescues += warm is not None
        sol = self.solver(x0=guess, p=p, **self._bounds_dm)
        st = self.solver.stats()
        status = str(st.get("return_status", "unknown"))
        success = bool(st.get("success", False)) and status in ("Solve_Succeeded", "SUCCESS")
        N, n_x, n_u, _ = self._dims
        w = np.asarray(sol["x"], dtype=float).ravel()
        nX = n_x * (N + 1)
        X, U = self._plant_rate(w[:nX].reshape(N + 1, n_x), w[nX:nX + n_u * N].reshape(N, n_u))
        return Plan(u=U, x=X, status=f"{rescue}: {status}", success=success, iterations=int(st.get("iter_count", 0)),
                    solver_time=time.perf_counter() - t0, warm=(w, None))

    def _reset(self) -> None:
        self.n_rescues = 0

    def _shift_warm(self, steps: int):
        """``casadi.Function`` ``(w, lam_x, lam_g, x) -> (w0, lam_x0, lam_g0)``: the solution of
        ``steps`` steps ago shifted forward (the gather indices of :class:`~idcontrol.control.base.Shift`),
        with the measured state as ``x_0``."""
        fn = self._shift_fn.get(steps)
        if fn is None:
            import casadi as ca
            n_x = self._dims[1]
            w, lx, lg = (ca.SX.sym(k, n) for k, n in (("w", self._n_w), ("lam_x", self._n_w), ("lam_g", self._n_g)))
            x = ca.SX.sym("x", n_x)
            if self.options.stage_steps == 1:
                iw, ig = (i.tolist() for i in self._shift.index(steps))
                outs = [ca.vertcat(x, w[iw[n_x:]]), lx[iw], lg[ig]]
            else:       # coarse stages: between the shifts by q and q + 1 stages
                (iw0, ig0), (iw1, ig1), r = self._stage_shift(steps)
                iw0, ig0, iw1, ig1 = (i.tolist() for i in (iw0, ig0, iw1, ig1))
                mix = lambda v, i0, i1: (1.0 - r) * v[i0] + r * v[i1]    # noqa: E731
                outs = [ca.vertcat(x, mix(w, iw0, iw1)[n_x:]), mix(lx, iw0, iw1), mix(lg, ig0, ig1)]
            fn = self._shift_fn[steps] = ca.Function(f"shift{steps}", [w, lx, lg, x], outs)
        return fn


def lqr_rollout_guess(ctrl, x: np.ndarray, *, steps: int = 1, gain=None) -> np.ndarray:
    """Cold-start guess of a multiple-shooting NMPC: the backup LQR rolled out on the model.

    ``ctrl`` provides ``_dims = (N, n_x, n_u, n_b)``, ``_lqr_input``, ``_clip``,
    ``model`` and ``u_s``; a rollout that turns non-finite or huge is replaced by
    holding ``x`` and ``u_s``.  Returns ``w0 = [x_0..x_N, u_0..u_{N-1}, slacks = 0]``.
    With ``steps > 1`` (coarse stages) each stage's input is held over ``steps`` model
    steps, and ``gain`` (the stage map's LQR gain) replaces the backup LQR:
    ``u = u_s - gain (x - x_s)``.
    """
    N, n_x, n_u, n_b = ctrl._dims
    xs, us = [x], []
    for _ in range(N):
        if gain is None:
            u = ctrl._clip(ctrl._lqr_input(xs[-1]))
        else:
            u = ctrl._clip(ctrl.u_s - gain @ (xs[-1] - ctrl.x_s))
        nxt = xs[-1]
        for _ in range(steps):
            nxt = np.asarray(ctrl.model.predict(nxt, u), dtype=float)
        if not np.all(np.isfinite(nxt)) or np.max(np.abs(nxt)) > 1e6:
            xs, us = [x] * (N + 1), [ctrl._clip(ctrl.u_s)] * N
            break
        us.append(u)
        xs.append(nxt)
    return np.concatenate([np.ravel(xs), np.ravel(us), np.zeros(N * n_b)])


def tracking_objective(X, U, S, x_s, u_s, Q, R, P, slack_l1: float, slack_l2: float):
    """Multiple-shooting MPC cost: stage costs about (x_s, u_s), terminal ``P``, slack penalty.

    ``X`` (n_x, N+1) and ``U`` (n_u, N) are CasADi decision variables, ``S`` the slacks
    of the soft state bounds (or None), ``P`` a numeric matrix or a CasADi expression
    (a solver parameter, when the terminal cost is updated online).  ``x_s`` is one
    target (n_x, 1) or one per stage (n_x, N+1), ``u_s`` one (n_u, 1) or one per stage (n_u, N).
    """
    import casadi as ca
    Q, R = ca.DM(Q), ca.DM(R)
    N = U.shape[1]
    xt = (lambda k: x_s[:, k]) if x_s.shape[1] > 1 else (lambda k: x_s)
    ut = (lambda k: u_s[:, k]) if u_s.shape[1] > 1 else (lambda k: u_s)
    J = 0
    for k in range(N):
        dx, du = X[:, k] - xt(k), U[:, k] - ut(k)
        J += ca.bilin(Q, dx, dx) + ca.bilin(R, du, du)
    dxN = X[:, N] - xt(N)
    J += ca.bilin(P, dxN, dxN)
    if S is not None:
        J += slack_l1 * ca.sum1(ca.vec(S)) + slack_l2 * ca.sumsqr(S)
    return J


def _composed(f, k: int):
    """``f(x, u, theta)`` applied ``k`` times under the held input ``u`` (one coarse stage)."""
    def stage(x, u, theta):
        for _ in range(k):
            x = f(x, u, theta)
        return x
    return stage
