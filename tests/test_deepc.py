"""DeePC and SPC, the controllers built from data: the reduced QP is the full problem, LTI exactness, bad input.

The references are independent of the controllers' reduction: the full DeePC problem in
``g`` (with ``u = U_f g``, ``y = Y_f g``, the slack ``sigma`` and the output slacks as
variables) solved by DAQP, an active-set solver (exact, no tolerances to tune), and MPC
on the true model.
"""

from __future__ import annotations

import types
import warnings

import numpy as np
import pytest

import idcontrol as ic
from idcontrol.control.deepc_tuning import tune
from idcontrol.control.hankel import block_hankel, hankel_data
from idcontrol.errors import ControllerWarning, DataError, IncompatibleError, OptionError, ShapeError
from idcontrol.speed.peers.exact_deepc import deepc_objective, exact_deepc
from idcontrol.window import IOWindow

# --- references: the full problem in g by DAQP (idcontrol.speed.peers.exact_deepc) ------------------------------

def full_deepc(data, task, W, lam, p_vec, r, l1, l2, *, norm="l2"):
    """``(u_0, g, objective)`` of the full DeePC problem, solved exactly."""
    u0, g, obj, ok = exact_deepc(data, task, W, lam, p_vec, r, l1, l2, norm=norm)
    assert ok, "the reference QP was not solved"
    return u0, g, obj


# --- data -----------------------------------------------------------------------------------------------

def _cart_data(n_steps=200, noise=0.0, seed=0, amplitude=3.0):
    """PRBS data on the cart, small enough never to reach a wall or the speed clip (the data stay linear)."""
    env = ic.make_env("cart", measurement_noise=[noise, noise] if noise else 0.0,
                      noise_seed=seed + 2 if noise else None)
    return ic.collect(env, ic.signals.PRBS(amplitude=amplitude), n_steps=n_steps, seed=seed)


_NOISY = _cart_data(90, noise=0.01, seed=1)
# the reference at the position bound, approached at full force: the plan meets the bound
_BOUND_TASK = ic.Task(x_ref=[1.5, 0.0], Q=np.diag([1.0, 0.01]), R=[[0.001]], u_min=[-3.0], u_max=[3.0],
                      x_min=[-5.0, -np.inf], x_max=[1.5, np.inf], horizon=10, P=np.diag([5.0, 0.5]))


def _replay(ctrl, ys):
    """``act`` at the measured outputs ``ys`` in order; yields after each step."""
    ctrl.reset()
    for y in ys:
        ctrl.act(y)
        yield


# --- the reduced QP is the full DeePC problem ---------------------------------------------------------------

@pytest.mark.parametrize("options", [
    dict(lambda_g=1e-2, lambda_y=1e3, lambda_proj=0.0, T_ini=1),
    dict(lambda_g=1e-3, lambda_y=np.inf, lambda_proj=10.0, T_ini=1),
    dict(lambda_g=1e-1, lambda_y=1e2, lambda_proj=0.0, T_ini=2),
    dict(lambda_g=1e-2, lambda_y=1e3, lambda_proj=1e3, T_ini=3),
    dict(lambda_g=1e-2, lambda_y=1e3, lambda_proj=0.0, T_ini=1, qp_solver="osqp"),
], ids=["l2", "hard-sigma+projection", "T_ini=2", "defaults-like", "osqp"])
def test_reduced_qp_is_the_full_deepc_problem(options):
    """g eliminated, the QP in (u, a): the same first input as the full problem in g, output bound active."""
    task = _BOUND_TASK
    ctrl = ic.make_controller("deepc", _NOISY, task, **options)
    res = ic.run_closed_loop(ic.make_env("cart"), ctrl, task, n_steps=40, x0=(0.0, 0.0))
    lam = tuple(ctrl.regularisation[k] for k in ("lambda_g", "lambda_y", "lambda_proj"))
    worst, active = 0.0, 0
    for _ in _replay(ctrl, res.y[:40]):
        p_vec, r = ctrl.last_problem()
        u0, g, _ = full_deepc(ctrl.data, task, ctrl.output_weight(), lam, p_vec, r, ctrl.options.slack_l1,
                              ctrl.options.slack_l2)
        worst = max(worst, abs(ctrl.last_info.predicted_u[0, 0] - u0[0]) / 6.0)
        active += bool(np.any(ctrl.last_info.predicted_x[1:, 0] > 1.5 - 1e-4))
    assert ctrl.reduced.n_a == 10          # noisy data: every bounded output has its own direction of g
    assert active >= 4                     # the output bound is active in the plans
    # DAQP solves the reduced QP exactly; OSQP to its tolerances (measured within 1e-4 under three BLAS kernels)
    tol = 1e-3 if ctrl.qp_solver == "osqp" else 1e-6
    print(f"{ctrl.qp_solver}: first input within {worst:.1e} of the input range of the full problem's")
    assert worst < tol, f"first input off the full problem's by {worst:.2e} of the input range"


def test_l1_solves_the_full_l1_problem():
    """norm_g='l1' keeps g (OSQP): its answer is the full l1 problem's (DAQP, proximal point), objective and input."""
    task = _BOUND_TASK.with_(Q=np.diag([1.0, 0.1]), R=[[0.1]], horizon=8)
    data = _cart_data(60, noise=0.01, seed=1)
    lam = (1e-1, 1e3, 0.0)
    ctrl = ic.make_controller("deepc", data, task, lambda_g=lam[0], lambda_y=lam[1], lambda_proj=0.0, norm_g="l1",
                              T_ini=1, max_iter=100000)
    assert ctrl.reduced is None and ctrl.qp_solver == "osqp"
    res = ic.run_closed_loop(ic.make_env("cart"), ctrl, task, n_steps=6, x0=(0.0, 0.0))
    W = ctrl.output_weight()
    for _ in _replay(ctrl, res.y[:6]):
        p_vec, r = ctrl.last_problem()
        u0, g_ref, obj_ref = full_deepc(ctrl.data, task, W, lam, p_vec, r, 1e4, 1e2, norm="l1")
        obj = deepc_objective(ctrl.data, task, W, lam, p_vec, r, 1e4, 1e2, ctrl.last_g(), "l1")
        assert abs(obj - obj_ref) <= 1e-6 * max(1.0, abs(obj_ref)), (obj, obj_ref)
        assert abs(ctrl.last_info.predicted_u[0, 0] - u0[0]) / 6.0 < 1e-4
    print(f"l1: OSQP took up to {max(i.iterations for i in ctrl.history)} iterations a step")


# --- LTI exactness: DeePC on noise-free data of a linear plant is MPC on the true model ---------------------

@pytest.fixture(scope="module")
def cart_tracking():
    task = ic.control.TASKS["cart_tracking"]()
    x0 = (2.5, 0.0)
    mpc = ic.make_controller("mpc", ic.identify("true", plant=ic.make_env("cart")), task)
    oracle = ic.run_closed_loop(ic.make_env("cart"), mpc, task, n_steps=150, x0=x0)
    return task, x0, oracle, _cart_data(200)


@pytest.mark.parametrize("kind, options", [
    ("deepc", dict(lambda_y=np.inf, lambda_g=0.0, lambda_proj=0.0, T_ini=1)),
    ("deepc", dict(lambda_y=np.inf, lambda_g=0.0, lambda_proj=1.0, T_ini=1)),
    ("spc", dict(T_ini=1)),
], ids=["deepc-hard-sigma", "deepc-projection", "spc"])
def test_lti_exactness_against_mpc_on_the_true_model(cart_tracking, kind, options):
    """Theory: on noise-free data of a linear system, with sigma = 0, the data's predictor is the system's; with
    no regularisation of g in the row space of [U_p; Y_p; U_f] (lambda_g -> 0; the projection regulariser vanishes
    there) DeePC is MPC on the true model, with the same horizon, weights, Riccati terminal cost and bounds.
    ``T_ini = 1``, the lag: a longer window makes the least-squares one-step predictor of noise-free data (and
    so the steady states along the moving reference) non-unique."""
    task, x0, oracle, data = cart_tracking
    ctrl = ic.make_controller(kind, data, task, **options)
    assert ctrl.data.exact and ctrl.data.order == 2 and ctrl.reduced.n_a == 0
    res = ic.run_closed_loop(ic.make_env("cart"), ctrl, task, n_steps=150, x0=x0)
    worst = float(np.max(np.abs(res.u - oracle.u))) / 20.0
    print(f"{kind} {options}: first inputs within {worst:.1e} of the input range, cost ratio "
          f"{res.cost / oracle.cost:.6f}")
    assert worst < 1e-6
    assert round(res.cost / oracle.cost, 4) == 1.0


def test_spc_predictor_is_the_true_models(cart_tracking):
    """SPC's multi-step predictor from noise-free cart data equals the true model's, to 1e-8."""
    task, _, _, data = cart_tracking
    ctrl = ic.make_controller("spc", data, task.with_(horizon=20), T_ini=1)
    Phi_p, Phi_u = ctrl.predictor()
    A, B = ic.identify("true", plant=ic.make_env("cart")).linearize(np.zeros(2), np.zeros(1))
    N = 20
    O = np.vstack([np.linalg.matrix_power(A, k) for k in range(1, N + 1)])
    T = np.zeros((2 * N, N))
    for k in range(1, N + 1):
        for j in range(k):
            T[2 * (k - 1):2 * k, j] = (np.linalg.matrix_power(A, k - 1 - j) @ B).ravel()
    # the window z = (u_{t-1}, y_t): the past input has no effect, y_t = x_t
    assert np.max(np.abs(Phi_p[:, :1])) < 1e-8
    assert np.max(np.abs(Phi_p[:, 1:] - O)) < 1e-8 * np.max(np.abs(O))
    assert np.max(np.abs(Phi_u - T)) < 1e-8 * np.max(np.abs(T))


# --- the Hankel matrices ------------------------------------------------------------------------------------

def test_mosaic_hankel_has_no_column_across_an_episode():
    a, b = np.arange(6.0)[:, None], 100 + np.arange(5.0)[:, None]
    H = block_hankel([a, b], 3)
    assert H.shape == (3, 4 + 3)
    np.testing.assert_array_equal(H, np.hstack([block_hankel([a], 3), block_hankel([b], 3)]))
    # every column is consecutive samples of one trajectory
    assert np.all(np.diff(H, axis=0) == 1.0)


def test_outputs_follow_the_inputs_one_sample_later():
    tr = _cart_data(40)
    d = hankel_data(tr, 1, 5, where="test")
    # column 0: u_0..u_5 and y_1..y_6
    np.testing.assert_array_equal(d.U[:, 0], tr.u[:6, 0])
    np.testing.assert_array_equal(d.Y[:, 0].reshape(6, 2), tr.x[1:7])


def test_clipped_transitions_cut_the_trajectory():
    tr = _cart_data(120)
    clipped = np.zeros(120, dtype=bool)
    clipped[50] = True
    d = hankel_data(ic.Trajectory(x=tr.x, u=tr.u, dt=tr.dt, clipped=clipped), 1, 10, where="test")
    assert d.n_samples == (50, 69) and d.n_col == (50 - 10) + (69 - 10)


# --- the window and the warm-up -----------------------------------------------------------------------------

def test_window_pads_during_the_warm_up():
    w = IOWindow(1, 2, 3)
    w.push_output([1.0, 2.0])
    u, y = w.past(u_pad=[7.0])
    np.testing.assert_array_equal(u, [[7.0]] * 3)
    np.testing.assert_array_equal(y, [[1.0, 2.0]] * 3)
    w.push_input([0.5])
    w.push_output([3.0, 4.0])
    u, y = w.past(u_pad=[7.0])
    np.testing.assert_array_equal(u, [[7.0], [7.0], [0.5]])
    np.testing.assert_array_equal(y, [[1.0, 2.0], [1.0, 2.0], [3.0, 4.0]])
    assert not w.full
    for k in range(3):
        w.push_input([k]), w.push_output([k, k])
    assert w.full


def test_deepc_warms_up_for_T_ini_steps(cart_tracking):
    task, x0, _, data = cart_tracking
    ctrl = ic.make_controller("deepc", data, task, T_ini=3)
    env = ic.make_env("cart")
    y, _ = env.reset(options={"state": np.array(x0)})
    flags = []
    for _ in range(5):
        flags.append(ctrl.warming_up)
        u = ctrl.act(y)
        y, *_ = env.step(u)
    assert flags == [True, True, True, False, False]


# --- the loop: fallbacks, references, updates -----------------------------------------------------------------

def test_a_failed_solve_falls_back_to_a_finite_input_inside_the_bounds(cart_tracking):
    task, x0, _, data = cart_tracking
    ctrl = ic.make_controller("deepc", data, task, daqp_settings={"iter_limit": 1})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ControllerWarning)
        res = ic.run_closed_loop(ic.make_env("cart"), ctrl, task, n_steps=30, x0=x0)
    fallbacks = [i.fallback for i in res.step_info]
    assert fallbacks[0] == "lqr" and fallbacks.count(None) < 30
    assert np.all(np.isfinite(res.u)) and np.all(np.abs(res.u) <= 10.0)
    assert not res.terminated


def test_set_reference_moves_the_target_and_update_model_is_refused():
    data = _cart_data(200)
    task = ic.control.cart_task(goal_position=2.0, horizon=30)
    ctrl = ic.make_controller("deepc", data, task, lambda_y=np.inf)
    assert ctrl.set_reference([1.0, 0.0])
    np.testing.assert_allclose(ctrl.x_s, [1.0, 0.0], atol=1e-8)
    res = ic.run_closed_loop(ic.make_env("cart"), ctrl, task, n_steps=150, x0=(0.0, 0.0))
    assert abs(res.x[-1, 0] - 1.0) < 1e-2
    assert ctrl.update_model(ic.identify("dmdc", data)) is False


def test_fixed_input_reference_takes_u_ref_as_the_target():
    """``Task(input_reference="fixed")``: the targets are the reference and u_ref, not the data's steady state."""
    data = _cart_data(200)
    task = ic.control.cart_task(goal_position=2.0, horizon=30).with_(u_ref=[0.5])
    steady = ic.make_controller("deepc", data, task, lambda_y=np.inf)
    fixed = ic.make_controller("deepc", data, _with_input_reference(task, "fixed"), lambda_y=np.inf)
    np.testing.assert_allclose(steady.u_s, [0.0], atol=1e-8)         # the cart rests with no force
    np.testing.assert_array_equal(fixed.u_s, [0.5])
    np.testing.assert_array_equal(fixed.x_s, task.x_ref)
    U, Y = fixed.targets(0)
    np.testing.assert_array_equal(U, np.full((30, 1), 0.5))
    np.testing.assert_array_equal(Y, np.tile(task.x_ref, (30, 1)))


def _with_input_reference(task, value):
    """The task with an ``input_reference`` field (the attribute the controllers read)."""
    t = task.with_()
    object.__setattr__(t, "input_reference", value)
    return t


# --- make_controller: data for the direct controllers, models for the others ----------------------------------

def test_make_controller_refuses_a_model_for_deepc_and_data_for_mpc():
    data = _cart_data(200)
    task = ic.control.cart_task(horizon=20)
    with pytest.raises(IncompatibleError, match="built from recorded data, no model; expected a Trajectory"):
        ic.make_controller("deepc", ic.identify("dmdc", data), task)
    with pytest.raises(IncompatibleError, match=r"make_controller\('mpc'\): expected a model .* received recorded"):
        ic.make_controller("mpc", data, task)
    with pytest.raises(IncompatibleError, match="offset_free=True"):
        ic.make_controller("spc", data, task, offset_free=True)


@pytest.mark.parametrize("options, fragment", [
    (dict(lambda_g=-1.0), "lambda_g: expected a number >= 0"),
    (dict(lambda_y=0.0), "lambda_y: expected a number > 0"),
    (dict(norm_g="l3"), "norm_g"),
    (dict(T_ini=0), "T_ini: expected an int >= 1"),
    (dict(norm_g="l1", qp_solver="daqp"), "needs qp_solver='osqp'"),
    (dict(norm_g="l1", lambda_proj=np.inf), "needs norm_g='l2'"),
    (dict(lambda_gg=1.0), "got unknown option(s) 'lambda_gg'"),
])
def test_bad_options_are_refused(options, fragment):
    with pytest.raises(OptionError) as info:
        ic.make_controller("deepc", _cart_data(200), ic.control.cart_task(horizon=20), **options)
    assert fragment in str(info.value)


# --- bad data (each also a row of docs/reliability.md) ---------------------------------------------------------

def test_too_little_data_for_the_hankel_depth():
    with pytest.raises(DataError, match="too little data for the Hankel depth T_ini \\+ N = 1 \\+ 45 = 46"):
        ic.make_controller("deepc", _cart_data(30), ic.control.cart_task(), T_ini=1)


def test_too_few_samples_for_persistency_of_excitation_says_how_many_more():
    with pytest.raises(DataError, match=r"needs at least \(m \+ 1\)\(T_ini \+ N \+ n\) - 1 = 95 samples, received 60: "
                                        r"35 more samples needed"):
        ic.make_controller("deepc", _cart_data(60), ic.control.cart_task(horizon=45), T_ini=1)


def test_an_input_that_is_not_exciting_says_its_order():
    env = ic.make_env("cart")
    data = ic.collect(env, ic.signals.make_signal("sine", amplitude=2.0, frequency=0.5), n_steps=300, seed=0)
    with pytest.raises(DataError, match=r"persistently exciting of order 2 only"):
        ic.make_controller("deepc", data, ic.control.cart_task(horizon=20))


def test_T_ini_shorter_than_the_lag_is_detected_from_noise_free_data():
    tr = _cart_data(200)
    position = ic.Trajectory(x=tr.x[:, :1], u=tr.u, dt=tr.dt)      # the position alone: lag 2
    task = ic.Task(x_ref=[1.0], Q=[[1.0]], R=[[0.01]], u_min=[-10.0], u_max=[10.0], horizon=20)
    with pytest.raises(DataError, match="T_ini = 1 is shorter than the lag .* expected T_ini >= 2"):
        ic.make_controller("deepc", position, task, T_ini=1)
    assert ic.make_controller("deepc", position, task, T_ini=2).data.order == 2


def test_data_with_nan_is_refused_where_it_enters():
    tr = _cart_data(100)
    x = tr.x.copy()
    x[10, 1] = np.nan
    bad = types.SimpleNamespace(x=x, y=None, u=tr.u, dt=tr.dt, clipped=None, state_names=tr.state_names,
                                input_names=tr.input_names)
    with pytest.raises(DataError, match=r"data\[0\]\.x: expected finite values, received nan at sample 10"):
        ic.make_controller("deepc", bad, ic.control.cart_task(horizon=20))


def test_trajectories_of_different_sampling_periods_are_refused():
    a, b = _cart_data(100), _cart_data(100, seed=1)
    b = ic.Trajectory(x=b.x, u=b.u, dt=2 * b.dt)
    with pytest.raises(DataError, match=r"data\[1\]: expected the sampling period of data\[0\]"):
        ic.make_controller("spc", [a, b], ic.control.cart_task(horizon=20))


def test_trajectories_of_different_sizes_are_refused():
    a = _cart_data(100)
    b = ic.Trajectory(x=np.zeros((101, 3)), u=np.zeros((100, 1)), dt=a.dt)
    with pytest.raises(ShapeError, match=r"data\[1\]: expected n_u=1, n_y=2 like data\[0\]"):
        ic.make_controller("spc", [a, b], ic.control.cart_task(horizon=20))


# --- tuning by validation on held-out data ------------------------------------------------------------------------

def test_tune_picks_the_smallest_held_out_prediction_error():
    data = [_cart_data(150, noise=0.01, seed=s) for s in range(3)]
    task = ic.control.cart_task(horizon=15)
    t = tune(data, task, lambda_g=None, lambda_y=None, grid_g=(1e-4, 1e-2, 1.0), grid_y=(1e2, 1e4))
    assert t.errors.shape == (3, 2)
    i, j = np.unravel_index(np.argmin(t.errors), t.errors.shape)
    assert (t.lambda_g, t.lambda_y) == (t.grid_g[i], t.grid_y[j])
    assert np.all(np.isfinite(t.errors)) and t.n_validation > 0
    ctrl = ic.make_controller("deepc", data, task, lambda_g="validate", lambda_y=1e4)
    assert ctrl.tuning is not None and ctrl.regularisation["lambda_g"] == ctrl.tuning.lambda_g
    assert ctrl.tuning.lambda_y == 1e4
