"""Peer: do-mpc's MPC on the same discrete model, horizon, weights and bounds (the optional ``peers`` extra)."""

from __future__ import annotations

import warnings

import numpy as np


class DoMPC:
    """do-mpc's MPC on the same discrete model, horizon, weights and bounds as idcontrol's NMPC.

    ``do_mpc.model.Model("discrete")`` with ``x+ = model.casadi_step()(x, u)``; stage
    cost ``(x - x_s)' Q (x - x_s) + (u - u_s)' R (u - u_s)`` (``lterm``), terminal
    cost with idcontrol's ``P`` (``mterm``), no input-change penalty (``rterm`` 0),
    input bounds, and the finite state bounds as hard bounds (do-mpc's soft
    constraints are nonlinear constraints on x_0..x_{N-1}, not idcontrol's x_1..x_N;
    hard bounds give the same solution wherever they can be met).  do-mpc's own
    defaults otherwise (IPOPT with MUMPS, its warm start from the previous solution);
    IPOPT's output is silenced.
    """

    def __init__(self, ctrl, dt: float, x0):
        import casadi as ca
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")      # do-mpc warns about its optional ONNX / OPC UA parts
            import do_mpc
        task = ctrl.task
        f = ctrl.model.casadi_step()
        m = do_mpc.model.Model("discrete", "SX")
        x = m.set_variable("_x", "x", shape=(task.n_x, 1))
        u = m.set_variable("_u", "u", shape=(task.n_u, 1))
        m.set_rhs("x", f(x, u))
        m.setup()
        mpc = do_mpc.controller.MPC(m)
        mpc.set_param(n_horizon=task.horizon, t_step=dt, store_full_solution=False,
                      nlpsol_opts={"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": 0})
        dx, du = x - ca.DM(ctrl.x_s), u - ca.DM(ctrl.u_s)
        Q, R, P = ca.DM(task.Q), ca.DM(task.R), ca.DM(np.asarray(ctrl.P))
        mpc.set_objective(lterm=ca.bilin(Q, dx, dx) + ca.bilin(R, du, du), mterm=ca.bilin(P, dx, dx))
        mpc.set_rterm(u=0.0)
        mpc.bounds["lower", "_u", "u"] = task.u_min
        mpc.bounds["upper", "_u", "u"] = task.u_max
        mpc.bounds["lower", "_x", "x"] = task.x_min
        mpc.bounds["upper", "_x", "x"] = task.x_max
        mpc.setup()
        mpc.x0 = np.asarray(x0, dtype=float).reshape(-1, 1)
        mpc.set_initial_guess()
        self.mpc = mpc

    def step(self, x):
        u = self.mpc.make_step(np.asarray(x, dtype=float).reshape(-1, 1))
        ok = bool(self.mpc.solver_stats.get("success", False))
        return np.asarray(u, dtype=float).ravel(), ok


def dompc_available() -> str:
    """Empty if do-mpc imports, else why not."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            import do_mpc  # noqa: F401
    except ImportError as exc:
        return f"do-mpc is not installed (pip install -e \".[peers]\"): {exc}"
    return ""
