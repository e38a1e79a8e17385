"""Peer: deepctools' Robust DeePC (CasADi + IPOPT) on the same data, horizon, ``T_ini``, weights and targets.

deepctools 1.1.5 (``pip install deepctools``, the optional ``peers`` extra) solves

    min  1/2 ||Y_f g - y_ref||_Q^2 + 1/2 ||U_f g - u_ref||_R^2 + 1/2 lambda_y ||Y_p g - y_ini||^2 + 1/2 lambda_g ||g||^2
    s.t. U_p g = u_ini,  input and output bounds (hard)

(``init_RDeePCsolver(uloss="uus")``, ``sp_change=True`` so the targets are parameters),
as one ``casadi.nlpsol`` with IPOPT, built once; each ``solver_step`` starts IPOPT from
``pinv([U_p; Y_p]) [u_ini; y_ini]``.  Up to the factor 1/2 that is idcontrol's
``"deepc"`` with ``norm_g="l2"``, ``lambda_proj=0`` and a block-diagonal weight (the task's
``P`` on ``y_N``): :class:`DeepcTools` builds it from idcontrol's controller -- the same
trajectory (deepctools' Hankel matrix pairs ``ud[j]`` with ``yd[j]``; it is given the
outputs one sample later, ``yd[j] = y_{j+1}``, idcontrol's window), ``Q = blockdiag(Q, ..,
Q, P)``, ``R = blockdiag(R)``, ``lambda_g I``, ``lambda_y I``, the input bounds and the
finite output bounds, and at every step the controller's own targets
(:meth:`~idcontrol.control.deepc.DeePC.targets`) and the same window
(:class:`~idcontrol.window.IOWindow`, padded alike in the warm-up).  Output bounds are hard
in deepctools and soft in idcontrol: the same problem wherever they can be met.
"""

from __future__ import annotations

import contextlib
import io
import warnings

import numpy as np

from ...control.base import soft_bounded
from ...control.hankel import outputs_of
from ...window import IOWindow
from ..passes import PeerStep


class DeepcTools:
    """deepctools' Robust DeePC as a controller (``reset()``, ``act(y)``) for :func:`idcontrol.run_closed_loop`.

    Parameters
    ----------
    ctrl : DeePC
        idcontrol's controller whose problem this is (its data, options, task and targets are read).
    data : Trajectory
        The one trajectory ``ctrl`` was built from (deepctools takes one, no mosaic).
    options : dict or None
        ``casadi.nlpsol`` options for IPOPT (IPOPT's output silenced either way); None: IPOPT's defaults.

    Attributes
    ----------
    last_info : PeerStep
        The last step: IPOPT's success, iterations and its own time.
    """

    def __init__(self, ctrl, data, options: dict | None = None):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            import deepctools
        d, task = ctrl.data, ctrl.task
        if ctrl.norm_g != "l2" or ctrl.regularisation["lambda_proj"] != 0 or task.P is None:
            raise ValueError("deepctools solves the l2 problem without the projection regulariser and with a "
                             "block-diagonal weight: expected norm_g='l2', lambda_proj=0 and a task with P")
        if not np.isfinite(ctrl.regularisation["lambda_y"]):
            raise ValueError("deepctools' robust DeePC needs a finite lambda_y")
        Ti, N, m, p = d.T_ini, d.N, d.n_u, d.n_y
        u = np.asarray(data.u, dtype=float)
        y = outputs_of(data)[1:]
        T = u.shape[0]
        Q = np.kron(np.eye(N), task.Q)
        Q[-p:, -p:] = task.P
        R = np.kron(np.eye(N), task.R)
        g_dim = T - Ti - N + 1
        lam = ctrl.regularisation
        bidx = [int(i) for i in soft_bounded(task)]
        idx = {"u": list(range(m))}
        bounds = {"lbu": task.u_min.tolist(), "ubu": task.u_max.tolist()}
        if bidx:
            idx["y"] = bidx
            bounds.update(lby=task.x_min[bidx].tolist(), uby=task.x_max[bidx].tolist())
        self.options = dict(options or {})
        nlp = self.nlp_options(options)
        with contextlib.redirect_stdout(io.StringIO()):           # deepctools prints its set-up and timer
            self.dpc = deepctools.deepctools(m, p, T, Ti, N, u, y, Q, R, lambda_g=lam["lambda_g"] * np.eye(g_dim),
                                             lambda_y=lam["lambda_y"] * np.eye(Ti * p), sp_change=True,
                                             ineqconidx=idx, ineqconbd=bounds)
            self.dpc.init_RDeePCsolver(uloss="uus", opts=nlp)
        self.ctrl, self.task = ctrl, task
        self.window = IOWindow(m, p, Ti)
        self.u_pad = np.asarray(ctrl.u_s, dtype=float)
        self.reset()

    @staticmethod
    def nlp_options(options: dict | None) -> dict:
        """The ``casadi.nlpsol`` options deepctools is given: ``options`` (None: IPOPT's defaults), IPOPT silenced."""
        return {**(options or {}), "ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": 0}

    def last_problem(self):
        """``(p, r)`` of the last step, as :meth:`idcontrol.control.deepc.DeePC.last_problem`: the window and the
        targets deepctools was given."""
        return self._problem

    def reset(self) -> None:
        self.window.reset()
        self._k = 0
        self.last_info = None
        self.history = []
        self._problem = None

    def act(self, y) -> np.ndarray:
        y = np.asarray(y, dtype=float).reshape(-1)
        self.window.push_output(y)
        u_ini, y_ini = self.window.past(self.u_pad)
        U_t, Y_t = self.ctrl.targets(self._k)
        self._problem = (np.concatenate([u_ini.ravel(), y_ini.ravel()]), np.concatenate([U_t.ravel(), Y_t.ravel()]))
        col = (lambda a: np.asarray(a, dtype=float).reshape(-1, 1))  # noqa: E731 (deepctools takes columns)
        with contextlib.redirect_stdout(io.StringIO()):
            u_opt, _, _ = self.dpc.solver_step(col(u_ini), col(y_ini), col(U_t), col(Y_t))
        st = self.dpc.solver.stats()
        m = self.task.n_u
        u = np.asarray(u_opt, dtype=float).ravel()[:m]
        ok = bool(st.get("success", False)) and bool(np.all(np.isfinite(u)))
        if not np.all(np.isfinite(u)):
            u = self.u_pad.copy()
        u = np.minimum(np.maximum(u, self.task.u_min), self.task.u_max)
        self.window.push_input(u)
        self._k += 1
        self.last_info = PeerStep(ok=ok, iterations=int(st.get("iter_count", 0)),
                                  solver_time=float(st.get("t_wall_total", 0.0)))
        self.history.append(self.last_info)
        return u


def deepctools_available() -> str:
    """Empty if deepctools imports, else why not."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            import deepctools  # noqa: F401
    except ImportError as exc:
        return f"deepctools is not installed (pip install -e \".[peers]\"): its rows are missing ({exc})"
    return ""
