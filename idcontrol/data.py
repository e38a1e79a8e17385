"""Recorded data: :class:`Trajectory`, :func:`collect`, data sets, splits and informativity.

A Trajectory is what one episode on a plant leaves behind: ``x`` with ``n_steps + 1``
rows (row 0 the initial state), ``u`` with ``n_steps`` rows (``u[k]`` held over
``[t_k, t_k + dt)``), the sampling period, and a per-transition flag ``clipped`` that
is true where the plant reported an active limit (wall, speed limit, force limit):
there the dynamics are not the smooth ones a model should learn, so identification
leaves such transitions out by default.  A plant that measures only some outputs
leaves ``y`` (``n_steps + 1`` rows) and no ``x``; a full-state trajectory's ``y`` is
its ``x``.  A user's recorded log comes in and goes out as a pandas DataFrame
(:meth:`Trajectory.from_dataframe`, :meth:`Trajectory.to_dataframe`).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
from gymnasium import spaces

from .envs.observe import output_indices, output_names_of
from .errors import DataError, IdcontrolError, ShapeError, as_array, check_options, check_positive
from .signals import OpenLoopSignal


@dataclass(frozen=True, eq=False)
class Trajectory:
    """One recorded episode.

    A trajectory holds the states ``x``, or the measured outputs ``y``, or both.  A
    full-state trajectory (what :func:`collect` records on a plant whose observation
    is its state) has ``y`` equal to ``x`` (the same array) and ``output_names`` equal
    to ``state_names``.  An output-only trajectory (a plant made with ``observe=``, or
    a user's log read by :meth:`from_dataframe`) has ``x = None``: the state was never
    measured, and identification from it needs ``delays=`` or ``reconstruct=``
    (:func:`idcontrol.identify`).

    Attributes
    ----------
    x : ndarray, shape (n_steps + 1, n_x), or None
        States (observations); row 0 is the initial state.  None for output-only data.
    u : ndarray, shape (n_steps, n_u)
        Inputs; ``u[k]`` is held constant over ``[t_k, t_k + dt)``.
    dt : float
        Sampling period, s.
    state_names, input_names : tuple of str
        Default ``x0, x1, ...`` and ``u0, ...``; ``state_names`` is None without ``x``.
    clipped : ndarray of bool, shape (n_steps,)
        True where the transition ``k -> k+1`` hit a plant limit (default all False).
    metadata : dict
        Plant name and parameters, signal, seed, termination (what :func:`collect` knew).
    y : ndarray, shape (n_steps + 1, n_y)
        Measured outputs, ``y[k]`` at ``t_k``; default ``x``.
    output_names : tuple of str
        Default ``state_names`` when ``y`` is ``x``, else ``y0, y1, ...``.
    """

    x: np.ndarray | None = None
    u: np.ndarray | None = None
    dt: float | None = None
    state_names: tuple[str, ...] | None = None
    input_names: tuple[str, ...] | None = None
    clipped: np.ndarray | None = None
    metadata: dict[str, Any] = field(default_factory=dict)
    y: np.ndarray | None = None
    output_names: tuple[str, ...] | None = None

    def __post_init__(self):
        if self.x is None and self.y is None:
            raise DataError("Trajectory: expected states x or outputs y (or both), received neither")
        if self.u is None:
            raise DataError("Trajectory.u: expected the inputs, shape (n_steps, n_u), received None")
        u = as_array("Trajectory.u", self.u)
        if u.ndim == 1:
            u = u[:, None]
        if u.ndim != 2:
            raise ShapeError(f"Trajectory.u: expected shape (n_steps, n_u), received shape {u.shape}")
        if u.shape[0] < 1:
            raise DataError("Trajectory: expected at least 1 transition, received 0")
        x = None if self.x is None else _samples("Trajectory.x", self.x, "n_x", u.shape[0])
        y = x if self.y is None else (x if self.y is self.x else _samples("Trajectory.y", self.y, "n_y", u.shape[0]))
        if self.dt is None or not np.isscalar(self.dt) or not np.isfinite(self.dt) or self.dt <= 0:
            raise DataError(f"Trajectory.dt: expected a finite sampling period > 0 in seconds, received {self.dt!r}")
        if x is None:
            if self.state_names is not None:
                raise DataError(f"Trajectory.state_names: expected None for output-only data (x is None), "
                                f"received {tuple(self.state_names)}")
            state_names = None
        else:
            state_names = _names("Trajectory.state_names", self.state_names, x.shape[1], "x")
        if y is x:
            if self.output_names is not None and tuple(self.output_names) != state_names:
                raise DataError(f"Trajectory.output_names: expected the state names {state_names} when y is x, "
                                f"received {tuple(self.output_names)}")
            output_names = state_names
        else:
            output_names = _names("Trajectory.output_names", self.output_names, y.shape[1], "y")
        input_names = _names("Trajectory.input_names", self.input_names, u.shape[1], "u")
        if self.clipped is None:
            clipped = np.zeros(u.shape[0], dtype=bool)
        else:
            clipped = np.asarray(self.clipped, dtype=bool)
            if clipped.shape != (u.shape[0],):
                raise ShapeError(f"Trajectory.clipped: expected shape ({u.shape[0]},), received shape {clipped.shape}")
        for arr in (x, y, u, clipped):
            if arr is not None:
                arr.setflags(write=False)
        object.__setattr__(self, "x", x)
        object.__setattr__(self, "y", y)
        object.__setattr__(self, "u", u)
        object.__setattr__(self, "dt", float(self.dt))
        object.__setattr__(self, "state_names", state_names)
        object.__setattr__(self, "output_names", output_names)
        object.__setattr__(self, "input_names", input_names)
        object.__setattr__(self, "clipped", clipped)
        object.__setattr__(self, "metadata", dict(self.metadata))

    # --- sizes ---------------------------------------------------------------------------
    @property
    def n_steps(self) -> int:
        return self.u.shape[0]

    @property
    def n_x(self) -> int | None:
        """Number of states; None for output-only data."""
        return None if self.x is None else self.x.shape[1]

    @property
    def n_y(self) -> int:
        return self.y.shape[1]

    @property
    def n_u(self) -> int:
        return self.u.shape[1]

    @property
    def has_state(self) -> bool:
        """True when the states ``x`` were recorded (False for output-only data)."""
        return self.x is not None

    @property
    def t(self) -> np.ndarray:
        """Sample times, shape (n_steps + 1,), s."""
        return np.arange(self.n_steps + 1) * self.dt

    def __len__(self) -> int:
        return self.n_steps

    def __repr__(self) -> str:
        plant = self.metadata.get("plant", "?")
        sizes = f"n_x={self.n_x}" if self.has_state else f"n_y={self.n_y} (outputs only)"
        return (f"Trajectory(plant={plant!r}, n_steps={self.n_steps}, {sizes}, n_u={self.n_u}, "
                f"dt={self.dt:g}, clipped={int(self.clipped.sum())})")

    # --- slicing and splits ----------------------------------------------------------------
    def segment(self, start: int, stop: int) -> "Trajectory":
        """Transitions ``start .. stop-1`` as a Trajectory (states and outputs ``start .. stop``)."""
        if not (0 <= start < stop <= self.n_steps):
            raise DataError(f"segment: expected 0 <= start < stop <= {self.n_steps}, received ({start}, {stop})")
        x = None if self.x is None else self.x[start:stop + 1]
        y = x if self.y is self.x else self.y[start:stop + 1]
        return dataclasses.replace(self, x=x, y=y, u=self.u[start:stop], clipped=self.clipped[start:stop],
                                   metadata={**self.metadata, "segment": [int(start), int(stop)]})

    def split(self, train_fraction: float = 0.7) -> tuple["Trajectory", "Trajectory"]:
        """Split in time into a training and a validation part."""
        if not 0 < train_fraction < 1:
            raise DataError(f"split: expected 0 < train_fraction < 1, received {train_fraction!r}")
        k = int(round(self.n_steps * train_fraction))
        if k < 1 or k >= self.n_steps:
            raise DataError(f"split: {self.n_steps} transitions are too few to split at {train_fraction}")
        return self.segment(0, k), self.segment(k, self.n_steps)

    def transitions(self, keep_clipped: bool = False, *, outputs: bool = False):
        """Snapshot pairs ``(X, U, Y)`` with ``Y[i] = x_{k+1}`` for ``X[i] = x_k``.

        Transitions flagged in ``clipped`` are left out unless ``keep_clipped``.  With
        ``outputs=True`` the pairs are of outputs, ``(y_k, u_k, y_{k+1})``.

        Raises
        ------
        DataError
            For state pairs of output-only data (``x`` is None).
        """
        keep = np.ones(self.n_steps, bool) if keep_clipped else ~self.clipped
        if outputs:
            return self.y[:-1][keep], self.u[keep], self.y[1:][keep]
        if self.x is None:
            raise DataError(f"Trajectory.transitions: expected a trajectory with states, received outputs only "
                            f"({', '.join(self.output_names)}; x is None); pass outputs=True for output pairs, or "
                            f"identify from it with delays=d or reconstruct=True")
        return self.x[:-1][keep], self.u[keep], self.x[1:][keep]

    def observe(self, outputs) -> "Trajectory":
        """What sensors of the named states would have recorded: ``y`` those states, ``x`` None.

        Parameters
        ----------
        outputs : str or sequence of str
            Names among ``state_names`` (as ``make_env(plant, observe=...)`` takes them).

        Returns
        -------
        Trajectory
            Output-only, with ``metadata["outputs"]`` and ``metadata["state_names"]`` as
            :func:`collect` records them on a plant made with ``observe=``.
        """
        if self.x is None:
            raise DataError("Trajectory.observe: expected a trajectory with states, received outputs only")
        idx = output_indices("Trajectory.observe", outputs, self.state_names)
        names = tuple(self.state_names[i] for i in idx)
        return Trajectory(y=self.x[:, list(idx)], u=self.u, dt=self.dt, output_names=names,
                          input_names=self.input_names, clipped=self.clipped,
                          metadata={**self.metadata, "outputs": list(names), "state_names": list(self.state_names)})

    # --- files ---------------------------------------------------------------------------------
    def save(self, path) -> Path:
        """Write to ``.npz`` (arrays) with the metadata as JSON inside."""
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_suffix(".npz")
        meta = {"state_names": None if self.state_names is None else list(self.state_names),
                "input_names": list(self.input_names), "output_names": list(self.output_names),
                "metadata": self.metadata}
        arrays = {"u": self.u, "dt": self.dt, "clipped": self.clipped}
        if self.x is not None:
            arrays["x"] = self.x
        if self.y is not self.x:
            arrays["y"] = self.y
        np.savez(path, **arrays, meta=np.array(json.dumps(meta, default=_json_default)))
        return path

    @classmethod
    def load(cls, path) -> "Trajectory":
        with np.load(Path(path), allow_pickle=False) as f:
            meta = json.loads(str(f["meta"]))
            names = meta.get("state_names")
            outputs = meta.get("output_names")
            return cls(x=f["x"] if "x" in f.files else None, y=f["y"] if "y" in f.files else None, u=f["u"],
                       dt=float(f["dt"]), clipped=f["clipped"],
                       state_names=None if names is None else tuple(names), input_names=tuple(meta["input_names"]),
                       output_names=None if outputs is None or "y" not in f.files else tuple(outputs),
                       metadata=meta["metadata"])

    # --- tables ----------------------------------------------------------------------------------
    @classmethod
    def from_dataframe(cls, df, inputs, outputs=None, time: str | None = "t", *, states=None, dt: float | None = None,
                       clipped: str | None = None, time_tolerance: float = 0.01,
                       metadata: dict | None = None) -> "Trajectory":
        """A recorded log (a pandas DataFrame, one row per sample) as a Trajectory.

        Row ``k`` holds the sample time ``t_k``, the measured outputs (or states) at
        ``t_k`` and the input applied from ``t_k`` on.  The last row's inputs are never
        used (no sample follows them) and may be missing (NaN).

        Parameters
        ----------
        df : pandas.DataFrame
        inputs : sequence of str
            Input columns.
        outputs : sequence of str, optional
            Output columns: the trajectory's ``y`` (``x`` None unless ``states`` are given).
        time : str or None
            The sample-time column, s (default ``"t"``).  None: the rows are taken as
            uniformly sampled every ``dt``.
        states : sequence of str, optional
            State columns: a full-state log (``x``).  At least one of ``outputs`` and
            ``states`` is given.
        dt : float, optional
            The sampling period when ``time`` is None.  With a time column, the median
            step (or ``df.attrs["dt"]``, which :meth:`to_dataframe` writes) unless
            given; a given one must agree with the median step to ``time_tolerance``.
        clipped : str, optional
            A boolean column: the transition from that row hit a plant limit.
        time_tolerance : float
            The largest deviation of one time step from ``dt``, relative to ``dt``
            (default 0.01: every step within 1 % of the sampling period).
        metadata : dict, optional
            Stored as the trajectory's metadata (default ``df.attrs["metadata"]`` when
            the frame came from :meth:`to_dataframe`, else empty).

        Raises
        ------
        DataError
            A named column missing, a non-numeric or non-finite value (the column and
            row named), time not increasing or not uniformly sampled (the rows named),
            fewer than 2 rows.
        """
        where = "Trajectory.from_dataframe"
        if not hasattr(df, "columns") or not hasattr(df, "iloc"):
            raise DataError(f"{where}: df: expected a pandas DataFrame, received {type(df).__name__}")
        inputs = _column_list(where, "inputs", inputs)
        outputs = None if outputs is None else _column_list(where, "outputs", outputs)
        states = None if states is None else _column_list(where, "states", states)
        if outputs is None and states is None:
            raise DataError(f"{where}: expected outputs=[...] (or states=[...]) columns, received neither")
        wanted = list(inputs) + list(outputs or []) + list(states or []) + [c for c in (time, clipped) if c]
        missing = [c for c in wanted if c not in df.columns]
        if missing:
            raise DataError(f"{where}: expected columns {wanted}, missing {missing}; the frame has columns "
                            f"{[str(c) for c in df.columns]}")
        n = len(df)
        if n < 2:
            raise DataError(f"{where}: expected at least 2 rows (one transition), received {n}")
        block = lambda cols, rows: _numeric_block(where, df, cols, rows)  # noqa: E731
        u = block(inputs, n - 1)
        y = None if outputs is None else block(outputs, n)
        x = None if states is None else block(states, n)
        if time is not None:
            t = block([time], n)[:, 0]
            steps = np.diff(t)
            if np.any(steps <= 0):
                k = int(np.flatnonzero(steps <= 0)[0])
                raise DataError(f"{where}: column {time!r}: expected increasing time, received t = {t[k + 1]:g} "
                                f"at row {k + 1} after t = {t[k]:g} at row {k}")
            step = float(np.median(steps))
            if dt is None and "dt" in df.attrs:      # a frame of to_dataframe keeps the exact sampling period
                dt = df.attrs["dt"]
            if dt is not None:
                check_positive(where, "dt", dt, error=DataError)
                if abs(step - dt) > time_tolerance * dt:
                    raise DataError(f"{where}: dt: expected the median time step of column {time!r} "
                                    f"({step:g} s) to within {time_tolerance:g} of it, received dt = {dt!r}")
            bad = np.abs(steps - step) > time_tolerance * step
            if np.any(bad):
                k = int(np.flatnonzero(bad)[0])
                raise DataError(f"{where}: column {time!r}: expected uniform sampling (every step within "
                                f"{100 * time_tolerance:g} % of dt = {step:g} s), received a step of {steps[k]:g} s "
                                f"between rows {k} and {k + 1}")
            dt = step if dt is None else float(dt)
        elif dt is None:
            raise DataError(f"{where}: expected a time column (time=) or the sampling period dt=, received neither")
        flags = None
        if clipped is not None:
            flags = np.asarray(df[clipped].iloc[:n - 1].to_numpy(), dtype=bool)
        meta = dict(df.attrs.get("metadata", {})) if metadata is None else dict(metadata)
        return cls(x=x, y=y, u=u, dt=dt, state_names=None if states is None else tuple(states),
                   output_names=None if outputs is None else tuple(outputs), input_names=tuple(inputs),
                   clipped=flags, metadata=meta)

    def to_dataframe(self, time: str = "t"):
        """The trajectory as a pandas DataFrame, one row per sample (inverse of :meth:`from_dataframe`).

        Columns: ``time`` (s), the states (when recorded), the outputs (when they are not
        the states), the inputs (NaN in the last row: no input follows the last sample)
        and ``"clipped"`` (False in the last row).  ``df.attrs["metadata"]`` holds the
        metadata and ``df.attrs["dt"]`` the sampling period.
        """
        import pandas as pd
        cols: dict[str, np.ndarray] = {time: self.t}
        if self.x is not None:
            cols.update({name: self.x[:, i] for i, name in enumerate(self.state_names)})
        if self.y is not self.x:
            cols.update({name: self.y[:, i] for i, name in enumerate(self.output_names)})
        last = np.full((1, self.n_u), np.nan)
        u = np.vstack([self.u, last])
        cols.update({name: u[:, i] for i, name in enumerate(self.input_names)})
        cols["clipped"] = np.append(self.clipped, False)
        if len(cols) != 2 + (self.n_x or 0) + (self.n_y if self.y is not self.x else 0) + self.n_u:
            raise DataError(f"Trajectory.to_dataframe: expected distinct column names, received time {time!r}, "
                            f"states {self.state_names}, outputs {self.output_names}, inputs {self.input_names}")
        df = pd.DataFrame(cols)
        df.attrs["metadata"] = dict(self.metadata)
        df.attrs["dt"] = self.dt
        return df


def _samples(name, value, size, n_steps):
    """States or outputs as an (n_steps + 1, size) array, checked."""
    arr = as_array(name, value)
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2:
        raise ShapeError(f"{name}: expected shape (n_steps + 1, {size}), received shape {arr.shape}")
    if arr.shape[0] != n_steps + 1:
        label = name.rpartition(".")[2]
        raise ShapeError(f"Trajectory: expected len({label}) == len(u) + 1 ({label} includes the initial "
                         f"{'state' if label == 'x' else 'sample'}), received len({label}) = {arr.shape[0]} and "
                         f"len(u) = {n_steps}")
    return arr


def _column_list(where, what, cols):
    cols = [cols] if isinstance(cols, str) else list(cols)
    if not cols or not all(isinstance(c, str) for c in cols):
        raise DataError(f"{where}: {what}: expected a non-empty list of column names, received {cols!r}")
    return cols


def _numeric_block(where, df, cols, n_rows):
    """``df[cols]`` (its first ``n_rows`` rows) as a finite float array; errors name the column and row."""
    out = np.empty((n_rows, len(cols)))
    for j, col in enumerate(cols):
        values = df[col].iloc[:n_rows].to_numpy()
        try:
            values = np.asarray(values, dtype=float)
        except (TypeError, ValueError):
            raise DataError(f"{where}: column {col!r}: expected numbers, received {values.dtype} values") from None
        bad = ~np.isfinite(values)
        if np.any(bad):
            k = int(np.flatnonzero(bad)[0])
            raise DataError(f"{where}: column {col!r}: expected finite values, received {values[k]} at row {k}")
        out[:, j] = values
    return out


def _names(where, names, n, prefix):
    if names is None:
        return tuple(f"{prefix}{i}" for i in range(n))
    names = tuple(str(s) for s in names)
    if len(names) != n:
        raise ShapeError(f"{where}: expected {n} names, received {len(names)}: {names}")
    return names


def _json_default(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer, np.bool_)):
        return obj.item()
    return str(obj)


# --- data sets ---------------------------------------------------------------------------------

def as_trajectories(data) -> list[Trajectory]:
    """A Trajectory or a sequence of them, as a validated, consistent list."""
    if isinstance(data, Trajectory):
        return [data]
    if isinstance(data, (list, tuple)) and data and all(isinstance(d, Trajectory) for d in data):
        trajs = list(data)
        first = trajs[0]
        for i, tr in enumerate(trajs[1:], 1):
            if tr.has_state != first.has_state:
                kind = lambda t: "states" if t.has_state else "outputs only (x is None)"  # noqa: E731
                raise DataError(f"data[{i}]: expected {kind(first)} like data[0], received {kind(tr)}")
            if (tr.n_x, tr.n_u) != (first.n_x, first.n_u):
                raise ShapeError(f"data[{i}]: expected n_x={first.n_x}, n_u={first.n_u} like data[0], "
                                 f"received n_x={tr.n_x}, n_u={tr.n_u}")
            if tr.n_y != first.n_y:
                raise ShapeError(f"data[{i}]: expected n_y={first.n_y} outputs like data[0], received n_y={tr.n_y}")
            if not np.isclose(tr.dt, first.dt, rtol=1e-9, atol=0):
                raise DataError(f"data[{i}]: expected dt={first.dt} like data[0], received dt={tr.dt}")
        return trajs
    raise DataError(f"data: expected a Trajectory or a non-empty list of Trajectory, received {type(data).__name__}"
                    + (" (empty)" if isinstance(data, (list, tuple)) and not data else ""))


def stack_transitions(data, keep_clipped: bool = False, *, outputs: bool = False):
    """All snapshot pairs of a data set: ``(X, U, Y)`` stacked over its trajectories (of outputs with ``outputs``)."""
    parts = [tr.transitions(keep_clipped, outputs=outputs) for tr in as_trajectories(data)]
    X, U, Y = (np.concatenate([p[i] for p in parts]) for i in range(3))
    return X, U, Y


def train_val_split(data, train_fraction: float = 0.7):
    """Split a data set: whole episodes when there are several, else in time."""
    trajs = as_trajectories(data)
    if len(trajs) == 1:
        return trajs[0].split(train_fraction)
    k = max(1, min(len(trajs) - 1, int(round(len(trajs) * train_fraction))))
    return trajs[:k], trajs[k:]


# --- collection ------------------------------------------------------------------------------------

def _env_dt(env, dt):
    if dt is not None:
        return float(dt)
    for obj in (env, getattr(env, "unwrapped", env)):
        val = getattr(obj, "dt", None)
        if val is not None:
            return float(val)
    raise DataError("collect: the environment has no `dt` attribute; pass dt= (the sampling period in seconds)")


def _check_box_env(env):
    if not isinstance(env.observation_space, spaces.Box) or not isinstance(env.action_space, spaces.Box):
        raise DataError(f"env: expected Box observation and action spaces, received "
                        f"{type(env.observation_space).__name__} and {type(env.action_space).__name__}")


def _as_policy(signal_or_policy, env, n_steps, dt, rng) -> Callable[[np.ndarray, int], np.ndarray]:
    """Turn a Signal, a closed-loop excitation, a controller or a callable into f(x, k) -> u."""
    obj = signal_or_policy
    low, high = env.action_space.low.astype(float), env.action_space.high.astype(float)
    if hasattr(obj, "policy"):
        if getattr(obj, "u_min", "absent") is None and getattr(obj, "u_max", "absent") is None \
                and hasattr(obj, "with_bounds"):
            obj = obj.with_bounds(low, high)
        return obj.policy(n_steps, dt, rng)
    if hasattr(obj, "act"):
        if hasattr(obj, "reset"):
            obj.reset()
        return lambda x, k: obj.act(x)
    if callable(obj):
        return obj
    raise DataError(f"signal_or_policy: expected a Signal, a controller (with .act) or a callable f(x, k) -> u, "
                    f"received {type(obj).__name__}")


def collect(env, signal_or_policy, n_steps: int = 500, seed: int | None = 0, *, x0=None,
            dt: float | None = None, reset_options: dict | None = None, **options) -> Trajectory:
    """Run ``signal_or_policy`` on ``env`` and record a :class:`Trajectory`.

    Parameters
    ----------
    env : gymnasium.Env
        Any environment with Box observation and action spaces; its observation is
        taken as the state, unless the env measures outputs (a plant made with
        ``observe=``, an :class:`~idcontrol.envs.Observe` wrapper): then it is
        recorded as ``y`` and the state is not recorded at all (``x`` is None; the
        plant's ``info["state"]`` is never read).  A policy sees what is recorded.
    signal_or_policy : Signal, closed-loop excitation, controller or callable
        A :mod:`idcontrol.signals` signal (saturated to the action bounds), anything
        with ``policy(n_steps, dt, rng)``, a controller with ``act(x)``, or ``f(x, k)``.
    n_steps : int
        Number of inputs to apply; recording stops earlier if the plant terminates.
    seed : int or None
        Seeds both the environment's reset and the signal.
    x0 : array-like, optional
        Initial state (idcontrol plants: ``reset(options={"state": x0})``).
    dt : float, optional
        Sampling period, when the environment has no ``dt`` attribute.
    reset_options : dict, optional
        Passed to ``env.reset(options=...)`` (for example ``{"x_init": 0.2, "y_init": 0.5}``
        for Gymnasium's Pendulum-v1).

    Returns
    -------
    Trajectory
        ``metadata["terminated"]``/``["truncated"]`` and ``["stop_reason"]`` say why
        recording ended; ``metadata["n_requested"]`` is ``n_steps``.  For an env that
        measures outputs, ``metadata["outputs"]`` names them and
        ``metadata["state_names"]`` names the plant's (unrecorded) states.
    """
    check_options("collect", options, ())
    if not isinstance(n_steps, (int, np.integer)) or n_steps < 1:
        raise DataError(f"collect: n_steps: expected an int >= 1, received {n_steps!r}")
    _check_box_env(env)
    dt = _env_dt(env, dt)
    rng = np.random.default_rng(seed)
    policy = _as_policy(signal_or_policy, env, n_steps, dt, rng)
    reset_opts = dict(reset_options or {})
    if x0 is not None:
        reset_opts["state"] = np.asarray(x0, dtype=float)
    obs, _ = env.reset(seed=seed, options=reset_opts or None)
    low, high = env.action_space.low.astype(float), env.action_space.high.astype(float)
    n_u = int(np.prod(env.action_space.shape))
    xs, us, clipped = [np.asarray(obs, dtype=float).ravel()], [], []
    terminated = truncated = False
    for k in range(n_steps):
        u = np.asarray(policy(xs[-1], k), dtype=float).reshape(-1)
        if u.shape != (n_u,):
            raise ShapeError(f"collect: the policy returned shape {u.shape} at step {k}, expected ({n_u},)")
        if not np.all(np.isfinite(u)):
            raise DataError(f"collect: the policy returned a non-finite input {u} at step {k}")
        u = np.clip(u, low, high)
        obs, _, terminated, truncated, info = env.step(u.astype(env.action_space.dtype))
        xs.append(np.asarray(obs, dtype=float).ravel())
        us.append(u)
        clipped.append(bool(info.get("clipped_any", False)) if isinstance(info, dict) else False)
        if terminated or truncated:
            break
    stop = "terminated" if terminated else ("truncated" if truncated else "n_steps")
    unwrapped = getattr(env, "unwrapped", env)
    meta: dict[str, Any] = {}
    if hasattr(unwrapped, "describe"):
        meta.update(unwrapped.describe())
    else:
        spec = getattr(env, "spec", None)
        meta["plant"] = spec.id if spec is not None else type(unwrapped).__name__
    closed_loop = not isinstance(signal_or_policy, OpenLoopSignal)  # the input depended on the state
    meta.update({"signal": _describe_policy(signal_or_policy), "closed_loop": bool(closed_loop), "seed": seed,
                 "n_requested": int(n_steps),
                 "terminated": bool(terminated), "truncated": bool(truncated), "stop_reason": stop})
    input_names = getattr(unwrapped, "input_names", None)
    outputs = output_names_of(env)
    if outputs is not None:
        # the observation is the measurement of outputs: the state stays unrecorded
        meta["outputs"] = list(outputs)
        if getattr(unwrapped, "state_names", None) is not None:
            meta["state_names"] = list(unwrapped.state_names)
        return Trajectory(y=np.array(xs), u=np.array(us), dt=dt, output_names=outputs, input_names=input_names,
                          clipped=np.array(clipped, dtype=bool), metadata=meta)
    return Trajectory(x=np.array(xs), u=np.array(us), dt=dt,
                      state_names=getattr(unwrapped, "state_names", None),
                      input_names=input_names,
                      clipped=np.array(clipped, dtype=bool), metadata=meta)


def _describe_policy(obj) -> str:
    if dataclasses.is_dataclass(obj):
        return repr(obj)
    return type(obj).__name__


# --- informativity ------------------------------------------------------------------------------

@dataclass(frozen=True)
class Informativity:
    """How informative a data set is for identification.

    Attributes
    ----------
    pe_order : int
        Order of persistent excitation of the input: the largest L for which the
        block-Hankel matrix of the input with L block rows has full row rank L * n_u.
    condition_number : float
        Condition number of the regression matrix [X; U] (states and inputs stacked).
    input_psd, state_psd : tuple (f, Pxx)
        Welch power spectral densities (f in Hz; Pxx of shape (n_f, n_u) / (n_f, n_x)).
        For output-only data the outputs take the states' place (here and below:
        ``[Y U]``, ``n_y``).
    informative : bool
        ``pe_order >= n_x + 1`` and a finite, moderate condition number (< 1e8).
    message : str
        Why the data set is or is not informative.
    """

    pe_order: int
    condition_number: float
    input_psd: tuple
    state_psd: tuple
    informative: bool
    message: str


def persistent_excitation_order(u, max_order: int = 50, tol: float = 1e-8) -> int:
    """Largest L <= max_order for which the input's depth-L block Hankel matrix has full row rank."""
    u = as_array("u", u)
    if u.ndim == 1:
        u = u[:, None]
    n, n_u = u.shape
    order = 0
    for L in range(1, max_order + 1):
        cols = n - L + 1
        if cols < L * n_u:
            break
        H = np.vstack([u[i:i + cols].T for i in range(L)])
        s = np.linalg.svd(H, compute_uv=False)
        if s.size == 0 or s[-1] <= tol * max(s[0], 1e-300):
            break
        order = L
    return order


def informativity(data, keep_clipped: bool = False, max_order: int = 50) -> Informativity:
    """Input/state PSDs, persistent-excitation order and conditioning of a data set."""
    from scipy.signal import welch
    trajs = as_trajectories(data)
    outputs = not trajs[0].has_state   # output-only data: the outputs take the states' place
    u_all = np.concatenate([tr.u for tr in trajs])
    x_all = np.concatenate([tr.y if outputs else tr.x for tr in trajs])
    fs = 1.0 / trajs[0].dt
    nper = min(256, u_all.shape[0])
    f_u, p_u = welch(u_all, fs=fs, nperseg=nper, axis=0)
    f_x, p_x = welch(x_all, fs=fs, nperseg=min(256, x_all.shape[0]), axis=0)
    pe = min(persistent_excitation_order(tr.u, max_order) for tr in trajs)
    X, U, _ = stack_transitions(trajs, keep_clipped, outputs=outputs)
    reg = np.hstack([X, U])
    s = np.linalg.svd(reg, compute_uv=False) if reg.size else np.array([0.0])
    cond = float(s[0] / s[-1]) if s[-1] > 0 else float("inf")
    n_x, label = (trajs[0].n_y, "n_y") if outputs else (trajs[0].n_x, "n_x")
    problems = []
    if np.ptp(u_all, axis=0).max() == 0:
        problems.append("the input never changes")
    if pe < n_x + 1:
        problems.append(f"the input is persistently exciting of order {pe} only (need >= {label} + 1 = {n_x + 1})")
    if not np.isfinite(cond) or cond > 1e8:
        problems.append(f"the regression matrix [{'Y' if outputs else 'X'} U] is ill-conditioned "
                        f"(condition number {cond:.3g})")
    msg = "informative: " + f"PE order {pe}, condition number {cond:.3g}" if not problems else \
        "not informative: " + "; ".join(problems)
    return Informativity(pe_order=pe, condition_number=cond, input_psd=(f_u, p_u), state_psd=(f_x, p_x),
                         informative=not problems, message=msg)


class NotInformativeError(DataError):
    """The data cannot tell models apart (for example a constant input)."""


def require_informative(data, where: str) -> None:
    """Raise :class:`NotInformativeError` if every input channel is constant."""
    trajs = as_trajectories(data)
    u_all = np.concatenate([tr.u for tr in trajs])
    if u_all.shape[0] > 1 and np.all(np.ptp(u_all, axis=0) == 0):
        raise NotInformativeError(
            f"{where}: the input never changes (constant u = {u_all[0].tolist()} over {u_all.shape[0]} samples), "
            "so the data cannot separate the effect of the input from the state dynamics; "
            "excite the plant with a varying signal (PRBS, Schroeder sweep, ...)")


__all__ = ["Trajectory", "collect", "as_trajectories", "stack_transitions", "train_val_split",
           "informativity", "Informativity", "persistent_excitation_order", "require_informative",
           "NotInformativeError", "IdcontrolError"]
