"""The numbers the docs quote about identification, signals and import time, measured afresh.

    python examples/claims.py

Each line names the docs page that quotes it. Times are wall-clock on this machine (a
second run after the one-off imports), so they vary with the machine and its load.
"""

import subprocess
import sys
import time
import warnings

import numpy as np

import idcontrol as ic
from idcontrol import signals


def dmdc_and_sindyc_on_the_cart():
    env = ic.make_env("cart")
    traj = ic.collect(env, signals.PRBS(amplitude=10.0), n_steps=500, seed=0)
    true_A, true_B = ic.identify("true", traj).linearize(np.zeros(2), np.zeros(1))
    for keep in (False, True):
        A, B = ic.identify("dmdc", traj, keep_clipped=keep).linearize(np.zeros(2), np.zeros(1))
        err = max(np.abs(A - true_A).max(), np.abs(B - true_B).max())
        print(f"identification.md: DMDc (A, B) error on the cart, clipped transitions {'kept' if keep else 'masked'}: "
              f"{err:.2g}")
    model = ic.identify("sindyc", traj, library="identity", threshold=0.1)
    print("identification.md: SINDYc, identity library, on the cart:")
    print("   " + model.equations(precision=17).replace("\n", "\n   "))


def pendulum_scores_and_fit_times():
    env = ic.make_env("pendulum")
    exc = signals.closed_loop_excitation(env)
    train = [ic.collect(env, exc, n_steps=500, seed=s) for s in (0, 1)]
    val = ic.collect(env, exc, n_steps=500, seed=7)
    for name in ("sindyc", "dmdc", "edmdc", "mlp"):
        ic.identify(name, train)                               # the one-off imports
        t0 = time.perf_counter()
        model = ic.identify(name, train)
        fit = time.perf_counter() - t0
        scores = ic.evaluate_model(model, val)
        nrmse = ", ".join(f"{100 * v:.2f} %" for v in scores.k_step(25))
        print(f"identification.md: {name}: fit {fit * 1e3:.1f} ms on 1000 samples; 25-step NRMSE {nrmse}")


def schroeder_random_phases():
    rng = np.random.default_rng(0)
    M, N = 5, 600
    t = np.arange(N) / N
    k = np.arange(1, M + 1)
    pf = [signals.peak_factor(np.cos(2 * np.pi * np.outer(t, k) + rng.uniform(0, 2 * np.pi, M)).sum(axis=1))
          for _ in range(2000)]
    print(f"signals.md: {M} harmonics over {N} samples, random phases: median peak factor {np.median(pf):.2f} "
          f"(2000 draws; Schroeder's phases and the notes' are checked in tests/test_signals.py)")


def import_time():
    code = "import time; t = time.perf_counter(); import idcontrol; print(time.perf_counter() - t)"
    runs = sorted(float(subprocess.check_output([sys.executable, "-c", code])) for _ in range(5))
    print(f"install.md: import idcontrol: median {runs[2]:.3f} s over 5 fresh processes")


if __name__ == "__main__":
    warnings.simplefilter("ignore")
    dmdc_and_sindyc_on_the_cart()
    pendulum_scores_and_fit_times()
    schroeder_random_phases()
    import_time()
