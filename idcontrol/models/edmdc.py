"""EDMDc (Koopman with control): a model linear in lifted observables, fitted by least squares.

EDMDc (:func:`fit_edmdc`) regresses snapshot pairs ``(x_k, u_k) -> x_{k+1}`` on a
lifting ``z = [x; g(x)]`` of observables (:mod:`idcontrol.models.observables`), so that

    z_{k+1} = A z_k + B u_k,    x_k = C z_k.

The lifting is built here (numpy and an identical CasADi expression, so the lifted
model can go into an optimal control problem; pykoopman's ``Polynomial`` observable is
broken with scikit-learn >= 1.2 and its observables have no CasADi form) and the lifted
least-squares problem is solved here too, with ``scipy.linalg.lstsq`` on column-scaled
regressors and an optional ridge penalty.  pykoopman's ``EDMDc`` regressor gives the
same ``[A B]`` on these liftings (the tests check it), but it solves the normal
equations (squared condition number: agreement drops to ~1e-5 with 50 RBFs), has no
regularisation, inverts the eigenvector matrix of ``A`` as a side effect (fails for
defective ``A``) and costs a torch import.

With measurement noise the lifted regressors are noisy and least squares is biased
(errors in variables).  ``method="iv"`` (instrumental variables with lagged snapshots),
``"tls"`` and ``"fb"`` (DMDc's total-least-squares and forward-backward regressions,
:mod:`idcontrol.models.dmdc`, on the lifted pairs) remove that bias.  ``denoise="rts"``
shrinks it at its source: the states are replaced by Rauch-Tung-Striebel smoothed ones
(:mod:`idcontrol.models.smoothing`) before they are lifted, the smoother's model and noise
covariances estimated from the same data and refined over ``denoise_passes``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import scipy.linalg

from ..data import stack_transitions
from ..errors import (
    DataError,
    IncompatibleError,
    ModelError,
    ShapeError,
    check_bool,
    check_int,
    check_name,
    check_positive,
)
from .base import LiftedLinearModel, check_data_for_model, options_check, options_from, training_snapshots
from .dmdc import _dmdc_fb, _dmdc_tls, check_noise_std
from .observables import Lifting, build_lifting
from .smoothing import noise_covariances, rts_smooth, savgol_smooth, second_difference_noise_std

__all__ = ["EDMDcModel", "EDMDcOptions", "fit_edmdc"]


class EDMDcModel(LiftedLinearModel):
    """EDMDc: ``z = lift(x) = [x; g(x)]``, ``z+ = A z + B u``, ``x = C z``.

    The state comes first in ``z``, so ``C = [I 0]`` selects it.  ``predict`` re-lifts
    every step (``C (A lift(x) + B u)``); :meth:`simulate_lifted` runs the linear
    recursion in ``z`` (what a Koopman MPC predicts).

    Attributes
    ----------
    A : ndarray, shape (n_z, n_z)
    B : ndarray, shape (n_z, n_u)
    C : ndarray, shape (n_x, n_z)
    lifting : Lifting
        The observables (names, numpy and CasADi functions).
    observable_names : tuple of str
        Names of the ``n_z`` lifted coordinates.
    """

    name = "edmdc"

    def __init__(self, A, B, lifting: Lifting, *, dt: float, **kwargs):
        n_x = lifting.n_x
        n_z = lifting.n_z
        C = np.hstack([np.eye(n_x), np.zeros((n_x, n_z - n_x))])
        super().__init__(A, B, C, dt=dt, n_x=n_x, n_u=np.shape(B)[1], **kwargs)
        self.lifting = lifting

    @property
    def observable_names(self) -> tuple[str, ...]:
        return self.lifting.names

    def _lift(self, x):
        return self.lifting(x)

    def _casadi_lift(self, x):
        return self.lifting.casadi(x)

    def equations(self) -> str:
        lines = [f"EDMDc: z = lift(x) with {self.n_z} observables, z[k+1] = A z[k] + B u[k], x = C z",
                 "observables: " + ", ".join(self.observable_names)]
        names = self.observable_names
        for i, state in enumerate(self.state_names):
            terms = [f"{self.A[i, j]:+.4g} {names[j]}" for j in range(self.n_z) if abs(self.A[i, j]) > 1e-10]
            terms += [f"{self.B[i, j]:+.4g} {u}" for j, u in enumerate(self.input_names) if abs(self.B[i, j]) > 1e-10]
            lines.append(f"{state}[k+1] = " + " ".join(terms))
        return "\n".join(lines)


# --------------------------------------------------------------------------------------


#: smoothers of ``denoise=``
_DENOISERS = ("rts", "savgol")
#: default ``denoise_passes``: on the pendulum at noise 0.05 (20 seeds) 1 pass keeps the pole up
#: in 75 %, 2 and 3 passes in 100 % (docs/robustness.md)
_DENOISE_PASSES = 3
#: default ``savgol_window``, samples
_SAVGOL_WINDOW = 15


@dataclass(frozen=True, eq=False)
class EDMDcOptions:
    """Options of ``identify("edmdc")`` (see :func:`fit_edmdc`).

    Attributes
    ----------
    observables : str, tuple or list
        ``"auto"`` (default): for each angle state q (name containing theta, angle,
        phi or psi) with rate w (``<q>_dot``): sin q, cos q and the centripetal term
        w^2 sin q; the state alone when there is no angle.  Measured on closed-loop
        cart-pole data (angles up to 16 deg, 3 splits): 18 % lower one-step and 17 %
        lower 25-step error than DMDc, as good as "trig" re-lifted and the best of
        "trig", "trig_products", degree-2 polynomials and RBFs for the lifted
        recursion (Koopman MPC).  The remaining error is mostly the input term
        ``u cos(theta)``, which EDMDc's ``B u`` cannot represent.
        ``"trig_products"``: sin q cos q, w^2 sin q, w^2 sin q cos q (the terms of
        rigid-body dynamics with a revolute joint).
        ``"rbf"``: ``n_centers`` radial basis functions of the standardised state.
        ``"polynomial"``: all monomials of degree 2..``degree`` of ``poly_states``.
        ``"trig"``: sin and cos of ``trig_states``.  ``"state"``: nothing extra.
        A custom ``(name, numpy_fn, casadi_fn)`` with ``numpy_fn(x (N, n_x)) -> (N,)``
        and ``casadi_fn(x (n_x,)) -> scalar`` (checked to agree on the data).
        A list combines any of these, e.g. ``["trig", "rbf"]``.
    n_centers : int
        Number of RBF centres (default 20).
    rbf_width : float, optional
        Kernel width in standardised units (states divided by their std); default the
        median distance between centres.
    rbf_kernel : {"gauss", "thinplate"}
        ``exp(-r^2 / (2 w^2))`` or ``(r/w)^2 log(r/w)``.
    centers : {"kmeans", "random"}
        Centres by seeded k-means++ on the training states, or a random subset of them.
    seed : int or None
        Seeds the choice of the centres.
    degree : int
        Highest total degree of ``"polynomial"`` (>= 2).
    poly_states, trig_states : sequence of str or int, optional
        States the polynomial / trigonometric observables use (default: all states /
        the angle states).
    ridge : float
        Tikhonov weight (>= 0) per sample on the scaled regression coefficients.
    keep_clipped : bool
        Keep transitions where the plant hit a limit (default False).
    method : {"lstsq", "iv", "tls", "fb"}
        ``"lstsq"`` (default): least squares (with ``ridge``).  ``"iv"``: instrumental
        variables (two-stage least squares, the lagged snapshots ``[z_{k-1}, u_{k-1},
        z_{k-2}, u_{k-2}]`` as instruments): consistent under white measurement noise
        through any observables and with closed-loop inputs; the best of these four
        on the pendulum under noise (``docs/robustness.md``: 100 % at noise 0.01, 65 %
        at 0.05, against 15 % and 0 % for least squares; ``denoise="rts"`` does
        better).  ``"tls"``: total least squares on the lifted snapshot pairs
        ``[Z U] -> Z+`` with the inputs known exactly (DMDc's mixed LS-TLS), each
        lifted coordinate whitened by the noise it receives from noise on the state
        (first-order propagation through the observables' Jacobian).  ``"fb"``: forward-backward DMD on the lifted
        snapshots.  Both remove the bias measurement noise gives least squares
        (errors in variables: the regressors ``Z`` are noisy), but TLS assumes
        independent equal noise in every whitened coordinate, which the observables'
        noise is not (on the pendulum it does worse than least squares at 5 % noise).
        ``ridge`` applies to ``"lstsq"`` only.
    noise_std : array-like, shape (n_x,), optional
        ``method="tls"`` only: relative measurement-noise level of each *state* (only
        ratios matter, all > 0); default equal in the units of the data.  The noise of
        each lifted coordinate follows from it.
    denoise : {None, "rts", "savgol"}
        Smooth the measured states before they are lifted, so the regressors carry less
        noise (the errors-in-variables bias shrinks with the noise variance); ``method``
        then fits the smoothed snapshots.  ``None`` (default): the data as measured.
        ``"rts"``: a Rauch-Tung-Striebel smoother of each trajectory
        (:func:`~idcontrol.models.smoothing.rts_smooth`), first on DMDc's total-least-
        squares model (unbiased under noise; whitened by the second-difference noise
        estimate of each state), then on the EDMDc model fitted to the previous pass's
        smoothed states (the extended smoother on its one-step map).  Each pass
        estimates the measurement and process noise from the data and that pass's model
        (:func:`~idcontrol.models.smoothing.noise_covariances`); a state that shows no
        noise is not smoothed, so noise-free data is fitted almost as measured.  The
        one that keeps the pendulum up under noise with a lifted Kalman filter and MPC
        (``docs/robustness.md``, 20 seeds: 100 % at noise 0.01 and 0.05, against 100 %
        and 65 % for ``method="iv"``).  ``"savgol"``: a Savitzky-Golay filter
        (polynomial order 2, ``savgol_window`` samples) of each state, a model-free
        baseline (25 % at noise 0.05).
    denoise_passes : int
        ``denoise="rts"`` only: smoothing passes (>= 1, default 3); the first uses the
        linear model, each further one the EDMDc model of the pass before.
    savgol_window : int
        ``denoise="savgol"`` only: odd window length in samples (>= 3, default 15), at
        most the shortest trajectory.

    """

    where: ClassVar[str] = "identify('edmdc')"

    observables: Any = "auto"
    n_centers: int = 20
    rbf_width: float | None = None
    rbf_kernel: str = "gauss"
    centers: str = "kmeans"
    seed: int | None = 0
    degree: int = 2
    poly_states: Any = None
    trig_states: Any = None
    ridge: float = 0.0
    keep_clipped: bool = False
    method: str = "lstsq"
    noise_std: Any = None
    denoise: str | None = None
    denoise_passes: int = _DENOISE_PASSES
    savgol_window: int = _SAVGOL_WINDOW

    def __post_init__(self):
        where = self.where
        check_name("rbf_kernel", self.rbf_kernel, ("gauss", "thinplate"))
        check_name("centers", self.centers, ("kmeans", "random"))
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731  (frozen dataclass)
        set_("n_centers", check_int(where, "n_centers", self.n_centers, 1, error=DataError))
        set_("degree", check_int(where, "degree", self.degree, 2, error=DataError))
        if self.rbf_width is not None:
            set_("rbf_width", check_positive(where, "rbf_width (standardised units)", self.rbf_width, error=DataError))
        set_("ridge", check_positive(where, "ridge", self.ridge, allow_zero=True, error=DataError))
        check_bool(where, "keep_clipped", self.keep_clipped, error=DataError)
        check_name("EDMDc method", self.method, _EDMDC_METHODS)
        if self.method != "lstsq" and self.ridge > 0:
            raise IncompatibleError(f"{where}: ridge applies to method='lstsq' only, received method="
                                    f"{self.method!r} with ridge={self.ridge!r}")
        set_("noise_std", check_noise_std(where, self.method, self.noise_std))
        if self.denoise is not None:
            check_name("EDMDc denoise", self.denoise, _DENOISERS)
        set_("denoise_passes", check_int(where, "denoise_passes", self.denoise_passes, 1, error=DataError))
        set_("savgol_window", check_int(where, "savgol_window", self.savgol_window, 3, error=DataError))
        if self.savgol_window % 2 == 0:
            raise DataError(f"{where}: savgol_window: expected an odd number of samples, "
                            f"received {self.savgol_window}")
        if self.denoise != "rts" and self.denoise_passes != _DENOISE_PASSES:
            raise IncompatibleError(f"{where}: denoise_passes applies to denoise='rts' only, received "
                                    f"denoise={self.denoise!r} with denoise_passes={self.denoise_passes!r}")
        if self.denoise != "savgol" and self.savgol_window != _SAVGOL_WINDOW:
            raise IncompatibleError(f"{where}: savgol_window applies to denoise='savgol' only, received "
                                    f"denoise={self.denoise!r} with savgol_window={self.savgol_window!r}")


_EDMDC_METHODS = ("lstsq", "tls", "fb", "iv")


def fit_edmdc(data, **options) -> EDMDcModel:
    """Fit an EDMDc (Koopman with control) model ``z+ = A z + B u`` on lifted snapshots.

    The lifting is ``z = [x; g(x)]`` (state first, so ``C = [I 0]``), built here in
    numpy with an identical CasADi expression.  ``[A B]`` minimises
    ``||Z+ - Z A' - U B'||_F^2 + ridge * N * ||[A B] S||^2`` over the N snapshot pairs
    (S scales each regressor to unit RMS), solved here by ``scipy.linalg.lstsq``
    rather than by pykoopman's EDMDc regressor (same result without ridge, see the
    module docstring for why).  With noisy states least squares is biased (the
    regressors ``Z`` carry the noise); ``method="iv"`` fits the same lifted snapshot
    pairs by instrumental variables, ``"tls"`` and ``"fb"`` by DMDc's
    errors-in-variables regressions; ``denoise="rts"`` smooths the states before they
    are lifted (see :class:`EDMDcOptions`), and ``method`` then fits the smoothed ones.

    Parameters
    ----------
    data : Trajectory or list of Trajectory
    **options
        The fields of :class:`EDMDcOptions` (``observables``, ``n_centers``,
        ``rbf_width``, ``rbf_kernel``, ``centers``, ``seed``, ``degree``,
        ``poly_states``, ``trig_states``, ``ridge``, ``keep_clipped``, ``method``,
        ``noise_std``, ``denoise``, ``denoise_passes``, ``savgol_window``); an unknown
        one raises :class:`~idcontrol.errors.OptionError`.

    Returns
    -------
    EDMDcModel
        ``info`` holds the observables, the method, the number of transitions used and
        left out, the one-step RMSE of the state on the fitted snapshots (the smoothed
        ones with ``denoise``), the spectral radius of ``A`` and, with ``denoise``,
        ``info["denoise"]``: the smoother, and for ``"rts"`` the last pass's estimated
        measurement-noise and process-noise standard deviations per state.
    """
    opts = options_from(EDMDcOptions, options)
    trajs, X, U, Y = training_snapshots(EDMDcOptions.where, data, opts.keep_clipped)
    n_x = X.shape[1]
    if opts.noise_std is not None and opts.noise_std.shape != (n_x,):
        raise ShapeError(f"{EDMDcOptions.where}: noise_std: expected shape ({n_x},), "
                         f"received shape {opts.noise_std.shape}")
    shortest = min(tr.x.shape[0] for tr in trajs)
    if opts.denoise == "savgol" and opts.savgol_window > shortest:
        raise DataError(f"{EDMDcOptions.where}: savgol_window: expected at most the samples of the shortest "
                        f"trajectory ({shortest}), received {opts.savgol_window}")
    t0 = time.perf_counter()
    denoised = None
    if opts.denoise is not None:
        trajs, denoised = _denoise(trajs, opts)
        X, U, Y = stack_transitions(trajs, keep_clipped=opts.keep_clipped)
    lifting, A, B, Z, Zp = _fit_lifted(trajs, X, U, Y, opts)
    fit_time = time.perf_counter() - t0
    residual = Zp[:, :X.shape[1]] - (Z @ A.T + U @ B.T)[:, :X.shape[1]]
    info = {"observables": lifting.names, "method": opts.method, "ridge": opts.ridge, "n_transitions": int(X.shape[0]),
            "n_left_out": int(sum(tr.n_steps for tr in trajs) - X.shape[0]),
            "train_one_step_rmse": np.sqrt((residual**2).mean(axis=0)).tolist(),
            "spectral_radius": float(np.max(np.abs(np.linalg.eigvals(A))))}
    if denoised is not None:
        info["denoise"] = denoised
    for g in lifting.groups:
        if g.info:
            info["rbf"] = g.info
    return EDMDcModel(A, B, lifting, dt=trajs[0].dt, state_names=trajs[0].state_names,
                      input_names=trajs[0].input_names, fit_time=fit_time, info=info)


fit_edmdc.check_options = options_check(EDMDcOptions)   # its options checked without data


def _fit_lifted(trajs, X, U, Y, opts):
    """The lifting and ``[A B]`` of ``opts.method`` on the snapshot pairs ``(X, U) -> Y`` of ``trajs``."""
    lifting = build_lifting(X, trajs[0].state_names, opts.observables, n_centers=opts.n_centers,
                            rbf_width=opts.rbf_width, rbf_kernel=opts.rbf_kernel, centers=opts.centers,
                            seed=opts.seed, degree=opts.degree, poly_states=opts.poly_states,
                            trig_states=opts.trig_states)
    check_data_for_model("edmdc", X.shape[0], lifting.n_z + U.shape[1])
    Z, Zp = lifting(X), lifting(Y)
    if not (np.all(np.isfinite(Z)) and np.all(np.isfinite(Zp))):
        raise DataError("identify('edmdc'): the observables are not finite on the training data "
                        f"({lifting.names}); choose observables defined on the data")
    if opts.method == "lstsq":
        A, B = _ridge_AB(Z, U, Zp, opts.ridge)
    elif opts.method == "iv":
        A, B = _lifted_iv(trajs, lifting, opts.keep_clipped)
    elif opts.method == "tls":
        A, B = _lifted_tls(lifting, X, Z, U, Zp, opts.noise_std)
    else:
        A, B = _rethrow("fb", _dmdc_fb, Z, U, Zp)
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
        raise ModelError(f"identify('edmdc', method={opts.method!r}): the regression gave non-finite A or B; "
                         "check the data's conditioning or use fewer observables")
    return lifting, A, B, Z, Zp


def _denoise(trajs, opts):
    """The trajectories with smoothed states (``opts.denoise``) and what the smoother used.

    ``"rts"``: pass 1 smooths on DMDc's total-least-squares model (inputs exact, each
    state whitened by its second-difference noise estimate; fitted on the transitions
    that did not hit a limit), each further pass on the EDMDc model (``opts.method`` and
    observables) fitted to the previous pass's smoothed states.  Every pass estimates
    ``Q`` and ``R`` from the measured data and its model.
    """
    if opts.denoise == "savgol":
        return savgol_smooth(trajs, opts.savgol_window), {"kind": "savgol", "window": opts.savgol_window}
    X, U, Y = stack_transitions(trajs, keep_clipped=False)
    sd = second_difference_noise_std(trajs)
    floor = float(np.min(sd[sd > 0])) if np.any(sd > 0) else 1.0
    A, B = _rethrow("tls", _dmdc_tls, X, U, Y, np.where(sd > 0, sd, floor))
    step, jacobian = (lambda x, u: x @ A.T + u @ B.T), (lambda x, u: A)
    smoothed = trajs
    for p in range(opts.denoise_passes):
        if p:
            Xs, Us, Ys = stack_transitions(smoothed, keep_clipped=opts.keep_clipped)
            lifting, A_z, B_z, _, _ = _fit_lifted(smoothed, Xs, Us, Ys, opts)
            model = EDMDcModel(A_z, B_z, lifting, dt=trajs[0].dt, state_names=trajs[0].state_names,
                               input_names=trajs[0].input_names)
            step = model.predict
            jacobian = (lambda m: lambda x, u: m.linearize(x, u)[0])(model)
        noise = noise_covariances(trajs, step, jacobian)
        smoothed = rts_smooth(trajs, step, jacobian, noise)
    return smoothed, {"kind": "rts", "passes": opts.denoise_passes,
                      "noise_std": np.sqrt(np.diag(noise.R)).tolist(),
                      "process_noise_std": np.sqrt(np.diag(noise.Q)).tolist()}


def _ridge_AB(Z, U, Zp, ridge):
    """[A B] of ``Zp ~ Z A' + U B'`` with an optional ridge penalty on scaled regressors."""
    Phi = np.hstack([Z, U])
    s = np.sqrt((Phi**2).mean(axis=0))
    s = np.where(s > 0, s, 1.0)
    P, T = Phi / s, Zp
    if ridge > 0:
        P = np.vstack([P, np.sqrt(ridge * Phi.shape[0]) * np.eye(Phi.shape[1])])
        T = np.vstack([T, np.zeros((Phi.shape[1], Zp.shape[1]))])
    theta = scipy.linalg.lstsq(P, T)[0] / s[:, None]
    n_z = Z.shape[1]
    return theta[:n_z].T, theta[n_z:].T


def _lifted_noise_std(lifting, X, noise_std):
    """RMS noise of each lifted coordinate for state noise ``noise_std`` (first order).

    ``std(g_j(x + e)) ~ sqrt(mean_k sum_i (dg_j/dx_i (x_k) sigma_i)^2)``, the Jacobian by
    central differences over the training states; the state rows of ``z`` get exactly
    ``sigma``.  A coordinate the noise does not reach (a constant) gets the smallest
    positive level, so the whitening stays finite.
    """
    n_x = X.shape[1]
    sigma = np.ones(n_x) if noise_std is None else np.asarray(noise_std, dtype=float)
    var = np.zeros(lifting.n_z)
    for i in range(n_x):
        h = 1e-6 * max(1.0, float(np.max(np.abs(X[:, i]))))
        step = np.zeros(n_x)
        step[i] = h
        d = (lifting(X + step) - lifting(X - step)) / (2 * h)
        var += sigma[i] ** 2 * (d**2).mean(axis=0)
    std = np.sqrt(var)
    std[:n_x] = sigma
    floor = np.min(std[std > 0]) if np.any(std > 0) else 1.0
    return np.where(std > 0, std, floor)


def _lifted_tls(lifting, X, Z, U, Zp, noise_std):
    """Mixed LS-TLS (:func:`~idcontrol.models.dmdc._dmdc_tls`) on the lifted snapshots."""
    return _rethrow("tls", _dmdc_tls, Z, U, Zp, _lifted_noise_std(lifting, X, noise_std))


#: lags of the instruments of method="iv"
_IV_LAGS = 2


def _lifted_iv(trajs, lifting, keep_clipped):
    """Instrumental variables (two-stage least squares) on the lifted snapshot pairs.

    The regressors ``[z_k, u_k]`` carry the measurement noise ``e_k`` (through the
    observables), the target ``z_{k+1}`` carries ``e_{k+1}``.  White measurement noise
    makes the lagged ``[z_{k-1}, u_{k-1}, z_{k-2}, u_{k-2}]`` uncorrelated with both,
    yet correlated with the regressors (the dynamics), so they are instruments: the
    regressors are projected on them, then regressed (2SLS).  ``u_k`` itself is no
    instrument, since closed-loop data feeds the noisy measurement back into it.
    """
    Phi, W, T = [], [], []
    for tr in trajs:
        z = lifting(tr.x)
        keep = np.ones(tr.n_steps, bool) if keep_clipped else ~tr.clipped
        ks = [k for k in range(_IV_LAGS, tr.n_steps) if keep[k]]
        if not ks:
            continue
        ks = np.asarray(ks)
        Phi.append(np.hstack([z[ks], tr.u[ks]]))
        W.append(np.hstack([np.hstack([z[ks - lag], tr.u[ks - lag]]) for lag in range(1, _IV_LAGS + 1)]))
        T.append(z[ks + 1])
    if not Phi:
        raise DataError(f"identify('edmdc', method='iv'): expected trajectories longer than {_IV_LAGS + 1} "
                        "steps (the instruments are lagged snapshots), received none")
    Phi, W, T = np.vstack(Phi), np.vstack(W), np.vstack(T)
    check_data_for_model("edmdc", Phi.shape[0], W.shape[1])
    sp = np.sqrt((Phi**2).mean(axis=0))
    sp = np.where(sp > 0, sp, 1.0)
    sw = np.sqrt((W**2).mean(axis=0))
    sw = np.where(sw > 0, sw, 1.0)
    Phi_hat = (W / sw) @ scipy.linalg.lstsq(W / sw, Phi / sp)[0]
    theta = scipy.linalg.lstsq(Phi_hat, T)[0] / sp[:, None]
    n_z = lifting.n_z
    return theta[:n_z].T, theta[n_z:].T


def _rethrow(method, fit, *args):
    """Run a DMDc regression on lifted snapshots; its errors name ``identify('edmdc')``."""
    try:
        return fit(*args)
    except ModelError as exc:
        raise ModelError(str(exc).replace("identify('dmdc'", "identify('edmdc'")) from None
