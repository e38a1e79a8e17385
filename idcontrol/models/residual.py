"""Physics plus a learned correction: ``x_{k+1} = f_n(x_k, u_k) + g_r(x_k, u_k)``.

The nominal model ``f_n`` is prior knowledge -- the plant's equations with the wrong
parameters, or their linearisation -- and the residual ``g_r`` is fitted to what the
nominal model gets wrong on the recorded transitions: a sparse regression on the
SINDYc library (``residual="sparse"``, default) or the MLP of :mod:`.neural`
(``residual="mlp"``).  Both parts have a CasADi form, so the sum does too.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from ..data import as_trajectories, require_informative, stack_transitions
from ..errors import (
    DataError,
    IncompatibleError,
    OptionError,
    check_bool,
    check_int,
    check_name,
    check_options,
    check_positive,
)
from .base import LinearModel, Model
from .neural import MLP_DEFAULTS, MLP_OPTIONS, fit_standardized_mlp, validate_mlp_options
from .sindy_library import build_library, check_custom_terms, features_casadi, features_numpy
from .sparse_regression import rms, stlsq
from .true import TrueModel, fit_true

RESIDUALS = ("sparse", "mlp")
_SPARSE_OPTIONS = ("library", "degree", "threshold", "alpha", "max_iter")
_SPARSE_DEFAULTS = {"library": "control_affine", "degree": 2, "threshold": 0.01, "alpha": 1e-3, "max_iter": 20}


@dataclass(frozen=True)
class ResidualOptions:
    """The options of ``identify("residual")`` shared by both residual kinds (see :func:`fit_residual`).

    The kind's own options are :class:`SparseResidualOptions` (``residual="sparse"``)
    or the MLP options of :class:`~idcontrol.models.neural.MLPOptions` (``"mlp"``).
    """

    where: ClassVar[str] = "identify('residual')"

    nominal: Any = None
    nominal_params: Any = None
    residual: str = "sparse"
    keep_clipped: bool = False

    def __post_init__(self):
        check_name("residual", self.residual, RESIDUALS)
        check_bool(self.where, "keep_clipped", self.keep_clipped, error=DataError)


@dataclass(frozen=True)
class SparseResidualOptions:
    """Options of the sparse residual: STLSQ on a SINDYc library (see :func:`fit_residual`)."""

    where: ClassVar[str] = "identify('residual')"

    library: Any = _SPARSE_DEFAULTS["library"]
    degree: int = _SPARSE_DEFAULTS["degree"]
    threshold: float = _SPARSE_DEFAULTS["threshold"]
    alpha: float = _SPARSE_DEFAULTS["alpha"]
    max_iter: int = _SPARSE_DEFAULTS["max_iter"]

    def __post_init__(self):
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731  (frozen dataclass)
        for name in ("threshold", "alpha"):
            set_(name, check_positive(self.where, name, getattr(self, name), allow_zero=True, error=DataError))
        for name in ("degree", "max_iter"):
            set_(name, check_int(self.where, name, getattr(self, name), 1, error=DataError))


class ResidualModel(Model):
    """``x_{k+1} = nominal.predict(x_k, u_k) + residual(x_k, u_k)``.

    Attributes
    ----------
    nominal : Model
        The prior model.
    kind : {"sparse", "mlp"}
        How the residual is represented.
    terms, coefficients_ : list, ndarray (n_x, n_features)
        The sparse residual ``coefficients_ @ theta(x, u)`` (``kind == "sparse"``).
    net : StandardizedMLP
        The network residual (``kind == "mlp"``).
    """

    name = "residual"

    def __init__(self, nominal: Model, kind: str, *, terms=None, coefficients=None, net=None, outputs=None,
                 **kwargs):
        super().__init__(**kwargs)
        self.nominal, self.kind = nominal, kind
        # States the residual corrects (the others are left to the nominal model).
        self.outputs = np.arange(self.n_x) if outputs is None else np.asarray(outputs, dtype=int)
        self.terms = list(terms) if terms is not None else []
        self.coefficients_ = None if coefficients is None else np.asarray(coefficients, dtype=float)
        self.feature_names_ = [t.name for t in self.terms]
        self.net = net
        if kind == "sparse":
            self._active = np.flatnonzero(np.any(self.coefficients_ != 0, axis=0))
            self._active_terms = [self.terms[i] for i in self._active]
            self._xi = self.coefficients_[:, self._active]

    def residual(self, x, u) -> np.ndarray:
        """The learned correction ``g_r``: x (N, n_x), u (N, n_u) -> (N, n_x)."""
        if self.kind == "mlp":
            out = np.zeros((x.shape[0], self.n_x))
            if self.outputs.size:
                out[:, self.outputs] = self.net(np.hstack([x, u]))
            return out
        return features_numpy(self._active_terms, x, u) @ self._xi.T

    def _predict(self, x, u):
        return self.nominal._predict(x, u) + self.residual(x, u)

    def _casadi_expr(self, x, u):
        import casadi as ca
        f_n = self.nominal._casadi_expr(x, u)
        if self.kind == "mlp":
            if not self.outputs.size:
                return f_n
            g = self.net.casadi(ca.vertcat(x, u))
            pos = {int(j): k for k, j in enumerate(self.outputs)}
            return f_n + ca.vertcat(*[g[pos[i]] if i in pos else 0.0 for i in range(self.n_x)])
        if not self._active_terms:
            return f_n
        return f_n + ca.mtimes(ca.DM(self._xi), features_casadi(self._active_terms, x, u))

    def equations(self) -> str:
        head = f"x[k+1] = f_nominal(x[k], u[k]) + g_residual(x[k], u[k])\nnominal: {self.info.get('nominal', '?')}"
        if self.kind == "mlp":
            n_par = self.net.n_parameters if self.net is not None else 0
            return head + f"\nresidual: MLP with {n_par} parameters on " + \
                ", ".join(self.state_names[i] for i in self.outputs)
        lines = []
        for i, state in enumerate(self.state_names):
            parts = [f"{c:+.4g} {n}" for c, n in zip(self.coefficients_[i], self.feature_names_) if c != 0]
            lines.append(f"g[{state}] = " + (" ".join(parts) if parts else "0"))
        return head + "\n" + "\n".join(lines)


def _plant_params(trajs, nominal_params):
    """The plant parameters from the data's metadata, with ``nominal_params`` overrides."""
    meta = trajs[0].metadata
    try:
        true = fit_true(trajs)
    except DataError:
        raise DataError("identify('residual'): the data's metadata does not name an idcontrol plant "
                        f"(metadata['plant'] = {meta.get('plant')!r}), so there is no physics to start from; "
                        "pass nominal= (a Model, e.g. ic.identify('true', plant=...)), or record the data "
                        "with ic.collect on an idcontrol plant") from None
    params = true.params
    if nominal_params:
        if not isinstance(nominal_params, dict):
            raise DataError(f"identify('residual'): nominal_params: expected a dict of parameter overrides, "
                            f"received {type(nominal_params).__name__}")
        fields = {f.name for f in dataclasses.fields(params)}
        unknown = sorted(set(nominal_params) - fields)
        if unknown:
            raise OptionError(f"identify('residual'): nominal_params: unknown parameter(s) {unknown} of "
                              f"{type(params).__name__}; valid: {', '.join(sorted(fields))}")
        try:
            params = dataclasses.replace(params, **nominal_params)
        except (TypeError, ValueError) as exc:
            raise DataError(f"identify('residual'): nominal_params: {exc}") from None
    return true.plant, params


def _nominal_model(trajs, nominal, nominal_params) -> tuple[Model, str]:
    if isinstance(nominal, Model):
        if nominal_params:
            raise IncompatibleError("identify('residual'): nominal_params overrides the plant's physics "
                                    "(nominal='true' or 'linearized'); it cannot change a given Model")
        return nominal, f"{type(nominal).__name__} {nominal.name!r} (given)"
    if nominal is None:
        nominal = "linearized"
    if not isinstance(nominal, str):
        raise DataError(f"identify('residual'): nominal: expected a Model, 'true' or 'linearized', "
                        f"received {type(nominal).__name__}")
    check_name("nominal model", nominal, ("true", "linearized"))
    plant, params = _plant_params(trajs, nominal_params)
    true = TrueModel(plant, params)
    overrides = f" with {nominal_params}" if nominal_params else ""
    if nominal == "true":
        return true, f"{plant} physics{overrides}"
    n_x, n_u = true.n_x, true.n_u
    x_eq, u_eq = np.zeros(n_x), np.zeros(n_u)
    A, B = true.linearize(x_eq, u_eq)
    c = true.predict(x_eq, u_eq) - A @ x_eq - B @ u_eq
    lin = LinearModel(A, B, dt=true.dt, c=c, state_names=true.state_names, input_names=true.input_names)
    return lin, f"{plant} physics{overrides} linearised at the origin"


def residual_options(options: dict) -> tuple[ResidualOptions, dict, SparseResidualOptions | None]:
    """The keyword options of ``identify("residual")`` checked (names, and values where they are the sparse kind's).

    Returns the shared options, the residual kind's own options and, for ``residual="sparse"``,
    those as :class:`SparseResidualOptions` (None for ``"mlp"``).
    """
    shared = {f.name for f in dataclasses.fields(ResidualOptions)}
    common = ResidualOptions(**{k: v for k, v in options.items() if k in shared})
    own = {k: v for k, v in options.items() if k not in shared}
    valid = _SPARSE_OPTIONS if common.residual == "sparse" else MLP_OPTIONS
    check_options(f"identify('residual', residual={common.residual!r})", own, valid)
    return common, own, SparseResidualOptions(**own) if common.residual == "sparse" else None


def fit_residual(data, **options) -> ResidualModel:
    """Identify a residual model (``identify("residual", data, **options)``).

    Parameters
    ----------
    data : Trajectory or list of Trajectory
    nominal : Model, "true" or "linearized", optional
        The prior.  A Model (for example ``ic.identify("true",
        plant=ic.envs.PendulumParams(masspole=0.2))``: the physics with wrong
        parameters) must have the data's ``n_x``, ``n_u`` and ``dt``.  ``"true"`` is the
        plant's physics named by the data's metadata, ``"linearized"`` its linearisation
        at the origin.  Default ``"linearized"``: an imperfect but sensible prior.
    nominal_params : dict, optional
        Parameter overrides of the plant's physics for ``"true"``/``"linearized"``
        (for example ``{"masspole": 0.2, "length": 0.7}``).
    residual : {"sparse", "mlp"}, default "sparse"
        ``"sparse"``: sequentially thresholded ridge regression on a SINDYc library
        (options ``library`` (default "control_affine"), ``degree`` (2), ``threshold``
        (0.01, on the RMS-scaled problem), ``alpha`` (1e-3), ``max_iter`` (20)).
        ``"mlp"``: the MLP of :func:`idcontrol.models.neural.fit_mlp` (its options).
    keep_clipped : bool, default False
    **options
        The residual kind's options (see ``residual``); validated by
        :class:`SparseResidualOptions` or as the MLP's.

    Returns
    -------
    ResidualModel
        ``info`` has the nominal model's description and the one-step RMS error of the
        nominal and of the corrected model on the training transitions.
    """
    common, options, sparse = residual_options(options)
    residual, nominal, nominal_params = common.residual, common.nominal, common.nominal_params
    t0 = time.perf_counter()
    trajs = as_trajectories(data)
    require_informative(trajs, "identify('residual')")
    first = trajs[0]
    f_n, description = _nominal_model(trajs, nominal, nominal_params)
    if (f_n.n_x, f_n.n_u) != (first.n_x, first.n_u) or not np.isclose(f_n.dt, first.dt, rtol=1e-9, atol=0):
        raise IncompatibleError(f"identify('residual'): nominal model has n_x={f_n.n_x}, n_u={f_n.n_u}, "
                                f"dt={f_n.dt:g}; the data has n_x={first.n_x}, n_u={first.n_u}, dt={first.dt:g}")
    X, U, Y = stack_transitions(trajs, common.keep_clipped)
    R = Y - f_n.predict(X, U)
    if not np.all(np.isfinite(R)):
        raise DataError("identify('residual'): the nominal model's prediction is not finite on the data")

    # A state the nominal model predicts to rounding (x+ = x + dt x_dot of the cart-pole)
    # is left alone: fitting its zero residual would only add noise, amplified by the
    # standardisation of a near-zero target.
    outputs = np.flatnonzero(np.sqrt(np.mean(R ** 2, axis=0)) >
                             1e-9 * np.maximum(np.sqrt(np.mean((Y - X) ** 2, axis=0)), 1e-300))
    kw = dict(dt=first.dt, n_x=first.n_x, n_u=first.n_u, state_names=first.state_names,
              input_names=first.input_names, outputs=outputs)
    if residual == "sparse":
        opts = {name: getattr(sparse, name) for name in _SPARSE_OPTIONS}
        terms = build_library(opts["library"], first.state_names, first.input_names, degree=opts["degree"])
        if X.shape[0] < len(terms):
            raise DataError(f"identify('residual'): the residual library has {len(terms)} features but only "
                            f"{X.shape[0]} usable transitions remain; record more data or lower degree=")
        check_custom_terms(terms, X, U)
        theta = features_numpy(terms, X, U)
        col, tgt = rms(theta), rms(R[:, outputs])
        coef = np.zeros((first.n_x, len(terms)))
        if outputs.size:
            coef[outputs] = stlsq(theta / col, R[:, outputs] / tgt, float(opts["threshold"]), float(opts["alpha"]),
                                  int(opts["max_iter"])) * tgt[:, None] / col[None, :]
        model = ResidualModel(f_n, "sparse", terms=terms, coefficients=coef, **kw)
        fit_info = {"n_terms": int(np.count_nonzero(coef)), "n_features": len(terms)}
    else:
        opts = validate_mlp_options("identify('residual')", {**MLP_DEFAULTS, **options})
        if outputs.size:
            net, fit_info = fit_standardized_mlp(np.hstack([X, U]), R[:, outputs], opts)
        else:
            net, fit_info = None, {}
        model = ResidualModel(f_n, "mlp", net=net, **kw)
    rms_nominal = np.sqrt(np.mean(R ** 2, axis=0))
    rms_model = np.sqrt(np.mean((Y - model.predict(X, U)) ** 2, axis=0))
    model.info = {"nominal": description, "residual": residual, **fit_info, "n_transitions": int(X.shape[0]),
                  "corrected_states": [first.state_names[i] for i in outputs],
                  "train_rms_nominal": rms_nominal.tolist(), "train_rms": rms_model.tolist(),
                  "options": {k: (v if isinstance(v, (int, float, str, bool, tuple)) else repr(v))
                              for k, v in opts.items()}}
    model.fit_time = time.perf_counter() - t0
    return model


fit_residual.check_options = residual_options   # its options checked without data


__all__ = ["fit_residual", "ResidualModel", "ResidualOptions", "SparseResidualOptions", "RESIDUALS",
           "residual_options"]
