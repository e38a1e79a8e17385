"""Real-time NMPC for the cart-pole swing-up: the quality / time trade-off of coarse stages and RTI.

For each model (``true``, and ``sindyc``: the rational circle library fitted on 1000
energy-pumping samples, as in ``idcontrol run swingup``), each seed and each NMPC
configuration ``(solver, stage_steps, horizon)``, the true plant is swung up from hanging
for 350 steps (7 s).  The reference of every seed is full IPOPT at the plant's rate on the
true model (horizon 120, ``max_iter=1000``: the scenario's oracle).  Per configuration the
table gives the successes (the task's upright rule), the median and maximum cost ratio to
that reference over the successful seeds, the median time to upright and the per-step
p50 / p95 of the **CPU time of the solving thread** (``time.thread_time`` around
``act``, ``StepInfo.cpu_time``) and of the wall time, medians over the seeds, against the
20 ms control period.  The CPU time is what one core would need; the wall time also counts
the time the thread waited for a core on a shared machine.

    OMP_NUM_THREADS=1 python examples/swingup_realtime.py                 # the full table
    OMP_NUM_THREADS=1 python examples/swingup_realtime.py --seeds 2 --models true
    OMP_NUM_THREADS=1 python examples/swingup_realtime.py --iterate-from 0.6      # RTI iterated
    OMP_NUM_THREADS=1 python examples/swingup_realtime.py --models mlp --seeds 2 \
        --configs "rti N=30 x4" "rti N=30 x4, 1 step"        # the MLP: IPOPT takes minutes a run

Each (model, seed) runs in one process; ``--workers`` runs seeds in parallel (the
per-step CPU time does not depend on it; the wall time does).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

import idcontrol as ic
from idcontrol.experiment import collect_training_data
from idcontrol.scenarios import swingup

#: label -> NMPC options (on top of max_iter=1000 for the cold first solve)
CONFIGS = {
    "ipopt N=120 x1": {},
    "ipopt N=60 x2": {"stage_steps": 2, "horizon": 60},
    "ipopt N=40 x3": {"stage_steps": 3, "horizon": 40},
    "ipopt N=30 x4": {"stage_steps": 4, "horizon": 30},
    "rti N=120 x1": {"solver": "rti"},
    "rti N=60 x2": {"solver": "rti", "stage_steps": 2, "horizon": 60},
    "rti N=40 x3": {"solver": "rti", "stage_steps": 3, "horizon": 40},
    "rti N=30 x4": {"solver": "rti", "stage_steps": 4, "horizon": 30},
    "rti N=30 x4, 1 step": swingup.MLP_REAL_TIME,          # one SQP step a sample, no safeguard step
}
#: the configurations of the default table
DEFAULT_CONFIGS = [c for c in CONFIGS if c != "rti N=30 x4, 1 step"]
N_STEPS, N_TRAIN = 350, 1000


def _model(name: str, seed: int):
    if name == "true":
        return ic.identify("true", plant=swingup.PLANT)
    identifier, options, _, _ = swingup.MODELS[name]
    exp = swingup._experiment(swingup.Config(n_train=N_TRAIN), name, seed)
    return ic.identify(identifier, collect_training_data(exp), **options)


def _loop(model, options: dict, seed: int):
    task = ic.control.TASKS[swingup.TASK]()
    ctrl = ic.make_controller("nmpc", model, task, max_iter=1000, **options)
    env = ic.make_env(swingup.PLANT, max_steps=N_STEPS)
    return ic.run_closed_loop(env, ctrl, task, n_steps=N_STEPS, seed=seed)    # from the task's start


def run_one(model_name: str, seed: int, configs: list[str]) -> list[dict]:
    """Every configuration on one (model, seed); the reference is IPOPT N=120 on the true model."""
    truth = ic.identify("true", plant=swingup.PLANT)
    ref = _loop(truth, CONFIGS["ipopt N=120 x1"], seed)
    model = _model(model_name, seed)
    rows = []
    for label in configs:
        t0 = time.perf_counter()
        res = _loop(model, CONFIGS[label], seed).with_oracle(ref)
        m = res.metrics
        # every step, the first included (IPOPT from hanging, cold: ~200 iterations in every
        # configuration; it is one of 350, so it moves neither percentile, and is reported apart)
        cpu = np.array([i.cpu_time for i in res.step_info])
        wall = np.asarray(res.solve_times)
        rows.append({"model": model_name, "config": label, "seed": seed, "success": bool(m.success),
                     "cost_ratio": float(res.cost / ref.cost), "time_to_upright": m.time_to_upright,
                     "fallbacks": int(m.n_fallbacks), "first_cpu_ms": 1e3 * res.step_info[0].cpu_time,
                     "cpu_p50_ms": 1e3 * float(np.median(cpu)), "cpu_p95_ms": 1e3 * float(np.percentile(cpu, 95)),
                     "wall_p50_ms": 1e3 * float(np.median(wall)), "wall_p95_ms": 1e3 * float(np.percentile(wall, 95)),
                     "run_s": time.perf_counter() - t0})
        print(f"{model_name} seed {seed} {label}: success {m.success}, ratio {rows[-1]['cost_ratio']:.4f}, "
              f"cpu p50/p95 {rows[-1]['cpu_p50_ms']:.2f}/{rows[-1]['cpu_p95_ms']:.2f} ms", file=sys.stderr, flush=True)
    return rows


def _med(v):
    v = [x for x in v if x is not None]
    return float(np.median(v)) if v else None


def table(rows: list[dict]) -> str:
    head = ("| model | configuration | success | cost ratio (median) | cost ratio (max) | upright [s] | fallbacks "
            "| CPU p50 [ms] | CPU p95 [ms] | wall p50 [ms] | wall p95 [ms] | first step CPU [ms] |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    keys = list(dict.fromkeys((r["model"], r["config"]) for r in rows))
    fmt = lambda v, p=4: "-" if v is None else f"{v:.{p}f}"      # noqa: E731
    for model, config in keys:
        rs = [r for r in rows if (r["model"], r["config"]) == (model, config)]
        ok = [r for r in rs if r["success"]]
        ratios = [r["cost_ratio"] for r in ok]
        lines.append(f"| {model} | {config} | {len(ok)}/{len(rs)} | {fmt(_med(ratios))} | "
                     f"{fmt(max(ratios) if ratios else None)} | {fmt(_med(r['time_to_upright'] for r in ok), 2)} | "
                     f"{sum(r['fallbacks'] for r in rs)} | "
                     + " | ".join(fmt(_med(r[k] for r in rs), 2) for k in ("cpu_p50_ms", "cpu_p95_ms", "wall_p50_ms",
                                                                              "wall_p95_ms", "first_cpu_ms"))
                     + " |")
    return "\n".join(lines)


def iterated(theta0: float, n: int = 12) -> None:
    """RTI iterated to a step of 1e-7 (at most 60) on 30 stages of 4 steps, from the pole at ``theta0``
    at rest, against IPOPT at tol 1e-10 on the same NLP: per sample, the status and the first
    input's distance, as a fraction of the input range."""
    truth = ic.identify("true", plant=swingup.PLANT)
    task = ic.control.TASKS[swingup.TASK]()
    opts = {"stage_steps": 4, "horizon": 30}
    rti = ic.make_controller("nmpc", truth, task, solver="rti", rti_max_iter=60, rti_step_tol=1e-7, **opts)
    exact = ic.make_controller("nmpc", truth, task, tol=1e-10, max_iter=1000, **opts)
    env = ic.make_env(swingup.PLANT)
    x, _ = env.reset(options={"state": [0.0, 0.0, theta0, 0.0]})
    span = float(task.u_max[0] - task.u_min[0])
    for k in range(n):
        u, u_exact = rti.act(x), exact.act(x)
        print(f"sample {k}: {rti.last_info.status}, |u - u_ipopt| / range = {abs(u[0] - u_exact[0]) / span:.2e}")
        x, *_ = env.step(u)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", nargs="+", default=["true", "sindyc"],
                    choices=["true", "sindyc", "sindyc_trig", "mlp"])
    ap.add_argument("--configs", nargs="+", default=DEFAULT_CONFIGS, choices=list(CONFIGS))
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--json", help="write the per-run records here")
    ap.add_argument("--iterate-from", type=float, metavar="THETA",
                    help="instead: RTI iterated to convergence against IPOPT, from the pole at THETA rad")
    a = ap.parse_args(argv)
    if a.iterate_from is not None:
        iterated(a.iterate_from)
        return 0
    t0 = time.perf_counter()
    jobs = [(m, s) for m in a.models for s in range(a.seeds)]
    if a.workers > 1:
        with ProcessPoolExecutor(max_workers=a.workers) as pool:
            per = list(pool.map(run_one, [m for m, _ in jobs], [s for _, s in jobs], [a.configs] * len(jobs)))
    else:
        per = [run_one(m, s, a.configs) for m, s in jobs]
    rows = [r for rs in per for r in rs]
    rows.sort(key=lambda r: (a.models.index(r["model"]), a.configs.index(r["config"]), r["seed"]))
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(rows, fh, indent=1)
    print(table(rows))
    print(f"\nwall time {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
