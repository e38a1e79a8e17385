"""Scenario ``experiment_design``: excitation chosen by informativity for a fixed budget and bound.

PRBS amplitude and hold time for a fixed data budget and a bound on the excitation,
chosen by the log-determinant of the identifier's information matrix; every candidate
judged in closed loop by the cost ratio to the same controller on the true model.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field

import numpy as np

from ..benchmark.executors import map_jobs
from ..closed_loop import run_closed_loop
from ..control import TASKS, make_controller
from ..envs import make_env
from ..errors import ConfigError, IdcontrolError, check_choice
from ..learning.design import CRITERIA, Candidate, candidate_grid, design_excitation, evaluate_excitation
from ..learning.plots import plot_informativity
from ..models import identify
from .base import Result, Row, plant_of, state_scales, task_start
from .common import check_names, check_positive_ints, check_signal_options, cli_main, fmt, prepare_out

NAME = "experiment_design"
DESCRIPTION = "excitation chosen by informativity for a fixed budget and bound, judged in closed loop"


@dataclass(frozen=True)
class Config:
    """Settings of the ``experiment_design`` scenario.

    Attributes
    ----------
    task, identifier, controller : str
        The closed loop that judges the designs (DMDc + linear MPC on the pendulum task).
    signal : str
        The excitation family (the dither of the closed-loop excitation).
    grid : dict
        Candidate option values (every combination).
    default_options : dict
        idcontrol's default for the pendulum (PRBS amplitude 3 N, hold 3), the baseline.
    n_train : int
        Data budget, samples.
    u_bound : float
        Bound on the excitation signal, N (the feedback needs the rest of the 10 N).
    noise : float
        Measurement noise on the recorded data, as a fraction of each state's range (the
        plant's ``PlantSpec.state_scales``; the pendulum's 3 m, 2 m/s, 0.42 rad, 2 rad/s:
        0.002 is 6 mm, 4 mm/s, 0.8 mrad, 4 mrad/s).
        Without noise a linear model is recovered exactly from any full-rank data, and
        no criterion can matter.
    criterion : {"logdet", "min_eig", "pe_order"}
    features : {"auto", "dmdc", "sindyc"}
        The regression the criterion is computed on ("auto": the identifier's for
        "dmdc" and "sindyc", ``[X U]`` for any other identifier).
    design_seeds : list of int
        Seeds of the design runs (the median score counts).
    n_seeds : int
        Evaluation seeds (0 .. n_seeds-1) per candidate.
    n_steps : int
        Closed-loop steps of each evaluation.
    x0 : list or None
    seed : int
        Offset of the evaluation seeds.
    """

    task: str = "pendulum"
    identifier: str = "dmdc"
    controller: str = "mpc"
    signal: str = "prbs"
    grid: dict = field(default_factory=lambda: {"amplitude": [1.0, 2.0, 3.0, 5.0], "min_hold": [1, 2, 3, 5, 10, 20]})
    default_options: dict = field(default_factory=lambda: {"amplitude": 3.0, "min_hold": 3})
    n_train: int = 200
    u_bound: float = 5.0
    noise: float = 0.002
    criterion: str = "logdet"
    features: str = "auto"
    design_seeds: list[int] = field(default_factory=lambda: [100, 101, 102])
    n_seeds: int = 10
    n_steps: int = 250
    x0: list[float] | None = None
    seed: int = 0

    def __post_init__(self):
        check_names(task=self.task, identifier=self.identifier, controller=self.controller, signal=self.signal)
        check_choice("Config", "criterion", self.criterion, list(CRITERIA), error=ConfigError)
        check_choice("Config", "features", self.features, ["auto", "dmdc", "sindyc"], error=ConfigError)
        check_positive_ints(self, "n_train", "n_seeds", "n_steps")
        if not self.design_seeds:
            raise ConfigError("design_seeds: expected at least one seed, received []")
        check_signal_options("default_options", self.signal, self.default_options)
        try:
            grid = candidate_grid(self.signal, **self.grid)
        except IdcontrolError as exc:
            raise ConfigError(f"grid: {exc}") from None
        for cand in grid:
            check_signal_options("grid", self.signal, cand.options)


SMOKE = {"grid": {"amplitude": [1.0, 5.0], "min_hold": [1, 10]}, "n_seeds": 3, "design_seeds": [100],
         "n_steps": 150, "n_train": 150}

COLUMNS = [("rank", "rank"), ("candidate", "excitation"), ("score", "score"), ("ratio_median", "ratio median"),
           ("ratio_p75", "ratio p75"), ("ratio_max", "ratio max"), ("fails", "pole fell"), ("note", "")]


@dataclass(frozen=True)
class CandidateRow(Row):
    """One candidate excitation: its rank by score (most informative first), the score, and the cost ratios
    over the evaluation seeds (``fails``: seeds whose pole fell, as "k/n")."""

    KEY = ("candidate",)

    rank: int
    candidate: str
    score: float
    ratio_median: float
    ratio_p75: float
    ratio_max: float
    fails: str
    note: str


@dataclass(frozen=True)
class Findings:
    """What the design found beside its rows.

    Attributes
    ----------
    features : str
        The regression the criterion was computed on.
    designed, default : dict
        The chosen candidate and idcontrol's default: score, ratios over the evaluation seeds.
    spearman : float
        Rank correlation between score and median cost ratio over the candidates.
    scores : list
        Score per candidate and design seed.
    ratios : list
        Cost ratio per candidate and evaluation seed (``inf``: the pole fell).
    n_complete : int
        Candidates with a finite score and finite ratios on every seed.
    """

    features: str
    designed: dict
    default: dict
    spearman: float
    scores: list
    ratios: list
    n_complete: int


def _summary_text(cfg: Config, f: Findings) -> tuple[str, str]:
    d, b = f.designed, f.default
    header = (f"experiment_design: {cfg.identifier} + {cfg.controller} on task {cfg.task!r}; budget {cfg.n_train} "
              f"samples of closed-loop excitation, dither |u| <= {cfg.u_bound:g} N, measurement noise {cfg.noise:g} "
              f"of each state's range; criterion {cfg.criterion} of the {f.features} regression's information "
              f"matrix (median over design seeds {list(cfg.design_seeds)}); each candidate judged on {cfg.n_seeds} "
              f"other seeds by the closed-loop cost ratio to {cfg.controller} on the true model")
    footer = "\n".join([
        f"designed {d['candidate']}: score {fmt(d['score'])}, cost ratio median {fmt(d['ratio_median'])}, "
        f"p75 {fmt(d['ratio_p75'])}, max {fmt(d['ratio_max'])}, pole fell {d['fails']}/{cfg.n_seeds}",
        f"default  {b['candidate']}: score {fmt(b['score'])}, cost ratio median {fmt(b['ratio_median'])}, "
        f"p75 {fmt(b['ratio_p75'])}, max {fmt(b['ratio_max'])}, pole fell {b['fails']}/{cfg.n_seeds}",
        f"rank correlation (Spearman) between score and median cost ratio over the candidates: "
        f"{fmt(f.spearman)} (negative: more informative data, cheaper closed loop)"])
    return header, footer


def _plants(cfg: Config):
    """(data plant with measurement noise, noise-free closed-loop plant, task)."""
    name = plant_of(cfg.task)
    env = make_env(name, max_steps=cfg.n_train, measurement_noise=cfg.noise * state_scales(name))
    plant = make_env(name, max_steps=max(cfg.n_steps, 1))
    return env, plant, TASKS[cfg.task]()


def _evaluate(job):
    """One candidate's closed-loop evaluation (a process-pool job: module level, picklable)."""
    cfg, cand, oracle = job
    env, plant, task = _plants(cfg)
    return evaluate_excitation(env, cand, cfg.n_train, cfg.identifier, cfg.controller, task,
                               range(cfg.seed, cfg.seed + cfg.n_seeds), plant=plant, oracle=oracle,
                               u_bound=cfg.u_bound, n_closed_loop=cfg.n_steps, x0=task_start(cfg.task, cfg.x0))


def run(config: Config = Config(), *, out=None, workers: int = 1) -> Result:
    """Run the ``experiment_design`` scenario; with ``out``, write ``results.json`` and the figure there.

    A :class:`~idcontrol.scenarios.base.Result` of :class:`CandidateRow` with :class:`Findings`.
    ``workers`` > 1 evaluates the candidates in that many processes (the benchmark's executors; same
    numbers).
    """
    cfg = config
    out = prepare_out(out)
    t_start = time.perf_counter()
    env, plant, task = _plants(cfg)
    features = cfg.identifier if cfg.features == "auto" else cfg.features
    if features not in ("dmdc", "sindyc"):
        features = "dmdc"
    candidates = candidate_grid(cfg.signal, **cfg.grid)
    default = Candidate(cfg.signal, dict(cfg.default_options))
    if default not in candidates:
        candidates.append(default)
    design = design_excitation(env, candidates, cfg.n_train, criterion=cfg.criterion, features=features,
                               seeds=tuple(cfg.design_seeds), u_bound=cfg.u_bound)
    i_best, i_default = design.best_index, candidates.index(default)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        oracle = run_closed_loop(plant, make_controller(cfg.controller, identify("true", plant=plant), task), task,
                                 n_steps=cfg.n_steps, seed=cfg.seed, x0=task_start(cfg.task, cfg.x0))
    ratios = np.array(map_jobs(_evaluate, [((cfg, c, oracle),) for c in candidates], workers))
    scores = design.score
    rows = []
    for rank, i in enumerate(np.argsort(-scores), 1):
        r = ratios[i]
        note = " / ".join(n for n, j in (("designed", i_best), ("default", i_default)) if i == j)
        rows.append(CandidateRow(rank=rank, candidate=candidates[i].label, score=float(scores[i]),
                                 ratio_median=_q(r, 0.5), ratio_p75=_q(r, 0.75), ratio_max=float(np.max(r)),
                                 fails=f"{int(np.sum(~np.isfinite(r)))}/{len(r)}", note=note))
    finite = np.isfinite(scores) & np.all(np.isfinite(ratios), axis=1)
    med = np.array([_q(r, 0.5) for r in ratios])
    corr = _spearman(scores, np.where(np.isfinite(med), med, np.nanmax(med[np.isfinite(med)], initial=1.0) * 10))
    summary = {}
    for name, i in (("designed", i_best), ("default", i_default)):
        r = ratios[i]
        summary[name] = {"candidate": candidates[i].label, "score": float(scores[i]),
                         "ratio_median": _q(r, 0.5), "ratio_mean": float(np.mean(r)),
                         "ratio_p75": _q(r, 0.75), "ratio_max": float(np.max(r)),
                         "fails": int(np.sum(~np.isfinite(r))), "ratios": r.tolist()}
    findings = Findings(features=features, designed=summary["designed"], default=summary["default"],
                        spearman=corr, scores=design.scores.tolist(), ratios=ratios.tolist(),
                        n_complete=int(np.sum(finite)))
    header, footer = _summary_text(cfg, findings)
    wall = time.perf_counter() - t_start
    result = Result(NAME, cfg, rows, findings, wall_time=wall, columns=tuple(COLUMNS), header=header,
                    footer=footer + f"\nwall time {wall:.1f} s")
    result.write(out, {"informativity.png": lambda: plot_informativity(
        scores, ratios, [c.label for c in candidates], designed=i_best, default=i_default, criterion=cfg.criterion,
        title=f"{cfg.identifier} + {cfg.controller}, {cfg.n_train} samples, |dither| <= {cfg.u_bound:g} N")})
    return result


def _q(values, q: float) -> float:
    """Quantile that is one of the values (no interpolation, so an ``inf`` -- a fallen pole -- stays ``inf``)."""
    return float(np.quantile(np.asarray(values, dtype=float), q, method="inverted_cdf"))


def _spearman(a, b) -> float:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < 3:
        return float("nan")
    ra = np.argsort(np.argsort(a[ok])).astype(float)
    rb = np.argsort(np.argsort(b[ok])).astype(float)
    return float(np.corrcoef(ra, rb)[0, 1])


def main(argv=None) -> int:
    """``idcontrol run experiment_design [options]``: the exit status (2 with one line for a bad option or config)."""
    return cli_main(NAME, DESCRIPTION, Config(), run, argv, smoke=SMOKE, workers=True)
