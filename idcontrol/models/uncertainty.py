"""Uncertainty from the data: the one-step error covariance of a model and its propagation along a plan.

Every model that :func:`~idcontrol.models.identify` returns carries the covariance of its
own one-step error, estimated from its one-step residuals on the data it was fitted on
(:func:`residual_covariances`), and :func:`propagate` carries that error along a plan of
inputs ``u_0 .. u_{N-1}`` from ``x_0``:

* ``"linear"`` -- a linear (affine) model ``x+ = A x + B u + c``:
  ``Sigma_{k+1} = A Sigma_k A' + W``, exact for Gaussian one-step errors;
* ``"lifted"`` -- a model linear in lifted observables ``z = lift(x)``, ``z+ = A z + B u``,
  ``x = C z`` (EDMDc): the same recursion on ``z`` with the lifted residual covariance
  ``W_z``, from ``Sigma_z0 = J Sigma_0 J'`` (``J`` the lifting's Jacobian at ``x_0``), mapped
  to the state as ``C Sigma_z C'``; the mean is the lifted recursion
  (:meth:`~idcontrol.models.LiftedLinearModel.simulate_lifted`, what Koopman MPC predicts);
* ``"linearized"`` -- any model: the nominal rollout ``x_{k+1} = f(x_k, u_k)`` is the mean,
  and ``Sigma_{k+1} = A_k Sigma_k A_k' + W`` with ``A_k`` the Jacobian of the one-step map at
  ``(x_k, u_k)`` (first order in the error);
* ``"ensemble"`` -- an :class:`~idcontrol.models.ensemble.EnsembleModel`: the nominal rollout
  is the mean; the covariance is the members' spread about it (the sample covariance of the
  members' rollouts plus the outer product of their mean's offset from the nominal rollout:
  what the data leaves unknown about the model; a member that diverges along the plan is left
  out) plus the ``"linearized"`` propagation of ``W`` and ``Sigma_0`` (what the model gets
  wrong in every step, and the uncertain start).

``method="auto"`` picks ``"ensemble"`` for an ensemble, ``"linear"`` for a linear model,
``"lifted"`` for a lifted model with observables beyond the state and ``"linearized"`` for
the rest.  :meth:`Propagation.backoff` turns the result into the per-stage, per-state
back-off ``b_{k,i} = q sigma_{k,i}`` a constraint tightening needs (``q`` the standard
normal quantile of the level: a one-sided chance constraint ``P(x_i > x_max) <= 1 - level``
holds for the tightened ``x_i <= x_max - b_{k,i}`` when the error is Gaussian).

The residual covariance is estimated on the training data (the nominal model is fitted on all
of it), with the measurement noise the residuals carry taken out
(:func:`residual_covariances`).  On noise-free data of a model that can represent the plant
exactly (the true model) it is zero, and so is every propagated covariance: the band has zero
width and a back-off of zero.  One-step errors of a biased model are correlated in time, so the
linear-Gaussian sum of independent steps understates the multi-step error:
:func:`~idcontrol.evaluation.calibration` measures how often held-out trajectories fall inside
the band, and :func:`calibrated_inflation` (``identify(..., calibrate=H)``) measures per-stage
factors on the covariance that make it hold.
"""

from __future__ import annotations

from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

from ..data import as_trajectories
from ..errors import (
    DataError,
    IncompatibleError,
    ModelError,
    OptionError,
    ShapeError,
    as_array,
    check_choice,
    check_covariance,
    check_positive,
)
from .smoothing import _Q_ABS_FLOOR as Q_ABS_FLOOR
from .smoothing import _Q_FLOOR as Q_FLOOR
from .smoothing import noise_covariances, second_difference_noise_std

__all__ = ["Propagation", "ResidualCovariances", "propagate", "backoff", "residual_covariances", "PROPAGATION_METHODS",
           "normal_quantile", "check_level",
           "check_inflation", "calibrated_inflation", "auto_method",
           "CALIBRATION_FOLDS", "calibration_folds", "DIVERGED"]

#: the propagation methods of :func:`propagate` ("auto" chooses one per model)
PROPAGATION_METHODS = ("auto", "linear", "lifted", "linearized", "ensemble")


def normal_quantile(level: float, *, two_sided: bool = False) -> float:
    """The standard normal quantile of ``level``: one-sided ``Phi^-1(level)``, two-sided ``Phi^-1((1 + level) / 2)``."""
    level = check_level("normal_quantile", level)
    return float(NormalDist().inv_cdf((1.0 + level) / 2.0 if two_sided else level))


def check_level(where: str, level) -> float:
    """``level`` as a float in the open interval (0, 1), else :class:`~idcontrol.errors.OptionError`."""
    if isinstance(level, (bool, np.bool_)) or not isinstance(level, (int, float, np.floating)) \
            or not 0.0 < float(level) < 1.0:
        raise OptionError(f"{where}: level: expected a probability in (0, 1), received {level!r}")
    return float(level)


# --- the one-step covariance --------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class ResidualCovariances:
    """The one-step error covariances of a model on its data (:func:`residual_covariances`).

    Attributes
    ----------
    W : ndarray, shape (n_x, n_x)
        Covariance of the model's one-step error on the state.
    W_z : ndarray, shape (n_z, n_z), or None
        The same in the lifted coordinates of a model linear in a lifted space.
    R : ndarray, shape (n_x, n_x)
        The measurement noise estimated in the data (diagonal; zero on noise-free data).
    M : ndarray, shape (n_x, n_x)
        The residuals' raw second moment, noise included.
    """

    W: np.ndarray
    W_z: np.ndarray | None
    R: np.ndarray
    M: np.ndarray


def residual_covariances(model, data, *, keep_clipped: bool = False) -> ResidualCovariances:
    """The covariance of a model's one-step error, from its one-step residuals on ``data``.

    The residuals ``r_k = y_{k+1} - f(y_k, u_k)`` of measured states ``y = x + v`` carry the
    model's error ``w_k`` and the measurement noise of both ends, ``r_k = w_k + v_{k+1} - A_k v_k``
    to first order.  The noise covariance ``R`` is estimated from the residuals' lag-one
    autocovariance (at most the second-difference estimate of each state's noise, which bounds it
    from above for a signal sampled fast compared with its dynamics) and the model's error
    covariance is their second moment less the noise they carry, ``W = M - R - mean_k A_k R A_k'``
    made positive semidefinite, by
    :func:`~idcontrol.models.smoothing.noise_covariances` (the estimate the smoothers of EDMDc
    use; its floor of ``1e-3 M_ii`` on the diagonal remains).  On noise-free data ``R`` is zero
    and ``W`` is the residuals' second moment about zero, so a model that is wrong in the mean
    counts its bias as error.  For a lifted model the same on ``z = lift(x)``:
    ``W_z = M_z - mean_k (J_{k+1} R J_{k+1}' + A J_k R J_k' A')`` with ``J_k`` the lifting's Jacobian,
    made positive semidefinite, with the same floor (so the identity lifting gives ``W_z = W``).

    Parameters
    ----------
    model : Model
    data : Trajectory or list of Trajectory
        Transitions flagged ``clipped`` are left out unless ``keep_clipped`` (as in the fits).

    Returns
    -------
    ResidualCovariances

    Raises
    ------
    ModelError
        The model's one-step prediction is not finite on any transition of the data.
    """
    trajs = as_trajectories(data)
    X, U, Y = _transitions(trajs, keep_clipped)
    M = _second_moment(model, "residual_covariance", Y - model.predict(X, U))
    try:
        noise = noise_covariances(trajs, model.predict, lambda x, u: model.linearize(x, u)[0],
                                  max_noise_std=second_difference_noise_std(trajs))
        W, R = noise.Q, noise.R
    except ModelError:
        # no Jacobian where the model is not differentiable: the noise stays in the estimate
        W, R = M, np.zeros_like(M)
    W_z = None
    if _is_lifted(model):
        Z, Zp = model.lift(X), model.lift(Y)
        M_z = _second_moment(model, "lifted_residual_covariance", Zp - (Z @ model.A.T + U @ model.B.T))
        carried = _lifted_noise(model, X, Y, R) if np.any(R) else 0.0
        # the floor of noise_covariances, on the lifted coordinates: a lifting of the identity gives W_z = W
        spread = np.var(np.concatenate([model.lift(tr.x) for tr in trajs]), axis=0)
        floor = np.maximum(Q_FLOOR * np.diag(M_z), Q_ABS_FLOOR * max(float(np.max(spread)), 1e-300))
        W_z = _psd(M_z - carried) + np.diag(floor)
    return ResidualCovariances(W=W, W_z=W_z, R=R, M=M)


def _lifted_noise(model, X, Y, R, n_points: int = 50):
    """``mean_k (J_{k+1} R J_{k+1}' + A J_k R J_k' A')`` over up to ``n_points`` transitions."""
    idx = np.unique(np.linspace(0, X.shape[0] - 1, min(X.shape[0], n_points)).astype(int))
    A = model.A
    out = np.zeros((A.shape[0], A.shape[0]))
    for k in idx:
        Jk, Jn = _lift_jacobian(model, X[k]), _lift_jacobian(model, Y[k])
        out += Jn @ R @ Jn.T + A @ Jk @ R @ Jk.T @ A.T
    return out / idx.size


def _psd(S):
    w, V = np.linalg.eigh(0.5 * (S + S.T))
    S = (V * np.maximum(w, 0.0)) @ V.T
    return 0.5 * (S + S.T)


def _transitions(trajs, keep_clipped):
    parts = [tr.transitions(keep_clipped) for tr in trajs]
    return tuple(np.concatenate([p[i] for p in parts]) for i in range(3))


def _second_moment(model, what, r):
    finite = np.all(np.isfinite(r), axis=1)
    if not np.any(finite):
        raise ModelError(f"{model.name}: {what}: the model's one-step prediction is not finite on any transition "
                         "of its data")
    r = r[finite]
    M = r.T @ r / r.shape[0]
    return 0.5 * (M + M.T)


def _is_lifted(model) -> bool:
    A, B, C = (getattr(model, k, None) for k in ("A", "B", "C"))
    if A is None or B is None or C is None or not callable(getattr(model, "lift", None)):
        return False
    A, C = np.asarray(A), np.asarray(C)
    return A.ndim == 2 and C.ndim == 2 and A.shape[0] == A.shape[1] == C.shape[1] and C.shape[0] == model.n_x


# --- propagation ---------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class Propagation:
    """The predicted distribution of the state along a plan (:func:`propagate`).

    Attributes
    ----------
    mean : ndarray, shape (N + 1, n_x)
        The predicted states; row 0 is ``x0``.
    cov : ndarray, shape (N + 1, n_x, n_x)
        Their covariances; ``cov[0]`` is ``Sigma0``.
    method : str
        ``"linear"``, ``"lifted"``, ``"linearized"`` or ``"ensemble"``.
    lifted_mean : ndarray, shape (N + 1, n_z), or None
        ``method="lifted"``: the lifted states.
    lifted_cov : ndarray, shape (N + 1, n_z, n_z), or None
        ``method="lifted"``: their covariances.
    n_members : int
        ``method="ensemble"``: members used (those whose rollout blew up or strayed more than
        :data:`DIVERGED` times the members' median deviation from the nominal one are left
        out); 0 otherwise.
    """

    mean: np.ndarray
    cov: np.ndarray
    method: str
    lifted_mean: np.ndarray | None = None
    lifted_cov: np.ndarray | None = None
    n_members: int = 0

    @property
    def std(self) -> np.ndarray:
        """Standard deviation of each state at each stage, shape (N + 1, n_x)."""
        return np.sqrt(np.maximum(np.diagonal(self.cov, axis1=1, axis2=2), 0.0))

    def backoff(self, level: float = 0.95, *, two_sided: bool = False) -> np.ndarray:
        """The back-off ``b_{k,i} = q sigma_{k,i}`` of every state at every stage, shape (N + 1, n_x).

        ``q`` is the one-sided standard normal quantile of ``level`` (1.645 at 0.95): a bound
        ``x_i <= x_max`` tightened to ``x_i <= x_max - b_{k,i}`` at stage ``k`` is kept with
        probability ``level`` under Gaussian errors.  ``two_sided=True`` gives the half width of
        the central ``level`` band (1.960 sigma at 0.95).
        """
        return normal_quantile(level, two_sided=two_sided) * self.std

    def band(self, level: float = 0.95) -> tuple[np.ndarray, np.ndarray]:
        """The central ``level`` band ``(lower, upper)``, each of shape (N + 1, n_x)."""
        half = self.backoff(level, two_sided=True)
        return self.mean - half, self.mean + half


def propagate(model, x0, u_seq, Sigma0=None, *, method: str = "auto", inflation=None) -> Propagation:
    """Propagate a model's one-step error covariance along a plan.

    Parameters
    ----------
    model : Model
        With ``residual_covariance`` set (every model from :func:`~idcontrol.models.identify`).
    x0 : array-like, shape (n_x,)
    u_seq : array-like, shape (N, n_u)
        The plan's inputs; ``u_seq[k]`` is held over step ``k``.
    Sigma0 : array-like, shape (n_x, n_x), optional
        Covariance of ``x0`` (default zero: the start is known); symmetric positive
        semidefinite, else :class:`~idcontrol.errors.DataError`.
    method : {"auto", "linear", "lifted", "linearized", "ensemble"}
        See the module docstring; "auto" chooses per model.
    inflation : float or array-like of shape (H,), optional
        Factors (> 0) on the propagated covariance: ``cov[k]`` (and ``lifted_cov[k]``) is
        multiplied by ``inflation[k - 1]`` for ``k = 1 .. N`` (the last factor beyond ``H``; a
        float applies to every stage).  Default: the model's ``covariance_inflation``, the
        factors :func:`calibrated_inflation` measured on held-out folds of its data
        (``identify(..., calibrate=H)``), when ``method`` is the one they were measured for;
        else 1, the covariance as estimated.

    Returns
    -------
    Propagation

    Raises
    ------
    ModelError
        The model has no residual covariance, or its nominal rollout is not finite.
    IncompatibleError
        ``method`` does not apply to the model.
    """
    where = f"propagate({model.name!r})"
    check_choice(where, "method", method, PROPAGATION_METHODS)
    x0 = as_array(f"{where}: x0", x0, shape=(model.n_x,))
    u_seq = as_array(f"{where}: u_seq", u_seq)
    if u_seq.ndim == 1 and model.n_u == 1:
        u_seq = u_seq[:, None]
    if u_seq.ndim != 2 or u_seq.shape[1] != model.n_u:
        raise ShapeError(f"{where}: u_seq: expected shape (N, {model.n_u}), received shape {u_seq.shape}")
    n_x = model.n_x
    S0 = np.zeros((n_x, n_x)) if Sigma0 is None else check_covariance(where, "Sigma0", Sigma0, n_x)
    W = getattr(model, "residual_covariance", None)
    if W is None:
        raise ModelError(f"{where}: the model has no residual_covariance; identify it from data "
                         "(ic.identify) or set model.residual_covariance")
    if method == "auto":
        method = auto_method(model)
    _check_method(where, model, method)
    N = u_seq.shape[0]
    factors = _stage_factors(where, model, method, inflation, N)
    if method == "lifted":
        mean, cov, z, cov_z = _propagate_lifted(model, x0, u_seq, S0)
        return _finite(where, Propagation(mean, cov * factors, "lifted", lifted_mean=z, lifted_cov=cov_z * factors))
    mean = _rollout(where, model, x0, u_seq)
    if method == "linear":
        cov = _riccati_free(lambda k: model.A, S0, W, N)
        return _finite(where, Propagation(mean, cov * factors, "linear"))
    A_k = [model.linearize(mean[k], u_seq[k])[0] for k in range(N)]
    cov = _riccati_free(lambda k: A_k[k], S0, W, N)
    if method == "linearized":
        return _finite(where, Propagation(mean, cov * factors, "linearized"))
    spread, n_used = _member_spread(where, model, x0, u_seq, mean)
    return _finite(where, Propagation(mean, (cov + spread) * factors, "ensemble", n_members=n_used))


def _finite(where, prop: Propagation) -> Propagation:
    if not np.all(np.isfinite(prop.cov)):
        k = int(np.flatnonzero(~np.all(np.isfinite(prop.cov), axis=(1, 2)))[0])
        raise ModelError(f"{where}: the propagated covariance ({prop.method}) is not finite from stage {k} on: the "
                         "model's error grows without bound along this plan")
    return prop


def _stage_factors(where, model, method, inflation, N):
    """The inflation of each stage's covariance, shape (N + 1, 1, 1) (stage 0, the start, is not inflated)."""
    if inflation is None:
        stored = getattr(model, "covariance_inflation", None)
        calibrated_for = getattr(model, "info", {}).get("calibration", {}).get("method")
        inflation = stored if stored is not None and calibrated_for == method else 1.0
    if np.ndim(inflation) == 0:
        c = np.full(N, check_positive(where, "inflation", inflation))
    else:
        c = check_inflation(where, inflation)
        c = c[np.minimum(np.arange(N), c.size - 1)]
    return np.concatenate([[1.0], c])[:, None, None]


def check_inflation(where: str, value) -> np.ndarray:
    """Per-stage inflation factors as a read-only 1-D array of finite values > 0."""
    c = as_array(f"{where}: inflation", value, ndim=1)
    if c.size == 0 or np.any(c <= 0):
        raise DataError(f"{where}: inflation: expected a non-empty sequence of factors > 0, received {c.tolist()}")
    c = c.copy()
    c.setflags(write=False)
    return c


def backoff(model, x0, u_seq, Sigma0=None, *, level: float = 0.95, method: str = "auto",
            inflation=None) -> np.ndarray:
    """The back-off of every state along a plan, shape (N + 1, n_x): ``propagate(...).backoff(level)``.

    Parameters are those of :func:`propagate` and :meth:`Propagation.backoff` (``level`` in
    (0, 1), one-sided).
    """
    return propagate(model, x0, u_seq, Sigma0, method=method, inflation=inflation).backoff(level)


def auto_method(model) -> str:
    """The method ``propagate(..., method="auto")`` uses for ``model`` (see the module docstring)."""
    if getattr(model, "members", None):
        return "ensemble"
    if model.is_linear and np.shape(getattr(model, "A", None)) == (model.n_x, model.n_x):
        return "linear"
    if _is_lifted(model) and model.A.shape[0] > model.n_x:
        return "lifted"
    return "linearized"


def _check_method(where, model, method):
    if method == "linear" and not (model.is_linear and np.shape(getattr(model, "A", None)) == (model.n_x, model.n_x)):
        raise IncompatibleError(f"{where}: method='linear' needs a linear model with A of shape "
                                f"({model.n_x}, {model.n_x}); use 'linearized'")
    if method == "lifted" and not (_is_lifted(model) and getattr(model, "lifted_residual_covariance", None)
                                   is not None):
        raise IncompatibleError(f"{where}: method='lifted' needs a model linear in a lifted space with a "
                                "lifted_residual_covariance (DMDc, EDMDc from ic.identify); use 'linearized'")
    if method == "ensemble" and not getattr(model, "members", None):
        raise IncompatibleError(f"{where}: method='ensemble' needs an ensemble (ic.identify(..., ensemble=K)); "
                                "use 'linearized'")


def _rollout(where, model, x0, u_seq):
    mean = model.simulate(x0, u_seq)
    bad = np.flatnonzero(~np.all(np.isfinite(mean), axis=1))
    if bad.size:
        raise ModelError(f"{where}: the model's prediction is not finite along the plan from step {bad[0]} on")
    return mean


def _riccati_free(A_of, S0, W, n_steps):
    """``Sigma_{k+1} = A_k Sigma_k A_k' + W`` for k = 0 .. n_steps - 1, stacked with ``Sigma_0``."""
    cov = np.empty((n_steps + 1,) + S0.shape)
    cov[0] = S0
    with np.errstate(over="ignore", invalid="ignore"):   # a diverging covariance is reported by _finite
        for k in range(n_steps):
            A = A_of(k)
            S = A @ cov[k] @ A.T + W
            cov[k + 1] = 0.5 * (S + S.T)
    return cov


def _propagate_lifted(model, x0, u_seq, S0):
    W_z = model.lifted_residual_covariance
    z0 = model.lift(x0)
    J = _lift_jacobian(model, x0)
    cov_z = _riccati_free(lambda k: model.A, J @ S0 @ J.T, W_z, u_seq.shape[0])
    z = np.empty((u_seq.shape[0] + 1, z0.size))
    z[0] = z0
    for k in range(u_seq.shape[0]):
        z[k + 1] = model.A @ z[k] + model.B @ u_seq[k]
    if not np.all(np.isfinite(z)):
        raise ModelError(f"propagate({model.name!r}): the lifted recursion is not finite along the plan")
    C = model.C
    mean = z @ C.T
    mean[0] = x0
    cov = np.einsum("ij,kjl,ml->kim", C, cov_z, C)
    return mean, cov, z, cov_z


def _lift_jacobian(model, x0):
    """``d lift / dx`` at ``x0`` by central differences, shape (n_z, n_x)."""
    n_x = model.n_x
    J = np.empty((model.A.shape[0], n_x))
    for i in range(n_x):
        h = 1e-6 * max(1.0, abs(float(x0[i])))
        e = np.zeros(n_x)
        e[i] = h
        J[:, i] = (model.lift(x0 + e) - model.lift(x0 - e)) / (2 * h)
    return J


#: a member whose rollout strays from the nominal one by more than this many times the members'
#: median deviation (at any stage, in any state) has diverged along the plan and is left out
DIVERGED = 100.0


def _member_spread(where, model, x0, u_seq, nominal):
    """The members' second moment about the nominal rollout, shape (N + 1, n_x, n_x), and how many were used.

    A member whose rollout is not finite, or strays from the nominal one by more than
    :data:`DIVERGED` times the members' median deviation, is left out: one diverging member
    would make the spread (and every back-off) meaningless.
    """
    runs = np.array([m.simulate(x0, u_seq) for m in model.members])
    runs = runs[np.all(np.isfinite(runs), axis=(1, 2))]
    if runs.shape[0] >= 3:
        with np.errstate(over="ignore", invalid="ignore"):
            dev = np.abs(runs - nominal)
            typical = np.median(dev, axis=0)
            scale = 1e-9 * (1.0 + np.abs(nominal))
            runs = runs[~np.any((dev > DIVERGED * typical) & (dev > scale), axis=(1, 2))]
    if runs.shape[0] < 2:
        raise ModelError(f"{where}: fewer than 2 of the {len(model.members)} ensemble members stay finite and near "
                         "the others along the plan; use method='linearized'")
    with np.errstate(over="ignore", invalid="ignore"):   # members far apart give an inf spread, reported
        centre = runs.mean(axis=0)
        dev = runs - centre
        offset = centre - nominal
        spread = np.einsum("jki,jkl->kil", dev, dev) / (runs.shape[0] - 1) + np.einsum("ki,kl->kil", offset, offset)
    return spread, int(runs.shape[0])


# --- calibration on held-out folds --------------------------------------------------------------------

#: fewest and most folds of :func:`calibrated_inflation`
CALIBRATION_FOLDS = (2, 5)


def calibration_folds(shortest: int, horizon: int) -> int:
    """Folds for trajectories of ``shortest`` transitions: as many as leave held-out blocks of
    twice the horizon, within :data:`CALIBRATION_FOLDS` (halves for 100 samples and 30 steps)."""
    lo, hi = CALIBRATION_FOLDS
    return int(min(hi, max(lo, shortest // (2 * horizon))))


def calibrated_inflation(refit, data, horizon: int, *, level: float = 0.95, method: str = "auto",
                         where: str = "calibrate", model=None) -> np.ndarray:
    """Per-stage inflation factors that make the ``level`` band cover windows of ``data``.

    **Held out** (``refit`` given): each trajectory is cut into F contiguous blocks
    (:func:`calibration_folds`: as many as leave blocks of twice the horizon, 2 to 5).  For
    each fold, ``refit`` fits a model on the other blocks (the pieces before and after the
    held-out block, as separate trajectories), and every state of the held-out block with
    ``horizon`` recorded steps after it starts a window.  A fold model is fitted on less data
    than the model, so on short records the factors are conservative (too large) rather than
    optimistic.  **In sample** (``refit`` None, ``model`` given): ``model`` itself predicts
    windows starting at every ``horizon // 10``-th state of ``data``; for an ensemble, whose
    spread already carries what changes with the data (the variance), so that only the part
    that the data does not reveal by resampling it (the bias, visible in the training data
    too) is left to calibrate, and whose fold ensembles would have the larger spread of less
    data.

    In every window the model propagates its covariance along the recorded inputs.  The
    recorded states are measured, so their noise (``R``, the model's
    ``info["measurement_noise_std"]``) enters the comparison twice: in the start, propagated
    as ``Sigma0 = R``, and in the compared state.  The factor ``c_k`` of step ``k`` is the
    smallest at least 1 that puts a share ``level`` of the errors (over windows and states)
    inside the central band of variance ``c_k s_k^2 + n_k^2`` (``s_k^2`` the model's propagated
    variance, ``n_k^2`` the noise's), found by bisection: the calibration only widens the band.
    The factors are made non-decreasing over the horizon (a running maximum), so a late stage
    is never trusted more than an earlier one.

    Parameters
    ----------
    refit : callable or None
        ``refit(trajectories) -> Model``: the same identification as the model's (method,
        options), with its residual covariance.
    data : Trajectory or list of Trajectory
    horizon : int
        H, stages calibrated (>= 1); each trajectory needs at least 2 H transitions.
    level : float
        In (0, 1).
    method : str
        The propagation method (:func:`propagate`).
    where : str
        The caller's name in error messages.
    model : Model, optional
        The model to calibrate in sample (with ``refit=None``).

    Returns
    -------
    ndarray, shape (H,)
        ``c_1 .. c_H``, finite, in [1, 1e6].

    Raises
    ------
    DataError
        A trajectory too short to hold out a window of ``horizon`` steps.
    ModelError
        The models blow up on so many windows that no finite factor holds the level.
    """
    level = check_level(where, level)
    if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 1:
        raise DataError(f"{where}: horizon: expected an int >= 1, received {horizon!r}")
    trajs = as_trajectories(data)
    shortest = min(tr.n_steps for tr in trajs)
    if shortest < 2 * horizon:
        raise DataError(f"{where}: expected trajectories of at least 2 x horizon = {2 * horizon} transitions (a "
                        f"held-out block with a window of {horizon} steps, and data to fit on), received {shortest}")
    if refit is None:
        folds, stride = [(model, trajs)], max(1, horizon // 10)
    else:
        folds, stride = _folds(refit, trajs, calibration_folds(shortest, horizon)), 1
    err, var, noise = [], [], []           # each (windows, H, n_x)
    for model, held in folds:
        R = np.diag(np.square(model.info.get("measurement_noise_std", np.zeros(model.n_x))))
        for tr in held:
            for s0 in range(0, tr.n_steps - horizon + 1, stride):
                truth = tr.x[s0 + 1:s0 + horizon + 1]
                try:
                    p = propagate(model, tr.x[s0], tr.u[s0:s0 + horizon], method=method, inflation=1.0)
                    p0 = propagate(model, tr.x[s0], tr.u[s0:s0 + horizon], R, method=method, inflation=1.0)
                except ModelError:
                    err.append(np.full((horizon, model.n_x), np.inf))
                    var.append(np.zeros((horizon, model.n_x)))
                    noise.append(np.zeros((horizon, model.n_x)))
                    continue
                err.append(np.abs(truth - p.mean[1:]))
                var.append(p.std[1:] ** 2)
                noise.append(np.maximum(p0.std[1:] ** 2 - p.std[1:] ** 2, 0.0) + np.diag(R))
    err, var, noise = np.array(err), np.array(var), np.array(noise)
    q = normal_quantile(level, two_sided=True)
    c = np.empty(horizon)
    for k in range(horizon):
        e, v, n = err[:, k].ravel(), var[:, k].ravel(), noise[:, k].ravel()
        # a zero-width band with (rounding-level) zero error is inside at any factor
        tol = 1e-9 * (1.0 + np.abs(e))

        def inside(factor):
            return np.mean(e <= q * np.sqrt(factor * v + n) + tol)

        lo, hi = 1.0, 1e6
        if inside(hi) < level:
            raise ModelError(f"{where}: the models fitted on the folds blow up (or predict no spread where they err) "
                             f"on more than {100 * (1 - level):g} % of the held-out windows at step {k + 1}; no "
                             "inflation of the covariance holds the level")
        if inside(lo) >= level:
            c[k] = lo
            continue
        for _ in range(50):                # bisection on log c: 1 .. 1e6 to a relative 1e-7
            mid = np.sqrt(lo * hi)
            lo, hi = (lo, mid) if inside(mid) >= level else (mid, hi)
        c[k] = hi
    c = np.maximum.accumulate(c)
    c.setflags(write=False)
    return c


def _folds(refit, trajs, n_folds):
    """Yield ``(model fitted without fold f, held-out blocks of fold f)`` for each fold."""
    for f in range(n_folds):
        train, held = [], []
        for tr in trajs:
            a, b = f * tr.n_steps // n_folds, (f + 1) * tr.n_steps // n_folds
            train += [tr.segment(lo, hi) for lo, hi in ((0, a), (b, tr.n_steps)) if hi - lo >= 2]
            held.append(tr.segment(a, b))
        yield refit(train), held
