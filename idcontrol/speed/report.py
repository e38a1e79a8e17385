"""The Markdown of a speed run: ``speed.md`` is docs/speed.md as it is, the prose included.

The command and the machine first; what the run measures; then the goals; the
per-step times of each controller section (one row per peer and closed loop, columns
by kind of state); the peers and the options each got; the same-answer checks; where
the benchmark grid's time goes; fit times; notes.
"""

from __future__ import annotations

from ..scenarios.common import fmt, table
from .config import NEAR_TARGET, SAME_ANSWER_TOL


def _noise(v: float) -> str:
    return "noise-free" if v == 0 else f"{v:.0%} noise"


def _ms(v):
    return None if v is None else float(v)


def _about(cfg) -> str:
    """What the run measures and how it keeps the comparison fair (the prose of docs/speed.md)."""
    levels = " and ".join(_noise(v) for v in cfg.noise)
    return f"""\
## What it measures, and how the comparison is kept fair

Every controller solves the same problems: the states at which idcontrol's own controller of that kind, on the
true model, computed its inputs in closed loop from the task preset's start ({levels}; with noise, the noisy
measurements it saw), {cfg.n_states} per task.  They are solved in order, so that a warm start sees what it sees
in closed loop, and each peer is timed over all of them and over three kinds: the *transient* (before the loop
first comes within {NEAR_TARGET:.0%} of each state's scale of the target), *near the target*, and *bounds active*
(an input or a state bound active in the reference plan).  Every pass (one untimed warm-up, then {cfg.repeats}
timed) builds every peer afresh, so that nothing a solver learned in one pass (a warm start, OSQP's adapted step
size, do-mpc's last solution) helps it in the next; within a pass the peers run one after the other, in
alternating order from pass to pass.

- **Linear MPC** ({", ".join(cfg.linear_tasks)}): idcontrol's `mpc` (its defaults, and each QP solver it offers)
  against the **bare condensed DAQP solve** -- the same QP with the states eliminated, `daqp.Model` set up once,
  linear cost and bounds updated and solved each step from the previous active set, nothing else: the near-limit
  reference -- and the **naive rebuild**: the sparse QP assembled with scipy.sparse and OSQP set up and solved
  every step, its Python assembly and its OSQP time reported apart.
- **Nonlinear MPC** ({", ".join(cfg.nmpc_tasks)}): idcontrol's `nmpc` (IPOPT, and its fast mode where the
  controller has one) against the **same NLP written by hand** with `casadi.nlpsol` (idcontrol's IPOPT options and
  its shifted primal-dual warm start), **do-mpc** given those same options and that warm start, and do-mpc with
  **its own defaults**.
- **DeePC** ({", ".join(cfg.deepc_cases)}): idcontrol's `deepc` against **deepctools** (its Robust DeePC,
  CasADi + IPOPT, given idcontrol's IPOPT options, and IPOPT's defaults) in closed loop, {cfg.deepc_steps} steps
  each, on the same recorded trajectory, horizon, `T_ini`, weights, regularisation and targets: the costs side by
  side and the time of every step (wall clock and the thread's CPU time); `pendulum_tracking` times idcontrol alone
  at 1000 samples and a horizon of 30.
- **The benchmark grid** on {", ".join(str(w) for w in cfg.workers)} worker(s) in a fresh process, and where its
  time goes; **fit times** of the identification methods.

Every peer's first input is checked at every state against a reference -- the exact solution of the very QP the
controller solved (`ctrl.qp_data()`, by DAQP) for linear MPC, a tightly converged IPOPT solve (tol 1e-10) for
NMPC -- and must agree within {SAME_ANSWER_TOL:.0%} of the input range.  The goals are ratios from this run, never
absolute times.  python-control's MPC is no longer compared (about 2000 times slower with the same answers: no
longer a goal).  do-mpc and daqp are the optional `peers` extra (`pip install -e \".[peers]\"`).  Times are wall
clock per step in ms unless marked CPU; the run's `speed.json` has every number per peer and kind of state."""


def render_markdown(r) -> str:
    """The tables and the machine of the :class:`~idcontrol.speed.records.SpeedResult` ``r``, as Markdown."""
    m = r.machine
    v = m.get("versions", {})
    lines = ["# Speed against the peers", "",
             f"Measured with `{r.command}` in {r.wall_time:.0f} s on: {m.get('cpu')}, {m.get('usable_cpus')} usable of "
             f"{m.get('cpu_count')} CPUs, {m.get('platform')}, Python {m.get('python')}; "
             + ", ".join(f"{k} {v[k]}" for k in v if v[k]) + "."]
    la = (m.get("loadavg") or {}).get("start")
    if la:
        lines.append(f"Load average at the start: {la[0]:.2f} (1 min), {la[1]:.2f} (5 min).")
    lines += ["", _about(r.config)]
    if r.goals:
        rows = [{"goal": g.name, "task": g.task, "states": g.states, "measured": g.measured,
                 "target": f"{'>=' if g.at_least else '<='} {fmt(g.target)}", "verdict": g.verdict()} for g in r.goals]
        lines += ["", "## Goals (ratios from this run)", "",
                  table(rows, [("goal", "goal"), ("task", "task"), ("states", "states"), ("measured", "measured"),
                               ("target", "target"), ("verdict", "verdict")])]
    for section in ("linear MPC", "nonlinear MPC"):
        ts = [t for t in r.timings if t.section == section]
        if not ts:
            continue
        by = {}
        for t in ts:
            by.setdefault((t.task, t.noise, t.controller), {})[t.kind] = t
        rows = []
        for (task, noise, label), k in by.items():
            a = k["all"]
            parts = "; ".join(f"{name} {fmt(ms, 3)}" for name, ms in a.parts)
            rows.append({"task": task, "states": _noise(noise), "peer": label, "n": a.n,
                         "med": a.median_ms, "p95": a.p95_ms, "cpu": a.cpu_median_ms,
                         "tmed": _ms(getattr(k.get("transient"), "median_ms", None)),
                         "tp95": _ms(getattr(k.get("transient"), "p95_ms", None)),
                         "near": _ms(getattr(k.get("near target"), "median_ms", None)),
                         "bnd": _ms(getattr(k.get("bounds active"), "median_ms", None)),
                         "it": a.iterations_median, "build": a.build_ms, "fail": a.failures, "parts": parts or None})
        lines += ["", f"## {section}: per-step times (ms)", "",
                  table(rows, [("task", "task"), ("states", "states"), ("peer", "peer"), ("n", "steps"),
                               ("med", "median"), ("p95", "p95"), ("cpu", "CPU median"), ("tmed", "transient median"),
                               ("tp95", "transient p95"), ("near", "near target median"),
                               ("bnd", "bounds active median"), ("it", "iterations"), ("build", "build [ms]"),
                               ("fail", "failures"), ("parts", "parts (median ms)")])]
        counts = [k for k in r.kinds if k.section == section]
        if counts:
            lines += ["", "States of each kind: " + "; ".join(
                f"{k.task} {_noise(k.noise)}: " + ", ".join(f"{name} {c}" for name, c in k.counts) for k in counts)
                + ".  Transient: before the loop first comes within 5 % of each state's scale of the target; "
                  "bounds active: an input or state bound active in the reference plan."]
    if getattr(r, "direct", ()):
        tm = {(t.task, t.controller): t for t in r.timings if t.section == "DeePC" and t.kind == "all"}
        rows = []
        for c in r.direct:
            t = tm.get((c.case, c.controller))
            rows.append({"case": c.case, "peer": c.controller, "n": c.n_steps, "cost": c.cost, "ratio": c.ratio,
                         "med": t and t.median_ms, "p95": t and t.p95_ms, "cmed": t and t.cpu_median_ms,
                         "cp95": t and t.cpu_p95_ms, "it": t and t.iterations_median, "build": t and t.build_ms,
                         "fail": c.failures, "term": "yes" if c.terminated else "no"})
        lines += ["", "## DeePC against deepctools: closed loop side by side", "",
                  table(rows, [("case", "case"), ("peer", "peer"), ("n", "steps"), ("cost", "closed-loop cost"),
                               ("ratio", "cost / deepctools'"), ("med", "median [ms]"), ("p95", "p95 [ms]"),
                               ("cmed", "CPU median [ms]"), ("cp95", "CPU p95 [ms]"), ("it", "iterations"),
                               ("build", "build [ms]"), ("fail", "failures"), ("term", "terminated")])]
    if r.ratios:
        by = {}
        for q in r.ratios:
            by.setdefault((q.section, q.task, q.noise, q.peer, q.reference), {})[q.kind] = q
        rows = [{"section": sec, "task": task, "states": _noise(noise), "peer": peer, "reference": ref,
                 "m": k.get("all") and k["all"].median, "p": k.get("all") and k["all"].p95,
                 "tm": k.get("transient") and k["transient"].median, "tp": k.get("transient") and k["transient"].p95}
                for (sec, task, noise, peer, ref), k in by.items()]
        lines += ["", "## Step time over the reference peer's (same states)", "",
                  table(rows, [("section", "section"), ("task", "task"), ("states", "states"), ("peer", "peer"),
                               ("reference", "over"), ("m", "median"), ("p", "p95"), ("tm", "transient median"),
                               ("tp", "transient p95")])]
    if r.peers:
        seen, rows = set(), []
        for p in r.peers:
            key = (p.section, p.controller, p.options)
            if key not in seen:
                seen.add(key)
                rows.append({"section": p.section, "peer": p.controller, "options": p.options})
        lines += ["", "## The peers and the options each got", "",
                  table(rows, [("section", "section"), ("peer", "peer"), ("options", "options")])]
    if r.checks:
        bad = [c for c in r.checks if not c.passed]
        worst = max(r.checks, key=lambda c: c.max_du if c.max_du == c.max_du else float("inf"))
        lines += ["", f"## Same first input (max |du| / input range, must be <= {SAME_ANSWER_TOL:g})", "",
                  f"{len(r.checks) - len(bad)} of {len(r.checks)} checks passed; the largest difference is "
                  f"{fmt(worst.max_du, 3)} ({worst.a} against {worst.b}, {worst.task}, {_noise(worst.noise)})."]
        rows = [{"task": c.task, "states": _noise(c.noise), "peer": c.a, "reference": c.b, "n": c.n_states,
                 "du": c.max_du, "ok": "yes" if c.passed else "NO"} for c in r.checks]
        lines += ["", table(rows, [("task", "task"), ("states", "states"), ("peer", "peer"),
                                   ("reference", "reference"), ("n", "states solved"), ("du", "max |du|/range"),
                                   ("ok", "same")])]
    if r.grids:
        rows = [{"grid": g.grid, "command": g.command, "workers": g.workers, "wall": g.wall_s, "cells": g.n_computed}
                for g in r.grids]
        lines += ["", "## Benchmark grid (fresh store, no report)", "",
                  table(rows, [("grid", "grid"), ("command", "as"), ("workers", "workers"), ("wall", "wall [s]"),
                               ("cells", "rows computed")])]
    if r.phases:
        g = r.grids[-1]
        rows = [{"phase": p.phase, "s": p.seconds, "share": f"{p.share:.1%}", "source": p.source} for p in r.phases]
        lines += ["", f"Where the time of the grid {g.grid!r} on {g.workers} worker(s) goes "
                      f"({g.workers} x {g.wall_s:.1f} s = {g.workers * g.wall_s:.1f} worker-seconds):", "",
                  table(rows, [("phase", "phase"), ("s", "worker-seconds"), ("share", "share"), ("source", "from")]),
                  "", "Stored: the rows' own `fit_time`, per-step `solve_time` and `wall_time`; measured: one "
                      "instrumented re-run of a cell per (plant, identifier, controller) splits the rest of that "
                      "group's stored time."]
    if r.fits:
        sizes = sorted({f.n_samples for f in r.fits})
        by = {}
        for f in r.fits:
            by.setdefault((f.plant, f.method), {})[f.n_samples] = f.median_s
        rows = [{"plant": p, "method": mth, **{f"s{s}": d.get(s) for s in sizes}} for (p, mth), d in by.items()]
        lines += ["", f"## Fit time (s, median of {r.fits[0].repeats}; one-off imports excluded)", "",
                  table(rows, [("plant", "plant"), ("method", "method")] + [(f"s{s}", f"{s} samples") for s in sizes])]
    if r.notes:
        lines += ["", "## Notes", ""] + [f"- {note}" for note in r.notes]
    return "\n".join(lines)
