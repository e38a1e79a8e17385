"""What every state estimator shares: the timing convention, the augmented state, validation, fallbacks.

An estimator is built once from a model (``__init__`` sets up its gains or solver)
and then called once per sampling period with ``update(y, u) -> x_hat``.

**Timing.**  ``reset(x0, P0)`` gives the prior of the state at the first
measurement.  Then, at every sampling instant k, the measurement ``y_k`` arrives,
``update(y_k, u_{k-1})`` returns the estimate ``x_hat_{k|k}`` of ``x_k`` (using
every measurement up to and including ``y_k``), and the controller's input ``u_k``
is applied -- it is passed to the *next* update.  So ``u`` is always the input
applied since the last update: ``None`` in the first update after ``reset`` (no
input has been applied yet; the prior is of ``x_0`` itself), an (n_u,) array after.

**State.**  The estimator's state is ``s = [z; d]``: ``z`` the model's state (the
lifted state ``lift(x)`` for a Kalman filter on a DMDc/EDMDc model, else ``x``) and
``d`` an optional constant disturbance estimated jointly (``disturbance=``):

* ``"input"``: ``x_{k+1} = f(x_k, u_k + d_k)``, ``d_{k+1} = d_k``, ``d`` in input units;
* ``"output"``: ``y_k = C x_k + d_k``, ``d`` in output units;
* ``"input_output"``: as many disturbances as measured outputs (Pannocchia and Rawlings
  2003; Maeder, Borrelli and Morari 2009): an input disturbance on every input where it is
  detectable, an output disturbance on each of the other outputs, chosen (or given by
  ``output_disturbances``) so that ``rank [[A - I, B_d], [C, C_d]] = n_x + n_d`` at the
  linearisation point (checked; an undetectable choice is refused, naming the rank
  condition).  With as many disturbances as outputs, the estimator at rest has zero
  innovation, so an offset-free controller holds the measured outputs on the reference
  whatever constant model error the disturbances stand for;
* ``None``: no disturbance state.

The measurement is ``y = C x + v`` with ``C`` the ``C`` option (default the model's
output map ``model.output_matrix``: the identity for a full-state model, whose whole
state is measured as an idcontrol plant's observation is).  ``x_hat``,
``disturbance`` and ``P`` (the covariance of ``s``) are read after each update; the
offset-free controllers read ``disturbance``.

**Fallbacks.**  A failed step (a solver status that is not success, a numerical
error, a non-finite estimate) is never silent and never returns NaN: ``update`` then
returns the model's prediction from the previous estimate (the time update alone;
the MHE uses the EKF it runs alongside), or holds the previous estimate if even that
is not finite; :class:`EstimateInfo` records it.

A new estimator subclasses :class:`Estimator`, sets ``name`` and ``Options`` (a
frozen dataclass derived from :class:`EstimatorOptions`) and implements
``_setup()`` and ``_update(y, u) -> Estimate``.
"""

from __future__ import annotations

import abc
import dataclasses
import time
import warnings
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from ..errors import (
    NUMERICAL_ERRORS,
    DataError,
    IncompatibleError,
    OptionError,
    ShapeError,
    as_array,
    check_choice,
    check_options,
)
from ..models.interop import as_model
from .covariance import check_covariance, covariances_from_data, default_covariances

__all__ = ["Estimator", "EstimatorOptions", "EstimateInfo", "Estimate", "EstimatorWarning", "DISTURBANCES"]

#: the disturbance models an estimator can carry
DISTURBANCES = ("input", "output", "input_output", None)


class EstimatorWarning(UserWarning):
    """An estimator used a fallback, or its model has a mode the measurements cannot see."""


@dataclass(frozen=True, eq=False)
class EstimatorOptions:
    """Options every estimator takes.

    Attributes
    ----------
    Q_w : array-like or None
        Process noise covariance of the model state ``z`` (``(n_z, n_z)``; a scalar or
        a vector is a diagonal).  None: from ``data``, else from the model's own noise
        model (``model.noise["Q"]``, as an N4SID model carries), else the scale-based
        default (:mod:`idcontrol.estimation.covariance`).
    R_v : array-like or None
        Measurement noise covariance of ``y`` (``(n_y, n_y)``), positive definite.
        None: from ``data``, else ``model.noise["R"]``, else the default.
    Q_d : array-like or None
        Random-walk covariance of the disturbance state (``(n_d, n_d)``).  None: from
        ``data``, else the default.
    P0 : array-like or None
        Prior covariance of ``s`` at :meth:`Estimator.reset` (unless ``reset`` is given
        one).  None: the steady-state prior covariance of the Kalman filter on the model
        linearised at the reset state (the DARE), or ``100 (Q_w + Q_d)`` blocks where it
        has no solution.
    C : array-like or None
        Measurement matrix ``(n_y, n_x)``: ``y = C x + v``.  None: the model's output
        map (``model.output_matrix``: the identity for a full-state model, the position
        selector of a model on reconstructed states, N4SID's ``C``).
    disturbance : {"input", "output", "input_output", None}
        The constant disturbance estimated with the state (module docstring).
    output_disturbances : sequence of int or str, or None
        With ``disturbance="input_output"``: the outputs (indices, or names among the
        model's ``output_names``) that carry an output disturbance; default: chosen so
        that the rank condition holds.
    data : Trajectory or list of Trajectory or None
        Measured data (typically the model's training data) the default covariances
        are estimated from.
    x_eq, u_eq : array-like or None
        Linearisation point: of the Kalman filter's model, and at which the
        detectability of the disturbance model is checked.  None: zeros.
    """

    Q_w: Any = None
    R_v: Any = None
    Q_d: Any = None
    P0: Any = None
    C: Any = None
    disturbance: str | None = None
    output_disturbances: Any = None
    data: Any = None
    x_eq: Any = None
    u_eq: Any = None

    def _validate(self, where: str) -> None:
        check_choice(where, "disturbance", self.disturbance, DISTURBANCES)
        if self.output_disturbances is not None and self.disturbance != "input_output":
            raise OptionError(f"{where}: output_disturbances: expected it only with disturbance='input_output', "
                              f"received it with disturbance={self.disturbance!r}")


@dataclass(frozen=True)
class EstimateInfo:
    """What happened in one ``update`` call.

    Attributes
    ----------
    status : str
        ``"ok"`` for a filter step, the solver's own status for the MHE
        (``"Solve_Succeeded"``, ...), or ``"error: ..."`` when the step raised.
    success : bool
        The step's own estimate was accepted.
    fallback : {None, "prediction", "ekf", "hold"}
        What produced the returned estimate when the step failed.
    iterations : int
        Solver iterations (0 for the filters).
    update_time : float
        Wall time of the whole ``update`` call, s.
    solver_time : float
        Time the solver reported, s (0 for the filters).
    innovation : ndarray, shape (n_y,) or None
        ``y_k`` minus its prediction from the prior.
    message : str
        Details of a failure, empty otherwise.
    """

    status: str
    success: bool
    fallback: str | None
    iterations: int
    update_time: float
    solver_time: float
    innovation: np.ndarray | None = None
    message: str = ""


@dataclass
class Estimate:
    """A step's answer, as ``_update`` returns it to :meth:`Estimator.update`."""

    s: np.ndarray
    P: np.ndarray
    status: str = "ok"
    success: bool = True
    iterations: int = 0
    solver_time: float = 0.0
    innovation: np.ndarray | None = None


class Estimator(abc.ABC):
    """Base class of the state estimators built by :func:`idcontrol.make_estimator`.

    Parameters
    ----------
    model : Model
        The (identified) model the estimator predicts with (anything
        :func:`idcontrol.models.as_model` accepts).
    **options
        The fields of the subclass's ``Options`` dataclass; an unknown one raises
        :class:`~idcontrol.errors.OptionError`.

    Attributes
    ----------
    name : str
        Registry name (``"kf"``, ``"ekf"``, ``"mhe"``).
    model, options
        As given (``options`` as the frozen Options dataclass).
    n_x, n_u, n_y : int
        Sizes of the model's state and input and of the measurement.
    n_z, n_d : int
        Sizes of the model part and of the disturbance part of the estimator's state.
    lifted : bool
        The estimator's state is a lifted state ``z`` (Kalman filter on a DMDc/EDMDc model).
    C : ndarray, shape (n_y, n_x)
        Measurement matrix.
    H : ndarray, shape (n_y, n_z + n_d)
        Measurement matrix of the estimator's state.
    Q, R : ndarray
        Process noise covariance of the whole state (``Q_w`` and ``Q_d`` blocks) and
        measurement noise covariance, as used.
    disturbance_model : {"input", "output", "input_output", None}
        The ``disturbance`` option (the estimate itself is :attr:`disturbance`).
    disturbance_inputs, disturbance_outputs : tuple of int
        The inputs that carry an input disturbance and the outputs that carry an output
        disturbance: ``d = [d_in; d_out]`` in that order.
    covariance_source : {"given", "data", "model", "default"}
        Where the covariances that were not given came from ("given" when all were).
    history : list of EstimateInfo
        One record per ``update`` since the last :meth:`reset`.
    """

    name: ClassVar[str] = "estimator"
    Options: ClassVar[type] = EstimatorOptions

    def __init__(self, model, **options):
        self._where = f"make_estimator({self.name!r})"
        check_options(self._where, options, [f.name for f in dataclasses.fields(self.Options)])
        self.options = self.Options(**options)
        self.options._validate(self._where)
        try:
            model = as_model(model)
        except (TypeError, ValueError) as exc:
            raise IncompatibleError(f"{self._where}: model: {exc}") from None
        self.model = model
        self.n_x, self.n_u = int(model.n_x), int(model.n_u)
        self.dt = float(model.dt)
        self.lifted = bool(self._lifted_space())
        self.n_z = int(model.n_z) if self.lifted else self.n_x
        o = self.options
        # by default the estimator measures what the model says is measured: its output map
        C = np.asarray(getattr(model, "output_matrix", np.eye(self.n_x)), dtype=float) if o.C is None else \
            as_array(f"{self._where}: C", o.C, ndim=2)
        if C.shape[1] != self.n_x or C.shape[0] < 1:
            raise ShapeError(f"{self._where}: C: expected shape (n_y, {self.n_x}) (the model has n_x={self.n_x}), "
                             f"received shape {C.shape}")
        self.C = C
        self.n_y = C.shape[0]
        self.disturbance_model = o.disturbance
        self.x_eq = np.zeros(self.n_x) if o.x_eq is None else as_array(f"{self._where}: x_eq", o.x_eq,
                                                                         shape=(self.n_x,))
        self.u_eq = np.zeros(self.n_u) if o.u_eq is None else as_array(f"{self._where}: u_eq", o.u_eq,
                                                                         shape=(self.n_u,))
        H_z = C @ np.asarray(model.C, dtype=float) if self.lifted else C
        self.disturbance_inputs, self.disturbance_outputs = self._disturbance_layout(H_z)
        n_di = len(self.disturbance_inputs)
        self.n_d = n_di + len(self.disturbance_outputs)
        self.n_s = self.n_z + self.n_d
        #: E_in (n_u, n_d) and E_out (n_y, n_d): the input and the output each disturbance acts on
        self.E_in = np.zeros((self.n_u, self.n_d))
        self.E_in[list(self.disturbance_inputs), np.arange(n_di)] = 1.0
        self.E_out = np.zeros((self.n_y, self.n_d))
        self.E_out[list(self.disturbance_outputs), n_di + np.arange(len(self.disturbance_outputs))] = 1.0
        self.H = np.hstack([H_z, self.E_out])
        self._set_covariances()
        self._check_detectable()
        self._setup()
        self.history: list[EstimateInfo] = []
        self._s: np.ndarray | None = None
        self._P: np.ndarray | None = None
        self._first = True
        self._warned = False

    # --- to implement -------------------------------------------------------------------------
    @abc.abstractmethod
    def _setup(self) -> None:
        """Build gains or solvers once (called in ``__init__``, after the covariances and the detectability check)."""

    @abc.abstractmethod
    def _update(self, y: np.ndarray, u: np.ndarray | None) -> Estimate:
        """One step from the current ``(self._s, self._P)``: predict with ``u`` (None: none), correct with ``y``."""

    def _reset(self) -> None:
        """Forget warm starts and windows (called by :meth:`reset`)."""

    def _lifted_space(self) -> bool:
        """True when the estimator's state is the lifted state of a LiftedLinearModel."""
        return False

    def _prior_model(self, s0: np.ndarray) -> np.ndarray:
        """The state-transition Jacobian the default ``P0`` is computed with: the model's at the reset state."""
        x0 = self.model.C @ s0[:self.n_z] if self.lifted else s0[:self.n_x]
        return self._linearised(x0, self.u_eq)[0]

    @abc.abstractmethod
    def _step(self, s: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The model's one-step map of the estimator's state and its Jacobian ``(s_next, F)``."""

    def _fallback(self, y, u) -> tuple[np.ndarray, np.ndarray, str]:
        """Estimate after a failed step: the prediction from the previous estimate, else hold it."""
        if u is not None:
            try:
                with np.errstate(all="ignore"):
                    s, F = self._step(self._s, u)
                P = F @ self._P @ F.T + self.Q
                if np.all(np.isfinite(s)) and np.all(np.isfinite(P)):
                    return s, P, "prediction"
            except NUMERICAL_ERRORS:
                pass
        return self._s.copy(), self._P.copy(), "hold"

    # --- covariances ----------------------------------------------------------------------------
    def _set_covariances(self) -> None:
        o, where = self.options, self._where
        given = {"Q_w": o.Q_w is not None, "R_v": o.R_v is not None, "Q_d": o.Q_d is not None or self.n_d == 0}
        own = self._model_noise()
        if own is not None and o.data is not None and not _has_states(o.data):
            o = dataclasses.replace(o, data=None)     # a latent state: its own noise model, not the outputs'
        if all(given.values()):
            defaults, source = None, "given"
        elif o.data is not None:
            defaults = covariances_from_data(where, self.model, o.data, lifted=self.lifted,
                                             disturbance=o.disturbance, C=self.C, inputs=self.disturbance_inputs,
                                             outputs=self.disturbance_outputs)
            source = "data"
        elif own is not None:
            defaults, source = default_covariances(self.n_z, self.n_x, self.n_d), "model"
        else:
            defaults, source = default_covariances(self.n_z, self.n_x, self.n_d), "default"
        if own is not None and o.data is None:
            # the model's own noise model (an N4SID model's residual covariances) takes the defaults' place
            Q_w = check_covariance(where, "Q_w", o.Q_w, self.n_z) if given["Q_w"] else own[0]
        else:
            Q_w = check_covariance(where, "Q_w", o.Q_w, self.n_z) if given["Q_w"] else defaults.Q_w
        if given["R_v"]:
            R = check_covariance(where, "R_v", o.R_v, self.n_y, definite=True)
        elif own is not None and o.data is None:
            R = own[1] + np.diag(np.maximum(1e-12, 1e-9 * np.diag(own[1])))
        else:
            R = self.C @ defaults.R_x @ self.C.T
            # a noise-free data set gives R = 0; keep the filter well posed with a floor
            R = R + np.diag(np.maximum(1e-12, 1e-9 * np.diag(R)))
        if self.n_d == 0:
            Q_d = np.zeros((0, 0))
        else:
            Q_d = check_covariance(where, "Q_d", o.Q_d, self.n_d) if o.Q_d is not None else defaults.Q_d
        self.Q_w, self.Q_d, self.R = Q_w, Q_d, R
        self.Q = np.block([[Q_w, np.zeros((self.n_z, self.n_d))], [np.zeros((self.n_d, self.n_z)), Q_d]])
        self.covariance_source = source
        self._R_inv = np.linalg.inv(R)

    def _model_noise(self):
        """``(Q, R)`` of a model that carries its own noise model for this estimator's measurement (an
        N4SID model's ``noise``, measured through its own output map), else None."""
        noise = getattr(self.model, "noise", None)
        if self.lifted or not isinstance(noise, dict) or "Q" not in noise or "R" not in noise:
            return None
        Q, R = np.asarray(noise["Q"], dtype=float), np.asarray(noise["R"], dtype=float)
        C_model = np.asarray(getattr(self.model, "output_matrix", np.eye(self.n_x)), dtype=float)
        if Q.shape != (self.n_z, self.n_z) or R.shape != (self.n_y, self.n_y) or C_model.shape != self.C.shape \
                or not np.allclose(C_model, self.C):
            return None
        return 0.5 * (Q + Q.T), 0.5 * (R + R.T)

    def _linearised(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(F, G)``: Jacobians of the augmented one-step map in ``s`` and ``u`` at ``(x, u)``, ``d = 0``."""
        if self.lifted:
            A, B = np.asarray(self.model.A, dtype=float), np.asarray(self.model.B, dtype=float)
        else:
            A, B = self.model.linearize(x, u)
        F = np.zeros((self.n_s, self.n_s))
        F[:self.n_z, :self.n_z] = A
        F[self.n_z:, self.n_z:] = np.eye(self.n_d)
        F[:self.n_z, self.n_z:] = B @ self.E_in
        G = np.vstack([B, np.zeros((self.n_d, self.n_u))])
        return F, G

    # --- the disturbance model ------------------------------------------------------------------
    def _disturbance_layout(self, H_z: np.ndarray) -> tuple[tuple[int, ...], tuple[int, ...]]:
        """``(inputs, outputs)`` that carry a disturbance (module docstring)."""
        kind, n_u, n_y = self.disturbance_model, self.n_u, self.n_y
        if kind is None:
            return (), ()
        if kind == "input":
            return tuple(range(n_u)), ()
        if kind == "output":
            return (), tuple(range(n_y))
        A, B = self._linearised_model()
        M0 = np.vstack([A - np.eye(A.shape[0]), H_z])
        base = _rank(M0)
        given = self.options.output_disturbances
        inputs = [j for j in range(n_u) if _rank(np.hstack([M0, _columns(B, H_z, [j], [])])) > base]
        inputs = inputs[:n_y]
        if given is not None:
            outputs = list(self._output_indices(given))
            inputs = inputs[:n_y - len(outputs)]
            M = np.hstack([M0, _columns(B, H_z, inputs, outputs)])
            if _rank(M) < base + len(inputs) + len(outputs):
                raise IncompatibleError(self._rank_message(inputs, outputs, _rank(M) - base))
            return tuple(inputs), tuple(outputs)
        outputs: list[int] = []
        while len(inputs) + len(outputs) < n_y:
            best, best_sv = None, 0.0
            for j in range(n_y):
                if j in outputs:
                    continue
                M = np.hstack([M0, _columns(B, H_z, inputs, outputs + [j])])
                if _rank(M) == base + len(inputs) + len(outputs) + 1:
                    sv = np.linalg.svd(M, compute_uv=False)[base + len(inputs) + len(outputs)]
                    if sv > best_sv:
                        best, best_sv = j, sv
            if best is None:
                raise IncompatibleError(self._rank_message(inputs, outputs, len(inputs) + len(outputs)))
            outputs.append(best)
        return tuple(inputs), tuple(sorted(outputs))

    def _linearised_model(self) -> tuple[np.ndarray, np.ndarray]:
        if self.lifted:
            return np.asarray(self.model.A, dtype=float), np.asarray(self.model.B, dtype=float)
        A, B = self.model.linearize(self.x_eq, self.u_eq)
        return np.asarray(A, dtype=float), np.asarray(B, dtype=float)

    def _output_indices(self, given) -> list[int]:
        names = tuple(getattr(self.model, "output_names", ())) if self.options.C is None else ()
        items = (given,) if isinstance(given, (str, int, np.integer)) else tuple(given)
        out = []
        for item in items:
            if isinstance(item, str) and item in names:
                out.append(names.index(item))
            elif isinstance(item, (int, np.integer)) and not isinstance(item, bool) and 0 <= int(item) < self.n_y:
                out.append(int(item))
            else:
                raise DataError(f"{self._where}: output_disturbances: expected indices in [0, {self.n_y}) or names "
                                f"among {names}, received {item!r}")
        if len(set(out)) != len(out) or len(out) > self.n_y:
            raise DataError(f"{self._where}: output_disturbances: expected distinct outputs, at most {self.n_y}, "
                            f"received {items}")
        return out

    def _rank_message(self, inputs, outputs, got: int) -> str:
        names = tuple(getattr(self.model, "output_names", ())) or tuple(f"y{i}" for i in range(self.n_y))
        shown = [names[j] if j < len(names) else str(j) for j in outputs]
        return (f"{self._where}: disturbance='input_output': the disturbance model is not detectable: expected "
                f"rank [[A - I, B_d], [C, C_d]] = n_x + n_d (n_d = {self.n_y}, as many disturbances as measured "
                f"outputs) at the linearisation point, received a rank n_d short of it by "
                f"{len(inputs) + len(outputs) - got if got < len(inputs) + len(outputs) else self.n_y - got} "
                f"with input disturbances on inputs {list(inputs)} and output disturbances on {shown}. An output "
                f"disturbance on an output the model integrates (a position) cannot be told from a shifted state: "
                f"leave it out of output_disturbances (or measure fewer outputs)")

    def _check_detectable(self) -> None:
        """The measurements must see every mode of the disturbance model that does not decay.

        PBH test at the linearisation point: a mode ``lambda`` with ``|lambda| >= 1`` is
        undetectable when ``[lambda I - F; H]`` loses rank.  One that only the
        disturbance model brings in (``"output"`` on a plant with an integrator, whose
        offset cannot be told from a constant output disturbance) is an error; one of the
        model itself is a warning (its covariance grows; what is measured is unaffected).
        """
        F, _ = self._linearised(self.x_eq, self.u_eq)
        base_bad = _undetectable(F[:self.n_z, :self.n_z], self.H[:, :self.n_z])
        bad = _undetectable(F, self.H)
        if self.n_d and len(bad) > len(base_bad) and self.disturbance_model == "input_output":
            raise IncompatibleError(self._rank_message(self.disturbance_inputs, self.disturbance_outputs, 0))
        if self.n_d and len(bad) > len(base_bad):
            raise IncompatibleError(
                f"{self._where}: disturbance={self.disturbance_model!r}: the disturbance is not detectable from the "
                f"measurements (PBH rank test fails at eigenvalue(s) {_fmt(bad)} of the augmented model at x_eq); "
                f"expected rank [I - A, -B_d; C, C_d] = n_x + n_d. "
                + ("An output offset of a model with an integrator cannot be told from a state offset: use "
                   "disturbance='input'." if self.disturbance_model == "output" else
                   "Measure more of the state (C) or use disturbance='output'."))
        if base_bad:
            warnings.warn(f"{self._where}: the model has mode(s) {_fmt(base_bad)} with |lambda| >= 1 that the "
                          f"measurements do not see; their covariance grows without bound", EstimatorWarning,
                          stacklevel=4)

    def _default_P0(self, s0: np.ndarray) -> np.ndarray:
        """Steady-state prior covariance of the KF linearised at the reset state (DARE), else 100 Q."""
        import scipy.linalg
        try:
            F = self._prior_model(s0)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                P = scipy.linalg.solve_discrete_are(F.T, self.H.T, self.Q + 1e-12 * np.eye(self.n_s), self.R)
            if np.all(np.isfinite(P)) and np.linalg.eigvalsh(0.5 * (P + P.T)).min() > -1e-9:
                return 0.5 * (P + P.T)
        except NUMERICAL_ERRORS:
            pass
        return 100.0 * self.Q + 1e-9 * np.eye(self.n_s)

    # --- the loop --------------------------------------------------------------------------------
    def reset(self, x0, P0=None, *, d0=None) -> None:
        """Start a new episode at the prior ``x0`` of the state at the first measurement.

        Parameters
        ----------
        x0 : array-like, shape (n_x,)
            Prior mean of ``x_0`` (lifted for a lifted filter).
        P0 : array-like, shape (n_z + n_d, n_z + n_d), optional
            Prior covariance of the estimator's state; default the ``P0`` option, else
            the steady-state one (:class:`EstimatorOptions`).
        d0 : array-like, shape (n_d,), optional
            Prior mean of the disturbance (default zeros).
        """
        x0 = as_array(f"{self.name}.reset: x0", x0).reshape(-1)
        if x0.shape != (self.n_x,):
            raise ShapeError(f"{self.name}.reset: x0: expected shape ({self.n_x},), received shape {x0.shape}")
        z0 = np.asarray(self.model.lift(x0), dtype=float).reshape(-1) if self.lifted else x0
        d = np.zeros(self.n_d) if d0 is None else as_array(f"{self.name}.reset: d0", d0, shape=(self.n_d,))
        s0 = np.concatenate([z0, d])
        if not np.all(np.isfinite(s0)):
            raise DataError(f"{self.name}.reset: the model's lift of x0 = {x0.tolist()} is not finite")
        P0 = P0 if P0 is not None else self.options.P0
        if P0 is not None:
            P0 = check_covariance(f"{self.name}.reset", "P0", P0, self.n_s)
        else:
            P0 = self._default_P0(s0)
        self._s, self._P = s0, P0
        self._first = True
        self._warned = False
        self.history = []
        self._reset()

    def update(self, y, u=None) -> np.ndarray:
        """The estimate of the current state given its measurement.

        Parameters
        ----------
        y : array-like, shape (n_y,)
            The measurement ``y_k`` of the current state (finite).
        u : array-like, shape (n_u,), or None
            The input applied since the last update (``u_{k-1}``); None in the first
            update after :meth:`reset`, required after.

        Returns
        -------
        ndarray, shape (n_x,)
            ``x_hat_{k|k}``, always finite; how it was obtained is in :attr:`last_info`.
        """
        t0 = time.perf_counter()
        if self._s is None:
            raise DataError(f"{self.name}.update: expected reset(x0) before the first update, received an update "
                            f"of an estimator that was never reset (call reset(x0) first)")
        y = as_array(f"{self.name}.update: y", y, finite=False).reshape(-1)
        if y.shape != (self.n_y,):
            raise ShapeError(f"{self.name}.update: y: expected shape ({self.n_y},), received shape {y.shape}")
        if not np.all(np.isfinite(y)):
            raise DataError(f"{self.name}.update: y: expected a finite measurement, received {y.tolist()}")
        if self._first and u is not None:
            raise DataError(f"{self.name}.update: u: expected None in the first update after reset (x0 is the "
                            f"prior of the state at the first measurement; no input has been applied yet), "
                            f"received {np.asarray(u).tolist()}")
        if not self._first:
            if u is None:
                raise DataError(f"{self.name}.update: u: expected the input applied since the last update, "
                                f"shape ({self.n_u},), received None")
            u = as_array(f"{self.name}.update: u", u).reshape(-1)
            if u.shape != (self.n_u,):
                raise ShapeError(f"{self.name}.update: u: expected shape ({self.n_u},), received shape {u.shape}")
        est, message = None, ""
        try:
            with np.errstate(all="ignore"):
                est = self._update(y, u)
        except NUMERICAL_ERRORS as exc:
            message = f"{type(exc).__name__}: {exc}"
        ok = est is not None and est.success and bool(np.all(np.isfinite(est.s))) \
            and bool(np.all(np.isfinite(est.P)))
        if est is not None and not ok and not message:
            message = f"status {est.status!r}" if not est.success else "non-finite estimate"
        fallback = None
        if ok:
            s, P = est.s, 0.5 * (est.P + est.P.T)
        else:
            s, P, fallback = self._fallback(y, u)
            if not self._warned:
                self._warned = True
                warnings.warn(f"{self.name}: update failed at step {len(self.history)} ({message}); using fallback "
                              f"{fallback!r} (recorded in history; warned once per episode)", EstimatorWarning,
                              stacklevel=2)
        self._s, self._P = np.asarray(s, dtype=float), np.asarray(P, dtype=float)
        self._first = False
        self.history.append(EstimateInfo(
            status=est.status if est is not None else f"error: {message}", success=bool(ok), fallback=fallback,
            iterations=int(est.iterations) if est is not None else 0, update_time=time.perf_counter() - t0,
            solver_time=float(est.solver_time) if est is not None else 0.0,
            innovation=None if est is None or est.innovation is None else np.array(est.innovation, dtype=float),
            message=message))
        return self.x_hat

    # --- what the estimate is -------------------------------------------------------------------------
    def _require_reset(self):
        if self._s is None:
            raise DataError(f"{self.name}: no estimate yet; call reset(x0) first")

    @property
    def state(self) -> np.ndarray:
        """The whole estimator state ``s = [z; d]``, shape (n_z + n_d,)."""
        self._require_reset()
        return self._s.copy()

    @property
    def x_hat(self) -> np.ndarray:
        """The state estimate ``x_hat``, shape (n_x,) (``C_model z`` for a lifted filter)."""
        self._require_reset()
        z = self._s[:self.n_z]
        return np.asarray(self.model.C, dtype=float) @ z if self.lifted else z.copy()

    @property
    def disturbance(self) -> np.ndarray | None:
        """The disturbance estimate ``d``, shape (n_d,); None without a disturbance model."""
        self._require_reset()
        return self._s[self.n_z:].copy() if self.n_d else None

    @property
    def input_disturbance(self) -> np.ndarray:
        """The estimated disturbance on each input, ``E_in d``, shape (n_u,) (zeros where there is none)."""
        self._require_reset()
        return self.E_in @ self._s[self.n_z:]

    @property
    def output_disturbance(self) -> np.ndarray:
        """The estimated disturbance on each output, ``E_out d``, shape (n_y,) (zeros where there is none)."""
        self._require_reset()
        return self.E_out @ self._s[self.n_z:]

    @property
    def P(self) -> np.ndarray:
        """Covariance of the estimator state ``s``, shape (n_z + n_d, n_z + n_d)."""
        self._require_reset()
        return self._P.copy()

    @property
    def P_x(self) -> np.ndarray:
        """Covariance of ``x_hat``, shape (n_x, n_x) (``C_model P_zz C_model'`` for a lifted filter)."""
        self._require_reset()
        if self.lifted:
            C = np.asarray(self.model.C, dtype=float)
            return C @ self._P[:self.n_z, :self.n_z] @ C.T
        return self._P[:self.n_x, :self.n_x].copy()

    @property
    def last_info(self) -> EstimateInfo | None:
        """The :class:`EstimateInfo` of the last ``update`` (None before the first)."""
        return self.history[-1] if self.history else None

    def __repr__(self) -> str:
        return (f"<{type(self).__name__} {self.name!r} model={getattr(self.model, 'name', '?')!r} "
                f"disturbance={self.disturbance_model!r}>")


def _rank(M: np.ndarray) -> int:
    sv = np.linalg.svd(M, compute_uv=False)
    return int(np.sum(sv > 1e-9 * max(1.0, sv[0]))) if sv.size else 0


def _columns(B: np.ndarray, H_z: np.ndarray, inputs, outputs) -> np.ndarray:
    """The disturbance columns ``[B_d; C_d]`` of ``rank [[A - I, B_d], [C, C_d]]`` for these disturbances."""
    n_z, n_y = B.shape[0], H_z.shape[0]
    cols = [np.concatenate([B[:, j], np.zeros(n_y)]) for j in inputs]
    cols += [np.concatenate([np.zeros(n_z), np.eye(n_y)[j]]) for j in outputs]
    return np.column_stack(cols) if cols else np.zeros((n_z + n_y, 0))


def _has_states(data) -> bool:
    first = data[0] if isinstance(data, (list, tuple)) and data else data
    return bool(getattr(first, "has_state", True))


def _undetectable(F: np.ndarray, H: np.ndarray) -> list[complex]:
    """Eigenvalues ``|lambda| >= 1`` of ``F`` at which ``[lambda I - F; H]`` loses rank (PBH)."""
    n = F.shape[0]
    if n == 0:
        return []
    bad = []
    for lam in np.linalg.eigvals(F):
        if abs(lam) < 1.0 - 1e-9:
            continue
        M = np.vstack([lam * np.eye(n) - F, H.astype(complex)])
        sv = np.linalg.svd(M, compute_uv=False)
        if sv[-1] <= 1e-9 * max(1.0, sv[0]):
            bad.append(complex(lam))
    return bad


def _fmt(eigs) -> str:
    text = [f"{e.real:.4g}" if abs(e.imag) < 1e-12 else f"{e:.4g}" for e in eigs]
    return ", ".join(dict.fromkeys(text))
