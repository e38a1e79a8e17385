"""Figures shared by scenarios, notebooks and reports.

Every function takes data (Trajectory, ClosedLoopResult) and returns a matplotlib
Figure; nothing here runs a simulation.  Axes carry units where the state names
have them, references are dashed, bounds are shaded.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from .data import Trajectory, informativity

_UNITS = {"position": "m", "velocity": "m/s", "x": "m", "x_dot": "m/s", "theta": "rad",
          "theta_dot": "rad/s", "force": "N"}


def _plt():
    import matplotlib
    if matplotlib.get_backend().lower() not in ("agg", "module://matplotlib_inline.backend_inline"):
        try:
            matplotlib.use("Agg")
        except Exception:  # an interactive backend was chosen on purpose
            pass
    import matplotlib.pyplot as plt
    return plt


def label(name: str) -> str:
    """Axis label with a unit where the name implies one: ``position [m]``."""
    unit = _UNITS.get(name)
    return f"{name} [{unit}]" if unit else name


def _as_list(trajs):
    if isinstance(trajs, Trajectory):
        return {"": trajs}
    if isinstance(trajs, dict):
        return trajs
    return {f"#{i}": t for i, t in enumerate(trajs)}


def plot_trajectory(trajs, *, title: str | None = None):
    """Time series of states and inputs; ``trajs`` is a Trajectory or a dict name -> Trajectory."""
    plt = _plt()
    trajs = _as_list(trajs)
    first = next(iter(trajs.values()))
    n_rows = first.n_x + first.n_u
    fig, axes = plt.subplots(n_rows, 1, figsize=(8, 1.8 * n_rows + 0.6), sharex=True, squeeze=False)
    axes = axes[:, 0]
    for name, tr in trajs.items():
        for i in range(tr.n_x):
            axes[i].plot(tr.t, tr.x[:, i], label=name or None)
        for j in range(tr.n_u):
            axes[tr.n_x + j].step(tr.t[:-1], tr.u[:, j], where="post", label=name or None)
    for i, nm in enumerate(first.state_names + first.input_names):
        axes[i].set_ylabel(label(nm))
        axes[i].grid(alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    if len(trajs) > 1:
        axes[0].legend(loc="best", fontsize="small", ncol=min(3, len(trajs)))
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


def plot_phase_portrait(trajs, i: int = 0, j: int = 1, *, title: str | None = None, ax=None):
    """State ``j`` against state ``i`` (default velocity against position)."""
    plt = _plt()
    trajs = _as_list(trajs)
    if ax is None:
        fig, ax = plt.subplots(figsize=(5, 4.5))
    else:
        fig = ax.figure
    for name, tr in trajs.items():
        line, = ax.plot(tr.x[:, i], tr.x[:, j], label=name or None, lw=1)
        ax.plot(tr.x[0, i], tr.x[0, j], "o", color=line.get_color(), ms=4)
    first = next(iter(trajs.values()))
    ax.set_xlabel(label(first.state_names[i]))
    ax.set_ylabel(label(first.state_names[j]))
    ax.grid(alpha=0.3)
    if len(trajs) > 1:
        ax.legend(fontsize="small")
    ax.set_title(title or "phase portrait (o: start)")
    fig.tight_layout()
    return fig


def plot_psd(trajs, *, title: str | None = None):
    """Welch power spectral densities of the input and of the states."""
    plt = _plt()
    trajs = _as_list(trajs)
    first = next(iter(trajs.values()))
    fig, axes = plt.subplots(1, 1 + first.n_x, figsize=(3.6 * (1 + first.n_x), 3.4), squeeze=False)
    axes = axes[0]
    for name, tr in trajs.items():
        info = informativity(tr)
        f_u, p_u = info.input_psd
        f_x, p_x = info.state_psd
        axes[0].semilogy(f_u, np.maximum(p_u[:, 0], 1e-16), label=name or None)
        for i in range(tr.n_x):
            axes[1 + i].semilogy(f_x, np.maximum(p_x[:, i], 1e-16), label=name or None)
    axes[0].set_title(f"input: {first.input_names[0]}")
    for i in range(first.n_x):
        axes[1 + i].set_title(f"state: {first.state_names[i]}")
    for ax in axes:
        ax.set_xlabel("frequency [Hz]")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("PSD [unit²/Hz]")
    if len(trajs) > 1:
        axes[0].legend(fontsize="small")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


# --- closed loop -------------------------------------------------------------------------------------

def _as_results(results):
    # a mapping name -> result, or one result (anything with the ClosedLoopResult fields: plotting sits
    # below the closed loop in the layers and does not import it)
    if isinstance(results, Mapping):
        return dict(results)
    return {results.labels.get("controller", "run"): results}


def plot_closed_loop(results, *, title: str | None = None):
    """States against the reference with the task's bounds, and inputs with their bounds.

    ``results`` is a ClosedLoopResult or a dict name -> ClosedLoopResult (for example
    the identified-model controller and its oracle).  The reference drawn is the first
    result's: its schedule (``references``) where it has one, else the task's ``x_ref``.
    """
    plt = _plt()
    results = _as_results(results)
    first = next(iter(results.values()))
    n_x, n_u = first.x.shape[1], first.u.shape[1]
    fig, axes = plt.subplots(n_x + n_u, 1, figsize=(8, 1.9 * (n_x + n_u) + 0.6), sharex=True, squeeze=False)
    axes = axes[:, 0]
    for name, res in results.items():
        for i in range(n_x):
            axes[i].plot(res.t, res.x[:, i], label=name, lw=1.3)
        for j in range(n_u):
            axes[n_x + j].step(res.t[:-1], res.u[:, j], where="post", label=name, lw=1.1)
        if res.terminated:
            for ax in axes:
                ax.axvline(res.t[-1], color="red", ls=":", lw=1)
    t_end = max(r.t[-1] for r in results.values())
    names = tuple(first.state_names) + tuple(first.input_names)
    for i in range(n_x):
        ax = axes[i]
        refs = getattr(first, "references", None)           # a reference schedule, where the run had one
        if refs is None:
            ax.axhline(first.x_ref[i], color="k", ls="--", lw=1, label="reference" if i == 0 else None)
        else:
            ax.step(first.t, refs[:, i], where="post", color="k", ls="--", lw=1, label="reference" if i == 0 else None)
        _bounds(ax, None if first.x_min is None else first.x_min[i], None if first.x_max is None else first.x_max[i])
        ax.set_ylabel(label(names[i]))
    for j in range(n_u):
        _bounds(axes[n_x + j], None if first.u_min is None else first.u_min[j],
                None if first.u_max is None else first.u_max[j])
        axes[n_x + j].set_ylabel(label(names[n_x + j]))
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.set_xlim(0, t_end)
    axes[0].legend(loc="best", fontsize="small", ncol=min(4, len(results) + 1))
    axes[-1].set_xlabel("time [s]")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


def _bounds(ax, lo, hi):
    """Shade what lies outside [lo, hi] (finite bounds only), without changing the data limits much."""
    y0, y1 = ax.get_ylim()
    if hi is not None and np.isfinite(hi):
        ax.axhline(hi, color="red", lw=0.8, alpha=0.7)
        ax.axhspan(hi, max(y1, hi + 0.05 * (y1 - y0)), color="red", alpha=0.08)
    if lo is not None and np.isfinite(lo):
        ax.axhline(lo, color="red", lw=0.8, alpha=0.7)
        ax.axhspan(min(y0, lo - 0.05 * (y1 - y0)), lo, color="red", alpha=0.08)
    ax.set_ylim(y0 - 0.02 * (y1 - y0), y1 + 0.02 * (y1 - y0))


def plot_solve_times(results, *, title: str | None = None):
    """Per-step wall time of the controllers (ms), with the real-time budget dt."""
    plt = _plt()
    results = _as_results(results)
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for name, res in results.items():
        ax.semilogy(res.t[:-1], 1e3 * np.maximum(res.solve_times, 1e-7), lw=0.9, label=name)
    dt = next(iter(results.values())).dt
    ax.axhline(1e3 * dt, color="red", ls="--", lw=1, label=f"budget dt = {1e3 * dt:.1f} ms")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("act() wall time [ms]")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize="small")
    ax.set_title(title or "solve time per step")
    fig.tight_layout()
    return fig


def plot_closed_loop_phase(results, i: int = 0, j: int = 1, *, title: str | None = None):
    """Phase portrait of closed-loop runs (state j against state i) with the reference."""
    plt = _plt()
    results = _as_results(results)
    fig, ax = plt.subplots(figsize=(5, 4.5))
    first = next(iter(results.values()))
    for name, res in results.items():
        ax.plot(res.x[:, i], res.x[:, j], label=name, lw=1.2)
    ax.plot(first.x_ref[i], first.x_ref[j], "k*", ms=10, label="reference")
    ax.set_xlabel(label(first.state_names[i]))
    ax.set_ylabel(label(first.state_names[j]))
    ax.grid(alpha=0.3)
    ax.legend(fontsize="small")
    ax.set_title(title or "closed-loop phase portrait")
    fig.tight_layout()
    return fig


def plot_filmstrip(result, *, n_frames: int = 8, pole_length: float = 2.0, title: str | None = None):
    """A cart-pole run drawn as a filmstrip: the cart and the pole at ``n_frames`` instants.

    Parameters
    ----------
    result : ClosedLoopResult or Trajectory, or a dict name -> run
        A cart-pole run: states (x, x_dot, theta, theta_dot), theta = 0 upright, theta
        positive leaning toward +x (the angle may be unwrapped).  Anything with ``x``
        (n + 1, 4) and ``dt`` works; with the task's bounds ``x_min`` / ``x_max``
        (a ClosedLoopResult has them) the cart's bounds are marked in red.  A dict
        draws one row per run, titled with its name, at the same instants, so that
        runs can be compared frame by frame (for example a model's swing-up and the
        oracle's).
    n_frames : int
        Instants drawn, evenly spaced from the first sample to the last (of the longest
        run; a run that ended earlier shows "ended at" in the frames after its end).
    pole_length : float
        Drawn pole length, m (the plants' ``length`` is half the pole: 2 x 1.0 m).
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
        One run: one panel per instant, in two rows when ``n_frames`` > 4.  Several:
        one row of ``n_frames`` panels per run.  Each panel is titled with its time; the
        track is the same in every panel, the earlier pole positions are ghosted.  The
        artists carry gids: ``"pole"`` (the pole at the panel's instant, from the pivot
        on the cart to the tip), ``"ghost"``, ``"cart"`` and ``"bound"``.
    """
    plt = _plt()
    runs = dict(result) if isinstance(result, Mapping) else {"": result}
    if not runs:
        raise ValueError("plot_filmstrip: expected a cart-pole run or a non-empty dict of runs, received an empty dict")
    if isinstance(n_frames, bool) or not isinstance(n_frames, (int, np.integer)) or n_frames < 1:
        raise ValueError(f"plot_filmstrip: n_frames: expected an int >= 1, received {n_frames!r}")
    if not np.isfinite(pole_length) or pole_length <= 0:
        raise ValueError(f"plot_filmstrip: pole_length: expected a number > 0, received {pole_length!r}")
    states, dts, bounds = {}, {}, {}
    for name, run in runs.items():
        x = np.asarray(run.x, dtype=float)
        if x.ndim != 2 or x.shape[1] < 3 or x.shape[0] < 1:
            where = f"run {name!r}: " if name else ""
            raise ValueError(f"plot_filmstrip: {where}expected a cart-pole run with states (x, x_dot, theta, ...), "
                             f"received states of shape {x.shape}")
        states[name], dts[name] = x, float(getattr(run, "dt", 1.0))
        bounds[name] = [float(b[0]) for b in (getattr(run, "x_min", None), getattr(run, "x_max", None))
                        if b is not None and np.size(b) and np.isfinite(np.ravel(b)[0])]
    t_end = max((x.shape[0] - 1) * dts[k] for k, x in states.items())
    reach = max(max(np.max(np.abs(x[:, 0])) for x in states.values()),
                max((abs(b) for bs in bounds.values() for b in bs), default=0.0))
    half = max(reach + 1.1 * pole_length, 1.2 * pole_length)
    if len(runs) == 1:
        (name, x), = states.items()
        idx = np.unique(np.linspace(0, x.shape[0] - 1, n_frames).round().astype(int))
        n_cols = min(len(idx), 4)
        n_rows = int(np.ceil(len(idx) / n_cols))
        fig, axes = plt.subplots(n_rows, n_cols, figsize=(2.6 * n_cols, 2.4 * n_rows + 0.5), squeeze=False)
        for ax in axes.ravel()[len(idx):]:
            ax.set_axis_off()
        _filmstrip_row(axes.ravel()[:len(idx)], x, list(idx), dts[name], bounds[name], pole_length, half)
        if title:
            fig.suptitle(title)
        fig.tight_layout()
        return fig
    times = np.linspace(0.0, t_end, n_frames)
    # a panel is 2 half-widths wide and 2.5 pole lengths tall (equal aspect): the row's height follows
    height = 1.75 * 2.5 * pole_length / (2 * half) + 0.45
    fig = plt.figure(figsize=(1.75 * n_frames, height * len(runs) + (0.4 if title else 0.0)), layout="constrained")
    for sub, (name, x) in zip(np.atleast_1d(fig.subfigures(len(runs), 1)), states.items()):
        axes = np.atleast_1d(sub.subplots(1, n_frames))
        dt = dts[name]
        last = x.shape[0] - 1
        idx = [int(round(t / dt)) if t <= last * dt + 1e-9 else None for t in times]
        _filmstrip_row(axes, x, idx, dt, bounds[name], pole_length, half, t_ended=last * dt)
        sub.suptitle(name, fontsize="medium", x=0.01, ha="left")
    if title:
        fig.suptitle(title)
    return fig


def _filmstrip_row(axes, x, idx, dt, bounds, pole_length, half, t_ended=None):
    """Draw the cart-pole state ``x[k]`` for each ``k`` of ``idx`` in one panel of ``axes`` (None: the run had
    ended; the panel says when), the earlier instants of the row ghosted."""
    plt = _plt()
    cart_w, cart_h = 0.4 * pole_length, 0.18 * pole_length
    drawn = [k for k in idx if k is not None]
    for n, (ax, k) in enumerate(zip(axes, idx)):
        ax.set_axis_off()
        ax.set_xlim(-half, half)
        ax.set_ylim(-1.25 * pole_length, 1.25 * pole_length)
        ax.set_aspect("equal")
        ax.axhline(0.0, color="0.6", lw=1)
        for b in bounds:
            ax.plot([b, b], [-0.5 * cart_h - 0.1 * pole_length, 0.5 * cart_h + 0.1 * pole_length], color="red",
                    lw=1.2, gid="bound")
        if k is None:
            ax.text(0.0, 0.0, f"ended at\n{t_ended:.2f} s", ha="center", va="center", fontsize="small", color="red")
            continue
        ghosts = [g for g in drawn if g < k]
        for j, ghost in enumerate(ghosts):                      # where the pole was before, faint
            gx, gth = x[ghost, 0], x[ghost, 2]
            ax.plot([gx, gx + pole_length * np.sin(gth)], [0, pole_length * np.cos(gth)], color="C0",
                    lw=1, alpha=0.12 + 0.18 * j / max(len(ghosts), 1), gid="ghost")
        cx, th = x[k, 0], x[k, 2]
        ax.add_patch(plt.Rectangle((cx - cart_w / 2, -cart_h / 2), cart_w, cart_h, color="0.25", gid="cart"))
        tip = (cx + pole_length * np.sin(th), pole_length * np.cos(th))
        ax.plot([cx, tip[0]], [0, tip[1]], color="C1", lw=3, solid_capstyle="round", gid="pole")
        ax.plot(*tip, "o", color="C1", ms=5)
        ax.set_title(f"t = {k * dt:.2f} s", fontsize="small")


# --- sweeps over a setting: the figures of the sweep scenarios -------------------------------------------

def plot_ratio_bars(groups, series: Mapping[str, list], *, xlabel: str, cap: float = 10.0,
                    title: str | None = None):
    """Median cost ratios as grouped bars on a log axis: one group per entry of ``groups`` (an excitation
    signal, say), one bar per ``series`` label (an identification method), capped at ``cap``; dashed: the
    oracle (1)."""
    plt = _plt()
    groups = list(groups)
    fig, ax = plt.subplots(figsize=(8, 4))
    width = 0.8 / max(len(series), 1)
    for i, (name, values) in enumerate(series.items()):
        vals = [np.nan if v is None else min(v, cap) for v in values]
        ax.bar(np.arange(len(groups)) + i * width, vals, width, label=name)
    ax.axhline(1.0, color="k", ls="--", lw=1, label="oracle")
    ax.set_xticks(np.arange(len(groups)) + width * (len(series) - 1) / 2, groups)
    ax.set_ylabel(f"median closed-loop cost ratio (capped at {cap:g})")
    ax.set_xlabel(xlabel)
    ax.set_yscale("log")
    ax.legend(fontsize="small")
    ax.grid(alpha=0.3, axis="y", which="both")
    if title:
        ax.set_title(title)
    fig.tight_layout()
    return fig


def plot_ratio_curves(curves: Mapping[str, tuple], *, xlabel: str, cap: float = 100.0, title: str | None = None):
    """Cost ratio against a setting (the training length, say), one curve per label: ``curves[label] = (x,
    median, p25, p75)``, the band between the quartiles; log axes, capped at ``cap``; dashed: the oracle."""
    plt = _plt()

    def capped(values):
        return [np.nan if v is None else min(v, cap) for v in values]

    fig, ax = plt.subplots(figsize=(7, 4.2))
    for name, (x, med, p25, p75) in curves.items():
        line, = ax.plot(x, capped(med), "o-", label=name)
        ax.fill_between(x, capped(p25), capped(p75), color=line.get_color(), alpha=0.15)
    ax.axhline(1.0, color="k", ls="--", lw=1, label="oracle")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("closed-loop cost ratio (median, band p25-p75)")
    if title:
        ax.set_title(title)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize="small")
    fig.tight_layout()
    return fig


def plot_percent_grid(row_labels, column_labels, values, *, label: str, title: str | None = None):
    """A table of percentages as a red-yellow-green map, the numbers written in its cells: ``values[i][j]``
    (NaN: no runs) for row ``row_labels[i]`` (a method) and column ``column_labels[j]`` (a condition)."""
    plt = _plt()
    grid = np.asarray(values, dtype=float).reshape(len(row_labels), len(column_labels))
    fig, ax = plt.subplots(figsize=(1.3 * len(column_labels) + 2.5, 0.55 * len(row_labels) + 1.6))
    im = ax.imshow(grid, vmin=0, vmax=100, cmap="RdYlGn", aspect="auto")
    for i in range(grid.shape[0]):
        for j in range(grid.shape[1]):
            if np.isfinite(grid[i, j]):
                ax.text(j, i, f"{grid[i, j]:.0f}", ha="center", va="center", fontsize=9)
    ax.set_xticks(range(len(column_labels)), column_labels, rotation=30, ha="right")
    ax.set_yticks(range(len(row_labels)), list(row_labels))
    fig.colorbar(im, ax=ax, label=label)
    if title:
        ax.set_title(title)
    fig.tight_layout()
    return fig


def plot_calibration(calibrations, *, ax=None, title: str | None = None, styles: Mapping | None = None,
                     goal: float | None = 0.9):
    """Coverage of the predicted band against the step of the horizon, one line per model.

    Parameters
    ----------
    calibrations : dict label -> Calibration
        From :func:`idcontrol.evaluation.calibration`, all at the same ``level``.
    ax : matplotlib Axes, optional
        Drawn into (a new figure otherwise).
    title : str, optional
    styles : dict label -> dict, optional
        Keyword arguments of ``ax.plot`` per line (colour, line style).
    goal : float or None
        A dotted line at this share (default 0.9), for a goal below the band's level.

    Returns
    -------
    matplotlib Figure
    """
    plt = _plt()
    if not isinstance(calibrations, Mapping) or not calibrations:
        raise TypeError(f"plot_calibration: calibrations: expected a non-empty dict label -> Calibration, received "
                        f"{type(calibrations).__name__}")
    if ax is None:
        fig, ax = plt.subplots(figsize=(7, 4))
    else:
        fig = ax.figure
    styles = dict(styles or {})
    level = next(iter(calibrations.values())).level
    for name, cal in calibrations.items():
        k = np.arange(1, cal.horizon + 1)
        ax.plot(k, 100 * cal.per_step, label=name, **styles.get(name, {}))
    ax.axhline(100 * level, color="black", ls="--", lw=1, label=f"target {100 * level:g} %")
    if goal is not None:
        ax.axhline(100 * goal, color="grey", ls=":", lw=1, label=f"goal {100 * goal:g} %")
    ax.set_xlabel("step of the horizon k [-]")
    ax.set_ylabel(f"held-out trajectories inside the {100 * level:g} % band [%]")
    ax.set_ylim(0, 102)
    ax.grid(alpha=0.3)
    if title:
        ax.set_title(title)
    ax.legend(fontsize="x-small", ncol=2, loc="lower left")
    return fig
