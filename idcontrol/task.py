"""The control task: reference, weights, bounds and horizon, shared by every controller.

A :class:`Task` says *what* the closed loop must do; a controller says *how*.  The
same task object scores every controller (:meth:`Task.stage_cost` on the true
plant's states and the applied inputs), so cost ratios between controllers and
models compare like with like.

This module sits in the bottom layer (it needs only :mod:`idcontrol.errors`) so that a
plant's file can declare its task presets next to the plant (see
:mod:`idcontrol.envs.registry`); ``idcontrol.control.Task`` and ``ic.Task`` are this class.
:func:`task_preset` marks such a preset: its keyword options are checked where they enter.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import DataError, ShapeError, as_array, check_options
from .reference import Reference

__all__ = ["Task", "task_preset", "preset_options"]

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
        raise DataError(f"Task.{field}: expected a positive definite matrix, received smallest eigenvalue "
                        f"{eig_min:.3g}")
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
    reference : Reference or None
        A time-varying reference ``x_ref(t)`` (:class:`~idcontrol.reference.Reference`):
        a tracking task.  MPC and NMPC see it over their horizon (preview) and the
        closed-loop cost is taken about ``reference.at(t_k)`` at each step; ``x_ref``
        stays the task's nominal point (the reference at t = 0 unless given).  None: a
        regulation task about the constant ``x_ref``.
    x0 : ndarray, shape (n_x,) or None
        Where a closed-loop run of the task starts, state units: every preset sets it (the
        cart at rest at 0 for ``cart``, on the reference for a tracking task).
        :func:`~idcontrol.closed_loop.run_closed_loop` starts there unless given an
        ``x0=`` of its own; None: the plant's own reset decides.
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
    reference: Any = None
    x0: Any = None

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
        if self.reference is not None:
            if not isinstance(self.reference, Reference):
                raise DataError(f"Task.reference: expected an idcontrol Reference (ic.control.Reference.sines(...), "
                                f"...) or None, received {type(self.reference).__name__}")
            if self.reference.n_x != n_x:
                raise ShapeError(f"Task.reference: expected a reference of {n_x} states like x_ref, received one of "
                                 f"{self.reference.n_x}")
        if not isinstance(self.name, str):
            raise DataError(f"Task.name: expected a str, received {type(self.name).__name__}")
        # A tracked reference outside the state bounds cannot be reached without a violation.
        bad = self.tracked & ((self.x_ref < self.x_min) | (self.x_ref > self.x_max))
        if np.any(bad):
            i = int(np.argmax(bad))
            raise DataError(f"Task.x_ref: expected tracked components inside [x_min, x_max], received "
                            f"x_ref[{i}] = {self.x_ref[i]} outside [{self.x_min[i]}, {self.x_max[i]}]")
        # The start: any finite state (a run may start outside the state bounds on purpose).
        if self.x0 is not None:
            set_("x0", _frozen(as_array("Task.x0", self.x0, shape=(n_x,))))

    # --- dimensions --------------------------------------------------------------------------
    @property
    def n_x(self) -> int:
        """Number of states."""
        return self.x_ref.shape[0]

    @property
    def n_u(self) -> int:
        """Number of inputs."""
        return self.R.shape[0]

    def reference_at(self, t) -> np.ndarray:
        """The reference in force at time(s) ``t`` (s): ``reference.at(t)``, or ``x_ref`` for a regulation task.

        Shape (n_x,) for a scalar ``t``, (len(t), n_x) for an array.
        """
        if self.reference is not None:
            return self.reference.at(t)
        t = np.asarray(t, dtype=float)
        return self.x_ref.copy() if t.ndim == 0 else np.tile(self.x_ref, (t.size, 1))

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


# --- task presets ------------------------------------------------------------------------------

def task_preset(fn: Callable[..., Task] | None = None, *, extends: Callable[..., Task] | None = None,
                fixes: Iterable[str] = ()):
    """Mark ``fn`` as a task preset: a keyword it does not take raises :class:`~idcontrol.errors.OptionError`.

    The message names the bad keyword and the valid ones (``cart_task() got unknown
    option(s) 'horizn'; valid options: ...``), instead of Python's bare ``TypeError``.

    Parameters
    ----------
    fn : callable returning a Task
        The preset.  Its valid keywords are its named parameters.
    extends : callable, optional
        The preset ``fn`` passes its ``**options`` on to: that preset's valid keywords are
        ``fn``'s too (``cart_tracking_task(**options)`` calls ``cart_task``).
    fixes : iterable of str
        Keywords of ``extends`` that ``fn`` sets itself, so a caller may not.

    Returns
    -------
    callable
        ``fn`` with the check, and ``options``: the frozenset of its valid keywords (None
        when it takes ``**options`` without saying where they go: then nothing is checked).

    Examples
    --------
    >>> @task_preset(extends=cart_task, fixes=("goal_position",))
    ... def shuttle_task(amplitude=2.0, **options):
    ...     return cart_task(0.0, **options).with_(name="shuttle")
    """
    def wrap(f):
        if getattr(f, "is_task_preset", False):
            return f
        params = inspect.signature(f).parameters.values()
        own = {p.name for p in params if p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)}
        forwards = any(p.kind is p.VAR_KEYWORD for p in params)
        inherited = preset_options(extends) if extends is not None else None
        if not forwards:
            valid = frozenset(own)
        elif inherited is not None:
            valid = frozenset(own | (set(inherited) - set(fixes)))
        else:
            valid = None

        @functools.wraps(f)
        def preset(*args, **options):
            if valid is not None:
                check_options(f.__name__, options, valid)
            return f(*args, **options)

        preset.options = valid
        preset.is_task_preset = True
        return preset

    return wrap if fn is None else wrap(fn)


def preset_options(preset: Callable[..., Task]) -> frozenset[str] | None:
    """The keywords a task preset takes (:func:`task_preset`); None when they cannot be told."""
    if getattr(preset, "is_task_preset", False):
        return preset.options
    return task_preset(preset).options
