"""What the ``cart`` and ``pendulum`` scenarios share: collect, identify, control, compare with the oracle.

One identification method, one main controller (plus the other controllers named in
``compare``) on the same model; each controller is judged against the same
controller kind built on the true model.  :mod:`~idcontrol.scenarios.cart` and
:mod:`~idcontrol.scenarios.pendulum` differ only in their defaults.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .. import plotting
from ..experiment import Experiment, ExperimentResult, check_compatible, run_experiment
from .common import check_names, check_positive_ints, prepare_out, save_figure, table, write_json


@dataclass(frozen=True)
class SingleConfig:
    """Settings of the cart / pendulum scenario (any field may be set in the TOML file).

    Attributes
    ----------
    plant, task : str
        Plant and task preset ("cart"/"cart", "pendulum"/"pendulum" or "pendulum_hard").
    identifier, controller, signal : str
        Identification method, main controller, excitation signal.
    compare : list of str
        Further controllers run on the same model (each against its own oracle).
    n_train, n_episodes : int
        Training samples and the episodes they are recorded in.
    n_steps : int
        Closed-loop steps.
    seed : int
    signal_options, identifier_options, controller_options : dict
    """

    plant: str = "cart"
    task: str = "cart"
    identifier: str = "dmdc"
    controller: str = "mpc"
    signal: str = "prbs"
    compare: list[str] = field(default_factory=lambda: ["lqr"])
    n_train: int = 500
    n_episodes: int = 1
    n_steps: int = 300
    seed: int = 0
    signal_options: dict = field(default_factory=dict)
    identifier_options: dict = field(default_factory=dict)
    controller_options: dict = field(default_factory=dict)

    def __post_init__(self):
        check_names(task=self.task, identifier=self.identifier, controller=self.controller, signal=self.signal)
        for ctrl in self.compare:
            check_names(controller=ctrl)
        check_positive_ints(self, "n_train", "n_episodes", "n_steps")


COLUMNS = [("identifier", "model"), ("controller", "controller"), ("cost", "cost"), ("oracle_cost", "oracle cost"),
           ("cost_ratio", "cost ratio"), ("violations", "violations"), ("settling_time", "settling [s]"),
           ("terminated", "terminated"), ("solve_p50_ms", "solve p50 [ms]"), ("solve_p95_ms", "solve p95 [ms]"),
           ("fit_ms", "fit [ms]"), ("error", "error")]


@dataclass(frozen=True)
class SingleResult:
    """What one cart / pendulum run found.

    Attributes
    ----------
    name : str
        The scenario ("cart" or "pendulum").
    config : SingleConfig
    rows : list of dict
        One row per controller (the table's columns; ``error`` for one that failed or
        was skipped).
    scores : ModelScores or None
        Open-loop scores of the model on validation data.
    equations : str or None
        The identified model, as text.
    wall_time : float
        s.
    runs : dict
        Controller -> :class:`~idcontrol.experiment.ExperimentResult` of the runs that
        worked (closed loops, oracle runs, the model); not part of :meth:`to_dict`.
    """

    name: str
    config: SingleConfig
    rows: list[dict]
    scores: Any
    equations: str | None
    wall_time: float
    runs: dict[str, ExperimentResult] = field(default_factory=dict, repr=False, compare=False)

    def row(self, controller: str) -> dict:
        """The row of ``controller``."""
        return next(r for r in self.rows if r["controller"] == controller)

    def to_dict(self) -> dict:
        """What ``results.json`` holds."""
        return {"config": dataclasses.asdict(self.config), "rows": self.rows,
                "scores": self.scores.to_dict() if self.scores is not None else None, "wall_time": self.wall_time}

    def summary(self) -> str:
        """The header, the table, the open-loop scores and the model's equations."""
        cfg = self.config
        parts = [f"{self.name}: {cfg.identifier} identified from {cfg.n_train} samples of {cfg.signal} "
                 f"(seed {cfg.seed}); each controller against the same controller on the true model\n",
                 table(self.rows, COLUMNS)]
        if self.scores is not None and hasattr(self.scores, "summary"):
            parts.append("\nopen-loop scores on validation data:\n" + self.scores.summary())
        if self.equations is not None:
            parts.append("\nidentified model:\n" + self.equations)
        return "\n".join(parts)


def run_single(name: str, config: SingleConfig, out=None) -> SingleResult:
    """The cart / pendulum scenario ``name`` with ``config``; writes results and figures to ``out``."""
    cfg = config
    out = prepare_out(out)
    controllers = [cfg.controller] + [c for c in cfg.compare if c != cfg.controller]
    check_compatible(cfg.identifier, cfg.controller)
    rows, runs = [], {}
    t0 = time.perf_counter()
    model = None
    for ctrl in controllers:
        try:
            check_compatible(cfg.identifier, ctrl)
        except Exception as exc:  # a compared controller that does not apply is skipped, with the reason
            rows.append({"identifier": cfg.identifier, "controller": ctrl, "error": f"skipped: {exc}"})
            continue
        exp = Experiment(plant=cfg.plant, task=cfg.task, signal=cfg.signal, signal_options=cfg.signal_options,
                         n_train=cfg.n_train, n_episodes=cfg.n_episodes, identifier=cfg.identifier,
                         identifier_options=cfg.identifier_options, controller=ctrl,
                         controller_options=cfg.controller_options if ctrl == cfg.controller else {},
                         n_steps=cfg.n_steps, seed=cfg.seed)
        print(f"[{len(rows) + 1}/{len(controllers)}] {cfg.identifier} + {ctrl}: identify, control, oracle ...",
              file=sys.stderr, flush=True)
        er = run_experiment(exp, evaluate=model is None)
        rows.append(_row(er))
        if er.ok:
            model = model or er.model
            runs[ctrl] = er
    first_ok = next((r for r in runs.values() if r.scores is not None), None)
    result = SingleResult(name=name, config=cfg, rows=rows, scores=first_ok.scores if first_ok else None,
                          equations=model.equations() if model is not None else None,
                          wall_time=time.perf_counter() - t0, runs=runs)
    if out is not None:
        _figures(runs, out, name)
        write_json(out / "results.json", result.to_dict())
        for ctrl, er in runs.items():
            er.result.save(out / f"{ctrl}")
            er.oracle.save(out / f"{ctrl}_oracle")
    return result


def _row(er: ExperimentResult) -> dict:
    exp = er.experiment
    row = {"identifier": exp.identifier, "controller": exp.controller}
    if not er.ok:
        row["error"] = er.error
        return row
    m = er.result.metrics
    row.update(cost=m.cost, oracle_cost=er.oracle.cost, cost_ratio=m.cost_ratio, violations=m.n_violations,
               settling_time=m.settling_time, terminated=m.terminated, solve_p50_ms=1e3 * m.solve_time_median,
               solve_p95_ms=1e3 * m.solve_time_p95, fit_ms=1e3 * er.fit_time,
               oracle_terminated=er.oracle.terminated)
    return row


def _figures(runs: dict[str, ExperimentResult], out: Path, name: str) -> None:
    if not runs:
        return
    main = next(iter(runs))
    er = runs[main]
    pair = {f"{er.experiment.identifier} + {main}": er.result,
            f"true model + {er.oracle.labels.get('controller')}": er.oracle}
    for fname, fig in (("closed_loop.png", plotting.plot_closed_loop(pair, title=f"{name}: {main} on the true plant")),
                       ("phase.png", plotting.plot_closed_loop_phase(pair, 0, 1)),
                       ("solve_times.png", plotting.plot_solve_times({c: r.result for c, r in runs.items()}))):
        save_figure(fig, out / fname)
