"""SINDYc: sparse identification of nonlinear dynamics with control.

The continuous-time model is ``dx/dt = Xi @ theta(x, u)``: a sparse combination of
candidate features ``theta`` (a *library*) found by sequentially thresholded least
squares (the algorithm of pysindy's ``STLSQ``) on derivatives estimated by pysindy's
``FiniteDifference`` / ``SmoothedFiniteDifference``.  Prediction holds ``u`` over
one sampling period (zero-order hold) and integrates with fixed-step RK4.
``discrete=True`` fits the one-step map ``x_{k+1} = x_k + Xi @ theta(x_k, u_k)``
instead (the increment is regressed, see :func:`fit_sindyc`).

Every library term is a symbolic description (a product of factors such as
``theta^2`` or ``force cos(theta)``) that one evaluator turns into numpy arrays *and*
CasADi expressions (:mod:`idcontrol.models.sindy_library`), so the
CasADi step of a fitted model is rebuilt from the coefficients and the terms alone,
never by calling pysindy, and equals ``predict`` to rounding.  This module is the fit:
the regression rows, STLSQ and the choice of the threshold.

Choices that matter (and why):

* **Derivatives over the hold interval.**  The default ``finite_difference`` with
  ``fd_order=1`` is the forward difference ``(x_{k+1} - x_k) / dt``: under a
  zero-order hold this is *exactly* the mean derivative over ``[t_k, t_{k+1})``,
  during which only ``u_k`` acts.  The library is evaluated at the interval midpoint
  ``(x_k + x_{k+1}) / 2`` with ``u_k`` (the midpoint rule), so the identified vector
  field integrated by RK4 reproduces every recorded transition to ``O(dt^3)``,
  whatever discretisation produced the data: exact for the double-integrator cart,
  and the explicit-Euler cart-pole is matched too (the true cart-pole vector field
  integrated by RK4 misses the Euler plant by 9 % NRMSE on theta after 25 steps).
  Other stencils get the matching state and input the same way (see
  :func:`_continuous_rows`): central differences see ``(u_{k-1} + u_k) / 2``, not
  ``u_k``, and pairing them with ``u_k`` halves the cart's input gain.
* **Scaling before thresholding.**  Columns of the feature matrix and the targets
  are divided by their root-mean-square before STLSQ, so ``threshold`` is a fraction
  of each equation's scale and terms such as ``x^3`` on a cart at 30 m are not
  crushed; coefficients are mapped back afterwards.
* **Threshold chosen by cross-validation** (``threshold="auto"``, the default): small
  but decisive terms exist (the pole angle's effect on the cart's acceleration is
  0.7 % of its RMS under closed-loop excitation, yet dropping it triples the 25-step
  error), so any fixed threshold either keeps spurious terms or drops real ones on
  some data set.  The sparsest model whose blocked, multi-step validation error is
  within 10 % of the best is kept.
* **Control-affine default library of degree 2.**  Under a binary PRBS, ``u^2`` is
  constant and collinear with the bias, so the default library has no powers of
  ``u``; degree 2 keeps it small enough for a few hundred samples.
"""

from __future__ import annotations

import contextlib
import dataclasses
import inspect
import time
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from ..data import as_trajectories, require_informative
from ..errors import DataError, IncompatibleError, check_name, check_options
from .base import Model
from .sindy_library import (
    build_denominator,
    build_library,
    check_custom_terms,
    features_casadi,
    features_numpy,
)
from .sparse_regression import fit_coefficients

DIFFERENTIATIONS = ("finite_difference", "smoothed")


# --- the model ---------------------------------------------------------------------------------------

class SINDyCModel(Model):
    """A fitted SINDYc model.

    Attributes
    ----------
    coefficients_ : ndarray, shape (n_x, n_features)
        ``Xi``: row ``i`` is the equation of state ``i`` -- its time derivative, or its
        increment ``x_{k+1} - x_k`` when ``discrete`` -- in the units of the data.
    feature_names_ : list of str
        Names of the library terms, in the columns' order.
    discrete : bool
        True for ``x_{k+1} = x_k + Xi theta(x_k, u_k)``, False for ``dx/dt = Xi theta(x, u)``.
    substeps : int
        RK4 steps per sampling period (continuous models).
    denominator_coefficients_ : ndarray, shape (n_x, n_denominator)
        ``D`` of a rational model ``Xi theta / (1 + D g)`` (``denominator=``): row ``i``
        is the denominator of equation ``i`` over the terms ``denominator_names_``;
        zero columns (and no columns) without one.
    denominator_names_ : list of str
    """

    name = "sindyc"

    def __init__(self, terms, coefficients, *, discrete: bool, substeps: int, denominator_terms=(),
                 denominator_coefficients=None, **kwargs):
        super().__init__(**kwargs)
        self.denominator_terms = list(denominator_terms)
        n_den = len(self.denominator_terms)
        if denominator_coefficients is None:
            denominator_coefficients = np.zeros((self.n_x, n_den))
        self.denominator_coefficients_ = np.asarray(denominator_coefficients, dtype=float).reshape(self.n_x, n_den)
        self.denominator_names_ = [t.name for t in self.denominator_terms]
        self._den_active = np.flatnonzero(np.any(self.denominator_coefficients_ != 0, axis=0))
        self._den_terms = [self.denominator_terms[i] for i in self._den_active]
        self._den = self.denominator_coefficients_[:, self._den_active]
        self.terms = list(terms)
        self.coefficients_ = np.asarray(coefficients, dtype=float)
        self.feature_names_ = [t.name for t in self.terms]
        self.discrete = bool(discrete)
        self.substeps = int(substeps)
        # Only the active terms are evaluated when predicting (and exported to CasADi).
        self._active = np.flatnonzero(np.any(self.coefficients_ != 0, axis=0))
        self._active_terms = [self.terms[i] for i in self._active]
        self._xi = self.coefficients_[:, self._active]
        # Only the bias and degree-1 terms of x and u active: the field (and its RK4 step) is affine.
        self.is_linear = all(len(t.factors) <= 1 and t.np_fn is None and
                             all(k in ("x", "u") and p == 1 for k, _, p in t.factors)
                             for t in self._active_terms) and not self._den_terms

    # numpy -------------------------------------------------------------------------------------
    def _rhs(self, x, u):
        num = features_numpy(self._active_terms, x, u) @ self._xi.T
        if not self._den_terms:
            return num
        return num / (1.0 + features_numpy(self._den_terms, x, u) @ self._den.T)

    def _predict(self, x, u):
        if self.discrete:
            return x + self._rhs(x, u)
        h = self.dt / self.substeps
        for _ in range(self.substeps):
            k1 = self._rhs(x, u)
            k2 = self._rhs(x + 0.5 * h * k1, u)
            k3 = self._rhs(x + 0.5 * h * k2, u)
            k4 = self._rhs(x + h * k3, u)
            x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        return x

    # CasADi ------------------------------------------------------------------------------------
    def _casadi_rhs(self, x, u):
        import casadi as ca
        if not self._active_terms:
            return ca.DM.zeros(self.n_x, 1)
        num = ca.mtimes(ca.DM(self._xi), features_casadi(self._active_terms, x, u))
        if not self._den_terms:
            return num
        return num / (1.0 + ca.mtimes(ca.DM(self._den), features_casadi(self._den_terms, x, u)))

    def _casadi_expr(self, x, u):
        if self.discrete:
            return x + self._casadi_rhs(x, u)
        h = self.dt / self.substeps
        for _ in range(self.substeps):
            k1 = self._casadi_rhs(x, u)
            k2 = self._casadi_rhs(x + 0.5 * h * k1, u)
            k3 = self._casadi_rhs(x + 0.5 * h * k2, u)
            k4 = self._casadi_rhs(x + h * k3, u)
            x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        return x

    def rhs(self, x, u) -> np.ndarray:
        """``theta(x, u) @ Xi.T``: the vector field (continuous) or the increment (discrete).

        x (..., n_x), u (..., n_u) -> (..., n_x).
        """
        x, u = self._check_xu(x, u)
        lead = np.broadcast_shapes(x.shape[:-1], u.shape[:-1])
        xb = np.broadcast_to(x, lead + (self.n_x,)).reshape(-1, self.n_x)
        ub = np.broadcast_to(u, lead + (self.n_u,)).reshape(-1, self.n_u)
        return self._rhs(xb, ub).reshape(lead + (self.n_x,))

    def equations(self, precision: int = 3) -> str:
        """One line per state, e.g. ``(position)' = 1.000 velocity``.

        Continuous models print ``(x)'``, discrete ones ``(x)[k+1] = x + ...``; terms
        with a zero coefficient are left out.
        """
        lines = []
        lhs_fmt = "({})[k+1]" if self.discrete else "({})'"
        for i, state in enumerate(self.state_names):
            parts = [state] if self.discrete else []
            for c, fname in zip(self.coefficients_[i], self.feature_names_):
                if c == 0:
                    continue
                mag = f"{abs(c):.{precision}f}" + ("" if fname == "1" else f" {fname}")
                if not parts:
                    parts.append(("-" if c < 0 else "") + mag)
                else:
                    parts.append(("- " if c < 0 else "+ ") + mag)
            rhs = " ".join(parts) if parts else "0"
            den = [f"{'-' if c < 0 else '+'} {abs(c):.{precision}f} {n}"
                   for c, n in zip(self.denominator_coefficients_[i], self.denominator_names_) if c != 0]
            if den:
                rhs = f"({rhs}) / (1 {' '.join(den)})"
            lines.append(f"{lhs_fmt.format(state)} = {rhs}")
        return "\n".join(lines)


# --- fitting ------------------------------------------------------------------------------------------

# STLSQ parameters idcontrol sets itself and does not pass through.
_STLSQ_OWNED = {"self", "threshold", "alpha", "max_iter", "copy_X", "unbias"}


@dataclass(frozen=True)
class _Rows:
    theta_x: np.ndarray  # states at which the library is evaluated, (N, n_x)
    u: np.ndarray        # inputs, (N, n_u)
    target: np.ndarray   # derivative (continuous) or increment x_{k+1} - x_k (discrete), (N, n_x)
    k: np.ndarray        # sample index of each row in its trajectory, (N,)


def _contaminated(diff_fn, n_samples, clipped, tol=1e-9):
    """Rows of a linear time operator that use data across a clipped transition.

    A step at the clipped transition ``j`` (1 up to sample ``j``, 0 after) is invisible
    to a derivative stencil (smoothed or not) lying on one side of ``j`` -- its weights
    sum to zero -- and seen by any stencil straddling it.
    """
    idx = np.flatnonzero(clipped)
    if idx.size == 0:
        return np.zeros(n_samples, dtype=bool)
    steps = (np.arange(n_samples)[:, None] <= idx[None, :]).astype(float)
    return np.any(np.abs(np.nan_to_num(diff_fn(steps))) > tol, axis=1)


def _continuous_rows(tr, differentiation, fd_order, smoother_window, keep_clipped) -> _Rows:
    """Derivative rows of one trajectory: target ``D x`` and the library's ``(x, u)``.

    ``D`` is a linear stencil (optionally after a Savitzky-Golay smoother).  Applied to
    the running integral of the zero-order-hold input, ``U(t_k) = sum_{j<k} u_j dt``, it
    gives exactly the input that ``D x`` responds to (``u_k`` for the forward difference,
    ``(u_{k-1} + u_k) / 2`` for the central one, a smoothed ``u`` for ``smoothed``); the
    same applied to the trapezoidal integral of ``x`` gives the matching state (the
    interval midpoint for the forward difference).  For a linear plant ``D x = A (D X) +
    B (D U)`` then holds whatever the stencil; mixing a smoothed ``D x`` with the raw
    ``u`` instead biases input gains toward zero (0.29 instead of 1 on the PRBS cart).
    """
    import pysindy as ps
    x, n, dt = tr.x, tr.n_steps, tr.dt
    if differentiation == "finite_difference":
        fd = ps.FiniteDifference(order=fd_order, drop_endpoints=True)
    else:
        if smoother_window > n + 1:
            raise DataError(f"identify('sindyc'): smoother_window={smoother_window} is longer than a "
                            f"trajectory ({n + 1} samples); pass a smaller smoother_window=")
        # A fresh dict each time: pysindy stores and mutates smoother_kws (a mutable default).
        kws = {"window_length": smoother_window, "polyorder": min(3, smoother_window - 1)}
        fd = ps.SmoothedFiniteDifference(smoother_kws=kws, order=fd_order, drop_endpoints=True)
    if n + 1 < fd.n_stencil:
        raise DataError(f"identify('sindyc'): a trajectory has {n + 1} samples, fewer than the "
                        f"{fd.n_stencil}-point finite-difference stencil (fd_order={fd_order})")
    x_int = np.concatenate([np.zeros((1, tr.n_x)), np.cumsum(0.5 * dt * (x[:-1] + x[1:]), axis=0)])
    u_int = np.concatenate([np.zeros((1, tr.n_u)), np.cumsum(dt * tr.u, axis=0)])
    # One call on all columns, so that every column sees the same stencil.
    d = np.asarray(fd(np.hstack([x, x_int, u_int]), dt), dtype=float)
    xdot, x_feat, u_feat = d[:, :tr.n_x], d[:, tr.n_x:2 * tr.n_x], d[:, 2 * tr.n_x:]
    keep = np.all(np.isfinite(d), axis=1)  # ends where the stencil does not fit
    if not keep_clipped:
        keep &= ~_contaminated(lambda z: fd(z, dt), n + 1, tr.clipped)
    return _Rows(x_feat[keep], u_feat[keep], xdot[keep], np.flatnonzero(keep))


@dataclass(frozen=True, eq=False)
class SINDyCOptions:
    """Options of ``identify("sindyc")``: the fields are the keyword options of :func:`fit_sindyc`.

    ``stlsq_options`` holds the ``pysindy.STLSQ`` parameters passed through (given to
    :func:`fit_sindyc` as top-level keywords).  Values are validated on construction
    (:class:`~idcontrol.errors.DataError`, or :class:`~idcontrol.errors.IncompatibleError`
    for a combination that does not apply, judged against the defaults).
    """

    where: ClassVar[str] = "identify('sindyc')"

    library: Any = "control_affine"
    degree: int = 2
    include_bias: bool = True
    n_frequencies: int = 1
    threshold: Any = "auto"
    alpha: float = 0.05
    max_iter: int = 20
    differentiation: str = "finite_difference"
    fd_order: int = 1
    smoother_window: int = 9
    discrete: bool = False
    substeps: int = 1
    keep_clipped: bool = False
    optimizer: Any = None
    unbias: bool = True
    angle: Any = None
    denominator: Any = None
    stlsq_options: dict = field(default_factory=dict)

    def __post_init__(self):
        if not isinstance(self.stlsq_options, dict):
            raise DataError(f"{self.where}: stlsq_options: expected a dict, received "
                            f"{type(self.stlsq_options).__name__}")
        opts = {k: getattr(self, k) for k in _own_fields()}
        given = {k for k, v in opts.items() if not _is_default(v, _DEFAULTS[k])}
        _validate(opts, given, self.stlsq_options)
        for k, v in opts.items():
            object.__setattr__(self, k, v)


def _own_fields() -> tuple[str, ...]:
    return tuple(f.name for f in dataclasses.fields(SINDyCOptions) if f.name != "stlsq_options")


def _is_default(value, default) -> bool:
    if value is default:
        return True
    if isinstance(value, (np.ndarray, list, tuple)) or type(value) is not type(default):
        return False
    return bool(value == default)


def sindyc_options(options: dict) -> SINDyCOptions:
    """The keyword options of ``identify("sindyc")`` checked (names and values) as :class:`SINDyCOptions`.

    The keys that are not its own fields must be other parameters of ``pysindy.STLSQ``
    (they become ``stlsq_options``); any other key raises :class:`~idcontrol.errors.OptionError`.
    """
    own = _own_fields()
    stlsq_params: set[str] = set()
    if set(options) - set(own):
        import pysindy as ps  # heavy: only for an option that is not SINDYc's own

        stlsq_params = set(inspect.signature(ps.STLSQ.__init__).parameters) - _STLSQ_OWNED
    check_options(SINDyCOptions.where, options, set(own) | stlsq_params)
    passthrough = {k: v for k, v in options.items() if k in stlsq_params}
    return SINDyCOptions(**{k: v for k, v in options.items() if k in own}, stlsq_options=passthrough)


def fit_sindyc(data, **options) -> SINDyCModel:
    """Identify a SINDYc model (``identify("sindyc", data, **options)``).

    Parameters
    ----------
    data : Trajectory or list of Trajectory
        Derivatives are computed per trajectory; transitions flagged ``clipped`` (and
        derivative rows whose stencil crosses one) are left out unless ``keep_clipped``.
    library : str, custom term or list, default "control_affine"
        ``"identity"`` (states and inputs), ``"polynomial"`` (all monomials of (x, u) up
        to ``degree``), ``"control_affine"`` (monomials in x up to ``degree`` plus u times
        monomials in x up to ``degree - 1``), ``"fourier"``/``"trig"`` (sin and cos of
        ``1..n_frequencies`` times each state), ``"circle"`` (the trigonometric
        monomials ``cos^j``, ``sin cos^j``, ``j <= degree``, of the ``angle`` state, times 1,
        every other state, its square and every input: a mechanical system whose angle
        covers the circle, such as the swinging-up cart-pole), a custom term ``(name, numpy_fn,
        casadi_fn)`` with ``numpy_fn(x (N, n_x), u (N, n_u)) -> (N,)`` and
        ``casadi_fn(x, u) -> scalar``, or a list combining these.
    degree : int, default 2
        Polynomial degree of ``"polynomial"`` and ``"control_affine"``; highest power
        of ``cos`` in ``"circle"``.
    angle : str or int, optional
        The angle state of ``"circle"`` (a state name or index); default the state
        named ``"theta"``.
    denominator : str, custom term or list, optional
        Fit a rational model ``dx_i/dt = Xi_i theta / (1 + D_i g)``, with ``g`` these
        terms (the ``library=`` forms; ``"circle"`` is the angle's trigonometric
        monomials alone; constants are dropped).  The denominator is multiplied out,
        ``dx_i/dt = Xi_i theta - dx_i/dt D_i g``, and each equation is one sparse
        regression in ``(Xi_i, D_i)``.  Mechanical systems whose inertia depends on the
        configuration are rational (the cart-pole's accelerations have the denominator
        ``4/3 - m cos^2(theta) / (M + m)``).  Default None: ``Xi theta``.
    include_bias : bool, default True
        Constant term in the polynomial libraries.
    n_frequencies : int, default 1
        Frequencies of the ``"fourier"`` library.
    threshold : "auto", float or sequence of float, default "auto"
        STLSQ threshold on the *scaled* problem (features and targets divided by their
        RMS): a term is dropped when its scaled coefficient is below it.  ``"auto"``
        picks one of (0, 5e-4, 1e-3, 2e-3, 5e-3, 0.01, 0.02, 0.05, 0.1) by blocked
        cross-validation of 10-step predictions (each trajectory cut in 3 blocks; the
        sparsest model within 10 % of the best error wins); a sequence is searched the
        same way.  The choice and the scores are in ``model.info``.
    alpha : float, default 0.05
        Ridge penalty of STLSQ on the scaled problem (before the unbiasing refit).
    max_iter : int, default 20
        STLSQ iterations.
    unbias : bool, default True
        Refit the selected terms by ordinary least squares.
    differentiation : {"finite_difference", "smoothed"}, default "finite_difference"
        pysindy ``FiniteDifference`` or ``SmoothedFiniteDifference`` (Savitzky-Golay,
        for noisy measurements).
    fd_order : int, default 1
        Accuracy order of the stencil; 1 is the forward difference over each hold
        interval with the library at the interval midpoint (see the module docstring).
    smoother_window : int, default 9
        Savitzky-Golay window (samples, odd) of ``"smoothed"``.
    discrete : bool, default False
        Fit the one-step map ``x_{k+1} = x_k + Xi theta(x_k, u_k)`` instead of a vector
        field.  The increment ``x_{k+1} - x_k`` is regressed: thresholded against
        ``x_{k+1}`` itself (dominated by ``x_k``) every dynamic term looks negligible.
    substeps : int, default 1
        RK4 steps per sampling period for prediction (continuous models).
    keep_clipped : bool, default False
        Also use transitions where the plant hit a limit.
    optimizer : object, optional
        A pysindy optimizer (``fit(theta, y)`` then ``coef_`` of shape (n_x,
        n_features)) applied to the scaled problem instead of STLSQ; it is copied, not
        fitted in place.  Cannot be combined with ``threshold``, ``alpha``, ``max_iter``.
    **stlsq_options
        Any other ``pysindy.STLSQ`` parameter (``ridge_kw``, ``sparse_ind``,
        ``initial_guess``, ``normalize_columns``, ``verbose``): the regression then runs
        pysindy's STLSQ with them passed through.  Other keys raise
        :class:`~idcontrol.errors.OptionError`.

    Returns
    -------
    SINDyCModel
        ``fit_time`` excludes the one-off import of pysindy.
    """
    import pysindy as ps  # noqa: F401 -- heavy import, kept out of the timed fit

    options_ = sindyc_options(options)
    t0 = time.perf_counter()
    opts = {k: getattr(options_, k) for k in _own_fields()}
    passthrough = options_.stlsq_options

    trajs = as_trajectories(data)
    require_informative(trajs, SINDyCOptions.where)
    first = trajs[0]
    terms = build_library(opts["library"], first.state_names, first.input_names, degree=opts["degree"],
                          include_bias=opts["include_bias"], n_frequencies=opts["n_frequencies"], angle=opts["angle"])
    den_terms = [] if opts["denominator"] is None else build_denominator(
        opts["denominator"], first.state_names, first.input_names, degree=opts["degree"], angle=opts["angle"])
    parts = [_regression_rows(tr, opts) for tr in trajs]
    X, U, Y = (np.concatenate([getattr(p, f) for p in parts]) for f in ("theta_x", "u", "target"))
    n_rows, n_feat = X.shape[0], len(terms) + len(den_terms)
    if n_rows < n_feat:
        raise DataError(f"identify('sindyc'): the library has {n_feat} features but only {n_rows} usable "
                        f"transitions remain (of {sum(tr.n_steps for tr in trajs)} recorded; clipped ones and "
                        f"trajectory ends are left out); record more data or use a smaller library "
                        f"(library='identity', or a lower degree)")
    check_custom_terms(terms + den_terms, X, U)
    theta = features_numpy(terms, X, U)
    G = features_numpy(den_terms, X, U) if den_terms else None
    if not np.all(np.isfinite(theta)) or (G is not None and not np.all(np.isfinite(G))):
        both = np.hstack([theta, G]) if G is not None else theta
        bad = sorted({(terms + den_terms)[j].name for j in np.flatnonzero(~np.all(np.isfinite(both), axis=0))})
        raise DataError(f"identify('sindyc'): library terms {bad} are not finite on the data")
    n_num = len(terms)

    def make_model(coef, info=None):
        return SINDyCModel(terms, coef[:, :n_num], discrete=opts["discrete"], substeps=opts["substeps"],
                           denominator_terms=den_terms, denominator_coefficients=coef[:, n_num:], dt=first.dt,
                           n_x=first.n_x, n_u=first.n_u, state_names=first.state_names,
                           input_names=first.input_names, info=info)

    info = {}
    threshold = opts["threshold"]
    if not isinstance(threshold, float):
        grid = _AUTO_THRESHOLDS if isinstance(threshold, str) else tuple(threshold)
        threshold, info["threshold_scores"] = _select_threshold(grid, trajs, parts, theta, Y, opts,
                                                                passthrough, make_model, G)
    members = []
    coef = fit_coefficients(theta, Y, G, threshold, opts, passthrough, members)

    resid = Y - make_model(coef)._rhs(X, U) if G is not None else Y - theta @ coef.T
    ss_tot = np.maximum(np.sum((Y - Y.mean(0)) ** 2, axis=0), 1e-300)
    info.update({"threshold": threshold, "n_rows": int(n_rows), "n_features": n_feat,
                 "n_terms": int(np.count_nonzero(coef)), "r2": (1.0 - np.sum(resid ** 2, axis=0) / ss_tot).tolist(),
                 "options": {k: (v if isinstance(v, (int, float, str, bool, type(None))) else repr(v))
                             for k, v in opts.items()}})
    empty = [first.state_names[i] for i in np.flatnonzero(~np.any(coef != 0, axis=1))]
    if empty and not opts["discrete"]:
        info["empty_equations"] = empty
    model = make_model(coef, info)
    model.fit_time = time.perf_counter() - t0
    # the models of an ensembling optimizer, in data units (fit_sindyc_members makes them members)
    model.ensemble_coefficients_ = tuple(members)
    return model


#: the STLSQ settings an ensemble's inner optimizer takes from identify's options
_INNER_STLSQ = ("threshold", "alpha", "max_iter", "unbias")


def fit_sindyc_members(nominal: SINDyCModel, data, options: dict, n_models: int, seed: int, *,
                       library: bool = False) -> list[SINDyCModel]:
    """The members of a SINDYc ensemble by pysindy's ``EnsembleOptimizer`` (``identify(..., ensemble_method=)``).

    pysindy's ensembling wraps STLSQ at the nominal model's threshold (the one
    ``threshold="auto"`` chose on all the data) and refits it ``n_models`` times on the same
    regression rows as the nominal fit: bagged with replacement (``library=False``, E-SINDy) or
    with one randomly chosen library term dropped per model (``library=True``).

    Parameters
    ----------
    nominal : SINDyCModel
        The model fitted on all of ``data`` with ``options``.
    data : list of Trajectory
    options : dict
        The options ``nominal`` was fitted with.
    n_models : int
    seed : int
        Seeds numpy's global generator, which pysindy's ensembling draws from, for the fit
        only (the state is restored after it).
    library : bool

    Returns
    -------
    list of SINDyCModel
    """
    import pysindy as ps
    where = f"identify('sindyc', ensemble={n_models}, ensemble_method={'library' if library else 'bagging'!r})"
    for name in ("optimizer", "denominator"):
        if options.get(name) is not None:
            raise IncompatibleError(f"{where}: pysindy's ensembling wraps the default STLSQ of a model without a "
                                    f"denominator; {name}= does not apply (use ensemble_method='bootstrap')")
    stlsq_params = set(inspect.signature(ps.STLSQ.__init__).parameters) - _STLSQ_OWNED
    inner = {k: options[k] for k in _INNER_STLSQ[1:] if k in options}
    inner.update({k: v for k, v in options.items() if k in stlsq_params})
    rest = {k: v for k, v in options.items() if k not in inner and k != "threshold"}
    threshold = float(nominal.info["threshold"])
    stlsq_opt = ps.STLSQ(threshold=threshold, alpha=inner.pop("alpha", _DEFAULTS["alpha"]),
                         max_iter=inner.pop("max_iter", _DEFAULTS["max_iter"]),
                         unbias=inner.pop("unbias", _DEFAULTS["unbias"]), **inner)
    opt = ps.EnsembleOptimizer(stlsq_opt, bagging=not library, library_ensemble=library, n_models=n_models)
    with numpy_global_seed(seed):
        fitted = fit_sindyc(data, optimizer=opt, **rest)
    return [SINDyCModel(fitted.terms, coef, discrete=fitted.discrete, substeps=fitted.substeps, dt=fitted.dt,
                        n_x=fitted.n_x, n_u=fitted.n_u, state_names=fitted.state_names,
                        input_names=fitted.input_names, info={"member": j, "threshold": threshold})
            for j, coef in enumerate(fitted.ensemble_coefficients_)]


@contextlib.contextmanager
def numpy_global_seed(seed: int):
    """Seed numpy's global generator inside the block and restore its state after it.

    pysindy's ``EnsembleOptimizer`` draws its resamples from ``np.random`` and takes no
    generator; this makes it follow ``ensemble_seed`` without changing the state anyone else
    sees.
    """
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(state)


_DEFAULTS = {"library": "control_affine", "degree": 2, "include_bias": True, "n_frequencies": 1,
             "threshold": "auto", "alpha": 0.05, "max_iter": 20, "differentiation": "finite_difference",
             "fd_order": 1, "smoother_window": 9, "discrete": False, "substeps": 1, "keep_clipped": False,
             "optimizer": None, "unbias": True, "angle": None, "denominator": None}
#: Candidate thresholds of ``threshold="auto"`` (scaled problem), from dense to sparse.
_AUTO_THRESHOLDS = (0.0, 0.0005, 0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1)
_CV_FOLDS = 3
_CV_HORIZON = 10
# A sparser model is preferred while its validation error is within this factor of the best.
_CV_TOLERANCE = 1.1


def _regression_rows(tr, opts) -> _Rows:
    if opts["discrete"]:
        # Regress the increment x_{k+1} - x_k: thresholding then compares each term with the
        # change per step; against x_{k+1} itself (dominated by x_k) every dynamic term looks
        # negligible (on the cart the dt * velocity term of the position is dropped).
        keep = np.ones(tr.n_steps, bool) if opts["keep_clipped"] else ~tr.clipped
        return _Rows(tr.x[:-1][keep], tr.u[keep], (tr.x[1:] - tr.x[:-1])[keep], np.flatnonzero(keep))
    return _continuous_rows(tr, opts["differentiation"], opts["fd_order"], opts["smoother_window"],
                            opts["keep_clipped"])


def _select_threshold(grid, trajs, parts, theta, Y, opts, passthrough, make_model, G=None):
    """Pick the STLSQ threshold by blocked cross-validation of multi-step predictions.

    Each trajectory is cut into ``_CV_FOLDS`` contiguous blocks; for each fold the
    model is fitted without the rows of that block (and a margin for the stencil) and
    predicts ``_CV_HORIZON`` steps ahead from every state of the block, replaying the
    recorded inputs.  The score is the RMS error normalised by each state's standard
    deviation.  The largest threshold (the sparsest model) within ``_CV_TOLERANCE`` of
    the best score wins: a fixed threshold either keeps spurious terms or drops small
    terms that decide multi-step predictions (the theta coupling of the cart-pole's
    cart acceleration is 0.7 % of its RMS under closed-loop excitation).
    """
    grid = tuple(sorted(float(t) for t in grid))
    if not grid or any(not np.isfinite(t) or t < 0 for t in grid):
        raise DataError(f"identify('sindyc'): threshold: expected 'auto', a number >= 0 or a list of them, "
                        f"received {grid!r}")
    if len(grid) == 1:
        return grid[0], {}
    x_std = np.concatenate([tr.x for tr in trajs]).std(axis=0)
    x_std = np.where(x_std > 0, x_std, 1.0)
    shortest = min(tr.n_steps for tr in trajs)
    horizon = max(1, min(_CV_HORIZON, shortest // (2 * _CV_FOLDS)))
    margin = 2 + (opts["fd_order"] + opts["smoother_window"] if not opts["discrete"] else 0)
    row_traj = np.concatenate([np.full(len(p.k), i) for i, p in enumerate(parts)])
    row_k = np.concatenate([p.k for p in parts])
    sq_err = np.zeros(len(grid))
    n_err = 0
    for fold in range(_CV_FOLDS):
        blocks = []
        test_rows = np.zeros(len(row_k), dtype=bool)
        for i, tr in enumerate(trajs):
            a = fold * tr.n_steps // _CV_FOLDS
            b = (fold + 1) * tr.n_steps // _CV_FOLDS
            blocks.append((tr, a, b))
            test_rows |= (row_traj == i) & (row_k >= a - margin) & (row_k < b + margin)
        if np.count_nonzero(~test_rows) < theta.shape[1]:
            return _DEFAULT_FIXED_THRESHOLD, {"skipped": "too few rows to cross-validate"}
        # Every validation window of the fold, batched: start states, input sequences, targets.
        x0, u_win, x_win = [], [], []
        for tr, a, b in blocks:
            st = np.array([s for s in range(a, b - horizon + 1)
                           if opts["keep_clipped"] or not tr.clipped[s:s + horizon].any()], dtype=int)
            if st.size:
                win = st[:, None] + np.arange(horizon)[None, :]
                x0.append(tr.x[st])
                u_win.append(tr.u[win])
                x_win.append(tr.x[win + 1])
        if not x0:
            continue
        x0, u_win, x_win = np.concatenate(x0), np.concatenate(u_win), np.concatenate(x_win)
        n_err += x_win.size
        for j, thr in enumerate(grid):
            model = make_model(fit_coefficients(theta[~test_rows], Y[~test_rows],
                                                 None if G is None else G[~test_rows], thr, opts, passthrough))
            x = x0
            with np.errstate(all="ignore"):  # a diverging candidate scores inf
                for h in range(horizon):
                    x = model.predict(x, u_win[:, h])
                    e = (x - x_win[:, h]) / x_std
                    sq = np.sum(e * e)
                    sq_err[j] += sq if np.isfinite(sq) else np.inf
    if n_err == 0:
        return _DEFAULT_FIXED_THRESHOLD, {"skipped": "no validation windows"}
    scores = np.sqrt(sq_err / n_err)
    best = np.min(scores)
    ok = np.flatnonzero(scores <= _CV_TOLERANCE * best + 1e-9)
    chosen = grid[int(ok.max())]
    return chosen, {f"{t:g}": float(sc) for t, sc in zip(grid, scores)}


_DEFAULT_FIXED_THRESHOLD = 0.002


def _validate(opts, given, passthrough):
    def _int(name, minimum):
        v = opts[name]
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < minimum:
            raise DataError(f"identify('sindyc'): {name}: expected an int >= {minimum}, received {v!r}")
        opts[name] = int(v)

    def _float(name):
        v = opts[name]
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) or not np.isfinite(v) or v < 0:
            raise DataError(f"identify('sindyc'): {name}: expected a finite number >= 0, received {v!r}")
        opts[name] = float(v)

    _int("degree", 1)
    _int("n_frequencies", 1)
    _int("max_iter", 1)
    _int("fd_order", 1)
    _int("smoother_window", 3)
    _int("substeps", 1)
    thr = opts["threshold"]
    if isinstance(thr, str):
        if thr != "auto":
            raise DataError(f"identify('sindyc'): threshold: expected 'auto', a number >= 0 or a list of them, "
                            f"received {thr!r}")
    elif isinstance(thr, (list, tuple, np.ndarray)):
        opts["threshold"] = tuple(thr)
    else:
        _float("threshold")
    _float("alpha")
    check_name("differentiation", opts["differentiation"], DIFFERENTIATIONS)
    if opts["differentiation"] == "smoothed" and opts["smoother_window"] % 2 == 0:
        raise DataError(f"identify('sindyc'): smoother_window: expected an odd window, "
                        f"received {opts['smoother_window']}")
    for name in ("include_bias", "discrete", "keep_clipped", "unbias"):
        if not isinstance(opts[name], (bool, np.bool_)):
            raise DataError(f"identify('sindyc'): {name}: expected True or False, received {opts[name]!r}")
    if opts["discrete"] and ({"differentiation", "fd_order", "smoother_window", "substeps"} & set(given)):
        raise IncompatibleError("identify('sindyc'): discrete=True regresses x[k+1] directly; "
                                "differentiation, fd_order, smoother_window and substeps do not apply")
    opt = opts["optimizer"]
    if opt is not None:
        if not hasattr(opt, "fit"):
            raise DataError(f"identify('sindyc'): optimizer: expected a pysindy optimizer (with fit and coef_), "
                            f"received {type(opt).__name__}")
        clash = sorted(({"threshold", "alpha", "max_iter", "unbias"} & set(given)) | set(passthrough))
        if clash:
            raise IncompatibleError(f"identify('sindyc'): {', '.join(clash)} configure the default STLSQ; "
                                    "set them on the optimizer= you pass instead")
        opts["threshold"] = float("nan")  # the optimizer brings its own; no threshold search


fit_sindyc.check_options = sindyc_options   # its options checked without data


__all__ = ["fit_sindyc", "fit_sindyc_members", "SINDyCModel", "SINDyCOptions", "sindyc_options"]
