"""The configuration of a benchmark grid: :class:`BenchmarkConfig`, validated strictly, and the built-in grids."""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from typing import Any

import tomli_w

from ..control import CONTROLLERS, TASKS, check_controller_options
from ..envs import PLANTS
from ..envs.registry import TASK_PLANTS
from ..errors import ConfigError, IdcontrolError, check_name
from ..estimation import check_estimator_options
from ..models import IDENTIFIERS, check_identifier_options
from ..signals import SIGNALS, make_signal

__all__ = ["BenchmarkConfig", "default_config"]

#: Experiment fields a condition, a plant's options or an axis may set
EXPERIMENT_OVERRIDES = ("task", "task_options", "signal", "signal_options", "n_train", "n_episodes", "train_noise",
                        "identifier_options", "controller_options", "n_steps", "x0", "noise", "mismatch",
                        "estimator", "estimator_options")
#: options given per name (signal / identifier / controller name -> options)
PER_NAME_OPTIONS = {"signal_options": "signal", "identifier_options": "identifier",
                    "controller_options": "controller"}
#: what a row may be matched on by ``exclude``
MATCH_FIELDS = ("plant", "task", "signal", "identifier", "controller", "condition", "seed", "n_train",
                "train_noise", "noise", "n_steps")


@dataclass(frozen=True)
class BenchmarkConfig:
    """A benchmark grid (loadable from TOML with ``idcontrol.config.load_config``).

    Every combination of ``plants`` x ``signals`` x ``identifiers`` x ``controllers``
    x ``conditions`` x seeds (x the optional axes) is a cell, except the combinations
    ``experiment.check_compatible`` refuses (recorded as skipped, with the reason) and
    those matching an ``exclude`` entry.

    Attributes
    ----------
    name : str
        Title of the report.
    plants : tuple of str
        Plant names (``ic.envs.PLANTS``).
    signals : tuple of str
        Excitation signal names (``ic.signals.SIGNALS``); on the pendulum the signal
        is the dither of a closed-loop excitation.
    identifiers : tuple of str
        Identification methods (``ic.models.IDENTIFIERS``).  ``"true"`` here adds the
        oracle rows to the leaderboard (they are computed anyway).
    controllers : tuple of str
        Controllers (``ic.control.CONTROLLERS``).
    tasks : tuple of str
        Optional axis of task presets (``ic.control.TASKS``), each run on the plant it
        belongs to (which must be in ``plants``): ``("cart_tracking",
        "pendulum_tracking", "pendulum_hard")``.  A plant without a task here gets its
        ``plant_options`` task or its default one.
    rulers : dict
        Plant -> list of parameter factors, ``{"cart": [{"mass": 0.7}, {"mass": 1.3}]}``:
        each is a *ruler*, the true model with those parameters multiplied (identifier
        ``"true"`` with ``identifier_options = {"param_scale": ...}``, shown as
        ``true (mass ×1.3)``), run like an identified model in every condition and with
        every controller, so the report shows what a known parameter error costs.
    check_horizon : bool
        Run each oracle of the first seed (noise-free, nominal plant; not LQR, whose
        horizon is infinite) again with its horizon doubled (role ``"horizon_check"``): the report states how much the
        oracle's cost changes, i.e. how close to optimal the verdict's yardstick is.
    seeds : int or tuple of int
        A count (seeds 0 .. n-1) or the seeds themselves.
    conditions : tuple of dict
        Named sets of Experiment overrides, each with a ``name``:
        ``{"name": "low-data", "n_train": 100}``; a ``mismatch`` may be given per plant,
        ``{"cart": {"mass": 1.15}, "pendulum": {"masspole": 0.13}}``.  Settable: task, task_options, signal,
        signal_options, n_train, n_episodes, train_noise, identifier_options,
        controller_options, n_steps, x0, noise, mismatch.
    n_train, train_noise, noise : tuple
        Optional axes (empty: not an axis): training samples, measurement noise on the
        training data and in closed loop (fractions of each state's scale).  A
        condition that sets the same field wins over the axis.
    mismatch : tuple of dict
        Optional axis of plant parameter changes in closed loop, ``({}, {"masspole": 0.13})``.
    plant_options : dict
        Plant name -> Experiment overrides for that plant (task preset, n_steps, x0,
        n_train, ...); the task defaults to the plant's ``PlantSpec.default_task``
        (:func:`~idcontrol.envs.default_task`: "cart" for the cart, "pendulum_hard" for
        the pendulum).
    signal_options, identifier_options, controller_options : dict
        Name -> options, for every cell using that name.  In ``plant_options`` and in
        a condition these keys also map a name to options, merged over these.
    exclude : tuple of dict
        Cells matching every item of one entry are left out; an item's value may be a
        list (any of): ``{"controller": "nmpc", "condition": ["noisy", "low-data"]}``.
        Matchable: plant, task, signal, identifier, controller, condition, seed,
        n_train, train_noise, noise, n_steps.
    evaluate : bool
        Compute open-loop scores on validation data for every identified model.
    save_trajectories : bool
        Keep each cell's closed-loop trajectory (``trajectories/<key>.npz``), used by
        the report's trajectory figures.
    retry_failed : bool
        Compute cells again whose stored row is a failure (default: a failure is a
        result, kept).
    """

    name: str = "idcontrol benchmark"
    plants: tuple[str, ...] = ("cart", "pendulum")
    signals: tuple[str, ...] = ("prbs",)
    identifiers: tuple[str, ...] = ("sindyc", "dmdc", "edmdc", "mlp", "residual")
    controllers: tuple[str, ...] = ("lqr", "mpc", "nmpc", "koopman_mpc")
    tasks: tuple[str, ...] = ()
    rulers: dict = field(default_factory=dict)
    check_horizon: bool = False
    seeds: int | tuple[int, ...] = 5
    conditions: tuple[dict, ...] = ({"name": "nominal"},)
    n_train: tuple[int, ...] = ()
    train_noise: tuple[float, ...] = ()
    noise: tuple[float, ...] = ()
    mismatch: tuple[dict, ...] = ()
    plant_options: dict = field(default_factory=dict)
    signal_options: dict = field(default_factory=dict)
    identifier_options: dict = field(default_factory=dict)
    controller_options: dict = field(default_factory=dict)
    exclude: tuple[dict, ...] = ()
    evaluate: bool = True
    save_trajectories: bool = True
    retry_failed: bool = False

    def __post_init__(self):
        for fname in ("plants", "signals", "identifiers", "controllers", "tasks", "conditions", "n_train",
                      "train_noise", "noise", "mismatch", "exclude"):
            value = getattr(self, fname)
            if isinstance(value, (str, dict)) or not isinstance(value, (list, tuple)):
                raise ConfigError(f"BenchmarkConfig.{fname}: expected a list, received {value!r}")
            object.__setattr__(self, fname, tuple(value))
        for fname, kind, valid in (("plants", "plant", PLANTS), ("signals", "signal", SIGNALS),
                                   ("identifiers", "identifier", IDENTIFIERS),
                                   ("controllers", "controller", CONTROLLERS)):
            values = getattr(self, fname)
            if not values:
                raise ConfigError(f"BenchmarkConfig.{fname}: expected at least one {kind}, received an empty list")
            for v in values:
                _config_name(f"BenchmarkConfig.{fname}", kind, v, valid)
            _no_duplicates(f"BenchmarkConfig.{fname}", values)
        for task in self.tasks:
            _config_name("BenchmarkConfig.tasks", "task", task, TASKS)
            if TASK_PLANTS.get(task) not in self.plants:
                raise ConfigError(f"BenchmarkConfig.tasks: task {task!r} runs on plant {TASK_PLANTS.get(task)!r}: "
                                  f"expected that plant in BenchmarkConfig.plants, received {list(self.plants)}")
        _no_duplicates("BenchmarkConfig.tasks", self.tasks)
        _check_rulers(self.rulers, self.plants)
        seeds = self.seeds
        if isinstance(seeds, bool) or not isinstance(seeds, (int, list, tuple)):
            raise ConfigError(f"BenchmarkConfig.seeds: expected a count >= 1 or a list of ints, received {seeds!r}")
        if isinstance(seeds, int):
            if seeds < 1:
                raise ConfigError(f"BenchmarkConfig.seeds: expected a count >= 1, received {seeds!r}")
        else:
            if not seeds or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds):
                raise ConfigError(f"BenchmarkConfig.seeds: expected a non-empty list of ints >= 0, received {seeds!r}")
            _no_duplicates("BenchmarkConfig.seeds", seeds)
            object.__setattr__(self, "seeds", tuple(seeds))
        # conditions
        if not self.conditions:
            raise ConfigError("BenchmarkConfig.conditions: expected at least one condition (e.g. {name = 'nominal'})")
        names = []
        for i, cond in enumerate(self.conditions):
            where = f"BenchmarkConfig.conditions[{i}]"
            if not isinstance(cond, dict):
                raise ConfigError(f"{where}: expected a table with a name, received {cond!r}")
            if not isinstance(cond.get("name"), str) or not cond["name"]:
                raise ConfigError(f"{where}: expected a 'name' (non-empty str), received {cond.get('name')!r}")
            _check_overrides(where, {k: v for k, v in cond.items() if k != "name"})
            names.append(cond["name"])
        _no_duplicates("BenchmarkConfig.conditions (names)", names)
        # axes
        for fname in ("n_train", "train_noise", "noise"):
            for v in getattr(self, fname):
                _check_field_value(f"BenchmarkConfig.{fname}", fname, v)
            _no_duplicates(f"BenchmarkConfig.{fname}", getattr(self, fname))
        for v in self.mismatch:
            _check_field_value("BenchmarkConfig.mismatch", "mismatch", v)
        # per-plant and per-name options
        if not isinstance(self.plant_options, dict):
            raise ConfigError(f"BenchmarkConfig.plant_options: expected a table plant -> options, "
                              f"received {self.plant_options!r}")
        for plant, opts in self.plant_options.items():
            _config_name("BenchmarkConfig.plant_options", "plant", plant, PLANTS)
            _check_overrides(f"BenchmarkConfig.plant_options.{plant}", opts)
        for fname, kind in PER_NAME_OPTIONS.items():
            _check_per_name(f"BenchmarkConfig.{fname}", kind, getattr(self, fname))
        for i, ex in enumerate(self.exclude):
            where = f"BenchmarkConfig.exclude[{i}]"
            if not isinstance(ex, dict) or not ex:
                raise ConfigError(f"{where}: expected a non-empty table of field = value(s), received {ex!r}")
            unknown = sorted(set(ex) - set(MATCH_FIELDS))
            if unknown:
                raise ConfigError(f"{where}: unknown key {unknown[0]!r}; valid keys: {', '.join(MATCH_FIELDS)}")
        for fname in ("evaluate", "save_trajectories", "retry_failed", "check_horizon"):
            if not isinstance(getattr(self, fname), bool):
                raise ConfigError(f"BenchmarkConfig.{fname}: expected true or false, received {getattr(self, fname)!r}")
        if not isinstance(self.name, str):
            raise ConfigError(f"BenchmarkConfig.name: expected a str, received {self.name!r}")

    @property
    def seed_list(self) -> tuple[int, ...]:
        """The seeds as a tuple."""
        return tuple(range(self.seeds)) if isinstance(self.seeds, int) else tuple(self.seeds)

    def smoke(self) -> "BenchmarkConfig":
        """A reduced copy for a quick check: at most 2 seeds, 2 signals and 2 values per optional axis.

        Idempotent: ``c.smoke().smoke() == c.smoke()``.
        """
        seeds = self.seed_list[:2]
        return dataclasses.replace(
            self, seeds=seeds if not isinstance(self.seeds, int) else len(seeds), signals=self.signals[:2],
            n_train=self.n_train[:2], train_noise=self.train_noise[:2], noise=self.noise[:2],
            mismatch=self.mismatch[:2])

    def tasks_of(self, plant: str) -> tuple[str, ...]:
        """The task presets the grid runs on ``plant`` (empty: its plant_options task or its default)."""
        return tuple(t for t in self.tasks if TASK_PLANTS.get(t) == plant)

    def to_toml(self) -> str:
        """This configuration as TOML text that ``load_config`` reads back to an equal config."""
        doc = {f.name: _without_none(getattr(self, f.name)) for f in dataclasses.fields(self)}
        return "# idcontrol benchmark configuration (BenchmarkConfig); every key is optional\n" + tomli_w.dumps(doc)


def _without_none(value):
    """TOML has no null: a None inside a table is left out (the field's default applies when read back)."""
    if isinstance(value, dict):
        return {str(k): _without_none(v) for k, v in value.items() if v is not None}
    if isinstance(value, (list, tuple)):
        return [_without_none(v) for v in value]
    return value


def _config_name(where, kind, value, valid):
    try:
        check_name(kind, value, valid)
    except Exception as exc:  # UnknownNameError: re-raised as a configuration error naming the field
        raise ConfigError(f"{where}: {exc}") from None


def _no_duplicates(where, values):
    seen = set()
    for v in values:
        k = json.dumps(v, sort_keys=True, default=str)
        if k in seen:
            raise ConfigError(f"{where}: {v!r} appears twice")
        seen.add(k)


def _check_field_value(where, name, value):
    if name in ("n_train", "n_episodes", "n_steps"):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ConfigError(f"{where}: {name}: expected an int >= 1, received {value!r}")
    elif name in ("train_noise", "noise"):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
            raise ConfigError(f"{where}: {name}: expected a number >= 0, received {value!r}")
    elif name == "mismatch":
        def numbers(table):
            return isinstance(table, dict) and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                   for v in table.values())
        per_plant = isinstance(value, dict) and value and all(isinstance(v, dict) for v in value.values())
        if per_plant:
            for plant, table in value.items():
                _config_name(f"{where}: mismatch", "plant", plant, PLANTS)
                if not numbers(table):
                    raise ConfigError(f"{where}: mismatch.{plant}: expected a table of plant parameter = number, "
                                      f"received {table!r}")
        elif not numbers(value):
            raise ConfigError(f"{where}: mismatch: expected a table of plant parameter = number (or plant -> "
                              f"such a table), received {value!r}")
    elif name == "x0":
        if value is not None and (not isinstance(value, (list, tuple)) or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
            raise ConfigError(f"{where}: x0: expected a list of numbers, received {value!r}")
    elif name == "task_options":
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: task_options: expected a table of the task preset's options, "
                              f"received {value!r}")
    elif name in ("task", "signal"):
        if not isinstance(value, str):
            raise ConfigError(f"{where}: {name}: expected a str, received {value!r}")


def _check_overrides(where, overrides):
    if not isinstance(overrides, dict):
        raise ConfigError(f"{where}: expected a table of Experiment fields, received {overrides!r}")
    unknown = sorted(set(overrides) - set(EXPERIMENT_OVERRIDES))
    if unknown:
        raise ConfigError(f"{where}: unknown key {unknown[0]!r}; valid keys: {', '.join(EXPERIMENT_OVERRIDES)}")
    for k, v in overrides.items():
        if k in PER_NAME_OPTIONS:
            _check_per_name(f"{where}.{k}", PER_NAME_OPTIONS[k], v)
        else:
            _check_field_value(where, k, v)
    if "task" in overrides:
        _config_name(f"{where}.task", "task", overrides["task"], TASKS)
    if "signal" in overrides:
        _config_name(f"{where}.signal", "signal", overrides["signal"], SIGNALS)


def _check_rulers(rulers, plants) -> None:
    where = "BenchmarkConfig.rulers"
    if not isinstance(rulers, dict):
        raise ConfigError(f"{where}: expected a table plant -> list of {{parameter = factor}}, received {rulers!r}")
    for plant, entries in rulers.items():
        _config_name(where, "plant", plant, PLANTS)
        if plant not in plants:
            raise ConfigError(f"{where}: expected plants among {list(plants)}, received {plant!r}")
        if not isinstance(entries, (list, tuple)) or not entries:
            raise ConfigError(f"{where}.{plant}: expected a non-empty list of {{parameter = factor}}, "
                              f"received {entries!r}")
        params_class = getattr(PLANTS[plant], "params_class", None)
        names = [f.name for f in dataclasses.fields(params_class)] if params_class is not None else None
        for entry in entries:
            if not isinstance(entry, dict) or not entry:
                raise ConfigError(f"{where}.{plant}: expected a table parameter = factor, received {entry!r}")
            for name, factor in entry.items():
                if names is not None and name not in names:
                    raise ConfigError(f"{where}.{plant}: expected a parameter of {params_class.__name__} "
                                      f"({', '.join(names)}), received {name!r}")
                if isinstance(factor, bool) or not isinstance(factor, (int, float)) or not math.isfinite(factor) \
                        or factor <= 0:
                    raise ConfigError(f"{where}.{plant}.{name}: expected a factor > 0, received {factor!r}")
        _no_duplicates(f"{where}.{plant}", entries)


def _check_per_name(where, kind, value):
    valid = {"signal": SIGNALS, "identifier": IDENTIFIERS, "controller": CONTROLLERS}[kind]
    if not isinstance(value, dict):
        raise ConfigError(f"{where}: expected a table {kind} name -> options, received {value!r}")
    for name, opts in value.items():
        _config_name(where, kind, name, valid)
        if not isinstance(opts, dict):
            raise ConfigError(f"{where}.{name}: expected a table of options, received {opts!r}")
        check_named_options(f"{where}.{name}", kind, name, opts)


#: kind -> check of the options of the one of that name, without running anything
_OPTION_CHECKS = {
    "signal": lambda name, options: make_signal(name, **options),
    "identifier": check_identifier_options,
    "controller": check_controller_options,
    "estimator": check_estimator_options,
    "task": lambda name, options: TASKS[name](**options),
}


def check_named_options(where: str, kind: str, name: str, options: dict) -> None:
    """Check the options of the signal, identifier, controller, estimator or task preset ``name`` as their
    owner does, before any cell runs: a bad one is a :class:`ConfigError` naming ``where`` (the key path in
    the configuration), the bad option and the valid ones."""
    try:
        _OPTION_CHECKS[kind](name, options)
    except (IdcontrolError, TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: {exc}") from None


def default_config(smoke: bool = False) -> BenchmarkConfig:
    """The default benchmark (``scenarios/benchmark_default.toml``) or the smoke grid (``benchmark_smoke.toml``).

    The default grid (second edition): the tasks ``cart_tracking``,
    ``pendulum_tracking`` and ``pendulum_hard``; SINDYc, DMDc and EDMDc and the rulers
    (the true model with the cart mass x0.7 and x1.3); MPC and NMPC (not on the linear
    cart); six conditions (nominal 500 samples, 100 samples, 2 % measurement noise on
    the training data, the same with the noise-robust fits and a Kalman filter, a changed
    plant in closed loop, the same with an input-disturbance Kalman filter and offset-free
    MPC); 5 seeds; horizon checks: 415 cells, 75 oracles and 8 horizon
    checks.  Left out to fit the time budget: MLP and
    residual models, LQR and Koopman MPC, the Schroeder signal (all still available in
    a configuration), NMPC and the rulers where only the training data changes, and
    offset-free control on the hard pendulum (no offset to remove at the upright point),
    on the rulers and with NMPC.
    The smoke grid: 40 runs and 2 horizon checks.
    """
    if smoke:
        return BenchmarkConfig(
            name="idcontrol benchmark (smoke)",
            plants=("cart", "pendulum"),
            tasks=("cart_tracking", "pendulum_hard"),
            check_horizon=True,
            signals=("prbs",),
            identifiers=("dmdc", "sindyc"),
            controllers=("lqr", "mpc"),
            seeds=2,
            conditions=({"name": "nominal"}, {"name": "low-data", "n_train": 60}),
            plant_options={"cart": {"n_steps": 150}, "pendulum": {"n_steps": 100}},
            evaluate=True,
        )
    return BenchmarkConfig(**_DEFAULT_GRID)


#: the default grid (kept equal to scenarios/benchmark_default.toml by a test; the comments there say why)
_DEFAULT_GRID: dict[str, Any] = dict(
    name="idcontrol benchmark",
    plants=("cart", "pendulum", "pendulum_swingup"),
    tasks=("cart_tracking", "pendulum_tracking", "pendulum_hard", "pendulum_swingup"),
    signals=("prbs",),
    identifiers=("sindyc", "dmdc", "edmdc"),
    controllers=("mpc", "nmpc"),
    rulers={"cart": [{"mass": 0.7}, {"mass": 1.3}], "pendulum": [{"masscart": 0.7}, {"masscart": 1.3}]},
    check_horizon=True,
    seeds=5,
    conditions=({"name": "nominal"}, {"name": "low-data", "n_train": 100}, {"name": "noisy", "train_noise": 0.02},
                {"name": "noisy + robust", "train_noise": 0.02, "estimator": "kf",
                 "identifier_options": {"dmdc": {"method": "tls"}, "sindyc": {"differentiation": "smoothed"}}},
                {"name": "mismatch", "mismatch": {"cart": {"mass": 1.15}, "pendulum": {"masspole": 0.13}}},
                {"name": "mismatch + offset-free", "mismatch": {"cart": {"mass": 1.15}, "pendulum": {"masspole": 0.13}},
                 "estimator": "kf", "estimator_options": {"disturbance": "input"},
                 "controller_options": {"mpc": {"offset_free": True}, "nmpc": {"offset_free": True}}}),
    plant_options={"cart": {"n_steps": 200}, "pendulum": {"n_steps": 200},
                   "pendulum_swingup": {
                       "signal": "energy_pumping", "n_train": 1000, "n_steps": 350,
                       "identifier_options": {"sindyc": {"library": "circle", "degree": 2, "denominator": "circle",
                                                         "discrete": True}},
                       "controller_options": {"nmpc": {"solver": "rti", "stage_steps": 2, "horizon": 60,
                                                       "max_iter": 1000}}}},
    exclude=({"task": "cart_tracking", "controller": "nmpc"},
             {"identifier": "true", "condition": ["low-data", "noisy", "noisy + robust"]},
             {"controller": "nmpc", "condition": ["low-data", "noisy", "noisy + robust"]},
             {"task": "pendulum_hard", "condition": "mismatch + offset-free"},
             {"identifier": "true", "condition": "mismatch + offset-free"},
             {"plant": "pendulum_swingup", "controller": "mpc"},
             {"plant": "pendulum_swingup",
              "condition": ["low-data", "noisy", "noisy + robust", "mismatch", "mismatch + offset-free"]}),
)
