"""Peer: do-mpc's MPC on the same discrete model, horizon, weights and bounds (the optional ``peers`` extra)."""

from __future__ import annotations

import warnings

import numpy as np

from ..passes import PeerStep

#: the IPOPT output do-mpc is run without (its own ``supress_ipopt_output``), with either set of options
_QUIET = {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": 0}


class DoMPC:
    """do-mpc's MPC on the same discrete model, horizon, weights and bounds as idcontrol's NMPC.

    ``do_mpc.model.Model("discrete")`` with ``x+ = model.casadi_step()(x, u)``; stage
    cost ``(x - x_s)' Q (x - x_s) + (u - u_s)' R (u - u_s)`` (``lterm``), terminal
    cost with idcontrol's ``P`` (``mterm``), no input-change penalty (``rterm`` 0),
    input bounds, and the finite state bounds as do-mpc's bounds, which it puts on
    ``x_1..x_N`` as idcontrol's soft bounds (hard: the same solution wherever they
    can be met, which is at every state of these closed loops).

    Parameters
    ----------
    ctrl : NonlinearMPC
        idcontrol's controller whose problem this is (only its data is read).
    dt : float
        Sampling period, s (do-mpc's ``t_step``).
    x0 : array-like
        The first state (do-mpc's initial guess holds it over the horizon).
    options : dict or None
        ``nlpsol_opts`` (with IPOPT's output silenced); None: do-mpc's defaults.
    shifted : bool
        Before each solve, shift do-mpc's previous solution and its multipliers one
        step forward (last step repeated) and put the measured state in as ``x_0``, as
        idcontrol does; False: do-mpc's own warm start (the previous solution as it is).
    """

    def __init__(self, ctrl, dt: float, x0, options: dict | None = None, shifted: bool = False):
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
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")      # set_param is deprecated in favour of mpc.settings
            mpc.set_param(n_horizon=task.horizon, t_step=dt, store_full_solution=False,
                          nlpsol_opts=self.solver_options(options))
        dx, du = x - ca.DM(ctrl.x_s), u - ca.DM(ctrl.u_s)
        Q, R, P = ca.DM(task.Q), ca.DM(task.R), ca.DM(np.asarray(ctrl.P))
        mpc.set_objective(lterm=ca.bilin(Q, dx, dx) + ca.bilin(R, du, du), mterm=ca.bilin(P, dx, dx))
        mpc.set_rterm(u=0.0)
        mpc.bounds["lower", "_u", "u"] = task.u_min
        mpc.bounds["upper", "_u", "u"] = task.u_max
        mpc.bounds["lower", "_x", "x"] = task.x_min
        mpc.bounds["upper", "_x", "x"] = task.x_max
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)   # casadi's numpy notice, raised inside do-mpc's setup
            mpc.setup()
        mpc.x0 = np.asarray(x0, dtype=float).reshape(-1, 1)
        mpc.set_initial_guess()
        self.mpc, self.shifted, self.N, self.n_x = mpc, bool(shifted), task.horizon, task.n_x
        if self.shifted:
            self._iw, self._ig = self._shift_indices()

    @staticmethod
    def solver_options(options: dict | None) -> dict:
        """The ``nlpsol_opts`` do-mpc is given: ``options`` (None: none, do-mpc's defaults) with IPOPT silenced."""
        return {**(options or {}), **_QUIET}

    def _shift_indices(self):
        """Gather indices moving every per-step block of do-mpc's variables and constraints one step forward."""
        import casadi as ca
        mpc, N = self.mpc, self.N
        n_w = mpc._opt_x.size
        idx = mpc._opt_x(ca.DM(np.arange(n_w, dtype=float)))
        iw = np.arange(n_w)
        for name, last in (("_x", N), ("_u", N - 1)):
            for k in range(last + 1):
                src = min(k + 1, last)
                dst_ix = np.asarray(ca.vertcat(*_flat(idx[name, k])), dtype=float).astype(int).ravel()
                src_ix = np.asarray(ca.vertcat(*_flat(idx[name, src])), dtype=float).astype(int).ravel()
                iw[dst_ix] = src_ix
        # constraints: x_0 = x (n_x rows), then one block per stage (the dynamics, and any nonlinear constraints)
        n_g = int(mpc.n_opt_lagr)
        ig = np.arange(n_g)
        per = (n_g - self.n_x) // N
        if per * N + self.n_x == n_g and per > 0:
            for k in range(N):
                src = min(k + 1, N - 1)
                ig[self.n_x + k * per:self.n_x + (k + 1) * per] = np.arange(self.n_x + src * per,
                                                                            self.n_x + (src + 1) * per)
        return iw, ig

    def shift_warm_start(self, x) -> None:
        """Shift do-mpc's last solution and multipliers one step forward, ``x`` as ``x_0`` (after a first solve)."""
        mpc = self.mpc
        if not mpc.flags["initial_run"]:
            return
        w = np.asarray(mpc.opt_x_num.cat, dtype=float).ravel()[self._iw]
        mpc.opt_x_num.master = _dm(w)
        mpc.opt_x_num["_x", 0, 0, -1] = np.ravel(x) / np.asarray(mpc._x_scaling.cat, dtype=float).ravel()
        mpc.lam_x_num = _dm(np.asarray(mpc.lam_x_num, dtype=float).ravel()[self._iw])
        mpc.lam_g_num = _dm(np.asarray(mpc.lam_g_num, dtype=float).ravel()[self._ig])

    def step(self, x):
        mpc = self.mpc
        x = np.asarray(x, dtype=float).reshape(-1, 1)
        if self.shifted:
            self.shift_warm_start(x)
        u = mpc.make_step(x)
        st = mpc.solver_stats
        return np.asarray(u, dtype=float).ravel(), PeerStep(ok=bool(st.get("success", False)),
                                                            iterations=int(st.get("iter_count", 0)),
                                                            solver_time=float(st.get("t_wall_total", 0.0)))


def _flat(entry):
    """A do-mpc struct entry (nested lists of DM) as a flat list of DM."""
    if isinstance(entry, (list, tuple)):
        return [e for item in entry for e in _flat(item)]
    return [entry]


def _dm(v):
    import casadi as ca
    return ca.DM(v)


def dompc_available() -> str:
    """Empty if do-mpc imports, else why not."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            import do_mpc  # noqa: F401
    except ImportError as exc:
        return f"do-mpc is not installed (pip install -e \".[peers]\"): its rows are missing ({exc})"
    return ""
