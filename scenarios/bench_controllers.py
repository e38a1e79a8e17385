#!/usr/bin/env python
"""Per-step solve times of every controller on both plants.

    python scenarios/bench_controllers.py [--steps N] [--repeat R] [--quick]

For each plant (cart, pendulum), model and controller it builds the controller once
(the build time is reported apart), runs it in closed loop on the true plant with
:func:`idcontrol.run_closed_loop` and prints the wall time of ``act`` per step
(median, 95th percentile, max, in ms), the solver's own iteration count, the
fallbacks and the closed-loop cost.  Linear MPC is set up once and only updated in
the loop (the script checks that OSQP's ``setup`` is not called again).

Timings are wall-clock on this machine: run it on an idle machine, with ``--repeat``
to see the spread.
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np

import idcontrol as ic
from idcontrol.control import cart_task, make_controller, pendulum_task


def _models(plant: str, quick: bool):
    env = ic.make_env(plant)
    if plant == "cart":
        traj = ic.collect(env, ic.signals.PRBS(amplitude=10.0), n_steps=500, seed=0)
        models = {"true": ic.identify("true", traj), "dmdc": ic.identify("dmdc", traj)}
        if not quick:
            models["edmdc(poly)"] = ic.identify("edmdc", traj, observables="polynomial")
        return env, models, cart_task(), [0.0, 0.0]
    true = ic.identify("true", plant="pendulum")
    A, B = true.linearize(np.zeros(4), np.zeros(1))
    exc = ic.signals.ClosedLoopExcitation(gain=ic.signals.stabilizing_gain(A, B),
                                          dither=ic.signals.PRBS(amplitude=3.0, min_hold=3))
    data = [ic.collect(env, exc, n_steps=500, seed=s) for s in (0, 1)]
    models = {"true": true, "sindyc": ic.identify("sindyc", data)}
    if not quick:
        models["edmdc"] = ic.identify("edmdc", data)
    return env, models, pendulum_task(), [0.0, 0.0, 0.1, 0.0]


# (label, registry name, options); koopman_mpc only where the model is lifted-linear
_CONTROLLERS = [
    ("lqr", "lqr", {}),
    ("mpc", "mpc", {}),
    ("mpc relin", "mpc", {"relinearize": True}),
    ("nmpc ipopt", "nmpc", {}),
    ("nmpc sqp/qrqp", "nmpc", {"solver": "sqpmethod"}),
    ("koopman_mpc", "koopman_mpc", {}),
]


class _SetupCounter:
    """Counts OSQP.setup calls during the closed loop (there must be none)."""

    def __enter__(self):
        import osqp
        self.n = 0
        self._orig = osqp.OSQP.setup
        counter = self

        def setup(solver, *a, **k):
            counter.n += 1
            return counter._orig(solver, *a, **k)

        osqp.OSQP.setup = setup
        return self

    def __exit__(self, *exc):
        import osqp
        osqp.OSQP.setup = self._orig


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=250, help="closed-loop steps per run (default 250)")
    ap.add_argument("--repeat", type=int, default=1, help="runs per controller; times are pooled (default 1)")
    ap.add_argument("--quick", action="store_true", help="fewer models (no EDMDc)")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")   # fallback/Riccati warnings are counted in the table instead
    header = (f"{'plant':9s} {'model':12s} {'controller':14s} {'build s':>8s} {'median ms':>10s} {'p95 ms':>8s} "
              f"{'max ms':>8s} {'iter med':>8s} {'fallbk':>6s} {'cost':>11s}")
    print(header)
    print("-" * len(header))
    from idcontrol.control.lifted import is_lifted
    for plant in ("cart", "pendulum"):
        env, models, task, x0 = _models(plant, args.quick)
        for mname, model in models.items():
            for label, name, opts in _CONTROLLERS:
                if name == "koopman_mpc" and not is_lifted(model):
                    continue
                if opts.get("relinearize") and getattr(model, "is_linear", False):
                    continue   # a linear model needs no relinearisation
                t0 = time.perf_counter()
                ctrl = make_controller(name, model, task, **opts)
                build = time.perf_counter() - t0
                times, iters, fallbacks, cost = [], [], 0, np.nan
                with _SetupCounter() as setups:
                    for r in range(args.repeat):
                        res = ic.run_closed_loop(env, ctrl, task, n_steps=args.steps, seed=r, x0=x0)
                        times.extend(res.solve_times)
                        iters.extend(i.iterations for i in res.step_info if i is not None)
                        fallbacks += res.metrics.n_fallbacks
                        cost = res.cost
                if setups.n:
                    raise RuntimeError(f"{label}: OSQP.setup was called {setups.n} times in the loop")
                t = np.asarray(times) * 1e3
                print(f"{plant:9s} {mname:12s} {label:14s} {build:8.3f} {np.median(t):10.3f} "
                      f"{np.percentile(t, 95):8.3f} {t.max():8.3f} {np.median(iters):8.0f} {fallbacks:6d} "
                      f"{cost:11.5g}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
