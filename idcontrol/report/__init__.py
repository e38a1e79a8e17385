"""The report of a benchmark: Markdown, a self-contained HTML page, and PNG figures.

Everything comes from the stored results (``results.jsonl``, ``run.json`` and the
trajectories beside them, read as :class:`~idcontrol.results.CellResult` and
:class:`~idcontrol.benchmark.record.RunRecord`); nothing is run again.  :func:`write_report` writes

* ``report.md`` -- tables in GitHub Markdown, figures linked from ``figures/``;
* ``report.html`` -- the same content with the figures embedded (base64 PNG), one
  file to send around;
* ``figures/*.png`` -- cost-ratio heat maps, data-efficiency curves, controllers built
  directly from data against identified models (when the grid has such controllers),
  open-loop fit against closed-loop cost, excitation signal against cost, solve-time
  distributions, the closed-loop trajectories of the best and the worst cell, and, for
  a task with an upright rule (the swing-up), a filmstrip of the cart and the pole: the
  best successful identified model, its oracle and a model that failed.

The page opens with the headline table (:func:`~idcontrol.report.tables.headline_table`:
per task and condition the best identified model, its ratio and spread, whether it is
told apart from the second, bounds kept, fallback steps, the rulers), the sentences of
the headlines folded below it.

The package: :mod:`.document` (the sections, put together by :func:`write_report`),
:mod:`.tables` (leaderboards and number formats), :mod:`.figures`, :mod:`.html` (the
document, written as Markdown and HTML).

Conventions of the tables: the cost ratio is ``cost / oracle cost`` of a cell (the
oracle is the same controller kind on the true model, same closed-loop conditions:
the model regret); the absolute ratio divides by the best controller on the true model
for the task.  A cell whose plant terminated early (fallen pole) or that failed counts
as infinite (∞), so a method that breaks is never cheap.  The spread is the
interquartile range over the cells of a row (seeds).  Sections are per task preset.
Headlines rank only rows whose every cell kept every bound and did not terminate
(:mod:`.tables`), never call a ratio below 1 best, and say whether the best two
identified models differ by more than their spread.  The report also states, per task
and controller kind, how much doubling the oracle's horizon changes its cost (when the
grid ran the horizon checks) and which code versions produced its rows.
"""

from __future__ import annotations

from .document import ReportPaths, write_report
from .tables import LeaderboardRow, fit_score, leaderboard

__all__ = ["ReportPaths", "write_report", "leaderboard", "LeaderboardRow", "fit_score"]
