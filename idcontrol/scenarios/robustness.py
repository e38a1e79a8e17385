"""Scenario ``robustness``: success rate (pole kept up) under measurement noise and parameter mismatch.

One small benchmark grid whose conditions are the noise levels and the plant changes:
every identification method x controller x condition x seed (the raw rows), and one grid
per *variant* (:data:`DEFAULT_VARIANTS`): an identifier with its noise-robust options, a
state estimator built from the training data, and optionally offset-free control, in
the same conditions (measured table: ``docs/robustness.md``).

>>> from idcontrol.scenarios import robustness          # doctest: +SKIP
>>> result = robustness.run(robustness.Config(seeds=4), out="out/robustness", workers=2)
>>> result.breaks
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..control import CONTROLLERS, TASKS
from ..envs import PLANTS, CartParams, PendulumParams, make_env
from ..errors import ConfigError, IdcontrolError, check_int, check_name
from ..experiment import Experiment
from ..models import IDENTIFIERS
from ..plotting import _plt
from ..signals import SIGNALS
from . import _sweep
from ._sweep import Summary, group, run_grid, save_figure, summarize, sweep_main
from .common import table, write_json

NAME = "robustness"
DESCRIPTION = "success rate under measurement noise and parameter mismatch"


@dataclass(frozen=True)
class Config:
    """Success rate (pole kept up) under measurement noise and plant parameter mismatch.

    A noise level is applied to the training data and in closed loop, as a fraction
    of each state's scale (the plant's ``PlantSpec.state_scales``); a mismatch changes the
    plant's parameters in closed loop only (the data is recorded on the nominal plant).

    Attributes
    ----------
    plant, task, signal : str
    identifiers, controllers : list of str
    noise_levels : list of float
        One condition per level (0 included: the nominal run).
    mismatch : list of dict
        One condition per plant change, ``{"masspole": 0.13}``.
    n_train : int
        Training samples.
    n_steps : int
        Closed-loop steps.
    seeds : int or list of int
    variants : list of dict
        Noise-robust configurations run on the same conditions, each a table with
        ``name``, ``identifier``, ``controller`` and optionally ``identifier_options``,
        ``controller_options``, ``estimator``, ``estimator_options`` and ``conditions``
        (``"all"`` (default), ``"noise"`` or ``"mismatch"``: the conditions it runs in).
        Each runs as its own grid (stored under ``out/variants/<name>``); its rows show
        the variant's name as the model.  An empty list runs only the raw
        ``identifiers`` x ``controllers`` grid.
    raw : bool
        Also run the raw ``identifiers`` x ``controllers`` grid (no estimator, default
        identification options): the rows the variants are compared with.
    """

    plant: str = "pendulum"
    task: str = "pendulum"
    signal: str = "prbs"
    identifiers: list[str] = field(default_factory=lambda: ["sindyc", "dmdc", "edmdc"])
    controllers: list[str] = field(default_factory=lambda: ["nmpc", "mpc"])
    noise_levels: list[float] = field(default_factory=lambda: [0.0, 0.01, 0.05])
    mismatch: list[dict] = field(default_factory=lambda: [
        {"masspole": 0.13}, {"masspole": 0.07}, {"length": 1.3}, {"length": 0.7}])
    n_train: int = 1000
    n_steps: int = 250
    seeds: int | list[int] = 20
    variants: list[dict] = field(default_factory=lambda: [dict(v) for v in DEFAULT_VARIANTS])
    raw: bool = True

    def __post_init__(self):
        where = "robustness config"
        for kind, value, valid in (("plant", self.plant, PLANTS), ("task", self.task, TASKS),
                                   ("signal", self.signal, SIGNALS)):
            try:
                check_name(kind, value, valid)
            except Exception as exc:  # UnknownNameError: a configuration error naming the field
                raise ConfigError(f"{where}: {exc}") from None
        _sweep.check_names(f"{where}: identifiers", "identifier", self.identifiers, IDENTIFIERS)
        _sweep.check_names(f"{where}: controllers", "controller", self.controllers, CONTROLLERS)
        for level in self.noise_levels:
            if isinstance(level, bool) or not isinstance(level, (int, float)) or not level >= 0:
                raise ConfigError(f"{where}: noise_levels: expected numbers >= 0, received {level!r}")
        for change in self.mismatch:
            try:
                make_env(self.plant, **change)
            except (IdcontrolError, TypeError, ValueError) as exc:
                raise ConfigError(f"{where}: mismatch {change!r}: {exc}") from None
        check_int(where, "n_train", self.n_train, 1, error=ConfigError)
        check_int(where, "n_steps", self.n_steps, 1, error=ConfigError)
        _sweep.check_seeds(where, self.seeds)
        _check_variants(where, self.variants)
        if not isinstance(self.raw, bool):
            raise ConfigError(f"{where}: raw: expected true or false, received {self.raw!r}")

    def conditions(self) -> tuple[dict, ...]:
        """The grid's conditions: one per noise level, then one per mismatch."""
        return (tuple({"name": f"noise {lvl:g}", "train_noise": lvl, "noise": lvl} for lvl in self.noise_levels)
                + tuple({"name": mismatch_name(m), "mismatch": m} for m in self.mismatch))


#: the noise-robust variants the scenario runs by default (issue 16, item 4): a noise-robust
#: identification, a state estimator built from the training data, and offset-free
#: control under the plant changes
DEFAULT_VARIANTS = (
    {"name": "dmdc tls + kf", "identifier": "dmdc", "identifier_options": {"method": "tls"},
     "controller": "mpc", "estimator": "kf"},
    {"name": "sindyc smoothed + ekf", "identifier": "sindyc", "identifier_options": {"differentiation": "smoothed"},
     "controller": "nmpc", "estimator": "ekf"},
    {"name": "edmdc + kf", "identifier": "edmdc", "controller": "mpc", "estimator": "kf"},
    {"name": "edmdc iv + kf", "identifier": "edmdc", "identifier_options": {"method": "iv"}, "controller": "mpc",
     "estimator": "kf"},
    {"name": "edmdc rts + kf", "identifier": "edmdc", "identifier_options": {"denoise": "rts"}, "controller": "mpc",
     "estimator": "kf"},
    {"name": "dmdc tls + kf, offset-free", "identifier": "dmdc", "identifier_options": {"method": "tls"},
     "controller": "mpc", "controller_options": {"offset_free": True}, "estimator": "kf",
     "estimator_options": {"disturbance": "input"}, "conditions": "mismatch"},
    {"name": "sindyc smoothed + ekf, offset-free", "identifier": "sindyc",
     "identifier_options": {"differentiation": "smoothed"}, "controller": "nmpc",
     "controller_options": {"offset_free": True}, "estimator": "ekf", "estimator_options": {"disturbance": "input"},
     "conditions": "mismatch"},
)

_VARIANT_KEYS = ("name", "identifier", "identifier_options", "controller", "controller_options", "estimator",
                 "estimator_options", "conditions")
_VARIANT_CONDITIONS = ("all", "noise", "mismatch")


def _check_variants(where: str, variants) -> None:
    if not isinstance(variants, (list, tuple)):
        raise ConfigError(f"{where}: variants: expected a list of tables, received {variants!r}")
    names = []
    for i, v in enumerate(variants):
        at = f"{where}: variants[{i}]"
        if not isinstance(v, dict):
            raise ConfigError(f"{at}: expected a table with name, identifier, controller, received {v!r}")
        unknown = sorted(set(v) - set(_VARIANT_KEYS))
        if unknown:
            raise ConfigError(f"{at}: unknown key {unknown[0]!r}; valid keys: {', '.join(_VARIANT_KEYS)}")
        for key in ("name", "identifier", "controller"):
            if not isinstance(v.get(key), str) or not v[key]:
                raise ConfigError(f"{at}: {key}: expected a non-empty str, received {v.get(key)!r}")
        for key in ("identifier_options", "controller_options", "estimator_options"):
            if not isinstance(v.get(key, {}), dict):
                raise ConfigError(f"{at}: {key}: expected a table of options, received {v[key]!r}")
        if v.get("conditions", "all") not in _VARIANT_CONDITIONS:
            raise ConfigError(f"{at}: conditions: expected one of {list(_VARIANT_CONDITIONS)}, "
                              f"received {v['conditions']!r}")
        try:  # the names and the estimator fields, checked as an Experiment checks them
            Experiment(identifier=v["identifier"], controller=v["controller"], estimator=v.get("estimator"),
                       estimator_options=v.get("estimator_options", {}))
        except IdcontrolError as exc:
            raise ConfigError(f"{at}: {exc}") from None
        names.append(v["name"])
    if len(set(names)) != len(names):
        raise ConfigError(f"{where}: variants: expected distinct names, received {names!r}")


#: the reduced run (``--smoke``)
SMOKE = {"seeds": 2, "n_steps": 60, "n_train": 400, "identifiers": ["sindyc"], "controllers": ["nmpc"],
         "noise_levels": [0.0, 0.01], "mismatch": [{"masspole": 0.13}],
         "variants": [{"name": "dmdc tls + kf", "identifier": "dmdc", "identifier_options": {"method": "tls"},
                       "controller": "mpc", "estimator": "kf"}]}

COLUMNS = [("identifier", "model"), ("controller", "controller"), ("condition", "condition"), ("n", "runs"),
           ("success_pct", "kept up %"), ("median_ratio", "median cost ratio"), ("failed", "failed")]

#: a method "holds" in a condition when at least this share of its runs kept the pole up, %
HOLDS_PCT = 95


def mismatch_name(m: dict) -> str:
    """``{"masspole": 0.13}`` -> ``"masspole +30%"`` (relative to the default parameters)."""
    defaults = {**dataclasses.asdict(CartParams()), **dataclasses.asdict(PendulumParams())}
    parts = []
    for k, v in m.items():
        base = defaults.get(k)
        parts.append(f"{k} {100 * (v / base - 1):+.0f}%" if base else f"{k}={v}")
    return ", ".join(parts)


@dataclass(frozen=True)
class RobustnessRow:
    """One identification method x controller in one condition, over seeds."""

    identifier: str
    controller: str
    condition: str
    summary: Summary

    def to_dict(self) -> dict[str, Any]:
        return {"identifier": self.identifier, "controller": self.controller, "condition": self.condition,
                **self.summary.to_dict()}


@dataclass(frozen=True)
class Result:
    """What the ``robustness`` scenario found.

    Attributes
    ----------
    config : Config
    rows : tuple of RobustnessRow
        Sorted by identification method (a variant's name for a variant's rows),
        controller, then the conditions' order.
    breaks : tuple of str
        Per method x controller, the conditions in which fewer than :data:`HOLDS_PCT` %
        of the runs kept the pole up.
    wall_time : float
        s.
    """

    config: Config
    rows: tuple[RobustnessRow, ...]
    breaks: tuple[str, ...]
    wall_time: float

    def to_dict(self) -> dict[str, Any]:
        """What ``results.json`` holds."""
        return {"config": dataclasses.asdict(self.config), "rows": [r.to_dict() for r in self.rows],
                "breaks": list(self.breaks)}

    def summary(self) -> str:
        """The table ``main`` prints."""
        c = self.config
        text = (f"robustness: {c.plant} ({c.task}), {c.seeds} seeds per condition; success = pole kept up\n\n"
                + table([r.to_dict() for r in self.rows], COLUMNS))
        if self.breaks:
            text += f"\n\nwhere each method breaks (success < {HOLDS_PCT} %):\n" + "\n".join(
                "  " + line for line in self.breaks)
        return text


def run(config: Config = Config(), *, out=None, workers: int = 1) -> Result:
    """Run the ``robustness`` scenario; with ``out``, write ``results.json`` and ``robustness.png`` there.

    Parameters
    ----------
    config : Config
    out : path-like, optional
        Output folder (the grid's resumable store goes to ``out/grid``).
    workers : int
        Parallel worker processes for the grid's cells.
    """
    t0 = time.perf_counter()
    cfg = config
    out = None if out is None else Path(out)
    conditions = cfg.conditions()
    rows = []
    if cfg.raw:
        cells = run_grid(plant=cfg.plant, task=cfg.task, n_steps=cfg.n_steps, seeds=cfg.seeds, out=out,
                         workers=workers, plant_extra={"n_train": cfg.n_train}, name="robustness",
                         signals=(cfg.signal,), identifiers=tuple(cfg.identifiers),
                         controllers=tuple(cfg.controllers), conditions=conditions)
        rows += [RobustnessRow(identifier=i, controller=k, condition=c, summary=summarize(g))
                 for (i, k, c), g in group(cells, lambda r: (r.identifier, r.controller, r.condition)).items()]
    for v in cfg.variants:
        rows += _variant_rows(cfg, v, conditions, out, workers)
    order = {c["name"]: i for i, c in enumerate(conditions)}
    rows.sort(key=lambda r: (r.identifier, r.controller, order.get(r.condition, 99)))
    result = Result(config=cfg, rows=tuple(rows), breaks=_breaking_points(rows), wall_time=time.perf_counter() - t0)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        _figure(result.rows, conditions, out / "robustness.png")
        write_json(out / "results.json", result.to_dict())
    return result


def _variant_rows(cfg: Config, variant: dict, conditions, out: Path | None, workers: int) -> list[RobustnessRow]:
    """One variant's grid: its identifier, controller and estimator in the conditions it runs in."""
    which = variant.get("conditions", "all")
    est = {} if variant.get("estimator") is None else {
        "estimator": variant["estimator"], "estimator_options": dict(variant.get("estimator_options", {}))}
    conds = tuple({**c, **est} for c in conditions
                  if which == "all" or (which == "mismatch") == ("mismatch" in c))
    ident, ctrl = variant["identifier"], variant["controller"]
    cells = run_grid(plant=cfg.plant, task=cfg.task, n_steps=cfg.n_steps, seeds=cfg.seeds,
                     out=None if out is None else out / "variants" / _slug(variant["name"]), workers=workers,
                     plant_extra={"n_train": cfg.n_train}, name=f"robustness {variant['name']}",
                     signals=(cfg.signal,), identifiers=(ident,), controllers=(ctrl,), conditions=conds,
                     identifier_options={ident: dict(variant.get("identifier_options", {}))},
                     controller_options={ctrl: dict(variant.get("controller_options", {}))})
    return [RobustnessRow(identifier=variant["name"], controller=ctrl, condition=c, summary=summarize(g))
            for (c,), g in group(cells, lambda r: (r.condition,)).items()]


def _slug(name: str) -> str:
    return "".join(ch if ch.isalnum() else "_" for ch in name).strip("_")


def _breaking_points(rows: list[RobustnessRow]) -> tuple[str, ...]:
    lines = []
    for (ident, ctrl), g in group(rows, lambda r: (r.identifier, r.controller)).items():
        bad = [r.condition for r in g if r.summary.success_pct is not None and r.summary.success_pct < HOLDS_PCT]
        lines.append(f"{ident} + {ctrl}: " + (", ".join(bad) if bad else
                                              f"holds (>= {HOLDS_PCT} %) in every condition"))
    return tuple(lines)


def _figure(rows: tuple[RobustnessRow, ...], conditions, path: Path) -> None:
    plt = _plt()
    combos = sorted({(r.identifier, r.controller) for r in rows})
    names = [c["name"] for c in conditions]
    grid = np.full((len(combos), len(names)), np.nan)
    for r in rows:
        pct = r.summary.success_pct
        grid[combos.index((r.identifier, r.controller)), names.index(r.condition)] = np.nan if pct is None else pct
    fig, ax = plt.subplots(figsize=(1.3 * len(names) + 2.5, 0.55 * len(combos) + 1.6))
    im = ax.imshow(grid, vmin=0, vmax=100, cmap="RdYlGn", aspect="auto")
    for i in range(len(combos)):
        for j in range(len(names)):
            if np.isfinite(grid[i, j]):
                ax.text(j, i, f"{grid[i, j]:.0f}", ha="center", va="center", fontsize=9)
    ax.set_xticks(range(len(names)), names, rotation=30, ha="right")
    ax.set_yticks(range(len(combos)), [f"{a} + {b}" for a, b in combos])
    fig.colorbar(im, ax=ax, label="pole kept up [% of runs]")
    ax.set_title("robustness: success rate per condition")
    fig.tight_layout()
    save_figure(fig, path)


def main(argv=None) -> int:
    """``idcontrol run robustness [options]``: the exit status (2 with one line for a bad option or config)."""
    return sweep_main(NAME, DESCRIPTION, Config(), run, argv, smoke=SMOKE)
