"""The worst OSQP step of every OSQP loop the tests run, per data seed and OpenBLAS kernel.

    python examples/osqp_iterations.py [--kernels default Haswell SandyBridge Prescott] [--seeds 5]
                                       [--loops NAME ...] [--option NAME=VALUE ...] [--osqp NAME=VALUE ...]

For each loop of ``tests/_osqp_loops.py`` (the sparse and condensed linear MPCs, the MPC whose
model is replaced in the loop, the relinearised and the offset-free MPC, each on the task, start
and length its test uses; and, marked "not held", the loop of ``EXTRA_LOOPS`` that the tests do
not hold to the bound) and each data seed, it prints the iterations of the step that took most
(OSQP's ADMM iterations, with those of a refinement where polishing failed) and that step's
index, and the worst over the seeds as a share of ``max_iter``: ``tests/test_mpc_accuracy.py``
requires at most half.  Each kernel runs in a process of its own with ``OPENBLAS_CORETYPE``
set (``default``: unset, the kernel OpenBLAS picks for this CPU), since it must be set before
numpy loads; the kernel the process used, as threadpoolctl reports it, is printed beside it.

``--option`` sets a controller option for every loop (``--option adaptive_rho_interval=25``),
``--osqp`` an OSQP setting by OSQP's name (``--osqp scaling=0``); values are Python literals.
OSQP 1.x's own choices for what idcontrol sets otherwise are ``--option check_dualgap=True
--option adaptive_rho_tolerance=5.0 --option eps_rel=1e-4``; ``--option refine_max_iter=4000``
lets the refinement run to ``max_iter``.  Run it from a checkout: it imports the tests' loop
catalogue.  The counts depend on the kernel and the settings, not on the machine's load
(the step-size updates are counted in iterations, not timed).
"""

from __future__ import annotations

import argparse
import ast
import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

TESTS = Path(__file__).resolve().parents[1] / "tests"


def _pairs(items) -> dict:
    out = {}
    for item in items or []:
        name, sep, value = item.partition("=")
        if not sep:
            raise SystemExit(f"expected NAME=VALUE, received {item!r}")
        try:
            out[name] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            out[name] = value
    return out


def measure(seeds: int, options: dict, only=None) -> dict:
    """In this process: ``{"kernel": ..., "max_iter": ..., "loops": {name: [(iterations, step), ...]}}``."""
    sys.path.insert(0, str(TESTS))
    from _osqp_loops import DATA_SEEDS, EXTRA_LOOPS, OSQP_LOOPS, blas_kernel, run_case

    from idcontrol.control.linear_mpc import MPCOptions
    warnings.simplefilter("ignore")
    loops = {}
    for case in [*OSQP_LOOPS, *EXTRA_LOOPS]:
        if only and not any(o in case.name for o in only):
            continue
        used = DATA_SEEDS[:seeds] if case.uses_data else DATA_SEEDS[:1]
        loops[case.name] = [run_case(case, s, options) for s in used]
    max_iter = options.get("max_iter", MPCOptions().max_iter)
    held = {case.name for case in OSQP_LOOPS}
    return {"kernel": blas_kernel(), "max_iter": max_iter, "loops": loops, "held": sorted(held)}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--kernels", nargs="+", default=["Haswell", "SandyBridge", "Prescott"],
                   help="OPENBLAS_CORETYPE values, one process each ('default': none set)")
    p.add_argument("--seeds", type=int, default=5, help="data seeds (default 5)")
    p.add_argument("--option", action="append", help="controller option NAME=VALUE for every loop")
    p.add_argument("--osqp", action="append", help="OSQP setting NAME=VALUE for every loop (osqp_settings)")
    p.add_argument("--loops", nargs="+", help="only the loops whose name contains one of these")
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    options = _pairs(args.option)
    if args.osqp:
        options["osqp_settings"] = _pairs(args.osqp)
    if args.child:
        print(json.dumps(measure(args.seeds, options, args.loops)))
        return 0
    print(f"options: {options or 'defaults'}")
    child = [sys.executable, __file__, "--child", "--seeds", str(args.seeds)]
    child += [f"--option={o}" for o in args.option or []] + [f"--osqp={o}" for o in args.osqp or []]
    child += ["--loops", *args.loops] if args.loops else []
    for kernel in args.kernels:
        env = dict(os.environ)
        env.pop("OPENBLAS_CORETYPE", None)
        if kernel != "default":
            env["OPENBLAS_CORETYPE"] = kernel
        done = subprocess.run(child, env=env, capture_output=True, text=True, check=False)
        if done.returncode != 0:
            print(f"\n{kernel}: failed\n{done.stderr[-2000:]}")
            continue
        res = json.loads(done.stdout.strip().splitlines()[-1])
        print(f"\nOPENBLAS_CORETYPE={kernel} (threadpoolctl: {res['kernel']}), max_iter {res['max_iter']}")
        print(f"{'loop':36s} {'worst':>6s} {'share':>6s}  per seed (iterations@step)")
        for name, runs in res["loops"].items():
            worst = max(i for i, _ in runs)
            per = ", ".join(f"{i}@{k}" for i, k in runs)
            note = "" if name in res["held"] else "  (not held)"
            print(f"{name:36s} {worst:6d} {worst / res['max_iter']:6.0%}  {per}{note}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
