"""Figures shared by scenarios, notebooks and reports.

Every function takes data (Trajectory, ClosedLoopResult) and returns a matplotlib
Figure; nothing here runs a simulation.  Axes carry units where the state names
have them, references are dashed, bounds are shaded.
"""

from __future__ import annotations

import numpy as np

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
    from .data import Trajectory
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
    from .data import informativity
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
