"""The plant registry: every plant is one :class:`PlantSpec`, registered with one call.

A plant's file holds the plant class (a :class:`~idcontrol.envs.base.PlantEnv`, whose
``_dynamics`` / ``_casadi_dynamics`` are also the oracle: ``identify("true")`` is
generic over them), its task presets (functions returning an :class:`~idcontrol.task.Task`)
and one ``PlantSpec``; one line ``register_plant(spec)`` (in :mod:`idcontrol.envs` for
the built-in plants, anywhere for a user's own) makes it known to everything that
looks plants up by name:

* :func:`idcontrol.make_env` and ``gymnasium.make(spec.gym_id)``;
* ``identify("true", plant=name)`` and the oracle of every cost ratio;
* the task presets, in ``ic.control.TASKS`` (one namespace for all plants), each with
  its start (``Task.x0``) and its keywords checked (:func:`~idcontrol.task.task_preset`);
* the default task of the plant (:func:`default_task`), the CLI's ``list``;
* the experiment, the benchmark, the speed suite and the stress test, which read the
  plant's facts from its spec and nowhere else: the scale of each state
  (:meth:`PlantSpec.state_scale`), the default options of each excitation signal
  (:meth:`PlantSpec.signal_defaults`) and whether data is recorded under a stabilising
  feedback (``closed_loop_excitation``).

>>> register_plant(PlantSpec("toy", ToyEnv, "mypkg/Toy-v0", "a toy plant",
...                          tasks={"toy": toy_task}))
>>> env = ic.make_env("toy"); task = ic.control.TASKS["toy"]()
>>> unregister_plant("toy")

The tables below (``PLANTS``, ``PLANT_DESCRIPTIONS``, ``GYM_IDS``, ``TASKS``,
``PLANT_SPECS``) are views kept in step with the registrations: code that imported
one of them sees plants registered later.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import gymnasium as gym
import numpy as np

from ..errors import ConfigError, UnknownNameError, check_name
from ..task import Task, task_preset

__all__ = ["PlantSpec", "register_plant", "unregister_plant", "plant_spec", "default_task", "task_plant", "PLANTS",
           "PLANT_DESCRIPTIONS", "GYM_IDS", "TASKS", "PLANT_SPECS"]


@dataclass(frozen=True)
class PlantSpec:
    """Everything idcontrol needs to know about one plant.

    Attributes
    ----------
    name : str
        Registry name (``make_env(name)``); must equal the class's ``plant_name``,
        which :func:`~idcontrol.data.collect` records in the data's metadata.
    env_class : type
        A :class:`~idcontrol.envs.base.PlantEnv` subclass, constructed as
        ``env_class(**options)``.  Its static ``_dynamics(x, u, params)`` (numpy) and
        ``_casadi_dynamics(x, u, params, saturate)`` (CasADi) are the true model.
    gym_id : str
        The Gymnasium id, ``"namespace/Name-v0"``.
    description : str
        One line for ``idcontrol list`` and the docs.
    tasks : mapping of str to callable
        Task presets: name -> function returning a :class:`~idcontrol.task.Task`
        (keyword options allowed), with its start ``x0``.  The names share one namespace
        across plants.  A function not marked with :func:`~idcontrol.task.task_preset`
        is marked here, so an unknown keyword raises
        :class:`~idcontrol.errors.OptionError`.
    default_task : str, optional
        The preset a benchmark or scenario uses for this plant unless told otherwise;
        default: the first of ``tasks``.
    state_scales : tuple of float, optional
        One scale per state (the half-range a task allows): what one unit of relative
        measurement noise means for this plant (``Experiment.noise``,
        ``Experiment.train_noise``).  Default: ones.
    signal_options : mapping of str to dict
        Default options of the excitation signals for this plant (signal name ->
        options), e.g. ``{"prbs": {"amplitude": 10.0}}``; an experiment's own
        ``signal_options`` are merged over them.
    closed_loop_excitation : bool
        True for an open-loop unstable plant: an experiment collects its data under a
        stabilising feedback with the signal as dither (``signals.closed_loop_excitation``).
    """

    name: str
    env_class: type
    gym_id: str
    description: str
    tasks: Mapping[str, Callable[..., Task]] = field(default_factory=dict)
    default_task: str | None = None
    state_scales: tuple | None = None
    signal_options: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    closed_loop_excitation: bool = False

    def __post_init__(self):
        where = "PlantSpec"
        if not isinstance(self.name, str) or not self.name.isidentifier():
            raise ConfigError(f"{where}.name: expected an identifier-like str, received {self.name!r}")
        if not (isinstance(self.env_class, type) and issubclass(self.env_class, gym.Env)):
            raise ConfigError(f"{where}({self.name!r}).env_class: expected a gymnasium.Env subclass, "
                              f"received {self.env_class!r}")
        plant_name = getattr(self.env_class, "plant_name", self.name)
        if plant_name != self.name:
            raise ConfigError(f"{where}({self.name!r}).env_class: expected plant_name == {self.name!r} (the data's "
                              f"metadata names the plant by it), received {plant_name!r}")
        if not isinstance(self.gym_id, str) or "/" not in self.gym_id or "-v" not in self.gym_id:
            raise ConfigError(f"{where}({self.name!r}).gym_id: expected 'namespace/Name-vN', received {self.gym_id!r}")
        if not isinstance(self.description, str):
            raise ConfigError(f"{where}({self.name!r}).description: expected a str, received "
                              f"{type(self.description).__name__}")
        for task_name, factory in self.tasks.items():
            if not isinstance(task_name, str) or not callable(factory):
                raise ConfigError(f"{where}({self.name!r}).tasks: expected name -> function returning a Task, "
                                  f"received {task_name!r} -> {factory!r}")
        object.__setattr__(self, "tasks", MappingProxyType({k: task_preset(f) for k, f in self.tasks.items()}))
        if self.default_task is not None and self.default_task not in self.tasks:
            raise ConfigError(f"{where}({self.name!r}).default_task: expected one of {sorted(self.tasks)}, "
                              f"received {self.default_task!r}")
        object.__setattr__(self, "signal_options", MappingProxyType({k: dict(v) for k, v
                                                                     in self.signal_options.items()}))
        if self.state_scales is not None:
            scales = np.asarray(self.state_scales, dtype=float)
            if scales.ndim != 1 or not np.all(np.isfinite(scales) & (scales > 0)):
                raise ConfigError(f"{where}({self.name!r}).state_scales: expected one finite scale > 0 per state, "
                                  f"received {self.state_scales!r}")
            object.__setattr__(self, "state_scales", tuple(float(s) for s in scales))
        if not isinstance(self.closed_loop_excitation, bool):
            raise ConfigError(f"{where}({self.name!r}).closed_loop_excitation: expected True or False, received "
                              f"{self.closed_loop_excitation!r}")

    @property
    def task_names(self) -> tuple[str, ...]:
        """The names of the plant's task presets, in declaration order."""
        return tuple(self.tasks)

    @property
    def default_task_name(self) -> str | None:
        """``default_task``, or the first preset, or None when the plant has none."""
        if self.default_task is not None:
            return self.default_task
        return next(iter(self.tasks), None)

    def state_scale(self, n_x: int) -> np.ndarray:
        """What one unit of relative noise is for each of the plant's ``n_x`` states, shape (n_x,).

        ``state_scales``, or ones when the plant declares none.  Raises
        :class:`~idcontrol.errors.ConfigError` when the declared scales are not ``n_x``.
        """
        if self.state_scales is None:
            return np.ones(n_x)
        if len(self.state_scales) != n_x:
            raise ConfigError(f"PlantSpec({self.name!r}).state_scales: expected {n_x} scales (one per state of the "
                              f"plant), received {len(self.state_scales)}")
        return np.array(self.state_scales)

    def signal_defaults(self, signal: str) -> dict[str, Any]:
        """The plant's default options of excitation signal ``signal`` (empty when it declares none)."""
        return dict(self.signal_options.get(signal, {}))


# The registry's tables: mutated in place, so every module that imported one sees updates.
PLANT_SPECS: dict[str, PlantSpec] = {}
PLANTS: dict[str, type] = {}
PLANT_DESCRIPTIONS: dict[str, str] = {}
GYM_IDS: dict[str, str] = {}
#: task preset name -> function returning the Task (call it: ``TASKS["cart"]()``), all plants
TASKS: dict[str, Callable[..., Task]] = {}
#: task preset name -> the plant it belongs to
TASK_PLANTS: dict[str, str] = {}


def _entry_point(cls: type):
    # An importable class is registered by its path (the Gymnasium convention); a class
    # defined inside a function (a test's toy plant) by the class itself.
    if "<locals>" in cls.__qualname__:
        return cls
    return f"{cls.__module__}:{cls.__qualname__}"


def register_plant(spec: PlantSpec, *, replace: bool = False) -> PlantSpec:
    """Make a plant known to idcontrol (and to Gymnasium under ``spec.gym_id``).

    Parameters
    ----------
    spec : PlantSpec
    replace : bool
        Allow replacing a plant of the same name (its old task presets go with it).

    Raises
    ------
    ConfigError
        The name is taken (and not ``replace``), or a task preset name is already
        another plant's.
    """
    if not isinstance(spec, PlantSpec):
        raise ConfigError(f"register_plant: expected a PlantSpec, received {type(spec).__name__}")
    if spec.name in PLANT_SPECS:
        if not replace:
            raise ConfigError(f"register_plant: plant {spec.name!r} is already registered "
                              f"(pass replace=True to replace it)")
        unregister_plant(spec.name)
    clash = sorted(t for t in spec.tasks if t in TASKS)
    if clash:
        raise ConfigError(f"register_plant({spec.name!r}): task preset name(s) {clash} already belong to plant(s) "
                          f"{sorted({TASK_PLANTS[t] for t in clash})}; task names are shared by all plants")
    taken = [name for name, gid in GYM_IDS.items() if gid == spec.gym_id]
    if taken:
        raise ConfigError(f"register_plant({spec.name!r}): gym_id {spec.gym_id!r} already belongs to plant "
                          f"{taken[0]!r}")
    PLANT_SPECS[spec.name] = spec
    PLANTS[spec.name] = spec.env_class
    PLANT_DESCRIPTIONS[spec.name] = f"{spec.description} ({spec.gym_id})"
    GYM_IDS[spec.name] = spec.gym_id
    for task_name, factory in spec.tasks.items():
        TASKS[task_name] = factory
        TASK_PLANTS[task_name] = spec.name
    if spec.gym_id not in gym.registry:
        gym.register(id=spec.gym_id, entry_point=_entry_point(spec.env_class))
    return spec


def unregister_plant(name: str) -> PlantSpec:
    """Remove a plant, its task presets and its Gymnasium id; returns its spec."""
    check_name("plant", name, PLANT_SPECS)
    spec = PLANT_SPECS.pop(name)
    PLANTS.pop(name)
    PLANT_DESCRIPTIONS.pop(name)
    GYM_IDS.pop(name)
    for task_name in spec.tasks:
        TASKS.pop(task_name, None)
        TASK_PLANTS.pop(task_name, None)
    gym.registry.pop(spec.gym_id, None)
    return spec


def plant_spec(name: str) -> PlantSpec:
    """The :class:`PlantSpec` registered under ``name``."""
    check_name("plant", name, PLANT_SPECS)
    return PLANT_SPECS[name]


def spec_of_params(params) -> PlantSpec | None:
    """The spec of the plant whose ``params_class`` ``params`` is an instance of, or None."""
    for spec in PLANT_SPECS.values():
        cls = getattr(spec.env_class, "params_class", None)
        if cls is not None and type(params) is cls:
            return spec
    return None


def default_task(plant: str) -> str:
    """The task preset a plant gets unless told otherwise (``PlantSpec.default_task``).

    Raises :class:`~idcontrol.errors.UnknownNameError` for an unknown plant and for a
    plant without task presets.
    """
    name = plant_spec(plant).default_task_name
    if name is None:
        raise UnknownNameError(f"plant {plant!r} has no task presets; expected a plant with at least one of "
                               f"PlantSpec.tasks, received none")
    return name


def task_plant(task: str) -> str:
    """The name of the plant task preset ``task`` belongs to.

    Raises :class:`~idcontrol.errors.UnknownNameError` for an unknown preset.
    """
    check_name("task", task, TASK_PLANTS)
    return TASK_PLANTS[task]
