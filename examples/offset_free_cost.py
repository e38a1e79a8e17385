"""What offset-free control costs a closed-loop step: offset-free (with its estimator) against plain control.

    OMP_NUM_THREADS=1 python examples/offset_free_cost.py [--repeats 3]

For each case (the default benchmark's "mismatch" plant change: cart mass 1.15 kg, pole
mass 0.13 kg; 500 PRBS training samples, seed 0; 200 closed-loop steps) it builds, in one
process and alternating, fresh objects for

* plain: ``make_controller(name, model, task)`` on the raw measurement (the benchmark's
  "mismatch" condition), and
* offset-free: ``make_controller(name, model, task, offset_free=True)`` with
  ``make_estimator("kf", model, data=..., disturbance="input")`` (its
  "mismatch + offset-free" condition),

runs each closed loop ``--repeats`` times, and prints the median wall time per step of
``run_closed_loop`` (controller, estimator and plant; the controller's construction
excluded), the ratio offset-free / plain and the share of the offset-free step spent in
the target update (``set_disturbance``: ``controller.last_update_time``).  Wall times
depend on the machine and its load: compare ratios from one run.
"""

from __future__ import annotations

import argparse
import statistics
import time
import warnings

import idcontrol as ic
from idcontrol.experiment import Experiment, collect_training_data, make_task

MISMATCH = {"cart": {"mass": 1.15}, "pendulum": {"masspole": 0.13}}
CASES = [("cart", "cart_tracking", "dmdc", "mpc"), ("cart", "cart_tracking", "sindyc", "mpc"),
         ("pendulum", "pendulum_tracking", "dmdc", "mpc"), ("pendulum", "pendulum_tracking", "sindyc", "mpc"),
         ("pendulum", "pendulum_tracking", "edmdc", "mpc"), ("pendulum", "pendulum_tracking", "dmdc", "nmpc"),
         ("pendulum", "pendulum_tracking", "sindyc", "nmpc"), ("pendulum", "pendulum_tracking", "edmdc", "nmpc")]
N_STEPS = 200


def _run(plant, task, model, data, controller, offset_free):
    """Seconds per step of one closed loop on fresh objects, and the mean target-update time (s)."""
    ctrl = ic.make_controller(controller, model, task, offset_free=offset_free)
    est = ic.make_estimator("kf", model, data=data, disturbance="input") if offset_free else None
    env = ic.make_env(plant, **MISMATCH[plant], max_steps=N_STEPS)
    updates = []
    if offset_free:
        update = ctrl.update_model

        def timed(m):                       # the update set_disturbance makes, timed
            ok = update(m)
            updates.append(ctrl.last_update_time)
            return ok
        ctrl.update_model = timed
    t0 = time.perf_counter()
    ic.run_closed_loop(env, ctrl, task, n_steps=N_STEPS, seed=0, estimator=est)    # from the task's start
    per_step = (time.perf_counter() - t0) / N_STEPS
    return per_step, (sum(updates) / N_STEPS if updates else 0.0)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    warnings.simplefilter("ignore")
    print(f"{'plant':9} {'identifier':10} {'controller':10} {'plain ms':>9} {'offset-free ms':>15} {'ratio':>6} "
          f"{'update ms':>10}")
    for plant, task_name, identifier, controller in CASES:
        exp = Experiment(plant=plant, task=task_name, identifier=identifier, seed=0)
        data = collect_training_data(exp)
        model = ic.identify(identifier, data)
        task = make_task(exp)
        _run(plant, task, model, data, controller, True)        # first-call costs (CasADi, imports) out
        plain, free, upd = [], [], []
        for _ in range(args.repeats):
            plain.append(_run(plant, task, model, data, controller, False)[0])
            f, u = _run(plant, task, model, data, controller, True)
            free.append(f)
            upd.append(u)
        p, f, u = (statistics.median(v) for v in (plain, free, upd))
        print(f"{plant:9} {identifier:10} {controller:10} {1e3 * p:9.3f} {1e3 * f:15.3f} {f / p:6.2f} {1e3 * u:10.3f}")


if __name__ == "__main__":
    main()
