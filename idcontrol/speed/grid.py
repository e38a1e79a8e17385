"""The benchmark grid of a speed run: its wall time per worker count, and where its time goes.

Where the time goes is read from the stored rows of the last run (each
:class:`~idcontrol.results.CellResult` has its ``fit_time``, ``wall_time`` and the
closed loop's per-step ``solve_time``) and, for what the rows do not store (the
controller's construction, the training and validation data), from one instrumented
re-run of a representative cell per group of cells (same plant, identifier and
controller), scaled to the group's stored time.
"""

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
from ..control import make_controller
from ..envs import make_env
from ..errors import IdcontrolError
from ..evaluation import evaluate_model
from ..experiment import _closed_loop, collect_training_data, collect_validation_data, make_task
from ..models import identify
from ..results import read_results
from .config import SpeedConfig
from .records import GridTiming, PhaseTime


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
from idcontrol.speed.grid import grid_config
run = run_benchmark(grid_config(sys.argv[1]), sys.argv[2], workers=int(sys.argv[3]), executor="process",
                    progress=False, report=False, command=sys.argv[4])
print(json.dumps({"wall_s": time.perf_counter() - t0, "n_cells": run.n_cells, "n_computed": run.n_computed,
                  "n_failed": run.n_failed}))
"""


def grid_section(cfg: SpeedConfig, out: Path, log):
    """Each worker count in a fresh Python process, as ``idcontrol benchmark --workers N`` would run.

    In this process every heavy module is already imported by the other sections, and
    ``run_benchmark`` runs one worker in-process: the 1-worker time would leave out the
    imports that a 2-worker run pays in each worker.  A fresh process per run makes
    both pay them, as a user's command does.  The time is ``run_benchmark``'s call in
    the child (interpreter start-up excluded), with a fresh store so every cell is
    computed and no report.

    Returns ``(grids, store)``: the timings and the folder of the last run.
    """
    grid_config(cfg.grid)                       # a bad TOML grid fails here, with its own message
    grids, where = [], None
    for w in cfg.workers:
        where = out / f"benchmark-{w}-workers"
        if where.exists():
            shutil.rmtree(where)
        log(f"benchmark grid {cfg.grid!r} on {w} worker(s), in a fresh process")
        command = f"idcontrol benchmark --workers {w}" + ("" if cfg.grid == "default" else f" (grid {cfg.grid})")
        cmd = [sys.executable, "-c", _GRID_CHILD, cfg.grid, str(where), str(w), f"idcontrol speed: {command}"]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            tail = (proc.stderr.strip().splitlines() or ["(no output)"])[-1]
            raise IdcontrolError(f"speed: the benchmark run on {w} worker(s) failed: {tail}")
        doc = json.loads(proc.stdout.strip().splitlines()[-1])
        grids.append(GridTiming(grid=cfg.grid, workers=w, wall_s=float(doc["wall_s"]), n_cells=int(doc["n_cells"]),
                                n_computed=int(doc["n_computed"]), command=command))
    return grids, where


def _group(row) -> tuple:
    return row.role, row.plant, row.identifier, row.controller


def _first_row_excess(rows, value=lambda r: r.wall_time or 0.0) -> dict[str, float]:
    """``{key: s}``: the one-off cost of the first row of each group in each worker (imports, first calls).

    That row's wall time less the median of the group's rows that were not first in
    their worker (none: no estimate, 0).
    """
    firsts: dict[tuple, object] = {}
    for r in sorted(rows, key=lambda r: r.started or 0.0):
        firsts.setdefault((r.worker or "", _group(r)), r)
    first_keys = {r.key for r in firsts.values()}
    later: dict[tuple, list] = {}
    for r in rows:
        if r.key not in first_keys:
            later.setdefault(_group(r), []).append(value(r))
    excess = {}
    for (_, group), r in firsts.items():
        if later.get(group):
            excess[r.key] = max(value(r) - float(np.median(later[group])), 0.0)
    return excess


def _act_seconds(row) -> float:
    st = row.solve_time
    return 0.0 if st is None else float(st.mean) * int(st.n)


def _profile(exp) -> dict[str, float]:
    """One cell run phase by phase, as ``run_experiment`` runs it (without its oracle), each phase timed (s)."""
    t = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t0 = time.perf_counter()
        if exp.identifier != "true":
            data = collect_training_data(exp)
            t["data"] = time.perf_counter() - t0
            t0 = time.perf_counter()
            model = identify(exp.identifier, data, **exp.identifier_options)
            t["fit"] = time.perf_counter() - t0
        else:
            model = identify("true", plant=make_env(exp.plant, **exp.mismatch))
            t["data"], t["fit"] = 0.0, time.perf_counter() - t0
        t["evaluation"] = 0.0
        t0 = time.perf_counter()
        task = make_task(exp)
        ctrl = make_controller(exp.controller, model, task, **exp.controller_options)
        t["build"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        res = _closed_loop(exp, ctrl, task)
        t["closed loop"] = time.perf_counter() - t0
        t["act"] = float(res.solve_times.sum())
        return t, model


def _profile_with_evaluation(exp, evaluate: bool):
    t, model = _profile(exp)
    if evaluate and exp.identifier != "true":
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            t0 = time.perf_counter()
            evaluate_model(model, collect_validation_data(exp))
            t["evaluation"] = time.perf_counter() - t0
    return t


#: the phases of a grid's time, in the order of the table
PHASES = ("oracles", "training data", "fit", "open-loop evaluation", "controller build", "closed loop: controller",
          "closed loop: plant and loop", "first cell of a kind in each worker: one-off imports", "failed cells",
          "outside the cells")


def grid_breakdown(cfg: SpeedConfig, grid: GridTiming, store: Path, log) -> list[PhaseTime]:
    """Where the grid's time goes, by phase, in worker-seconds (``grid.workers`` x its wall time in all).

    From the stored rows of ``store``: the oracles' time, each cell's fit time and its
    closed loop's controller time (``solve_time``), the failed cells' time, what lies
    outside every cell (worker start-up and imports, scheduling, idle workers at the
    end: the workers' total time less the rows' summed wall time), and the one-off
    cost of the first row of a kind in each worker (imports, first calls: its wall
    time less the median of the group's other rows).  The rest of a cell's stored wall
    time (training data, open-loop evaluation, the controller's construction, the
    plant side of the closed loop) is split in the proportions that one instrumented
    re-run of a representative cell of its group (plant, identifier, controller)
    measures.
    """
    rows = list(read_results(store / "results.jsonl").values())
    sums = dict.fromkeys(PHASES, 0.0)
    excess = _first_row_excess([r for r in rows if r.ok])
    # the one-off part of a first row's fit and of its closed loop's steps is in its excess already: count it once
    fit_excess = _first_row_excess([r for r in rows if r.ok], lambda r: r.fit_time or 0.0)
    act_excess = _first_row_excess([r for r in rows if r.ok], _act_seconds)

    def fit_of(r):
        return (r.fit_time or 0.0) - min(fit_excess.get(r.key, 0.0), excess.get(r.key, 0.0))

    def act_of(r):
        left = excess.get(r.key, 0.0) - min(fit_excess.get(r.key, 0.0), excess.get(r.key, 0.0))
        return _act_seconds(r) - min(act_excess.get(r.key, 0.0), left)
    sums["first cell of a kind in each worker: one-off imports"] = sum(excess.values())
    wall = lambda r: (r.wall_time or 0.0) - excess.get(r.key, 0.0)  # noqa: E731
    sums["oracles"] = sum(wall(r) for r in rows if r.ok and r.role == "oracle")
    sums["failed cells"] = sum(r.wall_time or 0.0 for r in rows if not r.ok)
    evaluate = bool(getattr(grid_config(cfg.grid), "evaluate", True))
    groups: dict[tuple, list] = {}
    for r in rows:
        if r.ok and r.role != "oracle":
            groups.setdefault((r.plant, r.identifier, r.controller), []).append(r)
    log(f"grid breakdown: {len(rows)} stored rows, one instrumented cell for each of {len(groups)} groups")
    for members in groups.values():
        fit = sum(fit_of(r) for r in members)
        act = sum(act_of(r) for r in members)
        rest = max(sum(wall(r) for r in members) - fit - act, 0.0)
        sums["fit"] += fit
        sums["closed loop: controller"] += act
        t = _profile_with_evaluation(members[0].experiment, evaluate)
        other = {"training data": t["data"], "open-loop evaluation": t["evaluation"], "controller build": t["build"],
                 "closed loop: plant and loop": max(t["closed loop"] - t["act"], 0.0)}
        base = sum(other.values())
        for phase, v in other.items():
            sums[phase] += rest * v / base if base > 0 else 0.0
    in_rows = sum(r.wall_time or 0.0 for r in rows)
    sums["outside the cells"] = max(grid.workers * grid.wall_s - in_rows, 0.0)
    total = sum(sums.values())
    stored = {"oracles", "fit", "closed loop: controller", "failed cells", "outside the cells",
              "first cell of a kind in each worker: one-off imports"}
    return [PhaseTime(phase=p, seconds=float(sums[p]), share=float(sums[p] / total) if total > 0 else 0.0,
                      source="stored" if p in stored else "measured") for p in PHASES]
