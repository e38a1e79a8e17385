"""The sections of a speed run: linear MPC, nonlinear MPC, fit times, the benchmark grid."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from .. import benchmark as bm
from ..config import load_config
from ..control import TASKS, make_controller
from ..control._osqp import osqp_settings
from ..envs import make_env
from ..errors import IdcontrolError
from ..experiment import Experiment, collect_training_data
from ..models import identify
from .config import SpeedConfig
from .passes import act, clock, input_range, no_reset, oracle_states, passes, plant_of
from .peers import DoMPC, ExactQP, NaiveOSQP, PythonControlMPC, SparseQP, dompc_available
from .records import FitTiming, GridTiming, make_timing, same_answer


# --- section: linear MPC -------------------------------------------------------------------------------

def linear_section(cfg: SpeedConfig, task_name: str, log):
    """idcontrol's ``"mpc"`` against the naive OSQP rebuild, python-control and the exact QP on one task.

    Returns ``(timings, checks, ratios)``.
    """
    task = TASKS[task_name]()
    plant = plant_of(task_name)
    model = identify("true", plant=plant)
    X = oracle_states("mpc", model, task, task_name, cfg.n_states, cfg.seed)
    n = len(X)
    log(f"linear MPC, {task_name}: {n} oracle states")
    t0 = time.perf_counter()
    ctrl = make_controller("mpc", model, task)
    build_idc = time.perf_counter() - t0
    qp = SparseQP(ctrl)
    naive = NaiveOSQP(qp, osqp_settings(ctrl.options, "speed"))
    exact = ExactQP(qp)
    dt = float(make_env(plant).unwrapped.dt)
    t0 = time.perf_counter()
    pc = PythonControlMPC(ctrl, dt)
    build_pc = time.perf_counter() - t0

    rec = passes({"idc": act(ctrl), "naive": (no_reset, naive.step)}, X, cfg.repeats)
    idc, nv = rec["idc"], rec["naive"]
    u_idc, plans = idc.u, [i.predicted_u for i in idc.first]
    fb = sum(i.fallback is not None for i in idc.first)
    s_idc = [i.solver_time for i in idc.infos]
    # exact reference: every state once
    w_ex, c_ex, u_ex, ex_fail = [], [], [], 0
    for x in X:
        a, b = clock()
        ue, ok = exact.step(x)
        w_ex.append(time.perf_counter() - a), c_ex.append(time.thread_time() - b), u_ex.append(ue)
        ex_fail += not ok
    # python-control: a subset, warm-started from idcontrol's plan at the previous state
    sub = np.unique(np.linspace(1, n - 1, min(cfg.peer_states, n - 1)).round().astype(int))
    log(f"linear MPC, {task_name}: python-control on {len(sub)} states (seconds each)")
    w_pc, c_pc, u_pc, pc_fail = [], [], [], 0
    for k in sub:
        a, b = clock()
        up, ok = pc.step(X[k], plans[k - 1])
        w_pc.append(time.perf_counter() - a), c_pc.append(time.thread_time() - b), u_pc.append(up)
        pc_fail += not ok
    idc_sub = [float(np.median(idc.per_state[k])) for k in sub]

    sec = "linear MPC"
    timings = [
        make_timing(sec, task_name, "idcontrol mpc (OSQP, set up once)", idc.wall, idc.cpu, solver=s_idc,
                iters=[i.iterations for i in idc.infos], build=build_idc, fallbacks=fb),
        make_timing(sec, task_name, "naive OSQP (build + setup + solve every step)", nv.wall, nv.cpu,
                iters=[i["iterations"] for i in nv.infos], failures=sum(not i["ok"] for i in nv.first),
                note="same QP and OSQP settings, built with scipy.sparse each step"),
        make_timing(sec, task_name, "python-control MPC (OptimalControlProblem)", w_pc, c_pc, build=build_pc,
                failures=pc_fail, note=f"{len(sub)} of {n} states; warm-started from the shifted previous plan"),
        make_timing(sec, task_name, "exact QP (DAQP active set, reference)", w_ex, c_ex, failures=ex_fail,
                note="the same QP via casadi.conic; the reference of the answers"),
    ]
    u_range = input_range(task)
    checks = [
        same_answer(sec, task_name, "idcontrol mpc", "naive OSQP", u_idc, nv.u, u_range),
        same_answer(sec, task_name, "idcontrol mpc", "python-control", [u_idc[k] for k in sub], u_pc, u_range),
        same_answer(sec, task_name, "idcontrol mpc", "exact QP (DAQP)", u_idc, u_ex, u_range),
    ]
    overhead = np.asarray(idc.wall) / np.maximum(np.asarray(s_idc), 1e-12)
    extra = dict(pc_ratio=float(np.median(w_pc) / np.median(idc_sub)),
                 naive_ratio=float(np.median(nv.wall) / np.median(idc.wall)),
                 overhead_ratio=float(np.median(overhead)),
                 overhead_ms=float(np.median(np.asarray(idc.wall) - np.asarray(s_idc)) * 1e3),
                 idc_subset_median_ms=float(np.median(idc_sub) * 1e3))
    return timings, checks, extra


def nmpc_section(cfg: SpeedConfig, task_name: str, log):
    """idcontrol's ``"nmpc"`` (IPOPT and ``sqpmethod``) against do-mpc, when installed, on one task.

    Returns ``(timings, checks, ratios)``.
    """
    task = TASKS[task_name]()
    plant = plant_of(task_name)
    model = identify("true", plant=plant)
    X = oracle_states("nmpc", model, task, task_name, cfg.n_states, cfg.seed)
    n = len(X)
    dt = float(make_env(plant).unwrapped.dt)
    log(f"nonlinear MPC, {task_name}: {n} oracle states")
    ctrls = {}
    for label, opts in (("idcontrol nmpc (IPOPT)", {}), ("idcontrol nmpc (sqpmethod)", {"solver": "sqpmethod"})):
        t0 = time.perf_counter()
        ctrls[label] = (make_controller("nmpc", model, task, **opts), time.perf_counter() - t0)
    missing = dompc_available()
    dm = None
    if not missing:
        t0 = time.perf_counter()
        dm = DoMPC(ctrls["idcontrol nmpc (IPOPT)"][0], dt, X[0])
        build_dm = time.perf_counter() - t0
    runners = {label: act(c) for label, (c, _) in ctrls.items()}
    if dm is not None:
        runners["do-mpc"] = (no_reset, dm.step)     # do-mpc has no reset; it warm-starts from its last solution
    rec = passes(runners, X, cfg.repeats)
    sec = "nonlinear MPC"
    timings = [make_timing(sec, task_name, label, rec[label].wall, rec[label].cpu,
                       solver=[i.solver_time for i in rec[label].infos],
                       iters=[i.iterations for i in rec[label].infos], build=ctrls[label][1],
                       fallbacks=sum(i.fallback is not None for i in rec[label].first)) for label in ctrls]
    u_range = input_range(task)
    ipopt, sqp = rec["idcontrol nmpc (IPOPT)"], rec["idcontrol nmpc (sqpmethod)"]
    checks = [same_answer(sec, task_name, "idcontrol nmpc (IPOPT)", "idcontrol nmpc (sqpmethod)", ipopt.u, sqp.u,
                    u_range)]
    extra = dict(dt_ms=dt * 1e3, ipopt_p95_ms=float(np.percentile(ipopt.wall, 95) * 1e3),
                 ipopt_cpu_p95_ms=float(np.percentile(ipopt.cpu, 95) * 1e3),
                 sqp_ratio=float(np.median(ipopt.wall) / np.median(sqp.wall)),
                 sqp_p95_ms=float(np.percentile(sqp.wall, 95) * 1e3))
    if dm is not None:
        d = rec["do-mpc"]
        timings.append(make_timing(sec, task_name, "do-mpc MPC (IPOPT)", d.wall, d.cpu, build=build_dm,
                               failures=sum(not ok for ok in d.first),
                               note="same discrete model and horizon; do-mpc defaults"))
        checks.append(same_answer(sec, task_name, "idcontrol nmpc (IPOPT)", "do-mpc", ipopt.u, d.u, u_range))
        extra["dompc_ratio"] = float(np.median(d.wall) / np.median(ipopt.wall))
        extra["dompc_sqp_ratio"] = float(np.median(d.wall) / np.median(sqp.wall))
    else:
        extra["dompc_missing"] = missing
    return timings, checks, extra


# --- section: fit times --------------------------------------------------------------------------------

def fit_section(cfg: SpeedConfig, log):
    """Fit time of each identification method on each plant and data size."""
    fits = []
    for plant in cfg.fit_plants:
        task = "cart" if plant == "cart" else "pendulum"
        data = {}
        for size in sorted(set(cfg.fit_sizes) | {min(100, min(cfg.fit_sizes))}):
            episodes = max(1, size // 500)
            data[size] = (collect_training_data(Experiment(plant=plant, task=task, n_train=size,
                                                           n_episodes=episodes, seed=cfg.seed)), episodes)
        small = data[min(data)][0]
        for method in cfg.fit_methods:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                identify(method, small)          # one-off imports (pysindy, pykoopman/torch, sklearn) not timed
            for size in cfg.fit_sizes:
                trajs, episodes = data[size]
                times = []
                for _ in range(cfg.fit_repeats):
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")
                        t0 = time.perf_counter()
                        identify(method, trajs)
                        times.append(time.perf_counter() - t0)
                fits.append(FitTiming(plant=plant, method=method, n_samples=sum(t.n_steps for t in trajs),
                                      n_episodes=episodes, median_s=float(np.median(times)),
                                      min_s=float(np.min(times)), repeats=cfg.fit_repeats))
                log(f"fit {method} on {plant}, {size} samples: {np.median(times):.3g} s")
    return fits


# --- section: benchmark grid ---------------------------------------------------------------------------

def grid_config(name: str):
    """The benchmark grid named by ``SpeedConfig.grid`` ("smoke", "default", "tiny" or a TOML path)."""
    if name == "smoke":
        return bm.default_config(smoke=True)
    if name == "default":
        return bm.default_config()
    if name == "tiny":
        return bm.BenchmarkConfig(name="speed tiny grid", plants=("cart",), identifiers=("sindyc",),
                                  controllers=("lqr",), seeds=3, conditions=({"name": "nominal", "n_steps": 30,
                                                                              "n_train": 100},),
                                  evaluate=False, save_trajectories=False)
    return load_config(Path(name), bm.BenchmarkConfig)


_GRID_CHILD = """
import json, sys, time
t0 = time.perf_counter()
from idcontrol.benchmark import run_benchmark
from idcontrol.speed.sections import grid_config
run = run_benchmark(grid_config(sys.argv[1]), sys.argv[2], workers=int(sys.argv[3]), executor="process",
                    progress=False, report=False, command=sys.argv[4])
print(json.dumps({"wall_s": time.perf_counter() - t0, "n_cells": run.n_cells, "n_computed": run.n_computed,
                  "n_failed": run.n_failed}))
"""


def grid_section(cfg: SpeedConfig, out: Path, log):
    """Each worker count in a fresh Python process, as ``idcontrol benchmark --workers N`` would run.

    In this process every heavy module is already imported by the other sections, and
    ``run_benchmark`` runs one worker in-process: the 1-worker time would leave out the
    imports that the 2-worker run pays in each worker.  A fresh process per run makes
    both pay them, as a user's command does.  The time is ``run_benchmark``'s call in
    the child (interpreter start-up excluded), with a fresh store so every cell is
    computed and no report.
    """
    grid_config(cfg.grid)                       # a bad TOML grid fails here, with its own message
    grids = []
    for w in cfg.workers:
        where = out / f"benchmark-{w}-workers"
        if where.exists():
            shutil.rmtree(where)
        log(f"benchmark grid {cfg.grid!r} on {w} worker(s), in a fresh process")
        cmd = [sys.executable, "-c", _GRID_CHILD, cfg.grid, str(where), str(w),
               f"idcontrol speed (grid {cfg.grid}, {w} workers)"]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            tail = (proc.stderr.strip().splitlines() or ["(no output)"])[-1]
            raise IdcontrolError(f"speed: the benchmark run on {w} worker(s) failed: {tail}")
        doc = json.loads(proc.stdout.strip().splitlines()[-1])
        grids.append(GridTiming(grid=cfg.grid, workers=w, wall_s=float(doc["wall_s"]), n_cells=int(doc["n_cells"]),
                                n_computed=int(doc["n_computed"])))
    return grids

