"""Tracking a time-varying reference with preview (Task.reference).

The controllers see ``task.reference.window(k dt, N, dt)`` at step k and aim at the
model's steady states along it.  The checks are against solutions computed here from
the textbook formulas, independently of idcontrol's QP builder:

* unconstrained MPC (sparse and condensed) with preview equals the finite-horizon LQ
  tracking solution (a backward Riccati recursion with the affine term);
* NMPC on a linear model equals MPC on it, input bounds active;
* LQR with the model's feed-forward tracks a slow sine (and without it would not);
* ``run_closed_loop`` scores a tracking task about ``reference.at(k dt)`` and the true
  plant's steady-state input.
"""

from __future__ import annotations

import numpy as np
import pytest

import idcontrol as ic
from idcontrol.control import Reference, Task, make_controller
from idcontrol.models import LinearModel
from idcontrol.models.interop import IdentityLifted

DT = 0.1
SPRING, DAMPING = 2.0, 0.5
TIGHT = dict(eps_abs=1e-10, eps_rel=1e-10, max_iter=200000, warm_start=False)


def _spring():
    """A damped mass on a spring (position, velocity): holding position r takes the force SPRING * r."""
    A = np.array([[1.0, DT], [-SPRING * DT, 1.0 - DAMPING * DT]])
    B = np.array([[0.0], [DT]])
    return A, B


def _targets(A, B, refs):
    """The steady state with the position on r and its input: [[A - I, B], [e_1', 0]] [x; u] = [0; r]."""
    M = np.vstack([np.hstack([A - np.eye(2), B]), [[1.0, 0.0, 0.0]]])
    sol = np.linalg.solve(M, np.vstack([np.zeros((2, len(refs))), refs[:, 0][None, :]]))
    return sol[:2].T, sol[2:].T                                    # (n, 2), (n, 1)


def _lq_tracking_first_input(A, B, Q, R, P, X_t, U_t, x0):
    """Finite-horizon LQ tracking by dynamic programming.

    min sum_{k<N} |x_k - xt_k|_Q^2 + |u_k - ut_k|_R^2 + |x_N - xt_N|_P^2,  x_{k+1} = A x_k + B u_k.
    Value V_k(x) = x'S_k x - 2 s_k'x + const; the optimal input u_k = -K_k x + g_k with
    G = R + B'S B, K = G^-1 B'S A, g = G^-1 (R ut_k + B's), and
    S_k = Q + K'RK + (A-BK)'S(A-BK),  s_k = Q xt_k + K'R(g - ut_k) - (A-BK)'S B g + (A-BK)'s.
    """
    N = U_t.shape[0]
    S, s = P, P @ X_t[N]
    for k in range(N - 1, -1, -1):
        G = R + B.T @ S @ B
        K = np.linalg.solve(G, B.T @ S @ A)
        g = np.linalg.solve(G, R @ U_t[k] + B.T @ s)
        Acl = A - B @ K
        s = Q @ X_t[k] + K.T @ R @ (g - U_t[k]) - Acl.T @ S @ B @ g + Acl.T @ s
        S = Q + K.T @ R @ K + Acl.T @ S @ Acl
    return -K @ x0 + g


def _spring_task(**changes):
    from scipy.linalg import solve_discrete_are
    A, B = _spring()
    Q, R = np.diag([10.0, 1.0]), np.array([[0.1]])
    ref = Reference.sines([0.0, 0.0], amplitude=[1.0, 0.0], period=3.0)
    fields = dict(x_ref=[0.0, 0.0], Q=Q, R=R, horizon=20, P=solve_discrete_are(A, B, Q, R),
                  tracked=np.array([True, False]), reference=ref, name="spring_tracking")
    fields.update(changes)
    return Task(**fields)


@pytest.mark.parametrize("qp_solver", ["osqp", "daqp"])
@pytest.mark.parametrize("name", ["mpc", "koopman_mpc"])
def test_unconstrained_tracking_mpc_is_the_lq_tracking_solution(name, qp_solver):
    A, B = _spring()
    task = _spring_task()
    model = LinearModel(A, B, dt=DT) if name == "mpc" else IdentityLifted(A, B, dt=DT)
    ctrl = make_controller(name, model, task, qp_solver=qp_solver, **TIGHT)
    rng = np.random.default_rng(0)
    x = np.array([0.3, -0.2])
    N = task.horizon
    for k in range(12):
        refs = task.reference.window(k * DT, N, DT)
        X_t, U_t = _targets(A, B, refs)
        u_lq = _lq_tracking_first_input(A, B, task.Q, task.R, task.P, X_t, U_t[:N], x)
        u = ctrl.act(x)
        assert ctrl.step_index == k + 1 and ctrl.last_info.success
        np.testing.assert_allclose(u, u_lq, atol=1e-6, err_msg=f"step {k}")
        x = A @ x + B @ u + 0.05 * rng.standard_normal(2)
    # the preview matters: the regulation problem about the nominal point gives another input
    regulation = make_controller(name, model, task.with_(reference=None), qp_solver=qp_solver, **TIGHT)
    assert np.max(np.abs(regulation.act(x) - u_lq)) > 0.1
    # reset() starts the preview again at t = 0
    ctrl.reset()
    x0 = np.array([0.3, -0.2])
    X_t, U_t = _targets(A, B, task.reference.window(0.0, N, DT))
    np.testing.assert_allclose(ctrl.act(x0), _lq_tracking_first_input(A, B, task.Q, task.R, task.P, X_t, U_t[:N], x0),
                               atol=1e-6)


def test_nmpc_on_a_linear_model_equals_mpc_with_a_reference():
    A, B = _spring()
    task = _spring_task(u_min=[-1.2], u_max=[1.2])   # the feed-forward 2 r(t) needs up to 2: saturates
    model = LinearModel(A, B, dt=DT)
    mpc = make_controller("mpc", model, task, qp_solver="osqp", **TIGHT)
    nmpc = make_controller("nmpc", model, task, tol=1e-10, warm_start=False)
    exact = make_controller("mpc", model, task, qp_solver="daqp")
    x = np.array([0.8, 0.5])
    saturated = 0
    for k in range(30):
        u_m, u_n = mpc.act(x), nmpc.act(x)
        assert nmpc.last_info.success and mpc.last_info.success
        np.testing.assert_allclose(u_n, u_m, atol=1e-5 * 2.4, err_msg=f"step {k}")
        np.testing.assert_allclose(exact.act(x), u_m, atol=1e-5 * 2.4, err_msg=f"step {k}")
        saturated += int(abs(u_m[0]) > 1.2 - 1e-6)
        x = A @ x + B @ u_m
    assert saturated >= 2        # the bounds were active along the loop


def test_lqr_feed_forward_tracks_a_slow_sine():
    A, B = _spring()
    # position and velocity tracked: the velocity reference is the derivative of the position's
    task = _spring_task(reference=Reference.sines([0.0, 0.0], amplitude=[1.0, 0.0], period=20.0, rates={0: 1}),
                        tracked=None)
    ctrl = make_controller("lqr", LinearModel(A, B, dt=DT), task)
    x = np.zeros(2)
    err = []
    for k in range(400):
        u = ctrl.act(x)
        x = A @ x + B @ u
        err.append(x[0] - task.reference.at((k + 1) * DT)[0])
    tail = np.abs(err[100:])
    # without the feed-forward the spring alone would leave a tracking error of about
    # SPRING / (SPRING + K_0) of the amplitude (computed here):
    K = ctrl.K
    static_no_ff = SPRING / (SPRING + K[0, 0])
    assert static_no_ff > 0.05
    assert tail.max() < 0.05, tail.max()


def test_closed_loop_cost_is_about_the_reference_and_the_plants_feed_forward():
    env = ic.make_env("pendulum")
    base = ic.control.pendulum_task(x_target=0.0)
    ref = Reference.sines(base.x_ref, amplitude=[0.3, 0.0, 0.0, 0.0], period=4.0, rates={0: 1})
    task = base.with_(reference=ref)
    true = ic.identify("true", plant=env)
    ctrl = make_controller("mpc", true, task)
    res = ic.run_closed_loop(env, ctrl, task, n_steps=150, seed=0, x0=[0.0, 0.0, 0.0, 0.0])
    n = res.u.shape[0]
    t = res.dt * np.arange(n + 1)
    np.testing.assert_allclose(res.references, ref.at(t))
    # the true plant's steady-state input at each reference point (the upright pendulum: zero force)
    U_t = np.array([true.steady_state(r, task.u_ref, selector=task.tracked)[1] for r in res.references[:n]])
    np.testing.assert_allclose(res.u_references, U_t, atol=1e-8)
    dx, du = res.x[:n] - res.references[:n], res.u - res.u_references
    cost = np.einsum("ki,ij,kj->", dx, task.Q, dx) + np.einsum("ki,ij,kj->", du, task.R, du)
    np.testing.assert_allclose(res.cost, cost, rtol=1e-12)
    # the cart follows the reference (the tilt it needs costs too), so the cost is well below holding still
    held = ic.run_closed_loop(env, make_controller("mpc", true, base), task, n_steps=150, seed=0,
                              x0=[0.0, 0.0, 0.0, 0.0])
    assert res.cost < 0.7 * held.cost
