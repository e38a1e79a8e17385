"""DMDc and EDMDc (Koopman with control): models that are linear in (lifted) snapshots.

Both regress snapshot pairs ``(x_k, u_k) -> x_{k+1}``: DMDc on the state itself,
EDMDc on a lifting ``z = [x; g(x)]`` of observables, so that

    z_{k+1} = A z_k + B u_k,    x_k = C z_k.

Transitions flagged ``clipped`` in the data (the plant hit a wall, a speed or a force
limit) are left out, so a list of trajectories is one set of snapshot pairs, not one
long record.

DMDc (:func:`fit_dmdc`) uses pykoopman's ``DMDc`` regressor.  pykoopman 1.0.5 reports
``A``/``B`` in the coordinates of the truncated SVD of the output snapshots,
``A_r = U_r' A U_r`` and ``B_r = U_r' B``; the physical matrices are recovered as
``A = U_r A_r U_r'`` and ``B = U_r B_r`` with ``U_r`` the regressor's ``ur`` (which
is also pykoopman's ``C`` for identity observables).  The noise-robust variants
``method="tls"`` and ``method="fb"`` are implemented here in numpy/scipy (pykoopman has
neither for DMD with control).

EDMDc (:func:`fit_edmdc`) builds its lifting here (numpy and an identical CasADi
expression, so the lifted model can go into an optimal control problem; pykoopman's
``Polynomial`` observable is broken with scikit-learn >= 1.2 and its observables have
no CasADi form) and solves the lifted least-squares problem itself, with
``scipy.linalg.lstsq`` on column-scaled regressors and an optional ridge penalty.
pykoopman's ``EDMDc`` regressor gives the same ``[A B]`` on these liftings (the tests
check it), but it solves the normal equations (squared condition number: agreement
drops to ~1e-5 with 50 RBFs), has no regularisation, inverts the eigenvector matrix
of ``A`` as a side effect (fails for defective ``A``) and costs a torch import.
"""

from __future__ import annotations

import abc
import itertools
import time
import warnings
from dataclasses import dataclass

import numpy as np

from ..errors import DataError, IncompatibleError, ModelError, as_array, check_name, check_options
from .base import LiftedLinearModel, check_data_for_model

# --------------------------------------------------------------------------------------
# models
# --------------------------------------------------------------------------------------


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

    def __init__(self, A, B, lifting: "Lifting", *, dt: float, **kwargs):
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
# observables
# --------------------------------------------------------------------------------------


class FeatureGroup(abc.ABC):
    """A block of observables with a numpy and an identical CasADi implementation.

    Subclasses set ``names`` (one per observable) and implement ``numpy(x)`` (x of
    shape (N, n_x) -> (N, len(names))) and ``casadi(x)`` (a CasADi vector (n_x,) -> a
    list of len(names) scalar expressions).  They are plain classes rather than
    closures so that a fitted model pickles (benchmarks run in other processes).
    """

    names: tuple[str, ...] = ()
    #: What the group was built from (RBF centres, width), for inspection.
    info: dict | None = None

    @abc.abstractmethod
    def numpy(self, x: np.ndarray) -> np.ndarray:
        """Observables of x (N, n_x) -> (N, len(names))."""

    @abc.abstractmethod
    def casadi(self, x) -> list:
        """The same observables as CasADi expressions of x (n_x,)."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}({', '.join(self.names)})"


class _Trig(FeatureGroup):
    """sin and cos of the states ``idx``."""

    def __init__(self, idx: tuple[int, ...], state_names):
        self.idx = idx
        self.names = tuple(f"{f}({state_names[i]})" for i in idx for f in ("sin", "cos"))

    def numpy(self, x):
        return np.stack([f(x[:, i]) for i in self.idx for f in (np.sin, np.cos)], axis=1)

    def casadi(self, x):
        import casadi as ca
        return [f(x[i]) for i in self.idx for f in (ca.sin, ca.cos)]


#: kinds of trigonometric products: sin q cos q, w^2 sin q, w^2 sin q cos q
_PRODUCT_KINDS = ("sc", "ws", "wsc")


class _TrigProducts(FeatureGroup):
    """Products that rigid-body dynamics with a revolute joint produce.

    For an angle q with rate w: the coupling ``sin q cos q`` (gravity through the mass
    matrix), the centripetal term ``w^2 sin q``, and ``w^2 sin q cos q`` (centripetal
    force through the mass matrix).  The w-terms need a rate state (``<q>_dot``).
    """

    def __init__(self, idx: tuple[int, ...], state_names, kinds=_PRODUCT_KINDS):
        self.spec = []  # (angle index, rate index or None, kind)
        names = []
        for i in idx:
            q, r = state_names[i], _rate_of(i, state_names)
            for kind in kinds:
                if kind == "sc":
                    self.spec.append((i, None, kind))
                    names.append(f"sin({q})*cos({q})")
                elif r is not None:
                    self.spec.append((i, r, kind))
                    names.append(f"{state_names[r]}^2*sin({q})" + (f"*cos({q})" if kind == "wsc" else ""))
        self.names = tuple(names)

    @staticmethod
    def _term(kind, q, w, sin, cos):
        if kind == "sc":
            return sin(q) * cos(q)
        if kind == "ws":
            return w**2 * sin(q)
        return w**2 * sin(q) * cos(q)

    def numpy(self, x):
        cols = [self._term(k, x[:, i], None if r is None else x[:, r], np.sin, np.cos) for i, r, k in self.spec]
        return np.stack(cols, axis=1) if cols else np.zeros((x.shape[0], 0))

    def casadi(self, x):
        import casadi as ca
        return [self._term(k, x[i], None if r is None else x[r], ca.sin, ca.cos) for i, r, k in self.spec]


class _Polynomial(FeatureGroup):
    """All monomials of degree 2..degree of the states ``idx``."""

    def __init__(self, degree: int, idx: tuple[int, ...], state_names):
        self.monomials = [m for d in range(2, degree + 1) for m in itertools.combinations_with_replacement(idx, d)]
        self.names = tuple("*".join(state_names[i] + (f"^{m.count(i)}" if m.count(i) > 1 else "")
                                    for i in sorted(set(m))) for m in self.monomials)

    def numpy(self, x):
        if not self.monomials:
            return np.zeros((x.shape[0], 0))
        return np.stack([np.prod(x[:, list(m)], axis=1) for m in self.monomials], axis=1)

    def casadi(self, x):
        out = []
        for m in self.monomials:
            term = x[m[0]]
            for i in m[1:]:
                term = term * x[i]
            out.append(term)
        return out


class _RBF(FeatureGroup):
    """Radial basis functions of the standardised state ``(x - mean) / scale``."""

    def __init__(self, mean, scale, centers, width: float, kernel: str):
        self.mean, self.scale, self.centers, self.width, self.kernel = mean, scale, centers, width, kernel
        self.names = tuple(f"rbf{j}" for j in range(centers.shape[0]))
        self.info = {"centers": mean + centers * scale, "width": width, "kernel": kernel}

    def _phi(self, r2, exp, log):
        if self.kernel == "gauss":
            return exp(-r2 / (2.0 * self.width**2))
        # thin plate (r/w)^2 log(r/w); the tiny offset makes it 0 (not NaN) at a centre
        return 0.5 * (r2 / self.width**2) * log(r2 / self.width**2 + 1e-300)

    def numpy(self, x):
        xs = (x - self.mean) / self.scale
        r2 = ((xs[:, None, :] - self.centers[None, :, :]) ** 2).sum(-1)
        return self._phi(r2, np.exp, np.log)

    def casadi(self, x):
        import casadi as ca
        xs = (x - ca.DM(self.mean)) / ca.DM(self.scale)
        return [self._phi(ca.sumsqr(xs - ca.DM(c)), ca.exp, ca.log) for c in self.centers]


class _Custom(FeatureGroup):
    """A user observable ``(name, numpy_fn, casadi_fn)`` (picklable if its functions are)."""

    def __init__(self, name, numpy_fn, casadi_fn):
        self.names = (name,)
        self.numpy_fn, self.casadi_fn = numpy_fn, casadi_fn

    def numpy(self, x):
        return np.asarray(self.numpy_fn(x), dtype=float).reshape(-1, 1)

    def casadi(self, x):
        return [self.casadi_fn(x)]


@dataclass(frozen=True)
class Lifting:
    """``z = lift(x) = [x; g_1(x); ...]``: the state followed by groups of observables."""

    state_names: tuple[str, ...]
    groups: tuple[FeatureGroup, ...]

    @property
    def n_x(self) -> int:
        return len(self.state_names)

    @property
    def names(self) -> tuple[str, ...]:
        return self.state_names + tuple(n for g in self.groups for n in g.names)

    @property
    def n_z(self) -> int:
        return len(self.names)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Lift states x (N, n_x) to (N, n_z)."""
        with np.errstate(all="ignore"):
            parts = [x] + [np.asarray(g.numpy(x), dtype=float).reshape(x.shape[0], len(g.names))
                           for g in self.groups]
        return np.hstack(parts)

    def casadi(self, x):
        """Lift a CasADi vector x (n_x,) to an (n_z,) expression."""
        import casadi as ca
        terms = [x[i] for i in range(self.n_x)]
        for g in self.groups:
            terms.extend(g.casadi(x))
        return ca.vertcat(*terms)


#: Substrings that mark a state as an angle (for the "trig" observables).
_ANGLE_WORDS = ("theta", "angle", "phi", "psi")


def _is_angle(name: str) -> bool:
    return any(w in name.lower() for w in _ANGLE_WORDS) and not name.lower().endswith(("_dot", "rate", "dot"))


def _state_indices(option: str, value, state_names: tuple[str, ...]) -> tuple[int, ...]:
    """Indices of the states named or indexed in ``value``."""
    if isinstance(value, (str, int, np.integer)):
        value = [value]
    out = []
    for v in value:
        if isinstance(v, str):
            if v not in state_names:
                raise DataError(f"{option}: expected state names from {list(state_names)} or indices, received {v!r}")
            out.append(state_names.index(v))
        elif isinstance(v, (int, np.integer)) and not isinstance(v, bool) and 0 <= v < len(state_names):
            out.append(int(v))
        else:
            raise DataError(f"{option}: expected state names or indices in [0, {len(state_names)}), received {v!r}")
    if len(set(out)) != len(out):
        raise DataError(f"{option}: expected distinct states, received {list(value)}")
    return tuple(out)


def _angle_states(trig_states, state_names, kind: str) -> tuple[int, ...]:
    if trig_states is not None:
        return _state_indices("trig_states", trig_states, state_names)
    found = tuple(i for i, n in enumerate(state_names) if _is_angle(n))
    if not found:
        raise DataError(f"observables={kind!r}: no state looks like an angle (names {list(state_names)}); "
                        "pass trig_states=[names or indices] to choose the states to take sin/cos of")
    return found


def _rate_of(i: int, state_names) -> int | None:
    """Index of the rate of angle state ``i`` (``<name>_dot`` and the like), or None."""
    name = state_names[i]
    for cand in (f"{name}_dot", f"{name}dot", f"d{name}", f"{name}_rate"):
        if cand in state_names:
            return state_names.index(cand)
    return None


def _rbf_group(X: np.ndarray, *, n_centers: int, width, kernel: str, centers: str, seed) -> _RBF:
    """RBFs of the standardised state with centres picked from the training states ``X``."""
    from scipy.cluster.vq import kmeans2
    rng = np.random.default_rng(seed)
    scale = X.std(axis=0)
    scale = np.where(scale > 0, scale, 1.0)
    mean = X.mean(axis=0)
    Xs = (X - mean) / scale
    if n_centers > Xs.shape[0]:
        raise DataError(f"n_centers: expected at most the number of training states ({Xs.shape[0]}), "
                        f"received {n_centers}")
    if centers == "kmeans":
        C, _ = kmeans2(Xs, n_centers, minit="++", seed=rng)
    else:
        C = Xs[rng.choice(Xs.shape[0], size=n_centers, replace=False)]
    if width is None:
        # Median distance between centres: each basis function then overlaps its neighbours.
        d = np.sqrt(((C[:, None, :] - C[None, :, :]) ** 2).sum(-1))
        off = d[~np.eye(n_centers, dtype=bool)]
        width = float(np.median(off)) if off.size and np.median(off) > 0 else 1.0
    return _RBF(mean, scale, C, float(width), kernel)


def _custom_group(item, X, n_x) -> _Custom:
    if not (isinstance(item, tuple) and len(item) == 3 and isinstance(item[0], str)
            and callable(item[1]) and callable(item[2])):
        raise DataError("observables: a custom observable must be a tuple (name, numpy_fn, casadi_fn) with "
                        f"numpy_fn(x (N, n_x)) -> (N,) and casadi_fn(x (n_x,)) -> scalar, received {item!r}")
    name, np_fn, ca_fn = item
    val = np.asarray(np_fn(X[:3]), dtype=float)
    if val.shape not in ((3,), (3, 1)):
        raise DataError(f"custom observable {name!r}: numpy_fn(x) with x of shape (3, {n_x}) must return shape (3,), "
                        f"received shape {val.shape}")
    import casadi as ca
    xs = ca.SX.sym("x", n_x)
    f = ca.Function("g", [xs], [ca_fn(xs)])
    for row, v in zip(X[:3], val.reshape(3)):
        c = float(f(row))
        if not np.isclose(c, v, rtol=1e-9, atol=1e-9):
            raise DataError(f"custom observable {name!r}: numpy_fn and casadi_fn disagree at x={row.tolist()}: "
                            f"{v!r} vs {c!r}")
    return _Custom(name, np_fn, ca_fn)


_BUILTIN_OBSERVABLES = ("auto", "state", "rbf", "polynomial", "trig", "trig_products")


def build_lifting(X: np.ndarray, state_names: tuple[str, ...], observables="auto", *, n_centers: int = 20,
                  rbf_width=None, rbf_kernel: str = "gauss", centers: str = "kmeans", seed=0, degree: int = 2,
                  poly_states=None, trig_states=None) -> Lifting:
    """Build the lifting ``z = [x; g(x)]`` from an observables specification.

    Parameters
    ----------
    X : ndarray, shape (N, n_x)
        Training states (RBF centres and scales are taken from them).
    observables : str, tuple (name, numpy_fn, casadi_fn), or a list of them
        ``"auto"`` (default): sin q, cos q and w^2 sin q for each angle state q (its
        name contains theta/angle/phi/psi; w its rate ``<q>_dot``), else the state alone.
        ``"state"``: no extra observables (EDMDc = DMDc without SVD truncation).
        ``"rbf"``, ``"polynomial"``, ``"trig"``, ``"trig_products"`` (see
        :func:`fit_edmdc`); a custom ``(name, numpy_fn, casadi_fn)``; or a list that
        combines any of these.
    """
    n_x = X.shape[1]
    single_custom = isinstance(observables, tuple) and len(observables) == 3 and callable(observables[1])
    items = [observables] if isinstance(observables, str) or single_custom else list(observables)
    if not items:
        raise DataError("observables: expected a name, a custom (name, numpy_fn, casadi_fn) or a non-empty list, "
                        "received an empty list")
    groups: list[FeatureGroup] = []
    for item in items:
        if not isinstance(item, str):
            groups.append(_custom_group(item, X, n_x))
            continue
        check_name("observables", item, _BUILTIN_OBSERVABLES)
        if item == "auto":
            angles = tuple(i for i, n in enumerate(state_names) if _is_angle(n))
            if trig_states is not None:
                angles = _state_indices("trig_states", trig_states, state_names)
            if angles:
                # Measured on closed-loop cart-pole data (see fit_edmdc): sin/cos plus the
                # centripetal rate^2 sin(q) predicts best in z and as well as any re-lifted.
                groups += [_Trig(angles, state_names), _TrigProducts(angles, state_names, kinds=("ws",))]
        elif item == "state":
            pass
        elif item == "trig":
            groups.append(_Trig(_angle_states(trig_states, state_names, item), state_names))
        elif item == "trig_products":
            groups.append(_TrigProducts(_angle_states(trig_states, state_names, item), state_names))
        elif item == "polynomial":
            idx = tuple(range(n_x)) if poly_states is None else _state_indices("poly_states", poly_states, state_names)
            groups.append(_Polynomial(degree, idx, state_names))
        elif item == "rbf":
            groups.append(_rbf_group(X, n_centers=n_centers, width=rbf_width, kernel=rbf_kernel, centers=centers,
                                     seed=seed))
    lifting = Lifting(tuple(state_names), tuple(g for g in groups if g.names))
    names = lifting.names
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise DataError(f"observables: the same observable appears twice: {dup}; list each kind once")
    return lifting


# --------------------------------------------------------------------------------------
# regressions
# --------------------------------------------------------------------------------------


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
    import scipy.linalg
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
    import scipy.linalg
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
    import scipy.linalg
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


def _training_data(where, data, keep_clipped):
    from ..data import as_trajectories, require_informative, stack_transitions
    trajs = as_trajectories(data)
    require_informative(trajs, where)
    X, U, Y = stack_transitions(trajs, keep_clipped=bool(keep_clipped))
    return trajs, X, U, Y


def _check_rank(name, value, low, high):
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not low <= value <= high:
        raise DataError(f"{name}: expected an int in [{low}, {high}], received {value!r}")
    return int(value)


_DMDC_OPTIONS = ("svd_rank", "svd_output_rank", "keep_clipped", "method", "noise_std")
_DMDC_METHODS = ("lstsq", "tls", "fb")


def fit_dmdc(data, *, svd_rank: int | None = None, svd_output_rank: int | None = None,
             keep_clipped: bool = False, method: str = "lstsq", noise_std=None, **options) -> DMDcModel:
    """Fit ``x_{k+1} = A x_k + B u_k`` by dynamic mode decomposition with control.

    Parameters
    ----------
    data : Trajectory or list of Trajectory
        All snapshot pairs of all trajectories form one regression.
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
        ratios matter); default equal in the units of the data.

    Returns
    -------
    DMDcModel
        ``A``, ``B`` in physical coordinates; ``info`` holds the method, the number of
        transitions used and left out, and for ``"lstsq"`` pykoopman's reduced
        ``A_r``, ``B_r`` and basis ``U_r``.
    """
    check_options("identify('dmdc')", options, _DMDC_OPTIONS)
    check_name("DMDc method", method, _DMDC_METHODS)
    trajs, X, U, Y = _training_data("identify('dmdc')", data, keep_clipped)
    n_x, n_u = X.shape[1], U.shape[1]
    check_data_for_model("dmdc", X.shape[0], n_x + n_u)
    if method != "lstsq" and (svd_rank is not None or svd_output_rank is not None):
        raise IncompatibleError(f"identify('dmdc'): svd_rank/svd_output_rank apply to method='lstsq' only, "
                                f"received method={method!r} with svd_rank={svd_rank!r}, "
                                f"svd_output_rank={svd_output_rank!r}")
    if method != "tls" and noise_std is not None:
        raise IncompatibleError(f"identify('dmdc'): noise_std applies to method='tls' only, received method={method!r}")
    svd_rank = _check_rank("svd_rank", svd_rank, 1, n_x + n_u)
    r = n_x + n_u if svd_rank is None else svd_rank
    svd_output_rank = _check_rank("svd_output_rank", svd_output_rank, 1, min(r, n_x))
    if noise_std is not None:
        noise_std = as_array("noise_std", noise_std, shape=(n_x,))
        if np.any(noise_std <= 0):
            raise DataError(f"noise_std: expected positive values, received {noise_std.tolist()}")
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


_EDMDC_OPTIONS = ("observables", "n_centers", "rbf_width", "rbf_kernel", "centers", "seed", "degree",
                  "poly_states", "trig_states", "ridge", "keep_clipped")


def fit_edmdc(data, *, observables="auto", n_centers: int = 20, rbf_width: float | None = None,
              rbf_kernel: str = "gauss", centers: str = "kmeans", seed: int | None = 0, degree: int = 2,
              poly_states=None, trig_states=None, ridge: float = 0.0, keep_clipped: bool = False,
              **options) -> EDMDcModel:
    """Fit an EDMDc (Koopman with control) model ``z+ = A z + B u`` on lifted snapshots.

    The lifting is ``z = [x; g(x)]`` (state first, so ``C = [I 0]``), built here in
    numpy with an identical CasADi expression.  ``[A B]`` minimises
    ``||Z+ - Z A' - U B'||_F^2 + ridge * N * ||[A B] S||^2`` over the N snapshot pairs
    (S scales each regressor to unit RMS), solved here by ``scipy.linalg.lstsq``
    rather than by pykoopman's EDMDc regressor (same result without ridge, see the
    module docstring for why).

    Parameters
    ----------
    data : Trajectory or list of Trajectory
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

    Returns
    -------
    EDMDcModel
    """
    check_options("identify('edmdc')", options, _EDMDC_OPTIONS)
    check_name("rbf_kernel", rbf_kernel, ("gauss", "thinplate"))
    check_name("centers", centers, ("kmeans", "random"))
    if isinstance(n_centers, bool) or not isinstance(n_centers, (int, np.integer)) or n_centers < 1:
        raise DataError(f"n_centers: expected an int >= 1, received {n_centers!r}")
    if isinstance(degree, bool) or not isinstance(degree, (int, np.integer)) or degree < 2:
        raise DataError(f"degree: expected an int >= 2, received {degree!r}")
    if rbf_width is not None and not (np.isscalar(rbf_width) and np.isfinite(rbf_width) and rbf_width > 0):
        raise DataError(f"rbf_width: expected a number > 0 (standardised units) or None, received {rbf_width!r}")
    if not (np.isscalar(ridge) and np.isfinite(ridge) and ridge >= 0):
        raise DataError(f"ridge: expected a number >= 0, received {ridge!r}")
    trajs, X, U, Y = _training_data("identify('edmdc')", data, keep_clipped)
    t0 = time.perf_counter()
    lifting = build_lifting(X, trajs[0].state_names, observables, n_centers=int(n_centers), rbf_width=rbf_width,
                            rbf_kernel=rbf_kernel, centers=centers, seed=seed, degree=int(degree),
                            poly_states=poly_states, trig_states=trig_states)
    check_data_for_model("edmdc", X.shape[0], lifting.n_z + U.shape[1])
    Z, Zp = lifting(X), lifting(Y)
    if not (np.all(np.isfinite(Z)) and np.all(np.isfinite(Zp))):
        raise DataError("identify('edmdc'): the observables are not finite on the training data "
                        f"({lifting.names}); choose observables defined on the data")
    A, B = _ridge_AB(Z, U, Zp, float(ridge))
    fit_time = time.perf_counter() - t0
    residual = Zp[:, :X.shape[1]] - (Z @ A.T + U @ B.T)[:, :X.shape[1]]
    info = {"observables": lifting.names, "ridge": float(ridge), "n_transitions": int(X.shape[0]),
            "n_left_out": int(sum(tr.n_steps for tr in trajs) - X.shape[0]),
            "train_one_step_rmse": np.sqrt((residual**2).mean(axis=0)).tolist(),
            "spectral_radius": float(np.max(np.abs(np.linalg.eigvals(A))))}
    for g in lifting.groups:
        if g.info:
            info["rbf"] = g.info
    return EDMDcModel(A, B, lifting, dt=trajs[0].dt, state_names=trajs[0].state_names,
                      input_names=trajs[0].input_names, fit_time=fit_time, info=info)


def _ridge_AB(Z, U, Zp, ridge):
    """[A B] of ``Zp ~ Z A' + U B'`` with an optional ridge penalty on scaled regressors."""
    import scipy.linalg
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


__all__ = ["fit_dmdc", "fit_edmdc", "DMDcModel", "EDMDcModel", "Lifting", "FeatureGroup", "build_lifting"]
