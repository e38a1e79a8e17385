"""The true plants, as Gymnasium environments, :func:`make_env` and the plant registry.

A plant is one file (the :class:`~idcontrol.envs.base.PlantEnv` subclass, its task
presets and a :class:`~idcontrol.envs.registry.PlantSpec`) plus one
:func:`~idcontrol.envs.registry.register_plant` line below.
"""

from __future__ import annotations

import gymnasium as gym

from ..errors import check_name
from . import arm, cart, pendulum, swingup
from .base import PlantEnv
from .cart import CartEnv, CartParams, cart_dynamics, cart_dynamics_casadi
from .linear import LinearEnv, LinearParams
from .observe import Observe, measures_state, output_names_of
from .pendulum import PendulumEnv, PendulumParams, pendulum_dynamics, pendulum_dynamics_casadi
from .registry import (
    GYM_IDS,
    PLANT_DESCRIPTIONS,
    PLANT_SPECS,
    PLANTS,
    TASKS,
    PlantSpec,
    default_task,
    plant_spec,
    register_plant,
    task_plant,
    unregister_plant,
)
from .swingup import RuledTask, SwingUpEnv, SwingUpParams, UprightRule

register_plant(cart.PLANT)
register_plant(pendulum.PLANT)
register_plant(swingup.PLANT)
register_plant(arm.PLANT)


def make_env(name: str, **options) -> gym.Env:
    """Make one of the registered plants.

    Parameters
    ----------
    name : str
        A registered plant: ``"cart"``, ``"pendulum"``, ``"pendulum_swingup"``, ``"arm"`` or one
        added with :func:`register_plant`.
    **options
        The plant's parameters (see :class:`CartParams`, :class:`PendulumParams`,
        :class:`SwingUpParams`) and
        ``process_noise``, ``measurement_noise``, ``noise_seed``, ``render_mode``,
        ``observe``: the names of the states the plant measures, e.g.
        ``observe=("x", "theta")``; the observation is then these outputs only and
        ``measurement_noise`` has one standard deviation per output (see
        :class:`PlantEnv` and, for any gymnasium env, :class:`Observe`).
        An unknown option raises :class:`~idcontrol.errors.OptionError`; an
        ``observe`` name the plant does not have, :class:`~idcontrol.errors.UnknownNameError`.
    """
    check_name("plant", name, PLANTS)
    return PLANTS[name](**options)


__all__ = ["make_env", "Observe", "measures_state", "output_names_of",
           "CartEnv", "CartParams", "PendulumEnv", "PendulumParams", "PlantEnv", "LinearEnv",
           "LinearParams", "PLANTS",
           "PLANT_DESCRIPTIONS", "GYM_IDS", "PLANT_SPECS", "TASKS", "PlantSpec", "register_plant",
           "unregister_plant", "plant_spec", "default_task", "task_plant", "cart_dynamics", "cart_dynamics_casadi",
           "pendulum_dynamics", "pendulum_dynamics_casadi", "SwingUpEnv", "SwingUpParams", "UprightRule", "RuledTask"]
