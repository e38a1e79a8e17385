"""The verdict on a closed-loop run: whether it succeeded, why not, its cost ratio, and how runs are ranked.

Every judgement of the package is made here, once: the closed loop
(:attr:`~idcontrol.closed_loop.ClosedLoopMetrics.success`), the benchmark's rows
(:attr:`~idcontrol.results.CellResult.success`, stored with each row as its
:class:`Verdict`), the report's leaderboards and headlines and every scenario call the
functions of this module.

The rules
---------
* **Success** (:func:`judge`): a run succeeds when it ran (no error), its plant did not
  terminate, its cost is finite, no input had to be replaced, every state bound of its
  task was kept within :data:`VIOLATION_TOL`, the task's own rule passed (the swing-up's
  upright rule) if it has one, and its controller ran on a fallback in at most
  :data:`FALLBACK_SHARE` of its steps (a run carried by the backup LQR is not a success
  of the controller that failed).
* **Why not** (:func:`reasons`, :func:`why_not`, :func:`main_reason`): each failed rule
  is a :data:`REASONS` kind, told with the run's own counts ("ran on its fallback in 154
  of 200 steps (osqp: primal infeasible x154)": the statuses as the solver gave them).
* **Cost ratio** (:func:`cost_ratio`): the run's cost over its oracle's (the same
  controller kind on the true model), ``inf`` when only the run terminated.
* **Ranking** (:func:`ranking_ratio`, :func:`ranked`, :func:`sort_key`): a failed run
  ranks as ``inf``; a group of runs (seeds) is ranked only when every run succeeded;
  ranked groups come first, by median ratio.  A median below ``1 - BELOW_ONE`` beat its
  oracle and is never called best (:func:`below_one`).
* **Told apart** (:func:`told_apart`): two groups are told apart only when the gap
  between their medians exceeds both their spread over seeds (their interquartile
  ranges do not overlap) and the oracle's own horizon error (:func:`horizon_error`:
  how much the oracle's cost changes when its horizon is doubled).

This module sits in the closed-loop layer and imports nothing of the package but its
errors: what it judges (metrics, rows, leaderboard rows) it reads by attribute.
"""

from __future__ import annotations

import dataclasses
import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from .errors import DataError

__all__ = ["Verdict", "Separation", "judge", "judge_failure", "reasons", "why_not", "main_reason", "cost_ratio",
           "ranking_ratio", "ranked", "below_one", "sort_key", "told_apart", "horizon_error", "horizon_errors",
           "fallback_share", "format_statuses", "judge_stored", "quartiles", "describe_rule", "VIOLATION_TOL",
           "FALLBACK_SHARE", "BELOW_ONE", "REASONS", "JUDGED_AT_RUN", "JUDGED_FROM_METRICS"]

#: a state-bound violation up to this size (state units) still counts as success: soft-constrained
#: QPs are solved to ~1e-4 and the bounds themselves carry margins
VIOLATION_TOL = 1e-3

#: a run whose controller used a fallback in more than this share of its steps is not a success of that
#: controller (the backup did the work)
FALLBACK_SHARE = 0.05

#: a median cost ratio below ``1 - BELOW_ONE`` beat its oracle; two interquartile ranges closer than this
#: are not apart (the tables print 4 decimals)
BELOW_ONE = 1e-4

#: the reasons a run did not succeed, in the order they are told, and the words for a group of runs
REASONS = {
    "error": "raised an error",
    "left_track": "cart left the track",
    "terminated": "terminated early (pole fell or cart left the track)",
    "never_upright": "never held upright",
    "upright_late": "upright too late",
    "invalid_input": "non-finite inputs replaced",
    "bound": "broke a state bound",
    "cost": "non-finite cost",
    "fallback": f"ran on its fallback in more than {100 * FALLBACK_SHARE:g} % of its steps",
}

#: :attr:`Verdict.judged`: made from the run when it was computed, or from a stored row's metrics
JUDGED_AT_RUN = "run"
JUDGED_FROM_METRICS = "stored metrics"


@dataclass(frozen=True)
class Verdict:
    """The verdict on one run (a benchmark cell, an oracle run, a scenario's run).

    Attributes
    ----------
    success : bool
        Every rule of :func:`judge` held.
    reasons : tuple of str
        The :data:`REASONS` kinds that failed, in that order (empty on success).
    cost_ratio : float or None
        Cost over the oracle's cost (:func:`cost_ratio`); None when unknown.
    n_steps : int
        Steps at which an input was applied.
    n_fallbacks : int
        Steps at which the controller's input came from a fallback (shifted plan, LQR).
    fallback_share : float
        ``n_fallbacks / n_steps`` (0 for a run of no steps).
    solver : str
        The controller's solver ("osqp", "daqp", "ipopt", ...; "" where it has none or
        the run did not record it).
    failed_statuses : dict
        Status of the failed solves, as the solver gave it -> number of steps.
    n_invalid_actions : int
        Steps whose non-finite input was replaced.
    max_violation : float
        Largest state-bound violation, state units.
    time_to_upright : float or None
        With a task that has an upright rule: when the pole was upright from, s.
    error : str or None
        Why the run raised (its first part).
    rule : str
        What the task's own success rule asks (:func:`describe_rule`), "" without one
        (or not recorded).
    judged : str
        :data:`JUDGED_AT_RUN`, or :data:`JUDGED_FROM_METRICS` for a stored row that
        carries no verdict (written before rows stored one): judged from its stored
        metrics, whose ``success`` then stands for the task's rules of that time.
    """

    success: bool
    reasons: tuple[str, ...] = ()
    cost_ratio: float | None = None
    n_steps: int = 0
    n_fallbacks: int = 0
    fallback_share: float = 0.0
    solver: str = ""
    failed_statuses: dict[str, int] = field(default_factory=dict)
    n_invalid_actions: int = 0
    max_violation: float = 0.0
    time_to_upright: float | None = None
    error: str | None = None
    rule: str = ""
    judged: str = JUDGED_AT_RUN

    def __post_init__(self):
        unknown = [r for r in self.reasons if r not in REASONS]
        if unknown:
            raise DataError(f"Verdict.reasons: expected kinds from {list(REASONS)}, received {unknown[0]!r}")
        if self.judged not in (JUDGED_AT_RUN, JUDGED_FROM_METRICS):
            raise DataError(f"Verdict.judged: expected {JUDGED_AT_RUN!r} or {JUDGED_FROM_METRICS!r}, "
                            f"received {self.judged!r}")
        object.__setattr__(self, "reasons", tuple(self.reasons))
        object.__setattr__(self, "failed_statuses", dict(self.failed_statuses))

    def to_dict(self) -> dict:
        return {"success": self.success, "reasons": list(self.reasons), "cost_ratio": self.cost_ratio,
                "n_steps": self.n_steps, "n_fallbacks": self.n_fallbacks, "fallback_share": self.fallback_share,
                "solver": self.solver, "failed_statuses": dict(self.failed_statuses),
                "n_invalid_actions": self.n_invalid_actions, "max_violation": self.max_violation,
                "time_to_upright": self.time_to_upright, "error": self.error, "rule": self.rule,
                "judged": self.judged}

    @property
    def has_rule(self) -> bool:
        """The task has a rule of its own (the swing-up's upright rule), as far as the run recorded it."""
        return bool(self.rule) or self.time_to_upright is not None or self.reasons[:1] in (
            ("left_track",), ("never_upright",), ("upright_late",))


# --- one run ----------------------------------------------------------------------------------------------

def describe_rule(rule) -> str:
    """What a task's own success rule asks, in words ("" for None): the rule's ``description`` if it has
    one; for an upright rule (``angle_tol``, ``rate_tol``, ``deadline``) the pole upright from some time
    before the deadline to the end of the run."""
    if rule is None:
        return ""
    text = getattr(rule, "description", None)
    if isinstance(text, str) and text:
        return text
    if all(hasattr(rule, a) for a in ("angle_tol", "rate_tol", "deadline")):
        return (f"the pole upright (wrapped angle within {rule.angle_tol:g} rad, angular velocity within "
                f"{rule.rate_tol:g} rad/s) from some time ≤ {rule.deadline:g} s to the end of the run")
    return f"the task's success rule ({type(rule).__name__})"


def fallback_share(n_fallbacks: int, n_steps: int) -> float:
    """The share of steps on a fallback, 0 for a run of no steps."""
    return float(n_fallbacks) / n_steps if n_steps > 0 else 0.0


def judge(metrics, *, cost_ratio: float | None = None) -> Verdict:
    """The verdict on a run from its :class:`~idcontrol.closed_loop.ClosedLoopMetrics`.

    Parameters
    ----------
    metrics : ClosedLoopMetrics
        Read by attribute: ``terminated``, ``cost``, ``n_invalid_actions``,
        ``max_violation``, ``n_fallbacks``, ``n_steps`` and, where the metrics have them,
        ``rule_passed`` (the task's own rule: None without one), ``time_to_upright``,
        ``solver`` and ``failed_statuses``.
    cost_ratio : float, optional
        The run's cost ratio to its oracle, carried by the verdict.

    Notes
    -----
    The task's rule is read from ``metrics.rule_passed``.  Metrics that do not say
    (stored before they recorded it: ``rule_passed`` None while ``success`` is False
    for no other reason) are taken to have failed the task's rule; such a verdict is
    marked :data:`JUDGED_FROM_METRICS` by :func:`judge_stored`.
    """
    kinds = []
    rule_passed = getattr(metrics, "rule_passed", None)
    upright = getattr(metrics, "time_to_upright", None)
    if metrics.terminated:
        kinds.append("left_track" if rule_passed is not None else "terminated")
    else:
        if rule_passed is False:
            kinds.append("never_upright" if upright is None else "upright_late")
        if metrics.n_invalid_actions:
            kinds.append("invalid_input")
        if metrics.max_violation > VIOLATION_TOL:
            kinds.append("bound")
        if not math.isfinite(metrics.cost):
            kinds.append("cost")
    n_steps, n_fallbacks = int(metrics.n_steps), int(metrics.n_fallbacks)
    share = fallback_share(n_fallbacks, n_steps)
    if share > FALLBACK_SHARE:
        kinds.append("fallback")
    return Verdict(success=not kinds, reasons=tuple(kinds), cost_ratio=cost_ratio, n_steps=n_steps,
                   n_fallbacks=n_fallbacks, fallback_share=share, solver=str(getattr(metrics, "solver", "") or ""),
                   failed_statuses=dict(getattr(metrics, "failed_statuses", None) or {}),
                   n_invalid_actions=int(metrics.n_invalid_actions), max_violation=float(metrics.max_violation),
                   time_to_upright=upright, rule=str(getattr(metrics, "rule", "") or ""))


def judge_stored(metrics, *, cost_ratio: float | None = None) -> Verdict:
    """The verdict on a stored row that carries none, from its stored metrics alone (no task is rebuilt).

    The rules of :func:`judge`; where the metrics do not record the task's own rule, a
    ``success`` stored as False for no other reason stands for it (the rule of the
    task as it was when the row was computed).
    """
    v = judge(metrics, cost_ratio=cost_ratio)
    kinds = list(v.reasons)
    if getattr(metrics, "rule_passed", None) is None and not metrics.success and not metrics.terminated:
        if not [k for k in kinds if k != "fallback"]:
            kinds.insert(0, "never_upright" if v.time_to_upright is None else "upright_late")
    return dataclasses.replace(v, success=not kinds, reasons=tuple(kinds), judged=JUDGED_FROM_METRICS)


def judge_failure(error: str | None, *, judged: str = JUDGED_AT_RUN) -> Verdict:
    """The verdict on a run that raised: not a success, for ``error``."""
    return Verdict(success=False, reasons=("error",), error=_first_part(error), judged=judged)


def _first_part(error: str | None) -> str:
    return str(error or "?").split(" | ")[0]


def format_statuses(solver: str, statuses: dict[str, int]) -> str:
    """``"osqp: primal infeasible x154, osqp: maximum iterations reached x2"``; "" without statuses.

    The statuses are written as the solver gave them (the QP solvers' statuses carry the solver's name,
    ``"daqp: infeasible (-1)"``); one that does not is prefixed with ``solver``."""
    if not statuses:
        return ""
    ordered = sorted(statuses.items(), key=lambda kv: (-kv[1], kv[0]))
    prefix = f"{solver}: " if solver else ""
    return ", ".join(f"{'' if not prefix or status.startswith(prefix) else prefix}{status} x{n}"
                     for status, n in ordered)


def reasons(verdict: Verdict) -> list[str]:
    """Why a run did not succeed, one phrase per failed rule with the run's own counts (empty on success)."""
    out = []
    for kind in verdict.reasons:
        if kind == "error":
            out.append("error: " + (verdict.error or "?")[:80])
        elif kind == "invalid_input":
            out.append(f"{REASONS[kind]} in {verdict.n_invalid_actions} steps")
        elif kind == "bound":
            out.append(f"{REASONS[kind]} (by up to {verdict.max_violation:.3g})")
        elif kind == "fallback":
            statuses = format_statuses(verdict.solver, verdict.failed_statuses)
            out.append(f"ran on its fallback in {verdict.n_fallbacks} of {verdict.n_steps} steps"
                       + (f" ({statuses})" if statuses else ""))
        else:
            out.append(REASONS[kind])
    return out


def why_not(verdict: Verdict) -> str | None:
    """:func:`reasons` joined by "and"; None when the run succeeded."""
    parts = reasons(verdict)
    return " and ".join(parts) if parts else None


def main_reason(verdicts) -> str | None:
    """Why the runs of a group (seeds) that did not succeed did not: each reason with the number of runs it
    applies to, most frequent first (``"never held upright (5/5), broke a state bound (2/5)"``); an error
    with its text, the fallback with the solver statuses of its runs.  None when every run succeeded."""
    verdicts = list(verdicts)
    counts: Counter = Counter()
    statuses: dict[str, Counter] = {}
    for v in verdicts:
        for kind in v.reasons:
            label = ("error: " + (v.error or "?")[:80]) if kind == "error" else REASONS[kind]
            counts[label] += 1
            if kind == "fallback":
                statuses.setdefault(v.solver, Counter()).update(v.failed_statuses)
    if not counts:
        return None
    parts = []
    for label, n in counts.most_common():
        extra = ""
        if label == REASONS["fallback"]:
            told = "; ".join(s for s in (format_statuses(k, dict(c)) for k, c in statuses.items()) if s)
            extra = f"; {told}" if told else ""
        parts.append(f"{label} ({n}/{len(verdicts)}{extra})")
    return ", ".join(parts)


# --- ratios and ranking -----------------------------------------------------------------------------------

def cost_ratio(cost: float, terminated: bool, oracle_cost: float, oracle_terminated: bool) -> float:
    """``cost / oracle_cost``; ``inf`` if only the run terminated early (a fallen pole is not cheap).

    An oracle of zero cost gives 1 for a run of zero cost, else ``inf``; a NaN oracle
    cost (an oracle that failed) gives NaN.
    """
    if terminated and not oracle_terminated:
        return math.inf
    if oracle_cost <= 0:
        return 1.0 if cost <= 0 else math.inf
    return float(cost / oracle_cost)


def ranking_ratio(ok: bool, ratio: float | None) -> float:
    """The ratio a run ranks by: ``inf`` when it failed (a method that breaks is never cheap), NaN when
    unknown, else its cost ratio (``inf`` when its plant terminated early)."""
    if not ok:
        return math.inf
    return math.nan if ratio is None else float(ratio)


def ranked(successes) -> bool:
    """A group of runs (seeds) may be ranked: it has runs, and every one succeeded."""
    successes = list(successes)
    return bool(successes) and all(successes)


def below_one(median: float) -> bool:
    """A median ratio below ``1 - BELOW_ONE``: it beat its oracle (never called best)."""
    return median < 1.0 - BELOW_ONE


def sort_key(row) -> tuple:
    """The order of a leaderboard: ranked rows first, then by median ratio, upper quartile, success rate
    (descending) and names.  ``row`` has ``ranked``, ``median_ratio``, ``ratio_p75``, ``success_rate``,
    ``identifier`` and ``controller`` (a :class:`~idcontrol.report.tables.LeaderboardRow`)."""
    med = row.median_ratio if not math.isnan(row.median_ratio) else math.inf
    p75 = row.ratio_p75 if not math.isnan(row.ratio_p75) else math.inf
    return (not row.ranked, med, p75, -row.success_rate, row.identifier, row.controller)


# --- told apart -------------------------------------------------------------------------------------------

def horizon_error(cost: float, check_cost: float) -> float:
    """``|cost(2N) - cost(N)| / cost(N)``: how much the oracle's cost changes when its horizon is doubled."""
    return abs(float(check_cost) - float(cost)) / float(cost) if cost > 0 else math.inf


def horizon_errors(checks, oracles) -> dict[tuple[str, str], float | None]:
    """(task, controller kind) -> the largest horizon error of its checks; None where a check or its oracle
    failed or terminated (no figure).  ``checks`` are horizon-check rows, ``oracles`` oracle rows, each with
    ``key``, ``oracle_key``, ``task``, ``controller``, ``ok``, ``terminated`` and ``cost``."""
    by_key = {o.key: o for o in oracles}
    out: dict[tuple[str, str], float | None] = {}
    for chk in checks:
        o = by_key.get(chk.oracle_key)
        if o is None:
            continue
        where = (chk.task, chk.controller)
        if not (chk.ok and o.ok) or chk.terminated or o.terminated:
            out.setdefault(where, None)
            continue
        e = horizon_error(o.cost, chk.cost)
        out[where] = e if out.get(where) is None else max(out[where], e)
    return out


@dataclass(frozen=True)
class Separation:
    """Whether two groups of runs (seeds) are told apart, and by what.

    Attributes
    ----------
    apart : bool
        The gap exceeds the spread and the horizon error (where there is a check).
    gap : float
        Difference of the median ratios (second minus first).
    beyond_spread : bool
        The interquartile ranges are apart by more than :data:`BELOW_ONE`.
    horizon_error : float or None
        The oracle's horizon error (relative), None without a horizon check.
    beyond_horizon : bool or None
        ``gap`` exceeds the horizon error times the first median; None without a check.
    """

    apart: bool
    gap: float
    beyond_spread: bool
    horizon_error: float | None
    beyond_horizon: bool | None

    def why(self) -> str:
        """The words for the headline: what separates them or why they are not told apart."""
        if self.apart:
            text = "by more than their spread over seeds"
            if self.horizon_error is None:
                return text + " (no horizon check: the oracle's own error is not known)"
            return text + f" and the oracle's horizon error ({100 * self.horizon_error:.2g} %)"
        if not self.beyond_spread:
            text = "is within their spread over seeds"
        else:
            text = f"is within the oracle's horizon error ({100 * self.horizon_error:.2g} %)"
        return text + ": the two are not told apart"


def told_apart(first, second, horizon_err: float | None) -> Separation:
    """Whether ``second`` differs from ``first`` (the better) by more than both the spread over seeds and
    the oracle's horizon error.

    ``first`` and ``second`` have ``median_ratio``, ``ratio_p25`` and ``ratio_p75``;
    ``horizon_err`` is the relative horizon error of their oracle (the larger of the two
    kinds' when they differ), None without a check (then the spread alone decides, and
    :meth:`Separation.why` says so).
    """
    gap = float(second.median_ratio - first.median_ratio)
    spread = bool(second.ratio_p25 - first.ratio_p75 > BELOW_ONE)
    horizon = None if horizon_err is None else bool(gap > horizon_err * abs(first.median_ratio))
    return Separation(apart=spread and horizon is not False, gap=gap, beyond_spread=spread,
                      horizon_error=horizon_err, beyond_horizon=horizon)


def quartiles(values) -> tuple[float, float, float]:
    """25th, 50th, 75th percentiles of ratios that may contain ``inf`` (NaN dropped; all NaN without values).

    A percentile that falls between a finite value and an ``inf`` one is ``inf``: it lies
    above every finite value, and no finite number stands for "between 1.0 and a fall".
    """
    v = np.asarray([x for x in values if x is not None], float)
    v = v[~np.isnan(v)]
    if not v.size:
        return (math.nan,) * 3
    finite = v[np.isfinite(v)]
    top = float(finite.max()) if finite.size else -math.inf
    q = np.percentile(np.where(np.isinf(v), 1e300, v), [25, 50, 75])
    return tuple(math.inf if x > top else float(x) for x in q)
