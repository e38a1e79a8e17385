"""The real-time iteration of the NMPC (solver="rti") against a tightly converged IPOPT solution.

Along closed loops driven by RTI on the true plant, the same NLP is solved at every
visited state by IPOPT at tol 1e-10: RTI's first input must be within 1 % of the input
range of it, the closed-loop cost within 0.5 % of the loop run with full convergence,
and the hard pendulum must need no fallback and no IPOPT rescue.
"""

from __future__ import annotations

import numpy as np
import pytest

import idcontrol as ic
from idcontrol.control import make_controller

#: task preset -> (start, closed-loop steps)
LOOPS = {"pendulum": ([0.0, 0.0, 0.1, 0.0], 80), "pendulum_hard": ([0.0, 0.0, 0.3, 0.0], 80)}
TIGHT = dict(tol=1e-10, max_iter=500)


def _errors_along_rti_loop(task, x0, n, **rti_options):
    """Run RTI on the true pendulum; per step |u_rti - u_converged| / range at the visited state."""
    model = ic.identify("true", plant="pendulum")
    rti = make_controller("nmpc", model, task, solver="rti", **rti_options)
    exact = make_controller("nmpc", model, task, **TIGHT)
    res = ic.run_closed_loop(ic.make_env("pendulum"), rti, task, n_steps=n, seed=0, x0=x0)
    span = task.u_max - task.u_min
    errors = []
    for k, x in enumerate(res.y[:-1]):
        u = exact.act(x)
        assert exact.last_info.success, (k, exact.last_info.status)
        errors.append(float(np.max(np.abs(res.u[k] - u) / span)))
    return np.array(errors), res, rti


@pytest.mark.parametrize("task_name", list(LOOPS))
def test_rti_first_input_is_the_converged_one_and_the_cost_within_half_a_percent(task_name):
    x0, n = LOOPS[task_name]
    task = ic.control.TASKS[task_name]()
    err, res, rti = _errors_along_rti_loop(task, x0, n)
    assert err.max() <= 0.01, (int(err.argmax()), err.max())
    statuses = [h.status for h in rti.history]
    assert statuses[0].startswith("ipopt (first sample)") and all(s.startswith("rti") for s in statuses[1:])
    assert res.metrics.n_fallbacks == 0 and rti.n_rescues == 0
    full = ic.run_closed_loop(ic.make_env("pendulum"),
                              make_controller("nmpc", ic.identify("true", plant="pendulum"), task, **TIGHT),
                              task, n_steps=n, seed=0, x0=x0)
    assert abs(res.cost / full.cost - 1.0) <= 0.005, res.cost / full.cost


def test_rti_takes_more_iterations_where_the_step_is_large():
    """A push on the pole (0.1 rad, -0.5 rad/s) moves the optimum far within a sample: one
    Gauss-Newton step on the old plan's linearisation is then percents of the input range off
    (measured 2.4 %); the safeguard's second step is within 1e-5 of the converged input."""
    task = ic.control.pendulum_task()
    model = ic.identify("true", plant="pendulum")
    exact = make_controller("nmpc", model, task, **TIGHT)
    span = float(task.u_max[0] - task.u_min[0])

    def pushed(max_iter):
        ctrl = make_controller("nmpc", model, task, solver="rti", rti_max_iter=max_iter)
        env = ic.make_env("pendulum")
        obs, _ = env.reset(options={"state": np.zeros(4)})
        for _ in range(30):
            obs, *_ = env.step(ctrl.act(obs))
        x = obs + np.array([0.0, 0.0, 0.1, -0.5])
        u = ctrl.act(x)
        return ctrl.last_info.status, abs(float(u[0] - exact.act(x)[0])) / span

    status, err = pushed(3)
    assert status == "rti (2 iterations)" and err < 1e-4, (status, err)
    status, err = pushed(1)
    assert "above rti_step_tol" in status and err > 0.01, (status, err)


def test_a_failed_qp_is_solved_by_ipopt_not_a_fallback():
    task = ic.control.pendulum_hard_task()
    model = ic.identify("true", plant="pendulum")
    ctrl = make_controller("nmpc", model, task, solver="rti", daqp_settings={"iter_limit": 1})
    res = ic.run_closed_loop(ic.make_env("pendulum"), ctrl, task, n_steps=10, seed=0, x0=[0.0, 0.0, 0.3, 0.0])
    rescued = [h for h in ctrl.history[1:] if h.status.startswith("ipopt (qp failed")]
    assert rescued and ctrl.n_rescues == len(rescued)
    assert res.metrics.n_fallbacks == 0 and all(h.success for h in ctrl.history)
    ctrl.reset()
    assert ctrl.n_rescues == 0


def test_rti_on_a_long_horizon_tracks_the_converged_solution():
    """A 2.4 s horizon (120 steps), as a swing-up needs: still within 1 % of the converged input."""
    task = ic.control.pendulum_hard_task().with_(horizon=120)
    err, res, rti = _errors_along_rti_loop(task, [0.0, 0.0, 0.3, 0.0], 20)
    assert err.max() <= 0.01, (int(err.argmax()), err.max())
    assert res.metrics.n_fallbacks == 0 and rti.n_rescues == 0


def test_rti_tracks_a_reference_like_ipopt():
    base = ic.control.pendulum_task(x_target=0.0)
    ref = ic.control.Reference.sines(base.x_ref, amplitude=[0.3, 0.0, 0.0, 0.0], period=3.0, rates={0: 1})
    task = base.with_(reference=ref)
    err, res, _ = _errors_along_rti_loop(task, [0.0, 0.0, 0.0, 0.0], 60)
    assert err.max() <= 0.01, (int(err.argmax()), err.max())
    assert res.u_references is not None


@pytest.mark.parametrize("options, match", [({"rti_step_tol": 0.0}, "rti_step_tol"),
                                            ({"rti_max_iter": 0}, "rti_max_iter"),
                                            ({"daqp_settings": {"nope": 1}}, "unknown DAQP setting")])
def test_rti_options_are_checked(options, match):
    with pytest.raises(ic.errors.OptionError, match=match):
        make_controller("nmpc", ic.identify("true", plant="pendulum"), ic.control.pendulum_task(), solver="rti",
                        **options)


def test_rti_without_state_bounds():
    """No soft rows (the cart without its wall): the QP has input bounds only."""
    task = ic.control.cart_task().with_(x_min=None, x_max=None)
    model = ic.identify("true", plant="cart")
    rti = make_controller("nmpc", model, task, solver="rti")
    res = ic.run_closed_loop(ic.make_env("cart"), rti, task, n_steps=60, seed=0, x0=[0.0, 0.0])
    full = ic.run_closed_loop(ic.make_env("cart"), make_controller("nmpc", model, task, **TIGHT), task, n_steps=60,
                              seed=0, x0=[0.0, 0.0])
    assert res.metrics.n_fallbacks == 0 and rti.n_rescues == 0
    assert abs(res.cost / full.cost - 1.0) <= 1e-4
