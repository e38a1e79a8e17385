"""The arm (a load lifted against gravity, one measured angle): Koopman models against DMDc on delay coordinates.

    OMP_NUM_THREADS=1 python examples/arm_koopman.py [--seeds 3]

Data: two episodes of 1000 samples of the angle alone under a +-8 N m PRBS torque held
5 steps (the stops catch the arm; those transitions are left out).  Task: ``arm_tracking``
on the angle (30 to 150 degrees every 6 s, the angle bounded at 140 degrees), 300 steps
from rest at 30 degrees, noise-free.  For each model the script prints the prediction
metric ``100 ||y_hat - y|| / ||y||`` over 1 s from 50 random starts (angle 30-150 degrees,
rate +-1 rad/s) under random torques -- with the lifted linear recursion (what Koopman MPC
predicts) and with the re-lifted one-step map -- and the closed-loop cost and largest bound
violation of each controller, against NMPC on the true model.
"""

from __future__ import annotations

import argparse
import math
import warnings

import numpy as np

import idcontrol as ic
from idcontrol.evaluation import prediction_error_percent

CASES = [("dmdc", {"delays": 1}, "mpc"), ("dmdc", {"delays": 2}, "mpc"), ("edmdc", {"delays": 1}, "koopman_mpc"),
         ("edmdc", {"delays": 1, "observables": "rbf", "n_centers": 30, "rbf_kernel": "thinplate"}, "koopman_mpc"),
         ("edmdc", {"delays": 1}, "nmpc")]


def seed_rows(seed: int) -> list[dict]:
    env = ic.make_env("arm", observe=("angle",), max_steps=1000)
    data = [ic.collect(env, ic.signals.PRBS(amplitude=8.0, min_hold=5), n_steps=1000, seed=10 * seed + e)
            for e in range(2)]
    task = ic.control.TASKS["arm_tracking"]().on_outputs(env)
    x0 = ic.control.TASKS["arm_tracking"]().x0
    plant = ic.make_env("arm", observe=("angle",), max_steps=400)
    true = ic.identify("true", plant=plant)
    oracle = ic.run_closed_loop(plant, ic.make_controller("nmpc", true, task), task, n_steps=300, seed=seed, x0=x0,
                                estimator=ic.make_estimator("ekf", true, R_v=1e-8, Q_w=1e-8))
    lo, hi = np.array([math.radians(30.0), -1.0]), np.array([math.radians(150.0), 1.0])
    rows = []
    for name, options, kind in CASES:
        model = ic.identify(name, data, **options)
        res = ic.run_closed_loop(plant, ic.make_controller(kind, model, task), task, n_steps=300, seed=seed, x0=x0)
        rows.append({"model": f"{name} {options}", "controller": kind,
                     "prediction lifted [%]": prediction_error_percent(model, env, x_low=lo, x_high=hi, seed=seed),
                     "prediction one-step map [%]": prediction_error_percent(model, env, x_low=lo, x_high=hi,
                                                                              seed=seed, lifted=False),
                     "cost ratio": res.cost / oracle.cost, "max violation [rad]": res.metrics.max_violation})
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3)
    args = parser.parse_args(argv)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        runs = [seed_rows(s) for s in range(args.seeds)]
    keys = list(runs[0][0])
    print("| " + " | ".join(keys) + " |\n|" + "---|" * len(keys))
    for i, row in enumerate(runs[0]):
        cells = [row["model"], row["controller"]]
        for key in keys[2:]:
            cells.append(f"{np.median([r[i][key] for r in runs]):.4g}")
        print("| " + " | ".join(cells) + " |")
    print(f"\nmedians over {args.seeds} seeds; cost ratio to NMPC on the true model")
    for i, row in enumerate(runs[0]):
        print(f"{row['model']} + {row['controller']}: cost ratio per seed "
              f"{[round(r[i]['cost ratio'], 3) for r in runs]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
