"""Scenario ``signals``: which excitation signal gives the best closed loop for a fixed data budget.

One small benchmark grid: every signal x identification method x seed, one controller,
the same number of training samples.  Beside the closed-loop cost ratio each signal's
informativity is shown (persistent-excitation order and the log-determinant of the
normalised information matrix of seed 0's data), so that "more informative" can be
compared with "better for control".

>>> from idcontrol.scenarios import signals          # doctest: +SKIP
>>> result = signals.run(signals.Config(seeds=2), out="out/signals", workers=2)
>>> result.rows[0].summary.median_ratio
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..data import informativity, stack_transitions
from ..errors import ConfigError, check_int
from ..experiment import Experiment, collect_training_data
from ..models import IDENTIFIERS
from ..plotting import plot_ratio_bars
from ..signals import SIGNALS
from . import _sweep
from ._sweep import Summary, group, run_grid, summarize, sweep_main
from .base import Result, Row

NAME = "signals"
DESCRIPTION = "which excitation signal gives the best closed loop for a data budget"


@dataclass(frozen=True)
class Config:
    """Which excitation signal gives the best closed loop for a fixed data budget.

    On the pendulum each signal is the dither of a closed-loop excitation.  The
    amplitudes are set so the signals have comparable size (``signal_options``).

    Attributes
    ----------
    plant, task : str
    signals : list of str
        The excitation signals compared.
    identifiers : list of str
    controller : str
    n_train : int
        Training samples per cell (the data budget).
    n_steps : int
        Closed-loop steps.
    seeds : int or list of int
        A count (0 .. n-1) or the seeds.
    signal_options : dict
        Signal name -> its options.
    """

    plant: str = "pendulum"
    task: str = "pendulum_hard"
    signals: list[str] = field(default_factory=lambda: ["step", "prbs", "arma", "sum_of_sines", "schroeder",
                                                        "uniform"])
    identifiers: list[str] = field(default_factory=lambda: ["edmdc", "sindyc"])
    controller: str = "nmpc"
    n_train: int = 150
    n_steps: int = 250
    seeds: int | list[int] = 5
    signal_options: dict = field(default_factory=lambda: {
        "step": {"amplitude": 3.0}, "prbs": {"amplitude": 3.0, "min_hold": 3},
        "arma": {"amplitude": 2.0, "ar": [0.8]}, "sum_of_sines": {"amplitude": 4.0, "frequencies": [0.3, 1.1, 2.3]},
        "schroeder": {"n_harmonics": 8, "power": 4.0}, "uniform": {"amplitude": 3.0, "hold": 3}})

    def __post_init__(self):
        where = "signals config"
        _sweep.check_registered(where, plant=self.plant, task=self.task, controller=self.controller)
        _sweep.check_names(f"{where}: signals", "signal", self.signals, SIGNALS)
        _sweep.check_names(f"{where}: identifiers", "identifier", self.identifiers, IDENTIFIERS)
        check_int(where, "n_train", self.n_train, 1, error=ConfigError)
        check_int(where, "n_steps", self.n_steps, 1, error=ConfigError)
        _sweep.check_seeds(where, self.seeds)


#: the reduced run (``--smoke``)
SMOKE = {"seeds": 2, "n_steps": 60, "signals": ["step", "prbs", "schroeder"], "identifiers": ["edmdc"]}

COLUMNS = [("signal", "signal"), ("identifier", "model"), ("median_ratio", "median cost ratio"), ("p25", "p25"),
           ("p75", "p75"), ("success_pct", "success %"), ("kept_up_pct", "kept up %"), ("violations", "violations/run"),
           ("pe_order", "PE order"), ("log_det", "log det(Φ'Φ/n)"), ("failed", "failed")]


@dataclass(frozen=True)
class SignalRow(Row):
    """One signal x identification method: the closed loop over seeds and the signal's informativity.

    Attributes
    ----------
    signal, identifier : str
    summary : Summary
    pe_order : int
        Persistent-excitation order of seed 0's training data.
    log_det : float
        ``log det(Φ'Φ / n)`` of seed 0's regressors ``Φ = [x, u]`` (``-inf`` when singular).
    """

    KEY = ("signal", "identifier")

    signal: str
    identifier: str
    summary: Summary
    pe_order: int
    log_det: float


def run(config: Config = Config(), *, out=None, workers: int = 1) -> Result:
    """Run the ``signals`` scenario (a :class:`~idcontrol.scenarios.base.Result` of :class:`SignalRow`); with
    ``out``, write ``results.json`` and ``signals.png`` there.
    The grid (:func:`~idcontrol.scenarios._sweep.run_grid`) runs on ``workers`` processes.
    """
    t0 = time.perf_counter()
    cfg = config
    cells = run_grid(plant=cfg.plant, task=cfg.task, n_steps=cfg.n_steps, seeds=cfg.seeds, out=out, workers=workers,
                     name="signals", signals=tuple(cfg.signals), identifiers=tuple(cfg.identifiers),
                     controllers=(cfg.controller,),
                     conditions=({"name": f"{cfg.n_train} samples", "n_train": cfg.n_train},),
                     signal_options=cfg.signal_options)
    info = _informativity(cfg)
    rows = tuple(SignalRow(signal=sig, identifier=ident, summary=summarize(g), **info[sig])
                 for (sig, ident), g in sorted(group(cells, lambda r: (r.signal, r.identifier)).items()))
    result = Result(NAME, cfg, rows, wall_time=time.perf_counter() - t0, columns=tuple(COLUMNS),
                    header=f"signals: {cfg.controller} on models from {cfg.n_train} samples per signal, {cfg.plant} "
                           f"({cfg.task}), {cfg.seeds} seeds")
    result.write(out, {"signals.png": lambda: _figure(rows)})
    return result


def _informativity(cfg: Config) -> dict[str, dict]:
    """PE order and log det of the normalised information matrix of seed 0's training data per signal."""
    out = {}
    for sig in cfg.signals:
        exp = Experiment(plant=cfg.plant, task=cfg.task, signal=sig, signal_options=cfg.signal_options.get(sig, {}),
                         n_train=cfg.n_train, identifier="dmdc", controller="mpc", seed=0)
        data = collect_training_data(exp)
        X, U, _ = stack_transitions(data)
        phi = np.hstack([X, U])
        sign, logdet = np.linalg.slogdet(phi.T @ phi / len(phi))
        out[sig] = {"pe_order": informativity(data).pe_order, "log_det": float(logdet) if sign > 0 else -math.inf}
    return out


def _figure(rows: tuple[SignalRow, ...]):
    idents = sorted({r.identifier for r in rows})
    sigs = list(dict.fromkeys(r.signal for r in rows))
    series = {ident: [next((r.summary.median_ratio for r in rows if r.signal == s and r.identifier == ident), None)
                      for s in sigs] for ident in idents}
    return plot_ratio_bars(sigs, series, xlabel="excitation signal",
                           title="which signal makes a model good enough for control")


def main(argv=None) -> int:
    """``idcontrol run signals [options]``: the exit status (2 with one line for a bad option or config)."""
    return sweep_main(NAME, DESCRIPTION, Config(), run, argv, smoke=SMOKE)
