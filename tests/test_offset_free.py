"""Offset-free MPC and NMPC: a constant disturbance or a model mismatch leaves no steady-state offset.

Each case runs the same controller with and without ``offset_free=True`` (and an estimator
of the input disturbance), so a test fails if the disturbance model or the target
calculation stops working: without it the offset is centimetres, with it below 5 mm.
``python -m pytest -q -s tests/test_offset_free.py -k "push or mismatched"`` prints the offsets
(the table in docs/control.md).
"""

import warnings

import gymnasium as gym
import numpy as np
import pytest

import idcontrol as ic
from idcontrol.closed_loop import Disturbance
from idcontrol.control.offset_free import set_disturbance
from idcontrol.errors import IncompatibleError


def _final_offset(env, model, task, controller, n_steps, *, offset_free, disturbance=None, estimator="kf"):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ctrl = ic.make_controller(controller, model, task, offset_free=offset_free)
        est = ic.make_estimator(estimator, model, disturbance="input") if offset_free else None
        res = ic.run_closed_loop(env, ctrl, task, n_steps=n_steps, disturbance=disturbance, estimator=est)
    assert not res.terminated
    return abs(res.x[-1, 0] - task.x_ref[0]), res


def test_cart_mpc_under_a_constant_push():
    env = ic.make_env("cart")
    model = ic.identify("true", plant="cart")
    task = ic.control.cart_task()
    push = Disturbance(kind="step", magnitude=1.0, target="input")
    plain, _ = _final_offset(env, model, task, "mpc", 400, offset_free=False, disturbance=push)
    free, res = _final_offset(env, model, task, "mpc", 400, offset_free=True, disturbance=push)
    print(f"\ncart, MPC, 1 N push: final offset {plain:.2g} m without, {free:.2g} m offset-free")
    assert plain > 0.02                      # measured 3.7 cm: the target ignores the push
    assert free < 0.005                      # measured 4e-14 m
    assert np.all(np.abs(res.u) <= 10.0 + 1e-12)


@pytest.mark.slow
def test_pendulum_nmpc_under_a_constant_push():
    env = ic.make_env("pendulum")
    model = ic.identify("true", plant="pendulum")
    task = ic.control.pendulum_task()
    push = Disturbance(kind="step", magnitude=0.3, target="input")
    plain, _ = _final_offset(env, model, task, "nmpc", 400, offset_free=False, disturbance=push, estimator="ekf")
    free, res = _final_offset(env, model, task, "nmpc", 400, offset_free=True, disturbance=push, estimator="ekf")
    print(f"\npendulum, NMPC, 0.3 N push: final offset {plain:.2g} m without, {free:.2g} m offset-free")
    assert plain > 0.02                      # measured 3.4 cm
    assert free < 0.005
    assert res.metrics.n_fallbacks == 0


class SpringOnASlope(gym.Env):
    """A plant of our own that no identified linear model gets right at the target.

    A unit mass on a hardening spring, with damping and a slope:
    x'' = u - 2 x - 3 x^3 - 0.5 x' - 0.4, semi-implicit Euler at dt = 0.05 s, |u| <= 5.
    A linear model fitted around the origin has the wrong static gain at x = 0.5 m.
    """

    dt = 0.05

    def __init__(self):
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(2,), dtype=np.float64)
        self.action_space = gym.spaces.Box(-5.0, 5.0, shape=(1,), dtype=np.float64)
        self.state = np.zeros(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.state = np.zeros(2)
        return self.state.copy(), {}

    def step(self, action):
        u = float(np.clip(action, -5.0, 5.0)[0])
        x, v = self.state
        acc = u - 2.0 * x - 3.0 * x**3 - 0.5 * v - 0.4
        v = v + self.dt * acc
        self.state = np.array([x + self.dt * v, v])
        return self.state.copy(), 0.0, False, False, {}


def test_identified_linear_model_on_a_mismatched_plant_of_our_own():
    env = SpringOnASlope()
    data = [ic.collect(env, ic.signals.PRBS(amplitude=2.0, min_hold=10), n_steps=400, seed=s) for s in range(2)]
    model = ic.identify("dmdc", data)
    task = ic.Task(x_ref=[0.5, 0.0], Q=[10.0, 1.0], R=[[0.01]], u_min=[-5.0], u_max=[5.0], horizon=30,
                   tracked=np.array([True, False]))
    plain, _ = _final_offset(env, model, task, "mpc", 300, offset_free=False)
    free, _ = _final_offset(env, model, task, "mpc", 300, offset_free=True)
    print(f"\nspring on a slope, DMDc + MPC: final offset {plain:.2g} m without, {free:.2g} m offset-free")
    assert plain > 0.01                      # measured 1.8 cm: DMDc has no affine term for the slope
    assert free < 0.005                      # measured 8e-12 m
    lqr_free, _ = _final_offset(env, model, task, "lqr", 300, offset_free=True)
    assert lqr_free < 0.005


def test_offset_free_needs_an_estimator_of_the_input_disturbance():
    model = ic.identify("true", plant="cart")
    task = ic.control.cart_task()
    ctrl = ic.make_controller("mpc", model, task, offset_free=True)
    with pytest.raises(IncompatibleError, match="disturbance='input'"):
        ic.run_closed_loop(ic.make_env("cart"), ctrl, task, n_steps=5)
    with pytest.raises(IncompatibleError, match="disturbance='input'"):
        ic.run_closed_loop(ic.make_env("cart"), ctrl, task, n_steps=5, estimator=ic.make_estimator("kf", model))


def test_offset_free_refuses_a_lifted_model_and_a_non_bool():
    env = ic.make_env("cart")
    dmdc = ic.identify("dmdc", ic.collect(env, ic.signals.PRBS(amplitude=5.0), n_steps=200, seed=0))
    with pytest.raises(IncompatibleError, match="lifted recursion"):
        ic.make_controller("koopman_mpc", dmdc, ic.control.cart_task(), offset_free=True)
    with pytest.raises(TypeError, match="offset_free"):
        ic.make_controller("mpc", dmdc, ic.control.cart_task(), offset_free="yes")


# --- the per-step target update: a shift of the target, checked against the full recomputation ---------

def _fresh(name, model, task, d):
    """A controller built from scratch on the model with disturbance ``d``: the full target calculation."""
    from idcontrol.control import controller_class
    from idcontrol.control.offset_free import offset_free_model
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        opts = {"parametric": True} if name == "nmpc" else {}
        return controller_class(name)(offset_free_model(model).with_theta(d), task, **opts)


def _spring_data():
    env = SpringOnASlope()
    return [ic.collect(env, ic.signals.PRBS(amplitude=2.0, min_hold=10), n_steps=300, seed=s) for s in range(2)]


def _cases():
    cart = ic.make_env("cart")
    cart_data = ic.collect(cart, ic.signals.PRBS(amplitude=10.0), n_steps=300, seed=0)
    spring_task = ic.Task(x_ref=[0.5, 0.0], Q=[10.0, 1.0], R=[[0.01]], u_min=[-5.0], u_max=[5.0], horizon=30,
                          tracked=np.array([False, False]))
    return {
        # linear (DMDc): the shift is exact for any change of d
        "dmdc cart tracking": (ic.identify("dmdc", cart_data), ic.control.TASKS["cart_tracking"]()),
        # nonlinear (the true pendulum): equilibrium and tracked states fix the linearisation point
        "true pendulum tracking": (ic.identify("true", plant="pendulum"), ic.control.TASKS["pendulum_tracking"]()),
        # nothing tracked, a slope: the target's state and the point u_s + d move with d
        "dmdc spring untracked": (ic.identify("dmdc", _spring_data()), spring_task),
    }


CASES = _cases()


@pytest.mark.parametrize("case", sorted(CASES))
@pytest.mark.parametrize("name", ["mpc", "lqr"])
def test_the_cheap_target_update_computes_the_full_recomputation(case, name):
    model, task = CASES[case]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ctrl = ic.make_controller(name, model, task, offset_free=True)
    A_s, P, x_s0 = ctrl.A_s, ctrl.target.riccati, ctrl.x_s.copy()
    for d in ([0.3], [-0.7], [1.9]):
        assert set_disturbance(ctrl, d)
        assert ctrl.A_s is A_s and ctrl.target.riccati is P          # the cheap path was taken: no new linearisation
        fresh = _fresh(name, model, task, d)
        if case == "dmdc spring untracked":
            # the target's state itself moves with d here (not only u_s): the sensitivity is at work
            assert abs(ctrl.x_s[0] - x_s0[0]) > 1e-3
        np.testing.assert_allclose(ctrl.x_s, fresh.x_s, rtol=0, atol=1e-9)
        np.testing.assert_allclose(ctrl.u_s, fresh.u_s, rtol=0, atol=1e-9)
        assert abs(ctrl.steady_residual - fresh.steady_residual) < 1e-9
        # independent of steady_state: x_s is an equilibrium of f(., . + d) with the tracked states on x_ref
        f = model.predict(ctrl.x_s, ctrl.u_s + np.asarray(d))
        assert np.linalg.norm(f - ctrl.x_s) < 1e-8 * (1 + np.linalg.norm(ctrl.x_s))
        np.testing.assert_allclose(ctrl.x_s[task.tracked], task.x_ref[task.tracked], atol=1e-9)
        if task.reference is not None:
            for k in (0, 37):
                ctrl._k = fresh._k = k
                _, X, U = ctrl._preview(task.horizon)
                _, Xf, Uf = fresh._preview(task.horizon)
                np.testing.assert_allclose(X, Xf, rtol=0, atol=1e-8)
                np.testing.assert_allclose(U, Uf, rtol=0, atol=1e-8)
            ctrl._k = fresh._k = 0
        x = ctrl.x_s + 0.05
        ctrl.reset()
        fresh.reset()
        np.testing.assert_allclose(ctrl.act(x), fresh.act(x), rtol=0, atol=1e-7)
        if name == "mpc":           # the QP of that step, vectors and matrices
            qp, qf = ctrl.qp_data(), fresh.qp_data()
            for a, b in ((qp.q, qf.q), (qp.l, qf.l), (qp.u, qf.u)):
                fin = np.isfinite(b)
                np.testing.assert_array_equal(np.isfinite(a), fin)
                np.testing.assert_allclose(a[fin], b[fin], rtol=1e-9, atol=1e-8)
            np.testing.assert_allclose(qp.P.toarray(), qf.P.toarray(), rtol=1e-9, atol=1e-9)
            np.testing.assert_allclose(qp.A.toarray(), qf.A.toarray(), rtol=1e-9, atol=1e-9)


def test_a_nonlinear_model_whose_linearisation_point_moves_is_relinearised():
    # SINDYc of the spring with its cubic term, nothing tracked: u_s + d moves with d, so the
    # linearisation in use no longer holds; the update must then equal the full recomputation
    model = ic.identify("sindyc", _spring_data())
    assert not model.is_linear
    _, task = CASES["dmdc spring untracked"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ctrl = ic.make_controller("mpc", model, task, offset_free=True)
    A_s = ctrl.A_s
    assert set_disturbance(ctrl, [0.8])
    assert ctrl.A_s is not A_s
    fresh = _fresh("mpc", model, task, [0.8])
    np.testing.assert_allclose(ctrl.x_s, fresh.x_s, atol=1e-9)
    np.testing.assert_allclose(ctrl.u_s, fresh.u_s, atol=1e-9)
    np.testing.assert_allclose(ctrl.A_s, fresh.A_s, atol=1e-12)


@pytest.mark.slow
def test_the_cheap_target_update_of_the_nmpc_computes_the_full_recomputation():
    model, task = CASES["true pendulum tracking"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ctrl = ic.make_controller("nmpc", model, task, offset_free=True)
    A_s = ctrl.A_s
    for d in ([0.3], [-0.7]):
        assert set_disturbance(ctrl, d)
        assert ctrl.A_s is A_s
        fresh = _fresh("nmpc", model, task, d)
        np.testing.assert_allclose(ctrl.x_s, fresh.x_s, atol=1e-9)
        np.testing.assert_allclose(ctrl.u_s, fresh.u_s, atol=1e-9)
        np.testing.assert_allclose(ctrl.P, fresh.P, rtol=1e-9, atol=1e-9)
        _, X, U = ctrl._preview(task.horizon)
        _, Xf, Uf = fresh._preview(task.horizon)
        np.testing.assert_allclose(X, Xf, atol=1e-8)
        np.testing.assert_allclose(U, Uf, atol=1e-8)


def test_the_per_point_targets_of_a_nonlinear_model_follow_the_disturbance():
    from idcontrol.control.offset_free import offset_free_model
    from idcontrol.control.tracking import SteadyStates
    model = ic.identify("sindyc", _spring_data())
    _, task = CASES["dmdc spring untracked"]
    family_model = offset_free_model(model)
    refs = np.array([[0.2, 0.0], [0.5, 0.0], [0.8, 0.0]])
    along = SteadyStates(family_model, task)
    along(refs)
    points = [list(hit[5]) for hit in along._cache.values()]
    # 0.5: the linearisation points move (nothing is tracked), so the points are solved again;
    # 0.5 + 1e-12: they move by ~1e-12 and are shifted instead
    for d, relinearised in (([0.5], True), ([0.5 + 1e-12], False)):
        m = family_model.with_theta(d)
        along = along.input_shifted(m, None, None)
        X, U = along(refs)
        Xf, Uf = SteadyStates(m, task)(refs)
        np.testing.assert_allclose(X, Xf, rtol=0, atol=1e-9)
        np.testing.assert_allclose(U, Uf, rtol=0, atol=1e-9)
        now = [list(hit[5]) for hit in along._cache.values()]
        assert (now != points) == relinearised
        points = now
