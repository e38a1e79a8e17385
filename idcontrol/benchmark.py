"""Benchmark grids: many experiments, run in parallel, stored one row per cell.

A benchmark is a grid over plant x excitation signal x identification method x
controller x condition x seed (conditions are named sets of
:class:`~idcontrol.experiment.Experiment` overrides: "low-data", "noisy", ...; the
optional axes ``n_train``, ``train_noise``, ``noise`` and ``mismatch`` multiply it
further).  Every cell is one :class:`~idcontrol.experiment.Experiment`; its
``key()`` (a hash of the whole configuration) is the cell's name in the store.

The oracle of a cell -- the same controller kind on the true model, under the same
closed-loop conditions (plant, task, x0, noise, mismatch, n_steps, seed) -- is a cell
of its own (``role="oracle"``), computed once and shared by every cell that needs it;
those cells start when their oracle is stored.

The store is a JSON-lines file (``results.jsonl``): the main process appends one
fsynced line per finished cell, so a killed benchmark loses at most the cells that
were running, and running it again computes only the cells that are not stored (a
grid that grows computes only its new cells).  On load a torn last line is ignored
(and cut off before the next append), and a key stored twice counts once (the last
line wins).  Trajectories go to ``trajectories/<key>.npz`` (atomic), ``run.json``
records the grid, the command, the library versions and the machine.

A row holds the cell's Experiment fields (plant, task, signal, ..., seed), ``key``,
``role`` ("cell" or "oracle"), ``condition``, ``oracle_key``, ``status`` ("ok" or
"failed") and ``error`` (the reason), ``fit_time``, ``wall_time``, ``cpu_time`` (s),
``cost``, ``terminated``, ``oracle_cost``, ``oracle_terminated``, ``cost_ratio``
(``inf`` when the plant terminated early and the oracle's did not; None, with
``oracle_error`` saying why, when the oracle failed or itself terminated: a cost
summed over fewer steps is no yardstick), ``metrics``
(``ClosedLoopMetrics.to_dict()``), ``solve_time`` (mean, p05 ... p95, max of the
per-step ``act`` times, s), ``scores`` (``ModelScores.to_dict()``, open loop on
validation data), ``warnings`` (the cell's first distinct warnings) and
``trajectory``.  Non-finite numbers are stored as the strings "inf", "-inf",
"nan" (strict JSON) and read back as floats by :func:`load_results`.

Example
-------
>>> from idcontrol.benchmark import default_config, run_benchmark
>>> run = run_benchmark(default_config(smoke=True), "results/smoke", workers=2)  # doctest: +SKIP
>>> run.n_computed, run.report.html  # doctest: +SKIP
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import os
import platform
import shlex
import socket
import sys
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ConfigError, IncompatibleError, OptionError, check_name
from .storage import atomic_write_text, append_line

__all__ = ["BenchmarkConfig", "BenchmarkRun", "Cell", "Grid", "ResultStore", "default_config", "expand_grid",
           "run_benchmark", "load_results", "EXECUTORS", "RESULTS_FILE", "RUN_FILE", "TRAJECTORY_DIR"]

#: file names inside a benchmark's output directory
RESULTS_FILE = "results.jsonl"
RUN_FILE = "run.json"
CONFIG_FILE = "config.toml"
TRAJECTORY_DIR = "trajectories"

#: how cells are run: local processes, in this process, or on a Dask cluster
EXECUTORS = ("process", "serial", "dask")

#: Experiment fields a condition, a plant's options or an axis may set
_EXPERIMENT_FIELDS = ("task", "signal", "signal_options", "n_train", "n_episodes", "train_noise",
                      "identifier_options", "controller_options", "n_steps", "x0", "noise", "mismatch")
#: fields that are axes of the grid itself, not overrides
_AXIS_FIELDS = ("plant", "signal", "identifier", "controller", "seed")
#: options given per name (signal / identifier / controller name -> options)
_PER_NAME_OPTIONS = {"signal_options": "signal", "identifier_options": "identifier",
                     "controller_options": "controller"}
#: what a row may be matched on by ``exclude``
_MATCH_FIELDS = ("plant", "task", "signal", "identifier", "controller", "condition", "seed", "n_train",
                 "train_noise", "noise", "n_steps")

#: packages whose versions a run records
VERSIONED_PACKAGES = ("idcontrol", "numpy", "scipy", "casadi", "osqp", "control", "pysindy", "pykoopman",
                      "scikit-learn", "torch", "gymnasium", "matplotlib", "dask", "distributed")

_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS",
                "VECLIB_MAXIMUM_THREADS")


# --- configuration ---------------------------------------------------------------------------------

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
    seeds : int or tuple of int
        A count (seeds 0 .. n-1) or the seeds themselves.
    conditions : tuple of dict
        Named sets of Experiment overrides, each with a ``name``:
        ``{"name": "low-data", "n_train": 100}``.  Settable: task, signal,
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
        n_train, ...); the task defaults to "cart" for the cart and "pendulum_hard"
        (if that preset exists, else "pendulum") for the pendulum.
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
        from .control import CONTROLLERS
        from .envs import PLANTS
        from .models import IDENTIFIERS
        from .signals import SIGNALS
        for fname in ("plants", "signals", "identifiers", "controllers", "conditions", "n_train", "train_noise",
                      "noise", "mismatch", "exclude"):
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
        for fname, kind in (("n_train", "int"), ("train_noise", "number"), ("noise", "number")):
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
        for fname, kind in _PER_NAME_OPTIONS.items():
            _check_per_name(f"BenchmarkConfig.{fname}", kind, getattr(self, fname))
        for i, ex in enumerate(self.exclude):
            where = f"BenchmarkConfig.exclude[{i}]"
            if not isinstance(ex, dict) or not ex:
                raise ConfigError(f"{where}: expected a non-empty table of field = value(s), received {ex!r}")
            unknown = sorted(set(ex) - set(_MATCH_FIELDS))
            if unknown:
                raise ConfigError(f"{where}: unknown key {unknown[0]!r}; valid keys: {', '.join(_MATCH_FIELDS)}")
        for fname in ("evaluate", "save_trajectories", "retry_failed"):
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

    def to_toml(self) -> str:
        """This configuration as TOML text that ``load_config`` reads back to an equal config."""
        lines = [f"# idcontrol benchmark configuration (BenchmarkConfig); every key is optional"]
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            lines.append(f"{f.name} = {_toml_value(value)}")
        return "\n".join(lines) + "\n"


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
        if not isinstance(value, dict) or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in value.values()):
            raise ConfigError(f"{where}: mismatch: expected a table of plant parameter = number, received {value!r}")
    elif name == "x0":
        if value is not None and (not isinstance(value, (list, tuple)) or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
            raise ConfigError(f"{where}: x0: expected a list of numbers, received {value!r}")
    elif name in ("task", "signal"):
        if not isinstance(value, str):
            raise ConfigError(f"{where}: {name}: expected a str, received {value!r}")


def _check_overrides(where, overrides):
    if not isinstance(overrides, dict):
        raise ConfigError(f"{where}: expected a table of Experiment fields, received {overrides!r}")
    unknown = sorted(set(overrides) - set(_EXPERIMENT_FIELDS))
    if unknown:
        raise ConfigError(f"{where}: unknown key {unknown[0]!r}; valid keys: {', '.join(_EXPERIMENT_FIELDS)}")
    for k, v in overrides.items():
        if k in _PER_NAME_OPTIONS:
            _check_per_name(f"{where}.{k}", _PER_NAME_OPTIONS[k], v)
        else:
            _check_field_value(where, k, v)
    if "task" in overrides:
        from .control import TASKS
        _config_name(f"{where}.task", "task", overrides["task"], TASKS)
    if "signal" in overrides:
        from .signals import SIGNALS
        _config_name(f"{where}.signal", "signal", overrides["signal"], SIGNALS)


def _check_per_name(where, kind, value):
    from .control import CONTROLLERS
    from .models import IDENTIFIERS
    from .signals import SIGNALS
    valid = {"signal": SIGNALS, "identifier": IDENTIFIERS, "controller": CONTROLLERS}[kind]
    if not isinstance(value, dict):
        raise ConfigError(f"{where}: expected a table {kind} name -> options, received {value!r}")
    for name, opts in value.items():
        _config_name(where, kind, name, valid)
        if not isinstance(opts, dict):
            raise ConfigError(f"{where}.{name}: expected a table of options, received {opts!r}")


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        items = [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in value.items() if v is not None]
        return "{" + ", ".join(items) + "}"
    raise ConfigError(f"to_toml: cannot write {value!r} ({type(value).__name__}) as TOML")


def _toml_key(key: str) -> str:
    return key if key.replace("_", "").replace("-", "").isalnum() else json.dumps(key)


def default_task(plant: str) -> str:
    """The task preset a plant gets unless ``plant_options`` says otherwise."""
    from .control import TASKS
    if plant == "pendulum":
        return "pendulum_hard" if "pendulum_hard" in TASKS else "pendulum"
    return plant if plant in TASKS else next(iter(TASKS))


def default_config(smoke: bool = False) -> BenchmarkConfig:
    """The default benchmark (``scenarios/benchmark_default.toml``) or the smoke grid (``benchmark_smoke.toml``).

    The default grid: both plants (the pendulum with the hard task preset), every
    identification method, every controller that applies to it, four conditions
    (nominal 500 samples, 250, 100, and 2 % measurement noise on the training data),
    PRBS and (nominal only) Schroeder excitation, 5 seeds: 810 cells and 30 oracles,
    3 min 20 s on 2 cores (6 min on 1).  The smoke grid: 40 runs, about 10 s.
    """
    if smoke:
        return BenchmarkConfig(
            name="idcontrol benchmark (smoke)",
            plants=("cart", "pendulum"),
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
    plants=("cart", "pendulum"),
    signals=("prbs", "schroeder"),
    identifiers=("sindyc", "dmdc", "edmdc", "mlp", "residual"),
    controllers=("lqr", "mpc", "nmpc", "koopman_mpc"),
    seeds=5,
    conditions=({"name": "nominal"}, {"name": "medium-data", "n_train": 250}, {"name": "low-data", "n_train": 100},
                {"name": "noisy", "train_noise": 0.02}),
    identifier_options={"mlp": {"hidden_layer_sizes": [32, 32]}},
    plant_options={"cart": {"n_steps": 200, "signal_options": {"schroeder": {"power": 25.0, "n_harmonics": 10}}},
                   "pendulum": {"n_steps": 200, "signal_options": {"schroeder": {"power": 4.0, "n_harmonics": 10}}}},
    exclude=({"signal": "schroeder", "condition": ["medium-data", "low-data", "noisy"]},
             {"identifier": "mlp", "controller": "nmpc", "condition": ["medium-data", "low-data", "noisy"]},
             {"identifier": "mlp", "controller": "nmpc", "signal": "schroeder"}),
)


# --- the grid --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Cell:
    """One cell of a grid: an experiment, its role and the oracle it is compared with.

    Attributes
    ----------
    key : str
        ``experiment.key()``: the cell's name in the store.
    experiment : Experiment
    role : {"cell", "oracle"}
    condition : str
        Name of the condition the cell belongs to ("" for an oracle shared by several).
    oracle_key : str or None
        Key of the oracle cell (None for an oracle).
    """

    key: str
    experiment: Any
    role: str
    condition: str
    oracle_key: str | None = None


@dataclass(frozen=True)
class Grid:
    """The cells of a benchmark, oracles first, and the combinations left out.

    Attributes
    ----------
    oracles, cells : tuple of Cell
    skipped : tuple of dict
        ``{"plant", "identifier", "controller", "reason"}`` for each combination the
        experiment refuses (one entry per combination, not per seed).
    n_excluded : int
        Cells left out by ``exclude``.
    """

    oracles: tuple
    cells: tuple
    skipped: tuple = ()
    n_excluded: int = 0

    @property
    def all(self) -> tuple:
        return self.oracles + self.cells

    def __len__(self) -> int:
        return len(self.oracles) + len(self.cells)


def _merge_overrides(*layers: dict) -> dict:
    """Later layers win; per-name option tables merge per name."""
    out: dict = {}
    for layer in layers:
        for k, v in (layer or {}).items():
            if k in _PER_NAME_OPTIONS:
                merged = dict(out.get(k, {}))
                for name, opts in v.items():
                    merged[name] = {**merged.get(name, {}), **opts}
                out[k] = merged
            else:
                out[k] = v
    return out


def _normalised(name: str, value):
    """Values in the form Experiment.key() hashes, so 0 and 0.0 name the same cell."""
    if name in ("train_noise", "noise"):
        return float(value)
    if name == "x0":
        return None if value is None else tuple(float(v) for v in value)
    if name == "mismatch":
        return {k: float(v) for k, v in sorted(value.items())}
    return value


def _matches(entry: dict, attrs: dict) -> bool:
    for k, want in entry.items():
        have = attrs.get(k)
        options = want if isinstance(want, (list, tuple)) else [want]
        if not any(have == w for w in options):
            return False
    return True


def expand_grid(config: BenchmarkConfig) -> Grid:
    """The cells of ``config`` (oracles first), with the refused combinations and the exclusions.

    Raises
    ------
    ConfigError
        When an override gives an Experiment a bad value (naming the condition).
    """
    from .experiment import Experiment, check_compatible
    base = {f.name: f.default if f.default is not dataclasses.MISSING else f.default_factory()
            for f in dataclasses.fields(Experiment)}
    axes = [(name, values) for name, values in (("n_train", config.n_train), ("train_noise", config.train_noise),
                                                ("noise", config.noise), ("mismatch", config.mismatch)) if values]
    axis_names = [a for a, _ in axes]
    axis_products = list(itertools.product(*[v for _, v in axes])) or [()]
    global_opts = {k: getattr(config, k) for k in _PER_NAME_OPTIONS}
    oracles: dict[str, Cell] = {}
    cells: dict[str, Cell] = {}
    skipped: dict[tuple, dict] = {}
    n_excluded = 0
    for plant in config.plants:
        plant_layer = dict(config.plant_options.get(plant, {}))
        plant_layer.setdefault("task", default_task(plant))
        for cond in config.conditions:
            cond_name = cond["name"]
            cond_layer = {k: v for k, v in cond.items() if k != "name"}
            for axis_values in axis_products:
                axis_layer = dict(zip(axis_names, axis_values))
                ov = _merge_overrides(global_opts, plant_layer, axis_layer, cond_layer)
                for signal, identifier, controller, seed in itertools.product(
                        config.signals, config.identifiers, config.controllers, config.seed_list):
                    sig = ov.get("signal", signal)
                    try:
                        check_compatible(identifier, controller)
                    except IncompatibleError as exc:
                        skipped.setdefault((plant, identifier, controller),
                                           {"plant": plant, "identifier": identifier, "controller": controller,
                                            "reason": str(exc)})
                        continue
                    fields = {k: _normalised(k, v) for k, v in ov.items() if k not in _PER_NAME_OPTIONS}
                    fields.update(
                        plant=plant, signal=sig, identifier=identifier, controller=controller, seed=seed,
                        signal_options=dict(ov.get("signal_options", {}).get(sig, {})),
                        identifier_options=dict(ov.get("identifier_options", {}).get(identifier, {})),
                        controller_options=dict(ov.get("controller_options", {}).get(controller, {})))
                    attrs = {**base, **fields, "condition": cond_name}
                    if any(_matches(ex, attrs) for ex in config.exclude):
                        n_excluded += 1
                        continue
                    where = f"condition {cond_name!r} ({plant}, {identifier}, {controller})"
                    exp = _experiment(where, fields)
                    oracle = _oracle_of(exp, ov, where)
                    okey = oracle.key()
                    if okey not in oracles:
                        oracles[okey] = Cell(key=okey, experiment=oracle, role="oracle", condition="")
                    if identifier == "true":
                        continue  # the oracle itself: computed once as an oracle, shown as a "true" row
                    key = exp.key()
                    if key not in cells:
                        cells[key] = Cell(key=key, experiment=exp, role="cell", condition=cond_name, oracle_key=okey)
    return Grid(oracles=tuple(oracles.values()), cells=tuple(cells.values()), skipped=tuple(skipped.values()),
                n_excluded=n_excluded)


def _experiment(where: str, fields: dict):
    from .experiment import Experiment
    try:
        return Experiment(**fields)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"{where}: {type(exc).__name__}: {exc}") from None


def _oracle_of(exp, overrides: dict, where: str):
    """The oracle cell of ``exp``: only the closed-loop conditions, so cells differing in data share it."""
    from .experiment import Experiment
    ora = exp.oracle()
    defaults = Experiment.__dataclass_fields__
    ctrl_opts = dict(overrides.get("controller_options", {}).get(ora.controller, {}))
    return _experiment(where, {**{f: getattr(ora, f) for f in defaults},
                               "signal": defaults["signal"].default, "signal_options": {},
                               "n_train": defaults["n_train"].default, "n_episodes": defaults["n_episodes"].default,
                               "train_noise": 0.0, "identifier_options": {}, "controller_options": ctrl_opts})


# --- the store -------------------------------------------------------------------------------------

_STRING_FIELDS = {"key", "role", "condition", "status", "error", "plant", "task", "signal", "identifier",
                  "controller", "oracle_key", "oracle_error", "worker", "trajectory", "warnings"}


def _to_json(obj):
    """JSON-ready copy: numpy to Python, tuples to lists, non-finite floats to "inf" / "-inf" / "nan"."""
    if isinstance(obj, dict):
        return {str(k): _to_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_to_json(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _to_json(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        if math.isfinite(v):
            return v
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")
    if obj is None or isinstance(obj, str):
        return obj
    if isinstance(obj, Path):
        return str(obj)
    return str(obj)


def _from_json(obj, key: str | None = None):
    """Inverse of :func:`_to_json` for the non-finite floats."""
    if isinstance(obj, dict):
        return {k: _from_json(v, k) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_from_json(v, key) for v in obj]
    if isinstance(obj, str) and key not in _STRING_FIELDS and obj in ("inf", "-inf", "nan"):
        return float(obj)
    return obj


class ResultStore:
    """The JSON-lines store of a benchmark: one row per finished cell.

    Parameters
    ----------
    path : path-like
        The ``results.jsonl`` file (created on the first append).
    """

    def __init__(self, path):
        self.path = Path(path)

    def load(self) -> dict[str, dict]:
        """Rows by key (the last row of a key wins); a torn or unreadable line is skipped."""
        rows: dict[str, dict] = {}
        if not self.path.exists():
            return rows
        with open(self.path, "rb") as f:
            data = f.read()
        for line in data.split(b"\n"):
            if not line.strip():
                continue
            try:
                row = json.loads(line)
            except (json.JSONDecodeError, UnicodeDecodeError):
                continue  # a line cut by a kill: the cell is computed again
            if isinstance(row, dict) and isinstance(row.get("key"), str):
                rows[row["key"]] = _from_json(row)
        return rows

    def repair(self) -> int:
        """Cut a torn last line (a kill during a write) so the next append starts a fresh line.

        Returns the number of bytes removed.
        """
        if not self.path.exists():
            return 0
        with open(self.path, "rb+") as f:
            data = f.read()
            if not data or data.endswith(b"\n"):
                return 0
            cut = data.rfind(b"\n") + 1
            f.truncate(cut)
            f.flush()
            os.fsync(f.fileno())
            return len(data) - cut

    def append(self, row: dict) -> None:
        """Append one row and fsync it before returning."""
        append_line(self.path, json.dumps(_to_json(row), allow_nan=False, separators=(",", ":")))


def load_results(path, *, grid_only: bool = True) -> list[dict]:
    """Rows of a benchmark store.

    Parameters
    ----------
    path : path-like
        ``results.jsonl`` or the benchmark's output directory.
    grid_only : bool
        If a ``run.json`` lies beside the store, keep only the rows of the grid it
        records (a store may hold cells of earlier, larger grids) and label them with
        that grid's condition names.

    Returns
    -------
    list of dict
        One row per cell, in the grid's order when known.
    """
    path = Path(path)
    if path.is_dir():
        path = path / RESULTS_FILE
    if not path.exists():
        raise FileNotFoundError(f"no benchmark results at {str(path)!r} (expected a {RESULTS_FILE} file)")
    rows = ResultStore(path).load()
    run_file = path.parent / RUN_FILE
    if grid_only and run_file.exists():
        run = json.loads(run_file.read_text())
        out = []
        for c in run.get("cells", []):
            row = rows.get(c["key"])
            if row is None:
                continue
            out.append({**row, "role": c["role"], "condition": c["condition"]})
        return out
    return list(rows.values())


# --- running one cell ------------------------------------------------------------------------------

@dataclass(frozen=True)
class OracleSummary:
    """What a cell needs from its oracle (``closed_loop.cost_ratio`` reads ``cost`` and ``terminated``)."""

    cost: float
    terminated: bool
    key: str = ""


def _limit_threads() -> None:
    """One BLAS/OpenMP thread per worker, so that N workers use N cores and do not fight."""
    for var in _THREAD_VARS:
        os.environ[var] = "1"
    try:
        from threadpoolctl import threadpool_limits
        threadpool_limits(limits=1)
    except Exception:  # threadpoolctl missing or a library it cannot handle: the env vars still apply
        pass
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)


def _init_worker() -> None:
    _limit_threads()


def compute_cell(exp, oracle: OracleSummary | None, evaluate: bool, trajectories: bool) -> dict:
    """Run one cell and return its row (and its trajectory arrays under ``"_arrays"``).

    Runs in a worker process; every exception is caught into the row (``status
    "failed"`` with the reason), so one cell never stops a benchmark.
    """
    from .experiment import run_experiment
    _limit_threads()
    started, cpu0 = time.time(), time.process_time()
    light = oracle
    if oracle is not None and not np.isfinite(oracle.cost):
        light = OracleSummary(cost=float("nan"), terminated=True)  # its ratio becomes nan, not recomputed
    # warnings (a fallback, an unreachable target) belong to the cell's row, not to the console of the run
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = run_experiment(exp, oracle=light, evaluate=evaluate, catch=True)
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)
    row: dict[str, Any] = {
        "status": "ok" if res.ok else "failed", "error": res.error,
        "fit_time": res.fit_time, "wall_time": res.wall_time, "cpu_time": time.process_time() - cpu0,
        "started": started, "finished": time.time(), "worker": f"{socket.gethostname()}:{os.getpid()}",
        "warnings": _unique_warnings(caught),
    }
    if res.ok:
        r = res.result
        m = r.metrics.to_dict()
        st = np.asarray(r.solve_times, dtype=float)
        q = np.percentile(st, [5, 25, 50, 75, 95]) if st.size else np.zeros(5)
        row.update(
            cost=float(r.cost), terminated=bool(r.terminated), metrics=m,
            cost_ratio=None if res.cost_ratio is None or (isinstance(res.cost_ratio, float)
                                                           and math.isnan(res.cost_ratio)) else res.cost_ratio,
            solve_time={"mean": float(st.mean()) if st.size else 0.0, "p05": float(q[0]), "p25": float(q[1]),
                        "p50": float(q[2]), "p75": float(q[3]), "p95": float(q[4]),
                        "max": float(st.max(initial=0.0)), "n": int(st.size), "dt": float(r.dt)},
            scores=_scores_dict(res.scores))
        if exp.identifier == "true":
            row["cost_ratio"] = 1.0
        if trajectories:
            row["_arrays"] = {"x": r.x, "u": r.u, "y": r.y, "x_ref": r.x_ref, "u_ref": r.u_ref,
                              "solve_times": st, "dt": np.array(r.dt),
                              **{k: getattr(r, k) for k in ("x_min", "x_max", "u_min", "u_max")
                                 if getattr(r, k) is not None},
                              "state_names": np.array(r.state_names, dtype=str),
                              "input_names": np.array(r.input_names, dtype=str)}
    if oracle is not None:
        row.update(oracle_cost=oracle.cost, oracle_terminated=oracle.terminated)
    return row


def _unique_warnings(caught, limit: int = 5) -> list[str]:
    """The first few distinct warnings of a cell, as "Category: message" (shortened)."""
    out: list[str] = []
    for w in caught:
        text = f"{w.category.__name__}: {w.message}"
        text = text if len(text) <= 300 else text[:297] + "..."
        if text not in out:
            out.append(text)
        if len(out) >= limit:
            break
    return out


def _scores_dict(scores) -> dict | None:
    if scores is None:
        return None
    if hasattr(scores, "to_dict"):
        return scores.to_dict()
    if dataclasses.is_dataclass(scores):
        return dataclasses.asdict(scores)
    return dict(scores) if isinstance(scores, dict) else {"value": str(scores)}


def _save_arrays(path: Path, arrays: dict) -> None:
    """Atomic npz write: a reader never sees a half-written file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if tmp.exists():
            tmp.unlink()
        raise


# --- executors -------------------------------------------------------------------------------------

class _Serial:
    """Runs each cell at submission, in this process (debugging, workers=1)."""

    def __init__(self):
        from concurrent.futures import Future
        self._Future = Future

    def submit(self, fn, *args):
        fut = self._Future()
        try:
            fut.set_result(fn(*args))
        except BaseException as exc:  # noqa: BLE001 - delivered through the future like the other executors
            fut.set_exception(exc)
        return fut

    def wait_any(self, futures):
        return set(futures)

    def recover(self, exc):
        pass

    def close(self, cancel: bool = False):
        pass


class _Processes:
    """Local worker processes (spawned: no fork of a parent that may hold threads)."""

    def __init__(self, workers: int):
        self.workers = workers
        self.pool = self._start()

    def _start(self):
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor
        return ProcessPoolExecutor(max_workers=self.workers, mp_context=multiprocessing.get_context("spawn"),
                                   initializer=_init_worker)

    def recover(self, exc):
        """A worker died (killed, out of memory, a crash in a solver): start a new pool."""
        from concurrent.futures.process import BrokenProcessPool
        if isinstance(exc, BrokenProcessPool) and getattr(self.pool, "_broken", False):
            self.pool.shutdown(wait=False, cancel_futures=True)
            self.pool = self._start()

    def submit(self, fn, *args):
        return self.pool.submit(fn, *args)

    def wait_any(self, futures):
        from concurrent.futures import FIRST_COMPLETED, wait
        done, _ = wait(futures, return_when=FIRST_COMPLETED)
        return done

    def close(self, cancel: bool = False):
        self.pool.shutdown(wait=not cancel, cancel_futures=cancel)


class _Dask:
    """A Dask distributed cluster: a local one with ``workers`` processes, or ``scheduler_address``."""

    def __init__(self, workers: int, scheduler_address: str | None):
        try:
            import dask
            from distributed import Client, LocalCluster
        except ImportError:
            raise ImportError('executor "dask" needs Dask distributed, an optional extra: '
                              'pip install -e ".[distributed]"') from None
        self._cluster = None
        if scheduler_address:
            self.client = Client(scheduler_address)
        else:
            # one thread per worker process, and the BLAS/OpenMP pools limited before they start
            with dask.config.set({"distributed.nanny.pre-spawn-environ": {v: "1" for v in _THREAD_VARS}}):
                self._cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                             dashboard_address=None, silence_logs=40)
            self.client = Client(self._cluster)

    def submit(self, fn, *args):
        return self.client.submit(fn, *args, pure=False)

    def recover(self, exc):
        pass  # the scheduler replaces lost workers itself

    def wait_any(self, futures):
        from distributed import wait
        done, _ = wait(list(futures), return_when="FIRST_COMPLETED")
        return set(done)

    def close(self, cancel: bool = False):
        self.client.close()
        if self._cluster is not None:
            self._cluster.close()


def _make_executor(executor: str, workers: int, scheduler_address: str | None):
    if executor == "serial" or (executor == "process" and workers == 1):
        return _Serial()
    if executor == "process":
        return _Processes(workers)
    return _Dask(workers, scheduler_address)


# --- progress --------------------------------------------------------------------------------------

class _Progress:
    """A one-line progress report on stderr (rewritten in place on a terminal)."""

    def __init__(self, total: int, enabled: bool, stream=None):
        self.total, self.enabled = total, enabled
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.t0 = time.perf_counter()
        self.done = self.failed = 0
        self._last = 0.0
        self._shown = -1  # cells done at the last line written

    def update(self, failed: bool) -> None:
        self.done += 1
        self.failed += int(failed)
        now = time.perf_counter()
        if self.enabled and (self.tty or now - self._last > 5.0 or self.done == self.total):
            self._last = now
            self._write()

    def _write(self, end: str = "") -> None:
        self._shown = self.done
        el = time.perf_counter() - self.t0
        eta = el / self.done * (self.total - self.done) if self.done else float("nan")
        msg = (f"benchmark: {self.done}/{self.total} cells, {self.failed} failed, "
               f"{_clock(el)} elapsed" + (f", ~{_clock(eta)} left" if self.done < self.total and self.done else ""))
        if self.tty:
            self.stream.write("\r" + msg.ljust(78) + end)
        else:
            self.stream.write(msg + "\n")
        self.stream.flush()

    def close(self) -> None:
        """The final count (ends the line on a terminal)."""
        if self.enabled and self.total and (self.tty or self._shown != self.done):
            self._write(end="\n" if self.tty else "")


def _clock(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    m, s = divmod(int(round(seconds)), 60)
    return f"{m:d}:{s:02d}"


# --- the run ---------------------------------------------------------------------------------------

@dataclass(frozen=True)
class BenchmarkRun:
    """What :func:`run_benchmark` did.

    Attributes
    ----------
    out : Path
        Output directory.
    results : Path
        The store (``results.jsonl``).
    run_file : Path
        ``run.json``: grid, command, versions, machine, timing.
    report : ReportPaths or None
        The report written at the end (None when not asked for or interrupted).
    n_cells : int
        Cells in the grid, oracles included.
    n_computed : int
        Cells computed by this run.
    n_reused : int
        Cells found in the store and not computed again.
    n_failed : int
        Cells of the grid whose row is a failure.
    n_skipped : int
        Combinations refused by the experiment (e.g. koopman_mpc on a non-lifted model).
    wall_time : float
        s.
    complete : bool
        Every cell of the grid is in the store.
    """

    out: Path
    results: Path
    run_file: Path
    report: Any
    n_cells: int
    n_computed: int
    n_reused: int
    n_failed: int
    n_skipped: int
    wall_time: float
    complete: bool

    def rows(self) -> list[dict]:
        """The stored rows of this grid."""
        return load_results(self.results)

    def summary(self) -> str:
        """Two lines for the command line."""
        state = "complete" if self.complete else "INCOMPLETE (run the same command again to resume)"
        text = (f"benchmark {state}: {self.n_cells} cells ({self.n_computed} computed, {self.n_reused} already "
                f"stored, {self.n_failed} failed, {self.n_skipped} combinations skipped) in {self.wall_time:.1f} s; "
                f"results in {self.results}")
        if self.report is not None:
            text += f"\nreport: {self.report.html} and {self.report.markdown}"
        return text


def run_benchmark(config: BenchmarkConfig | None, out, workers: int = 2, executor: str = "process",
                  smoke: bool = False, progress: bool = True, *, scheduler_address: str | None = None,
                  report: bool = True, command: str | None = None, max_cells: int | None = None) -> BenchmarkRun:
    """Run (or resume) a benchmark grid and write its report.

    Parameters
    ----------
    config : BenchmarkConfig or None
        The grid; None: :func:`default_config` (the smoke grid when ``smoke``).
    out : path-like
        Output directory: ``results.jsonl``, ``run.json``, ``config.toml``,
        ``trajectories/``, and the report (``report.md``, ``report.html``, ``figures/``).
        Cells already stored there are not computed again.
    workers : int
        Parallel worker processes (one BLAS thread each).
    executor : {"process", "serial", "dask"}
        Local processes, this process, or Dask distributed (optional extra
        ``pip install -e ".[distributed]"``; a local cluster of ``workers`` processes
        unless ``scheduler_address`` is given).
    smoke : bool
        Reduce ``config`` with :meth:`BenchmarkConfig.smoke` (2 seeds, ...).
    progress : bool
        One-line progress on stderr.

    Other Parameters
    ----------------
    scheduler_address : str, optional
        Address of a running Dask scheduler (``"tcp://host:8786"``), executor "dask".
    report : bool
        Write the report at the end.
    command : str, optional
        The command line to record as the way to reproduce the run (default: this
        process's command line when it is the ``idcontrol`` command).
    max_cells : int, optional
        Stop after this many cells were computed (the store then resumes the rest).

    Returns
    -------
    BenchmarkRun
    """
    t_start = time.perf_counter()
    if config is None:
        config = default_config(smoke=smoke)
    elif smoke:
        config = config.smoke()
    if not isinstance(config, BenchmarkConfig):
        raise ConfigError(f"run_benchmark: config: expected a BenchmarkConfig, received {type(config).__name__}")
    check_name("executor", executor, EXECUTORS)
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise OptionError(f"run_benchmark: workers: expected an int >= 1, received {workers!r}")
    if max_cells is not None and (not isinstance(max_cells, int) or max_cells < 1):
        raise OptionError(f"run_benchmark: max_cells: expected an int >= 1 or None, received {max_cells!r}")
    if scheduler_address is not None and executor != "dask":
        raise OptionError(f"run_benchmark: scheduler_address is for executor 'dask', received executor {executor!r}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    grid = expand_grid(config)
    store = ResultStore(out / RESULTS_FILE)
    store.repair()
    stored = store.load()

    def finished(key):
        row = stored.get(key)
        return row is not None and (row.get("status") == "ok" or not config.retry_failed)

    run_doc = _run_document(config, grid, out, workers, executor, smoke, command, scheduler_address)
    atomic_write_text(out / CONFIG_FILE, config.to_toml())
    atomic_write_text(out / RUN_FILE, json.dumps(_to_json(run_doc), indent=1))

    todo_oracles = [c for c in grid.oracles if not finished(c.key)]
    todo_cells = [c for c in grid.cells if not finished(c.key)]
    n_reused = len(grid) - len(todo_oracles) - len(todo_cells)
    waiting: dict[str, list[Cell]] = {}
    ready: list[Cell] = list(todo_oracles)
    for c in todo_cells:
        if finished(c.oracle_key):
            ready.append(c)
        else:
            waiting.setdefault(c.oracle_key, []).append(c)
    total = len(todo_oracles) + len(todo_cells)
    bar = _Progress(total, progress)
    n_computed = 0
    stop = False
    pool = _make_executor(executor, workers, scheduler_address) if total else None
    running: dict[Any, Cell] = {}
    crashes: dict[str, int] = {}
    # a few cells in flight beyond the workers: the workers never wait for the main process, the
    # longest-first order still holds, and a crash involves only the cells that were in flight
    max_in_flight = 1 if isinstance(pool, _Serial) else workers + 2
    try:
        while ready or running:
            ready.sort(key=_estimated_cost, reverse=True)  # longest first: the last cells are short
            while ready and not stop and len(running) < max_in_flight:
                cell = ready.pop(0)
                running[pool.submit(compute_cell, cell.experiment, _oracle_summary(stored, cell),
                                    config.evaluate, config.save_trajectories)] = cell
            if not running:
                break
            for fut in pool.wait_any(list(running)):
                cell = running.pop(fut)
                try:
                    row = fut.result()
                except Exception as exc:  # noqa: BLE001 - compute_cell catches cell errors: this is the worker
                    pool.recover(exc)
                    crashes[cell.key] = crashes.get(cell.key, 0) + 1
                    if crashes[cell.key] < _MAX_CRASHES:
                        ready.append(cell)  # not stored: computed again
                        continue
                    row = {"status": "failed", "fit_time": None, "wall_time": None,
                           "error": f"worker crashed {_MAX_CRASHES} times with this cell in flight: "
                                    f"{type(exc).__name__}: {exc}"}
                row = _finish_row(row, cell, out, config)
                store.append(row)
                stored[cell.key] = _from_json(_to_json(row))
                n_computed += 1
                bar.update(row["status"] != "ok")
                if cell.role == "oracle":
                    ready.extend(waiting.pop(cell.key, []))
                if max_cells is not None and n_computed >= max_cells:
                    stop = True
            if stop:
                ready.clear()
    except BaseException:
        if pool is not None:
            pool.close(cancel=True)
        bar.close()
        raise
    if pool is not None:
        pool.close()
    bar.close()
    complete = all(c.key in stored for c in grid.all)
    wall = time.perf_counter() - t_start
    n_failed = sum(1 for c in grid.all if stored.get(c.key, {}).get("status") == "failed")
    run_doc.update(status="complete" if complete else "incomplete", finished=time.time(), wall_time=wall,
                   counts={"cells": len(grid), "computed": n_computed, "reused": n_reused, "failed": n_failed,
                           "skipped": len(grid.skipped), "excluded": grid.n_excluded})
    atomic_write_text(out / RUN_FILE, json.dumps(_to_json(run_doc), indent=1))
    paths = None
    if report and complete:
        from .report import write_report
        paths = write_report(out / RESULTS_FILE, out)
    return BenchmarkRun(out=out, results=out / RESULTS_FILE, run_file=out / RUN_FILE, report=paths,
                        n_cells=len(grid), n_computed=n_computed, n_reused=n_reused, n_failed=n_failed,
                        n_skipped=len(grid.skipped), wall_time=wall, complete=complete)


#: a cell in flight during this many worker crashes is recorded as failed (and not tried again)
_MAX_CRASHES = 3

#: rough relative cost of a cell, for scheduling only (long cells first)
_CONTROLLER_COST = {"nmpc": 8.0, "mpc": 2.0, "koopman_mpc": 2.5, "lqr": 0.3}
_IDENTIFIER_COST = {"mlp": 3.0, "residual": 3.0, "sindyc": 1.5, "edmdc": 1.0, "dmdc": 0.3, "true": 0.0}


def _estimated_cost(cell: Cell) -> float:
    e = cell.experiment
    nmpc_like = 2.0 if e.controller == "nmpc" and e.identifier in ("mlp", "residual", "sindyc") else 1.0
    return (e.n_steps * _CONTROLLER_COST.get(e.controller, 1.0) * nmpc_like / 100.0
            + _IDENTIFIER_COST.get(e.identifier, 1.0) + (100.0 if cell.role == "oracle" else 0.0))


def _oracle_summary(stored: dict, cell: Cell) -> OracleSummary | None:
    if cell.role == "oracle":
        return None
    row = stored[cell.oracle_key]
    if row.get("status") != "ok":
        return OracleSummary(cost=float("nan"), terminated=True, key=cell.oracle_key)
    return OracleSummary(cost=float(row["cost"]), terminated=bool(row["terminated"]), key=cell.oracle_key)


def _finish_row(row: dict, cell: Cell, out: Path, config: BenchmarkConfig) -> dict:
    arrays = row.pop("_arrays", None)
    exp = cell.experiment
    head = {"key": cell.key, "role": cell.role, "condition": cell.condition, "oracle_key": cell.oracle_key,
            **dataclasses.asdict(exp)}
    if arrays is not None:
        path = out / TRAJECTORY_DIR / f"{cell.key}.npz"
        _save_arrays(path, arrays)  # before the row: a stored row always has its trajectory
        head["trajectory"] = f"{TRAJECTORY_DIR}/{cell.key}.npz"
    if cell.role == "cell" and row.get("oracle_cost") is not None:
        if not np.isfinite(row["oracle_cost"]):
            row["oracle_error"] = "the oracle of this cell failed; no cost ratio"
            row["cost_ratio"] = None
        elif row.get("oracle_terminated"):
            # the oracle's cost is summed over fewer steps: a ratio to it would mean nothing
            row["oracle_error"] = "the oracle (same controller on the true model) terminated early; no cost ratio"
            row["cost_ratio"] = None
    return {**head, **row}


def _run_document(config, grid, out, workers, executor, smoke, command, scheduler_address) -> dict:
    argv0 = Path(sys.argv[0]).name if sys.argv else ""
    if command is None and argv0 == "idcontrol":
        command = shlex.join(["idcontrol", *sys.argv[1:]])
    reproduce = shlex.join(["idcontrol", "benchmark", "--config", str(out / CONFIG_FILE), "--out", str(out),
                            "--workers", str(workers)] + (["--executor", executor] if executor != "process" else []))
    return {
        "status": "running", "started": time.time(), "command": command, "reproduce": reproduce,
        "python_call": f"idcontrol.benchmark.run_benchmark(load_config({str(out / CONFIG_FILE)!r}, BenchmarkConfig), "
                       f"{str(out)!r}, workers={workers}, executor={executor!r})",
        "workers": workers, "executor": executor, "scheduler_address": scheduler_address, "smoke": smoke,
        "config": dataclasses.asdict(config),
        "cells": [{"key": c.key, "role": c.role, "condition": c.condition, "oracle_key": c.oracle_key}
                  for c in grid.all],
        "skipped": list(grid.skipped), "excluded": grid.n_excluded,
        "versions": library_versions(), "machine": machine_info(),
    }


def library_versions() -> dict[str, str | None]:
    """Installed versions of the libraries a benchmark depends on (None: not installed)."""
    from importlib import metadata
    out: dict[str, str | None] = {"python": platform.python_version()}
    for name in VERSIONED_PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def machine_info() -> dict[str, Any]:
    """The machine a benchmark ran on."""
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count()
    return {"hostname": socket.gethostname(), "platform": platform.platform(), "machine": platform.machine(),
            "cpu": cpu, "cpu_count": os.cpu_count(), "usable_cpus": usable}
