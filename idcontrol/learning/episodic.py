"""Offline learning between episodes: refit the model on all data so far, rebuild, run again.

The notes' "offline learning involves adapting the controller between trials or
episodes while collecting data".  :func:`learn_episodic` does exactly that:

1. episode 0's model is fitted on an initial data set (recorded with an excitation
   signal, or given);
2. the controller built on it runs one episode on the plant, optionally with a
   dither added to its input (so that the closed-loop data is informative: without
   it the input is nearly a linear function of the state);
3. the episode's measured states and applied inputs join the data set, the model is
   refitted on all of it (or on the most recent ``data_window`` data sets), the
   controller is rebuilt, and the next episode runs.

Every episode is scored against the oracle, the same controller kind on the true
model of the plant the episodes run on, run from the same initial state with the
same dither, so the cost ratio compares like with like.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .. import signals
from ..closed_loop import run_closed_loop
from ..control import make_controller
from ..data import Trajectory, as_trajectories, collect
from ..errors import DataError, IdcontrolError, check_options
from ..models import identify

__all__ = ["learn_episodic", "EpisodicResult", "EpisodeRecord", "Dithered"]


class Dithered:
    """A controller whose input gets ``dither[k]`` added at step ``k``, clipped to ``[u_min, u_max]``.

    ``name``, ``model`` and ``last_info`` are the wrapped controller's, so a closed-loop
    result records it as that controller; ``u`` in the result is what the plant got.
    ``update_model`` and ``set_reference`` go to the wrapped controller where it has
    them (so the closed loop's ``model_update`` and ``reference`` hooks reach it).
    """

    _FORWARDED = ("update_model", "set_reference")

    def __init__(self, controller, dither: np.ndarray, u_min, u_max):
        self.controller, self.dither = controller, np.asarray(dither, dtype=float)
        self.u_min, self.u_max = np.asarray(u_min, dtype=float), np.asarray(u_max, dtype=float)
        self.name = getattr(controller, "name", type(controller).__name__)
        self._k = 0

    def __getattr__(self, name):
        # only reached for names not set on the instance: forward the optional controller methods
        if name in Dithered._FORWARDED:
            return getattr(self.controller, name)
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    @property
    def model(self):
        return getattr(self.controller, "model", None)

    def reset(self):
        self._k = 0
        self.controller.reset()

    def act(self, x):
        u = np.asarray(self.controller.act(x), dtype=float)
        d = self.dither[min(self._k, len(self.dither) - 1)] if len(self.dither) else 0.0
        self._k += 1
        return np.clip(u + d, self.u_min, self.u_max)

    @property
    def last_info(self):
        return getattr(self.controller, "last_info", None)


@dataclass(frozen=True, eq=False)
class EpisodeRecord:
    """One episode of :func:`learn_episodic`.

    Attributes
    ----------
    episode : int
    model : Model
        The model the episode's controller was built on.
    result : ClosedLoopResult
        The episode on the plant (with the dither, if any).
    oracle : ClosedLoopResult or None
        The oracle's run with the same initial state and dither.
    cost_ratio : float
        ``result.cost / oracle.cost`` (``inf`` when only this run terminated); nan
        without an oracle.
    n_train : int
        Transitions in the data set the model was fitted on.
    fit_time : float
        Seconds spent identifying the model.
    error : str or None
        Why the refit (or the controller on the refitted model) failed, if it did; the
        episode then ran on the previous model.
    """

    episode: int
    model: Any
    result: Any
    oracle: Any
    cost_ratio: float
    n_train: int
    fit_time: float
    error: str | None = None

    def row(self) -> dict:
        r = self.result
        return {"episode": self.episode, "n_train": self.n_train, "cost": r.cost,
                "oracle_cost": None if self.oracle is None else self.oracle.cost, "cost_ratio": self.cost_ratio,
                "terminated": r.terminated, "success": r.metrics.success,
                "time_to_upright": r.metrics.time_to_upright, "steps": r.n_steps, "violations": r.metrics.n_violations,
                "fit_ms": 1e3 * self.fit_time, "error": self.error}


@dataclass(frozen=True, eq=False)
class EpisodicResult:
    """What :func:`learn_episodic` produced.

    Attributes
    ----------
    episodes : tuple of EpisodeRecord
    data : tuple of Trajectory
        The initial data set followed by every episode's record.
    settings : dict
        Identifier, controller and loop settings, for reports.
    """

    episodes: tuple
    data: tuple
    settings: dict = field(default_factory=dict)

    @property
    def cost_ratios(self) -> np.ndarray:
        """Cost ratio to the oracle per episode, shape (n_episodes,)."""
        return np.array([e.cost_ratio for e in self.episodes], dtype=float)

    @property
    def models(self) -> list:
        return [e.model for e in self.episodes]

    def rows(self) -> list[dict]:
        return [e.row() for e in self.episodes]


# What a refit or a controller on a refitted model may raise and the loop survives (the
# episode then runs on the previous model): idcontrol's own errors, and numerical ones (an
# absurd model can make a solver's setup reject its bounds with a ValueError).
_FIT_ERRORS = (IdcontrolError, ValueError, ArithmeticError, np.linalg.LinAlgError)

_OPTIONS = ("initial_data", "excitation", "n_initial", "initial_env", "dither", "n_steps", "x0", "seed",
            "identifier_options", "controller_options", "oracle", "data_window", "verbose")


def learn_episodic(env, identifier: str, controller: str, task, n_episodes: int, **options) -> EpisodicResult:
    """Learn a model between episodes of closed-loop operation.

    Parameters
    ----------
    env : gymnasium.Env
        The plant the episodes run on (an idcontrol plant; it may differ from the one
        the initial data came from: model mismatch).
    identifier : str
        ``ic.identify`` method ("sindyc", "dmdc", ...).
    controller : str
        ``ic.make_controller`` kind ("nmpc", "mpc", "lqr", ...).
    task : Task
    n_episodes : int
        Episodes to run (each on a model refitted on all data so far).

    Other Parameters
    ----------------
    initial_data : Trajectory or list, optional
        The data episode 0's model is fitted on.  Default: ``n_initial`` samples of
        ``excitation`` recorded on ``initial_env``.
    excitation : Signal, optional
        Default: the plant's closed-loop excitation (LQR on its nominal physics plus a
        PRBS dither of 30 % of the input range, :func:`idcontrol.signals.closed_loop_excitation`).
    n_initial : int
        Initial samples (default 100).
    initial_env : gymnasium.Env, optional
        Plant the initial data is recorded on (default ``env``).
    dither : OpenLoopSignal or None
        Added to the controller's input in every episode (sampled with the episode's
        seed; the oracle gets the same sequence).  Default None.
    n_steps : int
        Steps per episode (default 250).
    x0 : array-like, optional
        Initial state of every episode.
    seed : int
        Seeds the initial data, the plant's resets and the dithers (default 0).
    identifier_options, controller_options : dict
    oracle : bool
        Run the oracle to score each episode (default True).
    data_window : int or None
        Refit on the most recent ``data_window`` data sets only (the initial one counts
        as one); None (default): on all of them.
    verbose : bool
        Print one line per episode.

    Returns
    -------
    EpisodicResult
        Per-episode models, closed-loop results and cost ratios.
    """
    check_options("learn_episodic", options, _OPTIONS)
    if isinstance(n_episodes, bool) or not isinstance(n_episodes, (int, np.integer)) or n_episodes < 1:
        raise DataError(f"learn_episodic: n_episodes: expected an int >= 1, received {n_episodes!r}")
    n_steps = int(options.get("n_steps", 250))
    seed = int(options.get("seed", 0))
    x0 = options.get("x0")
    id_opts = dict(options.get("identifier_options") or {})
    ctrl_opts = dict(options.get("controller_options") or {})
    window = options.get("data_window")
    if window is not None and (isinstance(window, bool) or not isinstance(window, int) or window < 1):
        raise DataError(f"learn_episodic: data_window: expected None or an int >= 1, received {window!r}")
    verbose = bool(options.get("verbose", False))
    unwrapped = env.unwrapped
    u_min = np.maximum(task.u_min, env.action_space.low.astype(float))
    u_max = np.minimum(task.u_max, env.action_space.high.astype(float))

    # --- episode 0's data
    data = options.get("initial_data")
    if data is None:
        init_env = options.get("initial_env") or env
        n_init = int(options.get("n_initial", 100))
        exc = options.get("excitation") or signals.closed_loop_excitation(init_env)
        data = collect(init_env, exc, n_steps=n_init, seed=seed)
    data = list(as_trajectories(data))

    # --- the oracle: the same controller kind on the true model of the episodes' plant
    oracle_ctrl = None
    if options.get("oracle", True):
        oracle_ctrl = make_controller(controller, identify("true", plant=env), task, **ctrl_opts)
    dither_signal = options.get("dither")
    oracle_cache = None

    def dither_for(ep):
        if dither_signal is None:
            return np.zeros((n_steps, task.n_u))
        return dither_signal.sample(n_steps, unwrapped.dt, seed * 1000 + 7 + ep)

    episodes, model, ctrl = [], None, None
    for ep in range(n_episodes):
        used = data if window is None else data[-window:]
        n_train = sum(tr.n_steps for tr in used)
        error, fit_time = None, 0.0
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")   # controller warnings on a poor model are part of the story
                t0 = time.perf_counter()
                new_model = identify(identifier, used, **id_opts)
                fit_time = time.perf_counter() - t0
                new_ctrl = make_controller(controller, new_model, task, **ctrl_opts)
            model, ctrl = new_model, new_ctrl
        except _FIT_ERRORS as exc:
            if model is None:
                raise
            error = f"{type(exc).__name__}: {exc}"    # keep the previous model for this episode
        d = dither_for(ep)
        ep_seed = seed * 1000 + ep
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = run_closed_loop(env, Dithered(ctrl, d, u_min, u_max), task, n_steps=n_steps, seed=ep_seed, x0=x0,
                                  labels={"identifier": identifier, "episode": ep})
            orc = None
            if oracle_ctrl is not None:
                if dither_signal is None and oracle_cache is not None:
                    orc = oracle_cache
                else:
                    orc = run_closed_loop(env, Dithered(oracle_ctrl, d, u_min, u_max), task, n_steps=n_steps,
                                          seed=ep_seed, x0=x0, labels={"identifier": "true", "episode": ep})
                    oracle_cache = orc
        ratio = res.with_oracle(orc).metrics.cost_ratio if orc is not None else float("nan")
        episodes.append(EpisodeRecord(episode=ep, model=model, result=res, oracle=orc, cost_ratio=float(ratio),
                                      n_train=n_train, fit_time=fit_time, error=error))
        if verbose:
            print(f"episode {ep}: {n_train} samples, cost ratio {ratio:.4g}, terminated {res.terminated}"
                  + (f" ({error})" if error else ""))
        data.append(_trajectory(res, data[0], ep, unwrapped))
    settings = {"identifier": identifier, "controller": controller, "task": task.name, "n_steps": n_steps,
                "seed": seed, "data_window": window, "dither": repr(dither_signal),
                "plant_params": getattr(unwrapped, "describe", lambda: {})()}
    return EpisodicResult(episodes=tuple(episodes), data=tuple(data), settings=settings)


def _trajectory(res, template, ep, plant):
    """The episode's measured states and applied inputs as a Trajectory."""
    described = plant.describe() if hasattr(plant, "describe") else {}
    meta = {**template.metadata, **described, "signal": "closed loop (episode)", "episode": ep,
            "closed_loop": True, "terminated": bool(res.terminated)}
    return Trajectory(x=res.y, u=res.u, dt=res.dt, state_names=template.state_names,
                      input_names=template.input_names, metadata=meta)
