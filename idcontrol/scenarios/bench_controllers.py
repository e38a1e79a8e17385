"""Scenario ``bench_controllers``: per-step solve times of every controller on both plants.

For each plant (by default the cart and the pendulum), model and controller it builds the controller once
(the build time is reported apart), runs it in closed loop on the true plant with
:func:`idcontrol.run_closed_loop` and reports the wall time of ``act`` per step
(median, 95th percentile, max, in ms), the solver's own iteration count, the
fallbacks and the closed-loop cost.  Linear MPC is set up once and only updated in
the loop: the scenario counts OSQP ``setup`` calls during the closed loops and fails
when there is one.

Timings are wall-clock on this machine: run it on an idle machine, with ``repeat``
to see the spread.  (``idcontrol speed`` compares against the peer libraries.)
"""

from __future__ import annotations

import functools
import time
import warnings
from dataclasses import dataclass, field

import numpy as np

from .. import plotting
from ..closed_loop import run_closed_loop
from ..control import CONTROLLERS, TASKS, make_controller
from ..control.lifted import is_lifted
from ..envs import PLANTS, default_task, make_env, task_plant
from ..errors import ConfigError, check_bool, check_name
from ..experiment import Experiment, collect_training_data
from ..models import IDENTIFIERS, identify
from .base import Result, Row, task_start
from .common import Flag, check_positive_ints, cli_main, prepare_out

NAME = "bench_controllers"
DESCRIPTION = "per-step solve times of every controller on both plants (OSQP set up once, checked)"

# (label, registry name, options); koopman_mpc only where the model is lifted-linear
VARIANTS = [
    ("lqr", "lqr", {}),
    ("mpc", "mpc", {}),
    ("mpc relin", "mpc", {"relinearize": True}),
    ("nmpc ipopt", "nmpc", {}),
    ("nmpc sqp/qrqp", "nmpc", {"solver": "sqpmethod"}),
    ("koopman_mpc", "koopman_mpc", {}),
]


@dataclass(frozen=True)
class Config:
    """Settings of the ``bench_controllers`` scenario.

    Attributes
    ----------
    plants : list of str
        Plants benchmarked (registered plants, ``idcontrol list``).
    tasks : dict
        Plant -> the task preset its controllers run (default: the plant's default task).
    identifiers : dict
        Plant -> the identification methods whose models run beside the true one (default: DMDc and
        EDMDc; ``quick`` keeps the first).  The data is the benchmark's for the plant (its
        :class:`~idcontrol.envs.PlantSpec`'s signal defaults and excitation), ``n_train`` samples in two
        episodes.
    n_train : int
        Training samples.
    controllers : list of str
        Controller kinds (registry names) whose variants run; ``--controller`` picks one.
    n_steps : int
        Closed-loop steps per run (``--steps``).
    repeat : int
        Runs per controller (seeds ``seed`` .. ``seed + repeat - 1``); times are pooled (``--repeat``).
    quick : bool
        Fewer models: no EDMDc (``--quick``).
    seed : int
        Seed of the training data and of the first closed loop.
    """

    plants: list[str] = field(default_factory=lambda: ["cart", "pendulum"])
    tasks: dict = field(default_factory=lambda: {"cart": "cart", "pendulum": "pendulum"})
    identifiers: dict = field(default_factory=lambda: {"cart": ["dmdc", "edmdc"], "pendulum": ["sindyc", "edmdc"]})
    n_train: int = 1000
    controllers: list[str] = field(default_factory=lambda: ["lqr", "mpc", "nmpc", "koopman_mpc"])
    n_steps: int = 250
    repeat: int = 1
    quick: bool = False
    seed: int = 0

    def __post_init__(self):
        if not self.plants or not self.controllers:
            raise ConfigError(f"plants, controllers: expected at least one each, received {self.plants!r}, "
                              f"{self.controllers!r}")
        for p in self.plants:
            check_name("plant", p, PLANTS)
        for plant, task in self.tasks.items():
            check_name("task", task, TASKS)
            if task_plant(task) != plant:
                raise ConfigError(f"tasks.{plant}: expected a task preset of plant {plant!r}, received {task!r} "
                                  f"(a task of {task_plant(task)!r})")
        for plant, names in self.identifiers.items():
            for name in names:
                check_name("identifier", name, IDENTIFIERS)
        for c in self.controllers:
            check_name("controller", c, CONTROLLERS)
        check_positive_ints(self, "n_steps", "repeat", "n_train")
        check_bool("Config", "quick", self.quick, error=ConfigError)


SMOKE = {"n_steps": 30, "quick": True}
FLAGS = (Flag("--steps", "n_steps", int, "closed-loop steps per run (default 250)"),
         Flag("--repeat", "repeat", int, "runs per controller; times are pooled (default 1)"),
         Flag("--quick", "quick", bool, "fewer models (no EDMDc)"))

COLUMNS = [("plant", "plant"), ("model", "model"), ("controller", "controller"), ("build_s", "build [s]"),
           ("median_ms", "median [ms]"), ("p95_ms", "p95 [ms]"), ("max_ms", "max [ms]"),
           ("iterations_median", "iter median"), ("fallbacks", "fallbacks"), ("cost", "cost")]


@dataclass(frozen=True)
class BenchRow(Row):
    """One plant, model and controller variant: build time (s), ``act`` wall time median / p95 / max (ms),
    median solver iterations, fallbacks, closed-loop cost of the last run, OSQP ``setup`` calls in the loop
    (0)."""

    KEY = ("plant", "model", "controller")

    plant: str
    model: str
    controller: str
    build_s: float
    median_ms: float
    p95_ms: float
    max_ms: float
    iterations_median: float | None
    fallbacks: int
    cost: float
    osqp_setups_in_loop: int


def _models(cfg: Config, plant: str):
    """The plant, its models (the true one and the configured identifiers' on the benchmark's data for the plant),
    the task and its start."""
    task_name = cfg.tasks.get(plant, default_task(plant))
    exp = Experiment(plant=plant, task=task_name, n_train=cfg.n_train, n_episodes=2, seed=cfg.seed)
    data = collect_training_data(exp)
    names = list(cfg.identifiers.get(plant, ["dmdc", "edmdc"]))
    models = {"true": identify("true", plant=plant)}
    for name in names[:1] if cfg.quick else names:
        models[name] = identify(name, data)
    task = TASKS[task_name]()
    return make_env(plant), models, task, task_start(task_name)


class _SetupCounter:
    """Counts OSQP.setup calls during the closed loop (there must be none)."""

    def __enter__(self):
        import osqp
        self.n = 0
        self._orig = osqp.OSQP.setup
        counter = self

        def setup(solver, *a, **k):
            counter.n += 1
            return counter._orig(solver, *a, **k)

        osqp.OSQP.setup = setup
        return self

    def __exit__(self, *exc):
        import osqp
        osqp.OSQP.setup = self._orig


def run(config: Config = Config(), *, out=None, workers: int = 1) -> Result:
    """Run ``bench_controllers`` (a :class:`~idcontrol.scenarios.base.Result` of :class:`BenchRow`;
    ``result.runs`` maps plant -> "model / controller" -> its first closed loop); with ``out``, write
    ``results.json`` and one solve-time figure per plant there.

    The controllers run in turn in this process (``workers`` is accepted for the common
    signature; timing them side by side in several processes would measure the contention).
    Raises RuntimeError when OSQP's ``setup`` was called inside a closed loop.
    """
    cfg = config
    out = prepare_out(out)
    t_start = time.perf_counter()
    rows, runs = [], {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")   # fallback/Riccati warnings are counted in the table instead
        for plant in cfg.plants:
            env, models, task, x0 = _models(cfg, plant)
            runs[plant] = {}
            for mname, model in models.items():
                for label, name, opts in VARIANTS:
                    if name not in cfg.controllers or (name == "koopman_mpc" and not is_lifted(model)):
                        continue
                    if opts.get("relinearize") and getattr(model, "is_linear", False):
                        continue   # a linear model needs no relinearisation
                    t0 = time.perf_counter()
                    ctrl = make_controller(name, model, task, **opts)
                    build = time.perf_counter() - t0
                    times, iters, fallbacks, cost = [], [], 0, float("nan")
                    with _SetupCounter() as setups:
                        for r in range(cfg.repeat):
                            res = run_closed_loop(env, ctrl, task, n_steps=cfg.n_steps, seed=cfg.seed + r, x0=x0)
                            times.extend(res.solve_times)
                            iters.extend(i.iterations for i in res.step_info
                                         if i is not None and i.iterations is not None)
                            fallbacks += res.metrics.n_fallbacks
                            cost = float(res.cost)
                            if r == 0:
                                runs[plant][f"{mname} / {label}"] = res
                    if setups.n:
                        raise RuntimeError(f"{label}: OSQP.setup was called {setups.n} times in the loop")
                    t = np.asarray(times) * 1e3
                    rows.append(BenchRow(plant=plant, model=mname, controller=label, build_s=build,
                                         median_ms=float(np.median(t)), p95_ms=float(np.percentile(t, 95)),
                                         max_ms=float(t.max()),
                                         iterations_median=float(np.median(iters)) if iters else None,
                                         fallbacks=int(fallbacks), cost=cost, osqp_setups_in_loop=setups.n))
    wall = time.perf_counter() - t_start
    result = Result(NAME, cfg, rows, wall_time=wall, columns=tuple(COLUMNS), artifacts={"runs": runs},
                    header=f"bench_controllers: act() wall time per step, {cfg.n_steps} steps x {cfg.repeat} run(s) "
                           f"per controller on the true plant (wall clock on this machine)",
                    footer=f"wall time {wall:.1f} s")
    result.write(out, {f"solve_times_{plant}.png": functools.partial(
        plotting.plot_solve_times, plant_runs, title=f"{plant}: act() wall time per step")
        for plant, plant_runs in runs.items() if plant_runs})
    return result


def main(argv=None) -> int:
    """``idcontrol run bench_controllers [--steps N] [--repeat R] [--quick] [--smoke] [--out DIR]``."""
    return cli_main(NAME, DESCRIPTION, Config(), run, argv, smoke=SMOKE, workers=False, flags=FLAGS)
