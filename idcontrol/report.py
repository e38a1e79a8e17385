"""The report of a benchmark: Markdown, a self-contained HTML page, and PNG figures.

Everything comes from the stored results (``results.jsonl``, ``run.json`` and the
trajectories beside them); nothing is run again.  :func:`write_report` writes

* ``report.md`` -- tables in GitHub Markdown, figures linked from ``figures/``;
* ``report.html`` -- the same content with the figures embedded (base64 PNG), one
  file to send around;
* ``figures/*.png`` -- cost-ratio heat maps, data-efficiency curves, open-loop fit
  against closed-loop cost, excitation signal against cost, solve-time
  distributions, and the closed-loop trajectories of the best and the worst cell.

Conventions of the tables: the cost ratio is ``cost / oracle cost`` of a cell (the
oracle is the same controller kind on the true model, same closed-loop conditions);
a cell whose plant terminated early (fallen pole) or that failed counts as infinite
(∞), so a method that breaks is never cheap.  The spread is the interquartile range
over the cells of a row (seeds).
"""

from __future__ import annotations

import base64
import dataclasses
import html
import json
import re
import math
import time
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["ReportPaths", "write_report", "leaderboard", "LeaderboardRow", "fit_score"]

REPORT_MD = "report.md"
REPORT_HTML = "report.html"
FIGURE_DIR = "figures"

#: the largest ratio the figures draw; an infinite or larger ratio is drawn at this value (marked)
_RATIO_CAP = 100.0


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


# --- numbers from rows -----------------------------------------------------------------------------

def _ratio(row: dict) -> float:
    """A cell's cost ratio for ranking: inf when it failed or its plant terminated, NaN when unknown."""
    if row.get("status") != "ok":
        return math.inf
    r = row.get("cost_ratio")
    if r is None:
        return math.nan
    return float(r)


def fit_score(row: dict) -> tuple[float, str]:
    """The open-loop fit of a cell's model as one number (lower is better) and its name.

    The k-step NRMSE (mean over states) at the horizon closest to 25 steps: what an
    MPC relies on.  A free-run score is no use on an unstable plant (every model
    diverges), hence not the default.  NaN when the row has no scores.
    """
    scores = row.get("scores") or {}
    k_step = scores.get("k_step_nrmse") or {}
    if k_step:
        ks = sorted(int(k) for k in k_step)
        k = min(ks, key=lambda v: abs(v - 25))
        vals = [v for v in k_step[str(k)].values() if v is not None]
        if vals:
            return float(np.mean(vals)), f"{k}-step NRMSE (mean over states)"
    fr = scores.get("free_run_nrmse_per_state") or {}
    vals = [v for v in fr.values() if v is not None]
    if vals:
        return float(np.mean(vals)), "free-run NRMSE (mean over states)"
    return math.nan, "open-loop NRMSE"


def _median(values) -> float:
    v = np.asarray([x for x in values if x is not None and not (isinstance(x, float) and math.isnan(x))], float)
    return float(np.median(v)) if v.size else math.nan


def _quartiles(values: np.ndarray) -> tuple[float, float, float]:
    """25th, 50th, 75th percentiles of values that may contain inf (interpolating with inf gives NaN)."""
    big = 1e300
    q = np.percentile(np.where(np.isinf(values), big, values), [25, 50, 75])
    return tuple(math.inf if v >= big / 2 else float(v) for v in q)


def _row_stats(identifier: str, controller: str, rows: list[dict], signal: str | None = None) -> LeaderboardRow:
    ratios = np.array([_ratio(r) for r in rows], float)
    known = ratios[~np.isnan(ratios)]
    p25, med, p75 = _quartiles(known) if known.size else (math.nan,) * 3
    ran = [r for r in rows if r.get("status") == "ok"]
    success = [bool((r.get("metrics") or {}).get("success")) for r in rows]
    return LeaderboardRow(
        identifier=identifier, controller=controller, n=len(rows), median_ratio=med, ratio_p25=p25, ratio_p75=p75,
        success_rate=float(np.mean(success)) if rows else math.nan,
        violations=float(np.mean([r["metrics"]["n_violations"] for r in ran])) if ran else math.nan,
        solve_p50_ms=1e3 * _median([(r.get("solve_time") or {}).get("p50") for r in ran]),
        solve_p95_ms=1e3 * _median([(r.get("solve_time") or {}).get("p95") for r in ran]),
        fit_ms=1e3 * _median([r.get("fit_time") for r in ran]),
        n_failed=sum(1 for r in rows if r.get("status") != "ok"), signal=signal)


def _sort_key(row: LeaderboardRow):
    med = row.median_ratio if not math.isnan(row.median_ratio) else math.inf
    p75 = row.ratio_p75 if not math.isnan(row.ratio_p75) else math.inf
    return (med, p75, -row.success_rate, row.identifier, row.controller)


def leaderboard(rows: list[dict], plant: str, condition: str | None = None, *,
                oracles: list[dict] | None = None, by_signal: bool = False,
                signal: str | None = None) -> list[LeaderboardRow]:
    """Leaderboard of one plant: a row per identification method x controller, best first.

    Parameters
    ----------
    rows : list of dict
        Result rows (``load_results``); only the plant's cells (and condition) are used.
    plant : str
    condition : str, optional
        Only this condition (default: all conditions pooled).
    oracles : list of dict, optional
        Oracle rows to add as ``identifier = "true"`` rows (ratio 1 by definition).
    by_signal : bool
        A row per identification method x controller x excitation signal.
    signal : str, optional
        Only cells whose training data used this signal.
    """
    groups: dict[tuple, list[dict]] = defaultdict(list)
    for r in rows:
        if r.get("role") != "cell" or r.get("plant") != plant:
            continue
        if (condition is not None and r.get("condition") != condition) or (
                signal is not None and r.get("signal") != signal):
            continue
        groups[(r["identifier"], r["controller"], r["signal"] if by_signal else None)].append(r)
    out = [_row_stats(i, c, g, s) for (i, c, s), g in groups.items()]
    if oracles:
        og: dict[str, list[dict]] = defaultdict(list)
        for r in oracles:
            if r.get("plant") == plant:
                og[r["controller"]].append(r)
        out += [_row_stats("true", c, g) for c, g in og.items()]
    return sorted(out, key=_sort_key)


# --- formatting ------------------------------------------------------------------------------------

def _fmt_ratio(v: float) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    if math.isinf(v):
        return "∞"
    return f"{v:.4f}" if v < 10 else f"{v:.3g}"


def _fmt(v: float) -> str:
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


def _leaderboard_table(board: list[LeaderboardRow], with_signal: bool = False) -> tuple[list[str], list[list[str]]]:
    head = ["identifier", "controller"] + (["signal"] if with_signal else []) + [
        "cells", "median cost ratio", "IQR over seeds", "success", "violations [steps]", "solve p50 [ms]",
        "solve p95 [ms]", "fit [ms]"]
    body = []
    for r in board:
        spread = "–" if math.isnan(r.ratio_p25) else f"{_fmt_ratio(r.ratio_p25)} – {_fmt_ratio(r.ratio_p75)}"
        ident = "true (oracle)" if r.identifier == "true" else r.identifier
        fails = f" ({r.n_failed} failed)" if r.n_failed else ""
        body.append([ident, r.controller] + ([r.signal or "–"] if with_signal else []) + [
            f"{r.n}", _fmt_ratio(r.median_ratio), spread, f"{100 * r.success_rate:.0f} %{fails}", _fmt(r.violations),
            _fmt(r.solve_p50_ms), _fmt(r.solve_p95_ms), _fmt(r.fit_ms)])
    return head, body


# --- document model: one list of blocks, written as Markdown and as HTML ---------------------------

@dataclass
class _Doc:
    blocks: list = dataclasses.field(default_factory=list)

    def h(self, level: int, text: str):
        self.blocks.append(("h", level, text))

    def p(self, text: str):
        self.blocks.append(("p", text))

    def table(self, head, body, note: str | None = None):
        self.blocks.append(("table", head, body, note))

    def figure(self, name: str, path: Path, caption: str):
        self.blocks.append(("figure", name, path, caption))

    def code(self, text: str):
        self.blocks.append(("code", text))

    def bullets(self, items):
        self.blocks.append(("ul", list(items)))

    def fold(self, summary: str):
        """Start a foldable section (shown unfolded), ended by :meth:`end_fold`."""
        self.blocks.append(("fold", summary))

    def end_fold(self):
        self.blocks.append(("end_fold",))


#: table columns that hold text (left-aligned); the others hold numbers (right-aligned)
_TEXT_COLUMNS = {"identifier", "controller", "signal", "plant", "condition", "seeds", "reason", "skipped: why",
                 "library", "version", "machine", "", "setting", "value", "where"}


def _md_escape(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _to_markdown(doc: _Doc, out_dir: Path) -> str:
    lines: list[str] = []
    for b in doc.blocks:
        kind = b[0]
        if kind == "h":
            lines += ["#" * b[1] + " " + b[2], ""]
        elif kind == "p":
            lines += [b[1], ""]
        elif kind == "table":
            head, body, note = b[1], b[2], b[3]
            lines.append("| " + " | ".join(_md_escape(h) for h in head) + " |")
            lines.append("|" + "|".join("---" if h in _TEXT_COLUMNS else "--:" for h in head) + "|")
            lines += ["| " + " | ".join(_md_escape(c) for c in row) + " |" for row in body]
            lines.append("")
            if note:
                lines += [f"*{note}*", ""]
        elif kind == "figure":
            rel = b[2].relative_to(out_dir) if b[2].is_relative_to(out_dir) else b[2]
            lines += [f"![{b[1]}]({rel.as_posix()})", "", f"*{b[3]}*", ""]
        elif kind == "code":
            lines += ["```", b[1], "```", ""]
        elif kind == "ul":
            lines += [f"- {item}" for item in b[1]] + [""]
        elif kind == "fold":
            lines += [f"<details open><summary>{html.escape(b[1])}</summary>", ""]
        elif kind == "end_fold":
            lines += ["</details>", ""]
    return "\n".join(lines)


_CSS = """
body { font-family: -apple-system, 'Segoe UI', Helvetica, Arial, sans-serif; max-width: 1180px; margin: 2em auto;
       padding: 0 1em; color: #1d1d1f; line-height: 1.45; }
h1 { border-bottom: 2px solid #ddd; padding-bottom: .3em; }
h2 { border-bottom: 1px solid #eee; padding-bottom: .2em; margin-top: 2em; }
table { border-collapse: collapse; margin: .6em 0 1.2em; font-size: 13px; }
th, td { border: 1px solid #d0d7de; padding: 3px 8px; }
th { background: #f3f5f7; text-align: left; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
tr:nth-child(even) td { background: #fafbfc; }
figure { margin: 1em 0 2em; }
figure img { max-width: 100%; border: 1px solid #eee; }
figcaption { font-size: 13px; color: #555; margin-top: .3em; }
pre { background: #f6f8fa; padding: .7em; overflow-x: auto; font-size: 13px; }
p.note { font-size: 13px; color: #555; margin-top: -.6em; }
details { margin: .4em 0 1em; }
summary { cursor: pointer; font-weight: 600; font-size: 15px; margin: .6em 0; }
"""


_TD_NUM = '<td class="num">'


def _to_html(doc: _Doc, title: str) -> str:
    parts = ["<!DOCTYPE html>", "<html lang=\"en\"><head><meta charset=\"utf-8\">",
             f"<title>{html.escape(title)}</title>", f"<style>{_CSS}</style></head><body>"]
    for b in doc.blocks:
        kind = b[0]
        if kind == "h":
            parts.append(f"<h{b[1]}>{html.escape(b[2])}</h{b[1]}>")
        elif kind == "p":
            parts.append(f"<p>{_inline_html(b[1])}</p>")
        elif kind == "table":
            head, body, note = b[1], b[2], b[3]
            parts.append("<table><thead><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in head)
                         + "</tr></thead><tbody>")
            for row in body:
                cells = "".join(("<td>" if h in _TEXT_COLUMNS else _TD_NUM) + html.escape(str(c)) + "</td>"
                                for h, c in zip(head, row))
                parts.append(f"<tr>{cells}</tr>")
            parts.append("</tbody></table>")
            if note:
                parts.append(f"<p class=\"note\">{_inline_html(note)}</p>")
        elif kind == "figure":
            data = base64.b64encode(Path(b[2]).read_bytes()).decode("ascii")
            parts.append(f"<figure><img alt=\"{html.escape(b[1])}\" src=\"data:image/png;base64,{data}\">"
                         f"<figcaption>{_inline_html(b[3])}</figcaption></figure>")
        elif kind == "code":
            parts.append(f"<pre><code>{html.escape(b[1])}</code></pre>")
        elif kind == "ul":
            parts.append("<ul>" + "".join(f"<li>{_inline_html(i)}</li>" for i in b[1]) + "</ul>")
        elif kind == "fold":
            parts.append(f"<details open><summary>{html.escape(b[1])}</summary>")
        elif kind == "end_fold":
            parts.append("</details>")
    parts.append("</body></html>")
    return "\n".join(parts)


def _inline_html(text: str) -> str:
    """Escape, then the two bits of Markdown the report uses: `code` and **bold**."""
    t = html.escape(str(text))
    t = re.sub(r"`([^`]+)`", r"<code>\1</code>", t)
    t = re.sub(r"\*\*([^*]+)\*\*", r"<b>\1</b>", t)
    return t


# --- figures ---------------------------------------------------------------------------------------

def _plt():
    from .plotting import _plt as plotting_plt
    return plotting_plt()


def _save(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp.png")
    fig.savefig(tmp, dpi=110)
    tmp.replace(path)
    _plt().close(fig)
    return path


def _capped(v: float) -> float:
    return _RATIO_CAP if (math.isinf(v) or v > _RATIO_CAP) else v


def _identifier_colors(identifiers):
    plt = _plt()
    cmap = plt.get_cmap("tab10")
    return {ident: cmap(i % 10) for i, ident in enumerate(identifiers)}


#: controllers that plan over a horizon (for the "MPC within 2 % of the oracle" headline)
_MPC_KINDS = ("mpc", "nmpc", "koopman_mpc")

_MARKERS = {"lqr": "o", "mpc": "s", "nmpc": "D", "koopman_mpc": "^"}


from matplotlib.ticker import FuncFormatter  # noqa: E402  (matplotlib is a dependency; pyplot stays lazy)


def _ratio_ticks(vmin: float, vmax: float) -> list[float]:
    ticks = [0.9, 0.95, 0.98, 1.0, 1.01, 1.02, 1.05, 1.1, 1.2, 1.5, 2, 3, 5, 10, 20, 50, 100]
    span = math.log(vmax / vmin)
    kept: list[float] = []
    for t in (t for t in ticks if vmin <= t <= vmax):
        # keep ticks at least 9 % of the (log) bar apart so their labels do not collide
        if not kept or math.log(t / kept[-1]) >= 0.09 * span:
            kept.append(t)
    return kept


def _fig_heatmap(cells: list[dict], plant: str, conditions: list[str], identifiers, controllers,
                 skipped: set, path: Path) -> Path:
    from matplotlib.colors import LogNorm
    from matplotlib.ticker import FixedLocator, NullLocator
    plt = _plt()
    n = len(conditions)
    # at most two panels side by side, so that the numbers stay legible on a page
    ncols = min(n, 2)
    nrows = math.ceil(n / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(1.8 + (0.95 * len(controllers) + 0.6) * ncols,
                                                    (0.5 * len(identifiers) + 1.6) * nrows + 0.6),
                             squeeze=False, sharey=True, layout="constrained")
    for ax in axes.ravel()[n:]:
        ax.set_visible(False)
    finite = [v for r in cells if r["plant"] == plant for v in [_ratio(r)] if np.isfinite(v) and v > 0]
    vmin = min([1.0] + finite)
    vmax = max(1.05, min(_RATIO_CAP, max(finite, default=1.05)))
    norm = LogNorm(vmin=vmin * 0.999, vmax=vmax)
    cmap = plt.get_cmap("RdYlGn_r").with_extremes(bad="#e0e0e0")
    im = None
    for ax, cond in zip(axes.ravel(), conditions):
        M = np.full((len(identifiers), len(controllers)), np.nan)
        text = [["" for _ in controllers] for _ in identifiers]
        for i, ident in enumerate(identifiers):
            for j, ctrl in enumerate(controllers):
                g = [r for r in cells if r["plant"] == plant and r["condition"] == cond and r["identifier"] == ident
                     and r["controller"] == ctrl]
                if (plant, ident, ctrl) in skipped or not g:
                    text[i][j] = "n/a"
                    continue
                med = _row_stats(ident, ctrl, g).median_ratio
                text[i][j] = _fmt_ratio(med) if not math.isnan(med) else "no ratio"
                if not math.isnan(med):
                    M[i, j] = min(_capped(med), vmax)
        im = ax.imshow(np.ma.masked_invalid(M), cmap=cmap, norm=norm, aspect="auto")
        for i in range(len(identifiers)):
            for j in range(len(controllers)):
                v = M[i, j]
                dark = np.isfinite(v) and (norm(v) > 0.8 or norm(v) < 0.15)
                ax.text(j, i, text[i][j], ha="center", va="center", fontsize=8.5,
                        color="white" if dark else "black")
        ax.set_xticks(range(len(controllers)), controllers, rotation=30, ha="right")
        ax.set_yticks(range(len(identifiers)), identifiers)
        ax.set_title(f"condition: {cond}", fontsize=10)
        ax.set_xlabel("controller")
    for row in axes:
        row[0].set_ylabel("identification method")
    cb = fig.colorbar(im, ax=axes.ravel().tolist(), shrink=0.9, pad=0.02)
    ticks = _ratio_ticks(vmin * 0.999, vmax)
    cb.ax.yaxis.set_major_locator(FixedLocator(ticks))
    cb.ax.yaxis.set_minor_locator(NullLocator())
    cb.ax.set_yticklabels([f"{t:g}" for t in ticks])
    cb.set_label("median cost ratio to oracle")
    fig.suptitle(f"{plant}: median cost ratio over seeds (1 = as good as the true model; ∞ = fell or failed; "
                 f"colours saturate at {vmax:.3g})", fontsize=10)
    return _save(fig, path)


def _n_axis(ax, ns) -> None:
    """A log axis of training lengths with a labelled tick at each length used."""
    from matplotlib.ticker import FixedLocator, NullFormatter, NullLocator
    ns = sorted(set(int(n) for n in ns))
    ax.set_xscale("log")
    if ns:
        ax.xaxis.set_major_locator(FixedLocator(ns))
        ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{x:g}"))
        ax.xaxis.set_minor_locator(NullLocator())
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xlim(ns[0] / 1.3, ns[-1] * 1.3)


def _clean(r: dict) -> bool:
    return not r.get("mismatch") and float(r.get("noise") or 0) == 0.0


#: excess costs at or above this (%, or infinite: fell / failed) are drawn at it
_EXCESS_CAP = 1e4


def _excess(ratio: float) -> float:
    """Excess cost over the oracle in %, ``100 (ratio - 1)``, capped at :data:`_EXCESS_CAP` (inf included)."""
    return _EXCESS_CAP if not math.isfinite(ratio) else min(_EXCESS_CAP, 100.0 * (ratio - 1.0))


def _excess_axis(ax, values) -> None:
    """An excess-cost axis [%]: linear within ±0.1 %, logarithmic beyond, so that 0.01 % and 1000 % both read.

    0 % (ratio 1, the oracle) is dashed; the cap (fell or failed) is labelled ∞.
    """
    from matplotlib.ticker import FixedLocator, NullLocator
    v = np.asarray([x for x in values if np.isfinite(x)], float)
    lo, hi = (min(float(v.min()), 0.0), max(float(v.max()), 0.0)) if v.size else (0.0, 0.0)
    ax.set_yscale("symlog", linthresh=0.1, linscale=0.6)
    y0 = -0.06 if lo > -0.06 else lo * 1.6
    y1 = 0.15 if hi < 0.15 else (hi * 1.6 if hi < _EXCESS_CAP else _EXCESS_CAP * 1.8)
    ax.set_ylim(y0, y1)
    ticks = [t for t in (-1000, -100, -10, -1, -0.1, 0, 0.1, 1, 10, 100, 1000, _EXCESS_CAP) if y0 <= t <= y1]
    ax.yaxis.set_major_locator(FixedLocator(ticks))
    ax.yaxis.set_minor_locator(NullLocator())
    capped = hi >= _EXCESS_CAP
    ax.yaxis.set_major_formatter(FuncFormatter(
        lambda t, _: "∞" if capped and t >= _EXCESS_CAP else ("0" if t == 0 else f"{t:g} %")))
    ax.axhline(0.0, color="k", ls="--", lw=0.9)


_EXCESS_LABEL = "excess cost over oracle\n100 (cost ratio − 1) [%]"


def _fig_data_efficiency(cells: list[dict], plants, controllers, identifiers, path: Path) -> Path:
    plt = _plt()
    colors = _identifier_colors(identifiers)
    ctrls = [c for c in controllers if any(r["controller"] == c for r in cells)]
    fig, axes = plt.subplots(len(plants), len(ctrls), figsize=(3.5 * len(ctrls) + 0.8, 3.0 * len(plants) + 1.0),
                             squeeze=False, layout="constrained")
    all_ns = sorted({int(r["n_train"]) for r in cells})
    for pi, plant in enumerate(plants):
        for ci, ctrl in enumerate(ctrls):
            ax = axes[pi][ci]
            shown = []
            for ii, ident in enumerate(identifiers):
                by_n: dict[int, list[float]] = defaultdict(list)
                for r in cells:
                    if (r["plant"] == plant and r["controller"] == ctrl and r["identifier"] == ident and _clean(r)
                            and float(r.get("train_noise") or 0) == 0.0):
                        v = _ratio(r)
                        if not math.isnan(v):
                            by_n[int(r["n_train"])].append(_excess(v))
                if not by_n:
                    continue
                ns = sorted(by_n)
                # methods side by side around each length, so that equal curves stay visible
                xs = [n * 1.05 ** (ii - (len(identifiers) - 1) / 2) for n in ns]
                med = [float(np.median(by_n[n])) for n in ns]
                lo = [float(np.percentile(by_n[n], 25)) for n in ns]
                hi = [float(np.percentile(by_n[n], 75)) for n in ns]
                ax.plot(xs, med, "-o", color=colors[ident], label=ident, lw=1.4, ms=4)
                ax.fill_between(xs, lo, hi, color=colors[ident], alpha=0.15, lw=0)
                ax.vlines(xs, lo, hi, color=colors[ident], lw=1.0, alpha=0.7)
                shown += lo + hi + med
            _n_axis(ax, all_ns)
            _excess_axis(ax, shown)
            ax.grid(alpha=0.3)
            ax.set_title(f"{plant} · {ctrl}", fontsize=10)
            if not shown:
                ax.text(0.5, 0.5, "no cost ratio\n(no cells, or the oracle fell)", transform=ax.transAxes,
                        ha="center", va="center", color="grey")
            if pi == len(plants) - 1:
                ax.set_xlabel("training samples n_train")
            if ci == 0:
                ax.set_ylabel(_EXCESS_LABEL)
    handles, labels = [], []
    for ax in axes.ravel():
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    note = "" if len(all_ns) > 1 else " — this grid has a single training length"
    fig.suptitle(f"data efficiency: median and interquartile range over seeds (noise-free data; ∞: fell or failed)"
                 f"{note}", fontsize=10)
    if handles:
        fig.legend(handles, labels, loc="outside lower center", ncol=len(labels), fontsize=9)
    return _save(fig, path)


def _spearman(x, y) -> float:
    x, y = np.asarray(x, float), np.asarray(y, float)
    if x.size < 3 or np.all(x == x[0]) or np.all(y == y[0]):
        return math.nan

    def ranks(a):
        order = np.argsort(a, kind="mergesort")
        r = np.empty(len(a))
        r[order] = np.arange(len(a))
        # average ranks of ties
        for v in np.unique(a):
            idx = np.flatnonzero(a == v)
            if idx.size > 1:
                r[idx] = r[idx].mean()
        return r

    return float(np.corrcoef(ranks(x), ranks(y))[0, 1])


def _fig_fit_vs_cost(cells: list[dict], plants, identifiers, controllers, path: Path) -> tuple[Path, dict]:
    plt = _plt()
    colors = _identifier_colors(identifiers)
    fig, axes = plt.subplots(1, len(plants), figsize=(5.6 * len(plants), 4.8), squeeze=False, layout="constrained")
    rhos = {}
    score_name = "open-loop NRMSE"
    any_capped = False
    for ax, plant in zip(axes[0], plants):
        xs, ys = [], []
        for ident in identifiers:
            for ctrl in controllers:
                pts = []
                for r in cells:
                    if r["plant"] != plant or r["identifier"] != ident or r["controller"] != ctrl:
                        continue
                    s, name = fit_score(r)
                    v = _ratio(r)
                    if math.isnan(s) or math.isnan(v) or s <= 0:
                        continue
                    score_name = name
                    pts.append((s, v))
                if not pts:
                    continue
                p = np.array(pts)
                e = np.array([_excess(v) for v in p[:, 1]])
                fin = e < _EXCESS_CAP
                # hollow markers: cells of different controllers on the same model overlap
                ax.scatter(p[fin, 0], e[fin], s=26, facecolors="none", edgecolors=[colors[ident]],
                           marker=_MARKERS.get(ctrl, "o"), linewidths=1.1, alpha=0.85)
                if np.any(~fin):
                    any_capped = True
                    ax.scatter(p[~fin, 0], e[~fin], s=30, color=colors[ident], marker="x", alpha=0.9)
                xs += list(p[:, 0])
                ys += list(p[:, 1])
        rho = _spearman(xs, ys)
        rhos[plant] = rho
        ax.set_xscale("log")
        _excess_axis(ax, [_excess(y) for y in ys])
        ax.grid(alpha=0.3, which="both")
        ax.set_xlabel(f"open-loop fit on validation data:\n{score_name}, lower is better")
        ax.set_ylabel("closed loop: " + _EXCESS_LABEL)
        ax.set_title(f"{plant}: Spearman ρ = {_fmt(rho)} over {len(xs)} cells", fontsize=10)
    from matplotlib.lines import Line2D
    handles = [Line2D([], [], color=colors[i], marker="o", ls="", label=i) for i in identifiers]
    handles += [Line2D([], [], color="grey", marker=_MARKERS.get(c, "o"), ls="", mfc="none", label=c)
                for c in controllers]
    if any_capped:
        handles.append(Line2D([], [], color="grey", marker="x", ls="", label="fell or failed (∞)"))
    fig.legend(handles=handles, loc="outside lower center", ncol=min(len(handles), 10), fontsize=8.5)
    fig.suptitle("does a better open-loop fit give a better closed loop? (one point per cell)", fontsize=10)
    return _save(fig, path), rhos


def _fig_signal_vs_cost(cells: list[dict], plants, signals, identifiers, path: Path) -> Path:
    plt = _plt()
    colors = _identifier_colors(identifiers)
    per_plant = max(4.5, 0.45 * len(signals) * len(identifiers) + 1.5)
    fig, axes = plt.subplots(1, len(plants), figsize=(per_plant * len(plants), 4.4), squeeze=False,
                             layout="constrained")
    width = 0.8 / max(1, len(identifiers))
    for ax, plant in zip(axes[0], plants):
        shown = []
        for si, sig in enumerate(signals):
            for ii, ident in enumerate(identifiers):
                vals = [_excess(v) for r in cells if r["plant"] == plant and r["signal"] == sig
                        and r["identifier"] == ident and _clean(r) and float(r.get("train_noise") or 0) == 0
                        for v in [_ratio(r)] if not math.isnan(v)]
                if not vals:
                    continue
                shown += vals
                x = si - 0.4 + width * (ii + 0.5)
                bp = ax.boxplot([vals], positions=[x], widths=width * 0.85, patch_artist=True, showfliers=True,
                                flierprops={"markersize": 3, "markeredgecolor": colors[ident]},
                                medianprops={"color": "black"})
                for patch in bp["boxes"]:
                    patch.set_facecolor(colors[ident])
                    patch.set_alpha(0.6)
        _excess_axis(ax, shown)
        ax.set_xticks(range(len(signals)), signals)
        ax.set_xlim(-0.6, len(signals) - 0.4)
        ax.grid(alpha=0.3, which="both", axis="y")
        ax.set_xlabel("excitation signal of the training data")
        ax.set_ylabel(_EXCESS_LABEL)
        ax.set_title(f"{plant}", fontsize=10)
    from matplotlib.patches import Patch
    fig.legend(handles=[Patch(color=colors[i], alpha=0.6, label=i) for i in identifiers], loc="outside lower center",
               ncol=len(identifiers), fontsize=9)
    fig.suptitle("excitation signal of the training data against closed-loop cost (all controllers; ∞: fell or "
                 "failed)", fontsize=10)
    return _save(fig, path)


def _solve_samples(row: dict, base: Path) -> np.ndarray:
    traj = row.get("trajectory")
    if traj and (base / traj).exists():
        try:
            with np.load(base / traj) as f:
                return np.asarray(f["solve_times"], float)
        except (OSError, KeyError, ValueError):
            pass
    st = row.get("solve_time") or {}
    return np.array([st[k] for k in ("p05", "p25", "p50", "p75", "p95") if k in st], float)


def _fig_solve_times(rows: list[dict], plants, controllers, identifiers, base: Path, path: Path) -> Path:
    plt = _plt()
    groups_per_plant = []
    for plant in plants:
        groups: dict[tuple[str, str], list[np.ndarray]] = defaultdict(list)
        dt = None
        for r in rows:
            if r["plant"] != plant or r.get("status") != "ok":
                continue
            groups[(r["controller"], r["identifier"])].append(_solve_samples(r, base))
            dt = dt or (r.get("solve_time") or {}).get("dt")
        rank = {c: i for i, c in enumerate(controllers)} | {"true": -1}
        irank = {c: i for i, c in enumerate(identifiers)} | {"true": -1}
        order = sorted(groups, key=lambda k: (rank.get(k[0], 99), irank.get(k[1], 99), k))
        groups_per_plant.append((plant, {k: groups[k] for k in order}, dt))
    n_max = max((len(g) for _, g, _ in groups_per_plant), default=1)
    fig, axes = plt.subplots(len(plants), 1, figsize=(max(7.0, 0.62 * n_max + 2), 3.4 * len(plants)), squeeze=False,
                             layout="constrained")
    ctrl_colors = {c: plt.get_cmap("Set2")(i) for i, c in enumerate(sorted({k[0] for _, g, _ in groups_per_plant
                                                                            for k in g}))}
    for ax, (plant, groups, dt) in zip(axes[:, 0], groups_per_plant):
        data = [1e3 * np.maximum(np.concatenate(v), 1e-7) for v in groups.values()]
        if data:
            bp = ax.boxplot(data, positions=range(len(data)), widths=0.6, patch_artist=True, whis=(5, 95),
                            showfliers=False, medianprops={"color": "black"})
            for patch, (ctrl, _) in zip(bp["boxes"], groups):
                patch.set_facecolor(ctrl_colors[ctrl])
        ax.set_xticks(range(len(groups)), [f"{c.replace('_', ' ')}\n{i}" for c, i in groups], fontsize=7.5,
                      rotation=35, ha="right", rotation_mode="anchor")
        if dt:
            ax.axhline(1e3 * dt, color="red", ls="--", lw=1, label=f"sampling period dt = {1e3 * dt:.1f} ms")
            ax.legend(fontsize=8, loc="upper left")
        ax.set_yscale("log")
        ax.grid(alpha=0.3, which="both", axis="y")
        ax.set_ylabel("act() wall time [ms]")
        ax.set_title(f"{plant}: wall time per control step", fontsize=10)
    axes[-1, 0].set_xlabel("controller / identification method ('true': the oracles)")
    fig.suptitle("time per control step: boxes quartiles, whiskers 5–95 %, over all steps of all cells", fontsize=10)
    return _save(fig, path)


@dataclass(frozen=True)
class _StoredRun:
    """A trajectory from the store, shaped like a ClosedLoopResult for ``plotting.plot_closed_loop``."""

    x: np.ndarray
    u: np.ndarray
    dt: float
    x_ref: np.ndarray
    terminated: bool
    x_min: Any = None
    x_max: Any = None
    u_min: Any = None
    u_max: Any = None
    state_names: tuple = ()
    input_names: tuple = ()

    @property
    def t(self) -> np.ndarray:
        return np.arange(self.x.shape[0]) * self.dt


def _load_run(row: dict, base: Path) -> _StoredRun | None:
    traj = row.get("trajectory")
    if not traj or not (base / traj).exists():
        return None
    with np.load(base / traj) as f:
        get = lambda k: f[k] if k in f.files else None  # noqa: E731
        return _StoredRun(x=f["x"], u=f["u"], dt=float(f["dt"]), x_ref=f["x_ref"],
                          terminated=bool(row.get("terminated")),
                          x_min=get("x_min"), x_max=get("x_max"), u_min=get("u_min"), u_max=get("u_max"),
                          state_names=tuple(str(s) for s in f["state_names"]),
                          input_names=tuple(str(s) for s in f["input_names"]))


def _describe(r: dict) -> str:
    return (f"{r['identifier']} + {r['controller']}, {r['condition']}, signal {r['signal']}, n_train {r['n_train']}, "
            f"seed {r['seed']}")


def _fig_best_worst(cells: list[dict], oracles_by_key: dict, plant: str, base: Path, path: Path):
    """Best cell (left) and worst cell (right) of a plant, each against its oracle, one row per signal."""
    from .plotting import _bounds, label
    plt = _plt()
    cand = [r for r in cells if r["plant"] == plant and r.get("status") == "ok" and r.get("trajectory")
            and not math.isnan(_ratio(r)) and (base / r["trajectory"]).exists()]
    if not cand:
        return None, None, None
    # the best cell must have done the task: no termination and no bound violated (on the cart, hitting the
    # wall stops the cart for free and can look cheaper than braking)
    clean = [r for r in cand if (r.get("metrics") or {}).get("success") and not r["metrics"].get("n_violations")]
    best = min(clean or cand, key=lambda r: (_ratio(r), r["key"]))
    worst = max(cand, key=lambda r: (_ratio(r), r["key"]))
    runs = []
    for r in (best, worst):
        ora = oracles_by_key.get(r.get("oracle_key"))
        runs.append((r, _load_run(r, base), _load_run(ora, base) if ora and ora.get("trajectory") else None))
    first = runs[0][1]
    names = first.state_names + first.input_names
    n_x, n_rows = first.x.shape[1], len(first.state_names) + len(first.input_names)
    fig, axes = plt.subplots(n_rows, 2, figsize=(12, 1.65 * n_rows + 1.2), sharex="col", squeeze=False,
                             layout="constrained")
    for col, (tag, (r, run, ora)) in enumerate(zip(("best", "worst"), runs)):
        curves = [(f"{r['identifier']} + {r['controller']}", run, "C0", "-")]
        if ora is not None:
            curves.append(("oracle (true model)", ora, "C1", "--"))
        for name, res, color, ls in curves:
            for i in range(n_x):
                axes[i, col].plot(res.t, res.x[:, i], color=color, ls=ls, lw=1.3, label=name)
            for j in range(res.u.shape[1]):
                axes[n_x + j, col].step(res.t[:-1], res.u[:, j], where="post", color=color, ls=ls, lw=1.1,
                                        label=name)
            if res.terminated:
                for ax in axes[:, col]:
                    ax.axvline(res.t[-1], color="red", ls=":", lw=1)
        for i in range(n_rows):
            ax = axes[i, col]
            if i < n_x:
                ax.axhline(run.x_ref[i], color="k", ls=":", lw=1, label="reference" if i == 0 else None)
                _bounds(ax, None if run.x_min is None else run.x_min[i], None if run.x_max is None else run.x_max[i])
            else:
                j = i - n_x
                _bounds(ax, None if run.u_min is None else run.u_min[j], None if run.u_max is None else run.u_max[j])
            ax.set_ylabel(label(names[i]))
            ax.grid(alpha=0.3)
        axes[-1, col].set_xlabel("time [s]")
        fell = ", terminated early (red dotted line)" if run.terminated else ""
        axes[0, col].set_title(f"{tag}: {r['identifier']} + {r['controller']}, {r['condition']}, seed {r['seed']}\n"
                               f"cost ratio {_fmt_ratio(_ratio(r))}{fell}", fontsize=10)
        axes[0, col].legend(loc="best", fontsize=8)
    fig.suptitle(f"{plant}: closed-loop trajectories of the best and the worst cell, each with its oracle "
                 f"(red lines: bounds)", fontsize=11)
    return _save(fig, path), best, worst


# --- the report ------------------------------------------------------------------------------------

def _load(results_path) -> tuple[list[dict], dict, Path]:
    from .benchmark import RESULTS_FILE, RUN_FILE, load_results
    p = Path(results_path)
    results = p / RESULTS_FILE if p.is_dir() else p
    rows = load_results(results)
    run_file = results.parent / RUN_FILE
    run = json.loads(run_file.read_text()) if run_file.exists() else {}
    return rows, run, results.parent


def _order(values, preferred) -> list:
    present = list(dict.fromkeys(values))
    return [v for v in preferred if v in present] + [v for v in present if v not in preferred]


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
    """
    rows, run, base = _load(results_path)
    if not rows:
        from .errors import DataError
        raise DataError(f"write_report: no result rows in {str(results_path)!r}")
    out = Path(out_dir) if out_dir is not None else base
    out.mkdir(parents=True, exist_ok=True)
    fig_dir = out / FIGURE_DIR
    cfg = run.get("config") or {}
    cells = [r for r in rows if r.get("role") == "cell"]
    oracles = [r for r in rows if r.get("role") == "oracle"]
    oracles_by_key = {r["key"]: r for r in oracles}
    plants = _order([r["plant"] for r in rows], cfg.get("plants", []))
    identifiers = _order([r["identifier"] for r in cells], cfg.get("identifiers", []))
    controllers = _order([r["controller"] for r in rows], cfg.get("controllers", []))
    conditions = _order([r["condition"] for r in cells], [c["name"] for c in cfg.get("conditions", [])])
    signals = _order([r["signal"] for r in cells], cfg.get("signals", []))
    skipped = {(s["plant"], s["identifier"], s["controller"]) for s in run.get("skipped", [])}
    show_true = "true" in cfg.get("identifiers", [])
    title = cfg.get("name") or "idcontrol benchmark"

    doc = _Doc()
    doc.h(1, title)
    n_fail = sum(1 for r in rows if r.get("status") != "ok")
    when = time.strftime("%Y-%m-%d %H:%M", time.localtime(run["started"])) if run.get("started") else "?"
    wall = run.get("wall_time")
    doc.p(f"{len(cells)} cells and {len(oracles)} oracle runs ({n_fail} failed) on {', '.join(plants)}; "
          f"identification methods {', '.join(identifiers)}; controllers {', '.join(controllers)}; conditions "
          f"{', '.join(conditions)}; signals {', '.join(signals)}. Started {when}"
          + (f", {wall:.0f} s wall time on {run.get('workers')} {run.get('executor')} worker(s)" if wall else "")
          + (f"; run status: **{run.get('status')}**" if run.get("status") else "") + ".")
    doc.p("The **cost ratio** of a cell is its closed-loop cost on the true plant divided by the cost of the same "
          "controller kind built on the true model (the oracle), under the same closed-loop conditions and seed: "
          "1 is as good as knowing the plant. A cell that failed or whose plant terminated early (a fallen pole) "
          "counts as ∞. Spreads are interquartile ranges over seeds.")

    # headline: best identified model per plant and condition, on the main signal
    main_signal = signals[0] if signals else None
    on_main = [r for r in cells if r["signal"] == main_signal]
    sig_note = f" (training signal {main_signal})" if len(signals) > 1 else ""
    doc.h(2, "Headlines")
    items = []
    for plant in plants:
        for cond in conditions:
            board = [b for b in leaderboard(on_main, plant, cond) if not math.isnan(b.median_ratio)]
            if not board:
                continue
            b = board[0]
            text = (f"**{plant}, {cond}**{sig_note}: best {b.identifier} + {b.controller}, median cost ratio "
                    f"{_fmt_ratio(b.median_ratio)} (IQR {_fmt_ratio(b.ratio_p25)} – {_fmt_ratio(b.ratio_p75)}, "
                    f"success {100 * b.success_rate:.0f} %)")
            if b.violations:
                text += f", {_fmt(b.violations)} steps outside a bound on average"
            # an MPC that also kept every bound in every seed (a wall hit can be cheap on the cart)
            mpc = [m for m in board if m.controller in _MPC_KINDS and m.violations == 0 and m.success_rate == 1]
            if mpc:
                m = mpc[0]
                within = "within" if m.median_ratio <= 1.02 else "not within"
                text += (f"; best MPC keeping every bound: {m.identifier} + {m.controller}, "
                         f"{_fmt_ratio(m.median_ratio)} ({within} 2 % of the oracle)")
            elif any(m.controller in _MPC_KINDS for m in board):
                text += "; no MPC kept every bound in every seed"
            items.append(text)
    doc.bullets(items)

    figures: dict[str, Path] = {}
    for plant in plants:
        doc.h(2, f"Leaderboard: {plant}")
        task = next((r["task"] for r in rows if r["plant"] == plant), "?")
        n_steps = sorted({r["n_steps"] for r in rows if r["plant"] == plant})
        doc.p(f"Task preset `{task}`, {', '.join(map(str, n_steps))} closed-loop steps. Rows sorted by median cost "
              f"ratio; solve times are medians over cells of each cell's p50/p95 of `act()`; fit time is the "
              f"identification time; violations: steps outside a state bound of the task.")
        if len(conditions) > 1:
            head = ["identifier", "controller"] + [f"{c}" for c in conditions]
            combos = sorted({(r["identifier"], r["controller"]) for r in on_main if r["plant"] == plant},
                            key=lambda ic: (identifiers.index(ic[0]) if ic[0] in identifiers else 99,
                                            controllers.index(ic[1]) if ic[1] in controllers else 99))
            body = []
            for ident, ctrl in combos:
                line = [ident, ctrl]
                for cond in conditions:
                    g = [r for r in on_main if r["plant"] == plant and r["condition"] == cond
                         and r["identifier"] == ident and r["controller"] == ctrl]
                    if not g:
                        line.append("–")
                        continue
                    st = _row_stats(ident, ctrl, g)
                    line.append(_fmt_ratio(st.median_ratio)
                                + (f" ({100 * st.success_rate:.0f} % ok)" if st.success_rate < 1 else ""))
                body.append(line)
            doc.h(3, f"{plant} · median cost ratio by condition{sig_note}")
            doc.table(head, body, note="In brackets, when not all seeds succeeded: the share that did (no failure, no "
                                       "termination, every state bound of the task kept). The full leaderboards per "
                                       "condition follow the heat map.")
        figures[f"heatmap_{plant}"] = _fig_heatmap(on_main, plant, conditions, identifiers, controllers, skipped,
                                                   fig_dir / f"heatmap_{plant}.png")
        doc.figure(f"heat map {plant}", figures[f"heatmap_{plant}"],
                   f"{plant}: median cost ratio per identification method and controller, one panel per condition"
                   f"{sig_note} (grey n/a: combination not applicable or not in the grid).")

        for cond in conditions:
            in_cond = [r for r in cells if r["plant"] == plant and r["condition"] == cond]
            split = len({r["signal"] for r in in_cond}) > 1
            board = leaderboard(cells, plant, cond, oracles=oracles if show_true else None, by_signal=split)
            if not board:
                continue
            head, body = _leaderboard_table(board, with_signal=split)
            spec = next((c for c in cfg.get("conditions", []) if c.get("name") == cond), None)
            desc = ", ".join(f"{k} = {v}" for k, v in spec.items() if k != "name") if spec else ""
            doc.fold(f"{plant} · condition {cond}" + (f" ({desc})" if desc else " (the defaults)"))
            doc.table(head, body)
            doc.end_fold()

    doc.h(2, "Figures")
    figures["data_efficiency"] = _fig_data_efficiency(on_main, plants, controllers, identifiers,
                                                      fig_dir / "data_efficiency.png")
    doc.figure("data efficiency", figures["data_efficiency"],
               f"Excess cost over the oracle, 100 (cost ratio − 1) %, against the number of training samples, per "
               f"controller: median over seeds with the interquartile range (bars and band), noise-free data"
               f"{sig_note} only; the methods are drawn side by side around each length. The axis is linear within "
               f"±0.1 % and logarithmic beyond; dashed: the oracle.")
    path, rhos = _fig_fit_vs_cost(cells, plants, identifiers, controllers, fig_dir / "fit_vs_cost.png")
    figures["fit_vs_cost"] = path
    rho_text = "; ".join(f"{p}: ρ = {_fmt(v)}" for p, v in rhos.items())
    doc.figure("open-loop fit against closed-loop cost", path,
               f"Open-loop fit of each cell's model on validation data (x) against its closed-loop excess cost "
               f"over the oracle (y). "
               f"Rank correlation {rho_text}: a positive ρ means better fits tend to give cheaper closed loops; "
               f"points spread vertically at the same fit show where the fit does not tell.")
    # compare signals only where every signal ran, so that no signal gets the harder conditions
    multi = [c for c in conditions if len({r["signal"] for r in cells if r["condition"] == c}) > 1] or conditions
    figures["signal_vs_cost"] = _fig_signal_vs_cost([r for r in cells if r["condition"] in multi], plants, signals,
                                                    identifiers, fig_dir / "signal_vs_cost.png")
    doc.figure("excitation signal against closed-loop cost", figures["signal_vs_cost"],
               f"Excess cost over the oracle per excitation signal of the training data, per identification "
               f"method (boxes: quartiles over seeds and controllers), all controllers "
               f"pooled; condition {', '.join(multi)} (where every signal ran).")
    figures["solve_times"] = _fig_solve_times(cells + oracles, plants, controllers, identifiers, base,
                                              fig_dir / "solve_times.png")
    doc.figure("solve-time distributions", figures["solve_times"],
               "Wall time of each controller step; the dashed red line is the sampling period (real-time budget).")
    for plant in plants:
        path, best, worst = _fig_best_worst(cells, oracles_by_key, plant, base, fig_dir / f"best_worst_{plant}.png")
        if path is None:
            continue
        figures[f"best_worst_{plant}"] = path
        doc.figure(f"best and worst cell {plant}", path,
                   f"{plant}: closed-loop trajectories of the best cell among those that kept every bound "
                   f"({_describe(best)}, ratio {_fmt_ratio(_ratio(best))}, left) and of the worst cell "
                   f"({_describe(worst)}, ratio {_fmt_ratio(_ratio(worst))}, right), each with its oracle (dashed); "
                   f"dotted: reference; red: bounds.")

    # failures and skipped combinations
    doc.h(2, "Failures and skipped combinations")
    fails: dict[tuple, list] = defaultdict(list)
    for r in rows:
        if r.get("status") != "ok":
            reason = str(r.get("error") or "?").split(" | ")[0]
            where = (r["plant"], r.get("condition") or "(oracle)", r["identifier"], r["controller"], reason)
            fails[where].append(r["seed"])
    if fails:
        doc.table(["plant", "condition", "identifier", "controller", "seeds", "reason"],
                  [[p, c, i, k, ", ".join(map(str, sorted(s))), reason] for (p, c, i, k, reason), s in
                   sorted(fails.items())])
    else:
        doc.p("No cell failed.")
    fell: dict[tuple, list] = defaultdict(list)
    for r in cells:
        if r.get("status") == "ok":
            fell[(r["plant"], r["condition"], r["identifier"], r["controller"])].append(bool(r.get("terminated")))
    fell_rows = [[p, c, i, k, f"{sum(v)} of {len(v)}"] for (p, c, i, k), v in fell.items() if any(v)]
    if fell_rows:
        doc.p("Cells that ran but whose plant terminated early (the pole fell or the cart left the track; "
              "counted as ∞):")
        doc.table(["plant", "condition", "identifier", "controller", "terminated"], fell_rows)
    no_ratio: dict[tuple, int] = defaultdict(int)
    for r in cells:
        if r.get("status") == "ok" and r.get("cost_ratio") is None:
            no_ratio[(r["plant"], r["controller"], r.get("oracle_error") or "no oracle")] += 1
    for (plant, ctrl, why), n in sorted(no_ratio.items()):
        doc.p(f"{plant} / {ctrl}: {n} cells have no cost ratio (shown as –): {why}.")
    warned: dict[str, list] = defaultdict(list)
    for r in rows:
        for w in r.get("warnings") or []:
            # numbers differ from cell to cell; the kind of warning is the text without them
            kind = re.sub(r"-?\d[\d.e+-]*", "#", w)[:160]
            warned[kind].append(f"{r['plant']}/{r['identifier']}+{r['controller']}")
    if warned:
        top = sorted(warned.items(), key=lambda kv: -len(kv[1]))[:8]
        doc.p(f"Warnings raised in {sum(1 for r in rows if r.get('warnings'))} cells (each row of the store lists "
              f"its own under `warnings`); the most frequent kinds (# stands for numbers):")
        doc.table(["cells", "where", "reason"],
                  [[str(len(v)), ", ".join(sorted(set(v)))[:200], k] for k, v in top])
    if run.get("skipped"):
        doc.table(["plant", "identifier", "controller", "skipped: why"],
                  [[s["plant"], s["identifier"], s["controller"], s["reason"]] for s in run["skipped"]])

    # reproducibility
    doc.h(2, "Reproduce")
    if run.get("command"):
        doc.p("The command that produced these results:")
        doc.code(run["command"])
    if run.get("reproduce"):
        doc.p("The same grid from the configuration saved beside the results (cells already stored there are "
              "not computed again; use a fresh `--out` to recompute):")
        doc.code(run["reproduce"])
    settings = [[k, json.dumps(cfg[k])] for k in ("plant_options", "signal_options", "identifier_options",
                                                  "controller_options", "n_train", "train_noise", "noise", "mismatch",
                                                  "exclude") if cfg.get(k)]
    if settings:
        doc.p("Settings of the grid beyond the plants, signals, methods, controllers, conditions and seeds above:")
        doc.table(["setting", "value"], settings)
    versions = run.get("versions")
    if not versions:
        from .benchmark import library_versions
        versions = library_versions()
    doc.table(["library", "version"], [[k, v or "not installed"] for k, v in versions.items()])
    machine = run.get("machine")
    if not machine:
        from .benchmark import machine_info
        machine = machine_info()
    doc.table(["machine", ""], [[k, str(v)] for k, v in machine.items()],
              note=None if run.get("machine") else "(this machine: the run recorded none)")

    md = _to_markdown(doc, out)
    from .storage import atomic_write_text
    md_path = atomic_write_text(out / REPORT_MD, md)
    html_path = atomic_write_text(out / REPORT_HTML, _to_html(doc, title))
    return ReportPaths(markdown=md_path, html=html_path, figures=figures, n_rows=len(rows))
