"""Experiment design: choose the excitation that makes a fixed data budget most informative.

System identification "also includes the optimal design of experiments for
efficiently generating informative data".  Here the experiment is ``n_steps``
samples of an excitation signal (on the pendulum: the dither of a closed-loop
excitation) with the input bounded; the design variables are the signal's options
(PRBS amplitude and minimum hold, a multisine's number of harmonics and power, ...).

Each candidate is scored by an informativity criterion of the regression the
identifier will solve, computed on data the candidate produces on a design plant
(a simulator of prior knowledge, or pilot runs; here: runs with seeds kept apart
from the evaluation's):

``"logdet"`` (D-optimality)
    ``log det(Phi' Phi)`` of the regression matrix ``Phi``.  For a model linear in its
    parameters with white equation errors of variance ``s2``, the least-squares
    estimate has covariance ``s2 (Phi' Phi)^-1``: maximising the log-determinant
    minimises the volume of its confidence ellipsoid.  Not normalised by the number
    of rows, so samples a candidate loses (clipped, or the pole fell) count against it.
``"min_eig"`` (E-optimality)
    ``log`` of the smallest eigenvalue of ``Phi' Phi``: the worst-determined direction.
``"pe_order"``
    The input's order of persistent excitation (:func:`idcontrol.data.persistent_excitation_order`).

``Phi`` is the identifier's own regression: ``[X U]`` for DMDc (``features="dmdc"``), the
SINDYc library evaluated on the data (``features="sindyc"``), or a callable.
"""

from __future__ import annotations

import itertools
import warnings
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from ..closed_loop import run_closed_loop
from ..control import make_controller
from ..data import as_trajectories, collect, persistent_excitation_order, stack_transitions
from ..errors import DataError, IdcontrolError, check_name, check_options
from ..models import identify
from ..models.sindy_library import build_library, features_numpy
from ..signals import SIGNALS, closed_loop_excitation, make_signal

__all__ = ["regression_matrix", "informativity_score", "Candidate", "candidate_grid", "design_excitation",
           "DesignResult", "excitation", "evaluate_excitation", "CRITERIA", "FEATURES"]

CRITERIA = ("logdet", "min_eig", "pe_order")
FEATURES = ("dmdc", "sindyc")


def regression_matrix(data, features: str | Callable = "dmdc", *, keep_clipped: bool = False, library="control_affine",
                      degree: int = 2) -> np.ndarray:
    """The regression matrix an identifier builds from ``data``, shape (n_rows, n_features).

    Parameters
    ----------
    data : Trajectory or list of Trajectory
    features : {"dmdc", "sindyc"} or callable
        ``"dmdc"``: ``[X U]`` (snapshot pairs, clipped transitions left out);
        ``"sindyc"``: the SINDYc library (``library``, ``degree``) at ``(x_k, u_k)``;
        a callable ``f(X (N, n_x), U (N, n_u)) -> (N, p)``.
    """
    trajs = as_trajectories(data)
    X, U, _ = stack_transitions(trajs, keep_clipped)
    if callable(features):
        Phi = np.asarray(features(X, U), dtype=float)
        if Phi.ndim != 2 or Phi.shape[0] != X.shape[0]:
            raise DataError(f"regression_matrix: features callable returned shape {Phi.shape}, expected "
                            f"({X.shape[0]}, p)")
        return Phi
    check_name("features", features, FEATURES)
    if features == "dmdc":
        return np.hstack([X, U])
    terms = build_library(library, trajs[0].state_names, trajs[0].input_names, degree=degree)
    return features_numpy(terms, X, U)


def informativity_score(data, criterion: str = "logdet", features: str | Callable = "dmdc", **feature_options) -> float:
    """Informativity of ``data`` for the regression ``features`` by ``criterion`` (higher is better).

    Returns ``-inf`` for a rank-deficient regression (``logdet``, ``min_eig``).
    """
    check_name("criterion", criterion, CRITERIA)
    if criterion == "pe_order":
        return float(min(persistent_excitation_order(tr.u) for tr in as_trajectories(data)))
    Phi = regression_matrix(data, features, **feature_options)
    if Phi.shape[0] < Phi.shape[1]:
        return float("-inf")
    M = Phi.T @ Phi
    if criterion == "logdet":
        sign, logdet = np.linalg.slogdet(M)
        return float(logdet) if sign > 0 else float("-inf")
    ev = np.linalg.eigvalsh(M)
    return float(np.log(ev[0])) if ev[0] > 0 else float("-inf")


@dataclass(frozen=True)
class Candidate:
    """One excitation: a signal name (``ic.signals.SIGNALS``) and its options."""

    signal: str
    options: dict = field(default_factory=dict)

    def __post_init__(self):
        check_name("signal", self.signal, SIGNALS)

    @property
    def label(self) -> str:
        opts = ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in self.options.items())
        return f"{self.signal}({opts})"

    def build(self, u_bound=None):
        """The signal, saturated to ``|u| <= u_bound`` when a bound is given."""
        sig = make_signal(self.signal, **self.options)
        return sig if u_bound is None else sig.with_bounds(-float(u_bound), float(u_bound))


def candidate_grid(signal: str, **axes) -> list[Candidate]:
    """Every combination of the option values in ``axes`` (``amplitude=[1, 3], min_hold=[1, 10]``)."""
    names = list(axes)
    for n in names:
        if not isinstance(axes[n], (list, tuple)) or not axes[n]:
            raise DataError(f"candidate_grid: {n}: expected a non-empty list of values, received {axes[n]!r}")
    return [Candidate(signal, dict(zip(names, vals))) for vals in itertools.product(*(axes[n] for n in names))]


def excitation(env, candidate: Candidate, *, u_bound=None, closed_loop: bool = True):
    """What :func:`idcontrol.collect` is given for ``candidate``: the signal itself, or (plants
    unstable in open loop) the plant's closed-loop excitation with the signal as dither."""
    sig = candidate.build(u_bound)
    if not closed_loop:
        return sig
    return closed_loop_excitation(env, dither=sig)


@dataclass(frozen=True, eq=False)
class DesignResult:
    """The scores of every candidate and the chosen one.

    Attributes
    ----------
    candidates : tuple of Candidate
    scores : ndarray, shape (n_candidates, n_seeds)
        Criterion on the data of each candidate and design seed.
    criterion, features : str
    n_steps : int
        The data budget (samples).
    u_bound : float or None
        The bound on the excitation signal, input units.
    """

    candidates: tuple
    scores: np.ndarray
    criterion: str
    features: str
    n_steps: int
    u_bound: Any = None

    @property
    def score(self) -> np.ndarray:
        """Median score over the design seeds, per candidate."""
        return np.median(self.scores, axis=1)

    @property
    def best_index(self) -> int:
        return int(np.argmax(self.score))

    @property
    def best(self) -> Candidate:
        return self.candidates[self.best_index]

    def score_of(self, candidate: Candidate) -> float:
        for c, s in zip(self.candidates, self.score):
            if c == candidate:
                return float(s)
        raise DataError(f"DesignResult: {candidate.label} is not one of the candidates")

    def rows(self) -> list[dict]:
        order = np.argsort(-self.score)
        return [{"candidate": self.candidates[i].label, "score": float(self.score[i]),
                 "rank": int(r + 1)} for r, i in enumerate(order)]


def design_excitation(env, candidates, n_steps: int, **options) -> DesignResult:
    """Score every candidate excitation by an informativity criterion and pick the best.

    Parameters
    ----------
    env : gymnasium.Env
        The design plant (prior model, simulator or pilot rig); an idcontrol plant
        when ``closed_loop``.
    candidates : list of Candidate
        For example :func:`candidate_grid("prbs", amplitude=[1, 3, 5], min_hold=[1, 3, 10])`.
    n_steps : int
        Data budget: samples per experiment.

    Other Parameters
    ----------------
    criterion : {"logdet", "min_eig", "pe_order"}
        Default "logdet".
    features : {"dmdc", "sindyc"} or callable
        The identifier's regression (default "dmdc").
    feature_options : dict
        ``library``/``degree`` for ``"sindyc"``.
    seeds : sequence of int
        Design seeds (default (100, 101, 102)); the median score over them is used.
    u_bound : float or None
        Saturate the excitation signal to ``|u| <= u_bound``; the plant's own input
        bounds always apply to the total input.
    closed_loop : bool
        Dither a stabilising feedback (default True: the pendulum); False applies the
        signal open loop.

    Returns
    -------
    DesignResult
    """
    check_options("design_excitation", options, ("criterion", "features", "feature_options", "seeds", "u_bound",
                                                 "closed_loop"))
    candidates = list(candidates)
    if not candidates or not all(isinstance(c, Candidate) for c in candidates):
        raise DataError("design_excitation: candidates: expected a non-empty list of Candidate")
    criterion = check_name("criterion", options.get("criterion", "logdet"), CRITERIA)
    features = options.get("features", "dmdc")
    fopts = dict(options.get("feature_options") or {})
    seeds = tuple(options.get("seeds", (100, 101, 102)))
    u_bound = options.get("u_bound")
    closed = bool(options.get("closed_loop", True))
    scores = np.zeros((len(candidates), len(seeds)))
    for i, cand in enumerate(candidates):
        exc = excitation(env, cand, u_bound=u_bound, closed_loop=closed)
        for j, s in enumerate(seeds):
            tr = collect(env, exc, n_steps=n_steps, seed=s)
            scores[i, j] = informativity_score(tr, criterion, features, **fopts) if tr.n_steps else -np.inf
    return DesignResult(candidates=tuple(candidates), scores=scores, criterion=criterion,
                        features=features if isinstance(features, str) else "custom", n_steps=int(n_steps),
                        u_bound=u_bound)


def evaluate_excitation(env, candidate: Candidate, n_steps: int, identifier: str, controller: str, task, seeds,
                        *, plant=None, oracle=None, u_bound=None, closed_loop: bool = True, n_closed_loop: int = 250,
                        x0=None, identifier_options=None, controller_options=None) -> np.ndarray:
    """Closed-loop cost ratios of models identified from ``candidate``'s data, one per seed.

    For each seed: ``n_steps`` samples of the excitation on ``env`` (the data plant,
    for example with measurement noise), ``identify``, ``make_controller``, a
    closed-loop run of ``n_closed_loop`` steps on ``plant`` (default ``env``) from
    ``x0``, and its cost ratio to ``oracle`` (a ClosedLoopResult of the same controller
    kind on the true model, same ``x0``; without an oracle the cost itself).  A failed
    identification or controller counts as ``inf``.

    Returns
    -------
    ndarray, shape (len(seeds),)
    """
    plant = plant if plant is not None else env
    exc = excitation(env, candidate, u_bound=u_bound, closed_loop=closed_loop)
    ratios = []
    for s in seeds:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                tr = collect(env, exc, n_steps=n_steps, seed=int(s))
                model = identify(identifier, tr, **dict(identifier_options or {}))
                ctrl = make_controller(controller, model, task, **dict(controller_options or {}))
                res = run_closed_loop(plant, ctrl, task, n_steps=n_closed_loop, seed=int(s), x0=x0, oracle=oracle)
            ratios.append(res.metrics.cost_ratio if oracle is not None else res.cost)
        except (IdcontrolError, ValueError, ArithmeticError, np.linalg.LinAlgError):
            ratios.append(float("inf"))
    return np.array(ratios, dtype=float)
