"""The goals of the speed work, evaluated on ratios measured in the run (never on absolute times)."""

from __future__ import annotations

import numpy as np

from .passes import plant_of
from .records import Goal


def goal(name, task, measured, target, at_least, detail="") -> Goal:
    """A :class:`Goal`: ``measured`` against ``target`` (at least / at most); unmeasured when not positive."""
    if measured is None or not np.isfinite(measured) or measured <= 0:
        return Goal(name, task, None, target, at_least, None, None, detail or "not measured")
    margin = measured / target if at_least else target / measured
    return Goal(name, task, float(measured), float(target), at_least, bool(margin >= 1), float(margin), detail)


def goals(extras: dict, grids) -> list[Goal]:
    """Every goal, from the sections' ratios (``extras``: section -> task -> ratios) and the grid times."""
    found = []
    for task, e in extras.get("linear", {}).items():
        found.append(goal("linear MPC step: python-control / idcontrol (median)", task, e["pc_ratio"], 100, True,
                           f"on the {task} states python-control solved"))
        found.append(goal("linear MPC step: naive OSQP rebuild / idcontrol (median)", task, e["naive_ratio"], 3,
                           True))
        found.append(goal("linear MPC step: idcontrol act / OSQP's own time (median per step)", task,
                           e["overhead_ratio"], 2, False, f"Python overhead {e['overhead_ms']:.3f} ms a step"))
    for task, e in extras.get("nmpc", {}).items():
        if "dompc_ratio" in e:
            found.append(goal("NMPC step: do-mpc / idcontrol (median)", task, e["dompc_ratio"], 3, True,
                               "idcontrol's default solver, IPOPT, as do-mpc's"))
            found.append(goal("NMPC step: do-mpc / idcontrol solver='sqpmethod' (median)", task,
                               e["dompc_sqp_ratio"], 3, True, "the SQP option"))
        else:
            for name in ("NMPC step: do-mpc / idcontrol (median)",
                         "NMPC step: do-mpc / idcontrol solver='sqpmethod' (median)"):
                found.append(goal(name, task, None, 3, True, e["dompc_missing"]))
        if plant_of(task) == "pendulum":
            found.append(goal("NMPC step p95 / control period", task, e["ipopt_p95_ms"] / e["dt_ms"], 0.25, False,
                               f"IPOPT: p95 {e['ipopt_p95_ms']:.2f} ms wall ({e['ipopt_cpu_p95_ms']:.2f} ms CPU) "
                               f"against a {e['dt_ms']:.0f} ms period"))
    if len(grids) >= 2:
        base = grids[0]
        for g in grids[1:]:
            found.append(goal(f"benchmark grid: {base.workers} / {g.workers} workers (wall)", g.grid,
                               base.wall_s / g.wall_s, 1.7 if (base.workers, g.workers) == (1, 2) else 1.0, True,
                               f"{base.wall_s:.1f} s against {g.wall_s:.1f} s, {g.n_computed} cells"))
    return found
