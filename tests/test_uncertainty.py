"""Uncertainty from the data: residual covariances, propagation along a plan, back-offs, ensembles, calibration."""

import pickle

import numpy as np
import pytest
import scipy.linalg
import scipy.stats

import idcontrol as ic
from idcontrol import errors
from idcontrol.evaluation import calibration
from idcontrol.models.ensemble import EnsembleModel
from idcontrol.models.uncertainty import backoff, propagate

A_TRUE = np.array([[1.0, 0.1], [0.0, 0.95]])
B_TRUE = np.array([[0.0], [0.1]])
W_TRUE = np.diag([1e-4, 4e-4])
DT = 0.1


def _linear_records(n_traj, n_steps, seed, *, W=W_TRUE, noise_std=0.0, x0_scale=1.0):
    """Records of x+ = A x + B u + w, w ~ N(0, W), u uniform in [-1, 1], measured with white noise."""
    rng = np.random.default_rng(seed)
    L = np.linalg.cholesky(W) if np.any(W) else np.zeros_like(W)
    out = []
    for _ in range(n_traj):
        x = np.empty((n_steps + 1, 2))
        x[0] = rng.uniform(-x0_scale, x0_scale, 2)
        u = rng.uniform(-1.0, 1.0, (n_steps, 1))
        for k in range(n_steps):
            x[k + 1] = A_TRUE @ x[k] + B_TRUE @ u[k] + L @ rng.standard_normal(2)
        out.append(ic.Trajectory(x=x + noise_std * rng.standard_normal(x.shape), u=u, dt=DT))
    return out


def _linear_model(W=W_TRUE):
    model = ic.LinearModel(A_TRUE, B_TRUE, dt=DT)
    model.residual_covariance = W
    return model


# --- propagation ------------------------------------------------------------------------------------------

def test_linear_propagation_reaches_the_lyapunov_solution():
    # Sigma+ = A Sigma A' + W converges to the discrete Lyapunov solution of a stable A (scipy as reference)
    A = np.array([[0.9, 0.2], [-0.1, 0.8]])
    model = ic.LinearModel(A, B_TRUE, dt=DT)
    model.residual_covariance = W_TRUE
    p = propagate(model, np.zeros(2), np.zeros((400, 1)))
    assert p.method == "linear"
    assert np.allclose(p.cov[-1], scipy.linalg.solve_discrete_lyapunov(A, W_TRUE), rtol=1e-8, atol=0)
    assert np.allclose(p.mean, model.simulate(np.zeros(2), np.zeros((400, 1))))
    assert np.all(p.cov[0] == 0)


def test_linear_propagation_matches_monte_carlo_with_an_uncertain_start():
    model = _linear_model()
    rng = np.random.default_rng(1)
    S0 = np.array([[0.01, 0.002], [0.002, 0.02]])
    u = rng.uniform(-1, 1, (15, 1))
    p = propagate(model, np.array([0.5, -0.2]), u, S0)
    n = 20000
    x = np.array([0.5, -0.2]) + rng.standard_normal((n, 2)) @ np.linalg.cholesky(S0).T
    L = np.linalg.cholesky(W_TRUE)
    for k in range(15):
        x = x @ A_TRUE.T + u[k] @ B_TRUE.T + rng.standard_normal((n, 2)) @ L.T
    # sample covariance of 20000 draws: relative standard error ~ 1 %
    assert np.allclose(np.cov(x.T), p.cov[-1], rtol=0.05, atol=0)
    assert np.allclose(x.mean(axis=0), p.mean[-1], atol=4 * np.sqrt(np.diag(p.cov[-1]) / n).max())


def test_linearized_and_lifted_propagation_equal_the_linear_one_on_a_linear_model():
    traj = _linear_records(1, 400, 0)[0]
    model = ic.identify("dmdc", traj)                     # lifted with the identity lifting
    u = np.random.default_rng(2).uniform(-1, 1, (20, 1))
    lin, lifted, lzd = (propagate(model, traj.x[0], u, 0.01 * np.eye(2), method=m)
                        for m in ("linear", "lifted", "linearized"))
    for other in (lifted, lzd):
        assert np.allclose(other.cov, lin.cov, rtol=1e-9, atol=1e-15)
        assert np.allclose(other.mean, lin.mean, rtol=1e-12, atol=1e-12)
    assert np.allclose(lifted.lifted_cov, lin.cov, rtol=1e-9, atol=1e-15)


def test_lifted_propagation_runs_in_the_lifted_space_and_maps_through_C():
    env = ic.make_env("pendulum")
    traj = ic.collect(env, ic.signals.closed_loop_excitation(env), n_steps=300, seed=0)
    model = ic.identify("edmdc", traj)
    assert model.lifted_residual_covariance.shape == (model.n_z, model.n_z)
    u = traj.u[:25]
    p = propagate(model, traj.x[0], u)
    assert p.method == "lifted" and p.lifted_cov.shape == (26, model.n_z, model.n_z)
    assert np.allclose(p.mean, model.simulate_lifted(traj.x[0], u))
    assert np.allclose(p.cov, np.einsum("ij,kjl,ml->kim", model.C, p.lifted_cov, model.C))
    # the covariance the lifted recursion adds each step is W_z
    assert np.allclose(p.lifted_cov[1], model.lifted_residual_covariance)


def test_backoff_is_the_one_sided_normal_quantile_times_the_standard_deviation():
    model = _linear_model()
    u = np.zeros((10, 1))
    p = propagate(model, np.zeros(2), u)
    b = backoff(model, np.zeros(2), u, level=0.9)
    assert b.shape == (11, 2)
    assert np.allclose(b, scipy.stats.norm.ppf(0.9) * np.sqrt(np.diagonal(p.cov, axis1=1, axis2=2)))
    lower, upper = p.band(0.95)
    assert np.allclose(upper - p.mean, scipy.stats.norm.ppf(0.975) * p.std)
    assert np.allclose(p.mean - lower, upper - p.mean)
    assert np.all(b[0] == 0)                              # a known start needs no back-off


def test_inflation_scales_every_stage_but_the_start():
    model = _linear_model()
    S0 = 0.01 * np.eye(2)
    base = propagate(model, np.zeros(2), np.zeros((5, 1)), S0)
    twice = propagate(model, np.zeros(2), np.zeros((5, 1)), S0, inflation=2.0)
    assert np.allclose(twice.cov[1:], 2 * base.cov[1:]) and np.allclose(twice.cov[0], S0)
    per_stage = propagate(model, np.zeros(2), np.zeros((5, 1)), S0, inflation=[1.0, 3.0])
    assert np.allclose(per_stage.cov[1], base.cov[1]) and np.allclose(per_stage.cov[2:], 3 * base.cov[2:])


# --- the one-step covariance ---------------------------------------------------------------------------

def test_residual_covariance_recovers_the_process_noise_of_a_linear_plant():
    data = _linear_records(2, 3000, 3)
    for name in ("dmdc", "sindyc", "edmdc"):
        kw = {"discrete": True, "library": "identity"} if name == "sindyc" else {}
        model = ic.identify(name, data, **kw)
        W = model.residual_covariance
        assert W.shape == (2, 2) and np.allclose(W, W.T)
        assert np.all(np.linalg.eigvalsh(W) >= 0)
        # 6000 transitions: the sample covariance of w is good to a few per cent
        assert np.allclose(np.diag(W), np.diag(W_TRUE), rtol=0.1), name


def test_residual_covariance_leaves_the_measurement_noise_out():
    noisy = _linear_records(2, 3000, 4, noise_std=0.02)
    model = ic.identify("dmdc", noisy, method="tls")
    X = np.vstack([tr.x[:-1] for tr in noisy])
    Y = np.vstack([tr.x[1:] for tr in noisy])
    U = np.vstack([tr.u for tr in noisy])
    r = Y - model.predict(X, U)
    raw = r.T @ r / len(r)
    # the raw second moment carries the noise of both ends (about 2 x 4e-4 on each state)
    assert np.all(np.diag(raw) > 1.5 * np.diag(W_TRUE) + 5e-4)
    assert np.allclose(np.diag(model.residual_covariance), np.diag(W_TRUE), rtol=0.5)
    assert np.allclose(model.info["measurement_noise_std"], 0.02, rtol=0.25)


def test_the_true_model_on_noise_free_data_has_no_one_step_error_and_a_zero_band():
    env = ic.make_env("pendulum")
    traj = ic.collect(env, ic.signals.closed_loop_excitation(env), n_steps=200, seed=0)
    model = ic.identify("true", traj)
    assert np.all(model.residual_covariance <= 1e-12 * np.var(traj.x, axis=0).max() * 1.001)
    oracle = ic.identify("true", plant="pendulum")
    assert np.all(oracle.residual_covariance == 0)
    p = propagate(oracle, traj.x[0], traj.u[:20])
    assert np.all(p.cov == 0) and np.all(np.isfinite(p.backoff()))
    cal = calibration(oracle, [traj.segment(0, 20), traj.segment(20, 40)], horizon=20)
    assert cal.mean == 1.0                       # exact predictions lie in a band of zero width


def test_a_covariance_set_by_hand_is_checked():
    model = ic.LinearModel(A_TRUE, B_TRUE, dt=DT)
    assert model.residual_covariance is None
    with pytest.raises(errors.ModelError, match="no residual_covariance"):
        propagate(model, np.zeros(2), np.zeros((3, 1)))
    model.residual_covariance = [1e-4, 2e-4]                      # a diagonal
    assert np.allclose(model.residual_covariance, np.diag([1e-4, 2e-4]))
    with pytest.raises(errors.ShapeError):
        model.residual_covariance = np.eye(3)
    with pytest.raises(errors.DataError, match="positive semidefinite"):
        propagate(model, np.zeros(2), np.zeros((3, 1)), Sigma0=np.diag([1.0, -1.0]))


def test_propagation_options_are_checked():
    model = _linear_model()
    with pytest.raises(errors.OptionError, match="method"):
        propagate(model, np.zeros(2), np.zeros((3, 1)), method="unscented")
    with pytest.raises(errors.IncompatibleError, match="ensemble"):
        propagate(model, np.zeros(2), np.zeros((3, 1)), method="ensemble")
    with pytest.raises(errors.OptionError, match="level"):
        backoff(model, np.zeros(2), np.zeros((3, 1)), level=1.0)
    with pytest.raises(errors.ShapeError, match="u_seq"):
        propagate(model, np.zeros(2), np.zeros((3, 2)))


# --- ensembles ---------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def pendulum_data():
    env = ic.make_env("pendulum")
    return ic.collect(env, ic.signals.closed_loop_excitation(env), n_steps=300, seed=0)


@pytest.mark.parametrize("name", ["sindyc", "dmdc", "edmdc"])
def test_an_ensemble_predicts_like_the_plain_model_and_carries_members(name, pendulum_data):
    plain = ic.identify(name, pendulum_data)
    ens = ic.identify(name, pendulum_data, ensemble=4)
    assert isinstance(ens, EnsembleModel) and ens.size == 4
    x = pendulum_data.x[:50]
    u = pendulum_data.u[:50]
    assert np.array_equal(ens.predict(x, u), plain.predict(x, u))
    assert np.array_equal(ens.linearize(x[3], u[3])[0], plain.linearize(x[3], u[3])[0])
    assert np.array_equal(ens.residual_covariance, plain.residual_covariance)
    f = ens.casadi_step()
    assert np.allclose(np.array(f(x[3], u[3])).ravel(), plain.predict(x[3], u[3]), atol=1e-12)
    for m in ens.members:
        assert type(m) is type(plain) and (m.n_x, m.n_u) == (plain.n_x, plain.n_u)
        assert np.allclose(np.array(m.casadi_step()(x[3], u[3])).ravel(), m.predict(x[3], u[3]), atol=1e-10)
        assert m.residual_covariance is not None
    # the members differ: the data was resampled
    preds = np.array([m.predict(x, u) for m in ens.members])
    assert np.ptp(preds, axis=0).max() > 0
    info = ens.info["ensemble"]
    assert info["method"] == "block bootstrap" and info["n_units"] >= 4
    # a benchmark worker sends its model back pickled
    back = pickle.loads(pickle.dumps(ens))
    assert back.size == 4 and np.array_equal(back.predict(x, u), ens.predict(x, u))


def test_an_ensemble_under_an_ordinary_controller_acts_like_the_plain_model(pendulum_data):
    task = ic.control.pendulum_task()
    plain, ens = ic.identify("dmdc", pendulum_data), ic.identify("dmdc", pendulum_data, ensemble=3)
    for kind in ("lqr", "mpc", "koopman_mpc"):
        a, b = ic.make_controller(kind, plain, task), ic.make_controller(kind, ens, task)
        a.reset(), b.reset()
        for x in pendulum_data.x[:5]:
            assert np.allclose(a.act(x), b.act(x), rtol=1e-9, atol=1e-9), kind


def test_same_ensemble_seed_same_members_and_trajectories_are_resampled_whole(pendulum_data):
    env = ic.make_env("pendulum")
    episodes = [ic.collect(env, ic.signals.closed_loop_excitation(env), n_steps=60, seed=s) for s in range(4)]
    a = ic.identify("dmdc", episodes, ensemble=3, ensemble_seed=5)
    b = ic.identify("dmdc", episodes, ensemble=3, ensemble_seed=5)
    c = ic.identify("dmdc", episodes, ensemble=3, ensemble_seed=6)
    assert a.info["ensemble"]["method"] == "bootstrap" and a.info["ensemble"]["n_units"] == 4
    assert all(np.array_equal(m.A, n.A) for m, n in zip(a.members, b.members))
    assert not all(np.array_equal(m.A, n.A) for m, n in zip(a.members, c.members))


def test_sindyc_ensembles_through_pysindy_are_seeded_and_leave_the_global_generator_alone(pendulum_data):
    np.random.seed(123)
    before = np.random.get_state()[1].copy()
    a = ic.identify("sindyc", pendulum_data, ensemble=5, ensemble_method="bagging", ensemble_seed=1)
    assert np.array_equal(np.random.get_state()[1], before)
    b = ic.identify("sindyc", pendulum_data, ensemble=5, ensemble_method="bagging", ensemble_seed=1)
    lib = ic.identify("sindyc", pendulum_data, ensemble=5, ensemble_method="library", ensemble_seed=1)
    assert a.size == lib.size == 5
    assert all(np.array_equal(m.coefficients_, n.coefficients_) for m, n in zip(a.members, b.members))
    assert len({m.coefficients_.tobytes() for m in a.members}) == 5             # bagged rows: all differ
    # library ensembling refits all the rows without one random candidate term: the members differ
    assert len({m.coefficients_.tobytes() for m in lib.members}) >= 2
    with pytest.raises(errors.IncompatibleError, match="'sindyc' only"):
        ic.identify("dmdc", pendulum_data, ensemble=3, ensemble_method="bagging")


def test_ensemble_spread_widens_the_band(pendulum_data):
    ens = ic.identify("dmdc", pendulum_data, ensemble=5)
    lin = propagate(ens, pendulum_data.x[0], pendulum_data.u[:20], method="linear")
    spread = propagate(ens, pendulum_data.x[0], pendulum_data.u[:20])
    assert spread.method == "ensemble" and spread.n_members == 5
    runs = np.array([m.simulate(pendulum_data.x[0], pendulum_data.u[:20]) for m in ens.members])
    d = runs - runs.mean(axis=0)
    offset = runs.mean(axis=0) - lin.mean
    expected = lin.cov + np.einsum("jki,jkl->kil", d, d) / 4 + np.einsum("ki,kl->kil", offset, offset)
    assert np.allclose(spread.cov, expected, rtol=1e-10, atol=1e-18)


def test_a_member_that_diverges_along_the_plan_is_left_out_of_the_spread():
    nominal = _linear_model()
    members = []
    for j, gain in enumerate((0.99, 1.0, 1.01, 1.02, 1.6)):        # the last one is unstable
        m = ic.LinearModel(A_TRUE * [[1.0, 1.0], [1.0, gain]], B_TRUE, dt=DT)
        m.residual_covariance = W_TRUE
        members.append(m)
    ens = EnsembleModel(nominal, members)
    p = propagate(ens, np.array([0.1, 0.2]), np.zeros((30, 1)))
    assert p.n_members == 4
    kept = EnsembleModel(nominal, members[:4])
    assert np.allclose(p.cov, propagate(kept, np.array([0.1, 0.2]), np.zeros((30, 1))).cov)


# --- calibration -----------------------------------------------------------------------------------------

def test_calibration_of_an_exact_linear_gaussian_model_is_the_nominal_level():
    # a model with the true (A, B, W): each held-out state falls in the 95 % band with probability 0.95
    model = _linear_model()
    held = _linear_records(400, 10, 7)
    cal = calibration(model, held, horizon=10, level=0.95)
    assert cal.coverage.shape == (10, 2) and cal.method == "linear"
    # 8000 Bernoulli(0.95) draws, not independent across steps: 2 points is about 4 standard errors
    assert abs(cal.mean - 0.95) < 0.02
    assert abs(calibration(model, held, horizon=10, level=0.5).mean - 0.5) < 0.04
    assert cal.minimum <= cal.mean and np.isclose(cal.mean, cal.per_step.mean())


def test_calibrate_widens_the_band_of_a_biased_model_to_the_level():
    # DMDc of the pendulum is biased (the plant is not linear): its one-step covariance alone is too narrow.
    # Held out: 15-step records from random times of fresh excited episodes (as examples/calibration.py).
    env = ic.make_env("pendulum")
    exc = ic.signals.closed_loop_excitation(env, dither=ic.signals.PRBS(amplitude=3.0, min_hold=3))
    data = ic.collect(env, exc, n_steps=400, seed=0)
    rng = np.random.default_rng(50)
    held = []
    for j in range(60):
        offset = int(rng.integers(0, 200))
        tr = ic.collect(env, exc, n_steps=offset + 15, seed=100_000 + j)
        if tr.n_steps == offset + 15:
            held.append(tr.segment(offset, offset + 15))
    plain = ic.identify("dmdc", data)
    calibrated = ic.identify("dmdc", data, calibrate=15)
    c = calibrated.covariance_inflation
    assert c.shape == (15,) and np.all(c >= 1) and np.all(np.diff(c) >= 0)
    assert calibrated.info["calibration"]["windows"] == "held out"
    before, after = calibration(plain, held, 15).mean, calibration(calibrated, held, 15).mean
    # measured 0.90 before and 0.98 after on this case
    assert after > before + 0.02 and after >= 0.9, (before, after)


def test_calibration_needs_long_enough_trajectories(pendulum_data):
    with pytest.raises(errors.DataError, match="at least horizon=30"):
        calibration(ic.identify("dmdc", pendulum_data), [pendulum_data.segment(0, 10)], horizon=30)
    with pytest.raises(errors.DataError, match="2 x horizon"):
        ic.identify("dmdc", pendulum_data.segment(0, 50), calibrate=30)


def test_plot_calibration_labels_its_axes(pendulum_data):
    from idcontrol.plotting import plot_calibration
    model = ic.identify("dmdc", pendulum_data)
    cal = calibration(model, [pendulum_data.segment(0, 20), pendulum_data.segment(20, 40)], horizon=20)
    fig = plot_calibration({"dmdc": cal})
    ax = fig.axes[0]
    assert "step" in ax.get_xlabel() and "[%]" in ax.get_ylabel()
    assert len(ax.lines) == 3                        # the model, the 95 % target, the 90 % goal
