"""What the learning scenarios (``episodic``, ``online``, ``experiment_design``) share."""

from __future__ import annotations

import numpy as np

from ..control import TASKS

#: what one unit of measurement noise means on the pendulum: a scale per state (m, m/s, rad, rad/s)
STATE_SCALES = (3.0, 2.0, 0.42, 2.0)


def x0_of(cfg) -> tuple | None:
    """The config's initial state, else its task preset's start (``Task.x0``)."""
    if cfg.x0 is not None:
        return tuple(cfg.x0)
    x0 = TASKS[cfg.task]().x0
    return None if x0 is None else tuple(x0.tolist())


def fmt_changes(changes: dict) -> str:
    """``{"masspole": 0.2}`` -> ``"masspole = 0.2"``."""
    return ", ".join(f"{k} = {v:g}" if isinstance(v, (int, float)) else f"{k} = {v}" for k, v in changes.items())


def fmt_signal(name: str, options: dict) -> str:
    """``prbs(amplitude=0.5, min_hold=3)``, or ``none`` without options."""
    return f"{name}({fmt_changes(options).replace(' = ', '=')})" if options else "none"


def ratio(cost: float, oracle_cost: float) -> float:
    """``cost / oracle_cost``; ``inf`` for a run that diverged, nan without an oracle cost."""
    if not np.isfinite(cost):
        return float("inf")
    return float(cost / oracle_cost) if oracle_cost > 0 else float("nan")
