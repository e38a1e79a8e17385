"""Delay coordinates: any identifier on the state ``z_k = [y_k ... y_{k-d}, u_{k-1} ... u_{k-d}]``.

With only some outputs measured, the recent past of the outputs and inputs is a state
(for a linear plant of order ``n`` and ``d >= n / n_y`` delays, exactly so): its next
value is the next output, which the identifier fits, and a shift of the past, which is
known.  ``identify(name, traj, delays=d)`` builds the delay-coordinate trajectories
(:func:`delay_trajectory`: the first ``d`` samples of each episode are the warm-up of
its first ``z`` and are dropped), fits the named identifier on them as if ``z`` were a
measured state, and keeps only what is unknown:

* a model linear in a lifted space whose lifting begins with the state (DMDc, EDMDc:
  ``C = [I 0]``) keeps its class; its rows of ``A`` and ``B`` that shift the past are
  set to the exact shift, so a delay DMDc is an ARX model ``y_{k+1} = sum_j a_j y_{k-j}
  + sum_j b_j u_{k-j}`` that linear and Koopman MPC use as they are;
* any other model (SINDYc, the MLP) is wrapped in a :class:`DelayModel` whose next
  state is the inner model's next output and the exact shift (in numpy and CasADi, so
  ``linearize`` and NMPC work on it).

Either way the model's output map selects ``y_k`` (``model.output(z)``), and
``model.delays`` (:class:`DelayCoordinates`) turns a recent window of measurements
into ``z`` (:meth:`DelayCoordinates.state`), or keeps that window step by step
(:class:`DelayWindow`): what a closed loop on a delay model holds.  The first ``d``
steps of an episode are its warm-up: the window is not full before ``y_d`` arrives.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..data import Trajectory, as_trajectories
from ..errors import DataError, IncompatibleError, ShapeError, as_array, check_int
from .base import LiftedLinearModel, Model

__all__ = ["DelayCoordinates", "DelayWindow", "DelayModel", "delay_trajectory", "fit_on_delays"]


@dataclass(frozen=True)
class DelayCoordinates:
    """The layout of ``z_k = [y_k, y_{k-1}, ..., y_{k-d}, u_{k-1}, ..., u_{k-d}]``.

    Attributes
    ----------
    delays : int
        ``d``, the number of past samples (>= 0; ``d = 0`` is ``z = y``).
    output_names, input_names : tuple of str
        ``n_y`` outputs and ``n_u`` inputs.
    """

    delays: int
    output_names: tuple[str, ...]
    input_names: tuple[str, ...]

    @property
    def n_y(self) -> int:
        return len(self.output_names)

    @property
    def n_u(self) -> int:
        return len(self.input_names)

    @property
    def n_z(self) -> int:
        """``(d + 1) n_y + d n_u``."""
        return (self.delays + 1) * self.n_y + self.delays * self.n_u

    @property
    def names(self) -> tuple[str, ...]:
        """``y`` names, then ``y[k-1]`` ... ``y[k-d]``, then ``u[k-1]`` ... ``u[k-d]``."""
        d = self.delays
        lagged = [f"{n}[k-{j}]" for j in range(1, d + 1) for n in self.output_names]
        return tuple(self.output_names) + tuple(lagged) + tuple(f"{n}[k-{j}]" for j in range(1, d + 1)
                                                                for n in self.input_names)

    @property
    def output_matrix(self) -> np.ndarray:
        """The selector of ``y_k`` in ``z_k``, shape (n_y, n_z)."""
        return np.eye(self.n_z)[:self.n_y]

    def states(self, y, u) -> np.ndarray:
        """``z_k`` for every ``k = d .. n`` of one record ``y`` (n + 1, n_y), ``u`` (n, n_u): (n + 1 - d, n_z)."""
        d, n = self.delays, y.shape[0] - 1
        blocks = [y[d - j:n + 1 - j] for j in range(d + 1)]
        blocks += [u[d - j:n + 1 - j] for j in range(1, d + 1)]
        return np.hstack(blocks) if blocks else np.zeros((n + 1 - d, 0))

    def state(self, y_window, u_window) -> np.ndarray:
        """``z_k`` from the last ``d + 1`` outputs and the last ``d`` inputs.

        Parameters
        ----------
        y_window : array-like, shape (d + 1, n_y)
            ``y_{k-d}, ..., y_k``, oldest first (time-major, as everywhere in idcontrol).
        u_window : array-like, shape (d, n_u)
            ``u_{k-d}, ..., u_{k-1}``, oldest first.

        Returns
        -------
        ndarray, shape (n_z,)
        """
        d = self.delays
        y = as_array("delays.state: y_window", y_window).reshape(-1, self.n_y) if np.size(y_window) else \
            np.zeros((0, self.n_y))
        u = as_array("delays.state: u_window", u_window).reshape(-1, self.n_u) if np.size(u_window) else \
            np.zeros((0, self.n_u))
        if y.shape != (d + 1, self.n_y) or u.shape != (d, self.n_u):
            raise ShapeError(f"delays.state: expected y_window of shape ({d + 1}, {self.n_y}) and u_window of shape "
                             f"({d}, {self.n_u}), received {np.shape(y_window)} and {np.shape(u_window)}")
        return self.states(y, u)[-1]

    def window(self) -> "DelayWindow":
        """A fresh :class:`DelayWindow` for these coordinates."""
        return DelayWindow(self)

    # --- the exact part of the next state -------------------------------------------------
    def shift(self, z: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Rows ``n_y ..`` of ``z_{k+1}`` (the past, shifted): z (N, n_z), u (N, n_u) -> (N, n_z - n_y)."""
        d, n_y, n_u = self.delays, self.n_y, self.n_u
        off = (d + 1) * n_y
        if d == 0:
            return np.zeros((z.shape[0], 0))
        return np.hstack([z[:, :d * n_y], u, z[:, off:off + (d - 1) * n_u]])

    def casadi_shift(self, z, u):
        """:meth:`shift` on CasADi symbols z (n_z,), u (n_u,)."""
        import casadi as ca
        d, n_y, n_u = self.delays, self.n_y, self.n_u
        off = (d + 1) * n_y
        if d == 0:
            return ca.DM.zeros(0, 1)
        return ca.vertcat(z[:d * n_y], u, z[off:off + (d - 1) * n_u])

    def shift_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """``(A_s, B_s)`` with ``shift(z, u) = z A_s' + u B_s'``: shapes (n_z - n_y, n_z) and (n_z - n_y, n_u)."""
        eye_z, eye_u = np.eye(self.n_z), np.eye(self.n_u)
        A_s = self.shift(eye_z, np.zeros((self.n_z, self.n_u))).T
        B_s = self.shift(np.zeros((self.n_u, self.n_z)), eye_u).T
        return A_s, B_s


class DelayWindow:
    """The recent outputs and inputs of one episode, as the state ``z`` of a delay model.

    >>> win = model.delays.window()
    >>> z = win.update(y_0)            # None: warming up
    >>> z = win.update(y_1, u_0)       # ... and so on; from y_d on, z_k

    The convention is the estimators' (:mod:`idcontrol.estimation.base`): each call
    brings the new measurement ``y_k`` and the input applied since the last one,
    ``u_{k-1}`` (None in the first call after :meth:`reset`).
    """

    def __init__(self, coords: DelayCoordinates):
        self.coords = coords
        self.reset()

    def reset(self) -> None:
        """Forget the episode: the next update is its first sample."""
        self._y: list[np.ndarray] = []
        self._u: list[np.ndarray] = []

    @property
    def ready(self) -> bool:
        """True once ``d + 1`` outputs are in (the warm-up is over)."""
        return len(self._y) >= self.coords.delays + 1

    def update(self, y, u=None) -> np.ndarray | None:
        """Take ``y_k`` (and ``u_{k-1}``); return ``z_k``, or None during the first ``d`` samples."""
        c = self.coords
        y = as_array("DelayWindow.update: y", y).reshape(-1)
        if y.shape != (c.n_y,):
            raise ShapeError(f"DelayWindow.update: y: expected shape ({c.n_y},), received shape {y.shape}")
        if self._y and u is None:
            raise DataError(f"DelayWindow.update: u: expected the input applied since the last sample, shape "
                            f"({c.n_u},), received None")
        if not self._y and u is not None:
            raise DataError("DelayWindow.update: u: expected None with the first sample of an episode (no input "
                            "has been applied yet), received an input")
        if u is not None:
            u = as_array("DelayWindow.update: u", u).reshape(-1)
            if u.shape != (c.n_u,):
                raise ShapeError(f"DelayWindow.update: u: expected shape ({c.n_u},), received shape {u.shape}")
            self._u = (self._u + [u])[-max(c.delays, 1):]
        self._y = (self._y + [y])[-(c.delays + 1):]
        return self.state if self.ready else None

    @property
    def state(self) -> np.ndarray:
        """``z_k`` of the last update (raises during the warm-up)."""
        c = self.coords
        if not self.ready:
            raise DataError(f"DelayWindow: expected {c.delays + 1} samples before the first state (the warm-up), "
                            f"received {len(self._y)}")
        u = np.array(self._u[-c.delays:]) if c.delays else np.zeros((0, c.n_u))
        return c.state(np.array(self._y), u)


def delay_trajectory(traj: Trajectory, delays: int) -> Trajectory:
    """``traj``'s outputs and inputs in delay coordinates: a Trajectory whose state is ``z``.

    Row ``i`` of the result is ``z_{d+i}``; its transitions are ``traj``'s from ``k = d``
    on, and one is flagged ``clipped`` when any transition its ``z`` spans is (the
    relation between ``z_k`` and ``y_{k+1}`` passes through all of them).

    Raises
    ------
    DataError
        ``traj`` has no more than ``delays`` transitions.
    """
    d = check_int("delay_trajectory", "delays", delays, 0, error=DataError)
    if traj.n_steps <= d:
        raise DataError(f"delays={d}: expected trajectories of more than {d} transitions (the first {d} samples are "
                        f"the warm-up of the delay state), received one of {traj.n_steps}")
    coords = DelayCoordinates(d, traj.output_names, traj.input_names)
    z = coords.states(traj.y, traj.u)
    hit = np.array([traj.clipped[k - d:k + 1].any() for k in range(d, traj.n_steps)], dtype=bool)
    return Trajectory(x=z, u=traj.u[d:], dt=traj.dt, state_names=coords.names, input_names=traj.input_names,
                      clipped=hit, metadata={**traj.metadata, "delays": d})


class DelayModel(Model):
    """A model on delay coordinates around an inner model fitted on them.

    The next state is the inner model's next output (the first ``n_y`` rows of its
    prediction) and the exact shift of the past (:meth:`DelayCoordinates.shift`);
    the inner model's own prediction of the past is not used.

    Parameters
    ----------
    inner : Model
        Fitted on delay-coordinate trajectories (state ``z``).
    coords : DelayCoordinates

    Attributes
    ----------
    inner : Model
    delays : DelayCoordinates
    """

    def __init__(self, inner: Model, coords: DelayCoordinates):
        if inner.n_x != coords.n_z or inner.n_u != coords.n_u:
            raise ShapeError(f"DelayModel: expected an inner model with n_x={coords.n_z}, n_u={coords.n_u}, "
                             f"received n_x={inner.n_x}, n_u={inner.n_u}")
        super().__init__(dt=inner.dt, n_x=coords.n_z, n_u=coords.n_u, state_names=coords.names,
                         input_names=coords.input_names, fit_time=inner.fit_time,
                         info={**inner.info, "delays": coords.delays})
        self.inner = inner
        self.delays = coords
        self.name = inner.name
        self.is_linear = bool(getattr(inner, "is_linear", False))
        self.set_output_map(coords.output_matrix, coords.output_names)
        # the inner model's one-step error is the delay model's: the shift rows it replaces are exact
        if getattr(inner, "_residual_covariance", None) is not None:
            W = np.array(inner.residual_covariance, dtype=float)
            n_y = coords.n_y
            W[n_y:, :] = 0.0
            W[:, n_y:] = 0.0
            self.residual_covariance = W

    def _predict(self, z, u):
        y_next = self.inner._predict(z, u)[:, :self.delays.n_y]
        return np.hstack([y_next, self.delays.shift(z, u)])

    def _casadi_expr(self, z, u):
        import casadi as ca
        return ca.vertcat(self.inner._casadi_expr(z, u)[:self.delays.n_y], self.delays.casadi_shift(z, u))

    def equations(self) -> str:
        return (f"delay coordinates, d = {self.delays.delays}: the next {', '.join(self.delays.output_names)} from "
                f"the rows of\n{self.inner.equations()}\nthe past shifted exactly")


def _exact_shift_in_place(model: LiftedLinearModel, coords: DelayCoordinates) -> bool:
    """Set the shift rows of a lifted-linear model whose lifting starts with ``z``; False if it does not."""
    n_y, n_z = coords.n_y, coords.n_z
    C = np.asarray(model.C, dtype=float)
    if C.shape != (n_z, model.n_z) or not np.array_equal(C[:, :n_z], np.eye(n_z)) or np.any(C[:, n_z:]):
        return False
    A_s, B_s = coords.shift_matrices()
    A, B = np.array(model.A, dtype=float), np.array(model.B, dtype=float)
    A[n_y:n_z] = 0.0
    A[n_y:n_z, :n_z] = A_s
    B[n_y:n_z] = B_s
    model.A, model.B = A, B
    return True


def fit_on_delays(name: str, fit, data, delays, **options) -> Model:
    """``identify(name, data, delays=d, **options)``: the named identifier on delay coordinates (module docstring).

    Parameters
    ----------
    name : str
        The identifier (for messages); ``fit`` is its ``fit_<name>`` function.
    data : Trajectory or list of Trajectory
        Outputs ``y`` (or full states, then ``y = x``) and inputs.
    delays : int
        ``d >= 0``.
    **options
        The identifier's own options.  SINDYc is fitted in discrete time (``discrete``
        is True; a continuous-time vector field of past samples has no meaning).
    """
    where = f"identify({name!r}, delays=...)"
    d = check_int(where, "delays", delays, 0, error=DataError)
    if data is None:
        raise DataError(f"{where}: expected data (a Trajectory or a list of them), received None")
    trajs = as_trajectories(data)
    short = [tr.n_steps for tr in trajs if tr.n_steps <= d]
    if short:
        raise DataError(f"identify({name!r}, delays={d}): expected trajectories of more than {d} transitions (the "
                        f"first {d} samples of each are the warm-up of the delay state), received one of {short[0]}; "
                        f"use fewer delays or longer episodes")
    if name == "sindyc":
        if options.get("discrete", True) is not True:
            raise IncompatibleError(f"identify('sindyc', delays={d}): expected discrete=True (the state holds past "
                                    f"samples, whose time derivative means nothing), received discrete=False")
        options = {**options, "discrete": True}
    coords = DelayCoordinates(d, trajs[0].output_names, trajs[0].input_names)
    inner = fit([delay_trajectory(tr, d) for tr in trajs], **options)
    if isinstance(inner, LiftedLinearModel) and _exact_shift_in_place(inner, coords):
        model = inner
        model.delays = coords
        model.set_output_map(coords.output_matrix, coords.output_names)
        model.info["delays"] = d
        if "spectral_radius" in model.info:
            model.info["spectral_radius"] = float(np.max(np.abs(np.linalg.eigvals(model.A))))
        return model
    return DelayModel(inner, coords)
