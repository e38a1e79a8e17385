"""Recorded (u, y) data in Hankel form: what the direct data-driven controllers predict with.

:func:`hankel_data` turns one or several :class:`~idcontrol.data.Trajectory` into the
block-Hankel matrices of DeePC and SPC (Coulson, Lygeros & Dörfler 2019; Favoreel, De
Moor & Van Overschee 1999), checked on the way in.

**Windows.** A column is one window of ``L = T_ini + N`` consecutive samples of one
trajectory: the inputs ``u_j, ..., u_{j+L-1}`` and the outputs that follow them,
``y_{j+1}, ..., y_{j+L}`` (idcontrol measures ``y_t`` before it applies ``u_t``, so
``u_t`` acts first on ``y_{t+1}``; the plant is strictly proper).  Its first ``T_ini``
samples are the *past* (``U_p``, ``Y_p``), the others the *future* (``U_f``, ``Y_f``);
block row ``i`` is the sample at time ``i``.  In the loop the past is the window of
:class:`~idcontrol.window.IOWindow` -- ``u_{t-T_ini}..u_{t-1}``, ``y_{t-T_ini+1}..y_t`` --
and the future the plan ``u_t..u_{t+N-1}`` with its outputs ``y_{t+1}..y_{t+N}``.  With
several trajectories the matrix is a *mosaic* (Page-Hankel) matrix: columns from every
trajectory, none crossing an episode boundary (van Waarde, De Persis, Camlibel &
Tesi 2020).

**Outputs.** :func:`outputs_of` reads a trajectory's outputs: ``traj.y`` where the
trajectory has it, else ``traj.x`` (the full state is then the output).

**Checks** (each a clear error naming what is needed):

* too little data for the Hankel depth (no trajectory as long as ``L``);
* the input not persistently exciting of order ``T_ini + N + n`` (``n`` the order
  bound of the system, the option ``order``): the depth-``(T_ini + N + n)`` Hankel
  matrix of the input must have full row rank, which needs at least
  ``(m + 1)(T_ini + N + n) - 1`` samples in one trajectory -- the message says how many
  more, or that the input is too poor when there are enough;
* ``T_ini`` shorter than the lag of the system, where the data show it: noise-free
  data of a linear system have a data Hankel of rank ``L m + n``, and the past window
  determines the state only when ``rank([U_p; Y_p]) = T_ini m + n``;
* NaN or inf in the data; trajectories of different sampling periods or sizes.

A transition flagged in ``Trajectory.clipped`` (the plant hit a limit: a wall, a speed
clip) is not one of the smooth dynamics: the trajectory is cut there, as identification
leaves such transitions out, and no window crosses the cut.

**The one-step predictor** (:meth:`HankelData.one_step`): the least-squares ARX model of
order ``T_ini`` fitted on the windows of depth ``T_ini + 1``, the first row of the SPC
predictor.  The direct controllers take their steady state and their backup LQR from
it (:mod:`idcontrol.control.deepc`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..data import Trajectory
from ..errors import DataError, IncompatibleError, ShapeError

__all__ = ["HankelData", "OneStepPredictor", "hankel_data", "outputs_of", "is_full_state", "block_hankel",
           "numerical_rank", "RANK_TOL"]

#: singular values below this fraction of the largest are zero in the rank decisions (noise-free
#: data of a linear system leave a gap of ten orders of magnitude below it; 1 % noise none)
RANK_TOL = 1e-9


def outputs_of(traj) -> np.ndarray:
    """The outputs of ``traj``, shape (n_steps + 1, n_y): ``traj.y`` where it has them, else ``traj.x``."""
    y = getattr(traj, "y", None)
    return np.asarray(traj.x if y is None else y, dtype=float)


def is_full_state(traj) -> bool:
    """True when the outputs of ``traj`` are its full state (no separate ``y``, or ``y`` is ``x``)."""
    y, x = getattr(traj, "y", None), getattr(traj, "x", None)
    return y is None or (x is not None and np.shape(x) == np.shape(y) and np.array_equal(x, y))


def _output_names(traj) -> tuple[str, ...]:
    names = getattr(traj, "output_names", None)
    return tuple(names) if names is not None and getattr(traj, "y", None) is not None else tuple(traj.state_names)


def block_hankel(signals, depth: int, *, lead: int = 0) -> np.ndarray:
    """The mosaic block-Hankel matrix of depth ``depth`` of per-trajectory signals.

    Parameters
    ----------
    signals : list of ndarray, each (T_i, n)
        One signal per trajectory.
    depth : int
        Block rows.
    lead : int
        Column ``j`` starts at sample ``j + lead`` of each signal (the outputs of a window
        start one sample after its inputs).

    Returns
    -------
    ndarray, shape (depth * n, sum_i (T_i - lead - depth + 1))
        Block row ``i`` holds sample ``j + lead + i`` of column ``j``; trajectories too short
        for one column contribute none.
    """
    blocks = []
    for s in signals:
        s = np.asarray(s, dtype=float)[lead:]
        cols = s.shape[0] - depth + 1
        if cols < 1:
            continue
        # a strided view of the windows, copied once into (depth * n, cols)
        win = np.lib.stride_tricks.sliding_window_view(s, depth, axis=0)[:cols]     # (cols, n, depth)
        blocks.append(np.transpose(win, (2, 1, 0)).reshape(depth * s.shape[1], cols))
    n = np.asarray(signals[0]).shape[1]
    return np.hstack(blocks) if blocks else np.zeros((depth * n, 0))


def numerical_rank(M: np.ndarray, tol: float = RANK_TOL) -> int:
    """Rank of ``M``: its singular values above ``tol`` times the largest."""
    if M.size == 0:
        return 0
    s = np.linalg.svd(M, compute_uv=False)
    return int(np.sum(s > tol * s[0])) if s[0] > 0 else 0


@dataclass(frozen=True)
class OneStepPredictor:
    """The least-squares ARX model of order ``T_ini``: ``y_{t+1} = Theta [u_ini; y_ini; u_t]``.

    ``u_ini`` (T_ini m) and ``y_ini`` (T_ini p) are the window at step ``t``, oldest first.

    Attributes
    ----------
    theta : ndarray, shape (p, T_ini m + T_ini p + m)
    T_ini, n_u, n_y : int
    """

    theta: np.ndarray
    T_ini: int
    n_u: int
    n_y: int

    def static_gains(self) -> tuple[np.ndarray, np.ndarray]:
        """``(A (p, p), B (p, m))`` of the steady state: ``y_s = A y_s + B u_s`` with every sample at rest."""
        Ti, m, p = self.T_ini, self.n_u, self.n_y
        Tu = self.theta[:, :Ti * m].reshape(p, Ti, m).sum(axis=1) + self.theta[:, Ti * (m + p):]
        Ty = self.theta[:, Ti * m:Ti * (m + p)].reshape(p, Ti, p).sum(axis=1)
        return Ty, Tu

    def state_space(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(A_z, B_z, C_z)`` of the model on the window ``z = [u_ini; y_ini]``: ``z+ = A_z z + B_z u_t``,
        ``y_t = C_z z``."""
        Ti, m, p = self.T_ini, self.n_u, self.n_y
        nu, n = Ti * m, Ti * (m + p)
        A, B = np.zeros((n, n)), np.zeros((n, m))
        A[:nu - m, m:nu] = np.eye(nu - m)           # the inputs move one slot older
        B[nu - m:nu] = np.eye(m)                     # u_t enters the newest input slot
        A[nu:n - p, nu + p:n] = np.eye(n - nu - p)   # the outputs too
        A[n - p:, :] = self.theta[:, :n]             # y_{t+1} from the window ...
        B[n - p:] = self.theta[:, n:]                # ... and u_t
        C = np.zeros((p, n))
        C[:, n - p:] = np.eye(p)
        return A, B, C


@dataclass(frozen=True, eq=False)
class HankelData:
    """Block-Hankel matrices of recorded (u, y) data, checked (see the module docstring).

    Attributes
    ----------
    U, Y : ndarray, shapes (L n_u, n_col), (L n_y, n_col)
        Inputs and outputs of every window, block row ``i`` = time ``i`` of the window.
    T_ini, N : int
        Past and future lengths (``L = T_ini + N``).
    n_u, n_y : int
    order : int
        The order bound ``n`` the persistency of excitation was checked for.
    dt : float
        Sampling period, s.
    n_samples : tuple of int
        Transitions of each trajectory (of each piece between clipped transitions).
    full_state : bool
        The outputs are the full state of the plant.
    output_names, input_names : tuple of str
    one_step : OneStepPredictor
        The ARX model of order ``T_ini`` fitted on the same data (windows of depth ``T_ini + 1``).
    exact : bool
        The data Hankel is rank-deficient (noise-free data of a linear system): the data
        showed the system's order ``order`` and lag.
    name : str
        ``"hankel"`` (what a result records as the controller's model).
    """

    U: np.ndarray
    Y: np.ndarray
    T_ini: int
    N: int
    n_u: int
    n_y: int
    order: int
    dt: float
    n_samples: tuple
    full_state: bool
    output_names: tuple
    input_names: tuple
    one_step: OneStepPredictor
    exact: bool
    name: str = "hankel"

    @property
    def L(self) -> int:
        return self.T_ini + self.N

    @property
    def n_col(self) -> int:
        return self.U.shape[1]

    @property
    def U_p(self) -> np.ndarray:
        return self.U[:self.T_ini * self.n_u]

    @property
    def U_f(self) -> np.ndarray:
        return self.U[self.T_ini * self.n_u:]

    @property
    def Y_p(self) -> np.ndarray:
        return self.Y[:self.T_ini * self.n_y]

    @property
    def Y_f(self) -> np.ndarray:
        return self.Y[self.T_ini * self.n_y:]

    def __repr__(self) -> str:
        return (f"HankelData(T_ini={self.T_ini}, N={self.N}, n_u={self.n_u}, n_y={self.n_y}, n_col={self.n_col}, "
                f"trajectories={len(self.n_samples)}, order={self.order})")


def _is_record(obj) -> bool:
    """A Trajectory, or anything recorded like one (inputs ``u``, outputs ``y`` or ``x``, a ``dt``)."""
    return isinstance(obj, Trajectory) or (hasattr(obj, "u") and hasattr(obj, "dt"))


def _trajectories(data, where: str) -> list:
    if isinstance(data, (list, tuple)):
        if data and all(_is_record(d) for d in data):
            return list(data)
    elif _is_record(data):
        return [data]
    what = type(data).__name__ + (" (empty)" if isinstance(data, (list, tuple)) and not data else "")
    raise DataError(f"{where}: data: expected a Trajectory or a non-empty list of Trajectory (recorded inputs and "
                    f"outputs), received {what}")


def _signals(trajs, where: str):
    """Validated per-trajectory ``(u (T, m), y (T + 1, p))``, dt and names."""
    us, ys = [], []
    first = trajs[0]
    dt0 = float(first.dt)
    for i, tr in enumerate(trajs):
        u, y = np.asarray(tr.u, dtype=float), outputs_of(tr)
        if u.ndim != 2 or y.ndim != 2 or y.shape[0] != u.shape[0] + 1:
            raise ShapeError(f"{where}: data[{i}]: expected inputs (n_steps, n_u) and outputs (n_steps + 1, n_y), "
                             f"received shapes {u.shape} and {y.shape}")
        for name, a in (("u", u), ("y" if getattr(tr, "y", None) is not None else "x", y)):
            if not np.all(np.isfinite(a)):
                k, j = (int(v) for v in np.argwhere(~np.isfinite(a))[0])
                raise DataError(f"{where}: data[{i}].{name}: expected finite values, received {a[k, j]} at sample "
                                f"{k}, channel {j}")
        if i == 0:
            sizes = (u.shape[1], y.shape[1])
        elif (u.shape[1], y.shape[1]) != sizes:
            raise ShapeError(f"{where}: data[{i}]: expected n_u={sizes[0]}, n_y={sizes[1]} like data[0], received "
                             f"n_u={u.shape[1]}, n_y={y.shape[1]}")
        if not np.isclose(float(tr.dt), dt0, rtol=1e-9, atol=0.0):
            raise DataError(f"{where}: data[{i}]: expected the sampling period of data[0], dt = {dt0:g} s, received "
                            f"dt = {float(tr.dt):g} s (a Hankel matrix needs one sampling period; resample first)")
        clipped = np.asarray(getattr(tr, "clipped", None) if getattr(tr, "clipped", None) is not None
                             else np.zeros(u.shape[0], dtype=bool), dtype=bool)
        # a transition where the plant hit a limit is not one of the smooth dynamics: no window crosses it
        cuts = np.flatnonzero(clipped)
        start = 0
        for c in list(cuts) + [u.shape[0]]:
            if c > start:
                us.append(u[start:c])
                ys.append(y[start:c + 1])
            start = c + 1
    if not us:
        raise DataError(f"{where}: every transition of the data hit a plant limit (Trajectory.clipped): no window of "
                        f"the smooth dynamics is left")
    return us, ys, dt0


def _pe_error(where, K, T_ini, N, n, m, counts, rank, full_state, order_given, us):
    """The message of a failed persistency-of-excitation check."""
    why_n = ("the option order" if order_given else
             "the number of outputs, as the data are full-state" if full_state else
             "T_ini times the number of outputs, an upper bound for outputs-only data; set order= to lower it")
    need = f"the input must be persistently exciting of order T_ini + N + n = {T_ini} + {N} + {n} = {K} " \
           f"(n = {n}: {why_n}), i.e. its depth-{K} Hankel matrix must have full row rank {K * m}"
    cols = sum(max(0, c - K + 1) for c in counts)
    if cols < K * m:
        if len(counts) == 1:
            more = (m + 1) * K - 1 - counts[0]
            return (f"{where}: {need}; one trajectory needs at least (m + 1)(T_ini + N + n) - 1 = {(m + 1) * K - 1} "
                    f"samples, received {counts[0]}: {more} more samples needed (or a shorter T_ini or horizon)")
        longest = max(counts)
        more = K * m - cols
        return (f"{where}: {need}; the {len(counts)} trajectories give {cols} columns of depth {K} (each gives "
                f"n_samples - {K - 1}), {K * m} are needed: at least {more} more samples (in a trajectory already "
                f"longer than {K - 1}; the longest has {longest}), or a shorter T_ini or horizon")
    # enough samples: the input itself is too poor; say which order it reaches
    order = 0
    for k in range(1, K + 1):
        Hk = block_hankel(us, k)
        if numerical_rank(Hk) < k * m:
            break
        order = k
    shorter = f" or shorten T_ini + N to at most {order - n}" if order - n >= 2 else ""
    return (f"{where}: {need}; the {sum(counts)} samples are enough, but the input is persistently exciting of "
            f"order {order} only (rank {rank} < {K * m} at depth {K}): a constant or too narrow-band input; excite "
            f"the plant with a richer signal (PRBS, a multisine){shorter}")


def hankel_data(data, T_ini: int, N: int, *, order: int | None = None, where: str = "hankel_data",
                check: bool = True) -> HankelData:
    """Build and check the Hankel matrices of ``data`` for past length ``T_ini`` and horizon ``N``.

    Parameters
    ----------
    data : Trajectory or list of Trajectory
        Recorded inputs and outputs (:func:`outputs_of`), one sampling period.
    T_ini, N : int
        Past window and prediction horizon, steps.
    order : int, optional
        Upper bound ``n`` on the order of the system (persistency of excitation of order
        ``T_ini + N + n`` is checked).  Default: the order the data show when they are
        noise-free and linear (rank of the data Hankel), else the number of outputs for
        full-state data and ``T_ini`` times it for outputs only.
    where : str
        Prefix of the error messages.
    check : bool
        Check the persistency of excitation and the lag (off for data that are only
        predicted, such as held-out validation data).

    Raises
    ------
    DataError
        Too little data, not persistently exciting, ``T_ini`` shorter than the lag, NaN.
    ShapeError
        Trajectories of different sizes.
    """
    trajs = _trajectories(data, where)
    us, ys, dt = _signals(trajs, where)
    m, p = us[0].shape[1], ys[0].shape[1]
    counts = [u.shape[0] for u in us]
    L = T_ini + N
    if max(counts) < L:
        have = f"the data have {counts[0]}" if len(counts) == 1 else \
            f"the longest of the {len(counts)} trajectories (pieces between clipped transitions) has {max(counts)}"
        raise DataError(f"{where}: too little data for the Hankel depth T_ini + N = {T_ini} + {N} = {L}: a window "
                        f"needs {L} consecutive samples of one trajectory, {have}; expected at least {L} samples in "
                        f"a trajectory (or a shorter T_ini or horizon)")
    U = block_hankel(us, L)
    Y = block_hankel(ys, L, lead=1)
    full_state = all(is_full_state(t) for t in trajs)
    n_bound = int(order) if order is not None else (p if full_state else T_ini * p)
    if not check:
        return HankelData(U=_frozen(U), Y=_frozen(Y), T_ini=int(T_ini), N=int(N), n_u=m, n_y=p, order=n_bound, dt=dt,
                          n_samples=tuple(counts), full_state=full_state, output_names=_output_names(trajs[0]),
                          input_names=_input_names(trajs[0], m), one_step=_one_step(us, ys, T_ini, m, p),
                          exact=False)
    if U.shape[1] < L * m or numerical_rank(U) < L * m:
        # not even of order L: the ranks below mean nothing; the message is for the order needed
        K = L + n_bound
        HK = block_hankel(us, K)
        raise DataError(_pe_error(where, K, T_ini, N, n_bound, m, counts, numerical_rank(HK), full_state,
                                  order is not None, us))

    # noise-free data of a linear system: the data Hankel is rank-deficient and shows the order and lag
    HL = np.vstack([U, Y])
    s = np.linalg.svd(HL, compute_uv=False)
    rank_L = int(np.sum(s > RANK_TOL * s[0])) if s.size and s[0] > 0 else 0
    exact = rank_L < min(HL.shape)

    def rank_past(d):
        return numerical_rank(np.vstack([U[:d * m], Y[:d * p]]))

    n_data = None
    if exact:
        n_data = rank_L - L * m
        r_prev = rank_past(L - 1)
        lti = rank_L - r_prev == m      # the rank grows by m per sample: a finite-order linear system
        if lti and n_data > 0:
            r0, r1 = rank_past(T_ini), rank_past(T_ini + 1)
            if r1 - r0 > m:
                lag = next(d for d in range(T_ini + 1, L) if rank_past(d + 1) - rank_past(d) == m)
                raise DataError(
                    f"{where}: T_ini = {T_ini} is shorter than the lag of the system in the data: the noise-free data "
                    f"show a system of order n = {n_data} (data Hankel rank {rank_L} = L m + n), and the past window "
                    f"determines only {r0 - T_ini * m} of its {n_data} state directions (rank([U_p; Y_p]) = {r0} < "
                    f"T_ini m + n = {T_ini * m + n_data}); expected T_ini >= {lag}")
        else:
            n_data = None
    n = int(order) if order is not None else (n_data if n_data is not None else n_bound)
    K = L + n
    HK = block_hankel(us, K)
    rank_K = numerical_rank(HK) if HK.shape[1] >= K * m else min(HK.shape)
    if HK.shape[1] < K * m or rank_K < K * m:
        raise DataError(_pe_error(where, K, T_ini, N, n, m, counts, rank_K, full_state, order is not None, us))
    return HankelData(U=_frozen(U), Y=_frozen(Y), T_ini=int(T_ini), N=int(N), n_u=m, n_y=p, order=n, dt=dt,
                      n_samples=tuple(counts), full_state=full_state, output_names=_output_names(trajs[0]),
                      input_names=_input_names(trajs[0], m), one_step=_one_step(us, ys, T_ini, m, p),
                      exact=bool(exact))


def _input_names(traj, m) -> tuple[str, ...]:
    names = getattr(traj, "input_names", None)
    return tuple(names) if names else tuple(f"u{i}" for i in range(m))


def _one_step(us, ys, T_ini, m, p) -> OneStepPredictor:
    """The ARX model of order ``T_ini`` by least squares on the windows of depth ``T_ini + 1``."""
    U1 = block_hankel(us, T_ini + 1)
    Y1 = block_hankel(ys, T_ini + 1, lead=1)
    Z = np.vstack([U1[:T_ini * m], Y1[:T_ini * p], U1[T_ini * m:]])
    theta = np.linalg.lstsq(Z.T, Y1[T_ini * p:].T, rcond=None)[0].T
    if not np.all(np.isfinite(theta)):
        raise DataError("the one-step predictor of the data is not finite")
    return OneStepPredictor(theta=_frozen(theta), T_ini=int(T_ini), n_u=m, n_y=p)


def check_task_outputs(hankel: HankelData, task, where: str) -> None:
    """The task must be on the data's outputs: ``task.n_x == n_y`` and ``task.n_u == n_u``."""
    if (task.n_x, task.n_u) != (hankel.n_y, hankel.n_u):
        raise IncompatibleError(f"{where}: the task is for n_x={task.n_x}, n_u={task.n_u} but the data have "
                                f"n_y={hankel.n_y} outputs and n_u={hankel.n_u} inputs; expected a task on the data's "
                                f"outputs (with full-state data, the plant's own task)")


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=float)
    a.setflags(write=False)
    return a
