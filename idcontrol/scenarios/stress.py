"""Randomised closed-loop stress test: what models and solvers propose, and what the safety layer does.

Episodes draw at random a plant, a model (identified ones, the oracle, and deliberately
broken ones: a model whose prediction turns NaN away from the data, and a model
with a badly wrong, unstable linear part), a controller that applies to it, an
initial state (also outside the task's state bounds) and a measurement-noise level.

Two things are counted apart, because ``Controller.act`` (the safety layer) clips and
replaces non-finite inputs and would hide a broken solver:

* **before the safety layer** (:func:`probe_controller` wraps the controller's
  ``_solve``): plans that are not finite (NaN), plans of a bounded controller (MPC,
  NMPC, Koopman MPC) whose inputs leave [u_min, u_max] by more than the solver's
  tolerance, exceptions of the solve, and exceptions while building a controller that
  are not a refusal with a reason (an :class:`~idcontrol.errors.IdcontrolError`);
* **the safety layer's interventions**: fallback steps (shifted plan, LQR), inputs
  clipped to the bounds, non-finite inputs replaced.

The verdict (:attr:`StressResult.ok`) fails when an *applied* input was NaN or out of
bounds (the safety layer failed), or when a *sound* model (the true model or an
identified one, not the deliberately broken ones) made a solver propose NaN or an
out-of-bound plan, or raise.  On the broken models the pre-safety counts are expected
to be non-zero: the test is that the safety layer handled them.

``idcontrol run stress`` runs the full 10,000-step version and prints the counts; its exit
status is 1 when the verdict fails.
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
from ..envs import default_task, make_env, plant_spec, task_plant
from ..errors import ConfigError, IdcontrolError, check_name, check_positive
from ..experiment import Experiment, collect_training_data
from ..models import LinearModel, identify
from ..models.base import Model
from .common import check_positive_ints, check_workers, cli_main, prepare_out, table, write_json

NAME = "stress"
DESCRIPTION = "randomised closed-loop stress test: no NaN, no input outside its bounds"


class _BlowUpModel(Model):
    """Wraps a model; its prediction is NaN wherever |x| leaves a box (a model that blows up).

    ``box`` is one half-width per state (or one for all), in state units."""

    name = "blows_up"

    def __init__(self, inner: Model, box):
        super().__init__(dt=inner.dt, n_x=inner.n_x, n_u=inner.n_u, state_names=inner.state_names,
                         input_names=inner.input_names)
        self.inner = inner
        self.box = np.broadcast_to(np.asarray(box, dtype=float), (inner.n_x,)).copy()

    def _predict(self, x, u):
        out = self.inner.predict(x, u)
        out[np.any(np.abs(x) > self.box, axis=1)] = np.nan
        return out

    def _casadi_expr(self, x, u):
        import casadi as ca
        nan_if_out = ca.if_else(ca.mmax(ca.fabs(x) - ca.DM(self.box)) > 0, np.nan, 0.0)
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
        Measurement noise, fraction of each state's scale (``PlantSpec.state_scale``).
    tasks : list of str
        Task presets drawn from (``ic.control.TASKS``): an episode draws a plant among
        theirs, then one of that plant's presets here.
    seed : int
    """

    total_steps: int = 10_000
    episode_steps: int = 100
    noise_levels: list[float] = field(default_factory=lambda: [0.0, 0.01, 0.05, 0.2])
    tasks: list[str] = field(default_factory=lambda: ["cart", "pendulum", "pendulum_hard"])
    seed: int = 0

    def __post_init__(self):
        check_positive_ints(self, "total_steps", "episode_steps")
        if not isinstance(self.tasks, list) or not self.tasks:
            raise ConfigError(f"tasks: expected a non-empty list of task presets, received {self.tasks!r}")
        for task in self.tasks:
            check_name("task", task, TASKS)
        if not self.noise_levels:
            raise ConfigError("noise_levels: expected at least one level, received []")
        for level in self.noise_levels:
            check_positive("StressConfig", "noise_levels", level, allow_zero=True, error=ConfigError)


#: the scenario's config (the common name of every scenario module)
Config = StressConfig
#: what ``--smoke`` changes
SMOKE = {"total_steps": 1500, "episode_steps": 50}

COLUMNS = [("combination", "plant/model/controller/task"), ("episodes", "episodes"), ("steps", "steps"),
           ("proposed_bad", "bad proposals (NaN, out of bounds, raised)"), ("fallbacks", "fallback steps"),
           ("clipped", "clipped"), ("nan_or_oob", "NaN or out-of-bound applied"), ("refused", "refused at build")]

#: models built deliberately broken: bad proposals on them are expected (the safety layer must handle them)
BROKEN_MODELS = ("blows_up", "wrong_linear")
#: controllers whose solver includes the input bounds (an out-of-bound plan is a solver defect; an
#: LQR's is saturation, which the safety layer clips by design)
BOUNDED_CONTROLLERS = ("mpc", "nmpc", "koopman_mpc")


@dataclass
class ProbeCounts:
    """What one controller proposed before the safety layer, and what the safety layer did.

    Attributes
    ----------
    solves : int
        Calls of the controller's solve.
    nan_proposals : int
        Plans with a non-finite input or state.
    out_of_bounds_proposals : int
        Plans of a bounded controller with an input outside [u_min, u_max] by more than
        ``tol`` (relative to the bound range).
    solver_exceptions : int
        Solves that raised.
    fallbacks, clipped, replaced : int
        Safety-layer interventions: steps applied from a fallback, first inputs clipped
        to the bounds, non-finite applied inputs replaced.
    """

    solves: int = 0
    nan_proposals: int = 0
    out_of_bounds_proposals: int = 0
    solver_exceptions: int = 0
    fallbacks: int = 0
    clipped: int = 0
    replaced: int = 0

    @property
    def bad_proposals(self) -> int:
        return self.nan_proposals + self.out_of_bounds_proposals + self.solver_exceptions


class _SolveProbe:
    """Stands in for a controller's ``_solve``: calls it and counts what it returns before ``act`` touches it."""

    def __init__(self, controller, counts: ProbeCounts, bounded: bool, tol: float):
        self.inner, self.counts, self.bounded = controller._solve, counts, bounded
        task = controller.task
        self.u_min, self.u_max = np.asarray(task.u_min, float), np.asarray(task.u_max, float)
        span = np.where(np.isfinite(self.u_max - self.u_min), self.u_max - self.u_min, 1.0)
        self.slack = tol * np.maximum(span, 1.0)

    def __call__(self, x):
        c = self.counts
        c.solves += 1
        try:
            plan = self.inner(x)
        except Exception:
            c.solver_exceptions += 1
            raise
        if plan is None:
            return plan
        u = np.asarray(plan.u, dtype=float)
        if not np.all(np.isfinite(u)) or (plan.x is not None and not np.all(np.isfinite(plan.x))):
            c.nan_proposals += 1
            return plan
        if self.bounded and np.any((u < self.u_min - self.slack) | (u > self.u_max + self.slack)):
            c.out_of_bounds_proposals += 1
        if u.shape[0] and np.any((u[0] < self.u_min) | (u[0] > self.u_max)):
            c.clipped += 1
        return plan


def probe_controller(controller, *, bounded: bool | None = None, tol: float = 1e-3) -> ProbeCounts:
    """Count what ``controller``'s solver proposes before the safety layer of ``act`` (from now on).

    Wraps the controller's ``_solve`` (the one place a plan comes from) in this
    instance only; the returned counts fill in as the controller acts.  Call
    :func:`count_interventions` after an episode for the safety layer's side.

    Parameters
    ----------
    controller : Controller
    bounded : bool, optional
        Its solver includes the input bounds (default: its name is one of
        :data:`BOUNDED_CONTROLLERS`).
    tol : float
        How far outside the bounds (fraction of the bound range, at least 1) a plan
        may lie, the solver's tolerance.
    """
    counts = ProbeCounts()
    if bounded is None:
        bounded = getattr(controller, "name", "") in BOUNDED_CONTROLLERS
    controller._solve = _SolveProbe(controller, counts, bounded, tol)
    return counts


def count_interventions(counts: ProbeCounts, result) -> ProbeCounts:
    """Add the safety layer's interventions of one closed loop (``result.step_info``, ``result.metrics``)."""
    counts.fallbacks += sum(1 for i in result.step_info if i is not None and getattr(i, "fallback", None))
    counts.replaced += int(result.metrics.n_invalid_actions)
    return counts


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
    nan_proposals, out_of_bounds_proposals, solver_exceptions, build_errors : int
        Before the safety layer (:class:`ProbeCounts`), all models; ``build_errors``:
        exceptions while building a controller that were not a refusal with a reason.
    sound_bad_proposals : int
        The same on the sound models (not :data:`BROKEN_MODELS`): must be 0.
    clipped_steps, replaced_actions : int
        Safety-layer interventions besides the fallbacks.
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
    nan_proposals: int = 0
    out_of_bounds_proposals: int = 0
    solver_exceptions: int = 0
    build_errors: int = 0
    sound_bad_proposals: int = 0
    clipped_steps: int = 0
    replaced_actions: int = 0

    @property
    def ok(self) -> bool:
        """No NaN and no out-of-bound input was applied, and no sound model's solver proposed one or raised."""
        return (self.nan_actions == 0 and self.out_of_bounds_actions == 0 and self.sound_bad_proposals == 0
                and self.build_errors == 0)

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
        if self.ok:
            verdict = "PASS: no NaN or out-of-bound input applied, no bad proposal from a sound model"
        elif self.nan_actions or self.out_of_bounds_actions:
            verdict = "FAIL: NaN or out-of-bound inputs were applied"
        elif self.build_errors:
            verdict = "FAIL: building a controller raised an error that is not a refusal with a reason"
        else:
            verdict = "FAIL: a solver on a sound model proposed NaN or an out-of-bound plan, or raised"
        return f"{table(self.rows, COLUMNS)}\n\n{totals}\n{verdict}"


#: the scenario's result (the common name of every scenario module)
Result = StressResult


def broken_models(plant: str) -> dict[str, Model]:
    """The deliberately broken models of ``plant``, built on its true model.

    ``blows_up`` predicts NaN once a state leaves half its scale (``PlantSpec.state_scale``:
    inside what a task allows, outside most of the data); ``wrong_linear`` is the
    linearisation at the origin made unstable, with the input's sign reversed.
    """
    true = identify("true", plant=plant)
    A, B = true.linearize(np.zeros(true.n_x), np.zeros(true.n_u))
    wrong = LinearModel(A + 0.05 * np.eye(true.n_x), -0.5 * B, dt=true.dt)  # unstable and wrong-signed input
    wrong.name = "wrong_linear"
    return {"blows_up": _BlowUpModel(true, box=0.5 * plant_spec(plant).state_scale(true.n_x)),
            "wrong_linear": wrong}


def _model_pool(plant: str, rng) -> dict[str, Model]:
    """The identified models (from 2 x 400 samples of the plant's own excitation), the true one, the broken ones."""
    exp = Experiment(plant=plant, task=default_task(plant), n_train=800, n_episodes=2, seed=int(rng.integers(1e6)))
    data = collect_training_data(exp)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pool = {name: identify(name, data) for name in ("dmdc", "edmdc", "sindyc", "mlp")}
    pool["true"] = identify("true", plant=plant)
    pool.update(broken_models(plant))
    return pool


def random_start(env, task, rng) -> np.ndarray:
    """The task's start moved by up to 30 % of each state's scale (also outside the state bounds), drawn
    from ``rng``; halved towards the task's start until the plant does not terminate there."""
    plant = env.unwrapped
    scales = plant_spec(plant.plant_name).state_scale(plant.n_x)
    x0 = np.zeros(plant.n_x) if task.x0 is None else np.asarray(task.x0, dtype=float)
    step = rng.uniform(-1, 1, plant.n_x) * 0.3 * scales
    for _ in range(30):
        if not plant.terminates(x0 + step):
            break
        step = 0.5 * step
    return x0 + step


def run_stress(config: StressConfig = StressConfig(), progress: bool = False) -> StressResult:
    """Run the stress test and return its counts (``progress``: a count line on stdout)."""
    rng = np.random.default_rng(config.seed)
    plants = list(dict.fromkeys(task_plant(t) for t in config.tasks))
    tasks = {p: [t for t in config.tasks if task_plant(t) == p] for p in plants}
    pools = {p: _model_pool(p, rng) for p in plants}
    counts = dict(steps=0, episodes=0, nan_actions=0, out_of_bounds_actions=0, fallback_steps=0, failed_solves=0,
                  terminated_episodes=0, nan_proposals=0, out_of_bounds_proposals=0, solver_exceptions=0,
                  build_errors=0, sound_bad_proposals=0, clipped_steps=0, replaced_actions=0)
    probes: dict[tuple, ProbeCounts] = {}
    per_combo: dict[str, dict] = {}
    controllers_built: dict[tuple, object] = {}
    t0 = time.perf_counter()
    while counts["steps"] < config.total_steps:
        plant = str(rng.choice(plants))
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
            except Exception as exc:  # noqa: BLE001 - refusing with a reason is allowed, any other error is counted
                refused = isinstance(exc, IdcontrolError)
                per_combo.setdefault("/".join(key), {"refused": ("" if refused else "ERROR ")
                                                     + f"{type(exc).__name__}: {exc}"[:200]})
                controllers_built[key] = None
                counts["build_errors"] += 0 if refused else 1
                continue
            if ctrl is None:
                continue
            n = min(config.episode_steps, config.total_steps - counts["steps"])
            env = make_env(plant, max_steps=max(n, 1))
            x0 = random_start(env, task, rng)
            scales = plant_spec(plant).state_scale(env.unwrapped.n_x)
            noise = float(rng.choice(config.noise_levels))
            if key not in probes:
                probes[key] = probe_controller(ctrl)
            probe = probes[key]
            before = dataclasses.replace(probe)
            res = run_closed_loop(env, ctrl, task, n_steps=n, seed=int(rng.integers(1e6)), x0=x0,
                                  measurement_noise=noise * scales)
            count_interventions(probe, res)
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
        delta = {f.name: getattr(probe, f.name) - getattr(before, f.name) for f in dataclasses.fields(ProbeCounts)}
        counts["nan_proposals"] += delta["nan_proposals"]
        counts["out_of_bounds_proposals"] += delta["out_of_bounds_proposals"]
        counts["solver_exceptions"] += delta["solver_exceptions"]
        bad = delta["nan_proposals"] + delta["out_of_bounds_proposals"] + delta["solver_exceptions"]
        if model_name not in BROKEN_MODELS:
            counts["sound_bad_proposals"] += bad
        counts["clipped_steps"] += delta["clipped"]
        counts["replaced_actions"] += delta["replaced"]
        c = per_combo.setdefault("/".join(key), {"episodes": 0, "steps": 0, "proposed_bad": 0, "fallbacks": 0,
                                                 "clipped": 0, "nan_or_oob": 0})
        if "episodes" in c:
            c["episodes"] += 1
            c["steps"] += res.n_steps
            c["proposed_bad"] += bad
            c["fallbacks"] += res.metrics.n_fallbacks
            c["clipped"] += delta["clipped"]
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
