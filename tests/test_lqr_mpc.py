"""LQR and linear MPC (OSQP): the LQR equivalence, offset-free tracking, the cart, fallbacks."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from _rollout import rollout  # tests/_rollout.py: the controller tests' own minimal loop

import idcontrol as ic
from idcontrol.control import ControllerWarning, Task, cart_task, make_controller
from idcontrol.control.riccati import RiccatiWarning, riccati
from idcontrol.errors import ModelError
from idcontrol.models import Model

TIGHT = dict(eps_abs=1e-10, eps_rel=1e-10, polishing=True, max_iter=200000)


def _random_system(rng):
    n_x, n_u = int(rng.integers(2, 5)), int(rng.integers(1, 3))
    while True:
        A = rng.normal(size=(n_x, n_x))
        A *= rng.uniform(0.6, 1.3) / np.max(np.abs(np.linalg.eigvals(A)))   # stable or unstable
        B = rng.normal(size=(n_x, n_u))
        ctrb = np.hstack([np.linalg.matrix_power(A, k) @ B for k in range(n_x)])
        if np.linalg.matrix_rank(ctrb) == n_x and np.linalg.cond(ctrb) < 1e6:
            break
    M = rng.normal(size=(n_x, n_x))
    Q = M @ M.T + 0.1 * np.eye(n_x)
    R = np.diag(rng.uniform(0.1, 2.0, n_u))
    return A, B, Q, R


# --- the mathematics ------------------------------------------------------------------------------

@pytest.mark.parametrize("seed", range(12))
def test_unconstrained_mpc_with_riccati_terminal_cost_is_lqr(seed):
    """With P from the Riccati equation, MPC's first input equals dlqr's, for any horizon."""
    import control
    rng = np.random.default_rng(seed)
    A, B, Q, R = _random_system(rng)
    n_x = A.shape[0]
    task = Task(x_ref=np.zeros(n_x), Q=Q, R=R, horizon=int(rng.integers(1, 25)))
    ctrl = make_controller("mpc", ic.LinearModel(A, B, dt=0.1), task, **TIGHT)
    K, _, _ = control.dlqr(A, B, Q, R)
    for _ in range(3):
        x0 = rng.normal(size=n_x) * 3
        u = ctrl.act(x0)
        assert ctrl.last_info.success, ctrl.last_info.status
        np.testing.assert_allclose(u, -K @ x0, rtol=1e-8, atol=1e-8)    # measured: 2e-11 of max(1, |u|)
    # LQR itself is dlqr's gain
    lqr = make_controller("lqr", ic.LinearModel(A, B, dt=0.1), task)
    np.testing.assert_allclose(lqr.K, K, rtol=1e-8, atol=1e-10)


def test_mpc_is_lqr_about_a_nonzero_steady_state():
    """Tracking a reference: both regulate about the model's (x_s, u_s), and agree."""
    A = np.array([[0.9, 0.1], [0.0, 0.95]])
    B = np.array([[0.0], [0.1]])
    # only x[0] is tracked: the model decides x_s[1] = 1 and u_s = 0.5 (x = A x + B u)
    task = Task(x_ref=[1.0, 0.0], Q=np.diag([1.0, 0.1]), R=[[0.1]], tracked=[True, False], horizon=15)
    model = ic.LinearModel(A, B, dt=0.1)
    mpc = make_controller("mpc", model, task, **TIGHT)
    lqr = make_controller("lqr", model, task)
    # (models/steady.py weighs tracking 1e3 against proximity 1, hence ~1e-6, not exact)
    np.testing.assert_allclose(mpc.x_s, [1.0, 1.0], atol=1e-5)
    np.testing.assert_allclose(mpc.u_s, [0.5], atol=1e-5)
    for x in ([0.3, 0.0], [2.0, -1.0]):
        np.testing.assert_allclose(mpc.act(x), lqr.act(x), atol=1e-4)


def test_offset_free_with_respect_to_the_model():
    """A biased affine model: regulating about x_ref with u about 0 would settle off target."""
    dt = 0.1
    A = np.array([[1.0, dt], [0.0, 0.95]])
    B = np.array([[0.0], [dt]])
    c = np.array([0.0, 0.02])                                 # a constant push in the model
    model = ic.LinearModel(A, B, dt=dt, c=c)
    task = Task(x_ref=[1.0, 0.0], Q=np.diag([1.0, 0.1]), R=[[0.01]], u_min=[-5.0], u_max=[5.0], horizon=20)
    for name in ("mpc", "lqr"):
        ctrl = make_controller(name, model, task)
        x = np.zeros(2)
        for _ in range(300):
            x = model.predict(x, ctrl.act(x))
        np.testing.assert_allclose(x, task.x_ref, atol=2e-3, err_msg=name)
        assert ctrl.u_s[0] == pytest.approx(-0.2, rel=1e-6)   # cancels the model's push


def test_riccati_falls_back_without_crashing_on_redundant_coordinates():
    """A constant coordinate z = [p, v, 1]: an uncontrollable mode on the unit circle."""
    dt = 0.1
    A = np.array([[1.0, dt, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    B = np.array([[0.5 * dt**2], [dt], [0.0]])
    Q = np.diag([1.0, 0.1, 0.0])
    with pytest.warns(RiccatiWarning, match="discounted"):
        sol = riccati(A, B, Q, np.eye(1), where="test")
    assert sol.method.startswith("discounted") and not sol.exact
    assert np.all(np.isfinite(sol.P)) and np.linalg.eigvalsh(sol.P).min() > -1e-9
    # the gain still stabilises the controllable part
    assert np.max(np.abs(np.linalg.eigvals((A - B @ sol.K)[:2, :2]))) < 1
    model = ic.LinearModel(A, B, dt=dt)
    task = Task(x_ref=[1.0, 0.0, 1.0], Q=Q, R=[[1.0]], u_min=[-1.0], u_max=[1.0], horizon=10)
    with pytest.warns(RiccatiWarning):
        ctrl = make_controller("mpc", model, task)
    x = np.array([0.0, 0.0, 1.0])
    for _ in range(200):
        x = model.predict(x, ctrl.act(x))
    assert abs(x[0] - 1.0) < 1e-2 and all(h.success for h in ctrl.history)


# --- the cart ------------------------------------------------------------------------------------

def _least_squares_model(traj):
    X, U, Y = traj.transitions()
    AB = np.linalg.lstsq(np.hstack([X, U]), Y, rcond=None)[0].T
    return ic.LinearModel(AB[:, :2], AB[:, 2:], dt=traj.dt)


@pytest.mark.parametrize("identifier", ["dmdc", "least_squares"])
def test_cart_mpc_on_identified_model_reaches_goal_without_the_wall(cart, identifier):
    env, traj, task = cart
    model = _least_squares_model(traj) if identifier == "least_squares" else ic.identify("dmdc", traj)
    oracle = rollout(env, make_controller("mpc", ic.identify("true", traj), task), task, [0.0, 0.0], 300)
    res = rollout(env, make_controller("mpc", model, task), task, [0.0, 0.0], 300)
    assert not res.wall and res.x[:, 0].max() < task.x_max[0] < 30.0
    assert abs(res.x[-1, 0] - 29.0) < 1e-3 and abs(res.x[-1, 1]) < 1e-3
    assert res.n_fallbacks == 0
    assert res.cost / oracle.cost == pytest.approx(1.0, abs=0.02)
    # LQR on the same model, for comparison: with these weights (nearly time-optimal) the
    # saturated LQR brakes too late and touches the wall, which MPC's state bound prevents.
    lqr = rollout(env, make_controller("lqr", model, task), task, [0.0, 0.0], 300)
    assert lqr.wall and lqr.x[:, 0].max() >= 30.0 - 1e-9
    assert np.sum(task.violation(lqr.x) > 0) > 0 and np.all(task.violation(res.x) == 0)


def test_soft_state_bound_is_met_when_it_can_be(cart):
    """Without the bound MPC overshoots past 29.3 m; with x_max = 29.3 it does not."""
    env, traj, _ = cart
    model = ic.identify("true", traj)
    free = cart_task().with_(x_min=[-np.inf, -np.inf], x_max=[np.inf, np.inf])
    tight = cart_task(wall_margin=0.7)                                             # x_max = 29.3
    over = rollout(env, make_controller("mpc", model, free), free, [0.0, 0.0], 200)
    assert over.x[:, 0].max() > 29.3
    res = rollout(env, make_controller("mpc", model, tight), tight, [0.0, 0.0], 200)
    assert res.x[:, 0].max() <= 29.3 + 1e-3
    assert abs(res.x[-1, 0] - 29.0) < 1e-2


def test_solver_is_set_up_once_and_only_updated(cart, monkeypatch):
    import osqp
    env, traj, task = cart
    ctrl = make_controller("mpc", ic.identify("true", traj), task, qp_solver="osqp")
    calls = {"setup": 0, "update": 0}
    orig_update = osqp.OSQP.update

    def counting_setup(self, *a, **k):
        calls["setup"] += 1

    def counting_update(self, **k):
        calls["update"] += 1
        assert set(k) <= {"q", "l", "u", "Px", "Ax"}
        return orig_update(self, **k)

    monkeypatch.setattr(osqp.OSQP, "setup", counting_setup)
    monkeypatch.setattr(osqp.OSQP, "update", counting_update)
    rollout(env, ctrl, task, [0.0, 0.0], 20)
    assert calls == {"setup": 0, "update": 20}


def test_the_controller_solves_the_formulation_it_chose(cart):
    """osqp: the sparse QP (qp_sparse); daqp: the condensed one (qp_condensed); the same problem either way."""
    from idcontrol.control.qp_condensed import CondensedQP
    from idcontrol.control.qp_sparse import SparseQP
    env, traj, task = cart
    model = ic.identify("true", traj)
    sparse = make_controller("mpc", model, task, qp_solver="osqp", **TIGHT)
    condensed = make_controller("mpc", model, task, qp_solver="daqp")
    assert type(sparse.qp) is SparseQP and sparse.solver is sparse.qp.solver and not sparse.condensed
    assert type(condensed.qp) is CondensedQP and condensed.qp.qp_solver == "daqp" and condensed.condensed
    assert condensed.qp.sparse.layout == sparse.qp.layout          # condensed from the same assembly
    # at the bounds (accelerating, braking past the goal, 0.25 m from the wall) and inside them
    for x in ([0.0, 0.0], [29.5, 1.0], [28.5, 0.5], [28.9, -0.3]):
        np.testing.assert_allclose(sparse.act(x), condensed.act(x), atol=1e-5)


def test_daqp_is_set_up_once_and_only_updated(cart):
    """The DAQP path: one setup at construction, then per step one update of the linear term
    and bounds (no matrices, no active set while the previous plan is one step old) and one solve."""
    env, traj, task = cart
    ctrl = make_controller("mpc", ic.identify("true", traj), task, qp_solver="daqp")
    assert ctrl.qp_solver == "daqp" and ctrl.condensed

    class Counting:
        def __init__(self, model):
            self.model, self.calls = model, {"setup": 0, "update": 0, "solve": 0, "sense": 0}

        def setup(self, *a, **k):
            self.calls["setup"] += 1

        def update(self, **k):
            assert set(k) <= {"f", "bupper", "blower", "sense"}, sorted(k)
            self.calls["update"] += 1
            self.calls["sense"] += "sense" in k
            return self.model.update(**k)

        def solve(self):
            self.calls["solve"] += 1
            return self.model.solve()

    counting = ctrl.qp._dloop.model = Counting(ctrl.qp._dloop.model)
    rollout(env, ctrl, task, [0.0, 0.0], 20)
    # the first step starts cold (an explicit empty active set), the others from DAQP's own
    assert counting.calls == {"setup": 0, "update": 20, "solve": 20, "sense": 1}
    assert all(h.success for h in ctrl.history)


def test_inputs_stay_in_bounds_and_reset_clears_history(cart):
    env, traj, task = cart
    ctrl = make_controller("mpc", ic.identify("true", traj), task)
    res = rollout(env, ctrl, task, [-20.0, 5.0], 60)
    # saturated somewhere (DAQP's active bound is met to ~1e-12, not bit-exactly)
    assert np.all(res.u <= task.u_max) and np.all(res.u >= task.u_min) and np.any(np.abs(res.u) >= 10.0 - 1e-9)
    info = ctrl.last_info
    assert info.predicted_x.shape == (task.horizon + 1, 2) and info.predicted_u.shape == (task.horizon, 1)
    np.testing.assert_allclose(info.predicted_x[0], res.x[-2])
    assert info.solve_time >= info.solver_time > 0 and info.iterations > 0
    assert len(ctrl.history) == 60
    ctrl.reset()
    assert ctrl.history == [] and ctrl.last_info is None


# --- fallbacks -----------------------------------------------------------------------------------

def test_osqp_failure_is_recorded_and_the_fallbacks_used(cart):
    env, traj, task = cart
    model = ic.identify("true", traj)
    x = np.array([5.0, 1.0])
    # no previous plan: saturated LQR
    ctrl = make_controller("mpc", model, task, max_iter=1, qp_solver="osqp")
    with pytest.warns(ic.control.ControllerWarning, match="fallback 'lqr'"):
        u = ctrl.act(x)
    info = ctrl.last_info
    assert not info.success and info.fallback == "lqr" and info.status == "osqp: maximum iterations reached"
    np.testing.assert_allclose(u, np.clip(ctrl.u_s - ctrl.target.riccati.K @ (x - ctrl.x_s), -10, 10))
    # with a previous plan: its next input, while it lasts
    ctrl = make_controller("mpc", model, task, qp_solver="osqp")
    ctrl.act(x)
    plan = ctrl.last_info.predicted_u
    ctrl.solver.update_settings(max_iter=1)
    with pytest.warns(ic.control.ControllerWarning):
        u1 = ctrl.act(x)
    assert ctrl.last_info.fallback == "shifted_plan" and not ctrl.last_info.success
    np.testing.assert_allclose(u1, plan[1])
    for _ in range(task.horizon):
        u = ctrl.act(x)
    assert ctrl.last_info.fallback == "lqr"        # the plan has run out
    assert np.all(np.isfinite(u)) and abs(u[0]) <= 10


def test_daqp_failure_is_recorded_and_the_fallbacks_used(cart):
    """DAQP at its iteration limit is a failed solve: the shifted plan, then after a cold start
    (no plan) the saturated LQR; with the limit lifted the next solve is accepted again."""
    env, traj, task = cart
    model = ic.identify("true", traj)
    x = np.array([5.0, 1.0])
    ctrl = make_controller("mpc", model, task, qp_solver="daqp", daqp_settings={"iter_limit": 1})
    with pytest.warns(ic.control.ControllerWarning, match="fallback 'lqr'"):
        u = ctrl.act(x)          # cold: the saturated bounds of this state take tens of iterations
    assert not ctrl.last_info.success and ctrl.last_info.status == "daqp: iteration limit reached (-4)"
    np.testing.assert_allclose(u, np.clip(ctrl.u_s - ctrl.target.riccati.K @ (x - ctrl.x_s), -10, 10))
    ok = make_controller("mpc", model, task, qp_solver="daqp")
    ok.act(x)
    plan = ok.last_info.predicted_u
    ok.solver.settings = {"iter_limit": 1}
    with pytest.warns(ic.control.ControllerWarning, match="fallback 'shifted_plan'"):
        ok.act(np.array([-20.0, 5.0]))     # far from the plan: its active set is wrong
    assert ok.last_info.fallback == "shifted_plan"
    np.testing.assert_allclose(ok.last_info.predicted_u, plan[1:])
    ok.solver.settings = {"iter_limit": 2000}
    ok.act(x)
    assert ok.last_info.success and ok.last_info.fallback is None
    with pytest.raises(ic.errors.OptionError, match="unknown DAQP setting"):
        make_controller("mpc", model, task, qp_solver="daqp", daqp_settings={"iterations": 5})
    with pytest.raises(ic.errors.OptionError, match="relinearize=True needs qp_solver='osqp'"):
        make_controller("mpc", ic.identify("true", plant="pendulum"), ic.control.pendulum_task(), qp_solver="daqp",
                        relinearize=True)
    auto = make_controller("mpc", ic.identify("true", plant="pendulum"), ic.control.pendulum_task(), relinearize=True)
    assert auto.qp_solver == "osqp" and not auto.condensed


def test_daqp_without_state_bounds_takes_a_new_model():
    """No soft rows at all (the cart without its wall): DAQP has simple bounds only, and a new
    model is written into it like any other."""
    task = ic.control.cart_task().with_(x_min=None, x_max=None)
    a, b = ic.identify("true", plant="cart"), ic.identify("true", plant=ic.make_env("cart", mass=1.3))
    ctrl = make_controller("mpc", a, task, qp_solver="daqp")
    x = np.array([28.5, 0.5])
    u_a = ctrl.act(x)
    assert ctrl.update_model(b)
    u = ctrl.act(x)
    assert ctrl.last_info.success and np.all(np.abs(u) < 10.0)      # unsaturated: a clip would hide a difference
    assert abs(u[0] - u_a[0]) > 0.1
    np.testing.assert_allclose(u, make_controller("mpc", b, task, qp_solver="daqp").act(x), atol=1e-9)


class _NaNModel(Model):
    """The cart, but NaN for positions below ``-5`` (an identified model outside its data)."""

    name = "nan_cart"

    def __init__(self, dt):
        super().__init__(dt=dt, n_x=2, n_u=1)
        self.A = np.array([[1.0, dt], [0.0, 1.0]])
        self.B = np.array([[0.5 * dt**2], [dt]])

    def _predict(self, x, u):
        out = x @ self.A.T + u @ self.B.T
        out[x[:, 0] < -5.0] = np.nan
        return out

    def _casadi_expr(self, x, u):
        import casadi as ca
        f = ca.mtimes(ca.DM(self.A), x) + ca.mtimes(ca.DM(self.B), u)
        return ca.if_else(x[0] < -5.0, ca.DM.nan(2, 1), f)


@pytest.mark.parametrize("name, options", [("mpc", dict(relinearize=True)), ("nmpc", dict())])
def test_model_returning_nan_falls_back_to_finite_inputs(name, options):
    model = _NaNModel(1.0 / 30.0)
    task = cart_task(goal_position=0.0).with_(horizon=15)
    ctrl = make_controller(name, model, task, **options)
    x = np.array([-6.0, 0.0])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ic.control.ControllerWarning)
        for _ in range(5):
            u = ctrl.act(x)
            assert u.shape == (1,) and np.all(np.isfinite(u)) and abs(u[0]) <= 10.0
            x = x + np.array([x[1] / 30.0, u[0] / 30.0])
    assert any(h.fallback is not None and not h.success for h in ctrl.history)
    assert all(h.message or h.success for h in ctrl.history)


def test_model_that_is_nan_at_the_reference_is_rejected_clearly():
    model = _NaNModel(1.0 / 30.0)
    task = cart_task(goal_position=-10.0)
    with pytest.raises(ModelError, match="steady state"):
        make_controller("mpc", model, task)


def test_mpc_started_outside_the_state_bounds_stays_feasible_and_recovers(cart):
    env, traj, task = cart
    ctrl = make_controller("mpc", ic.identify("true", traj), task)
    x0 = [29.95, 0.0]                               # beyond x_max = 29.75, not yet at the wall
    assert task.violation(x0) > 0
    res = rollout(env, ctrl, task, x0, 90)
    assert all(h.success for h in res.infos)
    assert np.all(task.violation(res.x[15:]) == 0)  # back inside within half a second
    assert abs(res.x[-1, 0] - 29.0) < 1e-2 and not res.wall


def test_same_run_gives_the_same_iterations_and_inputs(cart):
    """Fixed adaptive_rho_interval: OSQP's path does not depend on timing."""
    env, traj, task = cart
    model = ic.identify("true", traj)
    a = rollout(env, make_controller("mpc", model, task), task, [0.0, 0.0], 80)
    b = rollout(env, make_controller("mpc", model, task), task, [0.0, 0.0], 80)
    assert [i.iterations for i in a.infos] == [i.iterations for i in b.infos]
    np.testing.assert_array_equal(a.u, b.u)


def test_auto_falls_back_to_sparse_osqp_when_the_condensed_hessian_is_numerically_indefinite():
    """DAQP's own verdict (its exit flag, by its name) comes first, then what idcontrol's Cholesky finds."""
    # an unstable model over a long horizon: the condensed Hessian's entries grow like A^N
    model = ic.LinearModel([[1.6, 0.1], [0.0, 1.3]], [[0.0], [1.0]], dt=0.1)
    task = ic.Task(x_ref=[0.0, 0.0], Q=[1.0, 1.0], R=[[1e-6]], u_min=[-1.0], u_max=[1.0], x_min=[-5.0, -5.0],
                   x_max=[5.0, 5.0], horizon=150)
    said = r"DAQP setup failed: daqp: nonconvex problem \(-5\) \(idcontrol's check of the QP: the Hessian is not " \
           r"numerically positive definite"
    with pytest.warns(ControllerWarning, match=said + ".*OSQP instead"):
        ctrl = ic.make_controller("mpc", model, task)
    assert ctrl.qp_solver == "osqp" and not ctrl.condensed
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ControllerWarning)
        u = ctrl.act(np.array([0.5, 0.0]))
    assert np.all(np.isfinite(u)) and abs(u[0]) <= 1.0
    assert ctrl.last_info.status.startswith("osqp: ")     # OSQP's own status, named as OSQP names it
    with pytest.raises(ic.errors.SolverError, match=said) as err:
        ic.make_controller("mpc", model, task, qp_solver="daqp")
    assert err.value.status == "daqp: nonconvex problem (-5)"


def test_daqp_statuses_are_daqps_own_names_and_flags():
    """A QP that DAQP finds infeasible when it solves, and one whose bounds cross at setup: the step's
    status and the error name DAQP's verdict as DAQP's documentation does, with its exit flag."""
    from idcontrol.control.daqp_qp import DAQP_EXITFLAGS, DAQPLoop, daqp_settings, daqp_status
    H, A = np.eye(2), np.array([[1.0, 1.0]])      # rows: simple bounds on v_1, v_2, then v_1 + v_2
    loop = DAQPLoop(H, A, np.zeros(2), np.array([-1.0, -1.0, -2.0]), np.array([1.0, 1.0, 2.0]), daqp_settings({}, "t"))
    v, _, ok, status, _, _ = loop.solve(np.array([1.0, -1.0]), np.array([-1.0, -1.0, -2.0]), np.array([1.0, 1.0, 2.0]))
    assert ok and status == "daqp: optimal (1)"
    np.testing.assert_allclose(v, [-1.0, 1.0], atol=1e-9)
    # v_1 + v_2 >= 5 with both in [-1, 1]: no point satisfies it
    _, _, ok, status, _, _ = loop.solve(np.zeros(2), np.array([-1.0, -1.0, 5.0]), np.array([1.0, 1.0, 6.0]))
    assert not ok and status == "daqp: infeasible (-1)"
    with pytest.raises(ic.errors.SolverError, match=r"^DAQP setup failed: daqp: infeasible \(-1\) \(idcontrol's "
                                                    r"check of the QP: 1 lower bound\(s\) above their upper bound\)$"):
        DAQPLoop(H, A, np.zeros(2), np.array([-1.0, 2.0, -2.0]), np.array([1.0, 1.0, 2.0]), daqp_settings({}, "t"))
    assert DAQP_EXITFLAGS[-6] == "initial working set overdetermined" and daqp_status(-9) == "daqp: exit flag -9"
