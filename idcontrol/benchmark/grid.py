"""The cells of a benchmark grid: :class:`Cell`, :class:`Grid` and :func:`expand_grid`.

Every combination of the configuration's axes is one
:class:`~idcontrol.experiment.Experiment`; its ``key()`` (a hash of the whole
configuration) is the cell's name in the store.  The oracle of a cell -- the same
controller kind on the true model, under the same closed-loop conditions (plant, task,
x0, noise, mismatch, n_steps, seed) -- is a cell of its own (``role="oracle"``),
computed once and shared by every cell that needs it.
"""

from __future__ import annotations

import dataclasses
import itertools
from dataclasses import dataclass

from ..envs import default_task
from ..errors import ConfigError, IncompatibleError
from ..experiment import Experiment, check_compatible, make_task
from .config import PER_NAME_OPTIONS, BenchmarkConfig, check_named_options

__all__ = ["Cell", "Grid", "expand_grid"]


@dataclass(frozen=True)
class Cell:
    """One cell of a grid: an experiment, its role and the oracle it is compared with.

    Attributes
    ----------
    key : str
        ``experiment.key()``: the cell's name in the store.
    experiment : Experiment
    role : {"cell", "oracle", "horizon_check"}
        A horizon check is an oracle run again with its task's horizon doubled.
    condition : str
        Name of the condition the cell belongs to ("" for an oracle shared by several).
    oracle_key : str or None
        Key of the oracle cell (None for an oracle).
    """

    key: str
    experiment: Experiment
    role: str
    condition: str
    oracle_key: str | None = None


@dataclass(frozen=True)
class Grid:
    """The cells of a benchmark, oracles first, and the combinations left out.

    Attributes
    ----------
    oracles, cells : tuple of Cell
        (The horizon checks are among the oracles: they depend on nothing.)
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
            if k in PER_NAME_OPTIONS:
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
    base = {f.name: f.default if f.default is not dataclasses.MISSING else f.default_factory()
            for f in dataclasses.fields(Experiment)}
    axes = [(name, values) for name, values in (("n_train", config.n_train), ("train_noise", config.train_noise),
                                                ("noise", config.noise), ("mismatch", config.mismatch)) if values]
    axis_names = [a for a, _ in axes]
    axis_products = list(itertools.product(*[v for _, v in axes])) or [()]
    global_opts = {k: getattr(config, k) for k in PER_NAME_OPTIONS}
    oracles: dict[str, Cell] = {}
    cells: dict[str, Cell] = {}
    skipped: dict[tuple, dict] = {}
    n_excluded = 0
    checked: set = set()
    for plant, plant_layer in _plant_layers(config):
        for i, cond in enumerate(config.conditions):
            cond_name = cond["name"]
            cond_layer = {k: v for k, v in cond.items() if k != "name"}
            for axis_values in axis_products:
                axis_layer = dict(zip(axis_names, axis_values))
                ov = _merge_overrides(global_opts, plant_layer, axis_layer, cond_layer)
                _check_named_fields(ov, [(f"BenchmarkConfig.plant_options.{plant}", plant_layer),
                                         (f"BenchmarkConfig.conditions[{i}]", cond_layer)], checked)
                mm = ov.get("mismatch")
                if isinstance(mm, dict) and mm and all(isinstance(v, dict) for v in mm.values()):
                    ov["mismatch"] = dict(mm.get(plant, {}))  # a mismatch given per plant
                identifiers = [(i, {}) for i in config.identifiers] + [
                    ("true", {"param_scale": dict(scale)}) for scale in config.rulers.get(plant, ())]
                for signal, (identifier, ruler), controller, seed in itertools.product(
                        config.signals, identifiers, config.controllers, config.seed_list):
                    sig = ov.get("signal", signal)
                    try:
                        check_compatible(identifier, controller)
                    except IncompatibleError as exc:
                        skipped.setdefault((plant, identifier, controller),
                                           {"plant": plant, "identifier": identifier, "controller": controller,
                                            "reason": str(exc)})
                        continue
                    fields = {k: _normalised(k, v) for k, v in ov.items() if k not in PER_NAME_OPTIONS}
                    fields.update(
                        plant=plant, signal=sig, identifier=identifier, controller=controller, seed=seed,
                        signal_options=dict(ov.get("signal_options", {}).get(sig, {})),
                        identifier_options=ruler or dict(ov.get("identifier_options", {}).get(identifier, {})),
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
                    if identifier == "true" and not ruler:
                        continue  # the oracle itself: computed once as an oracle, shown as a "true" row
                    key = exp.key()
                    if key not in cells:
                        cells[key] = Cell(key=key, experiment=exp, role="cell", condition=cond_name, oracle_key=okey)
    checks = _horizon_checks(list(oracles.values()), config) if config.check_horizon else []
    return Grid(oracles=tuple(oracles.values()) + tuple(checks), cells=tuple(cells.values()),
                skipped=tuple(skipped.values()), n_excluded=n_excluded)


#: Experiment fields holding the options of the one named by another field
_NAMED_FIELDS = (("task_options", "task", "task"), ("estimator_options", "estimator", "estimator"))


def _check_named_fields(overrides: dict, layers: list, checked: set) -> None:
    """The task preset's and the estimator's options of a cell, checked against the preset and the estimator the
    cell runs (named in the same layer or another), the error naming the layer that set them."""
    for key, kind, name_field in _NAMED_FIELDS:
        options, name = overrides.get(key), overrides.get(name_field)
        if not options or name is None:
            continue       # none given, or options without an estimator: the Experiment refuses those itself
        done = (key, name, repr(sorted(options.items())))
        if done in checked:
            continue
        where = next(path for path, layer in reversed(layers) if key in layer)
        check_named_options(f"{where}.{key}", kind, name, options)
        checked.add(done)


def _plant_layers(config: BenchmarkConfig):
    """(plant, overrides) for each plant x task the grid runs: the ``tasks`` axis, else the plant's task."""
    for plant in config.plants:
        layer = dict(config.plant_options.get(plant, {}))
        layer.setdefault("task", default_task(plant))
        for task in config.tasks_of(plant) or (layer["task"],):
            yield plant, {**layer, "task": task}


def _horizon_checks(oracles: list[Cell], config: BenchmarkConfig) -> list[Cell]:
    """One oracle per task x controller kind (first seed, no noise, nominal plant) again at twice its horizon
    (the task's, or the controller's own ``horizon`` option where it sets one)."""
    first = config.seed_list[0]
    out: dict[str, Cell] = {}
    for o in oracles:
        e = o.experiment
        if e.seed != first or e.noise or e.mismatch or "horizon" in e.task_options or e.controller in _NO_HORIZON:
            continue
        own = e.controller_options.get("horizon")
        if own is not None:
            # the controller's own horizon (NMPC's ``horizon``, in stages) overrides the task's: double that
            check = dataclasses.replace(e, controller_options={**e.controller_options, "horizon": 2 * int(own)})
        else:
            check = dataclasses.replace(e, task_options={**e.task_options, "horizon": 2 * _task_horizon(e)})
        key = check.key()
        out.setdefault(key, Cell(key=key, experiment=check, role="horizon_check", condition="", oracle_key=o.key))
    return list(out.values())


#: controllers that do not plan over the task's horizon (LQR: an infinite horizon)
_NO_HORIZON = ("lqr",)


def _task_horizon(exp: Experiment) -> int:
    return make_task(exp).horizon


def _experiment(where: str, fields: dict) -> Experiment:
    try:
        return Experiment(**fields)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"{where}: {type(exc).__name__}: {exc}") from None


def _oracle_of(exp, overrides: dict, where: str):
    """The oracle cell of ``exp``: only the closed-loop conditions, so cells differing in data share it."""
    ora = exp.oracle()
    defaults = Experiment.__dataclass_fields__
    ctrl_opts = dict(overrides.get("controller_options", {}).get(ora.controller, {}))
    return _experiment(where, {**{f: getattr(ora, f) for f in defaults},
                               "signal": defaults["signal"].default, "signal_options": {},
                               "n_train": defaults["n_train"].default, "n_episodes": defaults["n_episodes"].default,
                               "train_noise": 0.0, "identifier_options": {}, "controller_options": ctrl_opts})
