"""The oracle: the plant's own dynamics as a Model.

Every cost ratio in idcontrol is measured against a controller built on this model.
It finds the plant and its parameters in a Trajectory's metadata (:func:`collect`
records them) or takes ``plant=`` (a name, an idcontrol env, or a params dataclass).
It is generic over the plant registry (:mod:`idcontrol.envs.registry`): any registered
plant class's static ``_dynamics`` (numpy) and ``_casadi_dynamics`` (CasADi) are its
true model, with the parameters its ``limit_fields`` names moved out of the way for
the smooth dynamics.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from ..data import as_trajectories
from ..envs.observe import output_names_of
from ..envs.registry import PLANTS, spec_of_params
from ..errors import DataError, IncompatibleError, check_bool
from .base import Model, options_check, options_from


class TrueModel(Model):
    """The noise-free, smooth dynamics of a registered plant.

    The plant's limits (its ``limit_fields``: force clip, speed limit, walls) are left
    out by default (``saturate=False``): a controller with the task's bounds keeps away
    from them, and they would make the NMPC problem non-smooth.

    Parameters
    ----------
    plant : str
        A registered plant name.
    params : dataclass instance
        The plant's parameters (its ``params_class``).
    saturate : bool
        Keep the limits.
    """

    name = "true"

    def __init__(self, plant: str, params, *, saturate: bool = False):
        env_cls = PLANTS[plant]
        super().__init__(dt=params.dt, n_x=len(env_cls.state_names), n_u=len(env_cls.input_names),
                         state_names=env_cls.state_names, input_names=env_cls.input_names)
        self.plant, self.params, self.saturate = plant, params, saturate
        self.env_class = env_cls
        self._smooth_params = params if saturate else _unbounded(params, getattr(env_cls, "limit_fields", ()))
        if getattr(env_cls, "linear_without_limits", False) and not saturate:
            self.is_linear = True

    def _predict(self, x, u):
        # Smooth dynamics (saturate=False): the same equations with every limit moved out of the way.
        return self.env_class._dynamics(x, u, self._smooth_params)[0]

    def _casadi_expr(self, x, u):
        fn = getattr(self.env_class, "_casadi_dynamics", None)
        if fn is None:
            raise IncompatibleError(f"identify('true'): plant {self.plant!r}: expected a CasADi form of its dynamics "
                                    "(a static _casadi_dynamics(x, u, params, saturate)) for this use (NMPC, "
                                    "linearize), received a plant class without one")
        return fn(x, u, self.params, self.saturate)

    def equations(self) -> str:
        fields = ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}"
                           for k, v in dataclasses.asdict(self.params).items())
        return f"true {self.plant} dynamics ({fields})"


def _unbounded(params, limit_fields):
    changes = {name: np.inf for name in limit_fields if hasattr(params, name)}
    if not changes:
        return params
    # dataclass validation rejects inf for some fields, so bypass __post_init__.
    new = object.__new__(type(params))
    for f in dataclasses.fields(params):
        object.__setattr__(new, f.name, changes.get(f.name, getattr(params, f.name)))
    return new


@dataclass(frozen=True)
class TrueOptions:
    """Options of ``identify("true")``.

    Attributes
    ----------
    plant : str, env or params dataclass, optional
        Overrides the data's metadata: a registered plant name (default parameters),
        an idcontrol env, or a plant's params dataclass (``CartParams``, ...).
    saturate : bool
        Keep the plant's limits in the model (default False: the smooth dynamics).
    plant_params : dict
        Parameters set to these values (names of the plant's params dataclass):
        ``{"mass": 1.3}``.  With :attr:`param_scale`, a *ruler*: the true model with
        deliberately wrong parameters, whose cost ratio says what a known parameter
        error costs in closed loop.
    param_scale : dict
        Parameters multiplied by these factors: ``{"mass": 1.3}`` is the cart's mass
        30 % too high, whatever the plant's own mass (applied after ``plant_params``).
    """

    where: ClassVar[str] = "identify('true')"

    plant: Any = None
    saturate: bool = False
    plant_params: dict = dataclasses.field(default_factory=dict)
    param_scale: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        check_bool(self.where, "saturate", self.saturate, error=DataError)
        for name in ("plant_params", "param_scale"):
            table = getattr(self, name)
            if not isinstance(table, dict):
                raise DataError(f"{self.where}: {name}: expected a table parameter -> number, received {table!r}")
            for key, value in table.items():
                if not isinstance(key, str) or isinstance(value, bool) or not isinstance(value, (int, float)) \
                        or not np.isfinite(value) or (name == "param_scale" and value <= 0):
                    raise DataError(f"{self.where}: {name}: expected parameter name -> finite number"
                                    f"{' > 0' if name == 'param_scale' else ''}, received {key!r}: {value!r}")


def wrong_params(params, plant_params: dict, param_scale: dict, where: str = "identify('true')"):
    """``params`` with some fields set (``plant_params``) and then scaled (``param_scale``), validated.

    Raises
    ------
    DataError
        A name that is not a field of the params dataclass (listing the valid ones), or
        a value the dataclass refuses.
    """
    if not plant_params and not param_scale:
        return params
    fields = [f.name for f in dataclasses.fields(params)]
    for name in (*plant_params, *param_scale):
        if name not in fields:
            raise DataError(f"{where}: expected a parameter of {type(params).__name__} ({', '.join(fields)}), "
                            f"received {name!r}")
    changes = dict(plant_params)
    for name, factor in param_scale.items():
        changes[name] = changes.get(name, getattr(params, name)) * factor
    try:
        return dataclasses.replace(params, **changes)
    except (ValueError, TypeError) as exc:
        raise DataError(f"{where}: the changed parameters are not valid: {exc}") from None


def fit_true(data=None, **options) -> TrueModel:
    """The oracle model for the plant behind ``data`` (or ``plant=``).

    Parameters
    ----------
    data : Trajectory or list, optional
        Its ``metadata["plant"]`` and ``["params"]`` name the plant.
    **options
        The fields of :class:`TrueOptions` (``plant``, ``saturate``).

    Returns
    -------
    TrueModel
        Its output map selects what the plant measured: ``metadata["outputs"]`` of the
        data (a plant made with ``observe=``), or the outputs of ``plant=`` given as an
        observed env; else the whole state.
    """
    opts = options_from(TrueOptions, options)
    plant = opts.plant
    t0 = time.perf_counter()
    name, params = None, None
    if plant is not None:
        if isinstance(plant, str):
            if plant not in PLANTS:
                raise DataError(f"identify('true'): plant: expected one of {sorted(PLANTS)}, received {plant!r}")
            name, params = plant, PLANTS[plant]().params
        elif spec_of_params(plant) is not None:
            name, params = spec_of_params(plant).name, plant
        elif getattr(getattr(plant, "unwrapped", plant), "plant_name", None) in PLANTS:
            env = plant.unwrapped
            name, params = env.plant_name, env.params
        else:
            raise DataError(f"identify('true'): plant: expected a registered plant name ({', '.join(sorted(PLANTS))}), "
                            f"an idcontrol env or its params, received {type(plant).__name__}")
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
    params = wrong_params(params, opts.plant_params, opts.param_scale)
    model = TrueModel(name, params, saturate=opts.saturate)
    # the oracle measures what the plant or the data measured: the same-measurement oracle
    outputs = output_names_of(plant) if plant is not None and not isinstance(plant, str) and \
        hasattr(plant, "observation_space") else None
    if outputs is None and plant is None and data is not None:
        outputs = as_trajectories(data)[0].metadata.get("outputs")
    if outputs is not None and set(outputs) <= set(model.state_names):
        model.set_output_map(np.eye(model.n_x)[[model.state_names.index(n) for n in outputs]], outputs)
    model.fit_time = time.perf_counter() - t0
    return model


fit_true.check_options = options_check(TrueOptions)   # its options checked without data


# the oracle reads only the data's metadata, so output-only data is as good as any
fit_true.reads_outputs = True
