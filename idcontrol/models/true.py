"""The oracle: the plant's own dynamics as a Model.

Every cost ratio in idcontrol is measured against a controller built on this model.
It finds the plant and its parameters in a Trajectory's metadata (:func:`collect`
records them) or takes ``plant=`` (a name, an idcontrol env, or a params dataclass).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from ..errors import DataError, check_options
from .base import Model


class TrueModel(Model):
    """The noise-free, smooth dynamics of an idcontrol plant.

    The plant's limits (force clip, speed limit, walls) are left out by default
    (``saturate=False``): a controller with the task's bounds keeps away from them, and
    they would make the NMPC problem non-smooth.
    """

    name = "true"

    def __init__(self, plant: str, params, *, saturate: bool = False):
        from ..envs import PLANTS
        env_cls = PLANTS[plant]
        super().__init__(dt=params.dt, n_x=len(env_cls.state_names), n_u=len(env_cls.input_names),
                         state_names=env_cls.state_names, input_names=env_cls.input_names)
        self.plant, self.params, self.saturate = plant, params, saturate
        from ..envs import cart, pendulum
        self._np_fn, self._ca_fn = {
            "cart": (cart.cart_dynamics, cart.cart_dynamics_casadi),
            "pendulum": (pendulum.pendulum_dynamics, pendulum.pendulum_dynamics_casadi),
        }[plant]
        if plant == "cart":
            # The cart's exact ZOH step is linear: record it so linear controllers skip linearising.
            self.is_linear = not saturate

    def _predict(self, x, u):
        if self.saturate:
            return self._np_fn(x, u, self.params)[0]
        # Smooth dynamics: the same equations with every limit moved out of the way.
        return self._np_fn(x, u, _unbounded(self.params))[0]

    def _casadi_expr(self, x, u):
        return self._ca_fn(x, u, self.params, self.saturate)

    def equations(self) -> str:
        fields = ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}"
                           for k, v in dataclasses.asdict(self.params).items())
        return f"true {self.plant} dynamics ({fields})"


def _unbounded(params):
    changes = {}
    for name in ("max_force", "max_speed", "max_position", "force_max"):
        if hasattr(params, name):
            changes[name] = np.inf
    # dataclass validation rejects inf for some fields, so bypass __post_init__.
    new = object.__new__(type(params))
    for f in dataclasses.fields(params):
        object.__setattr__(new, f.name, changes.get(f.name, getattr(params, f.name)))
    return new


def fit_true(data=None, *, plant=None, saturate: bool = False, **options) -> TrueModel:
    """The oracle model for the plant behind ``data`` (or ``plant=``).

    Parameters
    ----------
    data : Trajectory or list, optional
        Its ``metadata["plant"]`` and ``["params"]`` name the plant.
    plant : str, env or params dataclass, optional
        Overrides the metadata: ``"cart"``/``"pendulum"`` (default parameters), an
        idcontrol env, or a ``CartParams``/``PendulumParams``.
    """
    check_options("identify('true')", options, ())
    from ..data import as_trajectories
    from ..envs import PLANTS, CartParams, PendulumParams
    t0 = time.perf_counter()
    name, params = None, None
    if plant is not None:
        if isinstance(plant, str):
            if plant not in PLANTS:
                raise DataError(f"identify('true'): plant: expected one of {sorted(PLANTS)}, received {plant!r}")
            name, params = plant, PLANTS[plant]().params
        elif isinstance(plant, (CartParams, PendulumParams)):
            name, params = ("cart" if isinstance(plant, CartParams) else "pendulum"), plant
        elif hasattr(getattr(plant, "unwrapped", plant), "plant_name"):
            env = plant.unwrapped
            name, params = env.plant_name, env.params
        else:
            raise DataError(f"identify('true'): plant: expected 'cart', 'pendulum', an idcontrol env or its params, "
                            f"received {type(plant).__name__}")
    elif data is not None:
        meta = as_trajectories(data)[0].metadata
        name = meta.get("plant")
        if name not in PLANTS or "params" not in meta:
            raise DataError("identify('true'): the data's metadata does not name an idcontrol plant "
                            f"(metadata['plant'] = {name!r}); the true model exists only for "
                            f"{sorted(PLANTS)}: pass plant='cart' or plant='pendulum' (or the env)")
        cls = PLANTS[name].params_class
        fields = {f.name for f in dataclasses.fields(cls)}
        params = cls(**{k: v for k, v in meta["params"].items() if k in fields})
    else:
        raise DataError("identify('true'): expected data recorded by idcontrol.collect or plant=, received neither")
    model = TrueModel(name, params, saturate=saturate)
    model.fit_time = time.perf_counter() - t0
    return model
