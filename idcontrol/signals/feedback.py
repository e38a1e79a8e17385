"""Excitation that feeds back the state: :class:`ClosedLoopExcitation` and :class:`EnergyPumping`.

A plant unstable in open loop (the upright pendulum) falls before an open-loop signal has
excited it; :class:`ClosedLoopExcitation` adds a dither to a stabilising state feedback
(:func:`stabilizing_gain`, :func:`closed_loop_excitation` for an idcontrol plant).  A
swing-up needs data from the whole circle, which :class:`EnergyPumping` collects by pumping
the pole's energy toward random levels.  The input of both depends on the state, so they
are policies only (``policy(n_steps, dt, rng)(x, k)``, as :func:`idcontrol.collect` uses
them); asked for an open-loop :meth:`~idcontrol.signals.Signal.sample` they raise
:class:`~idcontrol.signals.NeedsStateError`.

On a plant that measures outputs only (``make_env(plant, observe=...)``) such a policy
sees the outputs, not the state: :class:`OutputFeedback` puts an observer in between,
which rebuilds the state from the measured outputs and the inputs applied -- a
:class:`LinearObserver` (a stationary Kalman filter on a linear model, such as the plant's
nominal linearisation) or a :class:`DifferenceObserver` (the rates of measured positions
as backward differences, for motion over the whole circle).  :func:`closed_loop_excitation`
on an observed idcontrol plant returns the LQR excitation behind a Kalman filter on the
plant's nominal linearisation.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from ..errors import DataError, IncompatibleError, ShapeError, as_array, check_positive
from .base import NeedsStateError, OpenLoopSignal, Signal, _as_rng, _check_bounds, _check_record, _SequencePolicy
from .binary import PRBS

__all__ = ["ClosedLoopExcitation", "EnergyPumping", "stabilizing_gain", "closed_loop_excitation", "OutputFeedback",
           "LinearObserver", "DifferenceObserver"]


# --------------------------------------------------------------------------------------
# closed-loop excitation: a dither on a stabilising state feedback
# --------------------------------------------------------------------------------------

class _FeedbackPolicy(_SequencePolicy):
    """u = u_eq - K (x - x_eq) + dither_k, clipped to [u_min, u_max]."""

    def __init__(self, dither: np.ndarray, gain: np.ndarray, x_eq: np.ndarray, u_eq: np.ndarray,
                 u_min: Any, u_max: Any):
        super().__init__(dither)
        self.gain, self.x_eq, self.u_eq = gain, x_eq, u_eq
        self.lo = -np.inf if u_min is None else np.asarray(u_min, dtype=float)
        self.hi = np.inf if u_max is None else np.asarray(u_max, dtype=float)

    def __call__(self, x: Any, k: int) -> np.ndarray:
        row = self._row(k)
        x = np.asarray(x, dtype=float)
        if x.size != self.x_eq.size:
            raise ShapeError(f"x: expected shape {self.x_eq.shape}, received shape {x.shape}")
        x = x.reshape(self.x_eq.shape)
        u = self.u_eq - self.gain @ (x - self.x_eq) + self.u[row]
        return np.clip(u, self.lo, self.hi)


@dataclass(frozen=True)
class ClosedLoopExcitation(Signal):
    """Dither added to a stabilising state feedback, for plants unstable in open loop.

    ``u_k = clip(u_eq - gain @ (x_k - x_eq) + d_k, u_min, u_max)`` where ``d`` is a sample
    of the open-loop ``dither`` signal.  The input depends on the state, so there is no
    open-loop :meth:`sample` (it raises :class:`NeedsStateError`); use
    :meth:`policy` or pass the excitation to :func:`idcontrol.collect`.

    Data collected in closed loop has an input correlated with the state; the dither
    is what keeps it informative, so make it large enough compared with the feedback
    term ``gain @ (x - x_eq)``.

    Parameters
    ----------
    gain : array-like of shape (n_u, n_x)
        State-feedback gain ``K`` (for example from :func:`stabilizing_gain`).
    dither : OpenLoopSignal
        Excitation added to the feedback, with ``dither.n_u == n_u``.
    x_eq : array-like of shape (n_x,) or None
        Equilibrium state the feedback regulates to, state units.  Default zeros.
    u_eq : array-like of shape (n_u,) or None
        Equilibrium input, input units.  Default zeros.
    u_min, u_max : float, array-like of shape (n_u,) or None
        Saturation bounds on the total input, input units.
    """

    name: ClassVar[str] = "closed_loop"
    gain: Any
    dither: OpenLoopSignal
    x_eq: Any = dataclasses.field(default=None, kw_only=True)
    u_eq: Any = dataclasses.field(default=None, kw_only=True)
    u_min: Any = dataclasses.field(default=None, kw_only=True)
    u_max: Any = dataclasses.field(default=None, kw_only=True)

    def __post_init__(self) -> None:
        gain = as_array("gain", self.gain)
        if gain.ndim != 2 or 0 in gain.shape:
            raise ShapeError(f"gain: expected shape (n_u, n_x), received shape {gain.shape}")
        n_u, n_x = gain.shape
        object.__setattr__(self, "gain", tuple(tuple(float(v) for v in row) for row in gain))
        if not isinstance(self.dither, OpenLoopSignal):
            raise DataError(f"dither: expected an open-loop Signal such as PRBS(...), received "
                            f"{type(self.dither).__name__}")
        if self.dither.n_u != n_u:
            raise IncompatibleError(f"dither: expected n_u = {n_u} (rows of gain), received a dither with "
                                    f"n_u = {self.dither.n_u}")
        x_eq = np.zeros(n_x) if self.x_eq is None else as_array("x_eq", self.x_eq, shape=(n_x,))
        u_eq = np.zeros(n_u) if self.u_eq is None else as_array("u_eq", self.u_eq, shape=(n_u,))
        object.__setattr__(self, "x_eq", tuple(map(float, x_eq)))
        object.__setattr__(self, "u_eq", tuple(map(float, u_eq)))
        u_min, u_max = _check_bounds(n_u, self.u_min, self.u_max)
        object.__setattr__(self, "u_min", u_min)
        object.__setattr__(self, "u_max", u_max)

    @property
    def n_u(self) -> int:
        """Number of inputs (rows of ``gain``)."""
        return len(self.gain)

    @property
    def n_x(self) -> int:
        """Number of states (columns of ``gain``)."""
        return len(self.gain[0])

    def sample(self, n_steps: int, dt: float, rng: Any = None) -> np.ndarray:
        """Not available: the input depends on the state.  Raises :class:`NeedsStateError`."""
        raise NeedsStateError("ClosedLoopExcitation.sample(): the input u = u_eq - gain @ (x - x_eq) + dither "
                              "depends on the state x, so it has no open-loop sample; use "
                              "policy(n_steps, dt, rng)(x, k), or pass the excitation to idcontrol.collect")

    def policy(self, n_steps: int, dt: float, rng: Any = None) -> Callable[[Any, int], np.ndarray]:
        """Sample the dither once and return the feedback policy ``policy(x, k) -> u``.

        Parameters
        ----------
        n_steps : int
            Number of steps (``k`` in ``[0, n_steps)``).
        dt : float
            Sampling period, s.
        rng : None, int or numpy.random.Generator
            Source of randomness for the dither.

        Returns
        -------
        callable
            ``policy(x, k)`` with ``x`` of shape ``(n_x,)`` returns ``u`` of shape
            ``(n_u,)``; the dither sequence is the attribute ``policy.u``.
        """
        dither = self.dither.sample(n_steps, dt, rng)
        return _FeedbackPolicy(dither, np.asarray(self.gain), np.asarray(self.x_eq), np.asarray(self.u_eq),
                               self.u_min, self.u_max)


def stabilizing_gain(A: Any, B: Any, Q: Any = None, R: Any = None) -> np.ndarray:
    """Discrete-time LQR gain ``K`` (``u = -K x``) from ``control.dlqr``.

    Parameters
    ----------
    A : array-like of shape (n_x, n_x)
        Discrete-time state matrix (for example a linearisation of the plant).
    B : array-like of shape (n_x, n_u)
        Discrete-time input matrix.
    Q : array-like of shape (n_x, n_x) or None
        State weight, default identity.
    R : array-like of shape (n_u, n_u) or None
        Input weight, default identity.

    Returns
    -------
    numpy.ndarray, shape (n_u, n_x)
        The gain; ``A - B K`` has all eigenvalues inside the unit circle.
    """
    A = as_array("A", A, ndim=2)
    n_x = A.shape[0]
    A = as_array("A", A, shape=(n_x, n_x))
    B = as_array("B", B, ndim=2)
    B = as_array("B", B, shape=(n_x, None))
    n_u = B.shape[1]
    Q = np.eye(n_x) if Q is None else as_array("Q", Q, shape=(n_x, n_x))
    R = np.eye(n_u) if R is None else as_array("R", R, shape=(n_u, n_u))
    import control

    K, _, _ = control.dlqr(A, B, Q, R)
    return np.asarray(K, dtype=float).reshape(n_u, n_x)


def closed_loop_excitation(env: Any, dither: Any = None, *, x_eq: Any = None, u_eq: Any = None,
                           Q: Any = None, R: Any = None, eps: float = 1e-6) -> "ClosedLoopExcitation | OutputFeedback":
    """Closed-loop excitation for an idcontrol plant: LQR on its nominal physics plus a dither.

    The stabilising gain comes from a finite-difference linearisation of the plant's
    own noise-free step (``env.unwrapped.dynamics``) at ``(x_eq, u_eq)`` -- the role a
    rough first-principles model plays on a real rig.  It only has to keep the plant
    near the operating point while the dither excites it; the identified model does
    not inherit it.

    On a plant that measures outputs (``make_env(plant, observe=...)``) the feedback acts
    on the estimate of a stationary Kalman filter (:class:`LinearObserver`) on the same
    linearisation, measuring the plant's outputs (process noise ``1e-4 I``, measurement
    noise the plant's, at least 1e-3): an :class:`OutputFeedback` is returned.

    Parameters
    ----------
    env : idcontrol plant (``make_env``)
    dither : OpenLoopSignal, optional
        Default ``PRBS(amplitude=0.3 * u_max, min_hold=3)``.
    x_eq, u_eq : array-like, optional
        Operating point, default zeros.
    Q, R : array-like, optional
        LQR weights, default identity.
    """
    plant = getattr(env, "unwrapped", env)
    if not hasattr(plant, "dynamics"):
        raise DataError(f"env: expected an idcontrol plant with a `dynamics(x, u)` method, received "
                        f"{type(plant).__name__}; build ClosedLoopExcitation(gain=..., dither=...) yourself")
    n_x, n_u = plant.n_x, plant.n_u
    x0 = np.zeros(n_x) if x_eq is None else as_array("x_eq", x_eq, shape=(n_x,))
    u0 = np.zeros(n_u) if u_eq is None else as_array("u_eq", u_eq, shape=(n_u,))
    f0 = plant.dynamics(x0, u0)
    A = np.column_stack([(plant.dynamics(x0 + eps * e, u0) - f0) / eps for e in np.eye(n_x)])
    B = np.column_stack([(plant.dynamics(x0, u0 + eps * e) - f0) / eps for e in np.eye(n_u)])
    if dither is None:
        dither = PRBS(amplitude=float(0.3 * np.max(plant.u_max)), min_hold=3)
    excitation = ClosedLoopExcitation(gain=stabilizing_gain(A, B, Q, R), dither=dither, x_eq=x0, u_eq=u0)
    if getattr(plant, "measures_state", True):
        return excitation
    # the plant measures outputs: the feedback acts on a Kalman filter's estimate on the same linearisation
    C = np.asarray(plant.output_matrix, dtype=float)
    noise = np.maximum(np.asarray(plant.measurement_noise, dtype=float), 1e-3)
    observer = LinearObserver.kalman(A, B, C, Q=1e-4 * np.eye(n_x), R=np.diag(noise**2), x_eq=x0, u_eq=u0)
    return OutputFeedback(excitation, observer)


# --------------------------------------------------------------------------------------
# energy pumping (cart-pole): data from the whole circle
# --------------------------------------------------------------------------------------

class _EnergyPolicy(_SequencePolicy):
    """The policy of :class:`EnergyPumping`; ``u`` is the dither, ``levels`` the targets."""

    def __init__(self, sig: "EnergyPumping", dither: np.ndarray, levels: np.ndarray):
        super().__init__(dither)
        self.sig, self.levels = sig, levels
        self.lo = -np.inf if sig.u_min is None else float(np.min(sig.u_min))
        self.hi = np.inf if sig.u_max is None else float(np.max(sig.u_max))

    def __call__(self, x: Any, k: int) -> np.ndarray:
        row = self._row(k)
        x = np.asarray(x, dtype=float).reshape(-1)
        if x.size != 4:
            raise ShapeError(f"x: expected the cart-pole state [x, x_dot, theta, theta_dot] of shape (4,), "
                             f"received shape {x.shape}")
        s = self.sig
        pos, vel, theta, omega = x
        # dE/dt = -m l a cos(theta) theta_dot: pushing against sign(theta_dot cos theta) pumps energy in
        error = self.levels[row] - s.energy_level(x)
        push = -s.amplitude * np.clip(s.pump_gain * error, -1.0, 1.0) * np.sign(omega * np.cos(theta))
        u = push - s.position_gain * pos - s.velocity_gain * vel + self.u[row, 0]
        return np.array([np.clip(u, self.lo, self.hi)])


@dataclass(frozen=True, kw_only=True)
class EnergyPumping(Signal):
    """Energy-pumping excitation of a cart-pole: swings the pole over the whole circle.

    A swing-up needs data from large angles, which excitation about the hanging
    equilibrium never reaches.  This policy pumps the pole's energy toward a target
    level (Astrom and Furuta 2000): ``u = -amplitude * clip(pump_gain * (level_k -
    level(x)), -1, 1) * sign(theta_dot cos theta) - position_gain * x - velocity_gain *
    x_dot + d_k``, clipped to ``[u_min, u_max]``.  The energy level is the pole's energy
    in the cart's frame scaled so that 0 is hanging at rest and 1 is upright at rest::

        level(x) = 1 + ((2 / 3) length theta_dot^2 / gravity + cos(theta) - 1) / 2

    (the pole a uniform rod of half-length ``length``, pivot inertia ``4/3 m length^2``).
    The target ``level_k`` is drawn uniformly from ``[level_min, level_max]`` every
    ``segment`` seconds, so a record holds small swings, swings up to horizontal,
    near-upright passes and (above 1) full turns over the top; the PD term on the
    cart keeps it on the track and the dither ``d`` (default a PRBS of 20 % of
    ``amplitude``) decorrelates the input from the state and starts the swing from rest.

    The state is the cart-pole's ``[x, x_dot, theta, theta_dot]`` (theta = 0 upright).
    Like :class:`ClosedLoopExcitation` it feeds back the state: there is no open-loop
    :meth:`sample`; pass it to :func:`idcontrol.collect`.

    Parameters
    ----------
    amplitude : float
        Largest pumping force, N (default 10).
    level_min, level_max : float
        Range of the target energy levels (default 0.3 and 1.3: from 70-degree swings
        to turns over the top).
    segment : float
        Seconds between new target levels (default 4).
    pump_gain : float
        Force per level error, in units of ``amplitude`` (default 4: saturated until
        within 0.25 of the target).
    position_gain, velocity_gain : float
        PD gains keeping the cart near 0, N/m and N s/m (default 3 and 6: on ``pendulum_swingup``
        the cart stays within 1.9 m of 0 over 8 seeds x 40 s).
    length, gravity : float
        The pole's half-length (m) and gravity (m/s^2) the energy is computed with
        (default those of ``pendulum``, 1 m and 9.81); :meth:`for_plant` takes them
        from an idcontrol cart-pole.
    dither : OpenLoopSignal or None
        Added to the input; default ``PRBS(amplitude=0.2 * amplitude, min_hold=5)``.
    u_min, u_max : float or None
        Saturation of the total input, N (``collect`` sets the plant's bounds).
    """

    name: ClassVar[str] = "energy_pumping"
    amplitude: float = 10.0
    level_min: float = 0.3
    level_max: float = 1.3
    segment: float = 4.0
    pump_gain: float = 4.0
    position_gain: float = 3.0
    velocity_gain: float = 6.0
    length: float = 1.0
    gravity: float = 9.81
    dither: Any = None
    u_min: Any = None
    u_max: Any = None

    def __post_init__(self) -> None:
        where = type(self).__name__
        for name in ("amplitude", "segment", "pump_gain", "length", "gravity"):
            object.__setattr__(self, name, check_positive(where, name, getattr(self, name), error=DataError))
        for name in ("position_gain", "velocity_gain", "level_min", "level_max"):
            object.__setattr__(self, name, check_positive(where, name, getattr(self, name), allow_zero=True,
                                                          error=DataError))
        lo, hi = self.level_min, self.level_max
        if hi < lo:
            raise DataError(f"{where}: level_min, level_max: expected level_min <= level_max, received "
                            f"level_min={lo!r}, level_max={hi!r}")
        object.__setattr__(self, "level_min", lo)
        object.__setattr__(self, "level_max", hi)
        if self.dither is None:
            object.__setattr__(self, "dither", PRBS(amplitude=0.2 * self.amplitude, min_hold=5))
        if not isinstance(self.dither, OpenLoopSignal) or self.dither.n_u != 1:
            raise DataError(f"dither: expected an open-loop Signal with n_u = 1 such as PRBS(...), received "
                            f"{self.dither!r}")
        u_min, u_max = _check_bounds(1, self.u_min, self.u_max)
        object.__setattr__(self, "u_min", u_min)
        object.__setattr__(self, "u_max", u_max)

    @property
    def n_u(self) -> int:
        """One input: the force on the cart."""
        return 1

    @classmethod
    def for_plant(cls, env: Any, **options: Any) -> "EnergyPumping":
        """The excitation with the pole's ``length`` and ``gravity`` (and force bound) of a cart-pole env."""
        p = getattr(getattr(env, "unwrapped", env), "params", None)
        if p is None or not all(hasattr(p, k) for k in ("length", "gravity", "force_max")):
            raise DataError(f"EnergyPumping.for_plant: expected an idcontrol cart-pole (params with length, "
                            f"gravity, force_max), received {type(getattr(env, 'unwrapped', env)).__name__}")
        options.setdefault("amplitude", float(p.force_max))
        return cls(length=float(p.length), gravity=float(p.gravity), **options)

    def energy_level(self, x: Any) -> float | np.ndarray:
        """The pole's energy level of states ``x`` (..., 4): 0 hanging at rest, 1 upright at rest."""
        x = as_array("x", x)
        theta, omega = x[..., 2], x[..., 3]
        level = 1.0 + 0.5 * ((2.0 / 3.0) * self.length * omega**2 / self.gravity + np.cos(theta) - 1.0)
        return float(level) if np.ndim(level) == 0 else level

    def sample(self, n_steps: int, dt: float, rng: Any = None) -> np.ndarray:
        """Not available: the input depends on the state.  Raises :class:`NeedsStateError`."""
        raise NeedsStateError("EnergyPumping.sample(): the input depends on the pole's energy, hence on the state "
                              "x; use policy(n_steps, dt, rng)(x, k), or pass the excitation to idcontrol.collect")

    def policy(self, n_steps: int, dt: float, rng: Any = None) -> Callable[[Any, int], np.ndarray]:
        """Draw the target levels and the dither once; return ``policy(x, k) -> u`` of shape (1,).

        ``policy.u`` is the dither sequence (n_steps, 1), ``policy.levels`` the target
        level in force at each step (n_steps,).
        """
        n_steps, dt = _check_record("EnergyPumping.policy", n_steps, dt)
        generator = _as_rng(rng)
        hold = max(1, int(round(self.segment / dt)))
        n_seg = -(-n_steps // hold)
        levels = np.repeat(generator.uniform(self.level_min, self.level_max, size=n_seg), hold)[:n_steps]
        dither = self.dither.sample(n_steps, dt, generator)
        return _EnergyPolicy(self, dither, levels)


# --------------------------------------------------------------------------------------
# output feedback: a state-feedback excitation behind an observer
# --------------------------------------------------------------------------------------

class _LinearFilter:
    """One episode of a :class:`LinearObserver`."""

    def __init__(self, obs: "LinearObserver"):
        self.obs = obs
        self.x_hat = None

    def update(self, y: np.ndarray, u_prev: np.ndarray | None) -> np.ndarray:
        o = self.obs
        if self.x_hat is None:      # the first measurement: the least-norm state with these outputs
            x_pred = o.x_eq + np.linalg.pinv(o.C) @ (y - o.C @ o.x_eq)
        else:
            x_pred = o.x_eq + o.A @ (self.x_hat - o.x_eq) + o.B @ (u_prev - o.u_eq)
        self.x_hat = x_pred + o.gain @ (y - o.C @ x_pred)
        return self.x_hat


@dataclass(frozen=True, eq=False)
class LinearObserver:
    """A stationary Kalman filter on a linear model about ``(x_eq, u_eq)``, for an excitation's feedback.

    ``x_pred = x_eq + A (x_hat - x_eq) + B (u - u_eq)``, ``x_hat = x_pred + gain (y - C x_pred)``;
    the first estimate of an episode is the least-norm state with the first outputs.

    Attributes
    ----------
    A, B, C : ndarray, shapes (n_x, n_x), (n_x, n_u), (n_y, n_x)
    gain : ndarray, shape (n_x, n_y)
        The filter gain (:meth:`kalman` computes the stationary one).
    x_eq, u_eq : ndarray, shapes (n_x,), (n_u,)
    """

    A: Any
    B: Any
    C: Any
    gain: Any
    x_eq: Any = None
    u_eq: Any = None

    def __post_init__(self) -> None:
        A = as_array("LinearObserver: A", self.A, ndim=2)
        n_x = A.shape[0]
        A = as_array("LinearObserver: A", A, shape=(n_x, n_x))
        B = as_array("LinearObserver: B", self.B, ndim=2)
        B = as_array("LinearObserver: B", B, shape=(n_x, None))
        C = as_array("LinearObserver: C", self.C, ndim=2)
        C = as_array("LinearObserver: C", C, shape=(None, n_x))
        L = as_array("LinearObserver: gain", self.gain, shape=(n_x, C.shape[0]))
        x_eq = np.zeros(n_x) if self.x_eq is None else as_array("LinearObserver: x_eq", self.x_eq, shape=(n_x,))
        u_eq = np.zeros(B.shape[1]) if self.u_eq is None else as_array("LinearObserver: u_eq", self.u_eq,
                                                                         shape=(B.shape[1],))
        for k, v in (("A", A), ("B", B), ("C", C), ("gain", L), ("x_eq", x_eq), ("u_eq", u_eq)):
            object.__setattr__(self, k, v)

    @property
    def n_x(self) -> int:
        return self.A.shape[0]

    @property
    def n_y(self) -> int:
        return self.C.shape[0]

    @classmethod
    def kalman(cls, A, B, C, *, Q=None, R=None, x_eq=None, u_eq=None) -> "LinearObserver":
        """The stationary Kalman filter gain ``P C' (C P C' + R)^-1`` (``P`` the prior covariance, from the
        filter's Riccati equation, ``scipy.linalg.solve_discrete_are``) with process noise ``Q`` (default
        ``1e-4 I``) and measurement noise ``R`` (default ``1e-6 I``)."""
        import scipy.linalg
        A = as_array("LinearObserver.kalman: A", A, ndim=2)
        C = as_array("LinearObserver.kalman: C", C, ndim=2)
        n_x, n_y = A.shape[0], C.shape[0]
        Q = 1e-4 * np.eye(n_x) if Q is None else as_array("LinearObserver.kalman: Q", Q, shape=(n_x, n_x))
        R = 1e-6 * np.eye(n_y) if R is None else as_array("LinearObserver.kalman: R", R, shape=(n_y, n_y))
        P = scipy.linalg.solve_discrete_are(A.T, C.T, Q, R)
        gain = np.linalg.solve(C @ P @ C.T + R, C @ P).T
        return cls(A=A, B=B, C=C, gain=gain, x_eq=x_eq, u_eq=u_eq)

    def filter(self) -> _LinearFilter:
        """A new episode: ``filter().update(y_k, u_{k-1}) -> x_hat_k`` (``u`` None at the first sample)."""
        return _LinearFilter(self)


class _DifferenceFilter:
    """One episode of a :class:`DifferenceObserver`."""

    def __init__(self, obs: "DifferenceObserver"):
        self.obs, self.y_prev = obs, None

    def update(self, y: np.ndarray, u_prev: np.ndarray | None) -> np.ndarray:
        o = self.obs
        x = np.zeros(o.n_x)
        x[list(o.positions)] = y
        if self.y_prev is not None:
            x[list(o.rates)] = (y - self.y_prev) / o.dt
        self.y_prev = np.array(y, dtype=float)
        return x


@dataclass(frozen=True)
class DifferenceObserver:
    """The state of a mechanical plant from its measured positions: each rate the backward difference.

    ``x[positions[i]] = y_k[i]`` and ``x[rates[i]] = (y_k[i] - y_{k-1}[i]) / dt`` (0 at the
    first sample): no model, valid over any range of motion (the swing-up's whole circle),
    one step late on the rates.

    Attributes
    ----------
    n_x : int
        States of the plant.
    positions, rates : tuple of int
        For each measured output, the index of its state and of its rate's state.
    dt : float
        Sampling period, s.
    """

    n_x: int
    positions: tuple
    rates: tuple
    dt: float

    def __post_init__(self) -> None:
        where = "DifferenceObserver"
        pos, rates = tuple(int(i) for i in self.positions), tuple(int(i) for i in self.rates)
        if len(pos) != len(rates) or not pos or any(not 0 <= i < self.n_x for i in pos + rates) \
                or len(set(pos + rates)) != 2 * len(pos):
            raise DataError(f"{where}: positions, rates: expected as many distinct state indices in [0, {self.n_x}) "
                            f"each, received positions={self.positions!r}, rates={self.rates!r}")
        object.__setattr__(self, "positions", pos)
        object.__setattr__(self, "rates", rates)
        object.__setattr__(self, "dt", check_positive(where, "dt", self.dt, error=DataError))

    @property
    def n_y(self) -> int:
        return len(self.positions)

    @classmethod
    def for_plant(cls, env: Any) -> "DifferenceObserver":
        """The observer of an idcontrol plant that measures positions (``make_env(plant, observe=...)``): the
        rate of each measured position is the state the plant declares for it (``PlantEnv.velocities``)."""
        plant = getattr(env, "unwrapped", env)
        names = getattr(plant, "state_names", None)
        try:
            outputs = env.get_wrapper_attr("output_names")
        except AttributeError:
            outputs = getattr(plant, "output_names", None)
        velocities = getattr(plant, "velocities", {}) or {}
        if names is None or outputs is None or any(o not in velocities for o in outputs):
            raise DataError(f"DifferenceObserver.for_plant: expected an idcontrol plant that measures positions "
                            f"with declared rates (PlantEnv.velocities: {dict(velocities)}), received outputs "
                            f"{None if outputs is None else tuple(outputs)}")
        names = list(names)
        return cls(n_x=len(names), positions=tuple(names.index(o) for o in outputs),
                   rates=tuple(names.index(velocities[o]) for o in outputs), dt=float(plant.dt))

    def filter(self) -> _DifferenceFilter:
        """A new episode: ``filter().update(y_k, u_{k-1}) -> x_hat_k``."""
        return _DifferenceFilter(self)


class _ObservedPolicy:
    """A state policy fed with an observer's estimate of the state from the outputs."""

    def __init__(self, inner, filt):
        self.inner, self.filt = inner, filt
        self.u_prev = None
        self.u = getattr(inner, "u", None)
        self.x_hats: list[np.ndarray] = []

    def __call__(self, y: Any, k: int) -> np.ndarray:
        x_hat = self.filt.update(np.asarray(y, dtype=float).reshape(-1), self.u_prev)
        self.x_hats.append(x_hat)
        u = np.asarray(self.inner(x_hat, k), dtype=float)
        self.u_prev = u
        return u


@dataclass(frozen=True)
class OutputFeedback(Signal):
    """A state-feedback excitation run on the estimate of an observer: for a plant that measures outputs.

    ``policy(n_steps, dt, rng)(y, k)`` updates the observer with the measured outputs
    ``y_k`` and the input it applied last, and gives the estimate to ``signal``'s own
    policy.  The inputs are the signal's (its bounds, its dither).

    Parameters
    ----------
    signal : Signal
        A state-feedback excitation (:class:`ClosedLoopExcitation`, :class:`EnergyPumping`).
    observer : LinearObserver or DifferenceObserver
        Anything with ``filter()`` returning an object with ``update(y, u_prev) -> x_hat``.
    """

    name: ClassVar[str] = "output_feedback"
    signal: Signal
    observer: Any

    def __post_init__(self) -> None:
        if not isinstance(self.signal, Signal):
            raise DataError(f"OutputFeedback: signal: expected an idcontrol Signal (ClosedLoopExcitation, "
                            f"EnergyPumping), received {type(self.signal).__name__}")
        if not callable(getattr(self.observer, "filter", None)):
            raise DataError(f"OutputFeedback: observer: expected a LinearObserver or DifferenceObserver (with "
                            f"filter()), received {type(self.observer).__name__}")

    @property
    def n_u(self) -> int:
        return self.signal.n_u

    @property
    def u_min(self):
        return getattr(self.signal, "u_min", None)

    @property
    def u_max(self):
        return getattr(self.signal, "u_max", None)

    def with_bounds(self, u_min: Any = None, u_max: Any = None) -> "OutputFeedback":
        return OutputFeedback(self.signal.with_bounds(u_min, u_max), self.observer)

    def sample(self, n_steps: int, dt: float, rng: Any = None) -> np.ndarray:
        """Not available: the input depends on the measured outputs.  Raises :class:`NeedsStateError`."""
        raise NeedsStateError("OutputFeedback.sample(): the input depends on the measured outputs; use "
                              "policy(n_steps, dt, rng)(y, k), or pass the excitation to idcontrol.collect")

    def policy(self, n_steps: int, dt: float, rng: Any = None) -> Callable[[Any, int], np.ndarray]:
        """The signal's policy behind a new episode of the observer: ``policy(y, k) -> u``; the estimates are
        the attribute ``policy.x_hats``."""
        return _ObservedPolicy(self.signal.policy(n_steps, dt, rng), self.observer.filter())
