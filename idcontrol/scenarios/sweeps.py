"""Scenarios that sweep one question over seeds: ``signals``, ``data_efficiency``, ``robustness``.

Each is a small benchmark grid (run by :func:`idcontrol.benchmark.run_benchmark`, so
it runs in parallel, stores one row per cell and resumes when interrupted) followed
by the table and figure that answer its question.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .common import default_out, parser, resolve_config, table, write_json


# --- shared ------------------------------------------------------------------------------------------

def _grid(cfg, out: Path, workers: int, plant_extra: dict | None = None, **grid) -> list[dict]:
    from ..benchmark import BenchmarkConfig, load_results, run_benchmark
    seeds = cfg.seeds if isinstance(cfg.seeds, int) else tuple(cfg.seeds)
    bc = BenchmarkConfig(name=grid.pop("name"), plants=(cfg.plant,), seeds=seeds,
                         plant_options={cfg.plant: {"task": cfg.task, "n_steps": cfg.n_steps, **(plant_extra or {})}},
                         save_trajectories=False, **grid)
    run = run_benchmark(bc, out / "grid", workers=workers, report=False, progress=True)
    return [r for r in load_results(run.results) if r.get("role") == "cell"]


def _ratio(row) -> float:
    r = row.get("cost_ratio")
    if row.get("status") != "ok" or r is None:
        return float("nan")
    return float(r)


def _summary(rows: list[dict]) -> dict:
    ratios = np.array([_ratio(r) for r in rows], dtype=float)
    ok = [r for r in rows if r.get("status") == "ok"]
    kept_up = [r for r in ok if not r.get("terminated")]
    known = ratios[~np.isnan(ratios)]  # a fallen pole is inf and counts (it is the worst result, not a gap)
    return {
        "n": len(rows),
        "median_ratio": _quantile(known, 0.5),
        "p25": _quantile(known, 0.25),
        "p75": _quantile(known, 0.75),
        "success_pct": 100.0 * len(kept_up) / len(rows) if rows else None,
        "failed": len(rows) - len(ok),
        "violations": float(np.mean([r["metrics"]["n_violations"] for r in ok])) if ok else None,
    }


def _quantile(values: np.ndarray, q: float) -> float | None:
    """Quantile that keeps inf as the largest value (interpolating between infs gives nan)."""
    if not values.size:
        return None
    big = np.where(np.isinf(values), 1e300, values)
    v = float(np.quantile(big, q, method="nearest"))
    return float("inf") if v >= 1e300 else v


def _group(rows, *keys):
    groups: dict[tuple, list] = {}
    for r in rows:
        groups.setdefault(tuple(r.get(k) for k in keys), []).append(r)
    return groups


def _save(fig, path: Path):
    import matplotlib.pyplot as plt
    fig.savefig(path, dpi=110)
    plt.close(fig)


# --- signals -------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class SignalsConfig:
    """Which excitation signal gives the best closed loop for a fixed data budget.

    On the pendulum each signal is the dither of a closed-loop excitation.  The
    amplitudes are set so the signals have comparable size (``signal_options``).
    """

    plant: str = "pendulum"
    task: str = "pendulum_hard"
    signals: list[str] = field(default_factory=lambda: ["step", "prbs", "arma", "sum_of_sines", "schroeder",
                                                        "uniform"])
    identifiers: list[str] = field(default_factory=lambda: ["edmdc", "sindyc"])
    controller: str = "nmpc"
    n_train: int = 150
    n_steps: int = 250
    seeds: int | list[int] = 5
    signal_options: dict = field(default_factory=lambda: {
        "step": {"amplitude": 3.0}, "prbs": {"amplitude": 3.0, "min_hold": 3},
        "arma": {"amplitude": 2.0, "ar": [0.8]}, "sum_of_sines": {"amplitude": 4.0, "frequencies": [0.3, 1.1, 2.3]},
        "schroeder": {"n_harmonics": 8, "power": 4.0}, "uniform": {"amplitude": 3.0, "hold": 3}})


def run_signals(argv=None):
    p = parser("idcontrol run signals", "which excitation signal gives the best closed loop for a data budget")
    args = p.parse_args(argv)
    cfg = resolve_config(SignalsConfig(), args, smoke_overrides={"seeds": 2, "n_steps": 60,
                                                                 "signals": ["step", "prbs", "schroeder"],
                                                                 "identifiers": ["edmdc"]})
    out = Path(args.out) if args.out else default_out("signals")
    rows = _grid(cfg, out, args.workers or 2, name="signals", signals=tuple(cfg.signals),
                 identifiers=tuple(cfg.identifiers), controllers=(cfg.controller,),
                 conditions=({"name": f"{cfg.n_train} samples", "n_train": cfg.n_train},),
                 signal_options=cfg.signal_options)
    info = _informativity(cfg)
    table_rows = []
    for (sig, ident), group in sorted(_group(rows, "signal", "identifier").items()):
        table_rows.append({"signal": sig, "identifier": ident, **_summary(group), **info.get(sig, {})})
    cols = [("signal", "signal"), ("identifier", "model"), ("median_ratio", "median cost ratio"),
            ("p25", "p25"), ("p75", "p75"), ("success_pct", "kept up %"), ("violations", "violations/run"),
            ("pe_order", "PE order"), ("log_det", "log det(Φ'Φ/n)"), ("failed", "failed")]
    print(f"signals: {cfg.controller} on models from {cfg.n_train} samples per signal, {cfg.plant} "
          f"({cfg.task}), {cfg.seeds} seeds\n")
    print(table(table_rows, cols))
    _signals_figure(table_rows, out / "signals.png")
    write_json(out / "results.json", {"config": dataclasses.asdict(cfg), "rows": table_rows})
    print(f"\nresults and figures in {out}/")
    return table_rows


def _informativity(cfg) -> dict:
    """PE order and log det of the normalised information matrix of seed 0's training data per signal."""
    from ..data import informativity, stack_transitions
    from ..experiment import Experiment, collect_training_data
    out = {}
    for sig in cfg.signals:
        exp = Experiment(plant=cfg.plant, task=cfg.task, signal=sig, signal_options=cfg.signal_options.get(sig, {}),
                         n_train=cfg.n_train, identifier="dmdc", controller="mpc", seed=0)
        data = collect_training_data(exp)
        X, U, _ = stack_transitions(data)
        phi = np.hstack([X, U])
        sign, logdet = np.linalg.slogdet(phi.T @ phi / len(phi))
        out[sig] = {"pe_order": informativity(data).pe_order, "log_det": float(logdet) if sign > 0 else -math.inf}
    return out


def _signals_figure(rows, path):
    from ..plotting import _plt
    plt = _plt()
    idents = sorted({r["identifier"] for r in rows})
    sigs = list(dict.fromkeys(r["signal"] for r in rows))
    fig, ax = plt.subplots(figsize=(8, 4))
    width = 0.8 / max(len(idents), 1)
    for i, ident in enumerate(idents):
        vals = [next((r["median_ratio"] for r in rows if r["signal"] == s and r["identifier"] == ident), np.nan)
                for s in sigs]
        vals = [np.nan if v is None else min(v, 10.0) for v in vals]
        ax.bar(np.arange(len(sigs)) + i * width, vals, width, label=ident)
    ax.axhline(1.0, color="k", ls="--", lw=1, label="oracle")
    ax.set_xticks(np.arange(len(sigs)) + width * (len(idents) - 1) / 2, sigs)
    ax.set_ylabel("median closed-loop cost ratio (capped at 10)")
    ax.set_xlabel("excitation signal")
    ax.set_yscale("log")
    ax.legend(fontsize="small")
    ax.grid(alpha=0.3, axis="y", which="both")
    ax.set_title("which signal makes a model good enough for control")
    fig.tight_layout()
    _save(fig, path)


# --- data efficiency ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class DataEfficiencyConfig:
    """Closed-loop cost ratio against training length, per identification method."""

    plant: str = "pendulum"
    task: str = "pendulum_hard"
    signal: str = "prbs"
    identifiers: list[str] = field(default_factory=lambda: ["sindyc", "dmdc", "edmdc", "mlp", "residual"])
    controller: str = "nmpc"
    n_train: list[int] = field(default_factory=lambda: [30, 60, 120, 250, 500, 1000])
    n_steps: int = 250
    seeds: int | list[int] = 3


def run_data_efficiency(argv=None):
    p = parser("idcontrol run data_efficiency", "closed-loop cost ratio against training length")
    args = p.parse_args(argv)
    cfg = resolve_config(DataEfficiencyConfig(), args, smoke_overrides={"seeds": 2, "n_steps": 60,
                                                                        "n_train": [40, 200],
                                                                        "identifiers": ["dmdc", "sindyc"]})
    out = Path(args.out) if args.out else default_out("data_efficiency")
    rows = _grid(cfg, out, args.workers or 2, name="data efficiency", signals=(cfg.signal,),
                 identifiers=tuple(cfg.identifiers), controllers=(cfg.controller,),
                 n_train=tuple(cfg.n_train))
    table_rows = []
    for (ident, n), group in sorted(_group(rows, "identifier", "n_train").items()):
        table_rows.append({"identifier": ident, "n_train": n, **_summary(group)})
    cols = [("identifier", "model"), ("n_train", "samples"), ("median_ratio", "median cost ratio"), ("p25", "p25"),
            ("p75", "p75"), ("success_pct", "kept up %"), ("failed", "failed")]
    print(f"data efficiency: {cfg.controller} on {cfg.plant} ({cfg.task}), {cfg.seeds} seeds\n")
    print(table(table_rows, cols))
    _efficiency_figure(table_rows, out / "data_efficiency.png", cfg)
    write_json(out / "results.json", {"config": dataclasses.asdict(cfg), "rows": table_rows})
    print(f"\nresults and figures in {out}/")
    return table_rows


def _efficiency_figure(rows, path, cfg):
    from ..plotting import _plt
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for ident in sorted({r["identifier"] for r in rows}):
        rs = sorted((r for r in rows if r["identifier"] == ident), key=lambda r: r["n_train"])
        n = [r["n_train"] for r in rs]
        med = [np.nan if r["median_ratio"] is None else min(r["median_ratio"], 100.0) for r in rs]
        lo = [np.nan if r["p25"] is None else min(r["p25"], 100.0) for r in rs]
        hi = [np.nan if r["p75"] is None else min(r["p75"], 100.0) for r in rs]
        line, = ax.plot(n, med, "o-", label=ident)
        ax.fill_between(n, lo, hi, color=line.get_color(), alpha=0.15)
    ax.axhline(1.0, color="k", ls="--", lw=1, label="oracle")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("training samples")
    ax.set_ylabel("closed-loop cost ratio (median, band p25-p75)")
    ax.set_title(f"data efficiency: {cfg.controller} on {cfg.plant} ({cfg.task})")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize="small")
    fig.tight_layout()
    _save(fig, path)


# --- robustness ------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class RobustnessConfig:
    """Success rate (pole kept up) under measurement noise and plant parameter mismatch.

    A noise level is applied to the training data and in closed loop, as a fraction
    of each state's scale (``experiment.STATE_SCALES``); a mismatch changes the
    plant's parameters in closed loop only (the data is recorded on the nominal plant).
    """

    plant: str = "pendulum"
    task: str = "pendulum"
    signal: str = "prbs"
    identifiers: list[str] = field(default_factory=lambda: ["sindyc", "dmdc", "edmdc"])
    controllers: list[str] = field(default_factory=lambda: ["nmpc", "mpc"])
    noise_levels: list[float] = field(default_factory=lambda: [0.0, 0.01, 0.05])
    mismatch: list[dict] = field(default_factory=lambda: [
        {"masspole": 0.13}, {"masspole": 0.07}, {"length": 1.3}, {"length": 0.7}])
    n_train: int = 1000
    n_steps: int = 250
    seeds: int | list[int] = 20


def _mismatch_name(m: dict) -> str:
    from ..envs import PendulumParams, CartParams
    defaults = {**dataclasses.asdict(CartParams()), **dataclasses.asdict(PendulumParams())}
    parts = []
    for k, v in m.items():
        base = defaults.get(k)
        parts.append(f"{k} {100 * (v / base - 1):+.0f}%" if base else f"{k}={v}")
    return ", ".join(parts)


def run_robustness(argv=None):
    p = parser("idcontrol run robustness", "success rate under noise and parameter mismatch")
    args = p.parse_args(argv)
    cfg = resolve_config(RobustnessConfig(), args, smoke_overrides={
        "seeds": 2, "n_steps": 60, "n_train": 400, "identifiers": ["sindyc"], "controllers": ["nmpc"],
        "noise_levels": [0.0, 0.01], "mismatch": [{"masspole": 0.13}]})
    out = Path(args.out) if args.out else default_out("robustness")
    conditions = [{"name": f"noise {lvl:g}", "train_noise": lvl, "noise": lvl} for lvl in cfg.noise_levels]
    conditions += [{"name": _mismatch_name(m), "mismatch": m} for m in cfg.mismatch]
    rows = _grid(cfg, out, args.workers or 2, name="robustness", signals=(cfg.signal,),
                 identifiers=tuple(cfg.identifiers), controllers=tuple(cfg.controllers),
                 conditions=tuple(conditions), plant_extra={"n_train": cfg.n_train})
    table_rows = []
    for (ident, ctrl, cond), group in _group(rows, "identifier", "controller", "condition").items():
        table_rows.append({"identifier": ident, "controller": ctrl, "condition": cond, **_summary(group)})
    order = {c["name"]: i for i, c in enumerate(conditions)}
    table_rows.sort(key=lambda r: (r["identifier"], r["controller"], order.get(r["condition"], 99)))
    cols = [("identifier", "model"), ("controller", "controller"), ("condition", "condition"), ("n", "runs"),
            ("success_pct", "kept up %"), ("median_ratio", "median cost ratio"), ("failed", "failed")]
    print(f"robustness: {cfg.plant} ({cfg.task}), {cfg.seeds} seeds per condition; success = pole kept up\n")
    print(table(table_rows, cols))
    breaks = _breaking_points(table_rows, conditions)
    if breaks:
        print("\nwhere each method breaks (success < 95 %):")
        for line in breaks:
            print("  " + line)
    _robustness_figure(table_rows, conditions, out / "robustness.png")
    write_json(out / "results.json", {"config": dataclasses.asdict(cfg), "rows": table_rows, "breaks": breaks})
    print(f"\nresults and figures in {out}/")
    return table_rows


def _breaking_points(rows, conditions):
    lines = []
    for (ident, ctrl), group in _group(rows, "identifier", "controller").items():
        bad = [r["condition"] for r in group if r["success_pct"] is not None and r["success_pct"] < 95]
        lines.append(f"{ident} + {ctrl}: " + (", ".join(bad) if bad else "holds (>= 95 %) in every condition"))
    return lines


def _robustness_figure(rows, conditions, path):
    from ..plotting import _plt
    plt = _plt()
    combos = sorted({(r["identifier"], r["controller"]) for r in rows})
    names = [c["name"] for c in conditions]
    grid = np.full((len(combos), len(names)), np.nan)
    for r in rows:
        grid[combos.index((r["identifier"], r["controller"])), names.index(r["condition"])] = r["success_pct"]
    fig, ax = plt.subplots(figsize=(1.3 * len(names) + 2.5, 0.55 * len(combos) + 1.6))
    im = ax.imshow(grid, vmin=0, vmax=100, cmap="RdYlGn", aspect="auto")
    for i in range(len(combos)):
        for j in range(len(names)):
            if np.isfinite(grid[i, j]):
                ax.text(j, i, f"{grid[i, j]:.0f}", ha="center", va="center", fontsize=9)
    ax.set_xticks(range(len(names)), names, rotation=30, ha="right")
    ax.set_yticks(range(len(combos)), [f"{a} + {b}" for a, b in combos])
    fig.colorbar(im, ax=ax, label="pole kept up [% of runs]")
    ax.set_title("robustness: success rate per condition")
    fig.tight_layout()
    _save(fig, path)
