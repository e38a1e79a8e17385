"""DMDc: ``x_{k+1} = A x_k + B u_k`` from snapshot pairs (least squares, TLS, forward-backward).

DMDc (:func:`fit_dmdc`) regresses snapshot pairs ``(x_k, u_k) -> x_{k+1}`` on the
state itself.  Transitions flagged ``clipped`` in the data (the plant hit a wall, a
speed or a force limit) are left out, so a list of trajectories is one set of
snapshot pairs, not one long record.

``method="lstsq"`` uses pykoopman's ``DMDc`` regressor.  pykoopman 1.0.5 reports
``A``/``B`` in the coordinates of the truncated SVD of the output snapshots,
``A_r = U_r' A U_r`` and ``B_r = U_r' B``; the physical matrices are recovered as
``A = U_r A_r U_r'`` and ``B = U_r B_r`` with ``U_r`` the regressor's ``ur`` (which
is also pykoopman's ``C`` for identity observables).  The noise-robust variants
``method="tls"`` and ``method="fb"`` are implemented here in numpy/scipy (pykoopman has
neither for DMD with control).
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import scipy.linalg

from ..errors import DataError, IncompatibleError, ModelError, ShapeError, as_array, check_bool, check_int, check_name
from .base import LiftedLinearModel, check_data_for_model, options_check, options_from, training_snapshots

__all__ = ["DMDcModel", "DMDcOptions", "fit_dmdc"]


class DMDcModel(LiftedLinearModel):
    """``x_{k+1} = A x_k + B u_k``: DMD with control, in physical coordinates.

    A :class:`~idcontrol.models.base.LiftedLinearModel` with the identity lifting
    (``C = I``, ``n_z = n_x``), so code written for lifted models (Koopman MPC) and for
    linear models (``is_linear``, ``A``, ``B``, ``c``) both apply.

    Attributes
    ----------
    A : ndarray, shape (n_x, n_x)
    B : ndarray, shape (n_x, n_u)
    C : ndarray, shape (n_x, n_x)
        The identity.
    c : ndarray, shape (n_x,)
        Zeros (DMDc has no affine term); kept for code that handles
        :class:`~idcontrol.models.base.LinearModel`.
    method : str
        ``"lstsq"``, ``"tls"`` or ``"fb"``.
    koopman_ : pykoopman.Koopman or None
        The fitted pykoopman estimator (``method="lstsq"`` only).
    """

    name = "dmdc"
    is_linear = True

    def __init__(self, A, B, *, dt: float, method: str = "lstsq", koopman=None, **kwargs):
        A = as_array("A", A, ndim=2)
        super().__init__(A, B, np.eye(A.shape[0]), dt=dt, n_x=A.shape[0], n_u=np.shape(B)[1], **kwargs)
        self.c = np.zeros(self.n_x)
        self.method = method
        self.koopman_ = koopman

    def _lift(self, x):
        return x

    def _casadi_lift(self, x):
        return x

    def _predict(self, x, u):
        return x @ self.A.T + u @ self.B.T

    def _casadi_expr(self, x, u):
        import casadi as ca
        return ca.mtimes(ca.DM(self.A), x) + ca.mtimes(ca.DM(self.B), u)

    def _jacobians(self, x_eq, u_eq):
        return self.A.copy(), self.B.copy()

    def equations(self) -> str:
        with np.printoptions(precision=6, suppress=True):
            return (f"DMDc ({self.method}): x[k+1] = A x[k] + B u[k]\n"
                    f"states {self.state_names}, inputs {self.input_names}\nA =\n{self.A}\nB =\n{self.B}")


_DMDC_METHODS = ("lstsq", "tls", "fb")



def check_noise_std(where: str, method: str, noise_std):
    """``noise_std`` (the relative noise per state of total least squares) as a read-only array, or None.

    Shared by DMDc's and EDMDc's options: it applies to ``method="tls"`` only, and its entries are positive.
    """
    if noise_std is None:
        return None
    if method != "tls":
        raise IncompatibleError(f"{where}: noise_std applies to method='tls' only, received method={method!r}")
    noise_std = as_array(f"{where}: noise_std", noise_std, ndim=1)
    if np.any(noise_std <= 0):
        raise DataError(f"{where}: noise_std: expected positive values, received {noise_std.tolist()}")
    noise_std.setflags(write=False)
    return noise_std

@dataclass(frozen=True, eq=False)
class DMDcOptions:
    """Options of ``identify("dmdc")`` (see :func:`fit_dmdc`).

    Attributes
    ----------
    svd_rank : int, optional
        ``method="lstsq"`` only: rank kept of the SVD of ``[X; U]`` (in ``[1, n_x + n_u]``,
        default full).  Truncation regularises when states are nearly collinear.
    svd_output_rank : int, optional
        ``method="lstsq"`` only: rank kept of the SVD of the output snapshots (in
        ``[1, min(svd_rank, n_x)]``, default ``min(svd_rank, n_x)``).  Below ``n_x`` the
        model lives in a subspace: ``A`` has rank ``svd_output_rank``.
    keep_clipped : bool
        Keep transitions where the plant reported an active limit (default: leave
        them out, they are not the smooth dynamics).
    method : {"lstsq", "tls", "fb"}
        ``"lstsq"``: pykoopman's DMDc (least squares, ``[A B] = Y [X; U]^+``).
        ``"tls"``: total least squares with exactly known inputs; ``"fb"``:
        forward-backward DMD.  Both remove the bias measurement noise on the states
        gives least squares (eigenvalues pulled inside the unit circle, i.e. too much
        damping); they cost more variance on clean data.
    noise_std : array-like, shape (n_x,), optional
        ``method="tls"`` only: relative measurement-noise level of each state (only
        ratios matter, all > 0); default equal in the units of the data.
    """

    where: ClassVar[str] = "identify('dmdc')"

    svd_rank: int | None = None
    svd_output_rank: int | None = None
    keep_clipped: bool = False
    method: str = "lstsq"
    noise_std: Any = None

    def __post_init__(self):
        where = self.where
        check_name("DMDc method", self.method, _DMDC_METHODS)
        check_bool(where, "keep_clipped", self.keep_clipped, error=DataError)
        for name in ("svd_rank", "svd_output_rank"):
            if getattr(self, name) is not None:
                check_int(where, name, getattr(self, name), 1, error=DataError)
        if self.method != "lstsq" and (self.svd_rank is not None or self.svd_output_rank is not None):
            raise IncompatibleError(f"{where}: svd_rank/svd_output_rank apply to method='lstsq' only, "
                                    f"received method={self.method!r} with svd_rank={self.svd_rank!r}, "
                                    f"svd_output_rank={self.svd_output_rank!r}")
        object.__setattr__(self, "noise_std", check_noise_std(where, self.method, self.noise_std))


def fit_dmdc(data, **options) -> DMDcModel:
    """Fit ``x_{k+1} = A x_k + B u_k`` by dynamic mode decomposition with control.

    Parameters
    ----------
    data : Trajectory or list of Trajectory
        All snapshot pairs of all trajectories form one regression.
    **options
        The fields of :class:`DMDcOptions` (``svd_rank``, ``svd_output_rank``,
        ``keep_clipped``, ``method``, ``noise_std``); an unknown one raises
        :class:`~idcontrol.errors.OptionError`.

    Returns
    -------
    DMDcModel
        ``A``, ``B`` in physical coordinates; ``info`` holds the method, the number of
        transitions used and left out, and for ``"lstsq"`` pykoopman's reduced
        ``A_r``, ``B_r`` and basis ``U_r``.
    """
    opts = options_from(DMDcOptions, options)
    method, noise_std = opts.method, opts.noise_std
    trajs, X, U, Y = training_snapshots(DMDcOptions.where, data, opts.keep_clipped)
    n_x, n_u = X.shape[1], U.shape[1]
    check_data_for_model("dmdc", X.shape[0], n_x + n_u)
    svd_rank = _check_rank("svd_rank", opts.svd_rank, 1, n_x + n_u)
    r = n_x + n_u if svd_rank is None else svd_rank
    svd_output_rank = _check_rank("svd_output_rank", opts.svd_output_rank, 1, min(r, n_x))
    if noise_std is not None and noise_std.shape != (n_x,):
        raise ShapeError(f"{DMDcOptions.where}: noise_std: expected shape ({n_x},), received shape {noise_std.shape}")
    if method == "lstsq":
        _import_pykoopman()  # one-off import cost (torch) is not fitting time
    t0 = time.perf_counter()
    koopman, info = None, {}
    if method == "lstsq":
        rout = min(r, n_x) if svd_output_rank is None else svd_output_rank
        A, B, koopman = _dmdc_pykoopman(X, U, Y, r, rout)
        info.update(svd_rank=r, svd_output_rank=rout, A_r=np.asarray(koopman.A), B_r=np.asarray(koopman.B),
                    U_r=np.asarray(koopman.ur))
    elif method == "tls":
        A, B = _dmdc_tls(X, U, Y, noise_std)
    else:
        A, B = _dmdc_fb(X, U, Y)
    fit_time = time.perf_counter() - t0
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
        raise ModelError(f"identify('dmdc', method={method!r}): the regression gave non-finite A or B; "
                         "check the data's conditioning (informativity) or lower svd_rank")
    n_total = sum(tr.n_steps for tr in trajs)
    info.update(method=method, n_transitions=int(X.shape[0]), n_left_out=int(n_total - X.shape[0]),
                spectral_radius=float(np.max(np.abs(np.linalg.eigvals(A)))))
    return DMDcModel(A, B, dt=trajs[0].dt, method=method, koopman=koopman, state_names=trajs[0].state_names,
                     input_names=trajs[0].input_names, fit_time=fit_time, info=info)


fit_dmdc.check_options = options_check(DMDcOptions)   # its options checked without data


# --- regressions ----------------------------------------------------------------------

def _import_pykoopman():
    # pykoopman 1.0.5 imports pkg_resources (deprecated) and torch; silence only that warning.
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*pkg_resources.*")
        warnings.filterwarnings("ignore", category=DeprecationWarning, module="pkg_resources")
        import pykoopman as pk
    return pk


def _dmdc_pykoopman(X, U, Y, svd_rank, svd_output_rank):
    """Least-squares DMDc with pykoopman; returns physical (A, B) and the estimator."""
    pk = _import_pykoopman()
    koopman = pk.Koopman(regressor=pk.regression.DMDc(svd_rank=svd_rank, svd_output_rank=svd_output_rank))
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=np.exceptions.ComplexWarning)
        koopman.fit(X, y=Y, u=U)
    # The fitted regressor is a clone inside the pipeline (pykoopman wraps it for x/y
    # pairs); its A_r, B_r act on z_r = U_r' x, with U_r the output-SVD basis.
    ur = np.asarray(koopman.ur, dtype=float)
    A_r = np.real_if_close(np.asarray(koopman.A))
    B_r = np.real_if_close(np.asarray(koopman.B))
    A = ur @ A_r @ ur.T
    B = ur @ B_r
    return np.asarray(A, dtype=float), np.asarray(B, dtype=float), koopman


def _lstsq_AB(X, U, Y):
    """[A B] minimising ||Y - X A' - U B'||_F (columns scaled for conditioning)."""
    Phi = np.hstack([X, U])
    s = np.sqrt((Phi**2).mean(axis=0))
    s = np.where(s > 0, s, 1.0)
    theta = scipy.linalg.lstsq(Phi / s, Y)[0] / s[:, None]
    n_x = X.shape[1]
    return theta[:n_x].T, theta[n_x:].T


def _dmdc_tls(X, U, Y, noise_std):
    """Total-least-squares DMDc with exactly known inputs (mixed LS-TLS).

    The inputs are known exactly, the states are measured with noise: the inputs are
    treated by least squares and the states by total least squares (Van Huffel &
    Vandewalle 1991, TLS with exactly known columns): a QR factorisation of
    ``[U X Y]`` separates the exact columns, and the TLS problem on the remaining
    block gives ``A``.  ``noise_std`` (per state, only its ratios matter) whitens the
    states first; TLS assumes equal noise in every (whitened) state.
    """
    n_x, n_u = X.shape[1], U.shape[1]
    w = np.ones(n_x) if noise_std is None else noise_std
    Xs, Ys = X / w, Y / w
    R = scipy.linalg.qr(np.hstack([U, Xs, Ys]), mode="r")[0]
    R11, R12, R1y = R[:n_u, :n_u], R[:n_u, n_u:n_u + n_x], R[:n_u, n_u + n_x:]
    block = R[n_u:n_u + 2 * n_x, n_u:]
    V = np.linalg.svd(block)[2].T
    V12, V22 = V[:n_x, n_x:], V[n_x:, n_x:]
    if np.linalg.cond(V22) > 1e12:
        raise ModelError("identify('dmdc', method='tls'): the total-least-squares problem has no solution "
                         "(the smallest singular subspace is orthogonal to the targets); use method='lstsq'")
    theta_x = -V12 @ np.linalg.inv(V22)            # Xs @ theta_x ~ Ys given U
    theta_u = scipy.linalg.solve_triangular(R11, R1y - R12 @ theta_x) if n_u else np.zeros((0, n_x))
    A_s, B_s = theta_x.T, theta_u.T
    return (w[:, None] * A_s / w[None, :]), w[:, None] * B_s


def _dmdc_fb(X, U, Y):
    """Forward-backward DMDc: ``A = (A_f A_b^-1)^(1/2)``, then ``B`` by least squares given A.

    Noise on the regressors shrinks the forward estimate ``A_f`` (of A) and the
    backward estimate ``A_b`` (of A^-1) alike, so the product ``A_f A_b^-1 ~ A^2`` is
    free of that bias to first order (Dawson et al. 2016).  ``B`` then follows from
    ``Y - X A' = U B'``, which has noise only on the targets (unbiased).
    """
    A_f, _ = _lstsq_AB(X, U, Y)
    A_b, _ = _lstsq_AB(Y, U, X)
    if np.linalg.cond(A_b) > 1e12:
        raise ModelError("identify('dmdc', method='fb'): the backward propagator is singular (a state does not "
                         "change the next state); use method='lstsq' or 'tls'")
    M = A_f @ np.linalg.inv(A_b)
    ev_f = np.linalg.eigvals(A_f)
    if np.all(ev_f.real > 0):
        # The principal square root is the branch near A_f when A_f has no eigenvalue in
        # the left half plane (sampling well above the plant's frequencies).
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            A = scipy.linalg.sqrtm(M)
    else:
        mu, V = np.linalg.eig(M)
        d = np.diag(np.linalg.solve(V, A_f @ V))
        r = np.sqrt(mu.astype(complex))
        r = np.where(np.abs(r - d) <= np.abs(-r - d), r, -r)
        A = V @ np.diag(r) @ np.linalg.inv(V)
    if np.max(np.abs(np.imag(A))) > 1e-6 * max(1.0, np.max(np.abs(A))):
        raise ModelError("identify('dmdc', method='fb'): A_f A_b^-1 has no real square root (the data is too "
                         "noisy or too short for forward-backward DMD); use method='tls' or 'lstsq'")
    A = np.real(A)
    B = scipy.linalg.lstsq(U, Y - X @ A.T)[0].T
    return A, B


def _check_rank(name, value, low, high):
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not low <= value <= high:
        raise DataError(f"{name}: expected an int in [{low}, {high}], received {value!r}")
    return int(value)
