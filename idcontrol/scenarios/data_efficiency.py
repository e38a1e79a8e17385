"""Scenario ``data_efficiency``: closed-loop cost ratio against training length, per identification method.

One small benchmark grid with the training length as an axis: every identification
method x length x seed, one controller, one excitation signal.

>>> from idcontrol.scenarios import data_efficiency          # doctest: +SKIP
>>> result = data_efficiency.run(data_efficiency.Config(n_train=[60, 250]), out="out/data_efficiency")
>>> [(r.identifier, r.n_train, r.summary.median_ratio) for r in result.rows]
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from ..errors import ConfigError, check_int
from ..models import IDENTIFIERS
from ..plotting import plot_ratio_curves
from . import _sweep
from ._sweep import Summary, group, run_grid, summarize, sweep_main
from .base import Result, Row

NAME = "data_efficiency"
DESCRIPTION = "closed-loop cost ratio against training length"


@dataclass(frozen=True)
class Config:
    """Closed-loop cost ratio against training length, per identification method.

    Attributes
    ----------
    plant, task, signal : str
    identifiers : list of str
    controller : str
    n_train : list of int
        The training lengths (samples), an axis of the grid.
    n_steps : int
        Closed-loop steps.
    seeds : int or list of int
    """

    plant: str = "pendulum"
    task: str = "pendulum_hard"
    signal: str = "prbs"
    identifiers: list[str] = field(default_factory=lambda: ["sindyc", "dmdc", "edmdc", "mlp", "residual"])
    controller: str = "nmpc"
    n_train: list[int] = field(default_factory=lambda: [30, 60, 120, 250, 500, 1000])
    n_steps: int = 250
    seeds: int | list[int] = 3

    def __post_init__(self):
        where = "data_efficiency config"
        _sweep.check_registered(where, plant=self.plant, task=self.task, signal=self.signal,
                                controller=self.controller)
        _sweep.check_names(f"{where}: identifiers", "identifier", self.identifiers, IDENTIFIERS)
        if not self.n_train or len(set(self.n_train)) != len(self.n_train):
            raise ConfigError(f"{where}: n_train: expected a non-empty list of distinct lengths, "
                              f"received {self.n_train!r}")
        for n in self.n_train:
            check_int(where, "n_train", n, 1, error=ConfigError)
        check_int(where, "n_steps", self.n_steps, 1, error=ConfigError)
        _sweep.check_seeds(where, self.seeds)


#: the reduced run (``--smoke``)
SMOKE = {"seeds": 2, "n_steps": 60, "n_train": [40, 200], "identifiers": ["dmdc", "sindyc"]}

COLUMNS = [("identifier", "model"), ("n_train", "samples"), ("median_ratio", "median cost ratio"), ("p25", "p25"),
           ("p75", "p75"), ("success_pct", "success %"), ("kept_up_pct", "kept up %"), ("failed", "failed")]


@dataclass(frozen=True)
class EfficiencyRow(Row):
    """One identification method at one training length, over seeds."""

    KEY = ("identifier", "n_train")

    identifier: str
    n_train: int
    summary: Summary


def run(config: Config = Config(), *, out=None, workers: int = 1) -> Result:
    """Run the ``data_efficiency`` scenario (a :class:`~idcontrol.scenarios.base.Result` of
    :class:`EfficiencyRow`); with ``out``, write ``results.json`` and ``data_efficiency.png``.
    Its grid (:func:`~idcontrol.scenarios._sweep.run_grid`) runs on ``workers`` processes.
    """
    t0 = time.perf_counter()
    cfg = config
    cells = run_grid(plant=cfg.plant, task=cfg.task, n_steps=cfg.n_steps, seeds=cfg.seeds, out=out, workers=workers,
                     name="data efficiency", signals=(cfg.signal,), identifiers=tuple(cfg.identifiers),
                     controllers=(cfg.controller,), n_train=tuple(cfg.n_train))
    rows = tuple(EfficiencyRow(identifier=ident, n_train=n, summary=summarize(g))
                 for (ident, n), g in sorted(group(cells, lambda r: (r.identifier, r.n_train)).items()))
    result = Result(NAME, cfg, rows, wall_time=time.perf_counter() - t0, columns=tuple(COLUMNS),
                    header=f"data efficiency: {cfg.controller} on {cfg.plant} ({cfg.task}), {cfg.seeds} seeds")
    result.write(out, {"data_efficiency.png": lambda: _figure(rows, cfg)})
    return result


def _figure(rows: tuple[EfficiencyRow, ...], cfg: Config):
    curves = {}
    for ident in sorted({r.identifier for r in rows}):
        rs = sorted((r for r in rows if r.identifier == ident), key=lambda r: r.n_train)
        curves[ident] = ([r.n_train for r in rs], [r.summary.median_ratio for r in rs], [r.summary.p25 for r in rs],
                         [r.summary.p75 for r in rs])
    return plot_ratio_curves(curves, xlabel="training samples",
                             title=f"data efficiency: {cfg.controller} on {cfg.plant} ({cfg.task})")


def main(argv=None) -> int:
    """``idcontrol run data_efficiency [options]``: the exit status (2 with one line for a bad option or config)."""
    return sweep_main(NAME, DESCRIPTION, Config(), run, argv, smoke=SMOKE)
