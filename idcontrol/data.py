"""Recorded data: :class:`Trajectory`, :func:`collect`, data sets, splits and informativity.

A Trajectory is what one episode on a plant leaves behind: ``x`` with ``n_steps + 1``
rows (row 0 the initial state), ``u`` with ``n_steps`` rows (``u[k]`` held over
``[t_k, t_k + dt)``), the sampling period, and a per-transition flag ``clipped`` that
is true where the plant reported an active limit (wall, speed limit, force limit):
there the dynamics are not the smooth ones a model should learn, so identification
leaves such transitions out by default.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
from gymnasium import spaces

from .errors import DataError, IdcontrolError, ShapeError, as_array, check_options
from .signals import OpenLoopSignal


@dataclass(frozen=True, eq=False)
class Trajectory:
    """One recorded episode.

    Attributes
    ----------
    x : ndarray, shape (n_steps + 1, n_x)
        States (observations); row 0 is the initial state.
    u : ndarray, shape (n_steps, n_u)
        Inputs; ``u[k]`` is held constant over ``[t_k, t_k + dt)``.
    dt : float
        Sampling period, s.
    state_names, input_names : tuple of str
        Default ``x0, x1, ...`` and ``u0, ...``.
    clipped : ndarray of bool, shape (n_steps,)
        True where the transition ``k -> k+1`` hit a plant limit (default all False).
    metadata : dict
        Plant name and parameters, signal, seed, termination (what :func:`collect` knew).
    """

    x: np.ndarray
    u: np.ndarray
    dt: float
    state_names: tuple[str, ...] | None = None
    input_names: tuple[str, ...] | None = None
    clipped: np.ndarray | None = None
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        x = as_array("Trajectory.x", self.x)
        u = as_array("Trajectory.u", self.u)
        if x.ndim == 1:
            x = x[:, None]
        if u.ndim == 1:
            u = u[:, None]
        if x.ndim != 2:
            raise ShapeError(f"Trajectory.x: expected shape (n_steps + 1, n_x), received shape {x.shape}")
        if u.ndim != 2:
            raise ShapeError(f"Trajectory.u: expected shape (n_steps, n_u), received shape {u.shape}")
        if x.shape[0] != u.shape[0] + 1:
            raise ShapeError(f"Trajectory: expected len(x) == len(u) + 1 (x includes the initial state), "
                             f"received len(x) = {x.shape[0]} and len(u) = {u.shape[0]}")
        if u.shape[0] < 1:
            raise DataError("Trajectory: expected at least 1 transition, received 0")
        if self.dt is None or not np.isscalar(self.dt) or not np.isfinite(self.dt) or self.dt <= 0:
            raise DataError(f"Trajectory.dt: expected a finite sampling period > 0 in seconds, received {self.dt!r}")
        state_names = _names("Trajectory.state_names", self.state_names, x.shape[1], "x")
        input_names = _names("Trajectory.input_names", self.input_names, u.shape[1], "u")
        if self.clipped is None:
            clipped = np.zeros(u.shape[0], dtype=bool)
        else:
            clipped = np.asarray(self.clipped, dtype=bool)
            if clipped.shape != (u.shape[0],):
                raise ShapeError(f"Trajectory.clipped: expected shape ({u.shape[0]},), received shape {clipped.shape}")
        x.setflags(write=False)
        u.setflags(write=False)
        clipped.setflags(write=False)
        object.__setattr__(self, "x", x)
        object.__setattr__(self, "u", u)
        object.__setattr__(self, "dt", float(self.dt))
        object.__setattr__(self, "state_names", state_names)
        object.__setattr__(self, "input_names", input_names)
        object.__setattr__(self, "clipped", clipped)
        object.__setattr__(self, "metadata", dict(self.metadata))

    # --- sizes ---------------------------------------------------------------------------
    @property
    def n_steps(self) -> int:
        return self.u.shape[0]

    @property
    def n_x(self) -> int:
        return self.x.shape[1]

    @property
    def n_u(self) -> int:
        return self.u.shape[1]

    @property
    def t(self) -> np.ndarray:
        """Sample times, shape (n_steps + 1,), s."""
        return np.arange(self.n_steps + 1) * self.dt

    def __len__(self) -> int:
        return self.n_steps

    def __repr__(self) -> str:
        plant = self.metadata.get("plant", "?")
        return (f"Trajectory(plant={plant!r}, n_steps={self.n_steps}, n_x={self.n_x}, n_u={self.n_u}, "
                f"dt={self.dt:g}, clipped={int(self.clipped.sum())})")

    # --- slicing and splits ----------------------------------------------------------------
    def segment(self, start: int, stop: int) -> "Trajectory":
        """Transitions ``start .. stop-1`` as a Trajectory (states ``start .. stop``)."""
        if not (0 <= start < stop <= self.n_steps):
            raise DataError(f"segment: expected 0 <= start < stop <= {self.n_steps}, received ({start}, {stop})")
        return dataclasses.replace(self, x=self.x[start:stop + 1], u=self.u[start:stop],
                                   clipped=self.clipped[start:stop],
                                   metadata={**self.metadata, "segment": [int(start), int(stop)]})

    def split(self, train_fraction: float = 0.7) -> tuple["Trajectory", "Trajectory"]:
        """Split in time into a training and a validation part."""
        if not 0 < train_fraction < 1:
            raise DataError(f"split: expected 0 < train_fraction < 1, received {train_fraction!r}")
        k = int(round(self.n_steps * train_fraction))
        if k < 1 or k >= self.n_steps:
            raise DataError(f"split: {self.n_steps} transitions are too few to split at {train_fraction}")
        return self.segment(0, k), self.segment(k, self.n_steps)

    def transitions(self, keep_clipped: bool = False):
        """Snapshot pairs ``(X, U, Y)`` with ``Y[i] = x_{k+1}`` for ``X[i] = x_k``.

        Transitions flagged in ``clipped`` are left out unless ``keep_clipped``.
        """
        keep = np.ones(self.n_steps, bool) if keep_clipped else ~self.clipped
        return self.x[:-1][keep], self.u[keep], self.x[1:][keep]

    # --- files ---------------------------------------------------------------------------------
    def save(self, path) -> Path:
        """Write to ``.npz`` (arrays) with the metadata as JSON inside."""
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_suffix(".npz")
        meta = {"state_names": list(self.state_names), "input_names": list(self.input_names),
                "metadata": self.metadata}
        np.savez(path, x=self.x, u=self.u, dt=self.dt, clipped=self.clipped,
                 meta=np.array(json.dumps(meta, default=_json_default)))
        return path

    @classmethod
    def load(cls, path) -> "Trajectory":
        with np.load(Path(path), allow_pickle=False) as f:
            meta = json.loads(str(f["meta"]))
            return cls(x=f["x"], u=f["u"], dt=float(f["dt"]), clipped=f["clipped"],
                       state_names=tuple(meta["state_names"]), input_names=tuple(meta["input_names"]),
                       metadata=meta["metadata"])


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
            if (tr.n_x, tr.n_u) != (first.n_x, first.n_u):
                raise ShapeError(f"data[{i}]: expected n_x={first.n_x}, n_u={first.n_u} like data[0], "
                                 f"received n_x={tr.n_x}, n_u={tr.n_u}")
            if not np.isclose(tr.dt, first.dt, rtol=1e-9, atol=0):
                raise DataError(f"data[{i}]: expected dt={first.dt} like data[0], received dt={tr.dt}")
        return trajs
    raise DataError(f"data: expected a Trajectory or a non-empty list of Trajectory, received {type(data).__name__}"
                    + (" (empty)" if isinstance(data, (list, tuple)) and not data else ""))


def stack_transitions(data, keep_clipped: bool = False):
    """All snapshot pairs of a data set: ``(X, U, Y)`` stacked over its trajectories."""
    parts = [tr.transitions(keep_clipped) for tr in as_trajectories(data)]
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
        taken as the state.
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
        recording ended; ``metadata["n_requested"]`` is ``n_steps``.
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
    return Trajectory(x=np.array(xs), u=np.array(us), dt=dt,
                      state_names=getattr(unwrapped, "state_names", None),
                      input_names=getattr(unwrapped, "input_names", None),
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
    u_all = np.concatenate([tr.u for tr in trajs])
    x_all = np.concatenate([tr.x for tr in trajs])
    fs = 1.0 / trajs[0].dt
    nper = min(256, u_all.shape[0])
    f_u, p_u = welch(u_all, fs=fs, nperseg=nper, axis=0)
    f_x, p_x = welch(x_all, fs=fs, nperseg=min(256, x_all.shape[0]), axis=0)
    pe = min(persistent_excitation_order(tr.u, max_order) for tr in trajs)
    X, U, _ = stack_transitions(trajs, keep_clipped)
    reg = np.hstack([X, U])
    s = np.linalg.svd(reg, compute_uv=False) if reg.size else np.array([0.0])
    cond = float(s[0] / s[-1]) if s[-1] > 0 else float("inf")
    n_x = trajs[0].n_x
    problems = []
    if np.ptp(u_all, axis=0).max() == 0:
        problems.append("the input never changes")
    if pe < n_x + 1:
        problems.append(f"the input is persistently exciting of order {pe} only (need >= n_x + 1 = {n_x + 1})")
    if not np.isfinite(cond) or cond > 1e8:
        problems.append(f"the regression matrix [X U] is ill-conditioned (condition number {cond:.3g})")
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
