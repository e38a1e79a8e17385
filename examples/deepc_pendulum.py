"""DeePC and SPC on ``pendulum_tracking``: does the pole stay up, at what cost, and how long a step takes.

    OMP_NUM_THREADS=1 python examples/deepc_pendulum.py [--seeds 20] [--horizons 30,100] [--steps 300]
        [--controllers deepc,spc] [--options lambda_proj=0,T_ini=2]

For each seed: 1000 training samples of the pendulum under the benchmark's
closed-loop excitation (a stabilising feedback with a PRBS dither), measurement noise
0.01 of each state's scale (``Experiment(plant="pendulum", task="pendulum_tracking",
n_train=1000, train_noise=0.01, seed=seed)``, the benchmark's data); the direct
controllers built from that one trajectory with their default options (or ``--options``); a closed loop of
``--steps`` steps on the noise-free plant from the preset's start.  The oracle is MPC on
the true model with the same horizon.  Printed per controller and horizon: in how many
seeds the pole stays up (the episode does not terminate), the median and range of the
cost ratio over the seeds where it does, and the thread CPU time of ``act``
(``time.thread_time``), median and p95 over every step of every seed -- CPU times depend
on the machine and its load.
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np

import idcontrol as ic
from idcontrol.experiment import Experiment, collect_training_data


class _CPU:
    """A controller whose ``act`` calls are timed in thread CPU time."""

    def __init__(self, ctrl):
        self.ctrl, self.cpu = ctrl, []
        self.name = ctrl.name

    @property
    def last_info(self):
        return self.ctrl.last_info

    def reset(self):
        self.ctrl.reset()

    def act(self, y):
        c = time.thread_time()
        u = self.ctrl.act(y)
        self.cpu.append(time.thread_time() - c)
        return u


def run(seeds, horizons, n_steps, controllers, options=None):
    true = ic.identify("true", plant=ic.make_env("pendulum"))
    x0 = ic.control.TASKS["pendulum_tracking"]().x0
    rows = []
    for horizon in horizons:
        task = ic.control.TASKS["pendulum_tracking"](horizon=horizon)
        oracle = ic.run_closed_loop(ic.make_env("pendulum", max_steps=n_steps), ic.make_controller("mpc", true, task),
                                    task, n_steps=n_steps, x0=x0)
        for kind in controllers:
            up, ratios, cpu = 0, [], []
            for seed in seeds:
                data = collect_training_data(Experiment(plant="pendulum", task="pendulum_tracking", n_train=1000,
                                                        train_noise=0.01, seed=seed))
                ctrl = _CPU(ic.make_controller(kind, data, task, **(options or {})))
                res = ic.run_closed_loop(ic.make_env("pendulum", max_steps=n_steps), ctrl, task, n_steps=n_steps,
                                         x0=x0)
                cpu += ctrl.cpu
                if not res.terminated:
                    up += 1
                    ratios.append(res.cost / oracle.cost)
            rows.append((kind, horizon, up, len(seeds), ratios, np.asarray(cpu) * 1e3))
            r = rows[-1]
            print(_row(*r), flush=True)
    return rows


def _row(kind, horizon, up, n, ratios, cpu):
    ratio = (f"{np.median(ratios):.3f} ({min(ratios):.3f}-{max(ratios):.3f})" if ratios else "-")
    return (f"| {kind} | {horizon} | {up} of {n} | {ratio} | {np.median(cpu):.3f} | {np.percentile(cpu, 95):.3f} |")


def _option(key, text):
    """``key=value``: an int, a float (``inf`` too) or, where neither, the text (``validate``)."""
    for kind in (int, float):
        try:
            return key, kind(text)
        except ValueError:
            pass
    return key, text


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=20, help="seeds 0..n-1 (default 20)")
    p.add_argument("--horizons", default="30,100", help="horizons, comma-separated (default 30,100)")
    p.add_argument("--steps", type=int, default=300, help="closed-loop steps (default 300)")
    p.add_argument("--controllers", default="deepc,spc", help="direct controllers (default deepc,spc)")
    p.add_argument("--options", default="", help="controller options, e.g. lambda_proj=0,T_ini=2 (default none)")
    a = p.parse_args(argv)
    options = dict(_option(*item.split("=", 1)) for item in a.options.split(",") if item)
    warnings.simplefilter("ignore")
    print("| controller | horizon | pole up | cost ratio to MPC on the true model, median (range) | "
          "CPU per step, median [ms] | p95 [ms] |")
    print("|---|---|---|---|---|---|")
    run(range(a.seeds), [int(h) for h in a.horizons.split(",")], a.steps, a.controllers.split(","), options)


if __name__ == "__main__":
    main()
