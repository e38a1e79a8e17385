"""Peer: python-control's MPC (``control.optimal.OptimalControlProblem``) on the same discrete linear system."""

from __future__ import annotations

import numpy as np

from ...control.base import soft_bounded


class PythonControlMPC:
    """python-control's optimal control problem on the same discrete linear system.

    In deviations from idcontrol's target ``(x_s, u_s)`` (as idcontrol's QP): cost
    ``sum_k dx' Q dx + du' R du`` over the horizon plus ``dx_N' P dx_N``
    (``quadratic_cost``), input bounds and the finite state bounds as linear trajectory
    constraints.  python-control has no soft constraints: the state bounds are hard,
    which gives the same solution as idcontrol's exact penalty wherever the hard
    problem is feasible (every oracle state here).  Built once; every step is one
    ``compute_trajectory`` (scipy SLSQP over the N + 1 inputs, shooting), with the
    default solver settings.
    """

    def __init__(self, ctrl, dt: float):
        import control as ct
        import control.optimal as opt
        from scipy.optimize import LinearConstraint
        task = ctrl.task
        n_x, n_u, N = task.n_x, task.n_u, task.horizon
        self.n_u, self.x_s, self.u_s = n_u, np.asarray(ctrl.x_s), np.asarray(ctrl.u_s)
        sys_ = ct.ss(np.asarray(ctrl.A_s), np.asarray(ctrl.B_s), np.eye(n_x), np.zeros((n_x, n_u)), dt=dt)
        cons = [LinearConstraint(np.hstack([np.zeros((n_u, n_x)), np.eye(n_u)]), task.u_min - self.u_s,
                                 task.u_max - self.u_s)]
        bidx = soft_bounded(task)
        if bidx.size:
            E = np.zeros((bidx.size, n_x + n_u))
            E[np.arange(bidx.size), bidx] = 1.0
            cons.append(LinearConstraint(E, task.x_min[bidx] - self.x_s[bidx], task.x_max[bidx] - self.x_s[bidx]))
        self.ocp = opt.OptimalControlProblem(
            sys_, np.arange(N + 1) * dt, opt.quadratic_cost(sys_, task.Q, task.R), trajectory_constraints=cons,
            terminal_cost=opt.quadratic_cost(sys_, np.asarray(ctrl.P), None))

    def step(self, x, previous_plan):
        guess = None
        if previous_plan is not None:
            p = np.asarray(previous_plan, dtype=float)
            guess = (np.vstack([p[1:], p[-1:], p[-1:]]) - self.u_s).T      # (n_u, N + 1), shifted
        res = self.ocp.compute_trajectory(np.asarray(x, dtype=float) - self.x_s, initial_guess=guess,
                                          print_summary=False)
        u0 = np.reshape(np.asarray(res.inputs, dtype=float), (self.n_u, -1))[:, 0] + self.u_s
        return u0, bool(res.success)
