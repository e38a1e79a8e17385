"""The SINDYc library: candidate features as symbolic terms, evaluated in numpy and CasADi.

Every library term is a symbolic description (a product of factors such as
``theta^2`` or ``force cos(theta)``) that one evaluator turns into numpy arrays *and*
CasADi expressions, so the CasADi step of a fitted model is rebuilt from the
coefficients and the terms alone, never by calling pysindy, and equals ``predict`` to
rounding.  Custom terms ``(name, numpy_fn, casadi_fn)`` are checked against each other
on the data (:func:`check_custom_terms`).  The fit that uses the library is
:func:`idcontrol.models.sindyc.fit_sindyc`.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..errors import DataError, IncompatibleError, check_name

__all__ = ["LIBRARIES", "Term", "features_numpy", "features_casadi", "build_library", "build_denominator",
           "circle_terms", "check_custom_terms"]

#: Built-in library names accepted by ``library=``.
LIBRARIES = ("identity", "polynomial", "control_affine", "fourier", "trig", "circle")


@dataclass(frozen=True)
class Term:
    """One candidate feature of a SINDy library.

    A built-in term is a product of ``factors``, each ``(kind, index, power)`` with
    ``kind`` one of ``"x"`` (state ``index`` to the integer ``power``), ``"u"``
    (input ``index`` to ``power``), ``"sin"``/``"cos"`` (of ``power`` times state
    ``index``).  No factors is the constant 1.  A custom term instead carries
    ``np_fn(x (N, n_x), u (N, n_u)) -> (N,)`` and ``ca_fn(x, u) -> scalar`` (CasADi).
    """

    name: str
    factors: tuple[tuple[str, int, int], ...] = ()
    np_fn: Callable | None = None
    ca_fn: Callable | None = None

    @property
    def key(self):
        """Identity used to drop duplicates when libraries are combined."""
        return self.factors if self.np_fn is None else ("custom", self.name)


def _eval_factors(factors, x_cols, u_cols, sin, cos):
    # One evaluator for numpy columns and CasADi scalars: the two backends run the same
    # sequence of operations, so the CasADi step equals predict to rounding.
    out = None
    for kind, i, p in factors:
        if kind == "x":
            f = x_cols[i]
            for _ in range(p - 1):
                f = f * x_cols[i]
        elif kind == "u":
            f = u_cols[i]
            for _ in range(p - 1):
                f = f * u_cols[i]
        elif kind == "sin":
            f = sin(p * x_cols[i]) if p != 1 else sin(x_cols[i])
        else:  # "cos"
            f = cos(p * x_cols[i]) if p != 1 else cos(x_cols[i])
        out = f if out is None else out * f
    return out


def features_numpy(terms, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Feature matrix ``theta(x, u)``, shape ``(N, n_features)``, for x (N, n_x), u (N, n_u)."""
    n = x.shape[0]
    x_cols = [x[:, i] for i in range(x.shape[1])]
    u_cols = [u[:, j] for j in range(u.shape[1])]
    cols = []
    for term in terms:
        if term.np_fn is not None:
            col = np.asarray(term.np_fn(x, u), dtype=float).reshape(-1)
            if col.shape != (n,):
                raise DataError(f"custom library term {term.name!r}: numpy function returned shape "
                                f"{np.shape(term.np_fn(x, u))}, expected ({n},)")
        elif not term.factors:
            col = np.ones(n)
        else:
            col = _eval_factors(term.factors, x_cols, u_cols, np.sin, np.cos)
        cols.append(col)
    return np.column_stack(cols) if cols else np.zeros((n, 0))


def features_casadi(terms, x, u):
    """The same features as a CasADi column ``(n_features, 1)`` of symbols ``x``, ``u``."""
    import casadi as ca
    x_cols = [x[i] for i in range(x.shape[0])]
    u_cols = [u[j] for j in range(u.shape[0])]
    out = []
    for term in terms:
        if term.ca_fn is not None:
            out.append(term.ca_fn(x, u))
        elif not term.factors:
            out.append(ca.DM(1.0))
        else:
            out.append(_eval_factors(term.factors, x_cols, u_cols, ca.sin, ca.cos))
    return ca.vertcat(*out)


def _monomials(variables, degree, min_degree=0):
    """Products of ``variables`` (list of (kind, index, name)) of total degree in [min, max]."""
    terms = []
    for d in range(min_degree, degree + 1):
        for combo in itertools.combinations_with_replacement(range(len(variables)), d):
            counts = {}
            for v in combo:
                counts[v] = counts.get(v, 0) + 1
            factors = tuple((variables[v][0], variables[v][1], p) for v, p in sorted(counts.items()))
            name = " ".join(variables[v][2] + (f"^{p}" if p > 1 else "") for v, p in sorted(counts.items()))
            terms.append(Term(name or "1", factors))
    return terms


def resolve_angle(angle, state_names) -> int:
    """Index of the angle state of the ``"circle"`` library: ``angle`` (a name or an
    index) or, when None, the state named ``"theta"``."""
    names = list(state_names)
    if angle is None:
        if "theta" not in names:
            raise DataError(f"identify('sindyc'): library 'circle' needs the angle state: expected angle= (a state "
                            f"name or index) or a state named 'theta', received states {names}")
        return names.index("theta")
    if isinstance(angle, str):
        check_name("angle state", angle, names)
        return names.index(angle)
    if isinstance(angle, bool) or not isinstance(angle, (int, np.integer)) or not 0 <= angle < len(names):
        raise DataError(f"identify('sindyc'): angle: expected a state name or an index in [0, {len(names)}), "
                        f"received {angle!r}")
    return int(angle)


def circle_terms(state_names, input_names, degree, angle, *, multipliers=True) -> list[Term]:
    """The ``"circle"`` library: trigonometric monomials of one angle times the other variables.

    The trigonometric part is ``cos^j(a)`` and ``sin(a) cos^j(a)``, ``j = 0..degree``
    (``sin^2 = 1 - cos^2`` makes higher powers of ``sin`` redundant): a basis of the
    trigonometric polynomials of degree ``degree + 1`` in the angle ``a``.  With
    ``multipliers`` each is multiplied by 1, by every other state, by the square of
    every other state and by every input: the terms of a mechanical system on the
    circle (centripetal ``theta_dot^2 sin``, input ``force cos``, gravity ``sin``),
    with the configuration-dependent inertia ``1 / (c0 + c1 cos^2)`` expanded in
    powers of ``cos^2`` up to ``degree``.  Without ``multipliers`` (and without the
    constant) it is the denominator library of a rational model (``denominator=``).
    """
    a = angle
    aname = state_names[a]
    trig = []
    for j in range(degree + 1):
        cos_f = (("cos", a, 1),) * j
        cos_n = "" if j == 0 else f"cos({aname})" + (f"^{j}" if j > 1 else "")
        trig.append((cos_f, cos_n))
        trig.append(((("sin", a, 1),) + cos_f, " ".join(f for f in (f"sin({aname})", cos_n) if f)))
    if not multipliers:
        return [Term(n, f) for f, n in trig if f]
    mult = [((), "")]
    others = [(i, s) for i, s in enumerate(state_names) if i != a]
    mult += [((("x", i, 1),), s) for i, s in others]
    mult += [((("x", i, 2),), f"{s}^2") for i, s in others]
    mult += [((("u", j, 1),), s) for j, s in enumerate(input_names)]
    terms = []
    for mf, mn in mult:
        for tf, tn in trig:
            terms.append(Term(" ".join(n for n in (mn, tn) if n) or "1", mf + tf))
    return terms


def _builtin_library(name, state_names, input_names, degree, include_bias, n_frequencies, angle=None):
    xs = [("x", i, s) for i, s in enumerate(state_names)]
    us = [("u", j, s) for j, s in enumerate(input_names)]
    low = 0 if include_bias else 1
    if name == "circle":
        return circle_terms(state_names, input_names, degree, resolve_angle(angle, state_names))
    if name == "identity":
        return _monomials(xs + us, 1, 1)
    if name == "polynomial":
        return _monomials(xs + us, degree, low)
    if name == "control_affine":
        # Terms in x up to `degree`, plus u times terms in x up to degree - 1: no powers of u,
        # which a binary PRBS makes exactly collinear with the bias.
        terms = _monomials(xs, degree, low)
        for j, (_, _, uname) in enumerate(us):
            for t in _monomials(xs, degree - 1, 0):
                terms.append(Term(uname if t.name == "1" else f"{uname} {t.name}", (("u", j, 1),) + t.factors))
        return terms
    # fourier / trig: sin and cos of k times each state, k = 1..n_frequencies
    terms = []
    for k in range(1, n_frequencies + 1):
        for i, s in enumerate(state_names):
            arg = s if k == 1 else f"{k} {s}"
            terms.append(Term(f"sin({arg})", (("sin", i, k),)))
            terms.append(Term(f"cos({arg})", (("cos", i, k),)))
    return terms


def build_denominator(denominator, state_names, input_names, *, degree=2, angle=None) -> list[Term]:
    """The denominator terms of a rational model ``dx/dt = Xi theta / (1 + D g)`` (no constant).

    ``"circle"``: the trigonometric monomials of the angle without multipliers
    (:func:`circle_terms`); any other ``library=`` form is built by
    :func:`build_library` and its constant term dropped.
    """
    if denominator == "circle":
        return circle_terms(state_names, input_names, degree, resolve_angle(angle, state_names), multipliers=False)
    terms = build_library(denominator, state_names, input_names, degree=degree, include_bias=False, angle=angle)
    return [t for t in terms if t.factors or t.np_fn is not None]


def _is_custom_term(obj) -> bool:
    return (isinstance(obj, (tuple, list)) and len(obj) == 3 and isinstance(obj[0], str)
            and callable(obj[1]) and callable(obj[2]))


def build_library(library, state_names, input_names, *, degree=2, include_bias=True,
                  n_frequencies=1, angle=None) -> list[Term]:
    """Resolve ``library=`` into a list of :class:`Term` (duplicates dropped, order kept).

    ``library`` is a built-in name (see :data:`LIBRARIES`), a custom term
    ``(name, numpy_fn, casadi_fn)``, or a list mixing both.  ``angle`` (a state name or
    index) is the angle of the ``"circle"`` library (default: the state ``"theta"``).
    """
    if isinstance(library, str) or _is_custom_term(library):
        parts = [library]
    elif isinstance(library, (list, tuple)) and library:
        parts = list(library)
    else:
        raise DataError(f"identify('sindyc'): library: expected one of {', '.join(LIBRARIES)}, a custom term "
                        f"(name, numpy_fn, casadi_fn) or a list of these, received {library!r}")
    terms, seen = [], set()
    for part in parts:
        if isinstance(part, str):
            check_name("SINDYc library", part, LIBRARIES)
            new = _builtin_library(part, state_names, input_names, degree, include_bias, n_frequencies, angle)
        elif _is_custom_term(part):
            new = [Term(part[0], (), part[1], part[2])]
        else:
            raise DataError(f"identify('sindyc'): library entry: expected a name ({', '.join(LIBRARIES)}) or a custom "
                            f"term (name, numpy_fn, casadi_fn), received {part!r}")
        for t in new:
            if t.key not in seen:
                seen.add(t.key)
                terms.append(t)
    return terms


def check_custom_terms(terms, x, u, n_check=8):
    """Custom terms: the numpy and CasADi functions must agree on recorded points."""
    custom = [t for t in terms if t.np_fn is not None]
    if not custom:
        return
    import casadi as ca
    xs, us = ca.SX.sym("x", x.shape[1]), ca.SX.sym("u", u.shape[1])
    idx = np.linspace(0, x.shape[0] - 1, min(n_check, x.shape[0])).astype(int)
    for t in custom:
        try:
            fn = ca.Function("term", [xs, us], [t.ca_fn(xs, us)])
        except Exception as exc:  # noqa: BLE001 -- any failure means the term is not CasADi-compatible
            raise IncompatibleError(f"custom library term {t.name!r}: the CasADi function failed on symbols "
                                    f"({type(exc).__name__}: {exc})") from None
        got_np = features_numpy([t], x[idx], u[idx])[:, 0]
        got_ca = np.array([float(fn(x[i], u[i])) for i in idx])
        if not np.allclose(got_np, got_ca, rtol=1e-9, atol=1e-12):
            raise IncompatibleError(f"custom library term {t.name!r}: the numpy and CasADi functions disagree, "
                                    f"e.g. {got_np[0]!r} vs {got_ca[0]!r} at x={x[idx[0]].tolist()}, "
                                    f"u={u[idx[0]].tolist()}")

