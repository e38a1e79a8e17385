"""Scenario ``episodic``: learning between episodes -- refit on all data so far, rebuild, run again.

Two runs: from a deliberately poor data set (100 samples with a small dither) on the
nominal plant, and from a good data set of the nominal plant with the episodes on a
plant whose pole is three times heavier (mismatch).  Each episode's cost is judged
against the same controller on the true model of the episodes' plant.

``plant = "pendulum_swingup"`` with ``initial = "open_loop"`` (``scenarios/episodic_swingup.toml``)
is the swing-up's offline learning loop: small open-loop swings about the hanging rest
never reach the top, each swing-up attempt's record (with a dither) adds data from the
whole circle, and the model is refitted after each attempt.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .. import signals
from ..control import TASKS
from ..data import collect
from ..envs import PLANTS, make_env
from ..envs.registry import TASK_PLANTS
from ..errors import ConfigError, check_choice, check_name
from ..learning import EpisodicResult, learn_episodic
from ..learning.plots import plot_cost_ratios
from ..plotting import plot_closed_loop
from ._learning import fmt_changes, fmt_signal
from .base import Result, Row, task_start
from .common import (
    check_names,
    check_plant_params,
    check_positive_ints,
    check_signal_options,
    check_workers,
    cli_main,
    fmt,
)

NAME = "episodic"
DESCRIPTION = "learning between episodes: refit on all data so far, rebuild, run again (poor data; mismatch)"


@dataclass(frozen=True)
class Config:
    """Settings of the ``episodic`` scenario.

    Attributes
    ----------
    plant : str
        The plant the episodes run on (``ic.envs.PLANTS``, default ``"pendulum"``); the
        task must be one of its presets.
    initial : {"closed_loop", "open_loop"}
        How the initial data is recorded: ``"closed_loop"`` (default) -- the plant's
        closed-loop excitation (LQR on its nominal physics) with ``signal`` as dither, for
        a plant unstable at rest; ``"open_loop"`` -- ``signal`` applied as the input from
        the plant's own reset, for a plant stable at rest (``pendulum_swingup``, hanging).
    task : str
        Task preset ("pendulum_hard" by default: on the gentle "pendulum" task a model
        from 100 samples is poor (ratio 1.3-3) but one episode of data already makes it
        as good as the oracle, so there is little to watch; on the hard task the first
        model loses the pole).
    identifier, controller : str
    signal, signal_options
        Dither of the closed-loop excitation that records the initial (poor) data.
    n_initial : int
        Samples of the initial data set (deliberately few).
    n_episodes, n_steps : int
        Episodes, and closed-loop steps per episode.
    dither_signal, dither_options
        Dither added to the controller in every episode (default ``dither_options = {}``:
        none, so that every episode -- and the oracle's -- is deterministic and the
        ratios differ only by the model; e.g. ``{amplitude = 0.5, min_hold = 3}`` for a
        0.5 N PRBS, which the oracle then gets too, sequence for sequence).
    mismatch : dict
        Plant parameters of the mismatch run's episodes (its initial data comes from
        the nominal plant); ``{}`` skips that run.
    mismatch_n_initial, mismatch_signal_options
        Its initial data set (a good one: the point is the plant, not the data).
    data_window : int or None
        Refit on the latest ``data_window`` data sets only (None: all).
    x0 : list or None
        Initial state of every episode (default: the task preset's).
    seed : int
    identifier_options, controller_options : dict
    """

    plant: str = "pendulum"
    initial: str = "closed_loop"
    task: str = "pendulum_hard"
    identifier: str = "sindyc"
    controller: str = "nmpc"
    signal: str = "prbs"
    signal_options: dict = field(default_factory=lambda: {"amplitude": 1.0, "min_hold": 3})
    n_initial: int = 100
    n_episodes: int = 6
    n_steps: int = 250
    dither_signal: str = "prbs"
    dither_options: dict = field(default_factory=dict)
    mismatch: dict = field(default_factory=lambda: {"masspole": 0.3})
    mismatch_n_initial: int = 500
    mismatch_signal_options: dict = field(default_factory=lambda: {"amplitude": 3.0, "min_hold": 3})
    data_window: int | None = None
    x0: list[float] | None = None
    seed: int = 0
    identifier_options: dict = field(default_factory=dict)
    controller_options: dict = field(default_factory=dict)

    def __post_init__(self):
        check_name("plant", self.plant, PLANTS)
        check_choice("Config", "initial", self.initial, ("closed_loop", "open_loop"), error=ConfigError)
        check_names(task=self.task, identifier=self.identifier, controller=self.controller, signal=self.signal,
                    dither_signal=self.dither_signal)
        check_positive_ints(self, "n_initial", "n_episodes", "n_steps", "mismatch_n_initial")
        check_signal_options("signal_options", self.signal, self.signal_options)
        check_signal_options("mismatch_signal_options", self.signal, self.mismatch_signal_options)
        if self.dither_options:
            check_signal_options("dither_options", self.dither_signal, self.dither_options)
        if TASK_PLANTS.get(self.task, self.plant) != self.plant:
            raise ConfigError(f"task: expected a task of plant {self.plant!r}, received {self.task!r} (a task of "
                              f"{TASK_PLANTS[self.task]!r})")
        check_plant_params("mismatch", self.mismatch, self.plant)


# The reduced run uses linear MPC on the gentle task (OSQP needs hundreds of iterations a step on
# the hard one, NMPC some milliseconds) and a mismatch the gentle task feels (a pole twice as
# long: the nominal model loses it); the full run's heavier pole hardly matters there.
SMOKE = {"task": "pendulum", "controller": "mpc", "n_episodes": 3, "n_steps": 150, "mismatch": {"length": 2.0}}

COLUMNS = [("run", "run"), ("episode", "episode"), ("n_train", "samples"), ("cost", "cost"),
           ("oracle_cost", "oracle cost"), ("cost_ratio", "cost ratio"), ("terminated", "terminated"),
           ("success", "success"), ("time_to_upright", "upright [s]"), ("violations", "violations"),
           ("fit_ms", "fit [ms]"), ("error", "refit error")]


@dataclass(frozen=True)
class EpisodeRow(Row):
    """One episode of one run ("poor data", "mismatch"): the data it was fitted on, its cost and cost ratio,
    its verdict (``success``), time to upright, violations, refit time and error."""

    KEY = ("run", "episode")

    run: str
    episode: int
    n_train: int
    cost: float
    oracle_cost: float | None
    cost_ratio: float
    terminated: bool
    success: bool
    time_to_upright: float | None
    steps: int
    violations: int
    fit_ms: float
    error: str | None


@dataclass(frozen=True)
class Findings:
    """Per run: ``runs[name]`` = its label, its rows, its cost ratios and its first, last and best ratio."""

    runs: dict


def _run_summary(label: str, res: EpisodicResult) -> dict:
    ratios = res.cost_ratios
    return {"label": label, "rows": res.rows(), "cost_ratios": ratios.tolist(), "first_ratio": float(ratios[0]),
            "last_ratio": float(ratios[-1]), "best_ratio": float(np.min(ratios))}


def run(config: Config = Config(), *, out=None, workers: int = 1) -> Result:
    """Run the ``episodic`` scenario (a :class:`~idcontrol.scenarios.base.Result` of :class:`EpisodeRow`, with
    :class:`Findings`; ``result.runs`` are the :class:`~idcontrol.learning.EpisodicResult` of each run); with
    ``out``, write ``results.json`` and the figures there.

    The episodes depend on each other: ``workers`` must be 1.
    """
    check_workers(NAME, workers)
    cfg = config
    t_start = time.perf_counter()
    task = TASKS[cfg.task]()
    x0 = task_start(cfg.task, cfg.x0)
    dither = signals.make_signal(cfg.dither_signal, **cfg.dither_options) if cfg.dither_options else None
    common = dict(dither=dither, n_steps=cfg.n_steps, x0=x0, seed=cfg.seed, identifier_options=cfg.identifier_options,
                  controller_options=cfg.controller_options, data_window=cfg.data_window)

    def initial(env, n, opts):
        sig = signals.make_signal(cfg.signal, **opts)
        exc = sig if cfg.initial == "open_loop" else signals.closed_loop_excitation(env, dither=sig)
        return collect(make_env(cfg.plant, max_steps=n), exc, n_steps=n, seed=cfg.seed)

    runs = {}
    env = make_env(cfg.plant, max_steps=max(cfg.n_steps, 1))
    runs["poor data"] = learn_episodic(env, cfg.identifier, cfg.controller, task, cfg.n_episodes,
                                       initial_data=initial(env, cfg.n_initial, cfg.signal_options), **common)
    if cfg.mismatch:
        env_m = make_env(cfg.plant, max_steps=max(cfg.n_steps, 1), **cfg.mismatch)
        nominal = make_env(cfg.plant)
        runs["mismatch"] = learn_episodic(env_m, cfg.identifier, cfg.controller, task, cfg.n_episodes,
                                          initial_data=initial(nominal, cfg.mismatch_n_initial,
                                                               cfg.mismatch_signal_options), **common)
    n_first = runs["poor data"].episodes[0].n_train
    recorded = f"{n_first} samples" if n_first == cfg.n_initial else \
        f"{n_first} samples (of {cfg.n_initial}: the plant ended the recording)"
    kind = "open-loop" if cfg.initial == "open_loop" else "dither"
    labels = {"poor data": f"poor data: {recorded}, {kind} amplitude {cfg.signal_options.get('amplitude', '?')}",
              "mismatch": f"mismatch: data from the nominal plant, episodes with {fmt_changes(cfg.mismatch)}"}
    summaries = {k: _run_summary(labels[k], res) for k, res in runs.items()}
    rows = [EpisodeRow(run=k, **r) for k, s in summaries.items() for r in s["rows"]]
    wall = time.perf_counter() - t_start
    window = "so far" if cfg.data_window is None else f"of the last {cfg.data_window} data sets"
    header = (f"episodic: {cfg.identifier} + {cfg.controller} on task {cfg.task!r}, refitted on all data {window} "
              f"after each of {cfg.n_episodes} episodes of {cfg.n_steps} steps (dither "
              f"{fmt_signal(cfg.dither_signal, cfg.dither_options)}); cost ratio against {cfg.controller} on the "
              f"true model of the episodes' plant; runs: " + "; ".join(f"{k}: {s['label']}"
                                                                       for k, s in summaries.items()))
    footer = "\n".join(f"{k}: cost ratio {fmt(s['first_ratio'])} in episode 0, {fmt(s['last_ratio'])} in episode "
                        f"{len(s['cost_ratios']) - 1} (best {fmt(s['best_ratio'])})" for k, s in summaries.items())
    result = Result(NAME, cfg, rows, Findings(runs=summaries), wall_time=wall, columns=tuple(COLUMNS),
                    header=header, footer=footer + f"\nwall time {wall:.1f} s", artifacts={"runs": runs})
    result.write(out, {
        "cost_ratio.png": lambda: plot_cost_ratios({labels[k]: v for k, v in runs.items()},
                                                   title=f"episodic learning: {cfg.identifier} + {cfg.controller}, "
                                                         f"task {cfg.task}"),
        "episodes.png": lambda: _episode_figure(runs["poor data"], cfg)})
    return result


def _episode_figure(res: EpisodicResult, cfg: Config):
    eps = res.episodes
    pair = {f"episode 0 ({eps[0].n_train} samples)": eps[0].result,
            f"episode {len(eps) - 1} ({eps[-1].n_train} samples)": eps[-1].result,
            "oracle": eps[-1].oracle}
    pair = {k: v for k, v in pair.items() if v is not None}
    return plot_closed_loop(pair, title=f"{cfg.identifier} + {cfg.controller}: first and last episode")


def main(argv=None) -> int:
    """``idcontrol run episodic [options]``: the exit status (2 with one line for a bad option or config)."""
    return cli_main(NAME, DESCRIPTION, Config(), run, argv, smoke=SMOKE, workers=False)
