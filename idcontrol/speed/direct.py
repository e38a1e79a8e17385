"""The direct-control section of a speed run: idcontrol's ``"deepc"`` against deepctools, closed loop side by side.

Each case is one closed loop per peer on the same plant from the same start: the same
recorded trajectory, horizon, ``T_ini``, weights (a block-diagonal ``W``: the task's ``P``
on the last output, deepctools' form), regularisation (``lambda_g``, ``lambda_y``; no
projection regulariser, which deepctools does not have) and targets.  Every ``act`` is
timed by :class:`Timed` the same way (wall clock and the thread's CPU time), the
closed-loop costs are compared, and the applied inputs of each peer against
idcontrol's along the loop (the same problem solved at every step gives the same loop).

* ``cart_tracking``: the cart preset, 300 noise-free PRBS samples (amplitude 3 N: no wall,
  no speed clip, the data stay linear), ``T_ini = 1``, ``lambda_g = 1e-3``, ``lambda_y = 1e5``.
* ``deepctools_tutorial``: the plant of deepctools' own tutorial, its linear part
  ``y+ = -0.5 y + u`` (the tutorial's ``y(t) = 4 y(t-1) u(t-1) - 0.5 y(t-1) + 2 u(t-1) u(t)
  + u(t)`` without its products), its input bound 0.08, weights ``Q = 100``, ``R = 0.5``,
  ``lambda_g = 10``, ``lambda_y = 2``, set point ``u_s = 0.045`` (``y_s = 0.03``), its data
  generator (Gaussian inputs, standard deviation 0.1, clipped), 200 samples, horizon 10.
* ``pendulum_tracking`` (idcontrol alone: deepctools would solve an NLP in 970
  variables every step): the step time at ``T = 1000`` samples (closed-loop excited,
  measurement noise 0.01 of the state scales) and a horizon of 30, DeePC's defaults.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..closed_loop import run_closed_loop
from ..control import TASKS, controller_class, make_controller
from ..data import collect
from ..envs import make_env
from ..envs.linear import LinearEnv
from ..experiment import Experiment, collect_training_data
from ..signals import PRBS
from ..task import Task
from .config import DIRECT_CASES
from .passes import options_text
from .peers.deepctools import DeepcTools, deepctools_available
from .peers.exact_deepc import exact_deepc
from .peers.hand_nlp import ipopt_settings
from .records import PeerRecord, make_timing, same_answer

SECTION = "DeePC"
#: the peer the costs and times are compared with
REFERENCE = "deepctools (idcontrol's IPOPT options)"
#: the reference every peer's inputs are checked against
EXACT = "exact DeePC problem in g (DAQP)"
#: steps of each loop checked against the exact solution (evenly spaced)
N_CHECKED = 20


@dataclass(frozen=True)
class DirectCost:
    """The closed-loop cost of one peer of one case, beside deepctools'.

    ``ratio`` is this peer's cost over deepctools' (same IPOPT options as every peer),
    None where deepctools was not run.
    """

    case: str
    controller: str
    n_steps: int
    cost: float
    ratio: float | None
    failures: int
    terminated: bool


@dataclass(frozen=True)
class Case:
    """One case: the plant, the task, the data, the start and the controller's options."""

    name: str
    make_env: object
    task: Task
    data: object
    x0: tuple
    options: dict
    deepctools: bool


class Timed:
    """A controller whose every ``act`` is timed: wall clock and the calling thread's CPU time.

    Outside the timing it keeps what each step solved (``last_problem()`` of the controller,
    where it has one), for the exact-answer check."""

    def __init__(self, ctrl):
        self.ctrl = ctrl
        self.wall, self.cpu, self.problems = [], [], []

    @property
    def name(self):
        return getattr(self.ctrl, "name", type(self.ctrl).__name__)

    @property
    def last_info(self):
        return getattr(self.ctrl, "last_info", None)

    def reset(self):
        self.ctrl.reset()
        self.wall, self.cpu, self.problems = [], [], []

    def act(self, y):
        w, c = time.perf_counter(), time.thread_time()
        u = self.ctrl.act(y)
        self.cpu.append(time.thread_time() - c)
        self.wall.append(time.perf_counter() - w)
        self.problems.append(self.ctrl.last_problem())
        return u


def direct_case(name: str, seed: int = 0) -> Case:
    """The case ``name`` of :data:`DIRECT_CASES`."""
    if name == "cart_tracking":
        task = TASKS["cart_tracking"]()
        data = collect(make_env("cart"), PRBS(amplitude=3.0), n_steps=300, seed=seed)
        return Case(name, lambda: make_env("cart"), task.with_(P=task.Q), data, (2.5, 0.0),
                    dict(T_ini=1, lambda_g=1e-3, lambda_y=1e5, lambda_proj=0.0), True)
    if name == "deepctools_tutorial":
        def env():
            return LinearEnv([[-0.5]], [[1.0]], dt=1.0, u_min=-0.08, u_max=0.08, state_names=("y",),
                             input_names=("u",))
        rng = np.random.default_rng(seed)
        data = collect(env(), lambda x, k: np.clip(rng.normal(0.0, 0.1, 1), -0.08, 0.08), n_steps=200, seed=seed)
        task = Task(x_ref=[0.045 / 1.5], u_ref=[0.045], Q=[[100.0]], R=[[0.5]], P=[[100.0]], u_min=[-0.08],
                    u_max=[0.08], horizon=10, name="deepctools_tutorial")
        return Case(name, env, task, data, (0.0,), dict(T_ini=1, lambda_g=10.0, lambda_y=2.0, lambda_proj=0.0), True)
    if name == "pendulum_tracking":
        task = TASKS["pendulum_tracking"](horizon=30)
        exp = Experiment(plant="pendulum", task="pendulum_tracking", n_train=1000, train_noise=0.01, seed=seed)
        return Case(name, lambda: make_env("pendulum", max_steps=1000), task, collect_training_data(exp)[0],
                    tuple(task.x0.tolist()), {}, False)
    raise ValueError(f"unknown DeePC case {name!r}; expected one of {DIRECT_CASES}")


def direct_section(cfg, name: str, log):
    """One case: every peer's closed loop, timed.  Returns ``(timings, checks, peers, costs, ratios, notes)``.

    As in the other sections every pass -- one untimed warm-up, then ``cfg.repeats`` timed --
    builds every peer afresh and runs its whole closed loop (the peers one after the
    other, in alternating order from pass to pass); the times are pooled over the timed
    passes, the costs and the checks are those of the first timed pass.  Each peer's
    applied inputs are checked against the exact solution of the full DeePC problem at
    the windows and targets of its own loop (:func:`~idcontrol.speed.peers.exact_deepc.exact_deepc`,
    at up to :data:`N_CHECKED` steps of the loop).
    """
    case = direct_case(name, cfg.seed)
    n = cfg.deepc_steps
    log(f"DeePC, {name}: {n} closed-loop steps per peer and pass")
    notes = []
    ctrl = make_controller("deepc", case.data, case.task, **case.options)      # the problem every peer solves
    builders = [("idcontrol deepc", lambda: make_controller("deepc", case.data, case.task, **case.options),
                 options_text(ctrl.options))]
    missing = deepctools_available() if case.deepctools else ""
    if missing:
        notes.append(missing)
    elif case.deepctools:
        same = ipopt_settings(controller_class("nmpc").Options())
        for label, opts in ((REFERENCE, same), ("deepctools (IPOPT defaults)", None)):
            builders.append((label, lambda opts=opts: DeepcTools(ctrl, case.data, opts),
                             options_text(DeepcTools.nlp_options(opts)) + "; " + _same_as(ctrl)))
    rec = {label: dict(wall=[], cpu=[], build=[], ids=[], first=None) for label, _, _ in builders}
    alive = []
    for rep in range(cfg.repeats + 1):                 # pass 0 warms up (not timed)
        for label, build, _ in (builders if rep % 2 else builders[::-1]):
            t0 = time.perf_counter()
            timed = Timed(build())
            r = rec[label]
            r["build"].append(time.perf_counter() - t0)
            r["ids"].append(id(timed.ctrl))
            alive.append(timed)
            res = run_closed_loop(case.make_env(), timed, case.task, n_steps=n, seed=cfg.seed, x0=case.x0)
            if rep >= 1:
                r["wall"] += timed.wall
                r["cpu"] += timed.cpu
            if rep == 1:
                r["first"] = (res, list(timed.problems))
    ref_cost = rec[REFERENCE]["first"][0].cost if REFERENCE in rec else None
    timings, costs, records, checks = [], [], [], []
    u_range = np.where(np.isfinite(case.task.u_max - case.task.u_min), case.task.u_max - case.task.u_min, 1.0)
    W, lam = ctrl.output_weight(), tuple(ctrl.regularisation[k] for k in ("lambda_g", "lambda_y", "lambda_proj"))
    for label, _, text in builders:
        r = rec[label]
        res, problems = r["first"]
        infos = [i for i in res.step_info if i is not None]
        fails = sum(not _ok(i) for i in infos)
        timings.append(make_timing(SECTION, name, label, r["wall"], r["cpu"],
                                   iters=[getattr(i, "iterations", None) for i in infos], build=r["build"][1:],
                                   failures=fails))
        costs.append(DirectCost(case=name, controller=label, n_steps=len(res.u), cost=float(res.cost),
                                ratio=None if ref_cost is None else float(res.cost / ref_cost), failures=fails,
                                terminated=bool(res.terminated)))
        records.append(PeerRecord(section=SECTION, task=name, noise=0.0, controller=label, options=text,
                                  object_ids=tuple(r["ids"])))
        steps = np.unique(np.linspace(0, len(res.u) - 1, min(N_CHECKED, len(res.u))).astype(int))
        exact = [exact_deepc(ctrl.data, case.task, W, lam, *problems[k], ctrl.options.slack_l1,
                             ctrl.options.slack_l2)[0] for k in steps]
        checks.append(same_answer(SECTION, name, label, EXACT, res.u[steps], np.array(exact), u_range))
    ratios = {}
    own = rec["idcontrol deepc"]
    if ref_cost is not None:
        other = rec[REFERENCE]
        ratios = {"cost_ratio": float(own["first"][0].cost / ref_cost),
                  "time_median": float(np.median(other["cpu"]) / np.median(own["cpu"])),
                  "time_p95": float(np.percentile(other["cpu"], 95) / np.percentile(own["cpu"], 95))}
    else:
        ratios = {"cpu_median_ms": float(np.median(own["cpu"]) * 1e3),
                  "cpu_p95_ms": float(np.percentile(own["cpu"], 95) * 1e3), "n_col": ctrl.data.n_col,
                  "horizon": ctrl.data.N}
    return timings, checks, records, costs, ratios, notes


def _same_as(ctrl) -> str:
    d, lam = ctrl.data, ctrl.regularisation
    return (f"the data, horizon N={d.N}, T_ini={d.T_ini}, lambda_g={lam['lambda_g']:g}, lambda_y={lam['lambda_y']:g}, "
            f"weights and targets of idcontrol deepc")


def _ok(info) -> bool:
    if hasattr(info, "fallback"):
        return bool(info.success and info.fallback is None)
    return bool(getattr(info, "ok", True))
