"""The data recipes the tests share, and the k-step score computed independently of the package.

The fixtures of ``tests/conftest.py`` are built from these; a test that needs another
seed or length calls them itself (``from _data import record_pendulum_lqr``: pytest
puts ``tests/`` on the path).  Every recipe is deterministic: the same arguments give
the same trajectories.
"""

from __future__ import annotations

import numpy as np

import idcontrol as ic

__all__ = ["record_cart_prbs", "record_pendulum_lqr", "record_pendulum_closed_loop", "k_step_nrmse"]


def record_cart_prbs(seed: int = 0, *, n_steps: int = 500, amplitude: float = 10.0) -> ic.Trajectory:
    """The cart under a PRBS force of +-``amplitude`` N."""
    return ic.collect(ic.make_env("cart"), ic.signals.PRBS(amplitude=amplitude), n_steps=n_steps, seed=seed)


def record_pendulum_lqr(seeds, *, amplitude: float = 3.0, min_hold: int = 3, n_steps: int = 500,
                          ) -> list[ic.Trajectory]:
    """The pendulum held up by the LQR of its true linearisation at the upright, dithered by a PRBS of
    +-``amplitude`` N held at least ``min_hold`` steps; one episode per seed."""
    A, B = ic.identify("true", plant="pendulum").linearize(np.zeros(4), np.zeros(1))
    excitation = ic.signals.ClosedLoopExcitation(gain=ic.signals.stabilizing_gain(A, B),
                                                 dither=ic.signals.PRBS(amplitude=amplitude, min_hold=min_hold))
    return [ic.collect(ic.make_env("pendulum"), excitation, n_steps=n_steps, seed=s) for s in seeds]


def record_pendulum_closed_loop(seed: int = 0, *, n_steps: int = 400) -> ic.Trajectory:
    """The pendulum under :func:`idcontrol.signals.closed_loop_excitation` (the LQR of its finite-difference
    linearisation) with a PRBS dither of +-3 N held at least 3 steps."""
    env = ic.make_env("pendulum")
    exc = ic.signals.closed_loop_excitation(env, dither=ic.signals.PRBS(amplitude=3.0, min_hold=3))
    return ic.collect(env, exc, n_steps=n_steps, seed=seed)


def k_step_nrmse(model, trajs, k: int = 25) -> np.ndarray:
    """RMS error of the k-step prediction from every validation state (recorded inputs replayed),
    divided by each state's standard deviation over the validation data; shape (n_x,)."""
    errors = []
    for tr in trajs:
        starts = np.arange(tr.n_steps - k + 1)
        x = tr.x[starts]
        for i in range(k):
            x = model.predict(x, tr.u[starts + i])
        errors.append(x - tr.x[starts + k])
    e = np.concatenate(errors)
    return np.sqrt(np.mean(e ** 2, axis=0)) / np.concatenate([tr.x for tr in trajs]).std(axis=0)
