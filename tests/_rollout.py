"""A minimal closed loop for the controller tests (test helper, not part of the package).

The package's one runner, with metrics, disturbances, noise and hooks, is
:func:`idcontrol.closed_loop.run_closed_loop`; this one only does what the controller
tests need and keeps them independent of it (a controller test should not fail
because the runner changed): reset the plant at ``x0``, then
``u = ctrl.act(x); env.step(u)`` until ``n_steps`` or termination.  Import it in a
test as ``from _rollout import rollout`` (pytest puts ``tests/`` on the path).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

__all__ = ["Rollout", "rollout"]


@dataclass(frozen=True)
class Rollout:
    """One closed-loop run.

    Attributes
    ----------
    x : ndarray, shape (n + 1, n_x)
        True states (row 0 = x0).
    u : ndarray, shape (n, n_u)
        Applied inputs.
    cost : float
        Sum over applied steps of ``task.stage_cost(x_k, u_k)``.
    terminated : bool
        The plant ended the episode.
    wall : bool
        The plant reported a wall contact (``info["clipped"]["wall"]``) at some step.
    solve_times : ndarray, shape (n,)
        Wall time of each ``act``, s.
    infos : tuple of StepInfo
    """

    x: np.ndarray
    u: np.ndarray
    cost: float
    terminated: bool
    wall: bool
    solve_times: np.ndarray
    infos: tuple

    @property
    def n_fallbacks(self) -> int:
        return sum(1 for i in self.infos if i is not None and i.fallback is not None)


def rollout(env, ctrl, task, x0, n_steps: int) -> Rollout:
    """Run ``ctrl`` on ``env`` from ``x0`` for ``n_steps`` steps (or until termination)."""
    obs, _ = env.reset(options={"state": np.asarray(x0, dtype=float)})
    ctrl.reset()
    xs, us, times, infos = [np.asarray(obs, dtype=float)], [], [], []
    terminated = wall = False
    for _ in range(n_steps):
        t0 = time.perf_counter()
        u = ctrl.act(xs[-1])
        times.append(time.perf_counter() - t0)
        infos.append(getattr(ctrl, "last_info", None))
        obs, _, terminated, truncated, info = env.step(u)
        wall |= bool(info.get("clipped", {}).get("wall", False))
        xs.append(np.asarray(obs, dtype=float))
        us.append(np.asarray(u, dtype=float))
        if terminated or truncated:
            break
    X, U = np.array(xs), np.array(us)
    cost = float(np.sum(task.stage_cost(X[:len(U)], U)))
    return Rollout(X, U, cost, bool(terminated), bool(wall), np.array(times), tuple(infos))
