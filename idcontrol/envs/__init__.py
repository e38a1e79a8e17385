"""The true plants, as Gymnasium environments, and :func:`make_env`."""

from __future__ import annotations

import gymnasium as gym

from ..errors import check_name
from .cart import CartEnv, CartParams, cart_dynamics, cart_dynamics_casadi
from .pendulum import PendulumEnv, PendulumParams, pendulum_dynamics, pendulum_dynamics_casadi

PLANTS = {"cart": CartEnv, "pendulum": PendulumEnv}
PLANT_DESCRIPTIONS = {
    "cart": "frictionless double integrator between walls, dt = 1/30 s (idcontrol/Cart-v0)",
    "pendulum": "inverted pendulum on a cart, continuous force, dt = 0.02 s (idcontrol/InvertedPendulum-v0)",
}
GYM_IDS = {"cart": "idcontrol/Cart-v0", "pendulum": "idcontrol/InvertedPendulum-v0"}


def make_env(name: str, **options) -> gym.Env:
    """Make one of the idcontrol plants.

    Parameters
    ----------
    name : {"cart", "pendulum"}
    **options
        The plant's parameters (see :class:`CartParams`, :class:`PendulumParams`) and
        ``process_noise``, ``measurement_noise``, ``noise_seed``, ``render_mode``.
        An unknown option raises :class:`~idcontrol.errors.OptionError`.
    """
    check_name("plant", name, PLANTS)
    return PLANTS[name](**options)


def _register():
    for name, gym_id in GYM_IDS.items():
        if gym_id not in gym.registry:
            cls = PLANTS[name]
            gym.register(id=gym_id, entry_point=f"{cls.__module__}:{cls.__name__}")


_register()

__all__ = ["make_env", "CartEnv", "CartParams", "PendulumEnv", "PendulumParams", "PLANTS",
           "cart_dynamics", "cart_dynamics_casadi", "pendulum_dynamics", "pendulum_dynamics_casadi"]
