"""Time-varying references ``x_ref(t)`` that a tracking controller sees over its horizon.

A :class:`Reference` is a function of time (seconds) that returns the reference state,
evaluated at the sampling instants.  A :class:`~idcontrol.task.Task` with a
``reference`` is a tracking task: MPC and NMPC see ``x_ref`` over their whole
horizon (preview), the closed-loop cost is taken about ``x_ref(t_k)`` at each step.

>>> ref = Reference.sines(x_ref=[0.0, 0.0], amplitude=[2.5, 0.0], period=6.0)
>>> ref.window(t0=0.0, n=4, dt=0.1).shape
(5, 2)

Constructors: :meth:`Reference.sines`, :meth:`Reference.steps`, :meth:`Reference.square`,
:meth:`Reference.sampled`, :meth:`Reference.constant`; :meth:`Reference.affine` maps one
(``M r(t) + offset``: the outputs a task tracks, their states in a model, a shift).  The velocity that goes with a
sinusoidal position (its time derivative) is filled in by :meth:`sines` when asked
(``rates={0: 1}``: state 1 is the derivative of state 0), so that a tracked velocity is
consistent with the tracked position.

This module sits in the bottom layer (numpy and :mod:`idcontrol.errors` only).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import DataError, ShapeError, as_array, check_positive

__all__ = ["Reference"]


def _frozen(a) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Reference:
    """A reference trajectory ``x_ref(t)``, t in seconds from the start of the run.

    Build one with a constructor (:meth:`sines`, :meth:`steps`, :meth:`square`,
    :meth:`sampled`, :meth:`constant`) rather than directly.

    Attributes
    ----------
    kind : str
        ``"sines"``, ``"steps"``, ``"square"``, ``"sampled"``, ``"constant"`` or ``"affine"``.
    n_x : int
        Length of the reference state.
    params : dict
        The constructor's arguments (arrays read-only), for reports and equality.
    """

    kind: str
    n_x: int
    params: dict = field(default_factory=dict)

    # --- evaluation --------------------------------------------------------------------------
    def at(self, t) -> np.ndarray:
        """The reference at time(s) ``t``: shape (n_x,) for a scalar t, (len(t), n_x) for an array."""
        t_arr = np.asarray(t, dtype=float)
        scalar = t_arr.ndim == 0
        t_arr = np.atleast_1d(t_arr)
        out = getattr(self, f"_eval_{self.kind}")(t_arr)
        return out[0] if scalar else out

    def window(self, t0: float, n: int, dt: float) -> np.ndarray:
        """``x_ref`` at ``t0, t0 + dt, ..., t0 + n dt``: shape (n + 1, n_x), the preview of a horizon of n steps."""
        return self.at(t0 + dt * np.arange(n + 1))

    def __eq__(self, other):
        if not isinstance(other, Reference):
            return NotImplemented
        if (self.kind, self.n_x, set(self.params)) != (other.kind, other.n_x, set(other.params)):
            return False
        return all(self.params[k] == other.params[k] if isinstance(self.params[k], Reference)
                   else np.array_equal(np.asarray(self.params[k]), np.asarray(other.params[k])) for k in self.params)

    __hash__ = None

    def describe(self) -> str:
        """One line for reports, e.g. ``sines(amplitude=[2.5, 0], period=6 s)``."""
        p = self.params
        if self.kind == "sines":
            return f"sines(amplitude={np.round(p['amplitude'], 4).tolist()}, period={p['period']:g} s)"
        if self.kind == "square":
            return f"square(amplitude={np.round(p['amplitude'], 4).tolist()}, period={p['period']:g} s)"
        if self.kind == "steps":
            return f"steps(at {np.round(p['times'], 4).tolist()} s)"
        if self.kind == "sampled":
            return f"sampled({len(p['t'])} points over {p['t'][-1] - p['t'][0]:g} s)"
        if self.kind == "affine":
            return f"affine({p['base'].describe()})"
        return f"constant({np.round(p['x_ref'], 4).tolist()})"

    # --- constructors -------------------------------------------------------------------------
    @classmethod
    def constant(cls, x_ref) -> "Reference":
        """``x_ref(t) = x_ref`` for all t."""
        x_ref = as_array("Reference.constant: x_ref", x_ref, ndim=1)
        return cls("constant", x_ref.shape[0], {"x_ref": _frozen(x_ref)})

    @classmethod
    def sines(cls, x_ref, amplitude, period: float, *, phase=0.0, rates: dict | None = None) -> "Reference":
        """``x_ref + amplitude * sin(2 pi t / period + phase)``, per state.

        Parameters
        ----------
        x_ref : array-like, shape (n_x,)
            The centre of the oscillation.
        amplitude : array-like, shape (n_x,)
            Amplitude per state (0 for a state held at ``x_ref``), state units.
        period : float
            Period, s.
        phase : float or array-like, shape (n_x,)
            Phase, rad.
        rates : dict {int: int}, optional
            ``{i: j}``: state j is the time derivative of state i, so its reference is
            ``d/dt`` of state i's (e.g. ``{0: 1}`` for position and velocity of a cart);
            ``amplitude[j]`` must then be 0.
        """
        x_ref = as_array("Reference.sines: x_ref", x_ref, ndim=1)
        n = x_ref.shape[0]
        amp = np.broadcast_to(as_array("Reference.sines: amplitude", amplitude), (n,)).astype(float)
        ph = np.broadcast_to(as_array("Reference.sines: phase", phase), (n,)).astype(float)
        period = check_positive("Reference.sines", "period", period, error=DataError)
        rates = dict(rates or {})
        for i, j in rates.items():
            if not (0 <= i < n and 0 <= j < n) or i == j:
                raise DataError(f"Reference.sines: rates: expected pairs of distinct state indices in [0, {n}), "
                                f"received {i}: {j}")
            if amp[j] != 0:
                raise DataError(f"Reference.sines: rates: state {j} is the derivative of state {i}, so expected "
                                f"amplitude[{j}] = 0, received {amp[j]}")
        return cls("sines", n, {"x_ref": _frozen(x_ref), "amplitude": _frozen(amp), "period": period,
                                "phase": _frozen(ph), "rates": tuple(sorted(rates.items()))})

    @classmethod
    def square(cls, x_ref, amplitude, period: float) -> "Reference":
        """``x_ref + amplitude`` for the first half of each period, ``x_ref - amplitude`` for the second."""
        x_ref = as_array("Reference.square: x_ref", x_ref, ndim=1)
        n = x_ref.shape[0]
        amp = np.broadcast_to(as_array("Reference.square: amplitude", amplitude), (n,)).astype(float)
        period = check_positive("Reference.square", "period", period, error=DataError)
        return cls("square", n, {"x_ref": _frozen(x_ref), "amplitude": _frozen(amp), "period": period})

    @classmethod
    def steps(cls, times, values) -> "Reference":
        """Piecewise constant: ``values[i]`` from ``times[i]`` (s) on; ``times[0]`` must be 0."""
        times = as_array("Reference.steps: times", times, ndim=1)
        values = as_array("Reference.steps: values", values, ndim=2)
        if times.size == 0 or times[0] != 0.0 or np.any(np.diff(times) <= 0):
            raise DataError(f"Reference.steps: times: expected increasing times starting at 0, received "
                            f"{times.tolist()}")
        if values.shape[0] != times.shape[0]:
            raise ShapeError(f"Reference.steps: values: expected one row per time ({times.shape[0]}), received "
                             f"shape {values.shape}")
        return cls("steps", values.shape[1], {"times": _frozen(times), "values": _frozen(values)})

    @classmethod
    def sampled(cls, t, x, *, interpolate: bool = True) -> "Reference":
        """A recorded trajectory: ``x[i]`` at ``t[i]``; linear interpolation between samples (or hold with
        ``interpolate=False``), the last sample held after the end."""
        t = as_array("Reference.sampled: t", t, ndim=1)
        x = as_array("Reference.sampled: x", x, ndim=2)
        if t.shape[0] != x.shape[0] or t.shape[0] < 1:
            raise ShapeError(f"Reference.sampled: expected x of shape ({t.shape[0]}, n_x) matching t, received "
                             f"shape {x.shape}")
        if t[0] != 0.0 or np.any(np.diff(t) <= 0):
            raise DataError("Reference.sampled: t: expected increasing times starting at 0, received "
                            f"t[0] = {t[0]}{' and a non-increasing step' if np.any(np.diff(t) <= 0) else ''}")
        return cls("sampled", x.shape[1], {"t": _frozen(t), "x": _frozen(x), "interpolate": bool(interpolate)})

    @classmethod
    def affine(cls, base: "Reference", M=None, offset=None) -> "Reference":
        """``M base(t) + offset``: another reference mapped (and shifted).

        Parameters
        ----------
        base : Reference
        M : array-like, shape (n, base.n_x), optional
            Default the identity (then ``n = base.n_x``).
        offset : array-like, shape (n,), optional
            Default zeros.
        """
        if not isinstance(base, Reference):
            raise DataError(f"Reference.affine: base: expected a Reference, received {type(base).__name__}")
        M = np.eye(base.n_x) if M is None else as_array("Reference.affine: M", M, ndim=2)
        if M.shape[1] != base.n_x:
            raise ShapeError(f"Reference.affine: M: expected shape (n, {base.n_x}) (the base has {base.n_x} "
                             f"components), received shape {M.shape}")
        n = M.shape[0]
        offset = np.zeros(n) if offset is None else as_array("Reference.affine: offset", offset, shape=(n,))
        return cls("affine", n, {"base": base, "M": _frozen(M), "offset": _frozen(offset)})

    def select(self, indices) -> "Reference":
        """The components ``indices`` of this reference (a reference of ``len(indices)`` components)."""
        idx = [int(i) for i in np.atleast_1d(indices)]
        if not idx or any(not 0 <= i < self.n_x for i in idx):
            raise DataError(f"Reference.select: expected indices in [0, {self.n_x}), received {idx}")
        return Reference.affine(self, np.eye(self.n_x)[idx])

    # --- evaluators ---------------------------------------------------------------------------
    def _eval_constant(self, t):
        return np.tile(self.params["x_ref"], (t.shape[0], 1))

    def _eval_sines(self, t):
        p = self.params
        w = 2.0 * np.pi / p["period"]
        arg = w * t[:, None] + p["phase"][None, :]
        out = p["x_ref"][None, :] + p["amplitude"][None, :] * np.sin(arg)
        for i, j in p["rates"]:
            out[:, j] = p["x_ref"][j] + p["amplitude"][i] * w * np.cos(arg[:, i])
        return out

    def _eval_square(self, t):
        p = self.params
        phase = np.mod(t + 1e-12, p["period"]) / p["period"]
        sign = np.where(phase < 0.5, 1.0, -1.0)
        return p["x_ref"][None, :] + sign[:, None] * p["amplitude"][None, :]

    def _eval_steps(self, t):
        p = self.params
        i = np.searchsorted(p["times"], t + 1e-9, side="right") - 1
        return p["values"][np.clip(i, 0, None)]

    def _eval_affine(self, t):
        p = self.params
        return p["base"].at(t) @ p["M"].T + p["offset"][None, :]

    def _eval_sampled(self, t):
        p = self.params
        ts, xs = p["t"], p["x"]
        if p["interpolate"]:
            return np.stack([np.interp(t, ts, xs[:, j]) for j in range(xs.shape[1])], axis=1)
        i = np.searchsorted(ts, t + 1e-9, side="right") - 1
        return xs[np.clip(i, 0, None)]
