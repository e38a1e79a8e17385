"""Randomised closed-loop stress test: nothing NaN, nothing outside the input bounds.

Episodes draw at random a plant, a model (identified ones, the oracle, and deliberately
broken ones: a model whose prediction turns NaN away from the data, and a model
with a badly wrong, unstable linear part), a controller that applies to it, an
initial state (also outside the task's state bounds) and a measurement-noise level.
Every applied input is checked: finite and inside [u_min, u_max].  Fallbacks and
failed solves are counted: they are allowed (they are how failures are handled),
a NaN or out-of-bound input is not.

``idcontrol run stress`` runs the full 10,000-step version and prints the counts; its exit
status is 1 when a NaN or out-of-bound input was applied.  ``idcontrol.stress`` is an
alias of this module.
"""

from __future__ import annotations

import dataclasses
import sys
import time
import warnings
from dataclasses import dataclass, field

import numpy as np

from ..closed_loop import run_closed_loop
from ..control import TASKS, make_controller
from ..data import collect
from ..envs import make_env
from ..errors import ConfigError, check_positive
from ..experiment import STATE_SCALES, TASK_X0
from ..models import LinearModel, identify
from ..models.base import Model
from ..signals import PRBS, closed_loop_excitation
from .common import check_positive_ints, check_workers, cli_main, prepare_out, table, write_json

NAME = "stress"
DESCRIPTION = "randomised closed-loop stress test: no NaN, no input outside its bounds"


class _BlowUpModel(Model):
    """Wraps a model; its prediction is NaN wherever |x| leaves a box (a model that blows up)."""

    name = "blows_up"

    def __init__(self, inner: Model, box: float):
        super().__init__(dt=inner.dt, n_x=inner.n_x, n_u=inner.n_u, state_names=inner.state_names,
                         input_names=inner.input_names)
        self.inner, self.box = inner, box

    def _predict(self, x, u):
        out = self.inner.predict(x, u)
        out[np.any(np.abs(x) > self.box, axis=1)] = np.nan
        return out

    def _casadi_expr(self, x, u):
        import casadi as ca
        nan_if_out = ca.if_else(ca.mmax(ca.fabs(x)) > self.box, np.nan, 0.0)
        return self.inner.casadi_step()(x, u) + nan_if_out


@dataclass(frozen=True)
class StressConfig:
    """Settings of the stress test.

    Attributes
    ----------
    total_steps : int
        Closed-loop steps in all (at least 10,000 in the full run).
    episode_steps : int
        Steps per episode.
    noise_levels : list of float
        Measurement noise, fraction of each state's scale.
    seed : int
    """

    total_steps: int = 10_000
    episode_steps: int = 100
    noise_levels: list[float] = field(default_factory=lambda: [0.0, 0.01, 0.05, 0.2])
    seed: int = 0

    def __post_init__(self):
        check_positive_ints(self, "total_steps", "episode_steps")
        if not self.noise_levels:
            raise ConfigError("noise_levels: expected at least one level, received []")
        for level in self.noise_levels:
            check_positive("StressConfig", "noise_levels", level, allow_zero=True, error=ConfigError)


#: the scenario's config (the common name of every scenario module)
Config = StressConfig
#: what ``--smoke`` changes
SMOKE = {"total_steps": 1500, "episode_steps": 50}

COLUMNS = [("combination", "plant/model/controller/task"), ("episodes", "episodes"), ("steps", "steps"),
           ("fallbacks", "fallback steps"), ("nan_or_oob", "NaN or out-of-bound"), ("refused", "refused at build")]


@dataclass(frozen=True)
class StressResult:
    """Counts of a stress run.

    Attributes
    ----------
    steps, episodes : int
    nan_actions, out_of_bounds_actions : int
        Applied inputs that were not finite / outside [u_min, u_max]: must be 0.
    fallback_steps, failed_solves, terminated_episodes : int
        Allowed (they are how failures are handled), counted.
    wall_time : float
        s.
    per_combination : dict
        "plant/model/controller/task" -> episodes, steps, fallbacks, NaN or
        out-of-bound inputs (or why the controller refused to build).
    config : StressConfig or None
        The run's settings.
    """

    steps: int
    episodes: int
    nan_actions: int
    out_of_bounds_actions: int
    fallback_steps: int
    failed_solves: int
    terminated_episodes: int
    wall_time: float
    per_combination: dict
    config: StressConfig | None = None

    @property
    def ok(self) -> bool:
        """No NaN and no out-of-bound input was applied."""
        return self.nan_actions == 0 and self.out_of_bounds_actions == 0

    @property
    def rows(self) -> list[dict]:
        """One row per combination (the table's)."""
        return [{"combination": k, **v} for k, v in sorted(self.per_combination.items())]

    def counts(self) -> dict:
        """The totals (everything but the per-combination table and the config)."""
        return {k: v for k, v in dataclasses.asdict(self).items() if k not in ("per_combination", "config")}

    def to_dict(self) -> dict:
        """What ``results.json`` holds."""
        doc = dataclasses.asdict(self)
        doc["config"] = dataclasses.asdict(self.config) if self.config is not None else None
        doc["ok"] = self.ok
        return doc

    def summary(self) -> str:
        """The per-combination table, the totals and the verdict."""
        totals = ", ".join(f"{k} = {v:.1f}" if isinstance(v, float) else f"{k} = {v}" for k, v in self.counts().items())
        verdict = "PASS: no NaN and no out-of-bound input" if self.ok else \
            "FAIL: NaN or out-of-bound inputs were applied"
        return f"{table(self.rows, COLUMNS)}\n\n{totals}\n{verdict}"


#: the scenario's result (the common name of every scenario module)
Result = StressResult


def _model_pool(plant: str, rng) -> dict[str, Model]:
    env = make_env(plant)
    if plant == "cart":
        data = [collect(env, PRBS(amplitude=10.0), n_steps=300, seed=int(rng.integers(1e6)))]
    else:
        data = [collect(env, closed_loop_excitation(env, dither=PRBS(amplitude=3.0, min_hold=3)), n_steps=400,
                        seed=int(rng.integers(1e6))) for _ in range(2)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pool = {name: identify(name, data) for name in ("dmdc", "edmdc", "sindyc", "mlp")}
    true = identify("true", plant=plant)
    pool["true"] = true
    pool["blows_up"] = _BlowUpModel(true, box=2.0 if plant == "pendulum" else 15.0)
    A, B = true.linearize(np.zeros(true.n_x), np.zeros(true.n_u))
    wrong = LinearModel(A + 0.05 * np.eye(true.n_x), -0.5 * B, dt=true.dt)  # unstable and wrong-signed input
    wrong.name = "wrong_linear"
    pool["wrong_linear"] = wrong
    return pool


def run_stress(config: StressConfig = StressConfig(), progress: bool = False) -> StressResult:
    """Run the stress test and return its counts (``progress``: a count line on stdout)."""
    rng = np.random.default_rng(config.seed)
    pools = {p: _model_pool(p, rng) for p in ("cart", "pendulum")}
    tasks = {"cart": ["cart"], "pendulum": ["pendulum", "pendulum_hard"]}
    counts = dict(steps=0, episodes=0, nan_actions=0, out_of_bounds_actions=0, fallback_steps=0, failed_solves=0,
                  terminated_episodes=0)
    per_combo: dict[str, dict] = {}
    controllers_built: dict[tuple, object] = {}
    t0 = time.perf_counter()
    while counts["steps"] < config.total_steps:
        plant = str(rng.choice(["cart", "pendulum"]))
        model_name = str(rng.choice(sorted(pools[plant])))
        model = pools[plant][model_name]
        kinds = ["lqr", "mpc", "nmpc"] + (["koopman_mpc"] if hasattr(model, "lift") else [])
        ctrl_name = str(rng.choice(kinds))
        task_name = str(rng.choice(tasks[plant]))
        task = TASKS[task_name]()
        key = (plant, model_name, ctrl_name, task_name)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                if key not in controllers_built:  # build once, reuse across episodes (reset() between)
                    controllers_built[key] = make_controller(ctrl_name, model, task)
                ctrl = controllers_built[key]
            except Exception as exc:  # refusing to build on a broken model is allowed; it must say why
                per_combo.setdefault("/".join(key), {"refused": f"{type(exc).__name__}: {exc}"[:200]})
                controllers_built[key] = None
                continue
            if ctrl is None:
                continue
            scales = np.asarray(STATE_SCALES[plant])
            x0 = np.asarray(TASK_X0[task_name], dtype=float) + rng.uniform(-1, 1, len(scales)) * 0.3 * scales
            if plant == "pendulum":
                x0[2] = np.clip(x0[2], -0.4, 0.4)  # start inside the termination angle (0.419 rad)
                x0[0] = np.clip(x0[0], -2.95, 2.95)
            noise = float(rng.choice(config.noise_levels))
            n = min(config.episode_steps, config.total_steps - counts["steps"])
            env = make_env(plant, max_steps=max(n, 1))
            res = run_closed_loop(env, ctrl, task, n_steps=n, seed=int(rng.integers(1e6)), x0=x0,
                                  measurement_noise=noise * scales)
        u = res.u
        bad_nan = int(np.sum(~np.all(np.isfinite(u), axis=1))) + res.metrics.n_invalid_actions
        oob = int(np.sum(np.any((u < task.u_min - 1e-9) | (u > task.u_max + 1e-9), axis=1)))
        counts["steps"] += res.n_steps
        counts["episodes"] += 1
        counts["nan_actions"] += bad_nan
        counts["out_of_bounds_actions"] += oob
        counts["fallback_steps"] += res.metrics.n_fallbacks
        counts["failed_solves"] += res.metrics.n_solver_failures
        counts["terminated_episodes"] += int(res.terminated)
        c = per_combo.setdefault("/".join(key), {"episodes": 0, "steps": 0, "fallbacks": 0, "nan_or_oob": 0})
        if "episodes" in c:
            c["episodes"] += 1
            c["steps"] += res.n_steps
            c["fallbacks"] += res.metrics.n_fallbacks
            c["nan_or_oob"] += bad_nan + oob
        if progress:
            print(f"\rstress: {counts['steps']}/{config.total_steps} steps, {counts['episodes']} episodes",
                  end="", file=sys.stderr, flush=True)
    if progress:
        print(file=sys.stderr)
    return StressResult(**counts, wall_time=time.perf_counter() - t0, per_combination=per_combo, config=config)


def run(config: StressConfig = StressConfig(), *, out=None, workers: int = 1) -> StressResult:
    """Run the stress test; with ``out``, write ``results.json`` there.

    The episodes draw from one random stream in turn: ``workers`` must be 1.
    """
    check_workers(NAME, workers)
    out = prepare_out(out)
    res = run_stress(config, progress=True)
    if out is not None:
        write_json(out / "results.json", res.to_dict())
    return res


def main(argv=None) -> int:
    """``idcontrol run stress [--smoke] [--seed N] [--out DIR]``: 0, 1 when an input was NaN or out of bounds,
    2 for a bad option."""
    return cli_main(NAME, DESCRIPTION, StressConfig(), run, argv, smoke=SMOKE, workers=False)
