"""A discrete linear plant ``x_{k+1} = A x_k + B u_k`` as a Gymnasium environment.

For a user's own linear system (a python-control example, a textbook model): the
plant a controller built on ``ic.LinearModel(A, B, dt=...)`` or on a python-control
``StateSpace`` is run against in :func:`idcontrol.run_closed_loop`.  The input is
clipped to ``[u_min, u_max]`` (reported in ``info["clipped"]["input"]``).  It is not a
registered plant (it has no fixed dimensions or task presets): make it directly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from gymnasium import spaces

from ..errors import DataError, ShapeError, as_array, check_int, check_positive
from .base import PlantEnv


@dataclass(frozen=True)
class LinearParams:
    """Parameters of a :class:`LinearEnv` (matrices as nested tuples, so they serialise).

    Attributes
    ----------
    A : tuple of tuple of float, shape (n_x, n_x)
    B : tuple of tuple of float, shape (n_x, n_u)
    dt : float
        Sampling period, s.
    u_min, u_max : tuple of float, shape (n_u,)
        Input bounds (the input is clipped to them); +-inf for none.
    max_steps : int
        Episode length; the episode is truncated after it.
    """

    A: tuple
    B: tuple
    dt: float
    u_min: tuple
    u_max: tuple
    max_steps: int = 500

    def __post_init__(self):
        A = as_array("LinearParams.A", self.A, ndim=2)
        n_x = A.shape[0]
        if A.shape != (n_x, n_x):
            raise ShapeError(f"LinearParams.A: expected a square matrix, received shape {A.shape}")
        B = as_array("LinearParams.B", self.B, ndim=2)
        if B.shape[0] != n_x:
            raise ShapeError(f"LinearParams.B: expected shape ({n_x}, n_u), received shape {B.shape}")
        n_u = B.shape[1]
        lo = np.broadcast_to(as_array("LinearParams.u_min", self.u_min, finite=False), (n_u,))
        hi = np.broadcast_to(as_array("LinearParams.u_max", self.u_max, finite=False), (n_u,))
        if np.any(np.isnan(lo)) or np.any(np.isnan(hi)) or np.any(lo > hi):
            raise DataError(f"LinearParams.u_min <= u_max: expected bounds without NaN, lower <= upper, received "
                            f"u_min = {lo.tolist()}, u_max = {hi.tolist()}")
        check_positive("LinearParams", "dt", self.dt, error=DataError)
        check_int("LinearParams", "max_steps", self.max_steps, 1, error=DataError)
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731  (frozen dataclass)
        set_("A", tuple(map(tuple, A.tolist())))
        set_("B", tuple(map(tuple, B.tolist())))
        set_("u_min", tuple(lo.tolist()))
        set_("u_max", tuple(hi.tolist()))
        set_("dt", float(self.dt))


def linear_dynamics(x, u, p: LinearParams):
    """One step ``A x + B clip(u)``, batched over leading axes; flags ``input`` where clipped."""
    x, u = np.asarray(x, dtype=float), np.asarray(u, dtype=float)
    lo, hi = np.asarray(p.u_min), np.asarray(p.u_max)
    uc = np.clip(u, lo, hi)
    return x @ np.asarray(p.A).T + uc @ np.asarray(p.B).T, {"input": np.any((u < lo) | (u > hi), axis=-1)}


def linear_dynamics_casadi(x, u, p: LinearParams, saturate: bool = True):
    """The same step as a CasADi expression (the clip only with ``saturate``)."""
    import casadi as ca
    if saturate:
        u = ca.fmin(ca.fmax(u, ca.DM(p.u_min)), ca.DM(p.u_max))
    return ca.mtimes(ca.DM(p.A), x) + ca.mtimes(ca.DM(p.B), u)


class LinearEnv(PlantEnv):
    """A discrete linear plant with clipped inputs.

    ## Action Space
    ``Box(u_min, u_max, (n_u,), float64)``.

    ## Observation Space
    ``Box(-inf, inf, (n_x,), float64)``: the state (plus ``measurement_noise``).

    ## Starting State
    The origin, or ``reset(options={"state": x0})``.

    ## Reward
    0 every step (the task's cost scores the closed loop).

    ## Episode End
    Never terminated; truncated after ``max_steps``.

    Parameters
    ----------
    A : array-like, shape (n_x, n_x)
    B : array-like, shape (n_x, n_u)
    dt : float
    u_min, u_max : float or array-like, shape (n_u,), optional
        Default unbounded.
    max_steps : int
    state_names, input_names : sequence of str, optional
    **noise
        ``process_noise``, ``measurement_noise``, ``noise_seed`` and ``observe`` (see :class:`PlantEnv`).
    """

    params_class = LinearParams
    plant_name = "linear"
    limit_fields = ("u_min", "u_max")
    linear_without_limits = True
    _dynamics = staticmethod(linear_dynamics)
    _casadi_dynamics = staticmethod(linear_dynamics_casadi)

    def __init__(self, A, B, *, dt: float, u_min=-np.inf, u_max=np.inf, max_steps: int = 500, state_names=None,
                 input_names=None, process_noise=0.0, measurement_noise=0.0, noise_seed=None, observe=None):
        params = LinearParams(A, B, dt, u_min, u_max, max_steps)
        n_x, n_u = len(params.A), len(params.B[0])
        self.state_names = tuple(state_names) if state_names is not None else tuple(f"x{i}" for i in range(n_x))
        self.input_names = tuple(input_names) if input_names is not None else tuple(f"u{i}" for i in range(n_u))
        if len(self.state_names) != n_x or len(self.input_names) != n_u:
            raise ShapeError(f"LinearEnv: expected {n_x} state names and {n_u} input names, received "
                             f"{len(self.state_names)} and {len(self.input_names)}")
        super().__init__(params, process_noise=process_noise, measurement_noise=measurement_noise,
                         noise_seed=noise_seed, observe=observe)
        self.action_space = spaces.Box(np.asarray(params.u_min), np.asarray(params.u_max), shape=(n_u,),
                                       dtype=np.float64)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(n_x,), dtype=np.float64)

    @classmethod
    def from_model(cls, model, **options) -> "LinearEnv":
        """The plant of a linear model: ``LinearEnv(model.A, model.B, dt=model.dt, ...)`` with its names."""
        return cls(model.A, model.B, dt=model.dt, state_names=model.state_names, input_names=model.input_names,
                   **options)

    def _reset_state(self, rng):
        return np.zeros(self.n_x)

    def _reward(self, x, u):
        return 0.0

    def _draw(self, r):
        r.clear()
        return r.frame()
