"""The Model interface every identification method returns.

A controller only ever sees this interface, so any model can be put under any
controller that applies to it:

* ``predict(x, u)`` -- discrete-time next state, batched over leading axes;
* ``simulate(x0, u_seq)`` -- free run, row 0 = ``x0`` (repeated ``predict``);
* ``linearize(x_eq, u_eq)`` -- discrete ``(A, B)`` (exact CasADi Jacobians of the
  one-step map where the model has one, else central differences);
* ``casadi_step()`` -- ``casadi.Function("f", [x, u], [x_next])``, what NMPC calls;
* ``equations()`` -- a readable summary; ``fit_time`` -- seconds spent fitting;
* ``output(x)`` -- the measured outputs ``y = C x`` (``casadi_output()`` the same in
  CasADi), with ``n_y``, ``output_names`` and ``output_matrix`` ``C``: the identity for
  a full-state model (``y = x``), a selector or an identified ``C`` for a model of
  outputs (delay coordinates, reconstructed states, N4SID).
* ``residual_covariance`` -- the covariance (n_x, n_x) of the one-step error, from the
  residuals on the training data (set by :func:`~idcontrol.models.identify`;
  :mod:`idcontrol.models.uncertainty` propagates it along a plan).

Models that are linear in a lifted space (DMDc, EDMDc) are :class:`LiftedLinearModel`
and also expose ``A, B, C`` of ``z_{k+1} = A z_k + B u_k, x_k = C z_k`` and the lifting
``z = lift(x)`` (numpy and CasADi), so linear MPC can run in the lifted space.
"""

from __future__ import annotations

import abc
import dataclasses
import functools
from typing import Any

import numpy as np

from ..data import as_trajectories, require_informative, stack_transitions
from ..errors import DataError, ModelError, ShapeError, as_array, check_covariance, check_options
from .steady import steady_state
from .uncertainty import check_inflation, residual_covariances


class Model(abc.ABC):
    """Base class of identified (and true) models.

    Subclasses set ``name``, ``dt``, ``n_x``, ``n_u`` (and optionally ``state_names``,
    ``input_names``, ``fit_time``, ``info``) and implement ``_predict`` (batched numpy)
    and ``_casadi_expr`` (the one-step map on CasADi symbols).
    """

    name: str = "model"
    #: True when ``predict`` is affine in (x, u): linear MPC then needs no linearisation.
    is_linear: bool = False
    #: the layout of the state of a model on delay coordinates of (u, y), with the window that
    #: turns recent measurements into its state (:class:`~idcontrol.models.delays.DelayCoordinates`);
    #: None for a model of a physical or latent state
    delays = None

    def __init__(self, *, dt: float, n_x: int, n_u: int, state_names=None, input_names=None,
                 fit_time: float = 0.0, info: dict[str, Any] | None = None):
        self.dt = float(dt)
        self.n_x = int(n_x)
        self.n_u = int(n_u)
        self.state_names = tuple(state_names) if state_names is not None else tuple(f"x{i}" for i in range(n_x))
        self.input_names = tuple(input_names) if input_names is not None else tuple(f"u{i}" for i in range(n_u))
        self.fit_time = float(fit_time)
        self.info = dict(info or {})
        self._casadi_fn = None

    # --- to implement ---------------------------------------------------------------------
    @abc.abstractmethod
    def _predict(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Next state for x (N, n_x), u (N, n_u) -> (N, n_x)."""

    @abc.abstractmethod
    def _casadi_expr(self, x, u):
        """The one-step map as a CasADi expression of symbols x (n_x,), u (n_u,)."""

    def equations(self) -> str:
        """A readable description of the model."""
        return f"{type(self).__name__}(n_x={self.n_x}, n_u={self.n_u}, dt={self.dt:g})"

    # --- outputs ---------------------------------------------------------------------------
    @property
    def output_matrix(self) -> np.ndarray:
        """``C`` of ``y = C x``, shape (n_y, n_x): what a measurement of this model's state gives."""
        C = self.__dict__.get("_output_matrix")
        return np.eye(self.n_x) if C is None else C.copy()

    @property
    def output_names(self) -> tuple[str, ...]:
        names = self.__dict__.get("_output_names")
        return tuple(self.state_names) if names is None else names

    @property
    def n_y(self) -> int:
        C = self.__dict__.get("_output_matrix")
        return self.n_x if C is None else C.shape[0]

    def set_output_map(self, C, names=None) -> "Model":
        """Set the output map ``y = C x`` (what an estimator measures and an output task weighs).

        Parameters
        ----------
        C : array-like, shape (n_y, n_x)
        names : sequence of str, optional
            One per output; default ``y0, y1, ...`` (the state names when ``C`` is the identity).

        Returns
        -------
        Model
            ``self``.

        Raises
        ------
        ShapeError
            ``C`` not of shape (n_y, n_x), or a wrong number of names.
        """
        where = f"{self.name}.set_output_map"
        C = as_array(f"{where}: C", C)
        if C.ndim != 2 or C.shape[1] != self.n_x or C.shape[0] < 1:
            raise ShapeError(f"{where}: C: expected an output map of shape (n_y, {self.n_x}) (the model has "
                             f"n_x={self.n_x}), received shape {C.shape}")
        if names is None:
            same = C.shape == (self.n_x, self.n_x) and np.array_equal(C, np.eye(self.n_x))
            names = tuple(self.state_names) if same else tuple(f"y{i}" for i in range(C.shape[0]))
        names = tuple(str(n) for n in names)
        if len(names) != C.shape[0]:
            raise ShapeError(f"{where}: names: expected {C.shape[0]} names (one per output), received {len(names)}")
        C.setflags(write=False)
        self._output_matrix, self._output_names = C, names
        self._output_fn = None
        return self

    def output(self, x) -> np.ndarray:
        """The outputs ``y = C x`` of states ``x`` (..., n_x) -> (..., n_y)."""
        x = as_array("x", x, finite=False)
        if x.shape[-1:] != (self.n_x,):
            raise ShapeError(f"{self.name}.output: x: expected last axis {self.n_x}, received shape {x.shape}")
        return x @ self.output_matrix.T

    def _casadi_output(self, x):
        """The output map as a CasADi expression of the symbol x (n_x,) -> (n_y,)."""
        import casadi as ca
        return ca.mtimes(ca.DM(self.output_matrix), x)

    def casadi_output(self):
        """``casadi.Function("h", [x], [y])`` of the output map (built once)."""
        if self.__dict__.get("_output_fn") is None:
            import casadi as ca
            x = ca.SX.sym("x", self.n_x)
            self._output_fn = ca.Function(f"{self.name}_output", [x], [self._casadi_output(x)], ["x"], ["y"])
        return self._output_fn

    # --- provided -------------------------------------------------------------------------------
    def _check_xu(self, x, u):
        x = as_array("x", x, finite=False)
        u = as_array("u", u, finite=False)
        if x.shape[-1:] != (self.n_x,):
            raise ShapeError(f"{self.name}.predict: x: expected last axis {self.n_x}, received shape {x.shape}")
        if u.shape[-1:] != (self.n_u,):
            raise ShapeError(f"{self.name}.predict: u: expected last axis {self.n_u}, received shape {u.shape}")
        return x, u

    def predict(self, x, u) -> np.ndarray:
        """Discrete-time next state.

        Parameters
        ----------
        x : array-like, shape (..., n_x)
        u : array-like, shape (..., n_u)
            Leading axes broadcast against each other.

        Returns
        -------
        ndarray, shape (..., n_x)
        """
        x, u = self._check_xu(x, u)
        lead = np.broadcast_shapes(x.shape[:-1], u.shape[:-1])
        xb = np.broadcast_to(x, lead + (self.n_x,)).reshape(-1, self.n_x)
        ub = np.broadcast_to(u, lead + (self.n_u,)).reshape(-1, self.n_u)
        with np.errstate(all="ignore"):
            out = np.asarray(self._predict(xb, ub), dtype=float)
        return out.reshape(lead + (self.n_x,))

    def simulate(self, x0, u_seq) -> np.ndarray:
        """Free-run simulation under zero-order-hold inputs.

        Parameters
        ----------
        x0 : array-like, shape (n_x,)
        u_seq : array-like, shape (n_steps, n_u)

        Returns
        -------
        ndarray, shape (n_steps + 1, n_x)
            Row 0 is ``x0``; once a prediction is non-finite the rest stays NaN.
        """
        x0 = as_array("x0", x0, shape=(self.n_x,))
        u_seq = as_array("u_seq", u_seq)
        if u_seq.ndim == 1 and self.n_u == 1:
            u_seq = u_seq[:, None]
        if u_seq.ndim != 2 or u_seq.shape[1] != self.n_u:
            raise ShapeError(f"{self.name}.simulate: u_seq: expected shape (n_steps, {self.n_u}), "
                             f"received shape {u_seq.shape}")
        out = np.full((u_seq.shape[0] + 1, self.n_x), np.nan)
        out[0] = x0
        for k in range(u_seq.shape[0]):
            nxt = self.predict(out[k], u_seq[k])
            if not np.all(np.isfinite(nxt)):
                break
            out[k + 1] = nxt
        return out

    @property
    def residual_covariance(self) -> np.ndarray | None:
        """Covariance of the one-step error, shape (n_x, n_x), or None when unknown.

        :func:`~idcontrol.models.identify` sets it from the model's one-step residuals
        ``x_{k+1} - predict(x_k, u_k)`` on its training data, less the measurement noise they
        carry (:func:`~idcontrol.models.uncertainty.residual_covariances`); a model built by hand
        has None until one is assigned.  An assigned value is checked: a scalar or a
        diagonal is accepted, a matrix must be symmetric positive semidefinite
        (:class:`~idcontrol.errors.DataError` otherwise).
        """
        return self.__dict__.get("_residual_covariance")

    @residual_covariance.setter
    def residual_covariance(self, value) -> None:
        self.__dict__["_residual_covariance"] = None if value is None else \
            _read_only(check_covariance(f"{self.name}.residual_covariance", "value", value, self.n_x))

    @property
    def covariance_inflation(self) -> np.ndarray | None:
        """Per-stage factors on the propagated covariance, shape (H,), or None.

        Measured on held-out folds of the training data by ``identify(..., calibrate=H)``
        (:func:`~idcontrol.models.uncertainty.calibrated_inflation`) for the propagation method
        in ``info["calibration"]["method"]``; :func:`~idcontrol.models.uncertainty.propagate`
        applies them by default with that method.
        """
        return self.__dict__.get("_covariance_inflation")

    @covariance_inflation.setter
    def covariance_inflation(self, value) -> None:
        self.__dict__["_covariance_inflation"] = None if value is None else \
            check_inflation(f"{self.name}.covariance_inflation", value)

    def casadi_step(self):
        """``casadi.Function("f", [x, u], [x_next])`` of the one-step map (built once)."""
        if self._casadi_fn is None:
            import casadi as ca
            x, u = ca.SX.sym("x", self.n_x), ca.SX.sym("u", self.n_u)
            self._casadi_fn = ca.Function(f"{self.name}_step", [x, u], [self._casadi_expr(x, u)],
                                          ["x", "u"], ["x_next"])
        return self._casadi_fn

    def linearize(self, x_eq, u_eq) -> tuple[np.ndarray, np.ndarray]:
        """Discrete-time Jacobians ``(A, B)`` of the one-step map at ``(x_eq, u_eq)``."""
        x_eq = as_array("x_eq", x_eq, shape=(self.n_x,))
        u_eq = as_array("u_eq", u_eq, shape=(self.n_u,))
        A, B = self._jacobians(x_eq, u_eq)
        if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
            raise ModelError(f"{self.name}.linearize: non-finite Jacobian at x_eq={x_eq}, u_eq={u_eq}")
        return A, B

    def _jacobians(self, x_eq, u_eq):
        import casadi as ca
        if not hasattr(self, "_jac_fn"):
            x, u = ca.SX.sym("x", self.n_x), ca.SX.sym("u", self.n_u)
            f = self._casadi_expr(x, u)
            self._jac_fn = ca.Function(f"{self.name}_jacobians", [x, u], [ca.jacobian(f, x), ca.jacobian(f, u)])
        A, B = self._jac_fn(x_eq, u_eq)
        A = np.array(A, dtype=float).reshape(self.n_x, self.n_x)
        return A, np.array(B, dtype=float).reshape(self.n_x, self.n_u)

    def steady_state(self, x_ref, u_ref=None, *, selector=None):
        """Steady state ``(x_s, u_s)`` of the model that realises the reference.

        Solves ``x_s = f(x_s, u_s)`` with ``S x_s = S x_ref`` for the referenced
        components (``selector`` S: boolean mask of the state components to track;
        default all) by Gauss-Newton on the linearisation, closest in the least
        squares sense to ``(x_ref, u_ref)``.  Used for offset-free tracking with
        respect to the model.
        """
        return steady_state(self, x_ref, u_ref, selector=selector)

    def to_statespace(self, x_eq=None, u_eq=None):
        """The model as a discrete python-control ``StateSpace`` (linearised if it is not linear).

        Parameters
        ----------
        x_eq : array-like, shape (n_x,), optional
            Linearisation point of a nonlinear model (default the origin); a linear
            model's matrices are the same everywhere and it is ignored.
        u_eq : array-like, shape (n_u,), optional
            Default zeros.

        Returns
        -------
        control.StateSpace
            ``(A, B, C, 0)`` with ``C`` the model's output map (the identity for a
            full-state model) and ``dt = self.dt``, states, outputs and inputs named
            after the model's.  For a linearised model the system
            is in the deviations ``x - x_eq``, ``u - u_eq``; an affine offset (a linear
            model's ``c``, or ``f(x_eq, u_eq) - x_eq``) has no place in a ``StateSpace``
            and is left out.  :func:`idcontrol.models.as_model` converts it back.
        """
        import control as ct
        A = getattr(self, "A", None)
        if self.is_linear and A is not None and np.shape(A) == (self.n_x, self.n_x):
            A, B = np.array(A, dtype=float), np.array(self.B, dtype=float)
        else:
            x_eq = np.zeros(self.n_x) if x_eq is None else x_eq
            u_eq = np.zeros(self.n_u) if u_eq is None else u_eq
            A, B = self.linearize(x_eq, u_eq)
        return ct.ss(A, B, self.output_matrix, np.zeros((self.n_y, self.n_u)), self.dt,
                     states=list(self.state_names), inputs=list(self.input_names),
                     outputs=list(self.output_names), name=self.name)

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.name!r} n_x={self.n_x} n_u={self.n_u} dt={self.dt:g}>"


class LinearModel(Model):
    """``x_{k+1} = A x_k + B u_k (+ c)``: a discrete linear (affine) model."""

    name = "linear"
    is_linear = True

    def __init__(self, A, B, *, dt: float, c=None, **kwargs):
        A = as_array("A", A, ndim=2)
        n_x = A.shape[0]
        if A.shape != (n_x, n_x):
            raise ShapeError(f"A: expected a square matrix, received shape {A.shape}")
        B = as_array("B", B, ndim=2)
        if B.shape[0] != n_x:
            raise ShapeError(f"B: expected shape ({n_x}, n_u), received shape {B.shape}")
        super().__init__(dt=dt, n_x=n_x, n_u=B.shape[1], **kwargs)
        self.A, self.B = A, B
        self.c = np.zeros(n_x) if c is None else as_array("c", c, shape=(n_x,))

    def _predict(self, x, u):
        return x @ self.A.T + u @ self.B.T + self.c

    def _casadi_expr(self, x, u):
        import casadi as ca
        return ca.mtimes(ca.DM(self.A), x) + ca.mtimes(ca.DM(self.B), u) + ca.DM(self.c)

    def _jacobians(self, x_eq, u_eq):
        return self.A.copy(), self.B.copy()

    def equations(self) -> str:
        with np.printoptions(precision=5, suppress=True):
            return f"x[k+1] = A x[k] + B u[k]\nA =\n{self.A}\nB =\n{self.B}" + \
                (f"\nc = {self.c}" if np.any(self.c) else "")


class LiftedLinearModel(Model):
    """Linear in a lifted space: ``z = lift(x)``, ``z+ = A z + B u``, ``x = C z``.

    ``predict(x, u) = C (A lift(x) + B u)`` (re-lifted every step, so ``simulate`` is
    repeated ``predict``); :meth:`simulate_lifted` runs the linear lifted recursion
    from ``lift(x0)`` alone, which is what a Koopman MPC predicts.

    Subclasses provide ``A (n_z, n_z)``, ``B (n_z, n_u)``, ``C (n_x, n_z)`` and
    ``_lift`` / ``_casadi_lift``.
    """

    is_linear = False

    def __init__(self, A, B, C, **kwargs):
        super().__init__(**kwargs)
        self.A = as_array("A", A, ndim=2)
        self.B = as_array("B", B, ndim=2)
        self.C = as_array("C", C, ndim=2)
        n_z = self.A.shape[0]
        if self.A.shape != (n_z, n_z) or self.B.shape != (n_z, self.n_u) or self.C.shape != (self.n_x, n_z):
            raise ShapeError(f"lifted model: expected A ({n_z},{n_z}), B ({n_z},{self.n_u}), C ({self.n_x},{n_z}); "
                             f"received {self.A.shape}, {self.B.shape}, {self.C.shape}")
        self._lift_fn = None

    @property
    def n_z(self) -> int:
        return self.A.shape[0]

    @property
    def lifted_residual_covariance(self) -> np.ndarray | None:
        """Covariance of the one-step error in the lifted space, shape (n_z, n_z), or None.

        From the residuals ``lift(x_{k+1}) - (A lift(x_k) + B u_k)`` on the training data, less
        the measurement noise they carry (set by :func:`~idcontrol.models.identify`), what the
        lifted linear-Gaussian
        propagation adds each step; checked like :attr:`residual_covariance`.
        """
        return self.__dict__.get("_lifted_residual_covariance")

    @lifted_residual_covariance.setter
    def lifted_residual_covariance(self, value) -> None:
        self.__dict__["_lifted_residual_covariance"] = None if value is None else \
            _read_only(check_covariance(f"{self.name}.lifted_residual_covariance", "value", value, self.n_z))

    @abc.abstractmethod
    def _lift(self, x: np.ndarray) -> np.ndarray:
        """Lifting (N, n_x) -> (N, n_z)."""

    @abc.abstractmethod
    def _casadi_lift(self, x):
        """Lifting as a CasADi expression of x (n_x,) -> (n_z,)."""

    def lift(self, x) -> np.ndarray:
        x = as_array("x", x, finite=False)
        if x.shape[-1:] != (self.n_x,):
            raise ShapeError(f"{self.name}.lift: x: expected last axis {self.n_x}, received shape {x.shape}")
        lead = x.shape[:-1]
        return self._lift(x.reshape(-1, self.n_x)).reshape(lead + (self.n_z,))

    def casadi_lift(self):
        """``casadi.Function("lift", [x], [z])``."""
        if self._lift_fn is None:
            import casadi as ca
            x = ca.SX.sym("x", self.n_x)
            self._lift_fn = ca.Function(f"{self.name}_lift", [x], [self._casadi_lift(x)], ["x"], ["z"])
        return self._lift_fn

    def _predict(self, x, u):
        z = self._lift(x)
        return (z @ self.A.T + u @ self.B.T) @ self.C.T

    def _casadi_expr(self, x, u):
        import casadi as ca
        z = self._casadi_lift(x)
        return ca.mtimes(ca.DM(self.C), ca.mtimes(ca.DM(self.A), z) + ca.mtimes(ca.DM(self.B), u))

    def simulate_lifted(self, x0, u_seq) -> np.ndarray:
        """Linear recursion in the lifted space from ``lift(x0)``; returns states (n_steps+1, n_x)."""
        x0 = as_array("x0", x0, shape=(self.n_x,))
        u_seq = as_array("u_seq", u_seq, ndim=2)
        z = self._lift(x0[None])[0]
        out = [x0]
        for u in u_seq:
            z = self.A @ z + self.B @ u
            out.append(self.C @ z)
        return np.array(out)


def _read_only(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


def attach_residual_covariances(model: Model, data) -> Model:
    """Set ``model``'s one-step error covariances from its residuals on ``data`` (in place).

    Also records the measurement noise estimated in the data as
    ``model.info["measurement_noise_std"]`` (per state).

    The one place every identifier's covariance is computed
    (:func:`~idcontrol.models.uncertainty.residual_covariances`): the state's, and the
    lifted one for a model linear in a lifted space.  Without data (the oracle built from
    ``plant=``) the one-step error is zero by construction.  Returns ``model``.
    """
    if data is None:
        model.residual_covariance = np.zeros((model.n_x, model.n_x))
        model.info["measurement_noise_std"] = [0.0] * model.n_x
        if isinstance(model, LiftedLinearModel):
            model.lifted_residual_covariance = np.zeros((model.n_z, model.n_z))
        return model
    own = getattr(model, "state_noise_covariance", None)
    if callable(own):
        # a latent-state model (N4SID) is not compared with measured states: it estimated its own noise
        W, R_y = own()
        model.residual_covariance = W
        model.info["output_noise_std"] = np.sqrt(np.clip(np.diag(R_y), 0.0, None)).tolist()
        model.info["measurement_noise_std"] = [0.0] * model.n_x
        return model
    cov = residual_covariances(model, data)
    model.residual_covariance = cov.W
    model.info["measurement_noise_std"] = np.sqrt(np.diag(cov.R)).tolist()
    if cov.W_z is not None and isinstance(model, LiftedLinearModel):
        model.lifted_residual_covariance = cov.W_z
    return model


def check_data_for_model(name: str, n_transitions: int, n_params_per_state: int) -> None:
    """Reject a data set with fewer transitions than the regression has unknowns."""
    if n_transitions < n_params_per_state:
        raise DataError(f"identify({name!r}): expected at least {n_params_per_state} usable transitions "
                        f"(one per unknown coefficient of each state equation), received {n_transitions}")


def training_snapshots(where: str, data, keep_clipped: bool):
    """The snapshot pairs of ``data``: ``(trajectories, X, U, Y)`` with ``Y[k]`` the successor of ``X[k]``.

    Checks that the data is informative (raises naming ``where``) and leaves out the
    transitions where the plant reported an active limit unless ``keep_clipped``.
    """
    trajs = as_trajectories(data)
    require_informative(trajs, where)
    X, U, Y = stack_transitions(trajs, keep_clipped=bool(keep_clipped))
    return trajs, X, U, Y


def options_check(cls: type):
    """What a ``fit_<name>.check_options`` is for an identifier whose options are the dataclass ``cls``.

    ``fit.check_options(options)`` checks the keyword options of ``identify(name)`` --
    their names and values -- without data, so a configuration is checked before anything
    runs (:func:`idcontrol.models.check_identifier_options`).
    """
    return functools.partial(options_from, cls)


def options_from(cls: type, options: dict[str, Any]):
    """Build an identifier's frozen options dataclass from keyword ``options``.

    An unknown key raises :class:`~idcontrol.errors.OptionError` as
    ``"identify('dmdc') got unknown option(s) 'svd_rnk'; valid options: ..."`` (the
    caller's name is the class's ``where``); the values are validated by the class's
    ``__post_init__``.
    """
    check_options(cls.where, options, [f.name for f in dataclasses.fields(cls)])
    return cls(**options)
