"""Nonlinear MPC (CasADi) on the cart-pole, and the linear controllers on the same identified model."""

from __future__ import annotations

import numpy as np
import pytest
from _rollout import rollout  # tests/_rollout.py: the controller tests' own minimal loop

import idcontrol as ic
from idcontrol.control import make_controller, pendulum_task

X0 = [0.0, 0.0, 0.1, 0.0]          # pole 0.1 rad off upright, cart at rest at 0
DT = 0.02


@pytest.fixture(scope="module")
def plant(pendulum_train):
    # 1000 closed-loop-excited steps: two episodes of 500 (the plant truncates at 500)
    assert sum(tr.n_steps for tr in pendulum_train) <= 1000
    return (ic.make_env("pendulum"), ic.identify("true", plant="pendulum"), ic.identify("sindyc", pendulum_train),
            pendulum_task())


def _reaches_target(res, task, within_s=5.0, band=0.02):
    """Cart within ``band`` m of the target from some time <= within_s to the end of the run."""
    inside = np.abs(res.x[:, 0] - task.x_ref[0]) <= band
    k = int(round(within_s / DT))
    return bool(np.all(inside[k:])) and len(res.x) > k


def test_nmpc_on_sindyc_keeps_the_pole_up_and_moves_the_cart(plant):
    env, true, sindyc, task = plant
    oracle = rollout(env, make_controller("nmpc", true, task), task, X0, 300)
    res = rollout(env, make_controller("nmpc", sindyc, task), task, X0, 300)
    for r in (oracle, res):
        assert not r.terminated and len(r.u) == 300
        assert np.all(task.violation(r.x) == 0)
        assert _reaches_target(r, task)
        assert np.max(np.abs(r.x[-50:, 2])) < 0.01          # upright at the end
        assert r.n_fallbacks == 0
    assert res.cost / oracle.cost == pytest.approx(1.0, abs=0.10)


@pytest.mark.parametrize("name, options", [("mpc", {}), ("mpc", {"relinearize": True}), ("lqr", {})])
def test_linear_controllers_on_the_same_model_keep_the_pole_up(plant, name, options):
    env, _, sindyc, task = plant
    res = rollout(env, make_controller(name, sindyc, task, **options), task, X0, 300)
    assert not res.terminated and np.max(np.abs(res.x[:, 2])) < np.radians(12)
    assert _reaches_target(res, task)
    assert res.n_fallbacks == 0


def test_relinearized_mpc_updates_matrix_values_in_place(plant):
    """With relinearize=True the constraint matrix values change, the pattern does not."""
    env, true, _, task = plant
    ctrl = make_controller("mpc", true, task, relinearize=True)
    A0 = ctrl.qp.Acon.csc_data().copy()
    res = rollout(env, ctrl, task, [0.0, 0.0, 0.3, 0.0], 60)            # 17 degrees: visibly nonlinear
    assert not res.terminated and all(i.success for i in res.infos)
    A1 = ctrl.qp.Acon.csc_data()
    assert A1.shape == A0.shape and not np.allclose(A1, A0)


def test_nmpc_warm_start_saves_iterations(plant):
    env, true, _, task = plant
    task = task.with_(horizon=25)
    warm = rollout(env, make_controller("nmpc", true, task), task, X0, 30)
    cold = rollout(env, make_controller("nmpc", true, task, warm_start=False), task, X0, 30)
    it_w = [i.iterations for i in warm.infos[1:]]
    it_c = [i.iterations for i in cold.infos[1:]]
    assert np.mean(it_w) < 0.7 * np.mean(it_c)
    np.testing.assert_allclose(warm.u, cold.u, atol=1e-3)     # the same optimum either way


@pytest.mark.parametrize("qpsol", ["qrqp", "osqp"])
def test_sqpmethod_agrees_with_ipopt(plant, qpsol):
    env, true, _, task = plant
    task = task.with_(horizon=20)
    ipopt = rollout(env, make_controller("nmpc", true, task), task, X0, 25)
    sqp = rollout(env, make_controller("nmpc", true, task, solver="sqpmethod", qpsol=qpsol), task, X0, 25)
    assert all(i.success for i in sqp.infos), {i.status for i in sqp.infos}
    np.testing.assert_allclose(sqp.u, ipopt.u, atol=1e-3)


def test_nmpc_started_outside_the_state_bounds_recovers(plant):
    env, true, _, task = plant
    task = task.with_(horizon=25)
    # beyond x_max = 2.7 m, inside the track, moving back (from rest the non-minimum-phase
    # cart-pole first has to move further out, past the 3 m end of the track)
    x0 = [2.8, -0.5, 0.0, 0.0]
    assert task.violation(x0) > 0
    res = rollout(env, make_controller("nmpc", true, task), task, x0, 100)
    assert not res.terminated and all(i.success for i in res.infos)
    assert np.all(task.violation(res.x[10:]) == 0)   # back inside within 0.2 s


def test_nmpc_first_input_respects_bounds_and_records_the_plan(plant):
    _, true, _, task = plant
    ctrl = make_controller("nmpc", true, task.with_(horizon=15))
    u = ctrl.act([0.0, 0.0, 0.35, 0.0])             # far enough over to saturate
    info = ctrl.last_info
    assert info.success and info.status == "Solve_Succeeded" and info.iterations > 0
    assert info.predicted_x.shape == (16, 4) and info.predicted_u.shape == (15, 1)
    assert np.all(np.abs(info.predicted_u) <= 10.0) and u[0] == pytest.approx(10.0, abs=1e-4)   # saturated
    # the plan satisfies the model's dynamics
    f = true.casadi_step()
    nxt = np.array([np.asarray(f(info.predicted_x[k], info.predicted_u[k]), dtype=float).ravel() for k in range(15)])
    np.testing.assert_allclose(nxt, info.predicted_x[1:], atol=1e-6)
    assert info.solve_time >= info.solver_time > 0


@pytest.mark.slow
def test_nmpc_jit_gives_the_same_inputs(plant):
    """Code generation (gcc) changes the speed, not the answer; the build takes a few seconds."""
    import shutil
    if shutil.which("gcc") is None:
        pytest.skip("no C compiler")
    env, true, _, task = plant
    task = task.with_(horizon=20)
    plain = rollout(env, make_controller("nmpc", true, task), task, X0, 10)
    jit = rollout(env, make_controller("nmpc", true, task, jit=True), task, X0, 10)
    np.testing.assert_allclose(jit.u, plain.u, atol=1e-8)


@pytest.mark.slow
def test_hard_pendulum_task_separates_the_controllers(plant):
    """pendulum_hard: NMPC keeps the pole up inside the bounds, the saturated LQR lets it fall."""
    from idcontrol.control import pendulum_hard_task
    env, true, _, _ = plant
    task = pendulum_hard_task()
    x0 = task.x0
    nmpc = rollout(env, make_controller("nmpc", true, task), task, x0, 250)
    lqr = rollout(env, make_controller("lqr", true, task), task, x0, 250)
    assert not nmpc.terminated and np.all(task.violation(nmpc.x) < 1e-3) and abs(nmpc.x[-1, 0] - 2.5) < 0.02
    assert np.max(np.abs(nmpc.x[:, 2])) > np.radians(18)      # it really leans far
    assert lqr.terminated
