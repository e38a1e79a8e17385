"""One experiment = the whole data path for one choice of plant, signal, method, controller, seed.

``collect -> identify -> make_controller -> run_closed_loop`` (and the oracle run on
the true model) in one place, so that scenarios, the benchmark, notebooks and the
command line agree on what "SINDYc + NMPC on the pendulum, seed 3" means.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
import traceback
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import signals
from .closed_loop import run_closed_loop
from .control import CONTROLLERS, TASKS, make_controller
from .data import collect
from .envs import PLANTS, make_env, plant_spec
from .errors import ConfigError, IdcontrolError, IncompatibleError, check_name
from .estimation import ESTIMATORS, make_estimator
from .evaluation import evaluate_model
from .models import IDENTIFIERS, identify
from .signals import SIGNALS

#: lifted-space controllers need a model that is linear in a lifted space
_LIFTED_ONLY = {"koopman_mpc"}
_LIFTED_IDENTIFIERS = {"dmdc", "edmdc"}


@dataclass(frozen=True)
class Experiment:
    """What to run.

    The plant's facts come from its :class:`~idcontrol.envs.PlantSpec`: the default
    options of the signal, the scale of each state (what one unit of noise is) and
    whether the data is recorded in closed loop.

    Attributes
    ----------
    plant : str
        A registered plant (``ic.envs.PLANTS``): "cart", "pendulum", "pendulum_swingup", ...
    task : str
        Task preset name (``ic.control.TASKS``): "cart", "pendulum", "pendulum_hard",
        "cart_tracking", "pendulum_tracking", ...
    task_options : dict
        Keyword options of the task preset (``{"horizon": 80}``).
    signal : str
        Excitation signal name (``ic.signals.SIGNALS``); on a plant whose spec sets
        ``closed_loop_excitation`` (the pendulum) it is the dither of a closed-loop excitation.
    signal_options : dict
        Options of the signal, merged over the plant's defaults
        (:meth:`PlantSpec.signal_defaults <idcontrol.envs.PlantSpec.signal_defaults>`).
    n_train : int
        Training samples (transitions) recorded.
    n_episodes : int
        Episodes the training samples are split into.
    train_noise : float
        Measurement noise on the training data, as a fraction of each state's scale
        (:meth:`PlantSpec.state_scale <idcontrol.envs.PlantSpec.state_scale>`).
    identifier, identifier_options, controller, controller_options
        What ``ic.identify`` and ``ic.make_controller`` get.
    n_steps : int
        Closed-loop steps.
    x0 : tuple or None
        Closed-loop initial state; None (default): the task preset's start (``Task.x0``).
    noise : float
        Closed-loop measurement noise, fraction of each state's scale.
    mismatch : dict
        Plant parameters changed for the closed loop (the data is recorded on the
        nominal plant): ``{"masspole": 0.13}``.
    seed : int
    estimator : str or None
        State estimator the controller acts through (``ic.make_estimator``: "kf",
        "ekf", "mhe"), built on the identified model with the training data as
        ``data=``; None (default): the controller acts on the raw measurement.
    estimator_options : dict
        What ``ic.make_estimator`` gets besides the model and the data, e.g.
        ``{"disturbance": "input"}`` (needed by ``controller_options={"offset_free": True}``).
    """

    plant: str = "cart"
    task: str = "cart"
    signal: str = "prbs"
    signal_options: dict = field(default_factory=dict)
    n_train: int = 500
    n_episodes: int = 1
    train_noise: float = 0.0
    identifier: str = "dmdc"
    identifier_options: dict = field(default_factory=dict)
    controller: str = "mpc"
    controller_options: dict = field(default_factory=dict)
    n_steps: int = 300
    x0: tuple | None = None
    noise: float = 0.0
    mismatch: dict = field(default_factory=dict)
    seed: int = 0
    task_options: dict = field(default_factory=dict)
    # estimation (issue 16): left out of key() at their defaults, so earlier keys stand
    estimator: str | None = None
    estimator_options: dict = field(default_factory=dict)

    def __post_init__(self):
        check_name("plant", self.plant, PLANTS)
        check_name("task", self.task, TASKS)
        if not isinstance(self.task_options, dict):
            raise ConfigError(f"task_options: expected a table of the task preset's options, received "
                              f"{self.task_options!r}")
        check_name("signal", self.signal, SIGNALS)
        check_name("identifier", self.identifier, IDENTIFIERS)
        check_name("controller", self.controller, CONTROLLERS)
        for name in ("n_train", "n_episodes", "n_steps"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ConfigError(f"{name}: expected an int >= 1, received {v!r}")
        for name in ("train_noise", "noise"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not np.isfinite(v) or v < 0:
                raise ConfigError(f"{name}: expected a number >= 0, received {v!r}")
        check_compatible(self.identifier, self.controller)
        _check_estimator(self.estimator, self.estimator_options)

    def key(self) -> str:
        """A stable identifier of this experiment (used by the benchmark store).

        Empty ``task_options`` and the estimator fields at their defaults are left out of
        the hash, so that experiments keep the keys they had before those fields existed.
        """
        fields = dataclasses.asdict(self)
        if not fields["task_options"]:
            del fields["task_options"]
        for name in _ESTIMATOR_FIELDS:
            if fields[name] == _ESTIMATOR_FIELDS[name]:
                del fields[name]
        doc = json.dumps(fields, sort_keys=True, default=str)
        return hashlib.sha1(doc.encode()).hexdigest()[:16]

    def oracle(self) -> "Experiment":
        """The same experiment with the true model and the same controller kind."""
        ctrl = "mpc" if self.controller in _LIFTED_ONLY else self.controller
        return dataclasses.replace(self, identifier="true", identifier_options={}, controller=ctrl,
                                   train_noise=0.0)


#: the estimator fields and their defaults (left out of Experiment.key() at these)
_ESTIMATOR_FIELDS = {"estimator": None, "estimator_options": {}}


def _check_estimator(estimator, options) -> None:
    if estimator is not None:
        check_name("estimator", estimator, ESTIMATORS)
    if not isinstance(options, dict):
        raise ConfigError(f"estimator_options: expected a dict of options, received {options!r}")
    if options and estimator is None:
        raise ConfigError(f"estimator_options: expected no options without an estimator, received {options!r}")


def check_compatible(identifier: str, controller: str) -> None:
    """Refuse combinations that do not make sense, saying why."""
    if controller in _LIFTED_ONLY and identifier not in _LIFTED_IDENTIFIERS:
        raise IncompatibleError(
            f"{controller} needs a model that is linear in a lifted space ({', '.join(sorted(_LIFTED_IDENTIFIERS))}); "
            f"{identifier!r} is not: use controller 'mpc' or 'nmpc' with it")


@dataclass(frozen=True, eq=False)
class ExperimentResult:
    """What one experiment produced.

    ``result`` and ``oracle`` are None when the run failed; ``error`` then says why.
    """

    experiment: Experiment
    model: Any = None
    scores: Any = None
    result: Any = None
    oracle: Any = None
    cost_ratio: float | None = None
    fit_time: float | None = None
    wall_time: float = 0.0
    error: str | None = None

    @property
    def ok(self) -> bool:
        return self.error is None


def identifier_label(exp: Experiment) -> str:
    """The identifier as a report shows it: ``"true (mass ×1.3)"`` for a ruler (the true model with
    wrong parameters), ``"true"`` for the oracle, else the identifier's name."""
    if exp.identifier != "true" or not exp.identifier_options:
        return exp.identifier
    opts = exp.identifier_options
    parts = [f"{k} = {v:g}" for k, v in sorted(opts.get("plant_params", {}).items())]
    parts += [f"{k} ×{v:g}" for k, v in sorted(opts.get("param_scale", {}).items())]
    parts += [f"{k} = {v}" for k, v in sorted(opts.items()) if k not in ("plant_params", "param_scale")]
    return f"true ({', '.join(parts)})"


def make_task(exp: Experiment):
    """The task of ``exp``: its preset called with its ``task_options``."""
    return TASKS[exp.task](**exp.task_options)


def _scales(plant: str, n_x: int) -> np.ndarray:
    return plant_spec(plant).state_scale(n_x)


def collect_training_data(exp: Experiment, env=None):
    """The training data set of ``exp``: ``n_train`` samples in ``n_episodes`` episodes."""
    spec = plant_spec(exp.plant)
    sig = signals.make_signal(exp.signal, **{**spec.signal_defaults(exp.signal), **exp.signal_options})
    base_env = env or make_env(exp.plant)
    n_x = base_env.unwrapped.n_x
    noisy = exp.train_noise > 0
    per_episode = int(np.ceil(exp.n_train / exp.n_episodes))
    trajs = []
    for e in range(exp.n_episodes):
        seed = exp.seed * 1000 + e
        ep_env = make_env(exp.plant, max_steps=max(per_episode, 1),
                          measurement_noise=exp.train_noise * _scales(exp.plant, n_x) if noisy else 0.0,
                          noise_seed=seed + 17 if noisy else None)
        policy = sig
        if spec.closed_loop_excitation:
            policy = signals.closed_loop_excitation(ep_env, dither=sig)
        trajs.append(collect(ep_env, policy, n_steps=per_episode, seed=seed))
    return trajs


def collect_validation_data(exp: Experiment):
    """Separate data (other seeds) for the open-loop scores."""
    return collect_training_data(dataclasses.replace(exp, seed=exp.seed + 7919, n_episodes=1,
                                                     n_train=min(exp.n_train, 500), train_noise=0.0))


def run_experiment(exp: Experiment, *, oracle=None, evaluate: bool = True, catch: bool = True) -> ExperimentResult:
    """Run one experiment end to end.

    Parameters
    ----------
    exp : Experiment
    oracle : ClosedLoopResult, optional
        A precomputed oracle run (same plant, task, controller kind, seed, conditions);
        computed here when not given.
    evaluate : bool
        Also compute open-loop scores on validation data.
    catch : bool
        Turn an exception into ``ExperimentResult.error`` (the benchmark records
        failures with their reason) instead of raising.
    """
    t0 = time.perf_counter()
    try:
        data = collect_training_data(exp) if exp.identifier != "true" else None
        # the oracle knows the closed loop's plant, mismatch included; a ruler is that model with
        # deliberately wrong parameters (its identifier_options)
        model = identify(exp.identifier, data, **exp.identifier_options) if data is not None else \
            identify("true", plant=make_env(exp.plant, **exp.mismatch), **exp.identifier_options)
        scores = None
        if evaluate and exp.identifier != "true":
            scores = evaluate_model(model, collect_validation_data(exp))
        task = make_task(exp)
        ctrl = make_controller(exp.controller, model, task, **exp.controller_options)
        est = _estimator(exp, model, data)
        res = _closed_loop(exp, ctrl, task, estimator=est)
        if oracle is None and (exp.identifier != "true" or exp.identifier_options):
            oracle = run_experiment(exp.oracle(), evaluate=False, catch=False).result
        if oracle is not None:
            res = res.with_oracle(oracle)
        ratio = res.metrics.cost_ratio if oracle is not None else 1.0
        return ExperimentResult(experiment=exp, model=model, scores=scores, result=res, oracle=oracle,
                                cost_ratio=ratio, fit_time=model.fit_time,
                                wall_time=time.perf_counter() - t0)
    except Exception as exc:  # noqa: BLE001 - recorded with its reason, re-raised when catch=False
        if not catch:
            raise
        reason = f"{type(exc).__name__}: {exc}"
        if not isinstance(exc, IdcontrolError):
            reason += " | " + traceback.format_exc(limit=-2).strip().splitlines()[-3].strip()
        return ExperimentResult(experiment=exp, error=reason, wall_time=time.perf_counter() - t0)


def _estimator(exp: Experiment, model, data):
    """The estimator of ``exp`` on ``model``: covariances from the training data, or, for the
    true model (no data), the known closed-loop measurement noise as ``R_v``."""
    if exp.estimator is None:
        return None
    opts = dict(exp.estimator_options)
    if data is None and "R_v" not in opts and exp.noise > 0:
        n_x = model.n_x
        opts["R_v"] = (exp.noise * _scales(exp.plant, n_x)) ** 2
    return make_estimator(exp.estimator, model, data=data, **opts)


def _closed_loop(exp: Experiment, ctrl, task, estimator=None):
    env = make_env(exp.plant, **exp.mismatch, max_steps=max(exp.n_steps, 1))
    n_x = env.unwrapped.n_x
    # x0 None: run_closed_loop starts from the task's own start
    return run_closed_loop(env, ctrl, task, n_steps=exp.n_steps, seed=exp.seed, x0=exp.x0,
                           measurement_noise=exp.noise * _scales(exp.plant, n_x), estimator=estimator,
                           labels={"identifier": exp.identifier, "signal": exp.signal, "task": exp.task})
