"""What the learning scenarios (``episodic``, ``online``, ``experiment_design``) share."""

from __future__ import annotations

import math

from ..verdict import cost_ratio


def fmt_changes(changes: dict) -> str:
    """``{"masspole": 0.2}`` -> ``"masspole = 0.2"``."""
    return ", ".join(f"{k} = {v:g}" if isinstance(v, (int, float)) else f"{k} = {v}" for k, v in changes.items())


def fmt_signal(name: str, options: dict) -> str:
    """``prbs(amplitude=0.5, min_hold=3)``, or ``none`` without options."""
    return f"{name}({fmt_changes(options).replace(' = ', '=')})" if options else "none"


def window_ratio(cost: float, oracle_cost: float) -> float:
    """The cost ratio of a run's cost over a window to the oracle's over the same window
    (:func:`idcontrol.verdict.cost_ratio`): a window cut short by a fall costs ``inf``."""
    return cost_ratio(cost, not math.isfinite(cost), oracle_cost, not math.isfinite(oracle_cost))
