"""Observables of EDMDc: the lifting ``z = lift(x) = [x; g_1(x); ...]``.

Each :class:`FeatureGroup` is a block of observables with a numpy and an identical
CasADi implementation, so a lifted model can go into an optimal control problem;
:class:`Lifting` stacks the state and the groups; :func:`build_lifting` builds one
from an ``observables=`` specification (the option of :func:`~idcontrol.models.edmdc.fit_edmdc`).
"""

from __future__ import annotations

import abc
import itertools
from dataclasses import dataclass

import numpy as np

from ..errors import DataError, check_name

__all__ = ["FeatureGroup", "Lifting", "build_lifting", "BUILTIN_OBSERVABLES"]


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



#: the names observables= accepts besides custom observables
BUILTIN_OBSERVABLES = _BUILTIN_OBSERVABLES
