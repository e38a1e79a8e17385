"""The report's numbers: leaderboards over seeds, the open-loop fit score, and how numbers are printed.

Conventions: the cost ratio is ``cost / oracle cost`` of a cell (the oracle is the same
controller kind on the true model, same closed-loop conditions: the *model regret*);
the absolute ratio divides by the best controller on the true model for the task
(:attr:`~idcontrol.results.CellResult.absolute_ratio`).  A cell whose plant terminated
early (fallen pole) or that failed counts as infinite (∞), so a method that breaks is
never cheap.  The spread is the interquartile range over the cells of a row (seeds).

Ranking rules (:mod:`idcontrol.verdict`, which every rule here calls): a leaderboard row is
*ranked* only when every one of its cells succeeded (the cell's stored verdict: ran, did
not terminate, kept every state bound, passed its task's rule, used a fallback in at most
5 % of its steps); the rows that are not are listed after the ranked ones, with their
violations, fallback steps and why not.  A median ratio below 1 (beyond :data:`BELOW_ONE`)
means the cell beat its oracle -- the oracle is not optimal there, or the cell broke a
bound -- and is never called best (:func:`best_rows`).

The headline table (:func:`headline_table`) has one row per task x condition, a
:class:`Headline`, and its columns come from :data:`HEADLINE_COLUMNS`: a new column (a
second ratio, a share of bound-keeping seeds) is one :class:`HeadlineColumn` there.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .. import verdict
from ..control import CONTROLLERS, controller_class
from ..results import CellResult
from ..verdict import BELOW_ONE, Separation

__all__ = ["LeaderboardRow", "leaderboard", "leaderboard_table", "row_stats", "fit_score", "ratio", "fmt",
           "fmt_ratio", "fmt_share", "fmt_percent", "MPC_KINDS", "BELOW_ONE", "best_rows", "second_best", "why_not",
           "main_reason", "is_direct", "Headline", "headline", "HeadlineColumn", "HEADLINE_COLUMNS", "headline_table",
           "ruler_name"]

#: controllers that plan over a horizon (for the "MPC within 2 % of the oracle" headline)
MPC_KINDS = ("mpc", "nmpc", "koopman_mpc")


@dataclass(frozen=True)
class LeaderboardRow:
    """One identification method x controller on one plant (and condition).

    Attributes
    ----------
    identifier, controller : str
    n : int
        Cells (seeds) in the row.
    median_ratio, ratio_p25, ratio_p75 : float
        Cost ratio to the oracle: median and interquartile range over the cells
        (failed or terminated cells count as inf; NaN if no cell has a ratio).
    success_rate : float
        Share of cells that ran without failure, termination or invalid input.
    violations : float
        Mean number of steps with a state-bound violation (cells that ran).
    solve_p50_ms, solve_p95_ms : float
        Median over the cells of each cell's median / 95th-percentile ``act`` time, ms.
    fit_ms : float
        Median identification time, ms.
    n_failed : int
        Cells that raised (see the failures table).
    signal : str or None
        The excitation signal, when the leaderboard is split by signal.
    median_absolute : float
        Median absolute ratio (to the best controller on the true model for the task).
    ruler : bool
        The row is a ruler (the true model with deliberately wrong parameters).
    oracle : bool
        The row is the oracle itself (``identifier = "true"``).
    time_to_upright : float
        With a task that has a success rule (the swing-up): the median time to upright
        over the cells that succeeded, s (NaN if none did, or the task has no rule).
    why_not : str or None
        Why the cells that did not succeed did not, each reason with its count
        (``"never held upright (5/5), broke a state bound (2/5)"``, :func:`main_reason`);
        None when every cell succeeded.
    fallback_median, fallback_max : float
        Share of steps on a fallback (the controller's solve failed), median and maximum
        over the cells that ran (NaN if none ran).
    successes : tuple of bool
        The cells' verdicts (:attr:`ranked` asks :func:`idcontrol.verdict.ranked`).
    bounds_kept : float
        Share of the cells that ran to the end within every state bound of the task (no
        error, no termination, no bound broken beyond
        :data:`~idcontrol.verdict.VIOLATION_TOL`); NaN without cells.
    direct : bool
        The controller is built from data, not from a model (:func:`is_direct`: DeePC,
        SPC); such a row is not an identified model.
    """

    identifier: str
    controller: str
    n: int
    median_ratio: float
    ratio_p25: float
    ratio_p75: float
    success_rate: float
    violations: float
    solve_p50_ms: float
    solve_p95_ms: float
    fit_ms: float
    n_failed: int
    signal: str | None = None
    median_absolute: float = math.nan
    ruler: bool = False
    oracle: bool = False
    time_to_upright: float = math.nan
    why_not: str | None = None
    fallback_median: float = math.nan
    fallback_max: float = math.nan
    successes: tuple = ()
    bounds_kept: float = math.nan
    direct: bool = False

    @property
    def ranked(self) -> bool:
        """Every cell succeeded (:func:`idcontrol.verdict.ranked`): the row may be ranked."""
        return verdict.ranked(self.successes)

    @property
    def below_one(self) -> bool:
        """The median ratio is below 1 (beyond :data:`BELOW_ONE`): the row beat its oracle."""
        return verdict.below_one(self.median_ratio)

    @property
    def identified(self) -> bool:
        """An identified model (not the oracle, not a ruler, not a controller built directly from data)."""
        return not (self.ruler or self.oracle or self.direct)

    @property
    def pair(self) -> str:
        """``"dmdc + mpc"``: the row's identification method and controller."""
        return f"{self.identifier} + {self.controller}"


def is_direct(controller: str) -> bool:
    """A controller kind registered (:data:`idcontrol.control.CONTROLLERS`) as built from recorded data
    instead of a model: its class sets ``direct = True`` (DeePC, SPC).  False for a name not registered here
    (a store may hold rows of a controller registered elsewhere)."""
    if controller not in CONTROLLERS:
        return False
    return bool(getattr(controller_class(controller), "direct", False))


def ratio(row: CellResult) -> float:
    """A cell's cost ratio for ranking: inf when it failed or its plant terminated, NaN when unknown."""
    return row.ranking_ratio()


def fit_score(row: CellResult) -> tuple[float, str]:
    """The open-loop fit of a cell's model as one number (lower is better) and its name.

    The k-step NRMSE (mean over states) at the horizon closest to 25 steps: what an
    MPC relies on.  A free-run score is no use on an unstable plant (every model
    diverges), hence not the default.  NaN when the row has no scores.
    """
    scores = row.scores
    if scores is None:
        return math.nan, "open-loop NRMSE"
    if scores.horizons:
        k = min(sorted(scores.horizons), key=lambda v: abs(v - 25))
        vals = [v for v in scores.k_step_nrmse[scores.horizons.index(k)] if not math.isnan(v)]
        if vals:
            return float(np.mean(vals)), f"{k}-step NRMSE (mean over states)"
    vals = [v for v in scores.free_run_nrmse_per_state if not math.isnan(v)]
    if vals:
        return float(np.mean(vals)), "free-run NRMSE (mean over states)"
    return math.nan, "open-loop NRMSE"


def why_not(row: CellResult) -> str | None:
    """Why a cell did not succeed, from its verdict (:func:`idcontrol.verdict.why_not`); None when it did.

    Every reason that applies, joined by "and", each with the cell's own counts: an
    error, a terminated plant ("cart left the track" on a task with an upright rule),
    the task's own rule ("never held upright", "upright too late"), replaced inputs, a
    broken state bound, a non-finite cost, and "ran on its fallback in 154 of 200 steps
    (osqp: primal infeasible x154)".
    """
    return verdict.why_not(row.judged)


def main_reason(rows: list[CellResult]) -> str | None:
    """Why the cells of ``rows`` that did not succeed did not (:func:`idcontrol.verdict.main_reason`): each
    reason with the number of cells it applies to, most frequent first,
    ``"never held upright (5/5), broke a state bound (2/5)"``; None when every cell succeeded."""
    return verdict.main_reason(r.judged for r in rows)


def _median(values) -> float:
    v = np.asarray([x for x in values if x is not None and not (isinstance(x, float) and math.isnan(x))], float)
    return float(np.median(v)) if v.size else math.nan


def row_stats(identifier: str, controller: str, rows: list[CellResult], signal: str | None = None,
              *, oracle: bool = False) -> LeaderboardRow:
    """The statistics of one leaderboard row over its cells (seeds)."""
    p25, med, p75 = verdict.quartiles([ratio(r) for r in rows])
    ran = [r for r in rows if r.ok]
    success = [r.success for r in rows]
    shares = [r.judged.fallback_share for r in ran]
    outside = {"error", "terminated", "left_track", "bound"}
    kept = [not outside.intersection(r.judged.reasons) for r in rows]
    return LeaderboardRow(
        identifier=identifier, controller=controller, n=len(rows), median_ratio=med, ratio_p25=p25, ratio_p75=p75,
        success_rate=float(np.mean(success)) if rows else math.nan,
        violations=float(np.mean([r.metrics.n_violations for r in ran])) if ran else math.nan,
        solve_p50_ms=1e3 * _median([r.solve_time.p50 for r in ran]),
        solve_p95_ms=1e3 * _median([r.solve_time.p95 for r in ran]),
        fit_ms=1e3 * _median([r.fit_time for r in ran]),
        n_failed=sum(1 for r in rows if not r.ok), signal=signal,
        median_absolute=_quartiles_or_nan([_absolute(r) for r in rows])[1],
        ruler=any(r.is_ruler for r in rows), oracle=oracle,
        time_to_upright=_median([r.metrics.time_to_upright for r in ran if r.success]),
        why_not=main_reason(rows), fallback_median=_median(shares),
        fallback_max=float(max(shares)) if shares else math.nan, successes=tuple(success),
        bounds_kept=float(np.mean(kept)) if rows else math.nan, direct=is_direct(controller))


def _absolute(row: CellResult) -> float:
    if not row.ok:
        return math.inf
    return math.nan if row.absolute_ratio is None else float(row.absolute_ratio)


def _quartiles_or_nan(values) -> tuple[float, float, float]:
    return verdict.quartiles(values)


def leaderboard(rows: list[CellResult], plant: str | None = None, condition: str | None = None, *,
                oracles: list[CellResult] | None = None, by_signal: bool = False,
                signal: str | None = None, task: str | None = None) -> list[LeaderboardRow]:
    """Leaderboard of one plant or task: a row per identification method x controller, ranked rows first.

    The ranked rows (every cell succeeded: ran, kept every bound, did not terminate)
    come first, by median cost ratio; then the others, by median cost ratio.  A ruler
    is a row of its own (``true (mass ×1.3)``).

    Parameters
    ----------
    rows : list of CellResult
        Result rows (``load_results``); only the plant's (task's) cells (and condition)
        are used.
    plant : str, optional
        Only this plant's cells.
    condition : str, optional
        Only this condition (default: all conditions pooled).
    oracles : list of CellResult, optional
        Oracle rows to add as ``identifier = "true"`` rows (ratio 1 by definition).
    by_signal : bool
        A row per identification method x controller x excitation signal.
    signal : str, optional
        Only cells whose training data used this signal.
    task : str, optional
        Only this task preset's cells.
    """
    groups: dict[tuple, list[CellResult]] = defaultdict(list)
    for r in rows:
        if r.role != "cell" or (plant is not None and r.plant != plant) or (task is not None and r.task != task):
            continue
        if (condition is not None and r.condition != condition) or (signal is not None and r.signal != signal):
            continue
        groups[(r.identifier_label, r.controller, r.signal if by_signal else None)].append(r)
    out = [row_stats(i, c, g, s) for (i, c, s), g in groups.items()]
    if oracles:
        og: dict[str, list[CellResult]] = defaultdict(list)
        for r in oracles:
            if r.role == "oracle" and (plant is None or r.plant == plant) and (task is None or r.task == task):
                og[r.controller].append(r)
        out += [row_stats("true", c, g, oracle=True) for c, g in og.items()]
    return sorted(out, key=verdict.sort_key)


def best_rows(board: list[LeaderboardRow]) -> list[LeaderboardRow]:
    """The identified rows that may be called best, best first: ranked, with a median ratio not below 1."""
    return sorted([b for b in board if b.identified and b.ranked and not b.below_one
                   and not math.isnan(b.median_ratio)], key=verdict.sort_key)


def second_best(best: list[LeaderboardRow]) -> LeaderboardRow | None:
    """The row the best is told apart from: the best row of another identification method (another *model*),
    with the same controller kind if there is one; None without one.  ``best`` is :func:`best_rows`."""
    others = [b for b in best[1:] if b.identifier != best[0].identifier] if best else []
    return next((b for b in others if b.controller == best[0].controller), others[0] if others else None)


def fmt_ratio(v: float) -> str:
    """A cost ratio in a table: 4 decimals below 10, ∞, – when unknown."""
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    if math.isinf(v):
        return "∞"
    return f"{v:.4f}" if v < 10 else f"{v:.3g}"


def fmt_share(median: float, top: float) -> str:
    """Fallback steps in a table: ``"0 %"`` without any, else ``"1.5 % / 77 %"`` (median / max over cells)."""
    if math.isnan(median):
        return "–"
    if top == 0:
        return "0 %"
    return f"{fmt(100 * median)} % / {fmt(100 * top)} %"


def fmt_percent(share: float) -> str:
    """A share in a table: ``"80 %"``, – when unknown."""
    return "–" if math.isnan(share) else f"{100 * share:.0f} %"


def fmt(v: float) -> str:
    """A number in a table: three significant digits, no exponent unless tiny or huge."""
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    if math.isinf(v):
        return "∞" if v > 0 else "-∞"
    a = abs(v)
    if a == 0:
        return "0"
    if a >= 1e5 or a < 1e-3:
        return f"{v:.2e}"
    return f"{v:.0f}" if a >= 100 else f"{v:.1f}" if a >= 10 else f"{v:.2f}" if a >= 1 else f"{v:.3f}"


def leaderboard_table(board: list[LeaderboardRow], with_signal: bool = False,
                      with_upright: bool = False) -> tuple[list[str], list[list[str]]]:
    """The table of a leaderboard: "rank" among the ranked rows, or why a row is not ranked (some cell failed,
    terminated or broke a bound; a ratio below 1 beat its oracle and is shown with its violations).

    ``with_upright`` adds the median time to upright of the successful cells (a task with
    an upright rule: the swing-up).  "fallback steps" is the share of steps on a fallback,
    median / max over the cells.  A "why not" column (:attr:`LeaderboardRow.why_not`) is
    added when some row has a cell that did not succeed.
    """
    with_why = any(r.why_not for r in board)
    head = ["identifier", "controller"] + (["signal"] if with_signal else []) + [
        "cells", "median cost ratio", "IQR over seeds", "rank", "absolute ratio", "success"] + (
        ["upright [s]"] if with_upright else []) + [
        "violations [steps]", "fallback steps", "solve p50 [ms]", "solve p95 [ms]", "fit [ms]"] + (
        ["why not"] if with_why else [])
    body = []
    rank = 0
    for r in board:
        spread = "–" if math.isnan(r.ratio_p25) else f"{fmt_ratio(r.ratio_p25)} – {fmt_ratio(r.ratio_p75)}"
        ident = "true (oracle)" if r.oracle else r.identifier
        fails = f" ({r.n_failed} failed)" if r.n_failed else ""
        if r.ranked:
            rank += 1
        place = str(rank) if r.ranked else "not ranked"
        if r.below_one:
            place += " · below 1: beat its oracle"
        body.append([ident, r.controller] + ([r.signal or "–"] if with_signal else []) + [
            f"{r.n}", fmt_ratio(r.median_ratio), spread, place, fmt_ratio(r.median_absolute),
            f"{100 * r.success_rate:.0f} %{fails}"] + ([fmt(r.time_to_upright)] if with_upright else []) + [
            fmt(r.violations), fmt_share(r.fallback_median, r.fallback_max), fmt(r.solve_p50_ms),
            fmt(r.solve_p95_ms), fmt(r.fit_ms)]
            + ([r.why_not or "–"] if with_why else []))
    return head, body


# --- the headline table -----------------------------------------------------------------------------------

@dataclass(frozen=True)
class Headline:
    """One task x condition of the headline table: the best identified model and what it is measured against.

    Attributes
    ----------
    task, condition : str
    board : tuple of LeaderboardRow
        The leaderboard of the task and condition (:func:`leaderboard`).
    best : LeaderboardRow or None
        The best identified row (:func:`best_rows`: ranked, not below 1); None when no
        identified row is ranked.
    second : LeaderboardRow or None
        The row the best is told apart from (:func:`second_best`).
    separation : Separation or None
        Whether best and second are told apart (:func:`idcontrol.verdict.told_apart`,
        with the oracle's horizon error where the grid checked it).
    closest : LeaderboardRow or None
        Without a best: the identified row with the most seeds that succeeded (then
        the leaderboard's order), so that the table still says how near a model came.
    best_direct : LeaderboardRow or None
        The best ranked row of a controller built directly from data (:func:`is_direct`).
    """

    task: str
    condition: str
    board: tuple[LeaderboardRow, ...]
    best: LeaderboardRow | None
    second: LeaderboardRow | None
    separation: Separation | None
    closest: LeaderboardRow | None
    best_direct: LeaderboardRow | None

    @property
    def shown(self) -> LeaderboardRow | None:
        """The row the table's numbers describe: the best, else the closest."""
        return self.best if self.best is not None else self.closest

    @property
    def rulers(self) -> list[LeaderboardRow]:
        """The rulers of the task and condition, by name."""
        return sorted((b for b in self.board if b.ruler), key=lambda b: (b.identifier, b.controller))


def headline(task: str, condition: str, board: list[LeaderboardRow],
             horizon: dict[str, float | None] | None = None) -> Headline:
    """The :class:`Headline` of one task x condition from its leaderboard.

    ``horizon``: controller kind -> the horizon error of the task's oracle (None: its check
    has no figure; a kind without a check is missing).  Two rows of different kinds are
    told apart beyond the larger of their errors; without a figure for either, the spread
    alone decides.
    """
    best = best_rows(board)
    top = best[0] if best else None
    second = second_best(best)
    separation = None
    if second is not None:
        errors = [(horizon or {}).get(b.controller) for b in (top, second)]
        separation = verdict.told_apart(top, second, None if None in errors else max(errors))
    identified = [b for b in board if b.identified]
    closest = None if top is not None else min(identified, key=lambda b: (-b.success_rate, verdict.sort_key(b)),
                                               default=None)
    direct = sorted([b for b in board if b.direct and b.ranked and not b.below_one
                     and not math.isnan(b.median_ratio)], key=verdict.sort_key)
    return Headline(task=task, condition=condition, board=tuple(board), best=top, second=second,
                    separation=separation, closest=closest, best_direct=direct[0] if direct else None)


def ruler_name(row: LeaderboardRow) -> str:
    """``"mass ×1.3"`` for the ruler ``true (mass ×1.3)``: the parameters it gets wrong."""
    name = row.identifier
    return name[len("true ("):-1] if name.startswith("true (") and name.endswith(")") else name


def _ok(row: LeaderboardRow) -> str:
    return f"{round(row.success_rate * row.n)}/{row.n} ok"


def _unbroken(text: str) -> str:
    """``text`` with no-break spaces: a page that wraps a cell wraps it elsewhere."""
    return text.replace(" ", "\u00a0")


def _best_text(h: Headline) -> str:
    if h.best is not None:
        return h.best.pair
    if h.closest is not None:
        return f"none ranked; closest: {_unbroken(h.closest.pair)}, {_ok(h.closest)}"
    return "none"


def _shown(text: Callable[[LeaderboardRow], str]) -> Callable[[Headline], str]:
    return lambda h: "–" if h.shown is None else text(h.shown)


def _spread(row: LeaderboardRow) -> str:
    return "–" if math.isnan(row.ratio_p25) else f"{fmt_ratio(row.ratio_p25)} – {fmt_ratio(row.ratio_p75)}"


def _second_text(h: Headline) -> str:
    return "–" if h.second is None else f"{h.second.pair} {fmt_ratio(h.second.median_ratio)}"


def _told_apart_text(h: Headline) -> str:
    sep = h.separation
    if sep is None:
        return "–"
    if sep.apart:
        return "yes" if sep.horizon_error is not None else "yes (no horizon check)"
    if not sep.beyond_spread:
        return "no: within spread"
    return f"no: within horizon error ({100 * sep.horizon_error:.2g} %)"


def _rulers_text(h: Headline) -> str:
    """The rulers with the controller of the row shown (all rulers, each with its controller, without one).

    Within a ruler the spaces do not break (a page may wrap the list between rulers, never inside one)."""
    rulers = h.rulers
    same = [b for b in rulers if h.shown is not None and b.controller == h.shown.controller]
    return ", ".join(_unbroken(f"{ruler_name(b)}{'' if same else ' + ' + b.controller} {fmt_ratio(b.median_ratio)}"
                               + ("" if b.ranked else f" ({_ok(b)})")) for b in (same or rulers)) or "–"


def _direct_text(h: Headline) -> str:
    b = h.best_direct
    if b is not None:
        return f"{b.controller} {fmt_ratio(b.median_ratio)}"
    return "none ranked" if any(r.direct for r in h.board) else "–"


@dataclass(frozen=True)
class HeadlineColumn:
    """A column of the headline table: its header, its text for one :class:`Headline`, and whether a table
    of these headlines shows it (None: always)."""

    head: str
    text: Callable[[Headline], str]
    shown: Callable[[list[Headline]], bool] | None = None


#: the columns of the headline table, in order: a new column is one line here
HEADLINE_COLUMNS: tuple[HeadlineColumn, ...] = (
    HeadlineColumn("task", lambda h: h.task),
    HeadlineColumn("condition", lambda h: h.condition),
    HeadlineColumn("best identified", _best_text),
    HeadlineColumn("cost ratio", _shown(lambda b: fmt_ratio(b.median_ratio))),
    HeadlineColumn("IQR over seeds", _shown(_spread)),
    HeadlineColumn("second", _second_text),
    HeadlineColumn("told apart", _told_apart_text),
    HeadlineColumn("bounds kept", _shown(lambda b: fmt_percent(b.bounds_kept))),
    HeadlineColumn("fallback steps", _shown(lambda b: fmt_share(b.fallback_median, b.fallback_max))),
    HeadlineColumn("rulers", _rulers_text),
    HeadlineColumn("best direct", _direct_text, shown=lambda hs: any(b.direct for h in hs for b in h.board)),
)


def headline_table(headlines: list[Headline], columns=HEADLINE_COLUMNS) -> tuple[list[str], list[list[str]]]:
    """The headline table: one row per :class:`Headline` (task x condition), one column per
    :class:`HeadlineColumn` that these headlines show.  Returns the header and the rows of text."""
    cols = [c for c in columns if c.shown is None or c.shown(headlines)]
    return [c.head for c in cols], [[c.text(h) for c in cols] for h in headlines]
