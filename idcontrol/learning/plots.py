"""Figures of the learning results: cost ratio per episode, runs across a parameter change,
parameter estimates, informativity against closed-loop cost.

Like :mod:`idcontrol.plotting`, every function takes results and returns a matplotlib
Figure; nothing here runs a simulation.
"""

from __future__ import annotations

import numpy as np

from ..plotting import _plt, label

__all__ = ["plot_cost_ratios", "plot_online_runs", "plot_online_parameters", "plot_informativity"]


def _finite_top(values, floor=1.0):
    finite = [v for v in values if np.isfinite(v)]
    return max(finite + [floor])


def plot_cost_ratios(results: dict, *, title: str | None = None):
    """Cost ratio to the oracle per episode; ``results`` maps a label to an EpisodicResult.

    Episodes where the pole fell (ratio ``inf``) are drawn as crosses on the top edge.
    """
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4))
    top = 1.5 * max(_finite_top(r.cost_ratios) for r in results.values())
    for name, res in results.items():
        ratios = res.cost_ratios
        ep = np.arange(len(ratios))
        shown = np.where(np.isfinite(ratios), ratios, top)
        line, = ax.plot(ep, shown, "o-", label=name)
        bad = ~np.isfinite(ratios)
        if bad.any():
            ax.plot(ep[bad], shown[bad], "x", color=line.get_color(), ms=12, mew=2)
    ax.axhline(1.0, color="k", ls="--", lw=1, label="oracle (true model)")
    ax.axhline(top, color="red", ls=":", lw=0.8)
    ax.text(0.0, top, " x: the pole fell (ratio inf)", va="bottom", fontsize="small", color="red")
    ax.set_yscale("log")
    ax.set_xlabel("episode (model refitted on all data before each)")
    ax.set_ylabel("closed-loop cost / oracle cost")
    ax.set_xticks(np.arange(max(len(r.cost_ratios) for r in results.values())))
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize="small")
    ax.set_title(title or "episodic learning: cost ratio per episode")
    _log_ticks(ax)
    fig.tight_layout()
    return fig


def _colors(runs, colors):
    colors = dict(colors or {})
    return {name: colors.get(name, f"C{i}") for i, name in enumerate(runs)}


_TICKS = (0.9, 0.95, 1.0, 1.01, 1.02, 1.05, 1.1, 1.2, 1.5, 2.0, 3.0, 5.0, 10.0, 20.0, 50.0, 100.0)


def _log_ticks(ax):
    """Readable ticks on a log axis that spans less than a decade or two."""
    from matplotlib.ticker import FixedLocator, NullFormatter, NullLocator, ScalarFormatter
    lo, hi = ax.get_ylim()
    gap = (np.log(hi) - np.log(lo)) / 9      # at most about nine labels, evenly spread in log
    ticks = []
    for t in sorted({1.0, *(t for t in _TICKS if lo <= t <= hi)}, key=lambda v: (v != 1.0, v)):
        if all(abs(np.log(t) - np.log(u)) >= gap for u in ticks):
            ticks.append(t)
    ticks.sort()
    ax.yaxis.set_major_locator(FixedLocator(ticks))
    ax.yaxis.set_minor_locator(NullLocator())
    ax.yaxis.set_major_formatter(ScalarFormatter())
    ax.yaxis.set_minor_formatter(NullFormatter())


def plot_online_runs(runs: dict, *, change_time: float | None = None, states=(0, 2), title: str | None = None,
                     colors: dict | None = None):
    """States (default cart position and pole angle) with the reference, and the running cost.

    ``runs`` maps a label to an OnlineResult; a run that ended early (pole fell) is
    marked with a red dotted line.  ``colors`` maps labels to matplotlib colours.
    """
    plt = _plt()
    first = next(iter(runs.values()))
    n = len(states) + 1
    col = _colors(runs, colors)
    fig, axes = plt.subplots(n, 1, figsize=(9, 2.3 * n + 0.6), sharex=True, squeeze=False)
    axes = axes[:, 0]
    for name, r in runs.items():
        for a, i in zip(axes, states):
            a.plot(r.t, r.x[:, i], lw=1.2, label=name, color=col[name])
        # stage cost averaged over 0.5 s, so that the level after the change reads at a glance
        w = max(1, int(round(0.5 / r.dt)))
        sm = np.convolve(r.stage_cost, np.ones(w) / w, mode="same")
        axes[-1].semilogy(r.t[:-1], np.maximum(sm, 1e-6), lw=1.1, label=name, color=col[name])
        if r.terminated:
            for a in axes:
                a.axvline(r.t[-1], color="red", ls=":", lw=1)
    for a, i in zip(axes, states):
        a.step(first.t, first.x_ref[:, i], where="post", color="k", ls="--", lw=0.9, label="reference")
        a.set_ylabel(label(first.state_names[i]) if first.state_names else f"x{i}")
    axes[-1].set_ylabel("stage cost (0.5 s mean)")
    axes[-1].set_xlabel("time [s]")
    for a in axes:
        a.grid(alpha=0.3)
        if change_time is not None:
            a.axvline(change_time, color="0.3", lw=1.5, alpha=0.6)
    if change_time is not None:
        axes[0].text(change_time, axes[0].get_ylim()[1], " plant changes", va="top", fontsize="small")
    axes[0].legend(fontsize="small", ncol=min(4, len(runs) + 1), loc="lower right")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


def plot_online_parameters(runs: dict, entries, truth=None, *, change_time: float | None = None,
                           title: str | None = None, colors: dict | None = None):
    """Entries of the controllers' linearisation ``[A B]`` at the upright across the change.

    Parameters
    ----------
    runs : dict label -> OnlineResult
    entries : list of (row, col, name)
        Entries of ``[A B]`` (col >= n_x is an input column) to draw.
    truth : list of (t0, t1, ndarray (n_x, n_x + n_u)), optional
        The true plant's ``[A B]`` over time intervals, drawn dashed.
    colors : dict label -> colour, optional
    """
    plt = _plt()
    col = _colors(runs, colors)
    fig, axes = plt.subplots(len(entries), 1, figsize=(9, 2.0 * len(entries) + 0.6), sharex=True, squeeze=False)
    axes = axes[:, 0]
    for name, r in runs.items():
        for a, (i, j, _) in zip(axes, entries):
            a.plot(r.t, r.linearization[:, i, j], lw=1.2, label=name, color=col[name])
    for a, (i, j, nm) in zip(axes, entries):
        for k, (t0, t1, M) in enumerate(truth or ()):
            a.hlines(M[i, j], t0, t1, colors="k", linestyles="--", lw=1, label="true plant" if k == 0 else None)
        a.set_ylabel(nm, fontsize="small")
        a.grid(alpha=0.3)
        if change_time is not None:
            a.axvline(change_time, color="0.3", lw=1.5, alpha=0.6)
    axes[0].legend(fontsize="small", ncol=3)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(title or "model estimates: discrete [A B] at the upright, per step")
    fig.tight_layout()
    return fig


def plot_informativity(scores, ratios, labels, *, designed: int, default: int, criterion: str = "logdet",
                       title: str | None = None):
    """Informativity score against the closed-loop cost ratio, one point per candidate.

    ``ratios`` is (n_candidates, n_seeds); the median is plotted with the 25-75 %
    range as a bar, and the share of failed runs (ratio inf) as a number next to it.
    """
    plt = _plt()
    scores = np.asarray(scores, dtype=float)
    ratios = np.asarray(ratios, dtype=float)
    # quantiles that are data points: an inf (the pole fell) is not interpolated into a nan
    med, lo, hi = (np.quantile(ratios, q, axis=1, method="inverted_cdf") for q in (0.5, 0.25, 0.75))
    fails = np.mean(~np.isfinite(ratios), axis=1)
    top = 1.5 * _finite_top(np.concatenate([med, hi]), 2.0)
    clip = lambda v: np.where(np.isfinite(v), v, top)  # noqa: E731
    fig, ax = plt.subplots(figsize=(7.5, 5))
    ax.vlines(scores, clip(lo), clip(hi), color="0.6", lw=1)
    sc = ax.scatter(scores, clip(med), c=fails, cmap="Reds", vmin=0, vmax=1, edgecolors="k", s=40, zorder=3)
    for idx, mark, name in ((designed, "*", "designed"), (default, "s", "default")):
        ax.scatter([scores[idx]], [clip(med)[idx]], marker=mark, s=220, facecolors="none", edgecolors="C0" if
                   name == "designed" else "C1", lw=2, zorder=4, label=f"{name}: {labels[idx]}")
    ax.set_yscale("log")
    ax.axhline(1.0, color="k", ls="--", lw=1)
    ax.axhline(top, color="red", ls=":", lw=0.8)
    ax.text(ax.get_xlim()[0], top, " ratio inf: the pole fell", va="bottom", fontsize="small", color="red")
    ax.set_xlabel(f"informativity ({criterion} of the information matrix)")
    ax.set_ylabel("closed-loop cost ratio (median, 25-75 %)")
    fig.colorbar(sc, ax=ax, label="share of runs where the pole fell")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize="small", loc="center right")
    ax.set_title(title or "experiment design: informativity against closed-loop cost")
    _log_ticks(ax)
    fig.tight_layout()
    return fig
