"""The control task: reference, weights, bounds and horizon, shared by every controller.

A :class:`Task` says *what* the closed loop must do; a controller says *how*.  The
same task object scores every controller (:meth:`Task.stage_cost` on the true
plant's states and the applied inputs), so cost ratios between controllers and
models compare like with like.

Presets (:func:`cart_task`, :func:`pendulum_task`, collected in :data:`TASKS`) are the
tasks of the two idcontrol plants; their docstrings say why each number is what it is.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import DataError, ShapeError, as_array

__all__ = ["Task", "cart_task", "pendulum_task", "pendulum_hard_task", "TASKS"]

# Relative tolerance of the symmetry / definiteness checks of the weights.
_SYM_TOL = 1e-9


def _frozen(arr: np.ndarray) -> np.ndarray:
    arr = np.array(arr, dtype=float)
    arr.setflags(write=False)
    return arr


def _vector(field: str, value: Any, n: int, default: float, *, allow_inf: bool) -> np.ndarray:
    if value is None:
        return _frozen(np.full(n, default))
    arr = as_array(f"Task.{field}", value, finite=False)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ShapeError(f"Task.{field}: expected shape ({n},), received shape {arr.shape}")
    if np.any(np.isnan(arr)) or (not allow_inf and not np.all(np.isfinite(arr))):
        kind = "no NaN (+-inf allowed)" if allow_inf else "finite values"
        raise DataError(f"Task.{field}: expected {kind}, received {arr.tolist()}")
    return _frozen(arr)


def _weight(field: str, value: Any, n: int, *, definite: bool) -> np.ndarray:
    arr = as_array(f"Task.{field}", value)
    if arr.ndim == 1 and arr.shape == (n,):
        arr = np.diag(arr)  # a vector is read as the diagonal of the weight
    if arr.shape != (n, n):
        raise ShapeError(f"Task.{field}: expected shape ({n}, {n}) (or a diagonal of shape ({n},)), "
                         f"received shape {arr.shape}")
    scale = max(1.0, float(np.max(np.abs(arr))))
    if not np.allclose(arr, arr.T, atol=_SYM_TOL * scale, rtol=0):
        raise DataError(f"Task.{field}: expected a symmetric matrix, received one with "
                        f"max |{field} - {field}'| = {np.max(np.abs(arr - arr.T)):.3g}")
    arr = 0.5 * (arr + arr.T)
    eig_min = float(np.linalg.eigvalsh(arr).min())
    if definite and eig_min <= _SYM_TOL * scale:
        raise DataError(f"Task.{field}: expected a positive definite matrix, received smallest eigenvalue {eig_min:.3g}")
    if not definite and eig_min < -_SYM_TOL * scale:
        raise DataError(f"Task.{field}: expected a positive semidefinite matrix, received smallest eigenvalue "
                        f"{eig_min:.3g}")
    return _frozen(arr)


@dataclass(frozen=True, eq=False)
class Task:
    """A regulation/tracking task with quadratic cost and box bounds.

    All arrays are converted to float, validated and made read-only; ``None``
    defaults are resolved (so ``task.u_min`` is always an array).

    Attributes
    ----------
    x_ref : ndarray, shape (n_x,)
        Reference state, state units.
    Q : ndarray, shape (n_x, n_x)
        State weight, symmetric positive semidefinite (a vector is read as its diagonal).
    R : ndarray, shape (n_u, n_u)
        Input weight, symmetric positive definite.
    u_ref : ndarray, shape (n_u,)
        Reference input, input units; ``None`` -> zeros.
    u_min, u_max : ndarray, shape (n_u,)
        Hard input bounds; ``None`` -> -inf / +inf.  Controllers never return an input
        outside them.
    x_min, x_max : ndarray, shape (n_x,)
        State bounds (entries may be +-inf); ``None`` -> unbounded.  Controllers treat
        them as soft constraints (an exact penalty), so the problem stays feasible from
        any start, and a closed-loop run counts a state outside them as a violation.
    horizon : int
        Prediction horizon of the MPC controllers, steps (>= 1).
    P : ndarray, shape (n_x, n_x) or None
        Terminal weight, symmetric PSD.  ``None``: the controller uses the discrete
        Riccati solution of its model's linearisation at the model's steady state.
    tracked : ndarray of bool, shape (n_x,)
        State components that must reach ``x_ref``; the others are free at steady
        state (the model's steady state decides them).  ``None`` -> all.
    name : str
        Free label, used in reports.
    """

    x_ref: Any
    Q: Any
    R: Any
    u_ref: Any = None
    u_min: Any = None
    u_max: Any = None
    x_min: Any = None
    x_max: Any = None
    horizon: int = 30
    P: Any = None
    tracked: Any = None
    name: str = ""

    def __post_init__(self):
        x_ref = as_array("Task.x_ref", self.x_ref)
        if x_ref.ndim != 1 or x_ref.size == 0:
            raise ShapeError(f"Task.x_ref: expected shape (n_x,), received shape {x_ref.shape}")
        n_x = x_ref.shape[0]
        R = as_array("Task.R", self.R)
        if R.ndim == 0:
            R = R.reshape(1, 1)
        n_u = R.shape[0] if R.ndim >= 1 else 1
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731  (frozen dataclass)
        set_("x_ref", _frozen(x_ref))
        set_("Q", _weight("Q", self.Q, n_x, definite=False))
        set_("R", _weight("R", R, n_u, definite=True))
        set_("u_ref", _vector("u_ref", self.u_ref, n_u, 0.0, allow_inf=False))
        set_("u_min", _vector("u_min", self.u_min, n_u, -np.inf, allow_inf=True))
        set_("u_max", _vector("u_max", self.u_max, n_u, np.inf, allow_inf=True))
        set_("x_min", _vector("x_min", self.x_min, n_x, -np.inf, allow_inf=True))
        set_("x_max", _vector("x_max", self.x_max, n_x, np.inf, allow_inf=True))
        for lo, hi in (("u_min", "u_max"), ("x_min", "x_max")):
            a, b = getattr(self, lo), getattr(self, hi)
            if np.any(a > b):
                i = int(np.argmax(a > b))
                raise DataError(f"Task.{lo} <= Task.{hi}: expected every lower bound <= its upper bound, "
                                f"received {lo}[{i}] = {a[i]} > {hi}[{i}] = {b[i]}")
        if np.any(np.isinf(self.u_min) & (self.u_min > 0)) or np.any(np.isinf(self.u_max) & (self.u_max < 0)):
            raise DataError(f"Task.u_min/u_max: expected u_min < +inf and u_max > -inf, received "
                            f"u_min = {self.u_min.tolist()}, u_max = {self.u_max.tolist()}")
        if isinstance(self.horizon, bool) or not isinstance(self.horizon, (int, np.integer)) or self.horizon < 1:
            raise DataError(f"Task.horizon: expected an int >= 1 (steps), received {self.horizon!r}")
        set_("horizon", int(self.horizon))
        if self.P is not None:
            set_("P", _weight("P", self.P, n_x, definite=False))
        if self.tracked is None:
            tracked = np.ones(n_x, dtype=bool)
        else:
            tracked = np.asarray(self.tracked)
            if tracked.shape != (n_x,) or tracked.dtype != bool:
                raise DataError(f"Task.tracked: expected a bool mask of shape ({n_x},), received "
                                f"{tracked.dtype} array of shape {tracked.shape}")
            tracked = tracked.copy()
        tracked.setflags(write=False)
        set_("tracked", tracked)
        if not isinstance(self.name, str):
            raise DataError(f"Task.name: expected a str, received {type(self.name).__name__}")
        # A tracked reference outside the state bounds cannot be reached without a violation.
        bad = self.tracked & ((self.x_ref < self.x_min) | (self.x_ref > self.x_max))
        if np.any(bad):
            i = int(np.argmax(bad))
            raise DataError(f"Task.x_ref: expected tracked components inside [x_min, x_max], received "
                            f"x_ref[{i}] = {self.x_ref[i]} outside [{self.x_min[i]}, {self.x_max[i]}]")

    # --- dimensions --------------------------------------------------------------------------
    @property
    def n_x(self) -> int:
        """Number of states."""
        return self.x_ref.shape[0]

    @property
    def n_u(self) -> int:
        """Number of inputs."""
        return self.R.shape[0]

    # --- cost -------------------------------------------------------------------------------
    def stage_cost(self, x, u) -> np.ndarray | float:
        """``(x - x_ref)' Q (x - x_ref) + (u - u_ref)' R (u - u_ref)``, batched.

        Parameters
        ----------
        x : array-like, shape (..., n_x)
        u : array-like, shape (..., n_u)
            Leading axes broadcast against each other.

        Returns
        -------
        float or ndarray, shape (...)
        """
        x = as_array("x", x, finite=False)
        u = as_array("u", u, finite=False)
        if x.shape[-1:] != (self.n_x,):
            raise ShapeError(f"Task.stage_cost: x: expected last axis {self.n_x}, received shape {x.shape}")
        if u.shape[-1:] != (self.n_u,):
            raise ShapeError(f"Task.stage_cost: u: expected last axis {self.n_u}, received shape {u.shape}")
        dx, du = x - self.x_ref, u - self.u_ref
        cost = np.einsum("...i,ij,...j->...", dx, self.Q, dx) + np.einsum("...i,ij,...j->...", du, self.R, du)
        return float(cost) if np.ndim(cost) == 0 else cost

    def violation(self, x) -> np.ndarray | float:
        """Largest amount by which ``x`` (..., n_x) lies outside ``[x_min, x_max]`` (0 inside)."""
        x = as_array("x", x, finite=False)
        v = np.max(np.maximum(np.maximum(self.x_min - x, x - self.x_max), 0.0), axis=-1)
        return float(v) if np.ndim(v) == 0 else v

    def with_(self, **changes) -> "Task":
        """A copy with some fields changed (validated again), e.g. ``task.with_(horizon=20)``."""
        names = {f.name for f in dataclasses.fields(self)}
        from ..errors import check_options
        check_options("Task.with_", changes, names)
        return dataclasses.replace(self, **changes)

    def __eq__(self, other):
        if not isinstance(other, Task):
            return NotImplemented
        for f in dataclasses.fields(self):
            a, b = getattr(self, f.name), getattr(other, f.name)
            if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
                if a is None or b is None or not np.array_equal(a, b):
                    return False
            elif a != b:
                return False
        return True

    __hash__ = None  # holds arrays

    def __repr__(self) -> str:
        with np.printoptions(precision=4, suppress=True):
            return (f"Task(name={self.name!r}, x_ref={self.x_ref}, horizon={self.horizon}, "
                    f"u=[{self.u_min}, {self.u_max}], x=[{self.x_min}, {self.x_max}])")


# --- presets -----------------------------------------------------------------------------------

def cart_task(goal_position: float = 29.0, max_position: float = 30.0, *, wall_margin: float = 0.25,
              max_force: float = 10.0, max_speed: float | None = None, horizon: int = 45, Q=None, R=None) -> Task:
    """The cart from rest at 0 to ``goal_position`` without touching the wall.

    * Bounds: ``|force| <= max_force`` (the plant's clip, N).  The position must stay
      strictly below the wall: ``x_max[0] = max_position - wall_margin`` (29.75 m by
      default; the same on the other side), so that touching the wall (where the plant
      clips the position and zeroes the velocity) is a violation with room to spare for
      the tolerance of a QP solver and a small model error.  The speed is not bounded
      unless ``max_speed`` is given: the plant clips it at 10 m/s itself, a controller
      that plans through the clip only over-estimates its braking distance (the safe
      side), and a speed bound that is active over a long cruise makes the QP
      degenerate (OSQP needs 10x the iterations, Koopman MPC hits its cap).
    * Weights: ``Q = diag(1, 0.01)``, ``R = 0.001``: position error dominates and the
      force is cheap (10 N cost as much as 0.3 m of error), so the manoeuvre is nearly
      time-optimal and limited by the input bound, not by the weights.  That is the
      regime where constraints matter: the saturated LQR with these weights brakes too
      late and hits the wall, MPC does not.
    * Horizon: 45 steps = 1.5 s at dt = 1/30 s.  Braking from the speed limit at full
      force takes 1 s (30 steps, 5 m); the horizon must see the whole braking manoeuvre
      with some margin or the controller discovers the wall too late.
    """
    if not (np.isfinite(max_position) and max_position > 0):
        raise DataError(f"cart_task: max_position: expected a finite number > 0, received {max_position!r}")
    if not (0 < wall_margin < max_position):
        raise DataError(f"cart_task: wall_margin: expected 0 < wall_margin < max_position, received {wall_margin!r}")
    x_hi = max_position - wall_margin
    if not abs(goal_position) <= x_hi:
        raise DataError(f"cart_task: goal_position: expected |goal| <= max_position - wall_margin = {x_hi}, "
                        f"received {goal_position!r}")
    v_hi = np.inf if max_speed is None else float(max_speed)
    return Task(
        x_ref=[goal_position, 0.0],
        Q=np.diag([1.0, 0.01]) if Q is None else Q,
        R=np.array([[0.001]]) if R is None else R,
        u_min=[-max_force], u_max=[max_force],
        x_min=[-x_hi, -v_hi], x_max=[x_hi, v_hi],
        horizon=horizon, name="cart",
    )


def pendulum_task(x_target: float = 1.0, *, x_limit: float = 3.0, theta_limit_deg: float = 24.0,
                  margin: float = 0.9, max_force: float = 10.0, horizon: int = 40, Q=None, R=None) -> Task:
    """Keep the pole upright while the cart moves to ``x_target``.

    * Bounds: ``|force| <= max_force`` (N); the cart position and the pole angle are
      bounded at ``margin`` (90 %) of the plant's termination thresholds (3 m, 24
      degrees), so a soft-constraint violation is visible before the episode ends.
    * Weights: ``Q = diag(10, 1, 10, 1)`` (cart position in m, angle in rad),
      ``R = 0.1``: fast enough to reach 1 m well within 5 s while the pole leans
      only a few degrees.
    * Horizon: 40 steps = 0.8 s at dt = 0.02 s, longer than the unstable pole's time
      constant (about 0.3 s); the Riccati terminal cost covers the rest.
    """
    if not (0 < margin <= 1):
        raise DataError(f"pendulum_task: margin: expected 0 < margin <= 1, received {margin!r}")
    x_hi = margin * x_limit
    th_hi = margin * math.radians(theta_limit_deg)
    if not abs(x_target) <= x_hi:
        raise DataError(f"pendulum_task: x_target: expected |x_target| <= {x_hi:g} m, received {x_target!r}")
    return Task(
        x_ref=[x_target, 0.0, 0.0, 0.0],
        Q=np.diag([10.0, 1.0, 10.0, 1.0]) if Q is None else Q,
        R=np.array([[0.1]]) if R is None else R,
        u_min=[-max_force], u_max=[max_force],
        x_min=[-x_hi, -np.inf, -th_hi, -np.inf], x_max=[x_hi, np.inf, th_hi, np.inf],
        horizon=horizon, name="pendulum",
    )


def pendulum_hard_task(x_target: float = 2.5, **options) -> Task:
    """The pendulum task where the constraints and the nonlinearity matter.

    Start (``experiment.TASK_X0``): the pole at 0.3 rad (17 degrees, 70 % of the
    termination angle), the cart at rest at 0; target ``x = 2.5`` m, 0.2 m inside the
    2.7 m position bound; ``Q = diag(50, 1, 10, 1)``, ``R = 0.01``, horizon 40 (0.8 s);
    the other settings are those of :func:`pendulum_task`.  The optimal manoeuvre
    saturates the force and leans the pole to 20-21 degrees, against the 21.6-degree
    bound and far outside the few degrees of closed-loop identification data.

    Measured (NMPC, 250 steps, models from 2 x 500 closed-loop-excited samples, cost
    ratio to NMPC on the true model): linear models (DMDc 1.014) and SINDYc with its
    default degree-2 library (1.014) plan through the angle bound (5 violating
    steps); EDMDc with its sin/cos observables (1.001) and SINDYc with a
    trigonometric library (1.001) keep inside it; the naive MLP costs 1.034.  Near
    upright (the ``pendulum`` preset) every one of them is within 1e-4 of the oracle.
    """
    options.setdefault("Q", np.diag([50.0, 1.0, 10.0, 1.0]))
    options.setdefault("R", np.array([[0.01]]))
    task = pendulum_task(x_target, **options)
    return task.with_(name="pendulum_hard")


#: preset name -> function returning the Task (call it: ``TASKS["cart"]()``)
TASKS = {"cart": cart_task, "pendulum": pendulum_task, "pendulum_hard": pendulum_hard_task}
