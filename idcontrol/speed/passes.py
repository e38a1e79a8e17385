"""The timed passes: the closed-loop states, their kinds, and every peer run over them, built afresh each pass."""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..closed_loop import run_closed_loop
from ..control import make_controller
from ..envs import make_env, plant_spec, task_plant
from .config import NEAR_BOUND, NEAR_TARGET, STATE_KINDS


def clock():
    """(wall clock, thread CPU time) now."""
    return time.perf_counter(), time.thread_time()


def closed_loop_states(kind: str, model, task, task_name: str, n_states: int, seed: int, noise: float):
    """The states idcontrol's ``kind`` on the true model computed its inputs from, in order.

    The run starts from the task's start (``task.x0``).  With ``noise`` > 0 these are the
    noisy measurements the controller saw (Gaussian, ``noise`` times each state's scale, as
    ``Experiment.noise``), not the true states.
    """
    plant = task_plant(task_name)
    env = make_env(plant)
    n_x = env.unwrapped.n_x
    res = run_closed_loop(env, make_controller(kind, model, task), task, n_steps=n_states, seed=seed,
                          measurement_noise=noise * plant_spec(plant).state_scale(n_x))
    return np.array(res.y[:len(res.u)], dtype=float)


def input_range(task) -> np.ndarray:
    """``u_max - u_min`` per input (1 where unbounded): the scale of the same-answer check."""
    r = np.asarray(task.u_max - task.u_min, dtype=float)
    return np.where(np.isfinite(r) & (r > 0), r, 1.0)


def state_kinds(X, plans_u, plans_x, task, plant: str) -> dict[str, np.ndarray]:
    """Boolean masks over the states ``X``, one per kind of :data:`STATE_KINDS`.

    * ``"near target"``: every component within :data:`NEAR_TARGET` of its scale of ``x_ref``;
    * ``"transient"``: the states before the first one near the target;
    * ``"bounds active"``: the reference plan at that state (``plans_u`` (n, N, n_u),
      ``plans_x`` (n, N + 1, n_x), either may be None per state) has an input within
      :data:`NEAR_BOUND` of the input range of a bound, or a predicted state within
      :data:`NEAR_BOUND` of its scale of a finite state bound.
    """
    X = np.asarray(X, dtype=float)
    n = len(X)
    scale = plant_spec(plant).state_scale(X.shape[1])
    near = np.all(np.abs(X - task.x_ref) <= NEAR_TARGET * scale, axis=1)
    first = int(np.argmax(near)) if near.any() else n
    transient = np.arange(n) < first
    u_tol = NEAR_BOUND * input_range(task)
    active = np.zeros(n, dtype=bool)
    for k in range(n):
        pu = plans_u[k] if plans_u is not None else None
        px = plans_x[k] if plans_x is not None else None
        if pu is not None:
            pu = np.asarray(pu, dtype=float)
            active[k] |= bool(np.any((pu <= task.u_min + u_tol) | (pu >= task.u_max - u_tol)))
        if px is not None:
            px = np.asarray(px, dtype=float)[1:]
            tol = NEAR_BOUND * scale
            lo = np.isfinite(task.x_min) & np.any(px <= task.x_min + tol, axis=0)
            hi = np.isfinite(task.x_max) & np.any(px >= task.x_max - tol, axis=0)
            active[k] |= bool(np.any(lo | hi))
    masks = {"all": np.ones(n, dtype=bool), "transient": transient, "near target": near, "bounds active": active}
    return {k: masks[k] for k in STATE_KINDS}


@dataclass(frozen=True)
class PeerStep:
    """What one step of a peer returned besides its input.

    Attributes
    ----------
    ok : bool
        The solver reported success (for idcontrol: its answer was applied, no fallback).
    iterations : int or None
    solver_time : float or None
        The solver's own time, s.
    parts : tuple of (str, float)
        Named parts of the step's time, s (measured inside the step).
    plan_u, plan_x : ndarray or None
        The plan's inputs (N, n_u) and states (N + 1, n_x), where the peer has them.
    """

    ok: bool
    iterations: int | None = None
    solver_time: float | None = None
    parts: tuple = ()
    plan_u: np.ndarray | None = None
    plan_x: np.ndarray | None = None


@dataclass(frozen=True)
class Peer:
    """One compared solver: its label, the options it got, and how to build a fresh one.

    ``build()`` returns a new object with ``step(x) -> (u, PeerStep)``; it is called once
    per pass (the warm-up pass too), so nothing a solver learns in one pass (warm start,
    adapted step size, factorisations) reaches the next.  ``after(obj, k)``, if given, is
    called after step ``k`` of the first timed pass, outside the timing (to read the QP
    a controller solved, say).
    """

    label: str
    options: str
    build: Callable[[], object]
    after: Callable | None = None


@dataclass
class Record:
    """What one peer did over the timed passes."""

    wall: list = dataclasses.field(default_factory=list)       # s, per timed pass: list over the states
    cpu: list = dataclasses.field(default_factory=list)
    steps: list = dataclasses.field(default_factory=list)      # PeerStep, per timed pass: list over the states
    build: list = dataclasses.field(default_factory=list)      # s, construction time of every pass
    ids: list = dataclasses.field(default_factory=list)        # id() of every pass's object
    u: list = dataclasses.field(default_factory=list)          # first inputs of the first timed pass

    def pooled(self, mask=None):
        """(wall, cpu, steps) of every timed step, passes pooled, at the states of ``mask``."""
        keep = (lambda seq: seq) if mask is None else (lambda seq: [v for v, m in zip(seq, mask) if m])
        wall = [w for p in self.wall for w in keep(p)]
        cpu = [c for p in self.cpu for c in keep(p)]
        steps = [s for p in self.steps for s in keep(p)]
        return wall, cpu, steps


def passes(peers: list[Peer], X, repeats: int) -> dict[str, Record]:
    """Run every peer over the states ``X`` in order, ``repeats`` timed passes after an untimed warm-up.

    Each pass builds every peer afresh (:attr:`Peer.build`, timed apart from the steps)
    and runs one over all the states, then the next (alternating the order from pass
    to pass), rather than interleaving them state by state: a solver that builds a new
    problem every step evicts the caches of one that keeps its problem, which a
    controller running alone in its loop does not suffer.  Every object stays alive
    until the passes end, so their ``id()`` are distinct.
    """
    rec = {p.label: Record() for p in peers}
    alive = []
    for rep in range(repeats + 1):               # pass 0 warms up (not timed)
        for peer in (peers if rep % 2 else peers[::-1]):
            r = rec[peer.label]
            t0 = time.perf_counter()
            obj = peer.build()
            r.build.append(time.perf_counter() - t0)
            r.ids.append(id(obj))
            alive.append(obj)
            walls, cpus, steps = [], [], []
            for k, x in enumerate(X):
                a, b = clock()
                u, info = obj.step(x)
                w, c = time.perf_counter() - a, time.thread_time() - b
                walls.append(w), cpus.append(c), steps.append(info)
                if rep == 1:
                    r.u.append(np.asarray(u, dtype=float).ravel())
                    if peer.after is not None:
                        peer.after(obj, k)
            if rep >= 1:
                r.wall.append(walls), r.cpu.append(cpus), r.steps.append(steps)
    return rec


class IdcontrolPeer:
    """An idcontrol controller as a peer: ``step`` is ``act``, the step record its ``last_info``."""

    def __init__(self, ctrl):
        self.ctrl = ctrl
        ctrl.reset()                              # a fresh controller: reset only starts its episode

    def step(self, x):
        u = self.ctrl.act(x)
        i = self.ctrl.last_info
        return u, PeerStep(ok=bool(i.success and i.fallback is None), iterations=i.iterations,
                           solver_time=i.solver_time, plan_u=i.predicted_u, plan_x=i.predicted_x)


def options_text(options) -> str:
    """``name=value, ...`` of a dict or an options dataclass (every field)."""
    if dataclasses.is_dataclass(options):
        options = {f.name: getattr(options, f.name) for f in dataclasses.fields(options)}
    return ", ".join(f"{k}={_short(v)}" for k, v in options.items()) or "(none)"


def _short(v) -> str:
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, dict):
        return "{" + (options_text(v) if v else "") + "}"
    return str(v)
