"""The second ratio of a cell: its cost against the best controller on the true model for the same closed loop.

The cost ratio of a cell (:attr:`~idcontrol.results.CellResult.cost_ratio`) compares it with
the same controller kind on the true model; the absolute ratio
(:attr:`~idcontrol.results.CellResult.absolute_ratio`) with the cheapest oracle of the grid
that ran the same closed loop (:func:`closed_loop_group`), so controller kinds are
comparable.  It depends on the other rows, so it is computed when a store is loaded
(:func:`with_absolute_ratios`), never stored.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np

from ..experiment import Experiment
from .cell import CellResult

__all__ = ["closed_loop_group", "with_absolute_ratios"]


def closed_loop_group(exp: Experiment) -> tuple:
    """What two runs must share to be compared in closed loop, the controller aside.

    The plant, task, initial state, closed-loop noise, plant mismatch, number of steps
    and seed: a cell and every oracle with the same group ran the same closed loop.
    """
    return (exp.plant, exp.task, exp.x0, float(exp.noise), json.dumps(exp.mismatch, sort_keys=True),
            exp.n_steps, exp.seed)


def with_absolute_ratios(rows: list[CellResult]) -> list[CellResult]:
    """The rows with :attr:`CellResult.absolute_ratio` filled in from the oracles among them.

    For each closed-loop group (:func:`closed_loop_group`) the reference is the cheapest
    oracle (a controller kind on the true model) that ran, did not terminate and kept
    every state bound; a row's absolute ratio is its cost divided by that oracle's
    (``inf`` for a row that failed or terminated; None when the group has no such
    oracle).  Horizon-check rows are left as they are.
    """
    best: dict[tuple, CellResult] = {}
    for r in rows:
        if r.role == "oracle" and r.ok and not r.terminated and r.success and np.isfinite(r.cost):
            g = closed_loop_group(r.experiment)
            if g not in best or r.cost < best[g].cost:
                best[g] = r
    out = []
    for r in rows:
        if r.role == "horizon_check":
            out.append(r)
            continue
        b = best.get(closed_loop_group(r.experiment))
        if b is None:
            value = None
        elif not r.ok or r.terminated:
            value = math.inf
        else:
            value = float(r.cost) / float(b.cost) if b.cost > 0 else math.nan
        out.append(dataclasses.replace(r, absolute_ratio=value, absolute_oracle=None if b is None else b.controller))
    return out
