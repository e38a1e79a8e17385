"""Measurements that are not the whole state: the output selection and :class:`Observe`, for any env.

A real rig measures a few outputs (a cart-pole's encoders give the cart position and
the pole angle, not the velocities).  Two ways give a plant whose observation is
``y = C x`` instead of ``x``:

* ``make_env(plant, observe=("x", "theta"))`` -- an idcontrol plant measures the named
  states (its ``state_names``); ``measurement_noise`` then acts on those outputs, one
  standard deviation per output (:class:`~idcontrol.envs.base.PlantEnv`);
* ``Observe(env, outputs=[0, 2])`` or ``Observe(env, outputs=C)`` -- a wrapper for any
  gymnasium env with a Box observation: indices (or names) of its observation, or a
  matrix ``C`` of shape ``(n_y, n_obs)``, with optional measurement noise per output.

Either way the true state stays where the verdict reads it and nothing else does:
``info["state"]`` after ``reset`` and every ``step`` (an idcontrol plant's own state;
for a foreign env, which has no other state, its full observation).  Identification
and controllers see the observation only: :func:`idcontrol.collect` on such an env
records ``traj.y`` and leaves ``traj.x`` None.  An env tells it measures outputs by
``measures_state = False`` and names them in ``output_names``.
"""

from __future__ import annotations

from collections.abc import Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ..errors import DataError, ShapeError, UnknownNameError, as_array

__all__ = ["Observe", "output_indices", "measures_state", "output_names_of"]


def output_indices(where: str, observe, names: Sequence[str], *, allow_indices: bool = False) -> tuple[int, ...]:
    """The positions in ``names`` of the measured signals ``observe`` (names, or indices when allowed).

    Parameters
    ----------
    where : str
        The caller, for error messages.
    observe : str or sequence of str (or of int with ``allow_indices``)
        The measured signals, in the order the observation lists them.
    names : sequence of str
        What can be measured (a plant's ``state_names``, an env's observation names).

    Raises
    ------
    UnknownNameError
        A name not in ``names`` (the message lists the valid ones).
    DataError
        No signal, a signal twice, or an index out of range.
    """
    items = (observe,) if isinstance(observe, (str, int, np.integer)) else tuple(observe)
    if not items:
        raise DataError(f"{where}: observe: expected at least one signal to measure, received none")
    out = []
    for item in items:
        if isinstance(item, str):
            if item not in names:
                raise UnknownNameError(f"{where}: observe: unknown name {item!r}; expected one of: "
                                       f"{', '.join(names)}")
            out.append(list(names).index(item))
        elif allow_indices and isinstance(item, (int, np.integer)) and not isinstance(item, (bool, np.bool_)):
            if not 0 <= int(item) < len(names):
                raise DataError(f"{where}: outputs: expected indices in [0, {len(names) - 1}], received {item}")
            out.append(int(item))
        else:
            kind = "names or indices" if allow_indices else "names"
            raise DataError(f"{where}: observe: expected {kind} of {tuple(names)}, received {item!r}")
    if len(set(out)) != len(out):
        raise DataError(f"{where}: observe: expected each signal once, received {items}")
    return tuple(out)


def measures_state(env) -> bool:
    """True when ``env``'s observation is its state (False for ``observe=`` plants and :class:`Observe`)."""
    return bool(_wrapper_attr(env, "measures_state", True))


def output_names_of(env) -> tuple[str, ...] | None:
    """The names of what ``env`` observes when it measures outputs, else None."""
    if measures_state(env):
        return None
    names = _wrapper_attr(env, "output_names", None)
    return None if names is None else tuple(names)


def _wrapper_attr(env, name, default):
    # gymnasium >= 1.0 wrappers do not forward attributes; get_wrapper_attr walks the chain.
    try:
        return env.get_wrapper_attr(name)
    except AttributeError:
        return default


class Observe(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Measure outputs ``y = C obs`` of any gymnasium env with a Box observation.

    ## Observation Space
    ``Box`` of shape ``(n_y,)`` and the wrapped space's dtype: the selected components'
    bounds for indices; for a matrix ``C`` the interval bounds of ``C obs`` over the
    wrapped box (infinite where an unbounded component enters).

    ## Info
    ``info["state"]`` is the wrapped env's own ``info["state"]`` (an idcontrol plant's
    true state) or, for an env without one, its full observation before it is measured:
    what the closed-loop verdict scores, never what a controller sees.

    Parameters
    ----------
    env : gymnasium.Env
        Its observation space is a 1-D Box.
    outputs : sequence of int or str, or array-like of shape (n_y, n_obs)
        Indices (or names, when the env names its observation through ``output_names``
        or ``state_names``) of the measured components, or the measurement matrix ``C``.
    names : sequence of str, optional
        Names of the outputs.  Default: the selected components' names, or ``y0, y1, ...``.
    measurement_noise : float or array-like of shape (n_y,)
        Standard deviation of Gaussian noise added to each output.
    noise_seed : int, optional
        Seed of the noise; default: derived from the seed given to ``reset`` (the same
        reset seed gives the same noisy rollout).

    Attributes
    ----------
    output_names : tuple of str
    output_matrix : ndarray, shape (n_y, n_obs)
    n_y : int
    measures_state : bool
        False: the observation is the outputs.
    """

    measures_state = False

    def __init__(self, env: gym.Env, outputs, names=None, *, measurement_noise=0.0, noise_seed: int | None = None):
        # recorded so that gymnasium can remake the wrapped env from its spec (check_env does)
        gym.utils.RecordConstructorArgs.__init__(self, outputs=outputs, names=names,
                                                 measurement_noise=measurement_noise, noise_seed=noise_seed)
        super().__init__(env)
        where = "Observe"
        inner = env.observation_space
        if not isinstance(inner, spaces.Box) or len(inner.shape) != 1:
            raise DataError(f"{where}: env: expected a 1-D Box observation space, received {inner}")
        n_obs = inner.shape[0]
        inner_names = _wrapper_attr(env, "output_names", None) or _wrapper_attr(env, "state_names", None)
        inner_names = tuple(inner_names) if inner_names is not None and len(inner_names) == n_obs else \
            tuple(f"obs{i}" for i in range(n_obs))
        matrix = isinstance(outputs, np.ndarray) and outputs.ndim == 2 or \
            (not isinstance(outputs, (str, int, np.integer)) and len(outputs) > 0
             and all(isinstance(r, (list, tuple, np.ndarray)) for r in outputs))
        low, high = inner.low.astype(float), inner.high.astype(float)
        if matrix:
            C = as_array(f"{where}: outputs", outputs, ndim=2)
            if C.shape[1] != n_obs or C.shape[0] < 1:
                raise ShapeError(f"{where}: outputs: expected a matrix C of shape (n_y, {n_obs}) (the env observes "
                                 f"{n_obs} signals), received shape {C.shape}")
            default_names = tuple(f"y{i}" for i in range(C.shape[0]))
            with np.errstate(invalid="ignore"):
                lo_terms, hi_terms = np.minimum(C * low, C * high), np.maximum(C * low, C * high)
            # a zero coefficient takes nothing from an unbounded component (0 * inf is not a bound)
            lo_terms, hi_terms = np.where(C == 0, 0.0, lo_terms), np.where(C == 0, 0.0, hi_terms)
            y_low, y_high = lo_terms.sum(axis=1), hi_terms.sum(axis=1)
        else:
            idx = output_indices(where, outputs, inner_names, allow_indices=True)
            C = np.eye(n_obs)[list(idx)]
            default_names = tuple(inner_names[i] for i in idx)
            y_low, y_high = low[list(idx)], high[list(idx)]
        n_y = C.shape[0]
        if names is None:
            names = default_names
        names = tuple(str(n) for n in ((names,) if isinstance(names, str) else names))
        if len(names) != n_y:
            raise ShapeError(f"{where}: names: expected {n_y} names (one per output), received {len(names)}: {names}")
        noise = as_array(f"{where}: measurement_noise", measurement_noise)
        noise = np.full(n_y, float(noise)) if noise.ndim == 0 else noise
        if noise.shape != (n_y,) or np.any(noise < 0):
            raise DataError(f"{where}: measurement_noise: expected a standard deviation >= 0 or one per output "
                            f"(shape ({n_y},)), received {np.asarray(measurement_noise).tolist()}")
        self.output_matrix = C
        self.output_names = names
        self.n_y = n_y
        self.measurement_noise = noise
        self.noise_seed = noise_seed
        self._rng = np.random.default_rng(noise_seed)
        self.observation_space = spaces.Box(y_low.astype(inner.dtype), y_high.astype(inner.dtype), shape=(n_y,),
                                            dtype=inner.dtype)

    def _measure(self, obs) -> np.ndarray:
        y = self.output_matrix @ np.asarray(obs, dtype=float).ravel()
        if np.any(self.measurement_noise > 0):
            y = y + self.measurement_noise * self._rng.standard_normal(self.n_y)
        return y.astype(self.observation_space.dtype)

    @staticmethod
    def _with_state(obs, info) -> dict:
        info = dict(info or {})
        if "state" not in info:
            info["state"] = np.asarray(obs, dtype=float).ravel().copy()
        return info

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        if self.noise_seed is None and seed is not None:
            self._rng = np.random.default_rng([seed, 3])
        return self._measure(obs), self._with_state(obs, info)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return self._measure(obs), reward, terminated, truncated, self._with_state(obs, info)
