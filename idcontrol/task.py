"""The control task: reference, weights, bounds and horizon, shared by every controller.

A :class:`Task` says *what* the closed loop must do; a controller says *how*.  The
same task object scores every controller (:meth:`Task.stage_cost` on the true
plant's states and the applied inputs), so cost ratios between controllers and
models compare like with like.

A task is on the **state** (``x_ref``, ``Q``, ``x_min``/``x_max``: the plant's state is
measured, or estimated in the plant's own coordinates) or on **outputs** (``y_ref``,
``Q_y``, ``y_min``/``y_max``, named by ``output_names``): what a task needs when the model's
state is not the plant's (delay coordinates, N4SID's latent state).  A controller takes an
output task to its model's state through the model's output map (:meth:`Task.for_output_map`),
and the closed loop scores it on the true plant's outputs (:meth:`Task.as_state_task`).
:meth:`Task.on_outputs` gives the output version of a full-state task (a preset) for a set
of measured states.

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

from .errors import DataError, IncompatibleError, ShapeError, UnknownNameError, as_array, check_options
from .reference import Reference

__all__ = ["Task", "INPUT_REFERENCES", "task_preset", "preset_options"]

# Relative tolerance of the symmetry / definiteness checks of the weights.
_SYM_TOL = 1e-9

#: values of ``Task.input_reference``
INPUT_REFERENCES = ("steady", "fixed")


def _env_attr(env, name):
    """An attribute of a gymnasium env through its wrappers (None when no layer has it)."""
    try:
        return env.get_wrapper_attr(name)
    except AttributeError:
        return getattr(getattr(env, "unwrapped", env), name, None)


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
        regulation task about the constant ``x_ref``.  In a task on outputs, a reference of
        the outputs (``n_y`` components).
    y_ref : ndarray, shape (n_y,) or None
        Reference of the outputs: a **task on outputs** (``x_ref``, ``Q``, ``x_min``,
        ``x_max`` and ``P`` are then None).  The stage cost is
        ``(y - y_ref)' Q_y (y - y_ref) + (u - u_ref)' R (u - u_ref)``; ``tracked`` and
        ``reference`` are over the outputs.
    Q_y : ndarray, shape (n_y, n_y) or None
        Output weight, symmetric positive semidefinite (a vector is read as its diagonal).
    y_min, y_max : ndarray, shape (n_y,) or None
        Output bounds, soft in the controllers like the state bounds; ``None`` -> unbounded.
    output_names : tuple of str or None
        The outputs the task is on (names of states of the plant, such as ``("x", "theta")``):
        checked against a model's ``output_names``, and the true plant's states of these
        names are what a closed loop scores.  None: the model's and the plant's outputs,
        in their order.
    input_reference : {"steady", "fixed"}
        ``"steady"`` (default): the controllers aim at the model's steady state that
        realises the reference, its input the feed-forward (``u_ref`` only draws the
        steady state towards it).  ``"fixed"``: the cost is on ``u - u_ref`` with the
        task's fixed ``u_ref`` and no steady-state input target (the formulation of the
        Koopman MPC literature: a tracked output need not be a steady state); the
        closed-loop cost of a tracking task is then taken about ``u_ref`` too.
    x0 : ndarray, shape (n_x,) or None
        Where a closed-loop run of the task starts, in the plant's state units (also for a task on
        outputs: a start is a state): every preset sets it (the
        cart at rest at 0 for ``cart``, on the reference for a tracking task).
        :func:`~idcontrol.closed_loop.run_closed_loop` starts there unless given an
        ``x0=`` of its own; None: the plant's own reset decides.
    """

    x_ref: Any = None
    Q: Any = None
    R: Any = None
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
    # --- a task on measured outputs (instead of x_ref, Q, x_min, x_max, P) ---------------------
    y_ref: Any = None
    Q_y: Any = None
    y_min: Any = None
    y_max: Any = None
    output_names: Any = None
    input_reference: str = "steady"
    x0: Any = None

    def __post_init__(self):
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731  (frozen dataclass)
        on_outputs = self.y_ref is not None
        ref_f, w_f, lo_f, hi_f = ("y_ref", "Q_y", "y_min", "y_max") if on_outputs else ("x_ref", "Q", "x_min", "x_max")
        self._check_space(on_outputs)
        ref = as_array(f"Task.{ref_f}", getattr(self, ref_f))
        if ref.ndim != 1 or ref.size == 0:
            size = "n_y" if on_outputs else "n_x"
            raise ShapeError(f"Task.{ref_f}: expected shape ({size},), received shape {ref.shape}")
        n = ref.shape[0]
        if getattr(self, w_f) is None:
            raise DataError(f"Task.{w_f}: expected a weight of shape ({n}, {n}) (or its diagonal), received None")
        if self.R is None:
            raise DataError("Task.R: expected an input weight of shape (n_u, n_u) (or its diagonal), received None")
        R = as_array("Task.R", self.R)
        if R.ndim == 0:
            R = R.reshape(1, 1)
        n_u = R.shape[0] if R.ndim >= 1 else 1
        set_(ref_f, _frozen(ref))
        set_(w_f, _weight(w_f, getattr(self, w_f), n, definite=False))
        set_("R", _weight("R", R, n_u, definite=True))
        set_("u_ref", _vector("u_ref", self.u_ref, n_u, 0.0, allow_inf=False))
        set_("u_min", _vector("u_min", self.u_min, n_u, -np.inf, allow_inf=True))
        set_("u_max", _vector("u_max", self.u_max, n_u, np.inf, allow_inf=True))
        set_(lo_f, _vector(lo_f, getattr(self, lo_f), n, -np.inf, allow_inf=True))
        set_(hi_f, _vector(hi_f, getattr(self, hi_f), n, np.inf, allow_inf=True))
        for lo, hi in (("u_min", "u_max"), (lo_f, hi_f)):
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
            set_("P", _weight("P", self.P, n, definite=False))
        if self.tracked is None:
            tracked = np.ones(n, dtype=bool)
        else:
            tracked = np.asarray(self.tracked)
            if tracked.shape != (n,) or tracked.dtype != bool:
                raise DataError(f"Task.tracked: expected a bool mask of shape ({n},), received "
                                f"{tracked.dtype} array of shape {tracked.shape}")
            tracked = tracked.copy()
        tracked.setflags(write=False)
        set_("tracked", tracked)
        if self.reference is not None:
            if not isinstance(self.reference, Reference):
                raise DataError(f"Task.reference: expected an idcontrol Reference (ic.control.Reference.sines(...), "
                                f"...) or None, received {type(self.reference).__name__}")
            if self.reference.n_x != n:
                what = "outputs like y_ref" if on_outputs else "states like x_ref"
                raise ShapeError(f"Task.reference: expected a reference of {n} {what}, received one of "
                                 f"{self.reference.n_x}")
        if not isinstance(self.name, str):
            raise DataError(f"Task.name: expected a str, received {type(self.name).__name__}")
        self._check_outputs(n)
        # A tracked reference outside the bounds cannot be reached without a violation.
        ref, lo, hi = getattr(self, ref_f), getattr(self, lo_f), getattr(self, hi_f)
        bad = self.tracked & ((ref < lo) | (ref > hi))
        if np.any(bad):
            i = int(np.argmax(bad))
            raise DataError(f"Task.{ref_f}: expected tracked components inside [{lo_f}, {hi_f}], received "
                            f"{ref_f}[{i}] = {ref[i]} outside [{lo[i]}, {hi[i]}]")
        # The start: a finite state of the plant (a run may start outside the bounds on purpose); a task on outputs
        # does not know how many states the plant has, so there only its being one vector is checked
        if self.x0 is not None:
            x0 = as_array("Task.x0", self.x0, shape=None if on_outputs else (n,))
            if x0.ndim != 1 or x0.size == 0:
                raise ShapeError(f"Task.x0: expected a start state of shape (n_x,), received shape {x0.shape}")
            set_("x0", _frozen(x0))

    # --- a task on outputs ---------------------------------------------------------------------
    def _check_space(self, on_outputs: bool) -> None:
        """A task is on the state or on outputs: the fields of the other space must be left out."""
        if on_outputs:
            if self.x_ref is not None:
                raise DataError("Task: expected x_ref (a task on the state) or y_ref (a task on outputs), received "
                                "both")
            for f in ("Q", "x_min", "x_max", "P"):
                if getattr(self, f) is not None:
                    raise DataError(f"Task.{f}: expected None in a task on outputs (y_ref is given: its weight and "
                                    f"bounds are Q_y, y_min, y_max, and the terminal weight comes from the model), "
                                    f"received {np.asarray(getattr(self, f)).tolist()}")
            return
        if self.x_ref is None:
            raise DataError("Task.x_ref: expected the reference state (or y_ref for a task on outputs), received None")
        for f in ("Q_y", "y_min", "y_max", "output_names"):
            if getattr(self, f) is not None:
                raise DataError(f"Task.{f}: expected None in a task on the state (x_ref is given; a task on outputs "
                                f"gives y_ref instead), received {getattr(self, f)!r}")

    def _check_outputs(self, n: int) -> None:
        if self.output_names is not None:
            names = (self.output_names,) if isinstance(self.output_names, str) else tuple(self.output_names)
            if len(names) != n or len(set(names)) != n or not all(isinstance(v, str) for v in names):
                raise DataError(f"Task.output_names: expected {n} distinct names (one per output of y_ref), "
                                f"received {self.output_names!r}")
            object.__setattr__(self, "output_names", names)
        if self.input_reference not in INPUT_REFERENCES:
            raise DataError(f"Task.input_reference: expected one of {', '.join(map(repr, INPUT_REFERENCES))}, "
                            f"received {self.input_reference!r}")

    @property
    def is_output_task(self) -> bool:
        """True for a task on outputs (``y_ref`` given)."""
        return self.y_ref is not None

    def as_state_task(self) -> "Task":
        """The task on the signals it weighs, as a task on the state: for a task on outputs, the outputs
        taken as the state (``x_ref = y_ref``, ``Q = Q_y``, ``x_min = y_min``, ``x_max = y_max``);
        a task on the state itself.  What the closed loop scores a run with (on the true outputs); it has no
        start ``x0`` (the run's start is a state of the plant, not of its outputs)."""
        if not self.is_output_task:
            return self
        return dataclasses.replace(self, x_ref=self.y_ref, Q=self.Q_y, x_min=self.y_min, x_max=self.y_max,
                                   y_ref=None, Q_y=None, y_min=None, y_max=None, output_names=None, x0=None)

    def for_output_map(self, C, output_names=None, *, where: str = "Task.for_output_map") -> "Task":
        """The task on outputs in the state of a model whose output map ``y = C x`` selects states.

        With ``C`` a selector (each row one 1, in distinct columns): ``x_ref = C' y_ref``,
        ``Q = C' Q_y C`` (so ``(x - x_ref)' Q (x - x_ref) = (y - y_ref)' Q_y (y - y_ref)``),
        the bounds and ``tracked`` on the selected states (the others unbounded and free),
        ``reference`` mapped by ``C'``; ``P`` is left to the controller (the Riccati
        solution for ``Q``); no start ``x0`` (the plant's start is not a state of the model).
        A task on the state is returned as it is.

        Parameters
        ----------
        C : array-like, shape (n_y, n_x)
            The model's output map (``model.output_matrix``).
        output_names : sequence of str, optional
            The model's output names: checked against ``Task.output_names`` when both are given.

        Raises
        ------
        ShapeError
            ``C`` has not one row per output of the task (``y_ref`` of the wrong size for
            the model's outputs).
        IncompatibleError
            The names differ, or ``C`` does not select states.
        """
        if not self.is_output_task:
            return self
        C = as_array(f"{where}: the model's output map", C, ndim=2)
        if C.shape[0] != self.n_y:
            raise ShapeError(f"{where}: the task is on {self.n_y} output(s) (y_ref of shape ({self.n_y},)) but the "
                             f"model has {C.shape[0]} ({', '.join(output_names or ()) or 'unnamed'}); expected a "
                             f"task on the model's outputs (an output map of shape ({self.n_y}, n_x))")
        if output_names is not None and self.output_names is not None and tuple(output_names) != self.output_names:
            raise IncompatibleError(f"{where}: the task is on the outputs {self.output_names} but the model measures "
                                    f"{tuple(output_names)}; expected the same outputs in the same order")
        nonzero = C != 0
        cols = np.argmax(nonzero, axis=1)
        if not (np.all(nonzero.sum(axis=1) == 1) and np.all(C[nonzero] == 1.0)
                and len(set(cols.tolist())) == C.shape[0]):
            raise IncompatibleError(f"{where}: a task on outputs needs a model whose output map selects states (each "
                                    f"row of C one 1: delay coordinates, reconstructed states, N4SID, an observed "
                                    f"plant's true model), received C = {np.round(C, 6).tolist()}")
        n_x = C.shape[1]
        x_min, x_max = np.full(n_x, -np.inf), np.full(n_x, np.inf)
        x_min[cols], x_max[cols] = self.y_min, self.y_max
        tracked = np.zeros(n_x, dtype=bool)
        tracked[cols] = self.tracked
        reference = None if self.reference is None else Reference.affine(self.reference, C.T)
        return dataclasses.replace(self, x_ref=C.T @ self.y_ref, Q=C.T @ self.Q_y @ C, x_min=x_min, x_max=x_max,
                                   tracked=tracked, reference=reference, y_ref=None, Q_y=None, y_min=None,
                                   y_max=None, output_names=None, x0=None)

    def on_outputs(self, outputs, state_names=None) -> "Task":
        """The output version of this task on the state, for the states ``outputs`` that are measured.

        ``y_ref``, ``Q_y``, ``y_min``/``y_max``, ``tracked`` and ``reference`` are those of
        the measured states (their rows and columns of ``Q``: a weight on an unmeasured
        state, or coupling it with a measured one, is left out); ``P`` is dropped.

        Parameters
        ----------
        outputs : sequence of str or int, or gymnasium.Env
            Names of states (with ``state_names``), indices, or a plant that measures
            outputs (``make_env(plant, observe=...)``): its outputs and state names.
        state_names : sequence of str, optional
            The names of the task's states, to read ``outputs`` by name.

        Examples
        --------
        >>> env = ic.make_env("pendulum", observe=("x", "theta"))
        >>> task = ic.control.TASKS["pendulum_tracking"]().on_outputs(env)
        """
        where = "Task.on_outputs"
        if self.is_output_task:
            raise DataError(f"{where}: expected a task on the state, received a task on outputs {self.output_names}")
        if hasattr(outputs, "step") and hasattr(outputs, "reset"):
            env = outputs
            names = _env_attr(env, "output_names")
            state_names = _env_attr(env, "state_names")
            if names is None or state_names is None:
                raise DataError(f"{where}: expected a plant that names its outputs and states (make_env(plant, "
                                f"observe=...)), received {type(env).__name__}")
            outputs = tuple(names)
        items = (outputs,) if isinstance(outputs, (str, int, np.integer)) else tuple(outputs)
        if not items:
            raise DataError(f"{where}: expected at least one output, received none")
        idx, names = [], []
        for item in items:
            if isinstance(item, str):
                if state_names is None:
                    raise DataError(f"{where}: output {item!r} is a name; expected state_names= (the task's states) "
                                    f"to read it, or indices, or an observed plant")
                state_names = tuple(state_names)
                if len(state_names) != self.n_x:
                    raise ShapeError(f"{where}: state_names: expected {self.n_x} names (the task's states), "
                                     f"received {len(state_names)}")
                if item not in state_names:
                    raise UnknownNameError(f"{where}: unknown state {item!r}; expected one of: "
                                           f"{', '.join(state_names)}")
                idx.append(state_names.index(item))
                names.append(item)
            elif isinstance(item, (int, np.integer)) and not isinstance(item, bool) and 0 <= int(item) < self.n_x:
                idx.append(int(item))
                names.append(state_names[int(item)] if state_names is not None else f"x{int(item)}")
            else:
                raise DataError(f"{where}: expected names or indices in [0, {self.n_x}) of the task's states, "
                                f"received {item!r}")
        if len(set(idx)) != len(idx):
            raise DataError(f"{where}: expected each output once, received {items}")
        reference = None if self.reference is None else self.reference.select(idx)
        return dataclasses.replace(self, x_ref=None, Q=None, x_min=None, x_max=None, P=None,
                                   y_ref=self.x_ref[idx], Q_y=self.Q[np.ix_(idx, idx)], y_min=self.x_min[idx],
                                   y_max=self.x_max[idx], tracked=self.tracked[idx], reference=reference,
                                   output_names=tuple(names))

    # --- dimensions --------------------------------------------------------------------------
    @property
    def n_x(self) -> int | None:
        """Number of states (None for a task on outputs: the model decides)."""
        return None if self.x_ref is None else self.x_ref.shape[0]

    @property
    def n_y(self) -> int | None:
        """Number of outputs of a task on outputs (None for a task on the state)."""
        return None if self.y_ref is None else self.y_ref.shape[0]

    @property
    def n_u(self) -> int:
        """Number of inputs."""
        return self.R.shape[0]

    def reference_at(self, t) -> np.ndarray:
        """The reference in force at time(s) ``t`` (s): ``reference.at(t)``, or ``x_ref`` (``y_ref``) for a
        regulation task.

        Shape (n,) for a scalar ``t``, (len(t), n) for an array (n = n_x, or n_y on outputs).
        """
        if self.reference is not None:
            return self.reference.at(t)
        t = np.asarray(t, dtype=float)
        ref = self.y_ref if self.is_output_task else self.x_ref
        return ref.copy() if t.ndim == 0 else np.tile(ref, (t.size, 1))

    # --- cost -------------------------------------------------------------------------------
    def stage_cost(self, x, u) -> np.ndarray | float:
        """``(x - x_ref)' Q (x - x_ref) + (u - u_ref)' R (u - u_ref)``, batched.

        Parameters
        ----------
        x : array-like, shape (..., n_x)
            States; for a task on outputs, the outputs (..., n_y), weighed by ``Q_y`` about ``y_ref``.
        u : array-like, shape (..., n_u)
            Leading axes broadcast against each other.

        Returns
        -------
        float or ndarray, shape (...)
        """
        if self.is_output_task:
            return self.as_state_task().stage_cost(x, u)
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
        """Largest amount by which ``x`` (..., n_x) lies outside ``[x_min, x_max]`` (0 inside); for a task on
        outputs, outputs ``y`` (..., n_y) outside ``[y_min, y_max]``."""
        if self.is_output_task:
            return self.as_state_task().violation(x)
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
            if self.is_output_task:
                return (f"Task(name={self.name!r}, y_ref={self.y_ref}, outputs={self.output_names}, "
                        f"horizon={self.horizon}, u=[{self.u_min}, {self.u_max}], y=[{self.y_min}, {self.y_max}])")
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
