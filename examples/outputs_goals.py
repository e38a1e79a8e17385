"""The measured goals of control from outputs: positions only, against the same-measurement oracle.

    OMP_NUM_THREADS=1 python examples/outputs_goals.py [--goal all] [--seeds N] [--workers 2] [--train-noise 0]

Every run measures outputs only (``make_env(plant, observe=...)``); the true state is read
only to score.  Each identified model's run is divided by the run of the same-measurement
oracle (:func:`idcontrol.closed_loop.same_measurement_oracle`: the true model behind an EKF
on the same outputs, the same controller kind, seed, start and noise sequence).  The
goals (``--goal``):

``cart``
    ``cart_tracking`` on the cart position, closed-loop measurement noise 0.01 of the
    state scale (0.3 m).  Data: 600 samples of the position under the LQR excitation
    behind a Kalman filter (``closed_loop_excitation`` on the observed cart, a +-10 N PRBS
    dither held 3 steps).  DMDc on delay coordinates (``delays=1``) and N4SID, each under
    MPC behind a Kalman filter with ``R_v`` the sensor's noise and ``Q_w`` from the data.
    Goal: median cost ratio (over the seeds) within 1 % of the oracle.
``pendulum``
    ``pendulum_tracking`` on the cart position and the pole angle, noise 0.01 of the
    scales (0.03 m, 0.0042 rad).  Data: 2 x 500 samples under the LQR excitation behind a
    Kalman filter (+-3 N dither).  DMDc and EDMDc on delays (``delays=1``), N4SID (Kalman
    filter) and SINDYc on reconstructed states (EKF), each under MPC.  Goal: at least two
    identifier classes keep the pole up in at least 95 % of the seeds, with a median ratio
    <= 1.05.
``swingup``
    ``pendulum_swingup`` from the cart position and the pole angle: 1000 samples of energy
    pumping behind a :class:`~idcontrol.signals.DifferenceObserver` (the rates as
    backward differences), SINDYc on reconstructed states with the rational circle
    library, NMPC (IPOPT, horizon 120, ``max_iter=1000``, 350 steps) behind an EKF.  Goal:
    it swings up (the task's upright rule) in at least 90 % of the seeds.
``offset_free``
    A cart-pole that is not an idcontrol plant (``tests/_toys.py``: Gymnasium's equations
    with friction, a slope and a pole that balances 0.01 rad off its sensor's zero), DMDc
    from 278 random-input samples, MPC to a 0.5 m cart target, the four states measured,
    3000 steps (60 s): the final position error without offset-free control, with one input
    disturbance (``disturbance="input"``) and with as many disturbances as outputs
    (``disturbance="input_output"``).  Goal: below 1 cm.

``--train-noise`` adds measurement noise (fraction of the state scales) to the training
data of ``cart`` and ``pendulum`` too (default 0: the goals' condition is noise in closed
loop).  ``--seeds`` defaults to 10 (``cart``, ``swingup``, ``offset_free``) and 20
(``pendulum``).  Wall times depend on the machine's load; the figures do not.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from concurrent.futures import ProcessPoolExecutor

import numpy as np

import idcontrol as ic
from idcontrol.closed_loop import same_measurement_oracle

PENDULUM_MODELS = [("dmdc", {"delays": 1}, "kf"), ("edmdc", {"delays": 1}, "kf"), ("n4sid", {}, "kf"),
                   ("sindyc", {"reconstruct": True}, "ekf")]
CART_MODELS = [("dmdc", {"delays": 1}, "kf"), ("n4sid", {}, "kf")]
RATIONAL = {"library": "circle", "degree": 2, "denominator": "circle", "discrete": True}


def _scales(plant: str) -> np.ndarray:
    return np.asarray(ic.envs.registry.plant_spec(plant).state_scales, dtype=float)


def _label(name: str, options: dict) -> str:
    extra = ", ".join(f"{k}={v}" for k, v in options.items())
    return f"{name} ({extra})" if extra else name


def _ratios(plant, observe, task, models, data, n_steps, seed, x0, noise):
    """One seed: the cost ratio of each model (inf when the plant terminated) to the same-measurement oracle."""
    env = ic.make_env(plant, observe=observe, max_steps=n_steps + 10)
    oracle = same_measurement_oracle(env, task, "mpc", n_steps=n_steps, seed=seed, x0=x0, measurement_noise=noise)
    out = {}
    for name, options, kind in models:
        model = ic.identify(name, data, **options)
        est = ic.make_estimator(kind, model, R_v=noise**2, data=data)
        res = ic.run_closed_loop(env, ic.make_controller("mpc", model, task), task, n_steps=n_steps, seed=seed,
                                 x0=x0, estimator=est, measurement_noise=noise)
        out[_label(name, options)] = np.inf if res.terminated else res.cost / oracle.cost
    return out


def cart_seed(seed: int, train_noise: float = 0.0, models=CART_MODELS) -> dict:
    noise = 0.01 * _scales("cart")[:1]
    env = ic.make_env("cart", observe=("position",), measurement_noise=train_noise / 0.01 * noise, max_steps=600)
    excitation = ic.signals.closed_loop_excitation(env, dither=ic.signals.PRBS(amplitude=10.0, min_hold=3))
    data = ic.collect(env, excitation, n_steps=600, seed=seed)
    task = ic.control.TASKS["cart_tracking"]().on_outputs(env)
    return _ratios("cart", ("position",), task, models, data, 300, seed, [2.5, 0.0], noise)


def pendulum_seed(seed: int, train_noise: float = 0.0, models=PENDULUM_MODELS, n_steps: int = 300) -> dict:
    noise = 0.01 * _scales("pendulum")[[0, 2]]
    env = ic.make_env("pendulum", observe=("x", "theta"), measurement_noise=train_noise / 0.01 * noise)
    excitation = ic.signals.closed_loop_excitation(env, dither=ic.signals.PRBS(amplitude=3.0, min_hold=3))
    data = [ic.collect(env, excitation, n_steps=500, seed=1000 * seed + e) for e in range(2)]
    task = ic.control.TASKS["pendulum_tracking"]().on_outputs(env)
    return _ratios("pendulum", ("x", "theta"), task, models, data, n_steps, seed, [0.5, 0.0, 0.0, 0.0], noise)


def swingup_seed(seed: int, train_noise: float = 0.0) -> dict:
    observe = ("x", "theta")
    env = ic.make_env("pendulum_swingup", observe=observe, max_steps=1000)
    excitation = ic.signals.OutputFeedback(ic.signals.EnergyPumping.for_plant(env),
                                           ic.signals.DifferenceObserver.for_plant(env))
    data = ic.collect(env, excitation, n_steps=1000, seed=seed)
    model = ic.identify("sindyc", data, reconstruct=True, **RATIONAL)
    task = ic.control.TASKS["pendulum_swingup"]()
    est = ic.make_estimator("ekf", model, data=data)
    ctrl = ic.make_controller("nmpc", model, task, max_iter=1000)
    envc = ic.make_env("pendulum_swingup", observe=observe, max_steps=400)
    res = ic.run_closed_loop(envc, ctrl, task, n_steps=350, seed=seed, x0=[0.0, 0.0, np.pi, 0.0], estimator=est)
    return {"success": bool(res.metrics.success), "upright": res.metrics.time_to_upright,
            "samples": data.n_steps}


def offset_free_seed(seed: int, train_noise: float = 0.0) -> dict:
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))
    from _toys import ForeignCartPole
    env, data, total, e = ForeignCartPole(), [], 0, 0
    while total < 278:
        tr = ic.collect(env, ic.signals.UniformRandom(amplitude=10.0), n_steps=278 - total, seed=1000 * seed + e)
        data.append(tr)
        total, e = total + tr.n_steps, e + 1
    model = ic.identify("dmdc", data)
    task = ic.Task(x_ref=[0.5, 0, 0, 0], Q=[10.0, 1.0, 10.0, 1.0], R=[[0.1]], u_min=[-10.0], u_max=[10.0],
                   x_min=[-2.2, -np.inf, -0.19, -np.inf], x_max=[2.2, np.inf, 0.19, np.inf], horizon=40,
                   tracked=np.array([True, False, False, False]))
    out = {}
    for label, disturbance in (("plain", None), ("input", "input"), ("input_output", "input_output")):
        ctrl = ic.make_controller("mpc", model, task, offset_free=disturbance is not None)
        est = None if disturbance is None else ic.make_estimator("kf", model, disturbance=disturbance, data=data)
        res = ic.run_closed_loop(ForeignCartPole(max_steps=4000), ctrl, task, n_steps=3000, seed=seed, estimator=est,
                                 reset_options={"state": [0.0, 0.0, 0.0, 0.0]})
        out[label] = np.inf if res.terminated else abs(res.x[-1, 0] - 0.5)
    return out


GOALS = {"cart": (cart_seed, 10), "pendulum": (pendulum_seed, 20), "swingup": (swingup_seed, 10),
         "offset_free": (offset_free_seed, 10)}


def _quiet(fn, seed, train_noise):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fn(seed, train_noise)


def _ratio_table(rows: list[dict]) -> str:
    lines = ["| model | kept up | median ratio | max ratio |", "|---|---|---|---|"]
    for label in rows[0]:
        r = np.array([row[label] for row in rows], dtype=float)
        lines.append(f"| {label} | {int(np.isfinite(r).sum())}/{len(r)} | {np.median(r):.4f} | {np.max(r):.4f} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--goal", choices=[*GOALS, "all"], default="all")
    parser.add_argument("--seeds", type=int, default=None)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--train-noise", type=float, default=0.0)
    args = parser.parse_args(argv)
    for goal in (GOALS if args.goal == "all" else [args.goal]):
        fn, default_seeds = GOALS[goal]
        seeds = list(range(args.seeds or default_seeds))
        t0 = time.perf_counter()
        with ProcessPoolExecutor(max_workers=args.workers) as pool:
            rows = list(pool.map(_quiet, [fn] * len(seeds), seeds, [args.train_noise] * len(seeds)))
        print(f"\n## {goal}: {len(seeds)} seeds, train noise {args.train_noise:g} ({time.perf_counter() - t0:.0f} s)\n")
        if goal in ("cart", "pendulum"):
            print(_ratio_table(rows))
        elif goal == "swingup":
            ok = [r for r in rows if r["success"]]
            up = np.median([r["upright"] for r in ok]) if ok else float("nan")
            print(f"swung up {len(ok)}/{len(rows)} from {rows[0]['samples']} samples, "
                  f"median time to upright {up:.2f} s")
        else:
            print("| offset-free | final position error, median [m] | max [m] |\n|---|---|---|")
            for label in rows[0]:
                e = np.array([r[label] for r in rows])
                print(f"| {label} | {np.median(e):.2g} | {np.max(e):.2g} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
