"""Learning-based control: episodic refits, online updates in place, experiment design.

The mathematics first (recursive least squares continues the batch fit exactly; a
sliding-window refit is the batch SINDYc fit on the same window; a controller
updated in place equals one built on the new model, with the same solver object);
the scenarios built on them are tested in test_scenarios.py.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import idcontrol as ic
from idcontrol import signals
from idcontrol.control.linear_mpc import LinearMPC
from idcontrol.control.nonlinear_mpc import NonlinearMPC
from idcontrol.errors import DataError, IncompatibleError, OptionError
from idcontrol.learning import (
    Candidate,
    Dithered,
    KnownModels,
    LinearFamily,
    ParameterChange,
    ParametricModel,
    RecursiveDMDc,
    ReferenceSchedule,
    SINDyCFamily,
    SlidingWindowSINDYc,
    as_parametric,
    candidate_grid,
    design_excitation,
    family_of,
    informativity_score,
    run_online,
)


def _random_linear(rng, n_x=3, n_u=1):
    A = np.eye(n_x) + 0.05 * rng.normal(size=(n_x, n_x))
    B = rng.normal(size=(n_x, n_u))
    return A, B


# --- parametric families -------------------------------------------------------------------------

def test_linear_family_member_reproduces_dmdc(pendulum_dmdc):
    p = as_parametric(pendulum_dmdc)
    assert isinstance(p.family, LinearFamily) and p.is_linear
    rng = np.random.default_rng(0)
    x, u = rng.normal(size=(7, 4)), rng.normal(size=(7, 1))
    assert np.allclose(p.predict(x, u), pendulum_dmdc.predict(x, u), atol=1e-14)
    f = p.casadi_step()
    assert np.allclose(np.array(f(x[0], u[0])).ravel(), pendulum_dmdc.predict(x[0], u[0]), atol=1e-14)
    A, B = p.linearize(x[0], u[0])
    assert np.array_equal(A, pendulum_dmdc.A) and np.array_equal(B, pendulum_dmdc.B)


def test_sindyc_family_member_reproduces_the_fitted_model(pendulum_sindyc):
    p = as_parametric(pendulum_sindyc)
    assert isinstance(p.family, SINDyCFamily) and p.family.n_theta == 4 * len(pendulum_sindyc.terms)
    rng = np.random.default_rng(1)
    x, u = 0.1 * rng.normal(size=(6, 4)), rng.normal(size=(6, 1))
    assert np.allclose(p.predict(x, u), pendulum_sindyc.predict(x, u), rtol=1e-12, atol=1e-14)
    f = p.casadi_step()
    assert np.allclose(np.array(f(x[0], u[0])).ravel(), pendulum_sindyc.predict(x[0], u[0]), rtol=1e-12, atol=1e-14)
    for (a, b) in zip(p.linearize(x[0], u[0]), pendulum_sindyc.linearize(x[0], u[0])):
        assert np.allclose(a, b, rtol=1e-10, atol=1e-13)


def test_family_refuses_a_model_of_another_structure(pendulum_dmdc, pendulum_sindyc):
    with pytest.raises(IncompatibleError, match="linear model"):
        LinearFamily(4, 1, dt=0.02).theta_of(pendulum_sindyc)
    with pytest.raises(IncompatibleError, match="same library"):
        family_of(pendulum_sindyc).theta_of(pendulum_dmdc)
    with pytest.raises(DataError, match="expected 20 parameters"):
        ParametricModel(LinearFamily(4, 1, dt=0.02), np.zeros(7))


# --- estimators -----------------------------------------------------------------------------------

def test_recursive_least_squares_continues_the_batch_fit_exactly():
    """RLS without forgetting from P0 = (Phi'Phi)^-1 of the first data equals least squares on all data."""
    rng = np.random.default_rng(2)
    A, B = _random_linear(rng)
    X = rng.normal(size=(60, 3))
    U = rng.normal(size=(60, 1))
    Y = X @ A.T + U @ B.T + 0.01 * rng.normal(size=(60, 3))     # noisy: the fits differ from (A, B)
    first = ic.Trajectory(x=np.vstack([X[:20], Y[19]]), u=U[:20], dt=0.1)    # only used through P0
    Phi0 = np.hstack([X[:20], U[:20]])
    theta0 = np.linalg.lstsq(Phi0, Y[:20], rcond=None)[0]
    init = ic.LinearModel(theta0[:3].T, theta0[3:].T, dt=0.1)
    rls = RecursiveDMDc(init, forgetting=1.0, P0=np.linalg.inv(Phi0.T @ Phi0), max_trace=1e9)
    for k in range(20, 60):
        rls.update(X[k], U[k], Y[k])
    theta_all = np.linalg.lstsq(np.hstack([X, U]), Y, rcond=None)[0]
    A_rls, B_rls = rls.model.A, rls.model.B
    assert np.allclose(A_rls, theta_all[:3].T, atol=1e-9) and np.allclose(B_rls, theta_all[3:].T, atol=1e-9)
    assert first.n_steps == 20


def test_recursive_least_squares_with_forgetting_tracks_a_change():
    rng = np.random.default_rng(3)
    A1, B1 = _random_linear(rng)
    A2, B2 = A1 + 0.1 * rng.normal(size=A1.shape), 1.5 * B1
    rls = RecursiveDMDc(ic.LinearModel(A1, B1, dt=0.1), forgetting=0.95, P0=10.0)
    errs = []
    for k in range(400):
        A, B = (A1, B1) if k < 200 else (A2, B2)
        x, u = rng.normal(size=3), rng.normal(size=1)
        rls.update(x, u, A @ x + B @ u)
        errs.append(np.abs(np.hstack([rls.model.A - A, rls.model.B - B])).max())
    # data before the change keeps weight 0.95^200 = 3.5e-5 after 200 more steps
    assert errs[199] < 1e-8 and errs[205] > 0.1 and errs[-1] < 1e-3 * errs[205]


def test_sliding_window_refit_is_the_batch_fit_on_the_window(pendulum_data, pendulum_sindyc):
    """Fed the last `window` transitions, a refit gives fit_sindyc's coefficients (same threshold) on them."""
    thr = pendulum_sindyc.info["threshold"]
    window = 200
    seg = pendulum_data.segment(pendulum_data.n_steps - window, pendulum_data.n_steps)
    batch = ic.identify("sindyc", seg, threshold=thr)
    est = SlidingWindowSINDYc(pendulum_sindyc, window=window, every=window)
    changed = [est.update(x, u, xn) for x, u, xn in zip(*pendulum_data.transitions())]
    assert sum(changed) == pendulum_data.n_steps // window and changed[-1]
    assert np.allclose(est.model.theta.reshape(4, -1), batch.coefficients_, rtol=1e-7, atol=1e-10)


def test_known_models_switch_at_the_given_step(pendulum_dmdc, pendulum_sindyc):
    est = KnownModels({0: pendulum_dmdc, 3: pendulum_sindyc})
    flags = [est.update(None, None, None) for _ in range(5)]
    assert flags == [False, False, True, False, False] and est.model is pendulum_sindyc
    with pytest.raises(DataError, match="step 0"):
        KnownModels({2: pendulum_dmdc})


# --- controllers updated in place -------------------------------------------------------------------

def test_warm_started_riccati_update_equals_the_full_solution():
    from idcontrol.control.riccati import RiccatiSolution, riccati
    from idcontrol.control.riccati import riccati_update as _riccati_update
    rng = np.random.default_rng(4)
    A = np.array([[1.0, 0.02, 0, 0], [0, 1, -0.015, 0], [0, 0, 1, 0.02], [0, 0, 0.16, 1]])   # an unstable pole
    B = np.array([[0.0], [0.0195], [0.0], [-0.0146]])
    Q, R = np.diag([10.0, 1.0, 10.0, 1.0]), np.array([[0.1]])
    previous = riccati(A, B, Q, R)
    A2 = A + 0.01 * rng.normal(size=A.shape)
    exact = riccati(A2, B, Q, R)
    for start in (previous, RiccatiSolution(previous.P, np.zeros((1, 4)), "dare")):  # the zero gain destabilises
        got = _riccati_update(A2, B, Q, R, start, where="test")
        assert np.allclose(got.P, exact.P, rtol=1e-8) and np.allclose(got.K, exact.K, rtol=1e-8)


TIGHT = dict(eps_abs=1e-9, eps_rel=1e-9, polishing=True, max_iter=100000, warm_start=False)


def test_mpc_on_the_parametric_form_of_a_model_matches_mpc_on_the_model(pendulum_dmdc):
    task = ic.control.pendulum_task()
    a = LinearMPC(as_parametric(pendulum_dmdc), task, **TIGHT)
    b = ic.make_controller("mpc", pendulum_dmdc, task, **TIGHT)
    for x in ([0.0, 0.0, 0.1, 0.0], [0.5, -0.2, -0.05, 0.3]):
        assert np.allclose(a.act(x), b.act(x), atol=1e-6)


def test_mpc_update_in_place_equals_a_rebuild(pendulum_dmdc):
    task = ic.control.pendulum_task()
    other = ic.identify("true", plant=ic.make_env("pendulum", masspole=0.2, length=1.5))
    A2, B2 = other.linearize(np.zeros(4), np.zeros(1))
    m2 = ParametricModel(LinearFamily(4, 1, dt=0.02), np.hstack([A2, B2]).ravel())
    ctrl = LinearMPC(as_parametric(pendulum_dmdc), task, **TIGHT)
    solver = ctrl.solver
    x = np.array([0.2, 0.0, 0.08, -0.1])
    u_before = ctrl.act(x)
    assert ctrl.update_model(m2) and ctrl.solver is solver and ctrl.n_model_updates == 1
    fresh = LinearMPC(m2, task, **TIGHT)
    assert np.allclose(ctrl.P, fresh.P, rtol=1e-8)
    u_after = ctrl.act(x)
    assert np.allclose(u_after, fresh.act(x), atol=1e-6) and not np.allclose(u_after, u_before, atol=1e-3)
    # a new reference moves the target, not the solver
    assert ctrl.set_reference([0.5, 0.0, 0.0, 0.0]) and ctrl.solver is solver
    assert np.allclose(ctrl.act(x), LinearMPC(m2, task.with_(x_ref=[0.5, 0, 0, 0]), **TIGHT).act(x), atol=1e-6)


def test_a_controller_refuses_an_unusable_model(pendulum_dmdc):
    ctrl = LinearMPC(as_parametric(pendulum_dmdc), ic.control.pendulum_task())
    with pytest.raises(DataError, match="finite"):
        ParametricModel(LinearFamily(4, 1, dt=0.02), np.full(20, np.nan))
    bad = ParametricModel(LinearFamily(4, 1, dt=0.02), np.full(20, 1e200))     # predictions overflow
    assert not ctrl.update_model(bad)
    assert np.array_equal(ctrl.model.theta, as_parametric(pendulum_dmdc).theta)
    assert ctrl.n_refused_updates == 1 and np.all(np.isfinite(ctrl.act([0, 0, 0.05, 0])))


def test_parametric_nmpc_update_changes_parameters_only(pendulum_sindyc, pendulum_data):
    task = ic.control.pendulum_task().with_(horizon=15)
    ctrl = NonlinearMPC(pendulum_sindyc, task, parametric=True, tol=1e-9, warm_start=False)
    solver = ctrl.solver
    x = np.array([0.1, 0.0, 0.06, 0.0])
    u0 = ctrl.act(x)
    ref = ic.make_controller("nmpc", pendulum_sindyc, task, tol=1e-9, warm_start=False)
    assert np.allclose(u0, ref.act(x), atol=1e-5)      # the same NLP as without parameters
    seg = pendulum_data.segment(0, 150)
    other = ic.identify("sindyc", seg, threshold=0.0)
    assert ctrl.update_model(other) and ctrl.solver is solver
    fresh = NonlinearMPC(other, task, parametric=True, tol=1e-9, warm_start=False)
    assert np.allclose(ctrl.act(x), fresh.act(x), atol=1e-5)
    assert not ctrl.update_model(ic.identify("dmdc", seg))   # another structure: refused, not rebuilt
    assert ctrl.solver is solver


# --- the online loop ---------------------------------------------------------------------------------

def test_parameter_change_switches_and_reset_restores():
    env = ParameterChange(ic.make_env("pendulum"), 3, {"masspole": 0.2})
    env.reset(seed=0)
    for k in range(5):
        env.step(np.zeros(1))
        assert env.unwrapped.params.masspole == (0.1 if k < 3 else 0.2)
    env.reset(seed=0)
    assert env.unwrapped.params.masspole == 0.1
    with pytest.raises(OptionError, match="mass_pole"):
        ParameterChange(ic.make_env("pendulum"), 3, {"mass_pole": 0.2})


def test_reference_schedule():
    ref = ReferenceSchedule.shuttle([1.0, 0.0], [0.0, 0.0], 2.0, 7.0)
    assert ref.times == (0.0, 2.0, 4.0, 6.0)
    assert ref.at(0.0)[0] == 1.0 and ref.at(1.99)[0] == 1.0 and ref.at(2.0)[0] == 0.0 and ref.at(6.5)[0] == 0.0
    with pytest.raises(DataError, match="increasing"):
        ReferenceSchedule((1.0,), ((0.0,),))


def test_run_online_records_updates_and_checks_the_controller(pendulum_dmdc, pendulum_data):
    task = ic.control.pendulum_task()
    env = ParameterChange(ic.make_env("pendulum"), 20, {"length": 1.5})
    est = RecursiveDMDc(pendulum_dmdc, data=pendulum_data)
    res = run_online(env, LinearMPC(as_parametric(pendulum_dmdc), task), task, 40, estimator=est,
                     x0=[0, 0, 0.05, 0])
    assert res.n_steps == 40 and res.updated.all() and res.theta.shape == (41, 20)
    assert np.all(res.update_times > 0) and res.update_time_stats()["n"] == 40
    assert np.isclose(res.cost, res.stage_cost.sum()) and res.window_cost(0, 0.4) < res.cost
    class FixedPolicy:            # acts, but cannot take a new model
        def reset(self):
            pass

        def act(self, x):
            return np.zeros(1)

    with pytest.raises(DataError, match="update_model"):
        run_online(env, FixedPolicy(), task, 5, estimator=est)
    with pytest.raises(OptionError, match="estimater"):
        run_online(env, LinearMPC(as_parametric(pendulum_dmdc), task), task, 5, estimater=est)


def test_an_estimator_goes_to_run_closed_loop_directly(pendulum_dmdc, pendulum_data):
    task = ic.control.pendulum_task()
    ref = ReferenceSchedule.shuttle([0.2, 0, 0, 0], [0, 0, 0, 0], 0.3, 1.0)

    def plant():
        return ParameterChange(ic.make_env("pendulum"), 10, {"length": 1.5})

    def ctrl():
        return LinearMPC(as_parametric(pendulum_dmdc), task)

    res = ic.run_closed_loop(plant(), ctrl(), task, 30, 0,
                             model_update=RecursiveDMDc(pendulum_dmdc, data=pendulum_data), reference=ref,
                             x0=[0, 0, 0.05, 0])
    assert res.updated.all() and res.update_times.shape == (30,)
    assert res.references[14, 0] == 0.2 and res.references[15, 0] == 0.0      # 0.3 s = step 15
    # run_online is this loop: without a dither its wrapper changes nothing
    online = run_online(plant(), ctrl(), task, 30, estimator=RecursiveDMDc(pendulum_dmdc, data=pendulum_data),
                        reference=ref, x0=[0, 0, 0.05, 0])
    np.testing.assert_array_equal(online.x, res.x)
    np.testing.assert_array_equal(online.u, res.u)
    assert online.cost == pytest.approx(res.cost, rel=1e-12)


def test_run_online_hands_a_known_change_over_at_its_step():
    task = ic.control.pendulum_task()
    k_change, n = 20, 40
    before = ic.identify("true", plant=ic.make_env("pendulum"))
    after = ic.identify("true", plant=ic.make_env("pendulum", length=1.5))
    ref = ReferenceSchedule.shuttle([0.3, 0, 0, 0], [0, 0, 0, 0], 0.6, 2.0)

    def run(estimator=None):
        env = ParameterChange(ic.make_env("pendulum"), k_change, {"length": 1.5})
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return run_online(env, LinearMPC(before, task), task, n, estimator=estimator, reference=ref,
                              x0=[0, 0, 0.05, 0])

    known, fixed = run(KnownModels({0: before, k_change: after})), run()
    # the model arrives after step k_change - 1, so step k_change is the first to act on it
    assert np.flatnonzero(known.updated).tolist() == [k_change - 1] and not fixed.updated.any()
    lin = {m: np.hstack(m.linearize(np.zeros(4), np.zeros(1))) for m in (before, after)}
    np.testing.assert_array_equal(known.linearization[:k_change], [lin[before]] * k_change)
    np.testing.assert_array_equal(known.linearization[k_change:], [lin[after]] * (n + 1 - k_change))
    np.testing.assert_array_equal(known.u[:k_change], fixed.u[:k_change])
    assert not np.allclose(known.u[k_change:], fixed.u[k_change:])
    # the reference schedule reached the controller through the dither wrapper: the cart goes to 0.3 m and back
    assert known.x_ref[0, 0] == 0.3 and known.x_ref[30, 0] == 0.0 and np.max(known.x[:30, 0]) > 0.1


def test_online_names_and_the_dither_wrapper():
    from idcontrol import closed_loop
    assert ParameterChange is closed_loop.ParameterChange and ReferenceSchedule is closed_loop.ReferenceSchedule
    task = ic.control.pendulum_task()
    calls = []

    class Inner:
        name, model = "inner", "m0"

        def update_model(self, model):
            calls.append(model)
            self.model = model
            return True

    wrapped = Dithered(Inner(), np.zeros((3, 1)), task.u_min, task.u_max)
    assert wrapped.update_model("m1") and calls == ["m1"] and wrapped.model == "m1"
    assert not hasattr(wrapped, "set_reference")       # what the wrapped controller lacks, the wrapper lacks
    with pytest.raises(AttributeError, match="nonsense"):
        wrapped.nonsense


# --- episodic learning and experiment design (library level) ----------------------------------------------

def test_learn_episodic_checks_its_options():
    env = ic.make_env("pendulum")
    with pytest.raises(OptionError, match="n_steps_per_episode"):
        ic.learn_episodic(env, "dmdc", "lqr", ic.control.pendulum_task(), 2, n_steps_per_episode=10)
    with pytest.raises(DataError, match="n_episodes"):
        ic.learn_episodic(env, "dmdc", "lqr", ic.control.pendulum_task(), 0)


def test_learn_episodic_adds_each_episode_to_the_data():
    env = ic.make_env("pendulum")
    out = ic.learn_episodic(env, "dmdc", "lqr", ic.control.pendulum_task(), 2, n_initial=60, n_steps=30,
                            x0=[0, 0, 0.05, 0], dither=signals.PRBS(amplitude=0.3, min_hold=2))
    assert [e.n_train for e in out.episodes] == [60, 90] and len(out.data) == 3
    assert np.allclose(out.data[1].u, out.episodes[0].result.u)     # the applied (dithered) input is recorded
    assert np.all(np.isfinite(out.cost_ratios)) and out.episodes[1].oracle is not out.episodes[0].oracle


def test_informativity_score_and_design(pendulum_data):
    score = informativity_score(pendulum_data, "logdet", "dmdc")
    Phi = np.hstack(pendulum_data.transitions()[:2])
    assert np.isclose(score, np.linalg.slogdet(Phi.T @ Phi)[1])
    assert informativity_score(pendulum_data, "pe_order") >= 5
    assert np.isfinite(informativity_score(pendulum_data, "logdet", "sindyc"))
    env = ic.make_env("pendulum", max_steps=100)
    cands = candidate_grid("prbs", amplitude=[0.5, 4.0], min_hold=[3])
    design = design_excitation(env, cands, 100, seeds=(0,), u_bound=5.0)
    assert design.best == Candidate("prbs", {"amplitude": 4.0, "min_hold": 3})
    assert design.score_of(cands[0]) < design.score_of(cands[1])
    with pytest.raises(OptionError, match="criteria"):
        design_excitation(env, cands, 100, criteria="logdet")

