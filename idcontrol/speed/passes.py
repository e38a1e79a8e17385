"""The timed passes: the oracle's closed-loop states, and every controller run over them in turn."""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from ..closed_loop import run_closed_loop
from ..control import make_controller
from ..envs import make_env
from ..experiment import TASK_X0


def plant_of(task_name: str) -> str:
    """The plant a task preset runs on."""
    return "cart" if task_name.startswith("cart") else "pendulum"


def clock():
    """(wall clock, thread CPU time) now."""
    return time.perf_counter(), time.thread_time()


def oracle_states(kind: str, model, task, task_name: str, n_states: int, seed: int):
    """States at which idcontrol's ``kind`` on the true model computed its inputs, in order."""
    env = make_env(plant_of(task_name))
    res = run_closed_loop(env, make_controller(kind, model, task), task, n_steps=n_states, seed=seed,
                          x0=TASK_X0.get(task_name))
    return np.array(res.x[:len(res.u)], dtype=float)


def input_range(task) -> np.ndarray:
    """``u_max - u_min`` per input (1 where unbounded): the scale of the same-answer check."""
    r = np.asarray(task.u_max - task.u_min, dtype=float)
    return np.where(np.isfinite(r) & (r > 0), r, 1.0)


@dataclass
class Record:
    """What one controller did over the timed passes."""

    wall: list = dataclasses.field(default_factory=list)       # s, every timed step
    cpu: list = dataclasses.field(default_factory=list)
    infos: list = dataclasses.field(default_factory=list)      # step info of every timed step
    per_state: list = dataclasses.field(default_factory=list)  # wall times of state k over the passes
    u: list = dataclasses.field(default_factory=list)          # first inputs of the first timed pass
    first: list = dataclasses.field(default_factory=list)      # step infos of the first timed pass


def passes(runners: dict, X, repeats: int) -> dict[str, Record]:
    """Run every controller over the states ``X`` in order, ``repeats`` timed passes after a warm-up.

    ``runners`` maps a label to ``(reset, step)``, ``step(x) -> (u, info)``.  Each pass
    runs one controller over all the states, then the next (alternating the order from
    pass to pass), rather than interleaving them state by state: a solver that builds
    a new problem every step evicts the caches of the one that keeps its problem,
    which a controller running alone in its loop does not suffer (measured: 0.13 ms
    instead of 0.05 ms of Python overhead a step for the OSQP controller).
    """
    n = len(X)
    rec = {label: Record(per_state=[[] for _ in range(n)], u=[None] * n, first=[None] * n) for label in runners}
    labels = list(runners)
    for rep in range(repeats + 1):               # pass 0 warms up (not timed)
        for label in (labels if rep % 2 else labels[::-1]):
            reset, step = runners[label]
            r = rec[label]
            reset()
            for k, x in enumerate(X):
                a, b = clock()
                u, info = step(x)
                w, c = time.perf_counter() - a, time.thread_time() - b
                if rep >= 1:
                    r.wall.append(w), r.cpu.append(c), r.infos.append(info), r.per_state[k].append(w)
                if rep == 1:
                    r.u[k], r.first[k] = u, info
    return rec


def act(ctrl):
    """``(reset, step)`` of an idcontrol controller: the step info is its ``last_info``."""
    def step(x):
        u = ctrl.act(x)
        return u, ctrl.last_info
    return ctrl.reset, step


def no_reset():
    """The reset of a peer that has none."""
    pass

