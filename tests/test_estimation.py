"""State estimators against independent references: python-control's dlqe, batch least squares, a textbook KF.

The references are written here from the textbook, not from the package: the maximum a
posteriori trajectory of a linear-Gaussian model is a weighted least-squares problem
(its last state is the Kalman filter's estimate, the whole trajectory the RTS
smoother's), solved densely with numpy.
"""

import warnings

import numpy as np
import pytest

import idcontrol as ic
from idcontrol.closed_loop import ClosedLoopResult
from idcontrol.data import stack_transitions
from idcontrol.errors import DataError, IncompatibleError, OptionError, ShapeError
from idcontrol.estimation import EstimatorWarning, make_estimator
from idcontrol.experiment import Experiment, collect_training_data, run_experiment

# --- references --------------------------------------------------------------------------------


def random_system(seed, n=3, m=1, p=2):
    """A random discrete system with spectral radius 0.98, partial measurement, and noise covariances."""
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    A *= 0.98 / max(abs(np.linalg.eigvals(A)))
    B = rng.standard_normal((n, m))
    C = rng.standard_normal((p, n))
    L = rng.standard_normal((n, n))
    Q = 0.01 * (L @ L.T) + 1e-3 * np.eye(n)
    M = rng.standard_normal((p, p))
    R = 0.05 * (M @ M.T) + 0.01 * np.eye(p)
    return A, B, C, Q, R


def simulate(A, B, C, Q, R, x0, n_steps, seed):
    """True states (n_steps + 1, n), measurements (n_steps + 1, p), inputs (n_steps, m)."""
    rng = np.random.default_rng(seed)
    n, m = B.shape
    U = rng.standard_normal((n_steps, m))
    X = [np.asarray(x0, dtype=float)]
    for k in range(n_steps):
        X.append(A @ X[-1] + B @ U[k] + rng.multivariate_normal(np.zeros(n), Q))
    X = np.array(X)
    Y = X @ C.T + rng.multivariate_normal(np.zeros(C.shape[0]), R, size=len(X))
    return X, Y, U


def batch_map(A, B, C, Q, R, x_prior, P_prior, Y, U):
    """MAP states x_0..x_K of the linear-Gaussian model given y_0..y_K: dense weighted least squares."""
    n, K1 = A.shape[0], len(Y)
    W = lambda S: np.linalg.cholesky(np.linalg.inv(S)).T  # noqa: E731  (W'W = S^-1)
    Wp, Wq, Wr = W(P_prior), W(Q), W(R)
    rows, rhs = [], []
    block = np.zeros((n, n * K1))
    block[:, :n] = Wp
    rows.append(block)
    rhs.append(Wp @ x_prior)
    for k in range(K1):
        block = np.zeros((C.shape[0], n * K1))
        block[:, k * n:(k + 1) * n] = Wr @ C
        rows.append(block)
        rhs.append(Wr @ Y[k])
    for k in range(K1 - 1):
        block = np.zeros((n, n * K1))
        block[:, k * n:(k + 1) * n] = -Wq @ A
        block[:, (k + 1) * n:(k + 2) * n] = Wq
        rows.append(block)
        rhs.append(Wq @ B @ U[k])
    sol = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)[0]
    return sol.reshape(K1, n)


def textbook_kf(A, B, C, Q, R, x_prior, P_prior, Y, U):
    """x_{k|k} and the gains of the textbook recursion (predict, then correct; no correction of y_0's prior)."""
    x, P, out, gains = np.array(x_prior, dtype=float), np.array(P_prior, dtype=float), [], []
    for k, y in enumerate(Y):
        if k:
            x = A @ x + B @ U[k - 1]
            P = A @ P @ A.T + Q
        K = P @ C.T @ np.linalg.inv(C @ P @ C.T + R)
        x = x + K @ (y - C @ x)
        P = (np.eye(len(x)) - K @ C) @ P
        out.append(x)
        gains.append(K)
    return np.array(out), gains


def run(est, Y, U, x_prior, P0):
    est.reset(x_prior, P0)
    out = [est.update(Y[0])]
    for k in range(1, len(Y)):
        out.append(est.update(Y[k], U[k - 1]))
    return np.array(out)


# --- the Kalman filter ----------------------------------------------------------------------------

def test_kf_equals_batch_least_squares_at_every_step():
    A, B, C, Q, R = random_system(0)
    x_prior, P0 = np.array([1.0, -0.5, 0.2]), 0.5 * np.eye(3)
    X, Y, U = simulate(A, B, C, Q, R, x_prior, 25, seed=1)
    est = make_estimator("kf", ic.LinearModel(A, B, dt=0.1), C=C, Q_w=Q, R_v=R)
    xh = run(est, Y, U, x_prior, P0)
    for k in (0, 1, 5, 25):
        ref = batch_map(A, B, C, Q, R, x_prior, P0, Y[:k + 1], U[:k])
        np.testing.assert_allclose(xh[k], ref[-1], atol=1e-9)
    np.testing.assert_allclose(xh, textbook_kf(A, B, C, Q, R, x_prior, P0, Y, U)[0], atol=1e-10)


def test_kf_gain_converges_to_python_controls_dlqe():
    import control as ct
    A, B, C, Q, R = random_system(2)
    L, P_prior, _ = ct.dlqe(A, np.eye(3), C, Q, R)
    K = P_prior @ C.T @ np.linalg.inv(C @ P_prior @ C.T + R)   # filter gain; dlqe's L is the predictor's, A K
    np.testing.assert_allclose(A @ K, L, atol=1e-10)
    X, Y, U = simulate(A, B, C, Q, R, np.zeros(3), 400, seed=3)
    est = make_estimator("kf", ic.LinearModel(A, B, dt=0.1), C=C, Q_w=Q, R_v=R)
    run(est, Y, U, np.zeros(3), 10.0 * np.eye(3))
    np.testing.assert_allclose(est.gain, K, atol=1e-8)
    # the stationary filter: the same gain, and the same estimates once the time-varying one has converged
    ss = make_estimator("kf", ic.LinearModel(A, B, dt=0.1), C=C, Q_w=Q, R_v=R, steady_state=True)
    np.testing.assert_allclose(ss.gain, K, atol=1e-10)
    P_ss = (np.eye(3) - K @ C) @ P_prior
    xs = run(ss, Y, U, np.zeros(3), None)
    xt = run(est, Y, U, np.zeros(3), P_ss)
    np.testing.assert_allclose(xs[-100:], xt[-100:], atol=1e-8)
    np.testing.assert_allclose(ss.P, P_ss, atol=1e-10)


def test_kf_on_a_lifted_model_filters_the_lifted_state():
    env = ic.make_env("cart")
    traj = ic.collect(env, ic.signals.PRBS(amplitude=10.0), n_steps=300, seed=0)
    model = ic.identify("edmdc", traj, observables="rbf", n_centers=6)
    with pytest.warns(EstimatorWarning, match="the measurements do not see"):
        est = make_estimator("kf", model, Q_w=1e-4, R_v=1e-3)
    assert est.lifted and est.n_z == model.n_z > model.n_x
    np.testing.assert_array_equal(est.H, model.C)
    # a textbook KF on (A, B, C) in z, from the same prior: the same estimates, x_hat = C z_hat
    Y, U = traj.x[:60] + 0.03 * np.random.default_rng(0).standard_normal((60, 2)), traj.u[:59]
    z0 = model.lift(Y[0])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", EstimatorWarning)
        P0 = 0.1 * np.eye(model.n_z)
        xh = run(est, Y, U, Y[0], P0)
    z_ref, _ = textbook_kf(model.A, model.B, model.C, 1e-4 * np.eye(model.n_z), 1e-3 * np.eye(2), z0, P0, Y, U)
    np.testing.assert_allclose(xh, z_ref @ model.C.T, atol=1e-9)
    np.testing.assert_allclose(est.state, z_ref[-1], atol=1e-9)
    np.testing.assert_allclose(est.P_x, model.C @ est.P @ model.C.T)


@pytest.mark.parametrize("name", ["kf", "ekf", "mhe"])
def test_input_disturbance_is_estimated(name):
    # a constant push on the input of a double integrator with friction: d_hat converges to it
    A = np.array([[1.0, 0.1], [0.0, 0.95]])
    B = np.array([[0.005], [0.1]])
    model = ic.LinearModel(A, B, dt=0.1)
    rng = np.random.default_rng(0)
    est = make_estimator(name, model, Q_w=1e-8, R_v=1e-4, Q_d=1e-4, disturbance="input")
    est.reset(np.zeros(2))
    x, push = np.zeros(2), 0.7
    est.update(x)
    for k in range(300):
        u = np.array([np.sin(0.1 * k)])
        x = A @ x + B @ (u + push)
        est.update(x + 0.01 * rng.standard_normal(2), u)
    assert est.disturbance.shape == (1,)
    assert abs(est.disturbance[0] - push) < 0.05
    plain = make_estimator(name, model, Q_w=1e-8, R_v=1e-4)
    plain.reset(np.zeros(2))
    assert plain.disturbance is None


# --- the extended Kalman filter -------------------------------------------------------------------

@pytest.mark.parametrize("disturbance", [None, "input"])
def test_ekf_on_a_linear_model_equals_the_kf(disturbance):
    A, B, C, Q, R = random_system(4)
    X, Y, U = simulate(A, B, C, Q, R, np.ones(3), 60, seed=5)
    model = ic.LinearModel(A, B, dt=0.1)
    opts = dict(C=C, Q_w=Q, R_v=R, Q_d=1e-3, disturbance=disturbance) if disturbance else dict(C=C, Q_w=Q, R_v=R)
    kf, ekf = make_estimator("kf", model, **opts), make_estimator("ekf", model, **opts)
    n_s = kf.n_s
    P0 = 0.3 * np.eye(n_s)
    np.testing.assert_allclose(run(ekf, Y, U, np.ones(3), P0), run(kf, Y, U, np.ones(3), P0), rtol=0, atol=1e-10)
    np.testing.assert_allclose(ekf.state, kf.state, atol=1e-10)
    np.testing.assert_allclose(ekf.P, kf.P, atol=1e-10)


def test_ekf_on_the_pendulum_beats_the_raw_measurement():
    env = ic.make_env("pendulum")
    model = ic.identify("true", plant=env)
    rng = np.random.default_rng(0)
    x = np.array([0.0, 0.0, 0.1, 0.0])
    est = make_estimator("ekf", model, Q_w=1e-8, R_v=1e-4)
    est.reset(x + 0.01 * rng.standard_normal(4))
    errs, raw = [], []
    y = x + 0.01 * rng.standard_normal(4)
    xh = est.update(y)
    for k in range(150):
        u = np.array([-20.0 * xh[2] - 3.0 * xh[3]])     # a crude stabilising feedback on the estimate
        x = model.predict(x, u)
        y = x + 0.01 * rng.standard_normal(4)
        xh = est.update(y, u)
        errs.append(xh - x)
        raw.append(y - x)
    rmse = np.sqrt(np.mean(np.square(errs[50:]), axis=0))
    assert np.all(rmse < 0.6 * np.sqrt(np.mean(np.square(raw[50:]), axis=0)))


# --- moving-horizon estimation --------------------------------------------------------------------

def test_mhe_on_a_linear_model_without_bounds_is_the_kf_and_its_window_the_smoother():
    A, B, C, Q, R = random_system(6)
    x_prior, P0 = np.zeros(3), np.eye(3)
    X, Y, U = simulate(A, B, C, Q, R, x_prior, 30, seed=7)
    model = ic.LinearModel(A, B, dt=0.1)
    mhe = make_estimator("mhe", model, C=C, Q_w=Q, R_v=R, horizon=8)
    kf = make_estimator("kf", model, C=C, Q_w=Q, R_v=R)
    xm, xk = run(mhe, Y, U, x_prior, P0), run(kf, Y, U, x_prior, P0)
    # a quadratic problem: IPOPT's Newton steps solve it exactly (measured: 1e-15 on states of size 4);
    # 1e-8 leaves room for its interior-point path on another machine
    np.testing.assert_allclose(xm, xk, atol=1e-8)
    assert all(i.success and i.fallback is None for i in mhe.history)
    # the window is the MAP trajectory over the last 8 measurements from the KF's prior of its first state
    kf.reset(x_prior, P0)
    priors = []
    for k in range(len(Y)):
        if k:
            s, P = kf.F @ kf.state + kf.G @ U[k - 1], kf.F @ kf.P @ kf.F.T + kf.Q
        else:
            s, P = x_prior, P0
        priors.append((s, P))
        kf.update(Y[k], U[k - 1] if k else None)
    j0 = len(Y) - 8
    ref = batch_map(A, B, C, Q, R, priors[j0][0], priors[j0][1], Y[j0:], U[j0:])
    np.testing.assert_allclose(mhe.window, ref, atol=1e-8)


def test_mhe_respects_active_state_bounds():
    # a cart parked against its bound: the unconstrained estimates cross it, the MHE's never do
    A = np.array([[1.0, 0.1], [0.0, 0.9]])
    B = np.array([[0.0], [0.1]])
    model = ic.LinearModel(A, B, dt=0.1)
    rng = np.random.default_rng(0)
    bound = 0.5
    X = np.tile([bound, 0.0], (41, 1))
    Y = X + 0.05 * rng.standard_normal(X.shape)
    U = np.zeros((40, 1))
    opts = dict(Q_w=1e-5, R_v=0.05**2)
    mhe = make_estimator("mhe", model, horizon=6, x_max=[bound, np.inf], x_min=[-bound, -np.inf], **opts)
    kf = make_estimator("kf", model, **opts)
    xm, xk = run(mhe, Y, U, Y[0], None), run(kf, Y, U, Y[0], None)
    assert np.all(xm[:, 0] <= bound) and np.all(xm[:, 0] >= -bound)
    assert np.sum(xk[:, 0] > bound) > 5                       # the bound is active: the KF does cross it
    assert np.mean(np.abs(xm[:, 0] - bound)) < np.mean(np.abs(xk[:, 0] - bound))
    assert all(i.success for i in mhe.history)


def test_mhe_solver_failure_falls_back_to_the_ekf_and_never_returns_nan():
    A, B, C, Q, R = random_system(8)
    X, Y, U = simulate(A, B, C, Q, R, np.zeros(3), 10, seed=9)
    mhe = make_estimator("mhe", ic.LinearModel(A, B, dt=0.1), C=C, Q_w=Q, R_v=R, horizon=5, max_iter=1,
                         x_max=[0.05, 0.05, 0.05])
    ekf = make_estimator("ekf", ic.LinearModel(A, B, dt=0.1), C=C, Q_w=Q, R_v=R)
    with pytest.warns(EstimatorWarning, match="fallback 'ekf'"):
        xm = run(mhe, Y, U, np.zeros(3), np.eye(3))
    xe = run(ekf, Y, U, np.zeros(3), np.eye(3))
    assert np.all(np.isfinite(xm))
    failed = [k for k, i in enumerate(mhe.history) if not i.success]
    assert failed and all(mhe.history[k].fallback == "ekf" and mhe.history[k].status != "Solve_Succeeded"
                          for k in failed)
    for k in failed:           # the EKF's estimate, clipped to the bounds
        np.testing.assert_allclose(xm[k], np.minimum(xe[k], 0.05), atol=1e-9)


def test_a_blown_up_prediction_is_held_never_nan():
    # x+ = x^3: from x = 1e200 the prediction overflows; the estimate holds instead of going NaN
    import casadi as ca
    x, u = ca.SX.sym("x", 1), ca.SX.sym("u", 1)
    model = ic.models.as_model(ca.Function("cube", [x, u], [x**3 + u]), dt=0.1)
    est = make_estimator("ekf", model, Q_w=1e-2, R_v=1e-2)
    est.reset([1e200])
    est.update([1e200])
    with pytest.warns(EstimatorWarning, match="fallback 'hold'"):
        xh = est.update([1e200], [0.0])
    assert np.all(np.isfinite(xh)) and est.last_info.fallback == "hold" and not est.last_info.success


# --- default covariances from the data ------------------------------------------------------------

def test_default_covariances_come_from_the_data():
    sigma = 0.01
    env = ic.make_env("pendulum", measurement_noise=sigma, noise_seed=0)
    traj = ic.collect(env, ic.signals.closed_loop_excitation(env), n_steps=600, seed=0)
    model = ic.identify("true", plant=ic.make_env("pendulum"))
    est = make_estimator("kf", model, data=traj)
    assert est.covariance_source == "data"
    # R from second differences: the noise variance within 25 %
    np.testing.assert_allclose(np.diag(est.R), sigma**2, rtol=0.25)
    # a perfect model: Q_w is a small part of what the measurement noise puts into the residuals
    assert np.trace(est.Q_w) < 0.2 * np.trace(est.R)
    # an identified model's Q_w holds its own error on top
    dmdc = make_estimator("kf", ic.identify("dmdc", traj), data=traj)
    assert np.trace(dmdc.Q_w) > np.trace(est.Q_w)
    without = make_estimator("kf", model)
    assert without.covariance_source == "default" and np.allclose(without.R, 1e-4 * np.eye(4))
    given = make_estimator("kf", model, Q_w=1e-6, R_v=1e-4, data=traj)
    assert given.covariance_source == "given"
    # a lifted filter: Q_w in the lifted state, R in the measured one
    lifted = make_estimator("kf", ic.identify("edmdc", traj), data=traj)
    assert lifted.Q_w.shape == (lifted.n_z, lifted.n_z) and lifted.n_z > 4
    np.testing.assert_allclose(np.diag(lifted.R), sigma**2, rtol=0.25)


def test_noise_free_data_gives_a_filter_that_follows_a_changed_plant():
    # Noise-free closed-loop data: the residuals of DMDc (TLS) are its model error only (about 1e-5 in the
    # velocities), and white measurement noise of variance R would put at least R (1 + A_ii^2) into them.
    # The second-difference noise estimate alone said R ~ 3e-5 there, 1e6 times more than the residuals
    # allow, so the filter trusted the model and lost the pole when the plant changed (seed 6: angle
    # estimate off by 0.13 rad RMS).  The estimate must be consistent with the residuals.
    exp = Experiment(plant="pendulum", task="pendulum", signal="prbs", n_train=1000, n_steps=250,
                        identifier="dmdc", identifier_options={"method": "tls"}, controller="mpc",
                        estimator="kf", mismatch={"masspole": 0.13}, seed=6)
    data = collect_training_data(exp)
    model = ic.identify("dmdc", data, method="tls")
    est = make_estimator("kf", model, data=data)
    X, U, Y = stack_transitions(data, keep_clipped=False)
    M = np.mean((Y - model.predict(X, U)) ** 2, axis=0)
    velocities = [1, 3]       # (the position and the angle rows are exact: their R sits at the filter's floor)
    assert np.all(np.diag(est.R)[velocities] <= M[velocities])
    res = run_experiment(exp, evaluate=False, catch=False)
    assert res.result.metrics.success
    assert res.result.metrics.estimation_rmse[2] < 0.01


# --- in the loop ----------------------------------------------------------------------------------

def test_kf_in_closed_loop_on_the_pendulum_beats_the_raw_measurement(tmp_path):
    # 1 % measurement noise in the training data and the loop; DMDc (forward-backward, the noise-robust
    # variant: plain least squares on this data gives a model whose LQR drops the pole, with or without a
    # filter), covariances from the data
    env = ic.make_env("pendulum")
    noisy = ic.make_env("pendulum", measurement_noise=0.01, noise_seed=1)
    traj = ic.collect(noisy, ic.signals.closed_loop_excitation(noisy), n_steps=600, seed=0)
    model = ic.identify("dmdc", traj, method="fb")
    task = ic.control.pendulum_task()
    ctrl = ic.make_controller("lqr", model, task)
    est = ic.make_estimator("kf", model, data=traj)
    res = ic.run_closed_loop(env, ctrl, task, n_steps=250, seed=0, measurement_noise=0.01, estimator=est)
    m = res.metrics
    assert not res.terminated
    assert res.x_hat.shape == (res.n_steps, 4) and res.estimate_times.shape == (res.n_steps,)
    assert np.all(np.array(m.estimation_rmse) < np.array(m.measurement_rmse))
    np.testing.assert_allclose(m.measurement_rmse, 0.01, rtol=0.2)         # the noise the loop added
    # the controller acted on the estimate, not on the measurement
    np.testing.assert_allclose(res.x_hat[-1], est.x_hat)
    assert m.n_estimator_fallbacks == 0 and m.estimate_time_median > 0
    assert res.labels["estimator"] == "kf"
    # saved and loaded with the rest
    res.save(tmp_path / "run")
    back = ClosedLoopResult.load(tmp_path / "run")
    np.testing.assert_array_equal(back.x_hat, res.x_hat)
    np.testing.assert_array_equal(back.estimate_times, res.estimate_times)
    assert back.metrics == res.metrics
    # without an estimator: no estimates, and the old fields' defaults
    plain = ic.run_closed_loop(env, ctrl, task, n_steps=20, seed=0)
    assert plain.x_hat is None and plain.metrics.estimation_rmse is None
    plain.save(tmp_path / "plain")
    assert ClosedLoopResult.load(tmp_path / "plain").x_hat is None


def test_old_metrics_without_the_estimation_fields_still_load():
    env = ic.make_env("cart")
    task = ic.control.cart_task()
    model = ic.identify("true", plant=env)
    res = ic.run_closed_loop(env, ic.make_controller("lqr", model, task), task, n_steps=5, seed=0)
    old = {k: v for k, v in res.metrics.to_dict().items()
           if k not in ("estimation_rmse", "measurement_rmse", "estimate_time_median", "estimate_time_max",
                        "n_estimator_fallbacks")}
    old["rmse"] = tuple(old["rmse"])
    assert ic.closed_loop.ClosedLoopMetrics(**old) == res.metrics


# --- the timing convention and bad input ------------------------------------------------------------

def test_the_timing_convention_is_enforced():
    est = make_estimator("kf", ic.LinearModel(np.eye(2), np.ones((2, 1)), dt=0.1), Q_w=1e-3, R_v=1e-2)
    with pytest.raises(DataError, match="call reset"):
        est.update([0.0, 0.0])
    est.reset([0.0, 0.0])
    with pytest.raises(DataError, match="expected None in the first update after reset"):
        est.update([0.0, 0.0], [1.0])
    est.update([0.0, 0.0])
    with pytest.raises(DataError, match="expected the input applied since the last update"):
        est.update([0.0, 0.0])
    with pytest.raises(ShapeError, match=r"y: expected shape \(2,\)"):
        est.update([0.0, 0.0, 0.0], [1.0])
    with pytest.raises(DataError, match="expected a finite measurement"):
        est.update([np.nan, 0.0], [1.0])


def test_options_are_validated():
    model = ic.LinearModel(np.eye(2), np.ones((2, 1)), dt=0.1)
    with pytest.raises(OptionError, match="got unknown option.*'bogus_kw'"):
        make_estimator("ekf", model, bogus_kw=1)
    with pytest.raises(OptionError, match="horizon: expected an int >= 1, received 0"):
        make_estimator("mhe", model, horizon=0)
    with pytest.raises(OptionError, match="steady_state: expected True or False"):
        make_estimator("kf", model, steady_state="yes")
    with pytest.raises(OptionError, match="disturbance: expected one of"):
        make_estimator("kf", model, disturbance="state")
    with pytest.raises(DataError, match="expected a symmetric matrix"):
        make_estimator("kf", model, Q_w=[[1.0, 0.5], [0.0, 1.0]])
    with pytest.raises(ShapeError, match=r"C: expected shape \(n_y, 2\)"):
        make_estimator("kf", model, C=np.eye(3))
    with pytest.raises(ShapeError, match=r"P0: expected a matrix of shape \(2, 2\)"):
        make_estimator("kf", model, R_v=1e-2).reset([0.0, 0.0], P0=np.eye(3))
    with pytest.raises(DataError, match="expected x_min <= x_max"):
        make_estimator("mhe", model, x_min=[1.0, 0.0], x_max=[0.0, 0.0])


@pytest.mark.parametrize("name, options", [("ekf", {"bogus_kw": 1}), ("mhe", {"horizon": 0}),
                                           ("kf", {"steady_state": "yes"}), ("kf", {"disturbance": "state"})])
def test_the_check_without_a_model_gives_make_estimators_message(name, options):
    """check_estimator_options (what a benchmark grid is checked with before it runs) says what make_estimator says."""
    from idcontrol.estimation import check_estimator_options
    model = ic.LinearModel(np.eye(2), np.ones((2, 1)), dt=0.1)
    with pytest.raises(OptionError) as by_make:
        make_estimator(name, model, **options)
    with pytest.raises(OptionError) as by_check:
        check_estimator_options(name, options)
    assert str(by_check.value) == str(by_make.value)
    check_estimator_options(name, {"disturbance": "input"})


def test_an_undetectable_disturbance_model_is_refused_and_a_detectable_one_accepted():
    # a double integrator: an output offset on the position cannot be told from the position itself
    A = np.array([[1.0, 0.1], [0.0, 1.0]])
    model = ic.LinearModel(A, np.array([[0.0], [0.1]]), dt=0.1)
    with pytest.raises(IncompatibleError, match="use disturbance='input'"):
        make_estimator("kf", model, disturbance="output")
    assert make_estimator("kf", model, disturbance="input").n_s == 3
    # a growing mode the measurement does not see: a warning, and no stationary gain
    hidden = ic.LinearModel([[1.0, 0.0], [0.0, 1.01]], [[1.0], [1.0]], dt=0.1)
    with pytest.warns(EstimatorWarning, match="mode.*1.01.*the measurements do not see"):
        with pytest.raises(IncompatibleError, match="the stationary Kalman gain does not exist"):
            make_estimator("kf", hidden, C=[[1.0, 0.0]], steady_state=True)


def test_an_estimator_for_another_model_size_than_the_controllers_is_refused():
    class Wrong:
        name, model = "wrong", ic.LinearModel(np.eye(3), np.ones((3, 1)), dt=0.1)

        def reset(self):
            pass

        def act(self, x):
            return np.zeros(1)

    env, task = ic.make_env("cart"), ic.control.cart_task()
    est = make_estimator("kf", ic.identify("true", plant=env))
    with pytest.raises(IncompatibleError, match="has n_x=2 but the controller's model 'linear' has n_x=3"):
        ic.run_closed_loop(env, Wrong(), task, n_steps=3, estimator=est)
    with pytest.raises(DataError, match="expected an idcontrol estimator"):
        ic.run_closed_loop(env, Wrong(), task, n_steps=3, estimator=object())


def test_an_output_disturbance_on_a_stable_model_is_estimated():
    A, B = np.array([[0.9, 0.1], [0.0, 0.8]]), np.array([[0.0], [0.1]])
    est = make_estimator("kf", ic.LinearModel(A, B, dt=0.1), Q_w=1e-8, R_v=1e-4, Q_d=1e-4, disturbance="output")
    offset, x, rng = np.array([0.3, -0.2]), np.zeros(2), np.random.default_rng(1)
    est.reset(np.zeros(2))
    est.update(x + offset)
    for k in range(300):
        u = np.array([np.cos(0.2 * k)])
        x = A @ x + B @ u
        est.update(x + offset + 0.01 * rng.standard_normal(2), u)
    np.testing.assert_allclose(est.disturbance, offset, atol=0.02)
    np.testing.assert_allclose(est.x_hat, x, atol=0.02)
