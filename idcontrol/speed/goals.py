"""The goals of the speed work (issue 15), evaluated on ratios measured in the run, never on absolute times."""

from __future__ import annotations

import numpy as np

from .records import Goal

#: the linear MPC goal: idcontrol's step at most this many times the bare condensed DAQP solve (median, p95)
MPC_TARGETS = (2.0, 3.0)
#: the NMPC goals: the fast mode at least this many times faster than the hand-written IPOPT NLP, do-mpc
NMPC_TARGETS = (3.0, 5.0)
#: the benchmark goal: the default grid on 2 workers in at most this many seconds
GRID_TARGET_S = 180.0
#: the DeePC goals: closed-loop cost at most this times deepctools' on equal settings; deepctools' step (CPU, median)
#: at least this many times idcontrol's
DEEPC_COST_TARGET, DEEPC_TIME_TARGET = 1.01, 10.0


def goal(name, task, measured, target, at_least, detail="", states="") -> Goal:
    """A :class:`Goal`: ``measured`` against ``target`` (at least / at most); unmeasured when not positive."""
    if measured is None or not np.isfinite(measured) or measured <= 0:
        return Goal(name, task, None, target, at_least, None, None, detail or "not measured", states)
    margin = measured / target if at_least else target / measured
    return Goal(name, task, float(measured), float(target), at_least, bool(margin >= 1), float(margin), detail,
                states)


def _states(noise, kind) -> str:
    return f"{'noise-free' if noise == 0 else f'{noise:.0%} noise'}, {kind}"


def goals(extras: dict, grids) -> list[Goal]:
    """Every goal, from the sections' ratios (``extras``: section -> (task, noise) -> ratios) and the grid times."""
    found = []
    for (task, noise), e in extras.get("linear", {}).items():
        ref = "bare condensed DAQP (near-limit reference)"
        # the goal is the default's and the near-limit variant's; the explicit OSQP row is a reference, not a goal
        for label in [k for k in e if k.startswith("idcontrol mpc") and "qp_solver=osqp" not in k]:
            for kind in ("transient", "all"):
                med, p95 = e[label].get(kind, (None, None)) if ref in e else (None, None)
                why = "" if ref in e else "the bare DAQP solve was not measured (daqp not installed)"
                for stat, value, target in (("median", med, MPC_TARGETS[0]), ("p95", p95, MPC_TARGETS[1])):
                    found.append(goal(f"{label} / bare condensed DAQP ({stat})", task, value, target, False, why,
                                      _states(noise, kind)))
    for (task, noise), e in extras.get("nmpc", {}).items():
        table = e["table"]
        fast = e["fast"]
        for kind in ("all",):
            for other, target, what in ((e["hand"], NMPC_TARGETS[0], "hand-written IPOPT NLP"),
                                        (e["dompc"], NMPC_TARGETS[1], "do-mpc, same options")):
                for stat, i in (("median", 0), ("p95", 1)):
                    name = f"NMPC fast mode: {what} / fast mode ({stat})"
                    if fast is None:
                        found.append(goal(name, task, None, target, True, "no fast NMPC mode in this build",
                                          _states(noise, kind)))
                    elif other is None:
                        found.append(goal(name, task, None, target, True, e["missing"], _states(noise, kind)))
                    else:
                        r = table.get(other, {}).get(kind)
                        found.append(goal(name, task, None if r is None else r[i], target, True, "",
                                          _states(noise, kind)))
    for (case, _), e in extras.get("deepc", {}).items():
        if "cost_ratio" not in e:
            continue
        found.append(goal("DeePC closed-loop cost / deepctools' (same data, horizon, T_ini, weights, regularisation)",
                          case, e["cost_ratio"], DEEPC_COST_TARGET, False, states="closed loop, noise-free"))
        for stat in ("median", "p95"):
            found.append(goal(f"deepctools step / idcontrol deepc step (CPU, {stat})", case, e[f"time_{stat}"],
                              DEEPC_TIME_TARGET, True, states="closed loop, noise-free"))
    for g in grids:
        if g.grid == "default" and g.workers == 2:
            found.append(goal("benchmark default grid on 2 workers, wall [s]", "default grid", g.wall_s, GRID_TARGET_S,
                              False, f"{g.n_computed} cells computed"))
    return found
