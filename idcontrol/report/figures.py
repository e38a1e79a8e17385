"""The report's figures, drawn from stored rows and trajectories (PNG files).

Cost-ratio heat maps, data-efficiency curves, open-loop fit against closed-loop cost,
excitation signal against cost, solve-time distributions, and the closed-loop
trajectories of the best and the worst cell.  Each function takes the rows it draws
and the path to write, and returns the path.

The panels are task presets (a row's ``task``; the parameters keep their historical
name ``plant``/``plants``: on a grid with one task per plant the two coincide), and
the identifiers are the rows' labels (``true (mass ×1.3)`` for a ruler).
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.ticker import FuncFormatter  # matplotlib is a dependency; pyplot itself stays lazy (_plt)

from ..plotting import _bounds, _plt, label, plot_filmstrip
from ..results import CellResult
from .tables import fit_score, fmt, fmt_ratio, ratio, row_stats

__all__ = ["heatmap", "data_efficiency", "direct_vs_identified", "fit_vs_cost", "signal_vs_cost", "solve_times",
           "best_worst", "describe", "filmstrip", "excess_position", "EXCESS_SCALE", "EXCESS_CMAP", "CELL_COLORS"]


def _save(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp.png")
    fig.savefig(tmp, dpi=110)
    tmp.replace(path)
    _plt().close(fig)
    return path


def _suptitle(fig, text: str, fontsize: float = 10) -> None:
    """The figure's title, each line wrapped to the figure's width (a narrow figure -- one controller, one
    condition -- would cut a long title off at both sides)."""
    import textwrap
    width = max(20, int(fig.get_figwidth() * 72 / (0.56 * fontsize)))
    fig.suptitle("\n".join(textwrap.fill(line, width) for line in text.split("\n")), fontsize=fontsize)


def _identifier_colors(identifiers):
    plt = _plt()
    cmap = plt.get_cmap("tab10")
    return {ident: cmap(i % 10) for i, ident in enumerate(identifiers)}


_MARKERS = {"lqr": "o", "mpc": "s", "nmpc": "D", "koopman_mpc": "^"}


#: the excess costs ``|cost ratio - 1|`` the heat maps' colour scale spans, logarithmically (0.01 % to 1000 %);
#: an excess outside is drawn in the colour of the nearer end, so 1.0000 and 1.05 lie half the scale apart
EXCESS_SCALE = (1e-4, 10.0)

#: the heat maps' colours of the cells that have no finite ratio, each with its words in the legend
CELL_COLORS = {
    "∞": ("#111111", "∞: terminated early (fell or left the track)"),
    "failed": ("#8a8a8a", "failed: every seed raised an error"),
    "no ratio": ("#d4d4d4", "no ratio: the oracle fell or failed"),
    "n/a": ("#ffffff", "n/a: not in the grid or not applicable"),
}

#: the outline of a heat-map cell whose seeds did not all succeed (a colour the colour map does not use)
_NOT_ALL_OK = "#e7298a"

#: the heat maps' colour map: dark blue at the oracle's cost, pale yellow near +5 %, dark red at +1000 % and beyond
EXCESS_CMAP = "RdYlBu_r"


def excess_position(ratio: float) -> float:
    """Where a cost ratio lies on the heat maps' colour scale, from 0 to 1.

    Logarithmic in the excess cost ``|ratio - 1|``: 0 at ``EXCESS_SCALE[0]`` (1e-4) and
    below, 1 at ``EXCESS_SCALE[1]`` (10) and above, a decade every 0.2.  A ratio below 1
    (a cell that beat its oracle) lies where its distance from 1 puts it.  NaN for a
    ratio that is not finite (its cell has a colour of its own, :data:`CELL_COLORS`).
    """
    if ratio is None or not math.isfinite(ratio):
        return math.nan
    lo, hi = EXCESS_SCALE
    excess = min(max(abs(float(ratio) - 1.0), lo), hi)
    return (math.log10(excess) - math.log10(lo)) / (math.log10(hi) - math.log10(lo))


def _luminance(rgba) -> float:
    return 0.299 * rgba[0] + 0.587 * rgba[1] + 0.114 * rgba[2]


def _heat_cell(rows: list[CellResult], ident: str, ctrl: str) -> tuple[str, float]:
    """The text of one heat-map cell and its ratio (NaN: a cell of :data:`CELL_COLORS`, named by its text)."""
    if all(not r.ok for r in rows):
        return "failed", math.nan
    st = row_stats(ident, ctrl, rows)
    med = st.median_ratio
    if math.isnan(med):
        return "no ratio", math.nan
    text = fmt_ratio(med)
    if st.success_rate < 1:  # a finite ratio of a run that did not do the task (e.g. never upright)
        text += f"\n{round(st.success_rate * st.n)}/{st.n} ok"
    return text, med


def heatmap(cells: list[CellResult], plant: str, conditions: list[str], identifiers, controllers,
            skipped: set, path: Path) -> Path:
    """The median cost ratio per identification method (rows) and controller (columns), a panel per condition.

    The colour is :func:`excess_position` of the median on :data:`EXCESS_CMAP`; cells
    without a finite median have the colours of :data:`CELL_COLORS`; each cell prints its
    median (and ``k/n ok`` when not every seed succeeded).
    """
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize, to_rgba
    from matplotlib.patches import Patch, Rectangle
    plt = _plt()
    n = len(conditions)
    # at most two panels side by side, so that the numbers stay legible on a page
    ncols = min(n, 2)
    nrows = math.ceil(n / ncols)
    # each panel wide enough for its numbers and for the longest condition's name above it
    panel = max(2.5, 1.0 * len(controllers) + 0.5, 0.08 * len(f"condition: {max(conditions, key=len)}"))
    fig, axes = plt.subplots(nrows, ncols, figsize=(2.6 + panel * ncols, (0.5 * len(identifiers) + 1.6) * nrows + 1.4),
                             squeeze=False, sharey=True, layout="constrained")
    for ax in axes.ravel()[n:]:
        ax.set_visible(False)
    cmap = plt.get_cmap(EXCESS_CMAP)
    used = set()
    for ax, cond in zip(axes.ravel(), conditions):
        image = np.zeros((len(identifiers), len(controllers), 4))
        for i, ident in enumerate(identifiers):
            for j, ctrl in enumerate(controllers):
                g = [r for r in cells if r.task == plant and r.condition == cond and r.identifier_label == ident
                     and r.controller == ctrl]
                if (plant, ident, ctrl) in skipped or not g:
                    text, med = "n/a", math.nan
                else:
                    text, med = _heat_cell(g, ident, ctrl)
                kind = "∞" if math.isinf(med) else text if math.isnan(med) else None
                color = cmap(excess_position(med)) if kind is None else to_rgba(CELL_COLORS[kind][0])
                if kind is not None:
                    used.add(kind)
                image[i, j] = color
                if kind == "n/a":
                    ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, hatch="///", edgecolor="#c8c8c8",
                                           lw=0))
                elif kind is None and "ok" in text:
                    # a finite ratio of seeds that did not all succeed: its colour alone would read as a success
                    used.add("not all ok")
                    ax.add_patch(Rectangle((j - 0.45, i - 0.45), 0.9, 0.9, fill=False, edgecolor=_NOT_ALL_OK,
                                           lw=2.0, ls="--"))
                ax.text(j, i, text, ha="center", va="center", fontsize=8.5,
                        color="#777777" if kind == "n/a" else "white" if _luminance(color) < 0.5 else "black")
        ax.imshow(image, aspect="auto", interpolation="nearest")
        ax.set_xticks(range(len(controllers)), controllers, rotation=30, ha="right")
        ax.set_yticks(range(len(identifiers)), identifiers)
        # thin white lines between the cells, so that equal neighbours still read as cells
        ax.set_xticks(np.arange(len(controllers) + 1) - 0.5, minor=True)
        ax.set_yticks(np.arange(len(identifiers) + 1) - 0.5, minor=True)
        ax.grid(which="minor", color="white", lw=1.5)
        ax.tick_params(which="minor", length=0)
        ax.set_title(f"condition: {cond}", fontsize=10)
        ax.set_xlabel("controller")
    for row in axes:
        row[0].set_ylabel("identification method")
    cb = fig.colorbar(ScalarMappable(norm=Normalize(0.0, 1.0), cmap=cmap), ax=axes.ravel().tolist(), shrink=0.9,
                      pad=0.02)
    lo, hi = (math.log10(v) for v in EXCESS_SCALE)
    # the decades, and 5 % (where a ruler of a few per cent lies) on a bar tall enough to keep it from 10 %
    marks = sorted([10.0 ** k for k in range(round(lo), round(hi) + 1)] + ([0.05] if fig.get_figheight() >= 5 else []))
    cb.set_ticks([excess_position(1.0 + e) for e in marks],
                 labels=[("≤ " if e == marks[0] else "≥ " if e == marks[-1] else "") + f"{100 * e:g} %"
                         for e in marks])
    cb.ax.minorticks_off()
    cb.set_label("excess cost over the oracle\n|cost ratio − 1|, log scale")
    legend = [Patch(facecolor=CELL_COLORS[k][0], edgecolor="#999999", hatch="///" if k == "n/a" else None,
                    label=CELL_COLORS[k][1]) for k in CELL_COLORS if k in used]
    if "not all ok" in used:
        legend.append(Patch(facecolor="none", edgecolor=_NOT_ALL_OK, ls="--", lw=2.0,
                            label="dashed: not every seed succeeded (k/n ok)"))
    if legend:
        fig.legend(handles=legend, loc="outside lower center", ncol=min(2, len(legend)), fontsize=8.5,
                   frameon=False)
    _suptitle(fig, f"{plant}: median cost ratio over seeds\n(1 = as good as the true model; k/n ok: seeds that "
                     f"succeeded, when not all)", fontsize=10)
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


def _clean(r: CellResult) -> bool:
    """Nominal plant and noise-free closed loop (training noise is checked where it matters)."""
    return not r.experiment.mismatch and float(r.experiment.noise) == 0.0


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


def _curve(ax, rows: list[CellResult], offset: float, color, label: str, **style) -> list[float]:
    """The median excess cost of ``rows`` against their training length, with the interquartile range as bars
    and a band; ``offset`` shifts the curve by that many 5 % steps along the (log) length axis, so that curves
    that are equal stay visible side by side.  Returns the values drawn (for the axis' limits)."""
    by_n: dict[int, list[float]] = defaultdict(list)
    for r in rows:
        v = ratio(r)
        if not math.isnan(v):
            by_n[int(r.n_train)].append(_excess(v))
    if not by_n:
        return []
    ns = sorted(by_n)
    xs = [n * 1.05 ** offset for n in ns]
    med = [float(np.median(by_n[n])) for n in ns]
    lo = [float(np.percentile(by_n[n], 25)) for n in ns]
    hi = [float(np.percentile(by_n[n], 75)) for n in ns]
    style = {"lw": 1.4, "marker": "o", "ms": 4} | style
    ax.plot(xs, med, color=color, label=label, **style)
    ax.fill_between(xs, lo, hi, color=color, alpha=0.15, lw=0)
    ax.vlines(xs, lo, hi, color=color, lw=1.0, alpha=0.7)
    return lo + hi + med


def _efficiency_panel(ax, shown: list[float], ns, title: str) -> None:
    """The axes of one panel of excess cost against training length."""
    _n_axis(ax, ns)
    _excess_axis(ax, shown)
    ax.grid(alpha=0.3)
    ax.set_title(title, fontsize=10)
    if not shown:
        ax.text(0.5, 0.5, "no cost ratio\n(no noise-free cells, or the oracle fell)", transform=ax.transAxes,
                ha="center", va="center", color="grey")


def _label_axes(fig, axes) -> None:
    """Training length under the lowest drawn panel of each column, the excess cost once for the figure."""
    for col in axes.T:
        shown = [ax for ax in col if ax.get_visible()]
        if shown:
            shown[-1].set_xlabel("training samples n_train")
    fig.supylabel(_EXCESS_LABEL, fontsize=10)


def _shared_legend(fig, axes, ncol: int | None = None, fontsize: float = 9) -> None:
    """One legend below the panels with every label drawn, each once."""
    handles, labels = [], []
    for ax in axes.ravel():
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    if handles:
        fig.legend(handles, labels, loc="outside lower center", ncol=ncol or len(labels), fontsize=fontsize)


def data_efficiency(cells: list[CellResult], plants, controllers, identifiers, path: Path) -> Path:
    plt = _plt()
    colors = _identifier_colors(identifiers)
    ctrls = [c for c in controllers if any(r.controller == c for r in cells)]
    fig, axes = plt.subplots(len(plants), len(ctrls), figsize=(3.5 * len(ctrls) + 0.8, 3.0 * len(plants) + 1.0),
                             squeeze=False, layout="constrained")
    all_ns = sorted({int(r.n_train) for r in cells})
    for pi, plant in enumerate(plants):
        for ci, ctrl in enumerate(ctrls):
            ax = axes[pi][ci]
            if not any(r.task == plant and r.controller == ctrl for r in cells):
                ax.set_visible(False)       # not in the grid (the cart has no NMPC): no panel to read
                continue
            shown = []
            for ii, ident in enumerate(identifiers):
                rows = [r for r in cells if r.task == plant and r.controller == ctrl and r.identifier_label == ident
                        and _clean(r) and float(r.experiment.train_noise) == 0.0]
                shown += _curve(ax, rows, ii - (len(identifiers) - 1) / 2, colors[ident], ident)
            _efficiency_panel(ax, shown, all_ns, f"{plant} · {ctrl}")
    _label_axes(fig, axes)
    note = "" if len(all_ns) > 1 else " — this grid has a single training length"
    _suptitle(fig, f"data efficiency: median and interquartile range over seeds (noise-free data; ∞: fell or failed)"
                     f"{note}", fontsize=10)
    _shared_legend(fig, axes)
    return _save(fig, path)


#: colours of the controllers built directly from data in :func:`direct_vs_identified`
_DIRECT_COLORS = ("black", "#b2182b", "#5e3c99", "#1b7837")
_CONTROLLER_LINES = {"mpc": "-", "nmpc": "--", "lqr": ":", "koopman_mpc": "-."}


def direct_vs_identified(cells: list[CellResult], plants, direct, path: Path) -> Path | None:
    """Controllers built directly from data against identified models: excess cost against training length.

    One panel per task (rows) and training-data noise level (columns) at which a
    controller of ``direct`` (kinds built from data, :func:`~idcontrol.report.tables.is_direct`)
    ran; in each, a thick curve per direct kind and a thin one per identified model +
    controller, median over seeds with the interquartile range.  The cells compared run
    on the nominal plant in a noise-free closed loop without an estimator, so that the
    data is all that differs.  None (nothing drawn) when no cell is of a direct kind.
    """
    rows = [r for r in cells if _clean(r) and r.experiment.estimator is None]
    mine = [r for r in rows if r.controller in direct]
    if not mine:
        return None
    plt = _plt()
    plants = [p for p in plants if any(r.task == p for r in mine)]
    levels = sorted({float(r.experiment.train_noise) for r in mine})
    pairs = list(dict.fromkeys((r.identifier_label, r.controller) for r in rows if r.controller not in direct))
    colors = _identifier_colors(list(dict.fromkeys(i for i, _ in pairs)))
    fig, axes = plt.subplots(len(plants), len(levels), figsize=(4.2 * len(levels) + 0.8, 3.2 * len(plants) + 1.2),
                             squeeze=False, layout="constrained")
    all_ns = sorted({int(r.n_train) for r in rows})
    n_curves = len(direct) + len(pairs)
    for pi, plant in enumerate(plants):
        for li, level in enumerate(levels):
            ax = axes[pi][li]
            here = [r for r in rows if r.task == plant and float(r.experiment.train_noise) == level]
            shown = []
            for k, kind in enumerate(direct):
                shown += _curve(ax, [r for r in here if r.controller == kind], k - (n_curves - 1) / 2,
                                _DIRECT_COLORS[k % len(_DIRECT_COLORS)], f"{kind} (direct)", lw=2.6, marker="s",
                                ms=5, zorder=3)
            for k, (ident, ctrl) in enumerate(pairs, start=len(direct)):
                shown += _curve(ax, [r for r in here if (r.identifier_label, r.controller) == (ident, ctrl)],
                                k - (n_curves - 1) / 2, colors[ident], f"{ident} + {ctrl}", lw=1.0, ms=3,
                                ls=_CONTROLLER_LINES.get(ctrl, "-"), alpha=0.85)
            _efficiency_panel(ax, shown, all_ns, f"{plant} · training-data noise {100 * level:g} %")
    _label_axes(fig, axes)
    _suptitle(fig, "direct against identified: controllers built from the data (thick) and from identified models "
                     "(thin), median and interquartile range over seeds (∞: fell or failed)", fontsize=10)
    _shared_legend(fig, axes, ncol=min(n_curves, 5), fontsize=8.5)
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


def fit_vs_cost(cells: list[CellResult], plants, identifiers, controllers, path: Path) -> tuple[Path, dict]:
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
                    if r.task != plant or r.identifier_label != ident or r.controller != ctrl:
                        continue
                    s, name = fit_score(r)
                    v = ratio(r)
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
        ax.set_title(f"{plant}: Spearman ρ = {fmt(rho)} over {len(xs)} cells", fontsize=10)
    from matplotlib.lines import Line2D
    handles = [Line2D([], [], color=colors[i], marker="o", ls="", label=i) for i in identifiers]
    handles += [Line2D([], [], color="grey", marker=_MARKERS.get(c, "o"), ls="", mfc="none", label=c)
                for c in controllers]
    if any_capped:
        handles.append(Line2D([], [], color="grey", marker="x", ls="", label="fell or failed (∞)"))
    fig.legend(handles=handles, loc="outside lower center", ncol=min(len(handles), 10), fontsize=8.5)
    _suptitle(fig, "does a better open-loop fit give a better closed loop? (one point per cell)", fontsize=10)
    return _save(fig, path), rhos


def signal_vs_cost(cells: list[CellResult], plants, signals, identifiers, path: Path) -> Path:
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
                vals = [_excess(v) for r in cells if r.task == plant and r.signal == sig
                        and r.identifier_label == ident and _clean(r) and float(r.experiment.train_noise) == 0
                        for v in [ratio(r)] if not math.isnan(v)]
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
    _suptitle(fig, "excitation signal of the training data against closed-loop cost (all controllers; ∞: fell or "
                     "failed)", fontsize=10)
    return _save(fig, path)


def _solve_samples(row: CellResult, base: Path) -> np.ndarray:
    """Every step's solve time from the stored trajectory, else the row's percentiles."""
    traj = row.trajectory
    if traj and (base / traj).exists():
        try:
            with np.load(base / traj) as f:
                return np.asarray(f["solve_times"], float)
        except (OSError, KeyError, ValueError):
            pass
    return row.solve_time.quartiles()


def solve_times(rows: list[CellResult], plants, controllers, identifiers, base: Path, path: Path) -> Path:
    plt = _plt()
    groups_per_plant = []
    for plant in plants:
        groups: dict[tuple[str, str], list[np.ndarray]] = defaultdict(list)
        dt = None
        for r in rows:
            if r.task != plant or not r.ok:
                continue
            groups[(r.controller, r.identifier_label)].append(_solve_samples(r, base))
            dt = dt or r.solve_time.dt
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
    _suptitle(fig, "time per control step: boxes quartiles, whiskers 5–95 %, over all steps of all cells", fontsize=10)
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


def _load_run(row: CellResult, base: Path) -> _StoredRun | None:
    traj = row.trajectory
    if not traj or not (base / traj).exists():
        return None
    with np.load(base / traj) as f:
        get = lambda k: f[k] if k in f.files else None  # noqa: E731
        return _StoredRun(x=f["x"], u=f["u"], dt=float(f["dt"]), x_ref=f["x_ref"],
                          terminated=bool(row.terminated),
                          x_min=get("x_min"), x_max=get("x_max"), u_min=get("u_min"), u_max=get("u_max"),
                          state_names=tuple(str(s) for s in f["state_names"]),
                          input_names=tuple(str(s) for s in f["input_names"]))


def describe(r: CellResult) -> str:
    """``identifier + controller, condition, signal, n_train, seed`` of a cell."""
    return (f"{r.identifier_label} + {r.controller}, {r.condition}, signal {r.signal}, n_train {r.n_train}, "
            f"seed {r.seed}")


def best_worst(cells: list[CellResult], oracles_by_key: dict[str, CellResult], plant: str, base: Path, path: Path):
    """Best cell (left) and worst cell (right) of a plant, each against its oracle, one row per signal."""
    plt = _plt()
    cand = [r for r in cells if r.task == plant and r.ok and r.trajectory
            and not math.isnan(ratio(r)) and (base / r.trajectory).exists()]
    if not cand:
        return None, None, None
    # the best cell must have done the task: no termination and no bound violated (on the cart, hitting the
    # wall stops the cart for free and can look cheaper than braking)
    clean = [r for r in cand if r.success and not r.metrics.n_violations]
    best = min(clean or cand, key=lambda r: (ratio(r), r.key))
    worst = max(cand, key=lambda r: (ratio(r), r.key))
    runs = []
    for r in (best, worst):
        ora = oracles_by_key.get(r.oracle_key)
        runs.append((r, _load_run(r, base), _load_run(ora, base) if ora is not None and ora.trajectory else None))
    first = runs[0][1]
    names = first.state_names + first.input_names
    n_x, n_rows = first.x.shape[1], len(first.state_names) + len(first.input_names)
    fig, axes = plt.subplots(n_rows, 2, figsize=(12, 1.65 * n_rows + 1.2), sharex="col", squeeze=False,
                             layout="constrained")
    for col, (tag, (r, run, ora)) in enumerate(zip(("best", "worst"), runs)):
        curves = [(f"{r.identifier_label} + {r.controller}", run, "C0", "-")]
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
        axes[0, col].set_title(f"{tag}: {r.identifier_label} + {r.controller}, {r.condition}, seed {r.seed}\n"
                               f"cost ratio {fmt_ratio(ratio(r))}{fell}", fontsize=10)
        axes[0, col].legend(loc="best", fontsize=8)
    _suptitle(fig, f"{plant}: closed-loop trajectories of the best and the worst cell, each with its oracle "
                     f"(red lines: bounds)", fontsize=11)
    return _save(fig, path), best, worst


def filmstrip(runs: dict[str, CellResult], base: Path, path: Path, title: str, n_frames: int = 8) -> Path | None:
    """Cart-pole filmstrips of stored runs, one row per run (name -> row), at the same ``n_frames`` instants
    (:func:`idcontrol.plotting.plot_filmstrip`); None when no run has its trajectory in the store."""
    loaded = {name: run for name, row in runs.items() for run in [_load_run(row, base)] if run is not None}
    if not loaded:
        return None
    return _save(plot_filmstrip(loaded, n_frames=n_frames, title=title), path)
