"""The Markdown of a speed run: the per-step times, the same-answer checks, fit and grid times, the goals."""

from __future__ import annotations

from ..scenarios.common import fmt, table
from .config import SAME_ANSWER_TOL


def render_markdown(r) -> str:
    """The tables and the machine of the :class:`~idcontrol.speed.records.SpeedResult` ``r``, as Markdown."""
    m = r.machine
    v = m.get("versions", {})
    lines = [f"Machine: {m.get('cpu')}, {m.get('usable_cpus')} usable of {m.get('cpu_count')} CPUs, "
             f"{m.get('platform')}, Python {m.get('python')}; "
             + ", ".join(f"{k} {v[k]}" for k in v if v[k]) + "."]
    la = (m.get("loadavg") or {}).get("start")
    if la:
        lines.append(f"Load average at the start: {la[0]:.2f} (1 min), {la[1]:.2f} (5 min) on {m.get('cpu_count')} "
                     f"CPUs.")
    if r.timings:
        rows = []
        for t in r.timings:
            rows.append({"section": t.section, "task": t.task, "controller": t.controller, "n": t.n,
                         "med": t.median_ms, "p95": t.p95_ms, "cpu": t.cpu_median_ms,
                         "solver": t.solver_median_ms, "it": t.iterations_median, "build": t.build_s,
                         "fb": t.fallbacks + t.failures})
        lines += ["", "Per-step times (ms; wall clock unless marked CPU):", "",
                  table(rows, [("section", "section"), ("task", "task"), ("controller", "controller"),
                               ("n", "steps"), ("med", "median"), ("p95", "p95"), ("cpu", "CPU median"),
                               ("solver", "solver's own"), ("it", "iterations"), ("build", "build [s]"),
                               ("fb", "fallbacks/failures")])]
    if r.checks:
        rows = [{"task": c.task, "pair": f"{c.a} vs {c.b}", "n": c.n_states, "du": c.max_du,
                 "ok": "yes" if c.passed else "NO"} for c in r.checks]
        lines += ["", f"Same first input (max |du| / input range, must be <= {SAME_ANSWER_TOL:g}):", "",
                  table(rows, [("task", "task"), ("pair", "compared"), ("n", "states"), ("du", "max |du|/range"),
                               ("ok", "same")])]
    if r.fits:
        sizes = sorted({f.n_samples for f in r.fits})
        by = {}
        for f in r.fits:
            by.setdefault((f.plant, f.method), {})[f.n_samples] = f.median_s
        rows = [{"plant": p, "method": mth, **{f"s{s}": d.get(s) for s in sizes}} for (p, mth), d in by.items()]
        lines += ["", f"Fit time (s, median of {r.fits[0].repeats}; one-off imports excluded):", "",
                  table(rows, [("plant", "plant"), ("method", "method")] + [(f"s{s}", f"{s} samples") for s in sizes])]
    if r.grids:
        rows = [{"grid": g.grid, "workers": g.workers, "wall": g.wall_s, "cells": g.n_computed} for g in r.grids]
        lines += ["", "Benchmark grid (fresh store, no report):", "",
                  table(rows, [("grid", "grid"), ("workers", "workers"), ("wall", "wall [s]"), ("cells", "cells")])]
    if r.goals:
        rows = [{"goal": g.name, "task": g.task, "measured": g.measured,
                 "target": f"{'>=' if g.at_least else '<='} {fmt(g.target)}", "verdict": g.verdict()} for g in r.goals]
        lines += ["", "Goals (ratios from this run):", "",
                  table(rows, [("goal", "goal"), ("task", "task"), ("measured", "measured"), ("target", "target"),
                               ("verdict", "verdict")])]
    for note in r.notes:
        lines += ["", f"Note: {note}"]
    return "\n".join(lines)
