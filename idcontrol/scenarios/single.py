"""Scenarios ``cart`` and ``pendulum``: collect, identify, control, compare with the oracle.

One identification method, one main controller (plus the other controllers named in
``compare``) on the same model; each controller is judged against the same
controller kind built on the true model.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from .common import default_out, fmt, parser, resolve_config, table, write_json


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


CART = SingleConfig()
PENDULUM = SingleConfig(plant="pendulum", task="pendulum", identifier="sindyc", controller="nmpc",
                        compare=["mpc", "lqr"], n_train=1000, n_episodes=2, n_steps=250)
SMOKE = {"n_train": 200, "n_steps": 60}
PENDULUM_SMOKE = {"n_train": 400, "n_steps": 50, "n_episodes": 1}

COLUMNS = [("identifier", "model"), ("controller", "controller"), ("cost", "cost"), ("oracle_cost", "oracle cost"),
           ("cost_ratio", "cost ratio"), ("violations", "violations"), ("settling_time", "settling [s]"),
           ("terminated", "terminated"), ("solve_p50_ms", "solve p50 [ms]"), ("solve_p95_ms", "solve p95 [ms]"),
           ("fit_ms", "fit [ms]"), ("error", "error")]


def run(argv=None, *, name: str = "cart"):
    from ..experiment import Experiment, check_compatible, run_experiment
    base = CART if name == "cart" else PENDULUM
    smoke = SMOKE if name == "cart" else PENDULUM_SMOKE
    p = parser(f"idcontrol run {name}", __doc__.splitlines()[0])
    args = p.parse_args(argv)
    cfg = resolve_config(base, args, smoke_overrides=smoke)
    out = Path(args.out) if args.out else default_out(name)
    out.mkdir(parents=True, exist_ok=True)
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
    print(f"{name}: {cfg.identifier} identified from {cfg.n_train} samples of {cfg.signal} "
          f"(seed {cfg.seed}); each controller against the same controller on the true model\n")
    print(table(rows, COLUMNS))
    first_ok = next((r for r in runs.values() if r.scores is not None), None)
    if first_ok is not None and hasattr(first_ok.scores, "summary"):
        print("\nopen-loop scores on validation data:\n" + first_ok.scores.summary())
    if model is not None:
        print("\nidentified model:\n" + model.equations())
    _figures(runs, out, name)
    write_json(out / "results.json", {"config": dataclasses.asdict(cfg), "rows": rows,
                                      "scores": first_ok.scores.to_dict() if first_ok and first_ok.scores else None,
                                      "wall_time": time.perf_counter() - t0})
    for ctrl, er in runs.items():
        er.result.save(out / f"{ctrl}")
        er.oracle.save(out / f"{ctrl}_oracle")
    print(f"\nresults and figures in {out}/")
    return rows


def _row(er) -> dict:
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


def _figures(runs, out: Path, name: str):
    if not runs:
        return
    from .. import plotting
    import matplotlib.pyplot as plt
    main = next(iter(runs))
    er = runs[main]
    pair = {f"{er.experiment.identifier} + {main}": er.result, f"true model + {er.oracle.labels.get('controller')}": er.oracle}
    for fname, fig in (("closed_loop.png", plotting.plot_closed_loop(pair, title=f"{name}: {main} on the true plant")),
                       ("phase.png", plotting.plot_closed_loop_phase(pair, 0, 1)),
                       ("solve_times.png", plotting.plot_solve_times({c: r.result for c, r in runs.items()}))):
        fig.savefig(out / fname, dpi=110)
        plt.close(fig)


def run_cart(argv=None):
    return run(argv, name="cart")


def run_pendulum(argv=None):
    return run(argv, name="pendulum")
