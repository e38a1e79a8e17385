"""The report of a benchmark as one document: its sections, put together by :func:`write_report`.

The sections, in order: the title and one short paragraph; the headline table (the best
identified model per task and condition, :func:`~idcontrol.report.tables.headline_table`),
with the same in words folded below it; how to read the report (the run, the
definitions; folded); the figure of controllers built directly from data against
identified models (when the grid has such controllers) and the data-efficiency figure;
per task a leaderboard with its oracles and horizon checks, a heat map, the leaderboards
per condition and, for a task with an upright rule, a filmstrip; the other figures; the
failures and skipped combinations; and how to reproduce the run.  The first screen of
the HTML page holds the title, the paragraph and the headline table.  Each
section reads the rows and the run's record through one context (the axes in display
order) and writes into a :class:`~idcontrol.report.html.Doc`; the tables and numbers come
from :mod:`idcontrol.report.tables`, the figures from :mod:`idcontrol.report.figures`.
"""

from __future__ import annotations

import json
import math
import re
import time
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

from ..benchmark.record import RUN_FILE, GridSummary, RunRecord, load_results, read_run
from ..errors import DataError
from ..provenance import library_versions, machine_info
from ..results import RESULTS_FILE, CellResult
from ..storage import atomic_write_text
from ..verdict import FALLBACK_SHARE, JUDGED_FROM_METRICS, format_statuses, horizon_error, horizon_errors
from . import figures as fig
from .html import Doc, to_html, to_markdown
from .tables import (
    MPC_KINDS,
    LeaderboardRow,
    best_rows,
    fmt,
    fmt_ratio,
    fmt_share,
    headline,
    headline_table,
    is_direct,
    leaderboard,
    leaderboard_table,
    ratio,
    row_stats,
    why_not,
)

__all__ = ["ReportPaths", "write_report", "REPORT_MD", "REPORT_HTML", "FIGURE_DIR"]

#: the files :func:`write_report` writes: the Markdown, the HTML page and the folder of the figures
REPORT_MD = "report.md"
REPORT_HTML = "report.html"
FIGURE_DIR = "figures"


@dataclass(frozen=True)
class ReportPaths:
    """Files written by :func:`write_report`.

    Attributes
    ----------
    markdown, html : Path
    figures : dict
        Figure name -> PNG path.
    n_rows : int
        Result rows the report was made from.
    """

    markdown: Path
    html: Path
    figures: dict
    n_rows: int

    def __str__(self) -> str:
        return f"report: {self.html} ({self.markdown}, {len(self.figures)} figures, {self.n_rows} cells)"


@dataclass(frozen=True)
class _Context:
    """What every section of the report reads: the rows, the run, and the axes in display order."""

    rows: list[CellResult]
    run: RunRecord
    grid: GridSummary
    base: Path
    fig_dir: Path
    cells: list[CellResult]
    oracles: list[CellResult]
    plants: list[str]
    tasks: list[str]
    identifiers: list[str]
    controllers: list[str]
    conditions: list[str]
    signals: list[str]
    skipped: set
    show_true: bool
    checks: list[CellResult]

    @property
    def task_plant(self) -> dict[str, str]:
        return {r.task: r.plant for r in self.rows}

    def panel(self, task: str) -> str:
        """A task's name in figure files: its plant's when the plant runs only this task (``heatmap_cart``)."""
        plant = self.task_plant[task]
        return plant if sum(1 for p in self.task_plant.values() if p == plant) == 1 else task

    @property
    def skipped_by_task(self) -> set:
        """The skipped (task, identifier, controller) combinations."""
        return {(t, i, k) for t, p in self.task_plant.items() for (sp, i, k) in self.skipped if sp == p}

    def rule(self, task: str) -> str | None:
        """What the own success rule of ``task`` asks (the swing-up's upright rule), from its rows' verdicts;
        None for a task without one, "" when its rows did not record the rule's words."""
        verdicts = [r.judged for r in self.rows if r.task == task and r.ok]
        text = next((v.rule for v in verdicts if v.rule), None)
        if text:
            return text
        return "" if any(v.has_rule for v in verdicts) else None

    def horizon(self, task: str) -> dict[str, float | None]:
        """Controller kind -> the horizon error of ``task``'s oracle (None: its check has no figure); a kind
        without a check is missing."""
        return {k: e for (t, k), e in horizon_errors(self.checks, self.oracles).items() if t == task}

    @property
    def oracles_by_key(self) -> dict[str, CellResult]:
        return {r.key: r for r in self.oracles}

    @property
    def main_signal(self) -> str | None:
        return self.signals[0] if self.signals else None

    def task_signal(self, task: str) -> str | None:
        """The main signal of ``task``: the first of the grid's signals that its cells were trained on (a plant
        may set its own, as the swing-up's energy pumping)."""
        used = {r.signal for r in self.cells if r.task == task}
        return next((sig for sig in self.signals if sig in used), self.main_signal)

    def task_conditions(self, task: str) -> list[str]:
        """The conditions ``task`` ran in (an ``exclude`` may leave a task out of some)."""
        used = {r.condition for r in self.cells if r.task == task}
        return [cond for cond in self.conditions if cond in used]

    @property
    def on_main(self) -> list[CellResult]:
        """The cells trained on their task's main signal: headlines and heat maps compare like with like."""
        main = {task: self.task_signal(task) for task in {r.task for r in self.cells}}
        return [r for r in self.cells if r.signal == main[r.task]]

    def sig_note_of(self, task: str) -> str:
        return f" (training signal {self.task_signal(task)})" if len(self.signals) > 1 else ""

    @property
    def sig_note(self) -> str:
        if len(self.signals) < 2:
            return ""
        mains = list(dict.fromkeys(self.task_signal(t) for t in self.tasks))
        if len(mains) == 1:
            return f" (training signal {mains[0]})"
        return " (training signal of each task: " + ", ".join(f"{t} {self.task_signal(t)}" for t in self.tasks) + ")"


def _order(values, preferred) -> list:
    present = list(dict.fromkeys(values))
    return [v for v in preferred if v in present] + [v for v in present if v not in preferred]


def _context(results_path, fig_dir: Path) -> _Context:
    p = Path(results_path)
    results = p / RESULTS_FILE if p.is_dir() else p
    rows = load_results(results)
    if not rows:
        raise DataError(f"write_report: no result rows in {str(results_path)!r}")
    run_file = results.parent / RUN_FILE
    run = read_run(run_file) if run_file.exists() else RunRecord(status="")
    grid = run.grid
    checks = [r for r in rows if r.role == "horizon_check"]
    rows = [r for r in rows if r.role != "horizon_check"]
    cells = [r for r in rows if r.role == "cell"]
    return _Context(
        rows=rows, run=run, grid=grid, base=results.parent, fig_dir=fig_dir, cells=cells,
        oracles=[r for r in rows if r.role == "oracle"],
        plants=_order([r.plant for r in rows], grid.plants),
        tasks=_order([r.task for r in rows], grid.tasks),
        identifiers=_order([r.identifier_label for r in cells], grid.identifiers),
        controllers=_order([r.controller for r in rows], grid.controllers),
        conditions=_order([r.condition for r in cells], grid.condition_names),
        signals=_order([r.signal for r in cells], grid.signals),
        skipped={(s.plant, s.identifier, s.controller) for s in run.skipped},
        show_true="true" in grid.identifiers, checks=checks)


# --- sections ----------------------------------------------------------------------------------------

def _count(n: int, word: str) -> str:
    """``"1 task"``, ``"4 tasks"``."""
    return f"{n} {word}" + ("" if n == 1 else "s")


def _title(doc: Doc, c: _Context) -> None:
    """The title and one short paragraph: what was run, and what the table below it holds."""
    doc.h(1, c.grid.name or "idcontrol benchmark")
    n_fail = sum(1 for r in c.rows if not r.ok)
    seeds = len({r.seed for r in c.cells})
    run = c.run
    status = f"; run {run.status}" + (f", {run.wall_time:.0f} s" if run.wall_time else "") if run.status else ""
    doc.p(f"{_count(len(c.cells), 'cell')} and {_count(len(c.oracles), 'oracle run')} ({n_fail} failed): "
          f"{_count(len(c.tasks), 'task')}, {_count(len(c.conditions), 'condition')}, {_count(seeds, 'seed')}"
          f"{status}. Per task and condition, the best identified "
          f"model whose every seed succeeded, by its **cost ratio**: its closed-loop cost over that of the same "
          f"controller on the true model (1 is as good as knowing the plant).")


def _reading_guide(doc: Doc, c: _Context) -> None:
    """The run in full and the definitions the tables use, folded: a reader who knows them skips them."""
    run = c.run
    when = time.strftime("%Y-%m-%d %H:%M", time.localtime(run.started)) if run.started else "?"
    wall = run.wall_time
    doc.fold("How to read this report: the run, the cost ratio, success, fallbacks", open=False)
    doc.p(f"Plants {', '.join(c.plants)}; tasks {', '.join(c.tasks)}; identification methods "
          f"{', '.join(c.identifiers)}; controllers {', '.join(c.controllers)}; conditions "
          f"{', '.join(c.conditions)}; signals {', '.join(c.signals)}. Started {when}"
          + (f", {wall:.0f} s wall time on {run.workers} {run.executor} worker(s)" if wall else "")
          + (f"; run status: **{run.status}**" if run.status else "") + ".")
    doc.p("The **cost ratio** of a cell is its closed-loop cost on the true plant divided by the cost of the same "
          "controller kind built on the true model (the oracle), under the same closed-loop conditions and seed: "
          "1 is as good as knowing the plant (the model regret). The **absolute ratio** divides by the best "
          "controller on the true model for the task (the cheapest oracle that kept every bound), so controller "
          "kinds are comparable. A cell that failed or whose plant terminated early (a fallen pole) counts as ∞. "
          "Spreads are interquartile ranges over seeds. A cell **succeeds** when it ran, its plant did not "
          "terminate, its cost is finite, no input had to be replaced, it kept every state bound of its task, "
          "it passed its task's own rule (if any) and its controller used a fallback (the solver failed and a "
          f"backup gave the input) in at most {100 * FALLBACK_SHARE:g} % of its steps; each cell's verdict is "
          "stored with its row when it is computed. **Fallback steps** are the share of a cell's steps on a "
          "fallback, median / max over seeds.")
    doc.p("Ranked: identifier + controller pairs whose every seed succeeded; best: the lowest median cost ratio "
          "among them that is not below 1 (a ratio below 1 beat its oracle: the oracle is not optimal there, luck "
          "is not skill). The best two are told apart only when the gap between their medians exceeds both their "
          "spread over seeds and the oracle's horizon error (the cost change at twice the horizon, in the oracle "
          "tables). Rulers are the true model with deliberately wrong parameters: what a known error costs.")
    old = [r for r in c.rows + c.checks if r.judged.judged == JUDGED_FROM_METRICS]
    if old:
        doc.p(f"{len(old)} of {len(c.rows) + len(c.checks)} rows were written before rows stored their verdict: "
              f"they are judged from their stored metrics (their success as stored, the fallback share from their "
              f"counts; the solvers' statuses were not recorded), listed under Failures.")
    doc.end_fold()


def _describe_row(b: LeaderboardRow) -> str:
    return (f"{b.identifier} + {b.controller}, median cost ratio {fmt_ratio(b.median_ratio)} "
            f"(IQR {fmt_ratio(b.ratio_p25)} – {fmt_ratio(b.ratio_p75)}; absolute {fmt_ratio(b.median_absolute)})")


def _headline(task: str, cond: str, board: list[LeaderboardRow], sig_note: str, upright: bool = False,
              horizon: dict[str, float | None] | None = None) -> str:
    """One task x condition: the best ranked identified model, whether it stands out, what was not ranked and why.

    ``upright``: the task has an upright rule (the swing-up): the best row's time to upright is given, and
    success means the pole was held upright too.  ``horizon``: controller kind -> the horizon error of the
    task's oracle (:func:`idcontrol.verdict.told_apart` asks the gap to the second to exceed it too).
    """
    text = f"**{task}, {cond}**{sig_note}: "
    h = headline(task, cond, board, horizon)
    best = best_rows(board)
    if h.best is not None:
        text += f"best {_describe_row(h.best)}"
        if upright and not math.isnan(h.best.time_to_upright):
            text += f", upright after {fmt(h.best.time_to_upright)} s (median)"
        if h.best.fallback_max > 0:
            text += f", fallback steps {fmt_share(h.best.fallback_median, h.best.fallback_max)} (median / max)"
        if h.second is not None:
            second, sep = h.second, h.separation
            if sep.apart:
                text += (f"; it differs from the second, {second.pair} ({fmt_ratio(second.median_ratio)}), "
                         f"{sep.why()}")
            else:
                text += f"; the second, {second.pair} ({fmt_ratio(second.median_ratio)}), {sep.why()}"
    elif upright:
        text += "no identified model swung the pole up and held it upright in every seed"
    else:
        text += "no identified model succeeded in every seed"
    beat = [b for b in board if b.identified and b.below_one]
    if beat:
        text += "; below 1 (beat their oracle, never called best): " + ", ".join(
            f"{b.identifier} + {b.controller} {fmt_ratio(b.median_ratio)} with {fmt(b.violations)} violating steps "
            f"on average, success {100 * b.success_rate:.0f} %" for b in beat[:3])
    unranked = [b for b in board if b.identified and not b.ranked and not b.below_one]
    if unranked:
        text += "; not ranked (some seed did not succeed) — " + "; ".join(
            f"{b.identifier} + {b.controller}: {b.why_not}" for b in unranked[:4]) + (
            f" and {len(unranked) - 4} more pair(s)" if len(unranked) > 4 else "")
    direct = [b for b in board if b.direct]
    if direct:
        text += "; built directly from the data: " + ", ".join(
            f"{b.pair} {fmt_ratio(b.median_ratio)}" + ("" if b.ranked else f" (not ranked: {b.why_not})")
            for b in direct)
    rulers = [b for b in board if b.ruler]
    if rulers:
        text += "; rulers: " + ", ".join(f"{b.identifier} + {b.controller} {fmt_ratio(b.median_ratio)}"
                                         + ("" if b.ranked else f" (success {100 * b.success_rate:.0f} %)")
                                         for b in rulers)
    mpc = [m for m in best if m.controller in MPC_KINDS]
    if mpc:
        m = mpc[0]
        within = "within" if m.median_ratio <= 1.02 else "not within"
        text += f"; best MPC: {m.identifier} + {m.controller} ({within} 2 % of its oracle)"
    return text


def _headlines(doc: Doc, c: _Context) -> None:
    """The headline table (the best identified model per task and condition, on each task's main signal), then
    the same in words, folded."""
    items, rows = [], []
    for task in c.tasks:
        for cond in c.conditions:
            board = [b for b in leaderboard(c.on_main, None, cond, task=task) if not math.isnan(b.median_ratio)]
            if board:
                rows.append(headline(task, cond, board, c.horizon(task)))
                items.append(_headline(task, cond, board, c.sig_note_of(task), upright=c.rule(task) is not None,
                                       horizon=c.horizon(task)))
    if not rows:
        doc.p("No task and condition has a cell with a cost ratio: nothing to rank (see Failures).")
        return
    head, body = headline_table(rows)
    signals = f" Each task is trained on its main signal{c.sig_note}." if c.sig_note else ""
    doc.table(head, body, name="headlines",
              note="Best identified: the lowest median cost ratio among the models whose every seed succeeded (not "
                   "below 1); when none did, the columns describe the model with the most seeds that succeeded. "
                   "Told apart: the gap to the second exceeds their spread over seeds and the oracle's horizon "
                   "error. Bounds kept: the share of seeds that kept every state bound. Fallback steps: the share "
                   "of steps on a fallback, median / max over seeds. Rulers: the true model with a wrong "
                   "parameter, with the same controller." + signals)
    doc.fold("The headlines in words", open=False)
    doc.bullets(items)
    doc.end_fold()


def _by_condition_table(doc: Doc, c: _Context, plant: str) -> None:
    """One row per identifier x controller, one column per condition: the median cost ratio (``plant``: a task)."""
    on_main = c.on_main
    conditions = c.task_conditions(plant)
    head = ["identifier", "controller"] + [f"{cond}" for cond in conditions]
    combos = sorted({(r.identifier_label, r.controller) for r in on_main if r.task == plant},
                    key=lambda ic: (c.identifiers.index(ic[0]) if ic[0] in c.identifiers else 99,
                                    c.controllers.index(ic[1]) if ic[1] in c.controllers else 99))
    body = []
    for ident, ctrl in combos:
        line = [ident, ctrl]
        for cond in conditions:
            g = [r for r in on_main if r.task == plant and r.condition == cond
                 and r.identifier_label == ident and r.controller == ctrl]
            if not g:
                line.append("–")
                continue
            st = row_stats(ident, ctrl, g)
            line.append(fmt_ratio(st.median_ratio)
                        + (f" ({100 * st.success_rate:.0f} % ok)" if st.success_rate < 1 else ""))
        body.append(line)
    doc.h(3, f"{plant} · median cost ratio by condition{c.sig_note_of(plant)}")
    doc.table(head, body, note="In brackets, when not all seeds succeeded: the share that did (no failure, no "
                               "termination, every state bound of the task kept). The full leaderboards per "
                               "condition follow the heat map.")


def _leaderboards(doc: Doc, c: _Context, figures: dict[str, Path]) -> None:
    for task in c.tasks:
        plant = c.task_plant[task]
        doc.h(2, f"Leaderboard: {task}")
        n_steps = sorted({r.n_steps for r in c.rows if r.task == task})
        steps = ", ".join(map(str, n_steps))
        doc.p(f"Task preset `{task}` on the {plant}, {steps} closed-loop steps. Ranked rows (a rank) first, by "
              f"median cost ratio, then the rows not ranked (some seed failed, terminated or broke a bound); the "
              f"absolute ratio is to the best controller on the true model for the task; solve times are medians "
              f"over cells of each cell's p50/p95 of `act()`; fit time is the identification time; violations: "
              f"steps outside a state bound of the task." + _rule_text(c.rule(task)))
        _oracle_table(doc, c, task)
        if len(c.task_conditions(task)) > 1:
            _by_condition_table(doc, c, task)
        name = f"heatmap_{c.panel(task)}"
        identifiers = [i for i in c.identifiers if any(r.identifier_label == i for r in c.cells if r.task == task)]
        controllers = [k for k in c.controllers if any(r.controller == k for r in c.cells if r.task == task)]
        figures[name] = fig.heatmap(c.on_main, task, c.task_conditions(task), identifiers, controllers,
                                    c.skipped_by_task, c.fig_dir / f"{name}.png")
        doc.figure(f"heat map {task}", figures[name],
                   f"{task}: median cost ratio per identification method and controller, one panel per condition"
                   f"{c.sig_note_of(task)}. The colour is logarithmic in the excess cost |cost ratio − 1|, from "
                   f"0.01 % (dark blue) through 5 % (pale yellow) to 1000 % (dark red); black: terminated early "
                   f"(∞), grey: failed, hatched: not in the grid; dashed outline: not every seed succeeded.")
        for cond in c.conditions:
            in_cond = [r for r in c.cells if r.task == task and r.condition == cond]
            split = len({r.signal for r in in_cond}) > 1
            board = leaderboard(c.cells, None, cond, oracles=c.oracles if c.show_true else None, by_signal=split,
                                task=task)
            if not board:
                continue
            head, body = leaderboard_table(board, with_signal=split, with_upright=c.rule(task) is not None)
            spec = c.grid.condition(cond)
            desc = ", ".join(f"{k} = {v}" for k, v in spec.items()) if spec is not None else ""
            doc.fold(f"{task} · condition {cond}" + (f" ({desc})" if desc else " (the defaults)"))
            doc.table(head, body)
            doc.end_fold()
        if c.rule(task) is not None:
            _filmstrip(doc, c, task, figures)


def _rule_text(rule: str | None) -> str:
    """What a task's success rule asks (its words from the rows' verdicts), for the leaderboard's paragraph
    ("" without a rule)."""
    if rule is None:
        return ""
    asks = rule or "the task's own success rule (its words are not recorded in these rows)"
    return (f" The task has a success rule: a run succeeds only if it also keeps {asks}; 'upright [s]' is the "
            f"median time to upright over the seeds that succeeded, 'why not' the reasons seeds did not "
            f"succeed, each with its count (a run that never held the pole upright still has a finite cost ratio, "
            f"but is never ranked).")


#: identifiers whose model is linear (in its state or a lifted one): the contrast on a swing-up
_LINEAR = ("dmdc", "edmdc")


def _filmstrip(doc: Doc, c: _Context, task: str, figures: dict[str, Path]) -> None:
    """A task with an upright rule (the swing-up): the cart and the pole at 8 instants of the best successful
    identified-model run, of its oracle, and of a failing model (a linear one where there is one)."""
    stored = [r for r in c.cells if r.task == task and r.ok and r.trajectory and (c.base / r.trajectory).exists()]
    good = [r for r in stored if r.success and not r.is_ruler]
    best = min(good, key=lambda r: (ratio(r) if not math.isnan(ratio(r)) else math.inf, r.key)) if good else None
    oracle = c.oracles_by_key.get(best.oracle_key) if best is not None else None
    if oracle is None:
        oracle = min((o for o in c.oracles if o.task == task and o.ok and o.trajectory
                      and (c.base / o.trajectory).exists()), key=lambda o: (o.seed, o.key), default=None)
    ref = best or oracle
    if ref is None:
        return
    rank = {ident: i for i, ident in enumerate(c.identifiers)}
    failing = min((r for r in stored if not r.success and not r.is_ruler),
                  key=lambda r: (r.seed != ref.seed, r.condition != getattr(best, "condition", r.condition),
                                 r.identifier not in _LINEAR, rank.get(r.identifier_label, 99), r.key), default=None)
    runs, parts = {}, []
    if best is not None:
        runs[f"{best.identifier_label} + {best.controller} (seed {best.seed}, {best.condition}): cost ratio "
             f"{fmt_ratio(ratio(best))}, {_upright_at(best)}"] = best
        parts.append(f"the best successful identified model ({best.identifier_label} + {best.controller}, "
                     f"lowest cost ratio)")
    if oracle is not None and oracle.trajectory and (c.base / oracle.trajectory).exists():
        runs[f"oracle: true model + {oracle.controller} (seed {oracle.seed}): {_upright_at(oracle)}"] = oracle
        parts.append("the oracle (the same controller on the true model, from the same start)")
    if failing is not None:
        runs[f"{failing.identifier_label} + {failing.controller} (seed {failing.seed}, {failing.condition}): "
             f"{why_not(failing)}"] = failing
        parts.append(f"{failing.identifier_label} + {failing.controller}, which did not succeed "
                     f"({why_not(failing)})")
    name = f"filmstrip_{c.panel(task)}"
    path = fig.filmstrip(runs, c.base, c.fig_dir / f"{name}.png",
                         title=f"{task}: the swing-up from hanging, frame by frame")
    if path is None:
        return
    figures[name] = path
    t_end = max(r.n_steps * r.solve_time.dt for r in runs.values())
    none = "" if best is not None else " No identified model succeeded in any seed."
    doc.h(3, f"{task} · filmstrip")
    doc.figure(f"filmstrip {task}", path,
               f"{task}: the cart and the pole at 8 instants from 0 to {t_end:g} s, one row per run: "
               f"{'; '.join(parts)}.{none} Orange: the pole at that instant (drawn 2 m long, the plant's pole); "
               f"faint blue: where it was at the earlier instants of the row; red ticks: the task's bounds on the "
               f"cart position. Drawn with matplotlib from the stored trajectories.")


def _upright_at(row: CellResult) -> str:
    t = row.metrics.time_to_upright if row.metrics is not None else None
    return f"upright at {t:.2f} s" if t is not None else "never held upright"


def _oracle_table(doc: Doc, c: _Context, task: str) -> None:
    """The oracles of a task: each controller kind on the true model, its absolute ratio, and its horizon check."""
    kinds = [k for k in c.controllers if any(o.task == task and o.controller == k for o in c.oracles)]
    if not kinds:
        return
    upright = c.rule(task) is not None
    body = []
    for kind in kinds:
        mine = [o for o in c.oracles if o.task == task and o.controller == kind]
        st = row_stats("true", kind, mine, oracle=True)
        check = _horizon_figure(c, task, kind)
        body.append([kind, f"{len(mine)}", f"{100 * st.success_rate:.0f} %"]
                    + ([fmt(st.time_to_upright)] if upright else [])
                    + [fmt(st.violations), fmt_share(st.fallback_median, st.fallback_max),
                       fmt_ratio(st.median_absolute), check])
    doc.table(["oracle (true model +)", "runs", "success"] + (["upright [s]"] if upright else [])
              + ["violations [steps]", "fallback steps", "absolute ratio", "cost change at twice the horizon"], body,
              note="The absolute ratio of an oracle compares controller kinds on the true model (1: the best kind "
                   "for the task). The last column is |cost(2N) − cost(N)| / cost(N) of the oracle run again with "
                   "its horizon N doubled (first seed, nominal conditions): below 1 % the oracle is near-optimal "
                   "and a cost ratio measures the model, not the horizon (– when the grid did not check).")


def _horizon_figure(c: _Context, task: str, kind: str) -> str:
    """``"0.12 % (N = 60 → 120)"`` for the task's oracle of ``kind``, from the grid's horizon checks."""
    by_key = c.oracles_by_key
    figures = []
    for chk in c.checks:
        o = by_key.get(chk.oracle_key)
        if o is None or chk.task != task or chk.controller != kind:
            continue
        if not (chk.ok and o.ok) or chk.terminated or o.terminated:
            figures.append("no figure (a run failed or terminated)")
            continue
        change = horizon_error(o.cost, chk.cost)
        # the controller's own horizon (NMPC's, in stages) where it sets one, else the task's
        own = chk.experiment.controller_options.get("horizon")
        n2 = int(own if own is not None else chk.experiment.task_options.get("horizon"))
        stages = chk.experiment.controller_options.get("stage_steps", 1)
        unit = f" stages of {stages} steps" if stages != 1 else ""
        verdict = "" if change < 0.01 else ", NOT near-optimal"
        figures.append(f"{100 * change:.2g} % (N = {n2 // 2} → {n2}{unit}){verdict}")
    return "; ".join(figures) or "–"


def _trained(c: _Context) -> list[str]:
    """The identifiers trained on data: a ruler has none, and no place on the data or signal axes."""
    return [i for i in c.identifiers if not i.startswith("true (")]


def _key_figures(doc: Doc, c: _Context, figures: dict[str, Path]) -> None:
    """The figures a reader looks at first: direct against identified (when the grid has controllers built
    directly from data), then data efficiency."""
    direct = sorted({r.controller for r in c.cells if is_direct(r.controller)}, key=c.controllers.index)
    if direct:
        path = fig.direct_vs_identified([r for r in c.on_main if not r.is_ruler], c.tasks, direct,
                                        c.fig_dir / "direct_vs_identified.png")
        if path is not None:
            figures["direct_vs_identified"] = path
            doc.h(2, "Direct against identified")
            doc.figure("direct against identified", path,
                       f"Excess cost over the oracle, 100 (cost ratio − 1) %, against the number of training "
                       f"samples: the controllers built directly from the data ({', '.join(direct)}; thick lines) "
                       f"against each identified model + controller (thin), one panel per task and training-data "
                       f"noise level; median over seeds with the interquartile range (bars and band); nominal "
                       f"plant, noise-free closed loop without an estimator{c.sig_note}.")
    doc.h(2, "Data efficiency")
    figures["data_efficiency"] = fig.data_efficiency([r for r in c.on_main if not r.is_ruler], c.tasks,
                                                     c.controllers, _trained(c),
                                                     c.fig_dir / "data_efficiency.png")
    doc.figure("data efficiency", figures["data_efficiency"],
               f"Excess cost over the oracle, 100 (cost ratio − 1) %, against the number of training samples, per "
               f"controller: median over seeds with the interquartile range (bars and band), noise-free data"
               f"{c.sig_note} only; the methods are drawn side by side around each length. The axis is linear "
               f"within ±0.1 % and logarithmic beyond; dashed: the oracle.")


def _figures(doc: Doc, c: _Context, figures: dict[str, Path]) -> None:
    """The other figures: open-loop fit and excitation signal against cost, solve times, best and worst cells."""
    doc.h(2, "More figures")
    trained = _trained(c)
    path, rhos = fig.fit_vs_cost(c.cells, c.tasks, c.identifiers, c.controllers, c.fig_dir / "fit_vs_cost.png")
    figures["fit_vs_cost"] = path
    rho_text = "; ".join(f"{p}: ρ = {fmt(v)}" for p, v in rhos.items())
    doc.figure("open-loop fit against closed-loop cost", path,
               f"Open-loop fit of each cell's model on validation data (x) against its closed-loop excess cost "
               f"over the oracle (y). "
               f"Rank correlation {rho_text}: a positive ρ means better fits tend to give cheaper closed loops; "
               f"points spread vertically at the same fit show where the fit does not tell.")
    # compare signals only where every signal ran, so that no signal gets the harder conditions
    multi = [cond for cond in c.conditions
             if len({r.signal for r in c.cells if r.condition == cond}) > 1] or c.conditions
    # and on the tasks trained on several signals (a plant with its own signal, as the swing-up, has nothing
    # to compare), unless none is
    tasks = [t for t in c.tasks if len({r.signal for r in c.cells if r.task == t}) > 1] or c.tasks
    figures["signal_vs_cost"] = fig.signal_vs_cost([r for r in c.cells if r.condition in multi and not r.is_ruler
                                                    and r.task in tasks],
                                                   tasks, c.signals, trained, c.fig_dir / "signal_vs_cost.png")
    doc.figure("excitation signal against closed-loop cost", figures["signal_vs_cost"],
               f"Excess cost over the oracle per excitation signal of the training data, per identification "
               f"method (boxes: quartiles over seeds and controllers), all controllers "
               f"pooled; condition {', '.join(multi)} (where every signal ran).")
    figures["solve_times"] = fig.solve_times(c.cells + c.oracles, c.tasks, c.controllers, c.identifiers, c.base,
                                             c.fig_dir / "solve_times.png")
    doc.figure("solve-time distributions", figures["solve_times"],
               "Wall time of each controller step; the dashed red line is the sampling period (real-time budget).")
    for plant in c.tasks:
        path, best, worst = fig.best_worst(c.cells, c.oracles_by_key, plant, c.base,
                                           c.fig_dir / f"best_worst_{c.panel(plant)}.png")
        if path is None:
            continue
        figures[f"best_worst_{c.panel(plant)}"] = path
        doc.figure(f"best and worst cell {plant}", path,
                   f"{plant}: closed-loop trajectories of the best cell among those that kept every bound "
                   f"({fig.describe(best)}, ratio {fmt_ratio(ratio(best))}, left) and of the worst cell "
                   f"({fig.describe(worst)}, ratio {fmt_ratio(ratio(worst))}, right), each with its oracle "
                   f"(dashed); dotted: reference; red: bounds.")


def _failures(doc: Doc, c: _Context) -> None:
    """Failed cells, cells whose plant terminated, cells without a ratio, warnings, skipped combinations."""
    doc.h(2, "Failures and skipped combinations")
    fails: dict[tuple, list] = defaultdict(list)
    for r in c.rows:
        if not r.ok:
            reason = str(r.error or "?").split(" | ")[0]
            fails[(r.plant, r.condition or "(oracle)", r.identifier, r.controller, reason)].append(r.seed)
    if fails:
        doc.table(["plant", "condition", "identifier", "controller", "seeds", "reason"],
                  [[p, cond, i, k, ", ".join(map(str, sorted(s))), reason] for (p, cond, i, k, reason), s in
                   sorted(fails.items())])
    else:
        doc.p("No cell raised an error.")
    fell: dict[tuple, list] = defaultdict(list)
    for r in c.cells:
        if r.ok:
            fell[(r.plant, r.condition, r.identifier, r.controller)].append(bool(r.terminated))
    fell_rows = [[p, cond, i, k, f"{sum(v)} of {len(v)}"] for (p, cond, i, k), v in fell.items() if any(v)]
    if fell_rows:
        doc.p("Cells that ran but whose plant terminated early (the pole fell or the cart left the track; "
              "counted as ∞):")
        doc.table(["plant", "condition", "identifier", "controller", "terminated"], fell_rows)
    short: dict[tuple, list] = defaultdict(list)
    for r in c.cells:
        if r.ok and not r.terminated and not r.success:
            short[(r.task, r.condition, r.identifier_label, r.controller, why_not(r))].append(r.seed)
    if short:
        doc.p("Cells that ran to the end but did not succeed (they keep their cost ratio, but are never ranked):")
        doc.table(["task", "condition", "identifier", "controller", "seeds", "why not"],
                  [[t, cond, i, k, ", ".join(map(str, sorted(s))), why]
                   for (t, cond, i, k, why), s in sorted(short.items())])
    _fallback_table(doc, c)
    old = [r for r in c.rows + c.checks if r.judged.judged == JUDGED_FROM_METRICS]
    if old:
        doc.p(f"{len(old)} rows carry no stored verdict (written before rows stored one) and are judged from "
              f"their stored metrics: " + ", ".join(sorted({f"{r.task}/{r.identifier_label}+{r.controller}"
                                                            for r in old}))[:600] + ".")
    no_ratio: dict[tuple, int] = defaultdict(int)
    for r in c.cells:
        if r.ok and r.cost_ratio is None:
            no_ratio[(r.plant, r.controller, r.oracle_error or "no oracle")] += 1
    for (plant, ctrl, why), n in sorted(no_ratio.items()):
        doc.p(f"{plant} / {ctrl}: {n} cells have no cost ratio (shown as –): {why}.")
    warned: dict[str, list] = defaultdict(list)
    for r in c.rows:
        for w in r.warnings:
            # numbers differ from cell to cell; the kind of warning is the text without them
            kind = re.sub(r"-?\d[\d.e+-]*", "#", w)[:160]
            warned[kind].append(f"{r.plant}/{r.identifier}+{r.controller}")
    if warned:
        top = sorted(warned.items(), key=lambda kv: -len(kv[1]))[:8]
        doc.p(f"Warnings raised in {sum(1 for r in c.rows if r.warnings)} cells (each row of the store lists "
              f"its own under `warnings`); the most frequent kinds (# stands for numbers):")
        doc.table(["cells", "where", "reason"],
                  [[str(len(v)), ", ".join(sorted(set(v)))[:200], k] for k, v in top])
    if c.run.skipped:
        doc.table(["plant", "identifier", "controller", "skipped: why"],
                  [[s.plant, s.identifier, s.controller, s.reason] for s in c.run.skipped])


def _fallback_table(doc: Doc, c: _Context) -> None:
    """The cells and oracles whose controller used a fallback in some step: how often, and the solver's words."""
    groups: dict[tuple, list[CellResult]] = defaultdict(list)
    for r in c.rows:
        if r.ok and r.judged.n_fallbacks:
            groups[(r.task, r.condition or "(oracle)", r.identifier_label, r.controller)].append(r)
    if not groups:
        doc.p("No controller used a fallback in any step.")
        return
    body = []
    for (task, cond, ident, ctrl), rs in sorted(groups.items()):
        rs = sorted(rs, key=lambda r: r.seed)
        statuses: dict[str, dict[str, int]] = {}
        for r in rs:
            mine = statuses.setdefault(r.judged.solver, {})
            for status, n in r.judged.failed_statuses.items():
                mine[status] = mine.get(status, 0) + n
        told = "; ".join(t for t in (format_statuses(k, v) for k, v in statuses.items()) if t) or "not recorded"
        steps = ", ".join(f"{r.seed}: {r.judged.n_fallbacks}/{r.judged.n_steps}" for r in rs)
        over = sum(1 for r in rs if "fallback" in r.judged.reasons)
        body.append([task, cond, ident, ctrl, steps, f"{over} of {len(rs)}", told])
    doc.p(f"Cells and oracle runs whose controller used a fallback (its solve failed; the shifted previous plan "
          f"or the backup LQR gave the input) in some step; above {100 * FALLBACK_SHARE:g} % of its steps a run is "
          f"not a success of its controller:")
    doc.table(["task", "condition", "identifier", "controller", "fallback steps by seed", "over the limit",
               "solver status of the failed steps"], body)


def _reproduce(doc: Doc, c: _Context) -> None:
    """The command, the settings of the grid, the library versions and the machine."""
    run = c.run
    doc.h(2, "Reproduce")
    if run.command:
        doc.p("The command that produced these results:")
        doc.code(run.command)
    if run.reproduce:
        doc.p("The same grid from the configuration saved beside the results (cells already stored there are "
              "not computed again; use a fresh `--out` to recompute):")
        doc.code(run.reproduce)
    settings = [[k, json.dumps(v)] for k, v in c.grid.settings.items()]
    if settings:
        doc.p("Settings of the grid beyond the plants, signals, methods, controllers, conditions and seeds above:")
        doc.table(["setting", "value"], settings)
    _code_versions(doc, c)
    versions = run.versions or library_versions()
    doc.table(["library", "version"], [[k, v or "not installed"] for k, v in versions.items()],
              note="Library versions of the last run on this store.")
    machine = run.machine or machine_info()
    doc.table(["machine", ""], [[k, str(v)] for k, v in machine.items()],
              note=None if run.machine else "(this machine: the run recorded none)")


def _code_versions(doc: Doc, c: _Context) -> None:
    """Which code produced the rows: one line per idcontrol version and code fingerprint, with its rows."""
    groups: dict[tuple, list[CellResult]] = defaultdict(list)
    for r in c.rows + c.checks:
        p = r.provenance
        groups[(p.idcontrol, p.fingerprint, p.source_hash) if p is not None else (None, None, None)].append(r)
    body = []
    for (version, fingerprint, source), rs in sorted(groups.items(), key=lambda kv: -len(kv[1])):
        if fingerprint is None:
            body.append(["not recorded", "(rows written before rows carried their code version)", "–",
                         str(len(rs))])
        else:
            libs = rs[0].provenance.libraries
            lib_text = ", ".join(f"{k} {v}" for k, v in libs.items() if v and k in ("numpy", "scipy", "osqp",
                                                                                     "casadi", "pysindy"))
            body.append([str(version), fingerprint, lib_text or "–", str(len(rs))])
    doc.p("The code that produced the rows (idcontrol version, code fingerprint: the git commit of a clean "
          "checkout, else a hash of the package's sources):" if len(body) == 1 else
          f"**The rows come from {len(body)} code versions** (a store resumed with `--reuse-stale`):")
    doc.table(["idcontrol", "code fingerprint", "libraries", "rows"], body)


def write_report(results_path, out_dir=None) -> ReportPaths:
    """Write the Markdown and HTML report (and its figures) of a benchmark's results.

    Parameters
    ----------
    results_path : path-like
        A benchmark's ``results.jsonl`` or its output directory; ``run.json`` and
        ``trajectories/`` are read from beside it when present.
    out_dir : path-like, optional
        Where to write ``report.md``, ``report.html`` and ``figures/`` (default:
        beside the results).

    Returns
    -------
    ReportPaths

    Raises
    ------
    FileNotFoundError
        No store at ``results_path``.
    DataError
        The store has no rows; :class:`~idcontrol.results.ResultsError` when a row
        does not follow the schema.
    """
    p = Path(results_path)
    base = p if p.is_dir() else p.parent
    out = Path(out_dir) if out_dir is not None else base
    c = _context(results_path, out / FIGURE_DIR)
    out.mkdir(parents=True, exist_ok=True)
    doc = Doc()
    figures: dict[str, Path] = {}
    _title(doc, c)
    _headlines(doc, c)
    _reading_guide(doc, c)
    _key_figures(doc, c, figures)
    _leaderboards(doc, c, figures)
    _figures(doc, c, figures)
    _failures(doc, c)
    _reproduce(doc, c)
    md_path = atomic_write_text(out / REPORT_MD, to_markdown(doc, out))
    html_path = atomic_write_text(out / REPORT_HTML, to_html(doc, c.grid.name or "idcontrol benchmark"))
    return ReportPaths(markdown=md_path, html=html_path, figures=figures, n_rows=len(c.rows) + len(c.checks))
