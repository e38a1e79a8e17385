"""Direct data-driven predictive control: DeePC and SPC, controllers built from data, no model.

``make_controller("deepc", data, task)`` and ``make_controller("spc", data, task)`` predict
with the Hankel matrices of recorded inputs and outputs (:mod:`idcontrol.control.hankel`)
instead of an identified model.  At step ``t`` the controller knows the window of the
last ``T_ini`` inputs and outputs (``u_ini``, ``y_ini``, kept by an
:class:`~idcontrol.window.IOWindow`) and plans the future ``w = (u_0..u_{N-1}, y_1..y_N)``
(``u_0`` is the input applied now, ``y_k`` the output ``k`` steps ahead).

* **DeePC** (Coulson, Lygeros & Dörfler 2019) chooses the combination ``g`` of recorded
  windows whose past matches the window and whose future is the plan::

      min  (w - r)' W (w - r) + lambda_g ||g||^2 + lambda_y ||sigma||^2 + lambda_proj ||(I - Pi) g||^2
      s.t. U_p g = u_ini,  Y_p g = y_ini + sigma,  [U_f; Y_f] g = w,  input bounds (hard), output bounds (soft)

  ``lambda_g`` (``norm_g="l2"``: ``||g||^2``; ``"l1"``: ``||g||_1``) and the projection
  regulariser ``lambda_proj`` on ``(I - Pi) g`` (``Pi`` the projector onto the row space of
  ``[U_p; Y_p; U_f]``; Dörfler, Coulson & Markovsky 2022) make it robust to noise;
  ``sigma`` (weight ``lambda_y``; ``inf`` for ``sigma = 0``) lets the past fit noisy data.
* **SPC** (Favoreel, De Moor & Van Overschee 1999) predicts with the least-squares
  multi-step predictor ``y_f = Y_f [U_p; Y_p; U_f]^+ [u_ini; y_ini; u]`` from the same
  matrices: DeePC's limit ``lambda_y = lambda_proj = inf``.

**The cost.** The task's weights on the outputs (with full-state data the outputs are the
states and the task's state weights are output weights): ``W`` puts ``R`` on every
``u_k``, ``Q`` on ``y_1..y_{N-1}`` and the terminal weight on the end of the plan --
``task.P`` on ``y_N`` when the task gives one, else the Riccati cost-to-go of the
one-step predictor's state-space form on its state at the end of the plan (the last
``T_ini`` inputs and outputs of the plan), as the linear MPC's Riccati terminal cost.
The targets ``r`` are the steady states of the data: the steady state ``(y_s, u_s)`` of
the one-step predictor (:meth:`~idcontrol.control.hankel.HankelData.one_step`, an ARX
model of order ``T_ini`` fitted on the same data) with the tracked outputs on the
reference, at every point of the preview of a tracking task (``task.reference``), as the
MPC does with its model; with ``Task(input_reference="fixed")`` the targets are the
reference itself and ``task.u_ref``.  Output bounds are soft (the exact penalty
``slack_l1 s + slack_l2 s^2`` of the linear MPC), input bounds hard.

**The QP** (:mod:`idcontrol.control.deepc_qp`). With ``norm_g="l2"``, ``g`` is
eliminated exactly and the QP is in the inputs and the few directions of ``g`` that move
the bounded outputs, built once: each step computes two matrix-vector products and
solves, with DAQP (``qp_solver="auto"`` up to
:data:`~idcontrol.control.linear_mpc.DAQP_MAX_VARIABLES` variables; the output bounds are
DAQP soft constraints) or OSQP.  With ``norm_g="l1"`` the QP is in ``g`` (OSQP).

**Warm-up.** The first ``T_ini`` steps after :meth:`~idcontrol.control.base.Controller.reset`
have no full window: the controller solves with the window padded -- the missing inputs
are the steady input ``u_s``, the missing outputs repeat the first measurement (the
plant taken to have rested there).  ``warming_up`` says when.

**Fallback.** A failed solve is recorded and, as every controller does
(:meth:`~idcontrol.control.base.Controller.act`), the controller applies the shifted
previous plan while it lasts, then the saturated LQR of the one-step predictor's
state-space form on the window ``z = (u_ini, y_ini)``:
``u = u_s - K (z - z_s)``, clipped to the input bounds; the steady input ``u_s`` where
even that is not finite.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from ..errors import (
    ControllerWarning,
    IncompatibleError,
    OptionError,
    check_choice,
    check_int,
)
from ..models.steady import steady_state
from ..window import IOWindow
from ._osqp import OSQPLoop, osqp_settings
from .base import Controller, Plan, Shift, soft_bounded
from .daqp_qp import DAQPLoop, active_set, daqp_settings
from .deepc_qp import SparseDeePC, future_index, reduce_deepc
from .deepc_tuning import tune
from .hankel import HankelData, check_task_outputs, hankel_data
from .linear_mpc import DAQP_MAX_VARIABLES, LinearMPCOptions
from .qp_sparse import SLACK_SCALE
from .riccati import riccati
from .target import Target
from .tracking import AffineModel, SteadyStates

__all__ = ["DeePC", "SPC", "DeePCOptions", "SPCOptions", "DirectOptions", "NORMS"]

#: values of the option ``norm_g``
NORMS = ("l2", "l1")


@dataclass(frozen=True)
class DirectOptions(LinearMPCOptions):
    """What both direct controllers take: the QP settings of :class:`~idcontrol.control.linear_mpc.LinearMPCOptions`
    (``qp_solver``, ``slack_l1``/``slack_l2`` of the soft output bounds, the OSQP and DAQP settings), plus:

    OSQP's settings differ from the linear MPC's where the reduced QP needs it (its
    Hessian's condition number is the data's, 1e5-1e6 on the cart): tolerances ``1e-6``
    and ``osqp_settings={"polish_refine_iter": 10}`` (10 refinement steps of the polished
    KKT solve, OSQP's default 3).  Measured on 40 closed-loop steps on the cart with an
    output bound active, against the exact problem (``tests/test_deepc.py``): at ``1e-4``
    the polished answer was up to 5 % of the input range off; at ``1e-6`` with 3
    refinement steps up to 1.3 % under some BLAS kernels; with 10, within 1e-4 under
    Haswell, SandyBridge and Prescott.  DAQP, the default up to ``DAQP_MAX_VARIABLES``
    variables, has no tolerances to set.  OSQP's own duality-gap check and step-size tolerance
    stay on (``check_dualgap=True``, ``adaptive_rho_tolerance=5``; the linear MPC turns them off
    for speed): the l1 problem in ``g`` needs them for its objective to 1e-6
    (``tests/test_deepc.py``).

    Attributes
    ----------
    T_ini : int
        Past window, samples (>= the lag of the system: 1 for noise-free full-state data;
        a longer window averages the noise of the initial outputs).
    horizon : int or None
        Prediction horizon ``N``, steps; None: the task's.
    order : int or None
        Upper bound ``n`` on the system's order, for the persistency-of-excitation check
        of order ``T_ini + N + n`` (:func:`~idcontrol.control.hankel.hankel_data`); None: what
        the data show, else the number of outputs (full-state data) or ``T_ini`` times it.
    """

    eps_abs: float = 1e-6
    eps_rel: float = 1e-6
    check_dualgap: bool = True
    adaptive_rho_tolerance: float = 5.0
    osqp_settings: dict = field(default_factory=lambda: {"polish_refine_iter": 10})
    T_ini: int = 3
    horizon: int | None = None
    order: int | None = None

    def _validate(self, where: str) -> None:
        super()._validate(where)
        check_int(where, "T_ini", self.T_ini, 1)
        if self.horizon is not None:
            check_int(where, "horizon", self.horizon, 1)
        if self.order is not None:
            check_int(where, "order", self.order, 0)


def _check_lambda(where, name, value, *, allow_inf, allow_validate, positive=False):
    if allow_validate and value == "validate":
        return
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_)) \
        and not math.isnan(value) and (value > 0 if positive else value >= 0) and (allow_inf or math.isfinite(value))
    if not ok:
        what = "> 0" if positive else ">= 0"
        extra = (", inf" if allow_inf else "") + (" or 'validate'" if allow_validate else "")
        raise OptionError(f"{where}: {name}: expected a number {what}{extra}, received {value!r}")


@dataclass(frozen=True)
class DeePCOptions(DirectOptions):
    """Options of ``"deepc"``: those of :class:`DirectOptions`, plus the regularisation.

    The defaults (``T_ini = 3``, ``lambda_g = 1e-3``, ``lambda_y = 1e5``,
    ``lambda_proj = 1e3``) were chosen on ``pendulum_tracking`` at a horizon of 30, from
    1000 closed-loop-excited samples at measurement noise 0.01 of the state scales
    (measured with ``python examples/deepc_pendulum.py --seeds 5 --horizons 30
    --controllers deepc [--options ...]``): with them the pole stays up in 5 of 5 seeds
    (and in 20 of 20 with ``--seeds 20``, at a median cost ratio of 1.018 to MPC on the
    true model with the same horizon); with ``lambda_proj=0``, ``lambda_proj=100`` or
    ``lambda_y=1000`` it falls in 5 of 5; with ``lambda_proj=10000`` (closer to SPC) it
    stays up at cost ratios 1.06-1.46.  The weights are not scale-free (``g`` scales with
    the data): on another plant, validate them (:func:`~idcontrol.control.deepc_tuning.tune`).

    Attributes
    ----------
    lambda_g : float or "validate"
        Weight of the regulariser of ``g`` (>= 0).  ``"validate"``: chosen by
        :func:`~idcontrol.control.deepc_tuning.tune` on held-out data (recorded in
        ``ctrl.tuning``).
    norm_g : {"l2", "l1"}
        ``lambda_g ||g||_2^2`` (the QP in the inputs, ``g`` eliminated) or
        ``lambda_g ||g||_1`` (the QP in ``g``, OSQP).
    lambda_y : float or "validate"
        Weight of ``||sigma||^2``, the slack on the initial outputs (> 0); ``inf``: ``sigma = 0``.
    lambda_proj : float
        Weight of ``||(I - Pi) g||^2`` (>= 0; ``inf``: ``g`` in the row space of
        ``[U_p; Y_p; U_f]``, which with ``lambda_y = inf`` is SPC).
    """

    lambda_g: float | str = 1e-3
    norm_g: str = "l2"
    lambda_y: float | str = 1e5
    lambda_proj: float = 1e3

    def _validate(self, where: str) -> None:
        super()._validate(where)
        check_choice(where, "norm_g", self.norm_g, NORMS)
        _check_lambda(where, "lambda_g", self.lambda_g, allow_inf=False, allow_validate=True)
        _check_lambda(where, "lambda_y", self.lambda_y, allow_inf=True, allow_validate=True, positive=True)
        _check_lambda(where, "lambda_proj", self.lambda_proj, allow_inf=True, allow_validate=False)
        if self.norm_g == "l1":
            if self.qp_solver == "daqp":
                raise OptionError(f"{where}: qp_solver='daqp' solves the QP in the inputs of norm_g='l2'; "
                                  f"norm_g='l1' keeps g and needs qp_solver='osqp' (or 'auto')")
            if math.isinf(self.lambda_proj):
                raise OptionError(f"{where}: lambda_proj=inf (g in the row space of [U_p; Y_p; U_f]) needs "
                                  f"norm_g='l2'")


@dataclass(frozen=True)
class SPCOptions(DirectOptions):
    """Options of ``"spc"``: those of :class:`DirectOptions` (SPC has no regularisation)."""


class _FixedTargets:
    """The targets of ``Task(input_reference="fixed")`` along a reference: the reference itself and ``u_ref``."""

    def __init__(self, task):
        self.u_ref = np.asarray(task.u_ref, dtype=float)

    def __call__(self, refs):
        refs = np.atleast_2d(np.asarray(refs, dtype=float))
        return refs.copy(), np.tile(self.u_ref, (refs.shape[0], 1))


class DeePC(Controller):
    """DeePC built from data; see the module docstring.

    Attributes
    ----------
    data : HankelData
        The checked Hankel matrices (also ``model``: what a result records).
    reduced : Reduced or None
        The QP in the inputs (``norm_g="l2"``).
    qp_solver : {"daqp", "osqp"}
    regularisation : dict
        ``lambda_g``, ``lambda_y``, ``lambda_proj`` in use (after tuning).
    tuning : Tuning or None
        The validation that chose them (option value ``"validate"``).
    warming_up : bool
        The window is still padded (fewer than ``T_ini`` inputs applied since reset).
    """

    name = "deepc"
    Options: ClassVar[type] = DeePCOptions
    #: built from data, not from a model (make_controller checks it)
    direct: ClassVar[bool] = True
    # a step is matrix-vector products of finite data with the checked window
    _quiet_solve = False
    tuning = None

    # --- construction: data instead of a model -------------------------------------------------
    def _check_model(self, data, task) -> HankelData:
        opts = self.options
        N = task.horizon if opts.horizon is None else opts.horizon
        hankel = hankel_data(data, opts.T_ini, N, order=opts.order, where=self._where)
        check_task_outputs(hankel, task, self._where)
        self.regularisation = self._regularisation(data, task, hankel)
        return hankel, task

    def _regularisation(self, data, task, hankel) -> dict:
        o = self.options
        lam = {"lambda_g": o.lambda_g, "lambda_y": o.lambda_y, "lambda_proj": o.lambda_proj}
        if "validate" in (o.lambda_g, o.lambda_y):
            self.tuning = tune(data, task, T_ini=o.T_ini, horizon=hankel.N, lambda_proj=o.lambda_proj,
                               norm_g=o.norm_g,
                               lambda_g=None if o.lambda_g == "validate" else o.lambda_g,
                               lambda_y=None if o.lambda_y == "validate" else o.lambda_y,
                               order=o.order)
            lam["lambda_g"], lam["lambda_y"] = self.tuning.lambda_g, self.tuning.lambda_y
        return {k: float(v) for k, v in lam.items()}

    @property
    def data(self) -> HankelData:
        return self.model

    def _accept_model(self, model):
        """A direct controller has no model to replace: :meth:`update_model` returns False."""
        return None

    @property
    def norm_g(self) -> str:
        return self.options.norm_g

    @property
    def warming_up(self) -> bool:
        return not self._window.full

    # --- the target: the steady state of the data's one-step predictor --------------------------
    def _compute_target(self, model, task, *, previous=None, warn: bool = False) -> Target:
        """The target of the data's one-step predictor: its steady state ``(y_s, u_s)``, the window ``z_s``
        that holds it, and the Riccati solution of the predictor's state-space form (the backup law)."""
        y_s, u_s, z_s, res, A_z, B_z, backup, along = self._target_for(
            model, task, warn=warn, previous=None if previous is None else previous.riccati)
        return Target(model, task, lifted=False, x_s=y_s, u_s=u_s, z_s=z_s, residual=res, A_s=A_z, B_s=B_z,
                      riccati=backup, along=along, tracking="model", where=self._where)

    def _target_for(self, model, task, *, warn: bool = False, previous=None):
        one = model.one_step
        m, p, Ti = model.n_u, model.n_y, model.T_ini
        A_st, B_st = one.static_gains()
        if getattr(task, "input_reference", "steady") == "fixed":
            y_s, u_s, res = np.array(task.x_ref, dtype=float), np.array(task.u_ref, dtype=float), 0.0
            along = None if task.reference is None else _FixedTargets(task)
        else:
            static = AffineModel(A_st, B_st, np.zeros(p), np.zeros(m), np.zeros(p))
            y_s, u_s, res = steady_state(static, task.x_ref, task.u_ref, selector=task.tracked)
            y_s, u_s = np.asarray(y_s, dtype=float), np.asarray(u_s, dtype=float)
            along = None if task.reference is None else SteadyStates(static, task, linear=True, where=self._where)
            if warn and (np.any(u_s < task.u_min - 1e-9) or np.any(u_s > task.u_max + 1e-9)):
                warnings.warn(f"{self._where}: the data's steady state needs u_s = {u_s.tolist()} to hold the "
                              f"reference, outside the input bounds [{task.u_min.tolist()}, {task.u_max.tolist()}]",
                              ControllerWarning, stacklevel=5)
        if not (np.all(np.isfinite(y_s)) and np.all(np.isfinite(u_s))):
            raise IncompatibleError(f"{self._where}: the data's one-step predictor has no finite steady state near "
                                    f"x_ref = {task.x_ref.tolist()}")
        A_z, B_z, C_z = one.state_space()
        z_s = np.concatenate([np.tile(u_s, Ti), np.tile(y_s, Ti)])
        if previous is not None and task.Q is self.task.Q and task.R is self.task.R:
            backup = previous       # a new reference: the same Riccati equation
        else:
            backup = riccati(A_z, B_z, C_z.T @ task.Q @ C_z, task.R, where=self._where)
        return y_s, u_s, z_s, float(res), A_z, B_z, backup, along

    # --- the QP, built once -------------------------------------------------------------------
    def _lambdas(self):
        r = self.regularisation
        return r["lambda_g"], r["lambda_y"], r["lambda_proj"]

    def output_weight(self) -> np.ndarray:
        """``W`` (N (m + p), N (m + p)): the weight of the future ``w = (u_0..u_{N-1}, y_1..y_N)`` about its targets."""
        d, task = self.data, self.task
        N, m, p, Ti = d.N, d.n_u, d.n_y, d.T_ini
        iu, iy = future_index(N, m, p)
        W = np.zeros((N * (m + p), N * (m + p)))
        for k in range(N):
            W[np.ix_(iu(k), iu(k))] += task.R
        for k in range(1, N):
            W[np.ix_(iy(k), iy(k))] += task.Q
        if task.P is not None:
            W[np.ix_(iy(N), iy(N))] += task.P
        elif N >= Ti:
            # the cost-to-go of the predictor's state z_N = (u_{N-T_ini}..u_{N-1}, y_{N-T_ini+1}..y_N)
            iz = np.concatenate([iu(k) for k in range(N - Ti, N)] + [iy(k) for k in range(N - Ti + 1, N + 1)])
            W[np.ix_(iz, iz)] += self.target.riccati.P
        else:
            W[np.ix_(iy(N), iy(N))] += task.Q
        return 0.5 * (W + W.T)

    def _setup(self) -> None:
        d, task, opts = self.data, self.task, self.options
        N, m, p = d.N, d.n_u, d.n_y
        self._N = N
        self._window = IOWindow(m, p, d.T_ini)
        self._bidx = bidx = soft_bounded(task)
        self._W = W = self.output_weight()
        lam_g, lam_y, lam_proj = self._lambdas()
        import osqp
        self._errors = Controller._solver_errors(self) + (osqp.OSQPException,)
        self._y_lo = np.tile(task.x_min[bidx], N)
        self._y_hi = np.tile(task.x_max[bidx], N)
        if self.norm_g == "l1":
            self.qp_solver, self.reduced = "osqp", None
            self._sparse = SparseDeePC(d, W, bidx, lam_g, lam_y, lam_proj, task, opts.slack_l1, opts.slack_l2)
            self._setup_osqp(self._sparse.P, self._sparse.q, self._sparse.A, self._sparse.l, self._sparse.u)
            self._targets()
            return
        self.reduced = red = reduce_deepc(d, W, bidx, lam_g, lam_y, lam_proj, where=self._where)
        n_v, n_s = red.n_v, red.G.shape[0]
        choice = opts.qp_solver if opts.qp_solver != "auto" else ("daqp" if n_v <= DAQP_MAX_VARIABLES else "osqp")
        self.qp_solver = choice
        # simple bounds of v: the inputs, then the free a coordinates
        self._v_lo = np.concatenate([np.tile(task.u_min, N), np.full(red.n_a, -np.inf)])
        self._v_hi = np.concatenate([np.tile(task.u_max, N), np.full(red.n_a, np.inf)])
        self._targets()
        if choice == "daqp":
            rows = np.arange(n_v, n_v + n_s)
            rho = np.full(n_s, 0.5 / opts.slack_l2) if opts.slack_l2 > 0 else np.full(n_s, 1e12)
            bl, bu = self._daqp_bounds(np.zeros(red.G_p.shape[1]))
            self._dloop = DAQPLoop(red.H, red.G, np.zeros(n_v), bl, bu, daqp_settings(opts.daqp_settings, self._where),
                                   soft=(rows, rho, np.full(n_s, opts.slack_l1)))
            self.solver = self._dloop.model
            self._dcold = np.zeros(n_v + n_s, dtype=np.int32)
            blocks = [(0, N, m), (n_v, N, len(bidx))]
            self._shift = Shift((blocks, n_v + n_s))
            self._daqp_previous = opts.daqp_warm_start == "previous"
            return
        self._setup_osqp_reduced()

    def _setup_osqp(self, P, q, A, l, u) -> None:
        import osqp
        opts = self.options
        self.solver = osqp.OSQP()
        self.solver.setup(P, q, A, l, u, **osqp_settings(opts, self._where))
        self._loop = OSQPLoop(self.solver)
        if opts.polishing and opts.refine > 0:
            tight = (opts.eps_abs * opts.refine, opts.eps_rel * opts.refine)
            self._loop.set_refine((opts.eps_abs, opts.eps_rel), tight, opts.refine_max_iter)

    def _setup_osqp_reduced(self) -> None:
        """The reduced QP for OSQP: variables ``(v, s / SLACK_SCALE)``, the soft rows with explicit slacks.

        The slack columns are scaled as the linear MPC's (:data:`~idcontrol.control.qp_sparse.SLACK_SCALE`):
        with the exact penalty's ``slack_l1`` unscaled in ``q``, OSQP's relative dual tolerance
        grows with it, and its polished answer was 4.6 % of the input range off the exact one
        (one of 40 steps on the cart, another BLAS kernel); scaled, 2e-6.
        """
        import scipy.sparse as sp
        red, opts = self.reduced, self.options
        n_v, n_s = red.n_v, red.G.shape[0]
        sc = SLACK_SCALE
        P = sp.block_diag([sp.csc_matrix(red.H), 2.0 * opts.slack_l2 * sc ** 2 * sp.identity(n_s)], format="csc")
        q = np.concatenate([np.zeros(n_v), np.full(n_s, opts.slack_l1 * sc)])
        I_v = sp.identity(n_v, format="csc")
        I_s = sc * sp.identity(n_s, format="csc")
        G = sp.csc_matrix(red.G)
        A = sp.vstack([sp.hstack([I_v, sp.csc_matrix((n_v, n_s))]), sp.hstack([G, -I_s]), sp.hstack([G, I_s]),
                       sp.hstack([sp.csc_matrix((n_s, n_v)), I_s])], format="csc")
        l, u = self._osqp_bounds(np.zeros(red.G_p.shape[1]))
        self._setup_osqp(sp.triu(P, format="csc"), q, A, l, u)

    def _osqp_bounds(self, p_vec):
        n_s = self.reduced.G.shape[0]
        shift = self.reduced.G_p @ p_vec
        l = np.concatenate([self._v_lo, np.full(n_s, -np.inf), self._y_lo - shift, np.zeros(n_s)])
        u = np.concatenate([self._v_hi, self._y_hi - shift, np.full(n_s, np.inf), np.full(n_s, np.inf)])
        return l, u

    def _daqp_bounds(self, p_vec):
        shift = self.reduced.G_p @ p_vec
        return (np.concatenate([self._v_lo, self._y_lo - shift]), np.concatenate([self._v_hi, self._y_hi - shift]))

    def _targets(self) -> None:
        """The target vector ``r`` of a regulation task (constant): ``u_s`` on every input, ``y_s`` on every output."""
        N = self._N
        self._r0 = np.concatenate([np.tile(self.u_s, N), np.tile(self.x_s, N)])

    def _write(self) -> None:
        """A new target: the constant target vector; the matrices only when the weight changed."""
        if np.array_equal(self.output_weight(), self._W):
            self._targets()
        else:
            self._setup()

    def _reset(self) -> None:
        self._window.reset()

    def _solver_errors(self):
        return self._errors

    # --- every step ---------------------------------------------------------------------------
    def act(self, y) -> np.ndarray:
        """The input to apply at the measured output ``y`` (n_y,); the window keeps ``y`` and the input."""
        y = self._check_state(y)
        self._window.push_output(y)
        u = super().act(y)
        self._window.push_input(u)
        return u

    def _window_vector(self) -> np.ndarray:
        u_ini, y_ini = self._window.past(self.u_s)
        return np.concatenate([u_ini.ravel(), y_ini.ravel()])

    def _target_vector(self) -> np.ndarray:
        pre = self._preview(self._N)
        if pre is None:
            return self._r0
        _, X, U = pre
        return np.concatenate([U[:self._N].ravel(), X[1:].ravel()])

    def targets(self, k: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(U_t (N, m), Y_t (N, p))``: the targets of the plan made at step ``k`` (default: the next ``act``'s) --
        inputs ``u_0..u_{N-1}`` and outputs ``y_1..y_N`` -- the steady states of the data along the reference."""
        N, m = self._N, self.data.n_u
        k_now = self._k
        try:
            self._k = k_now if k is None else int(k)
            r = self._target_vector()
        finally:
            self._k = k_now
        return r[:N * m].reshape(N, m).copy(), r[N * m:].reshape(N, self.data.n_y).copy()

    def _solve(self, y: np.ndarray) -> Plan:
        N, m, p = self._N, self.data.n_u, self.data.n_y
        p_vec = self._window_vector()
        r = self._target_vector()
        self._last_step = (p_vec, r)
        if self.norm_g == "l1":
            return self._solve_sparse(y, p_vec, r)
        red = self.reduced
        f = red.F_p @ p_vec
        f += red.F_r @ r
        if self.qp_solver == "daqp":
            bl, bu = self._daqp_bounds(p_vec)
            warm = self._warm_start()
            if warm is None:
                sense = self._dcold
            else:
                (_, lam), steps = warm
                sense = None if steps == 1 and self._daqp_previous else active_set(lam)[self._shift.index(steps)[0]]
            v, lam, success, status, iters, t_solver = self._dloop.solve(f, bl, bu, sense)
            warm_vecs = (v, lam)
        else:
            n_s = red.G.shape[0]
            l, u = self._osqp_bounds(p_vec)
            self._loop.update(q=np.concatenate([f, np.full(n_s, self.options.slack_l1 * SLACK_SCALE)]), l=l, u=u)
            x, yd, success, status, iters, t_solver = self._loop.solve()
            v, warm_vecs = x[:red.n_v], (x, yd)
        self._last_solution = v
        Y = red.Y_v @ v + red.Y_p @ p_vec + red.Y_r @ r
        return Plan(u=v[:N * m].reshape(N, m), x=np.vstack([y, Y.reshape(N, p)]), status=status, success=success,
                    iterations=iters, solver_time=t_solver, warm=warm_vecs)

    def _solve_sparse(self, y, p_vec, r) -> Plan:
        N, m, p = self._N, self.data.n_u, self.data.n_y
        q, l, u = self._sparse.vectors(p_vec, r)
        self._loop.update(q=q, l=l, u=u)
        x, yd, success, status, iters, t_solver = self._loop.solve()
        self._last_solution = x
        iw = self._sparse.index["w"]
        w = x[iw:iw + N * (m + p)]
        return Plan(u=w[:N * m].reshape(N, m), x=np.vstack([y, w[N * m:].reshape(N, p)]), status=status,
                    success=success, iterations=iters, solver_time=t_solver, warm=(x, yd))

    def last_problem(self):
        """``(p, r)`` of the last solve: the window ``p = (u_ini, y_ini)`` flattened and the target vector ``r``."""
        return getattr(self, "_last_step", None)

    def last_g(self) -> np.ndarray | None:
        """``g`` (n_col,) of the last solve: the combination of recorded windows the plan is made of."""
        x = getattr(self, "_last_solution", None)
        if x is None:
            return None
        if self.reduced is None:
            ig = self._sparse.index["g"]
            return x[ig:ig + self.data.n_col].copy()
        p_vec, r = self._last_step
        red = self.reduced
        return red.g_v @ x + red.g_p @ p_vec + red.g_r @ r

    # --- the backup law ----------------------------------------------------------------------------
    def _lqr_input(self, y: np.ndarray) -> np.ndarray:
        """The LQR of the one-step predictor's state-space form on the window, about the current target."""
        z = self._window_vector()
        pre = self._preview(0)
        if pre is None:
            return self.u_s - self.target.riccati.K @ (z - self.z_s)
        _, X, U = pre
        Ti = self.data.T_ini
        z_t = np.concatenate([np.tile(U[0], Ti), np.tile(X[0], Ti)])
        return U[0] - self.target.riccati.K @ (z - z_t)

    def __repr__(self) -> str:
        d = self.data
        return (f"<{type(self).__name__} {self.name!r} T_ini={d.T_ini} N={d.N} n_col={d.n_col} "
                f"task={self.task.name!r}>")


class SPC(DeePC):
    """SPC built from data: the least-squares multi-step predictor of the same Hankel matrices.

    The QP is DeePC's with ``lambda_y = lambda_proj = inf`` (``g`` eliminated, the QP in
    the inputs alone: the bounded outputs follow from the predictor).  ``predictor()``
    gives the predictor matrices.
    """

    name = "spc"
    Options: ClassVar[type] = SPCOptions

    def _regularisation(self, data, task, hankel) -> dict:
        return {"lambda_g": 0.0, "lambda_y": math.inf, "lambda_proj": math.inf}

    @property
    def norm_g(self) -> str:
        return "l2"

    def predictor(self) -> tuple[np.ndarray, np.ndarray]:
        """``(Phi_p (N p, T_ini (m + p)), Phi_u (N p, N m))``: ``y_f = Phi_p [u_ini; y_ini] + Phi_u u_f``."""
        red = self.reduced
        return red.Y_p.copy(), red.Y_v[:, :red.n_u].copy()

