"""Your own linear model under idcontrol's MPC: the MPT3 aircraft regulation problem.

The aircraft model of MPT3's regulation example, as python-control's
``examples/mpc_aircraft.ipynb`` writes it: 5 states, 2 inputs, discretised at
dt = 0.2 s; inputs bounded to [-5, 5] x [-6, 6]; the cost weighs four outputs
y = C x, so the state weight Q = C' diag(10, 10, 10, 10) C is singular (5 x 5 of rank
4); R = diag(3, 2); horizon 6 steps; the target is the steady state reached with the
input u_d = [0.8, -0.3].

The python-control ``StateSpace`` goes straight into ``ic.make_controller`` (it is
converted by ``ic.models.as_model``); the plant is a Gymnasium wrapper of the same
linear system (``ic.envs.LinearEnv``), and ``ic.run_closed_loop`` runs the loop.

    python examples/aircraft_mpc.py
"""

from __future__ import annotations

import numpy as np

import idcontrol as ic

DT = 0.2
A = np.array([[0.99, 0.01, 0.18, -0.09, 0.00],
              [0.00, 0.94, 0.00, 0.29, 0.00],
              [0.00, 0.14, 0.81, -0.90, 0.00],
              [0.00, -0.20, 0.00, 0.95, 0.00],
              [0.00, 0.09, 0.00, 0.00, 0.90]])
B = np.array([[0.01, -0.02],
              [-0.14, 0.00],
              [0.05, -0.20],
              [0.02, 0.00],
              [-0.01, 0.00]])
#: the outputs the cost weighs
C = np.array([[0, 1, 0, 0, -1],
              [0, 0, 1, 0, 0],
              [0, 0, 0, 1, 0],
              [1, 0, 0, 0, 0]], dtype=float)
U_MIN, U_MAX = np.array([-5.0, -6.0]), np.array([5.0, 6.0])
U_D = np.array([0.8, -0.3])


def aircraft_task(horizon: int = 6) -> ic.Task:
    """Regulate to the steady state of ``U_D`` with MPT3's weights (singular Q)."""
    x_d = np.linalg.solve(np.eye(5) - A, B @ U_D)
    Q = C.T @ np.diag([10.0, 10.0, 10.0, 10.0]) @ C
    return ic.Task(x_ref=x_d, u_ref=U_D, Q=Q, R=np.diag([3.0, 2.0]), u_min=U_MIN, u_max=U_MAX,
                   horizon=horizon, name="aircraft")


def main(n_steps: int = 60, verbose: bool = True):
    """Run the closed loop from rest; returns the :class:`~idcontrol.ClosedLoopResult`."""
    import control as ct

    sys = ct.ss(A, B, np.eye(5), 0, DT, states=[f"x{i}" for i in range(5)], inputs=["u0", "u1"])
    task = aircraft_task()
    ctrl = ic.make_controller("mpc", sys, task)        # a StateSpace is a model like any other
    plant = ic.envs.LinearEnv(A, B, dt=DT, u_min=U_MIN, u_max=U_MAX, max_steps=n_steps)
    res = ic.run_closed_loop(plant, ctrl, task, n_steps=n_steps, seed=0, x0=np.zeros(5))
    if verbose:
        with np.printoptions(precision=4, suppress=True):
            print(f"poles of the model (python-control): {np.sort_complex(ct.poles(sys))}")
            print(f"target x_d            = {task.x_ref}")
            print(f"state after {n_steps} steps = {res.x[-1]}")
            print(f"first inputs          = {res.u[:3].tolist()}")
            print(f"largest |u| per input = {np.abs(res.u).max(axis=0)} (bounds {U_MAX})")
            print(f"closed-loop cost {res.cost:.4g}, solver failures {sum(not s.success for s in ctrl.history)}")
    return res


if __name__ == "__main__":
    main()
