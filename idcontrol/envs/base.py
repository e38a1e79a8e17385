"""Shared machinery of the idcontrol plants: noise, reset from a given state, clipping info.

A plant is split in two (STYLE.md: physics and rendering apart): a frozen parameter
dataclass with pure numpy and CasADi one-step functions (the true dynamics, which the
oracle model and nonlinear MPC reuse), and a thin :class:`gymnasium.Env` that adds
episodes, termination, noise and rendering around them.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from ..errors import DataError, IncompatibleError, as_array, check_options
from . import rendering
from .observe import output_indices


class PlantEnv(gym.Env):
    """Base class of the idcontrol plants.

    Subclasses set ``params_class``, ``state_names``, ``input_names``, ``plant_name``
    and implement ``_dynamics`` (static, numpy), ``_reset_state``, ``_reward`` and
    ``_draw``, and may override ``_terminated``.  ``_casadi_dynamics`` (static, CasADi)
    gives :meth:`casadi_dynamics` and the oracle's CasADi form (NMPC on the true model);
    ``limit_fields`` names the parameters that are limits (left out of the oracle's
    smooth dynamics); ``linear_without_limits`` says the dynamics are linear once they
    are.  With these the plant needs nothing else to have an oracle
    (``identify("true")``), see :mod:`idcontrol.envs.registry`.

    Parameters
    ----------
    params : dataclass instance
        Physical and episode parameters (frozen).
    process_noise : float or array-like, shape (n_x,)
        Standard deviation of Gaussian noise added to the state after every step.
    measurement_noise : float or array-like, shape (n_y,)
        Standard deviation of Gaussian noise added to the observation (the true
        state is unaffected): one per state, or with ``observe`` one per output.
    noise_seed : int, optional
        Seed of the noise generators.  When ``None`` they are derived from the seed
        given to :meth:`reset`, so the same reset seed gives the same noisy rollout.
    render_mode : {None, "rgb_array"}
    observe : sequence of str, optional
        The states the plant measures (names among ``state_names``, in the order the
        observation lists them): the observation is then these outputs only, of shape
        ``(n_y,)``, with the state bounds of those components.  The true state is in
        ``info["state"]`` after ``reset`` and every ``step`` (what the closed-loop
        verdict scores; see :mod:`idcontrol.envs.observe`).  Default: the whole state.

    Attributes
    ----------
    output_names : tuple of str
        What the observation holds (``state_names`` without ``observe``).
    output_matrix : ndarray, shape (n_y, n_x)
        The selector ``y = C x`` (the identity without ``observe``).
    measures_state : bool
        True when the observation is the whole state.
    state_space : gymnasium.spaces.Box
        The space of the true state (``observation_space`` without ``observe``).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 30}
    params_class: ClassVar[type]
    state_names: ClassVar[tuple[str, ...]]
    input_names: ClassVar[tuple[str, ...]]
    plant_name: ClassVar[str]
    #: parameters that are limits (clips, walls): set to +inf in the oracle's smooth dynamics
    limit_fields: ClassVar[tuple[str, ...]] = ()
    #: True when ``_dynamics`` is affine in (x, u) once the ``limit_fields`` are out of the way
    linear_without_limits: ClassVar[bool] = False
    #: position state -> the state that is its rate (``identify(..., reconstruct=True)`` rebuilds
    #: those rates from measured positions, in the plant's own state order)
    velocities: ClassVar[dict[str, str]] = {}

    def __init__(self, params, *, process_noise=0.0, measurement_noise=0.0,
                 noise_seed: int | None = None, render_mode: str | None = None, observe=None):
        super().__init__()
        self.params = params
        n_x = len(self.state_names)
        self._outputs = None if observe is None else \
            output_indices(f"plant {self.plant_name!r}", observe, self.state_names)
        self.process_noise = _noise_std("process_noise", process_noise, n_x)
        self.measurement_noise = _noise_std("measurement_noise", measurement_noise, self.n_y,
                                            None if self._outputs is None else self.output_names)
        self.noise_seed = noise_seed
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode: expected None or 'rgb_array', received {render_mode!r}")
        self.render_mode = render_mode
        self.dt = float(params.dt)
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / self.dt))}
        self.state = np.zeros(n_x)
        self.n_steps_taken = 0
        self._proc_rng = np.random.default_rng(noise_seed)
        self._meas_rng = np.random.default_rng(None if noise_seed is None else noise_seed + 1)
        self._renderer = None

    # --- the true dynamics, with this env's parameters bound -------------------------
    def dynamics(self, x, u):
        """Noise-free one-step map x_{k+1} = f(x_k, u_k), batched over leading axes."""
        return self._dynamics(np.asarray(x, dtype=float), np.asarray(u, dtype=float), self.params)[0]

    def terminates(self, x) -> bool:
        """True when the plant ends an episode in state ``x`` (n_x,) (the pole fallen, the cart off its track)."""
        return bool(self._terminated(as_array("terminates: x", x, shape=(self.n_x,))))

    def casadi_dynamics(self, saturate: bool = True):
        """``casadi.Function(plant_name, [x, u], [x_next])`` of the true dynamics.

        With ``saturate=False`` the limits (``limit_fields``) are left out: the smooth
        dynamics a controller with the task's bounds sees.
        """
        import casadi as ca
        if not hasattr(type(self), "_casadi_dynamics"):
            raise IncompatibleError(f"plant {self.plant_name!r}: expected a CasADi form of its dynamics (a static "
                                    "_casadi_dynamics(x, u, params, saturate)), received a class without one")
        x, u = ca.SX.sym("x", self.n_x), ca.SX.sym("u", self.n_u)
        return ca.Function(self.plant_name, [x, u], [self._casadi_dynamics(x, u, self.params, saturate)],
                           ["x", "u"], ["x_next"])

    @property
    def n_x(self) -> int:
        return len(self.state_names)

    # --- what is measured -----------------------------------------------------------------
    @property
    def measures_state(self) -> bool:
        return self.__dict__.get("_outputs") is None

    @property
    def output_names(self) -> tuple[str, ...]:
        idx = self.__dict__.get("_outputs")
        return tuple(self.state_names) if idx is None else tuple(self.state_names[i] for i in idx)

    @property
    def n_y(self) -> int:
        return len(self.output_names)

    @property
    def output_matrix(self) -> np.ndarray:
        idx = self.__dict__.get("_outputs")
        eye = np.eye(len(self.state_names))
        return eye if idx is None else eye[list(idx)]

    @property
    def state_space(self):
        return self.__dict__.get("_state_space")

    @property
    def observation_space(self):
        # Subclasses set the space of the whole state; with ``observe`` the observation is its selection.
        space, idx = self.__dict__.get("_state_space"), self.__dict__.get("_outputs")
        if space is None or idx is None:
            return space
        if self.__dict__.get("_output_space") is None:
            self._output_space = gym.spaces.Box(space.low[list(idx)], space.high[list(idx)], shape=(len(idx),),
                                                dtype=space.dtype)
        return self._output_space

    @observation_space.setter
    def observation_space(self, space):
        self._state_space = space
        self._output_space = None

    @property
    def n_u(self) -> int:
        return len(self.input_names)

    @property
    def u_min(self) -> np.ndarray:
        return self.action_space.low.astype(float)

    @property
    def u_max(self) -> np.ndarray:
        return self.action_space.high.astype(float)

    def describe(self) -> dict[str, Any]:
        """Plant name and parameters (and with ``observe``, the outputs), as recorded in Trajectory metadata."""
        out = {"plant": self.plant_name, "params": dataclasses.asdict(self.params)}
        if not self.measures_state:
            out["outputs"] = list(self.output_names)
        return out

    # --- gymnasium API -----------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - {"state"}
        if unknown:
            raise ValueError(f"reset options: unknown key(s) {sorted(unknown)}; valid: ['state']")
        if self.noise_seed is None and seed is not None:
            self._proc_rng = np.random.default_rng([seed, 1])
            self._meas_rng = np.random.default_rng([seed, 2])
        if options.get("state") is not None:
            self.state = as_array("reset state", options["state"], shape=(self.n_x,)).copy()
        else:
            self.state = self._reset_state(self.np_random)
        self.n_steps_taken = 0
        return self._observe(), {"state": self.state.copy()}

    def step(self, action):
        u = np.asarray(action, dtype=float).reshape(self.n_u)
        if not np.all(np.isfinite(u)):
            raise DataError(f"action: expected finite values, received {u}")
        x_next, flags = self._dynamics(self.state, u, self.params)
        if np.any(self.process_noise > 0):
            x_next = x_next + self.process_noise * self._proc_rng.standard_normal(self.n_x)
        self.state = np.asarray(x_next, dtype=float)
        self.n_steps_taken += 1
        terminated = bool(self._terminated(self.state))
        truncated = bool(self.n_steps_taken >= self.params.max_steps) and not terminated
        clipped = {k: bool(v) for k, v in flags.items()}
        info = {"state": self.state.copy(), "clipped": clipped, "clipped_any": any(clipped.values())}
        return self._observe(), float(self._reward(self.state, u)), terminated, truncated, info

    def _observe(self) -> np.ndarray:
        idx = self._outputs
        obs = self.state.copy() if idx is None else self.state[list(idx)]
        if np.any(self.measurement_noise > 0):
            obs = obs + self.measurement_noise * self._meas_rng.standard_normal(obs.shape[0])
        return obs

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called with render_mode=None; pass render_mode='rgb_array'")
            return None
        if self._renderer is None:
            self._renderer = rendering.Renderer(600, 400)
        return self._draw(self._renderer)

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # Subclasses implement: ``_dynamics(x, u, params) -> (x_next, flags)`` (static, pure
    # numpy), ``_reset_state(rng)``, ``_reward(x, u)``, ``_draw(renderer)``, and may
    # override ``_terminated(x)``.
    def _terminated(self, x) -> bool:
        return False


def _noise_std(name: str, value, n: int, outputs=None) -> np.ndarray:
    arr = as_array(name, value)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        per = "" if outputs is None else f" (one per output: {', '.join(outputs)})"
        raise DataError(f"{name}: expected a scalar or shape ({n},){per}, received shape {arr.shape}")
    if np.any(arr < 0):
        raise DataError(f"{name}: expected standard deviations >= 0, received {arr}")
    return arr


def make_params(params_class, where: str, options: dict):
    """Build a frozen params dataclass from keyword options, naming unknown ones."""
    fields = {f.name for f in dataclasses.fields(params_class)}
    check_options(where, options, fields)
    return params_class(**options)
