"""Model structures with a parameter vector: ``x_{k+1} = f(x_k, u_k; theta)``.

Online learning changes a model's coefficients, not its structure.  A
:class:`ModelFamily` is the structure (DMDc's ``[A B]``, SINDYc's coefficient matrix
over a fixed library, or a fixed model with no parameters); a :class:`ParametricModel`
is one member of it, a :class:`~idcontrol.models.base.Model` like any other.  The
family builds its CasADi functions once with ``theta`` as an *input*, so that

* a nonlinear MPC can take ``theta`` as a solver parameter (the NLP is built once and a
  refit only changes the parameter values passed to the same solver object), and
* the Jacobians that a controller's steady-state target and terminal cost need are
  evaluated by the same prebuilt function for every new ``theta`` (no new CasADi
  function per refit).

It lives with the models (not in :mod:`idcontrol.learning`) because the controllers
build on it: :class:`~idcontrol.control.nonlinear_mpc.NonlinearMPC` assembles its NLP
on a family's ``f(x, u; theta)``.  :mod:`idcontrol.learning` re-exports its names.

Parameter vectors are row-major: ``theta = vec_rows([A B])`` for the linear family,
``theta = vec_rows(Xi)`` (``Xi`` of shape ``(n_x, n_features)``) for SINDYc.
"""

from __future__ import annotations

import abc

import numpy as np

from ..errors import IncompatibleError, ShapeError, as_array
from .base import Model
from .sindy_library import features_casadi, features_numpy
from .sindyc import SINDyCModel

__all__ = ["ModelFamily", "LinearFamily", "SINDyCFamily", "FixedFamily", "ParametricModel", "family_of",
           "as_parametric"]


class ModelFamily(abc.ABC):
    """A model structure ``x+ = f(x, u; theta)`` with ``n_theta`` parameters.

    Subclasses implement :meth:`_numpy_step` and :meth:`_casadi_step` (the same map in
    numpy, batched, and on CasADi symbols) and :meth:`theta_of` (the parameters of a
    fitted model of this structure).
    """

    name = "family"
    is_linear = False

    def __init__(self, *, n_x: int, n_u: int, n_theta: int, dt: float, state_names=None, input_names=None):
        self.n_x, self.n_u, self.n_theta, self.dt = int(n_x), int(n_u), int(n_theta), float(dt)
        self.state_names = tuple(state_names) if state_names is not None else tuple(f"x{i}" for i in range(n_x))
        self.input_names = tuple(input_names) if input_names is not None else tuple(f"u{i}" for i in range(n_u))
        self._fns = None

    # --- to implement ---------------------------------------------------------------------
    @abc.abstractmethod
    def _numpy_step(self, x: np.ndarray, u: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """x (N, n_x), u (N, n_u), theta (n_theta,) -> x_next (N, n_x)."""

    @abc.abstractmethod
    def _casadi_step(self, x, u, theta):
        """The same map on CasADi symbols x (n_x,), u (n_u,), theta (n_theta,)."""

    @abc.abstractmethod
    def theta_of(self, model) -> np.ndarray:
        """Parameter vector (n_theta,) of a fitted model of this structure."""

    def parameter_names(self) -> list[str]:
        """A name per entry of ``theta``."""
        return [f"theta{i}" for i in range(self.n_theta)]

    def same_structure(self, other) -> bool:
        """True when ``other`` is a family with the same map for the same ``theta``."""
        return other is self or (type(other) is type(self) and self._key() == other._key())

    def _key(self):
        return (self.n_x, self.n_u, self.n_theta, self.dt)

    # --- provided ------------------------------------------------------------------------------
    def check_theta(self, theta) -> np.ndarray:
        theta = as_array(f"{self.name}: theta", theta).reshape(-1)
        if theta.shape != (self.n_theta,):
            raise ShapeError(f"{self.name}: theta: expected {self.n_theta} parameters, received {theta.size}")
        return theta

    def functions(self):
        """``(f, jac)``: CasADi Functions ``f(x, u, theta) -> x_next`` and ``jac(x, u, theta) -> (A, B)``.

        Built once per family and shared by every member and controller.
        """
        if self._fns is None:
            import casadi as ca
            x, u = ca.SX.sym("x", self.n_x), ca.SX.sym("u", self.n_u)
            th = ca.SX.sym("theta", self.n_theta)
            fx = self._casadi_step(x, u, th)
            f = ca.Function(f"{self.name}_step", [x, u, th], [fx], ["x", "u", "theta"], ["x_next"])
            jac = ca.Function(f"{self.name}_jac", [x, u, th], [ca.jacobian(fx, x), ca.jacobian(fx, u)],
                              ["x", "u", "theta"], ["A", "B"])
            self._fns = (f, jac)
        return self._fns

    def model(self, theta, **kwargs) -> "ParametricModel":
        """The member with parameters ``theta``."""
        return ParametricModel(self, theta, **kwargs)

    def __repr__(self) -> str:
        return f"<{type(self).__name__} n_x={self.n_x} n_u={self.n_u} n_theta={self.n_theta}>"


class LinearFamily(ModelFamily):
    """``x+ = A x + B u`` (DMDc), ``theta = vec_rows([A B])``, ``n_theta = n_x (n_x + n_u)``."""

    name = "linear"
    is_linear = True

    def __init__(self, n_x: int, n_u: int, *, dt: float, state_names=None, input_names=None):
        super().__init__(n_x=n_x, n_u=n_u, n_theta=n_x * (n_x + n_u), dt=dt, state_names=state_names,
                         input_names=input_names)

    def split(self, theta) -> tuple[np.ndarray, np.ndarray]:
        """``(A, B)`` from ``theta``."""
        M = np.asarray(theta, dtype=float).reshape(self.n_x, self.n_x + self.n_u)
        return M[:, :self.n_x], M[:, self.n_x:]

    def join(self, A, B) -> np.ndarray:
        return np.hstack([np.asarray(A, dtype=float), np.asarray(B, dtype=float)]).reshape(-1)

    def _numpy_step(self, x, u, theta):
        A, B = self.split(theta)
        return x @ A.T + u @ B.T

    def _casadi_step(self, x, u, theta):
        import casadi as ca
        M = ca.reshape(theta, self.n_x + self.n_u, self.n_x).T   # row-major theta -> (n_x, n_x + n_u)
        return ca.mtimes(M, ca.vertcat(x, u))

    def theta_of(self, model) -> np.ndarray:
        if isinstance(model, ParametricModel) and self.same_structure(model.family):
            return model.theta.copy()
        A, B = getattr(model, "A", None), getattr(model, "B", None)
        c = getattr(model, "c", None)
        if not getattr(model, "is_linear", False) or A is None or B is None \
                or np.shape(A) != (self.n_x, self.n_x) or np.shape(B) != (self.n_x, self.n_u):
            raise IncompatibleError(f"LinearFamily: expected a linear model with A ({self.n_x}, {self.n_x}) and "
                                    f"B ({self.n_x}, {self.n_u}) (DMDc, LinearModel), received "
                                    f"{getattr(model, 'name', type(model).__name__)!r}")
        if c is not None and np.any(np.asarray(c) != 0):
            raise IncompatibleError("LinearFamily: the model has an affine term c != 0, which x+ = A x + B u "
                                    "cannot hold")
        return self.join(A, B)

    def parameter_names(self) -> list[str]:
        cols = list(self.state_names) + list(self.input_names)
        return [f"{'A' if j < self.n_x else 'B'}[{self.state_names[i]},{cols[j]}]"
                for i in range(self.n_x) for j in range(self.n_x + self.n_u)]


class SINDyCFamily(ModelFamily):
    """SINDYc over a fixed library: ``dx/dt = Xi theta(x, u)`` (RK4, zero-order hold) or the
    discrete ``x+ = x + Xi theta(x, u)``; ``theta = vec_rows(Xi)`` over *all* library terms.

    Thresholding may change which terms are active from one refit to the next; with
    every term carried as a parameter (zero when inactive) the structure, and so the
    controller's NLP, stays the same.
    """

    name = "sindyc"

    def __init__(self, terms, *, n_x: int, n_u: int, dt: float, discrete: bool = False, substeps: int = 1,
                 state_names=None, input_names=None):
        self.terms = list(terms)
        self.discrete, self.substeps = bool(discrete), int(substeps)
        super().__init__(n_x=n_x, n_u=n_u, n_theta=n_x * len(self.terms), dt=dt, state_names=state_names,
                         input_names=input_names)

    @classmethod
    def from_model(cls, model) -> "SINDyCFamily":
        """The family of a fitted :class:`~idcontrol.models.sindyc.SINDyCModel` (same library and integrator)."""
        return cls(model.terms, n_x=model.n_x, n_u=model.n_u, dt=model.dt, discrete=model.discrete,
                   substeps=model.substeps, state_names=model.state_names, input_names=model.input_names)

    @property
    def n_features(self) -> int:
        return len(self.terms)

    def features(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Library ``theta(x, u)``, (N, n_features)."""
        return features_numpy(self.terms, x, u)

    def _rk4(self, x, u, rhs):
        if self.discrete:
            return x + rhs(x, u)
        h = self.dt / self.substeps
        for _ in range(self.substeps):
            k1 = rhs(x, u)
            k2 = rhs(x + 0.5 * h * k1, u)
            k3 = rhs(x + 0.5 * h * k2, u)
            k4 = rhs(x + h * k3, u)
            x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        return x

    def _numpy_step(self, x, u, theta):
        Xi = np.asarray(theta, dtype=float).reshape(self.n_x, self.n_features)
        return self._rk4(x, u, lambda xx, uu: self.features(xx, uu) @ Xi.T)

    def _casadi_step(self, x, u, theta):
        import casadi as ca
        Xi = ca.reshape(theta, self.n_features, self.n_x).T
        return self._rk4(x, u, lambda xx, uu: ca.mtimes(Xi, features_casadi(self.terms, xx, uu)))

    def _key(self):
        return super()._key() + (tuple(t.key for t in self.terms), tuple(t.name for t in self.terms),
                                 self.discrete, self.substeps)

    def theta_of(self, model) -> np.ndarray:
        if isinstance(model, ParametricModel) and self.same_structure(model.family):
            return model.theta.copy()
        names = getattr(model, "feature_names_", None)
        if names != [t.name for t in self.terms] or getattr(model, "discrete", None) != self.discrete \
                or (model.n_x, model.n_u) != (self.n_x, self.n_u):
            raise IncompatibleError(f"SINDyCFamily: expected a SINDYc model over the same library "
                                    f"({self.n_features} terms, discrete={self.discrete}), received "
                                    f"{getattr(model, 'name', type(model).__name__)!r}")
        return np.asarray(model.coefficients_, dtype=float).reshape(-1).copy()

    def parameter_names(self) -> list[str]:
        return [f"Xi[{s},{t.name}]" for s in self.state_names for t in self.terms]


class FixedFamily(ModelFamily):
    """Any model as a family with no parameters (``n_theta = 0``): its own one-step map.

    Lets the parametric controllers run on a model that is not refitted (the true model
    of an oracle, for example).
    """

    name = "fixed"

    def __init__(self, model):
        super().__init__(n_x=model.n_x, n_u=model.n_u, n_theta=0, dt=model.dt, state_names=model.state_names,
                         input_names=model.input_names)
        self.base = model
        self.is_linear = bool(getattr(model, "is_linear", False))

    def _numpy_step(self, x, u, theta):
        return self.base.predict(x, u)

    def _casadi_step(self, x, u, theta):
        return self.base.casadi_step()(x, u)

    def same_structure(self, other) -> bool:
        return other is self or (isinstance(other, FixedFamily) and other.base is self.base)

    def theta_of(self, model) -> np.ndarray:
        if model is not self.base and not (isinstance(model, ParametricModel) and self.same_structure(model.family)):
            raise IncompatibleError("FixedFamily: it holds one model only; build a new family for another model")
        return np.zeros(0)


class ParametricModel(Model):
    """One member ``f(., .; theta)`` of a :class:`ModelFamily`, usable wherever a Model is.

    ``predict`` runs the family's numpy map; ``linearize`` (and so ``steady_state``)
    evaluates the family's prebuilt CasADi Jacobian at ``theta``; ``casadi_step`` has
    ``theta`` fixed.  :meth:`with_theta` makes a sibling with other parameters cheaply.
    """

    def __init__(self, family: ModelFamily, theta, *, fit_time: float = 0.0, info=None):
        super().__init__(dt=family.dt, n_x=family.n_x, n_u=family.n_u, state_names=family.state_names,
                         input_names=family.input_names, fit_time=fit_time, info=info)
        self.family = family
        self.theta = family.check_theta(theta).copy()
        self.theta.setflags(write=False)
        self.name = family.base.name if isinstance(family, FixedFamily) else family.name
        self.is_linear = family.is_linear
        if isinstance(family, LinearFamily):
            self.A, self.B = family.split(self.theta)
            self.c = np.zeros(family.n_x)
        # a family around one model measures what that model measures (its output map, shared read-only)
        base = getattr(family, "base", None)
        if base is not None and base.__dict__.get("_output_matrix") is not None and base.n_x == self.n_x:
            self._output_matrix, self._output_names = base._output_matrix, base._output_names

    def with_theta(self, theta, **kwargs) -> "ParametricModel":
        return ParametricModel(self.family, theta, **kwargs)

    def _predict(self, x, u):
        return self.family._numpy_step(x, u, self.theta)

    def _casadi_expr(self, x, u):
        import casadi as ca
        return self.family.functions()[0](x, u, ca.DM(self.theta))

    def _jacobians(self, x_eq, u_eq):
        if isinstance(self.family, LinearFamily):
            return self.A.copy(), self.B.copy()
        A, B = self.family.functions()[1](x_eq, u_eq, self.theta)
        return (np.array(A, dtype=float).reshape(self.n_x, self.n_x),
                np.array(B, dtype=float).reshape(self.n_x, self.n_u))

    def equations(self) -> str:
        if isinstance(self.family, LinearFamily):
            with np.printoptions(precision=5, suppress=True):
                return f"x[k+1] = A x[k] + B u[k]\nA =\n{self.A}\nB =\n{self.B}"
        if isinstance(self.family, SINDyCFamily):
            m = SINDyCModel(self.family.terms, self.theta.reshape(self.n_x, -1), discrete=self.family.discrete,
                            substeps=self.family.substeps, dt=self.dt, n_x=self.n_x, n_u=self.n_u,
                            state_names=self.state_names, input_names=self.input_names)
            return m.equations()
        return self.family.base.equations()


def family_of(model) -> ModelFamily:
    """The natural family of a fitted model: linear for DMDc/linear models, SINDYc for
    SINDYc models, otherwise a :class:`FixedFamily` (no parameters)."""
    if isinstance(model, ParametricModel):
        return model.family
    if isinstance(model, SINDyCModel):
        return SINDyCFamily.from_model(model)
    A, B = getattr(model, "A", None), getattr(model, "B", None)
    if getattr(model, "is_linear", False) and A is not None and B is not None \
            and np.shape(A) == (model.n_x, model.n_x) and not np.any(getattr(model, "c", 0)):
        return LinearFamily(model.n_x, model.n_u, dt=model.dt, state_names=model.state_names,
                            input_names=model.input_names)
    return FixedFamily(model)


def as_parametric(model, family: ModelFamily | None = None) -> ParametricModel:
    """``model`` as a member of ``family`` (default :func:`family_of`)."""
    if isinstance(model, ParametricModel) and (family is None or model.family is family):
        return model
    if isinstance(model, ParametricModel) and family.same_structure(model.family):
        return ParametricModel(family, model.theta, fit_time=model.fit_time, info=model.info)
    family = family or family_of(model)
    return ParametricModel(family, family.theta_of(model), fit_time=getattr(model, "fit_time", 0.0),
                           info=getattr(model, "info", None))
