"""The control task and its presets, where the controllers find them.

:class:`~idcontrol.task.Task` lives in the bottom layer (:mod:`idcontrol.task`) and each
preset lives with its plant (:mod:`idcontrol.envs.cart`, :mod:`idcontrol.envs.pendulum`);
:data:`TASKS` is the plant registry's table of presets (every registered plant's, kept
up to date by :func:`~idcontrol.envs.registry.register_plant`).
"""

from __future__ import annotations

from ..envs.cart import cart_task
from ..envs.pendulum import pendulum_hard_task, pendulum_task
from ..envs.registry import TASKS
from ..task import Task

__all__ = ["Task", "cart_task", "pendulum_task", "pendulum_hard_task", "TASKS"]
