"""DMDc (idcontrol.models.dmdc), EDMDc (idcontrol.models.edmdc) and spectra (idcontrol.models.spectra)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.linalg
from _data import record_pendulum_lqr

import idcontrol as ic
from idcontrol.data import Trajectory
from idcontrol.errors import DataError, IncompatibleError, OptionError, UnknownNameError
from idcontrol.models.dmdc import DMDcModel, fit_dmdc
from idcontrol.models.edmdc import EDMDcModel, fit_edmdc
from idcontrol.models.spectra import Spectrum, plot_eigenvalues, spectrum

# --- data ---------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def pendulum_strong_train():
    """The pendulum held up by LQR with a stronger dither than the shared data's (+-6 N, held 5 steps)."""
    return record_pendulum_lqr([0, 1], amplitude=6.0, min_hold=5)


@pytest.fixture(scope="module")
def pendulum_strong_val():
    return record_pendulum_lqr([2, 3], amplitude=6.0, min_hold=5)


def _linear_record(A, B, n_steps, rng, hold=3, x0=None):
    """Noise-free record of x+ = A x + B u under a random binary input held `hold` steps."""
    n_x, n_u = B.shape
    u = np.repeat(rng.choice([-1.0, 1.0], size=(n_steps // hold + 1, n_u)), hold, axis=0)[:n_steps]
    u = u * rng.uniform(0.5, 1.5, size=u.shape)  # multilevel, so the input is rich
    x = np.zeros((n_steps + 1, n_x))
    x[0] = rng.standard_normal(n_x) if x0 is None else x0
    for k in range(n_steps):
        x[k + 1] = A @ x[k] + B @ u[k]
    return x, u


def _random_stable_system(rng, n_x=3, n_u=2, radius=0.95):
    A = rng.standard_normal((n_x, n_x))
    A *= radius / np.max(np.abs(np.linalg.eigvals(A)))
    return A, rng.standard_normal((n_x, n_u))


def _oscillator(dt=0.05, f=0.5, zeta=0.02):
    w = 2 * np.pi * f
    Ac = np.array([[0.0, 1.0], [-w * w, -2 * zeta * w]])
    M = scipy.linalg.expm(np.block([[Ac, np.array([[0.0], [1.0]])], [np.zeros((1, 3))]]) * dt)
    return M[:2, :2], M[:2, 2:]


# --- DMDc -----------------------------------------------------------------------------------

def test_dmdc_recovers_cart_A_B(cart_prbs):
    A_true, B_true = ic.identify("true", cart_prbs).linearize(np.zeros(2), np.zeros(1))
    model = ic.identify("dmdc", cart_prbs)
    assert isinstance(model, DMDcModel) and model.is_linear
    err_A, err_B = np.abs(model.A - A_true).max(), np.abs(model.B - B_true).max()
    print(f"cart DMDc: max|A - A_true| = {err_A:.3g}, max|B - B_true| = {err_B:.3g}, fit {model.fit_time:.4f} s")
    assert err_A < 1e-3 and err_B < 1e-3
    # The walls are what the clip mask removes: keeping those transitions biases (A, B).
    assert cart_prbs.clipped.any()
    kept = ic.identify("dmdc", cart_prbs, keep_clipped=True)
    err_kept = max(np.abs(kept.A - A_true).max(), np.abs(kept.B - B_true).max())
    assert err_kept > 10 * max(err_A, err_B)


@pytest.mark.parametrize("method", ["lstsq", "tls", "fb"])
def test_dmdc_recovers_random_stable_system(method):
    rng = np.random.default_rng(3)
    A, B = _random_stable_system(rng)
    x, u = _linear_record(A, B, 400, rng)
    model = ic.identify("dmdc", Trajectory(x=x, u=u, dt=0.1), method=method)
    np.testing.assert_allclose(model.A, A, atol=1e-8)
    np.testing.assert_allclose(model.B, B, atol=1e-8)


def test_dmdc_list_of_trajectories_is_one_data_set():
    rng = np.random.default_rng(4)
    A, B = _random_stable_system(rng, n_x=2, n_u=1)
    parts = [_linear_record(A, B, 60, rng) for _ in range(2)]
    trajs = [Trajectory(x=x, u=u, dt=0.1) for x, u in parts]
    model = ic.identify("dmdc", trajs)
    np.testing.assert_allclose(model.A, A, atol=1e-9)
    np.testing.assert_allclose(model.B, B, atol=1e-9)
    # Glued into one record, the jump between the episodes would be a bogus transition.
    glued = Trajectory(x=np.vstack([parts[0][0], parts[1][0][1:]]), u=np.vstack([parts[0][1], parts[1][1]]), dt=0.1)
    assert np.abs(ic.identify("dmdc", glued).A - A).max() > 1e-6


@pytest.mark.parametrize("svd_rank, svd_output_rank", [(None, None), (3, None), (3, 1), (2, 2)])
def test_dmdc_physical_matrices_reproduce_pykoopman(cart_prbs, svd_rank, svd_output_rank):
    # pykoopman's A, B are in reduced SVD coordinates; ours must predict what it predicts.
    model = ic.identify("dmdc", cart_prbs, svd_rank=svd_rank, svd_output_rank=svd_output_rank)
    X, U, _ = cart_prbs.transitions()
    np.testing.assert_allclose(model.predict(X, U), model.koopman_.predict(X, U), atol=1e-10)
    rank = model.info["svd_output_rank"]
    assert np.linalg.matrix_rank(model.A, tol=1e-10) <= rank


def test_tls_and_fb_reduce_noise_bias():
    # Measurement noise on the regressors pulls least-squares eigenvalues inside the
    # unit circle (too much damping); TLS and forward-backward DMD remove that bias.
    A, B = _oscillator()
    lam_true = np.max(np.abs(np.linalg.eigvals(A)))
    bias = {m: [] for m in ("lstsq", "tls", "fb")}
    for seed in range(6):
        rng = np.random.default_rng(seed)
        x, u = _linear_record(A, B, 1000, rng, hold=5, x0=np.zeros(2))
        y = x + 0.05 * x.std(axis=0) * rng.standard_normal(x.shape)
        tr = Trajectory(x=y, u=u, dt=0.05)
        for method in bias:
            lam = np.max(np.abs(np.linalg.eigvals(ic.identify("dmdc", tr, method=method).A)))
            bias[method].append(lam - lam_true)
    mean = {m: float(np.mean(v)) for m, v in bias.items()}
    print("mean eigenvalue-magnitude bias:", mean)
    assert mean["lstsq"] < -1e-3  # least squares is too damped
    assert abs(mean["tls"]) < abs(mean["lstsq"]) / 10
    assert abs(mean["fb"]) < abs(mean["lstsq"]) / 10


def test_tls_noise_std_weights_states():
    A, B = _oscillator()
    rng = np.random.default_rng(0)
    x, u = _linear_record(A, B, 1000, rng, hold=5, x0=np.zeros(2))
    tr = Trajectory(x=x, u=u, dt=0.05)
    # On clean data any positive weighting gives the exact system.
    model = ic.identify("dmdc", tr, method="tls", noise_std=[1.0, 10.0])
    np.testing.assert_allclose(model.A, A, atol=1e-8)
    with pytest.raises(DataError, match="noise_std"):
        ic.identify("dmdc", tr, method="tls", noise_std=[1.0, -1.0])


def test_dmdc_simulate_predict_linearize(cart_prbs):
    model = ic.identify("dmdc", cart_prbs)
    u = cart_prbs.u[:40]
    sim = model.simulate(cart_prbs.x[0], u)
    x = cart_prbs.x[0]
    for k in range(40):
        x = model.predict(x, u[k])
        np.testing.assert_allclose(sim[k + 1], x, atol=1e-12)
    A, B = model.linearize(np.array([3.0, -1.0]), np.array([2.0]))
    np.testing.assert_array_equal(A, model.A)
    np.testing.assert_array_equal(B, model.B)
    np.testing.assert_array_equal(model.C, np.eye(2))
    np.testing.assert_array_equal(model.lift(cart_prbs.x), cart_prbs.x)
    f = model.casadi_step()
    X, U, _ = cart_prbs.transitions()
    np.testing.assert_allclose(np.array(f(X.T, U.T)).T, model.predict(X, U), atol=1e-9)


def test_dmdc_options_are_checked(cart_prbs):
    with pytest.raises(TypeError, match="svd_rnak"):
        ic.identify("dmdc", cart_prbs, svd_rnak=2)
    with pytest.raises(OptionError):
        fit_dmdc(cart_prbs, observables="rbf")
    with pytest.raises(UnknownNameError, match="lstsq"):
        ic.identify("dmdc", cart_prbs, method="optimized")
    with pytest.raises(DataError, match="svd_rank"):
        ic.identify("dmdc", cart_prbs, svd_rank=6)  # more than n_x + n_u = 3
    with pytest.raises(DataError, match="svd_output_rank"):
        ic.identify("dmdc", cart_prbs, svd_rank=3, svd_output_rank=3)  # more than n_x
    with pytest.raises(IncompatibleError, match="svd_rank"):
        ic.identify("dmdc", cart_prbs, method="fb", svd_rank=2)
    with pytest.raises(DataError):
        ic.identify("dmdc", None)


def test_dmdc_rejects_constant_input():
    x = np.cumsum(np.ones((51, 2)), axis=0)
    with pytest.raises(DataError, match="never changes"):
        ic.identify("dmdc", Trajectory(x=x, u=np.ones((50, 1)), dt=0.1))


# --- EDMDc ----------------------------------------------------------------------------------

_CUSTOM = ("x_dot*cos(theta)", lambda x: x[:, 1] * np.cos(x[:, 2]),
           lambda x: x[1] * __import__("casadi").cos(x[2]))

_OBSERVABLE_CASES = {
    "auto": {},
    "rbf": {"observables": "rbf", "n_centers": 8},
    "thinplate": {"observables": "rbf", "n_centers": 8, "rbf_kernel": "thinplate", "centers": "random"},
    "polynomial": {"observables": "polynomial", "degree": 3, "poly_states": ["theta", "theta_dot"]},
    "trig+products": {"observables": ["trig", "trig_products"]},
    "custom+trig": {"observables": ("trig", _CUSTOM)},
    "custom": {"observables": _CUSTOM},
}


@pytest.mark.parametrize("case", list(_OBSERVABLE_CASES))
def test_edmdc_casadi_matches_numpy(pendulum_strong_train, case):
    model = ic.identify("edmdc", pendulum_strong_train, **_OBSERVABLE_CASES[case])
    assert isinstance(model, EDMDcModel)
    rng = np.random.default_rng(1)
    X = np.vstack([pendulum_strong_train[0].x[::7], rng.normal(0, 0.5, (20, 4))])
    U = rng.normal(0, 5, (X.shape[0], 1))
    Z = model.lift(X)
    assert Z.shape == (X.shape[0], model.n_z)
    np.testing.assert_array_equal(Z[:, :4], X)                   # the state comes first ...
    np.testing.assert_allclose(Z @ model.C.T, X, atol=0)         # ... so C selects it
    np.testing.assert_allclose(np.array(model.casadi_lift()(X.T)).T, Z, atol=1e-9, rtol=1e-9)
    np.testing.assert_allclose(np.array(model.casadi_step()(X.T, U.T)).T, model.predict(X, U), atol=1e-9,
                               rtol=1e-9)
    assert len(model.observable_names) == model.n_z


def test_fitted_models_pickle(pendulum_strong_train):
    import pickle
    x, u = pendulum_strong_train[0].x[:20], pendulum_strong_train[0].u[:20]
    for model in (ic.identify("dmdc", pendulum_strong_train),
                  ic.identify("edmdc", pendulum_strong_train, observables=["auto", "rbf", "polynomial"], n_centers=5)):
        model.casadi_step()
        clone = pickle.loads(pickle.dumps(model))
        np.testing.assert_array_equal(clone.predict(x, u), model.predict(x, u))
        np.testing.assert_allclose(np.array(clone.casadi_step()(x.T, u.T)).T, model.predict(x, u), atol=1e-9)


def test_edmdc_linearize_matches_finite_differences(pendulum_strong_train):
    model = ic.identify("edmdc", pendulum_strong_train, observables=["trig", "trig_products", "rbf"], n_centers=6)
    rng = np.random.default_rng(2)
    for _ in range(3):
        x0, u0 = rng.normal(0, 0.2, 4), rng.normal(0, 2, 1)
        A, B = model.linearize(x0, u0)
        h = 1e-6
        A_fd = np.column_stack([(model.predict(x0 + h * e, u0) - model.predict(x0 - h * e, u0)) / (2 * h)
                                for e in np.eye(4)])
        B_fd = (model.predict(x0, u0 + h) - model.predict(x0, u0 - h))[:, None] / (2 * h)
        np.testing.assert_allclose(A, A_fd, atol=1e-6)
        np.testing.assert_allclose(B, B_fd, atol=1e-6)


def test_edmdc_simulate_equals_repeated_predict(pendulum_strong_train):
    model = ic.identify("edmdc", pendulum_strong_train)
    tr = pendulum_strong_train[1]
    sim = model.simulate(tr.x[0], tr.u[:30])
    x = tr.x[0]
    for k in range(30):
        x = model.predict(x, tr.u[k])
        np.testing.assert_allclose(sim[k + 1], x, rtol=1e-12, atol=1e-12)
    # The lifted recursion starts from the same lifted state and agrees on step one.
    lifted = model.simulate_lifted(tr.x[0], tr.u[:30])
    np.testing.assert_allclose(lifted[1], sim[1], atol=1e-12)


def test_edmdc_on_pendulum_closed_loop(pendulum_strong_train, pendulum_strong_val):
    dmdc = ic.identify("dmdc", pendulum_strong_train)
    edmdc = ic.identify("edmdc", pendulum_strong_train)
    print(f"fit times on {sum(t.n_steps for t in pendulum_strong_train)} samples: DMDc {dmdc.fit_time:.4f} s, "
          f"EDMDc {edmdc.fit_time:.4f} s (n_z = {edmdc.n_z}: {edmdc.observable_names})")
    s_d, s_e = ic.evaluate_model(dmdc, pendulum_strong_val), ic.evaluate_model(edmdc, pendulum_strong_val)
    print(s_d.summary())
    print(s_e.summary())
    for s in (s_d, s_e):
        assert np.all(np.isfinite(s.one_step_mse_per_state))
        assert np.all(np.isfinite(s.k_step_nrmse))
    # sin/cos(theta) and the centripetal term capture what the linear model cannot.
    assert s_e.one_step_nrmse_per_state[3] < 0.95 * s_d.one_step_nrmse_per_state[3]
    assert s_e.k_step(25)[2] < s_d.k_step(25)[2]


def test_edmdc_regression_matches_pykoopman(pendulum_strong_train):
    from idcontrol.data import stack_transitions
    from idcontrol.models.dmdc import _import_pykoopman
    pk = _import_pykoopman()
    model = ic.identify("edmdc", pendulum_strong_train, observables=["auto", "rbf"], n_centers=10)
    X, U, Y = stack_transitions(pendulum_strong_train)
    Z, Zp = model.lift(X), model.lift(Y)
    ref = pk.Koopman(regressor=pk.regression.EDMDc()).fit(Z, y=Zp, u=U)
    np.testing.assert_allclose(model.A, np.asarray(ref.A), atol=1e-6)
    np.testing.assert_allclose(model.B, np.asarray(ref.B), atol=1e-6)


def test_edmdc_rbf_centres_are_seeded(pendulum_strong_train):
    a = ic.identify("edmdc", pendulum_strong_train, observables="rbf", n_centers=10, seed=5)
    b = ic.identify("edmdc", pendulum_strong_train, observables="rbf", n_centers=10, seed=5)
    c = ic.identify("edmdc", pendulum_strong_train, observables="rbf", n_centers=10, seed=6)
    np.testing.assert_array_equal(a.A, b.A)
    assert not np.allclose(a.info["rbf"]["centers"], c.info["rbf"]["centers"])
    fit_times = {}
    for obs in ("auto", "rbf", "polynomial"):
        fit_times[obs] = ic.identify("edmdc", pendulum_strong_train, observables=obs).fit_time
    print("EDMDc fit times (s):", json.dumps(fit_times))


def test_edmdc_ridge_shrinks_coefficients(pendulum_strong_train):
    plain = ic.identify("edmdc", pendulum_strong_train, observables="polynomial", degree=3)
    ridge = ic.identify("edmdc", pendulum_strong_train, observables="polynomial", degree=3, ridge=1e-3)
    assert np.linalg.norm(ridge.A[:, 4:]) < np.linalg.norm(plain.A[:, 4:])


def test_edmdc_on_cart_without_angles_is_dmdc(cart_prbs):
    model = ic.identify("edmdc", cart_prbs)
    assert model.n_z == 2
    np.testing.assert_allclose(model.A, ic.identify("dmdc", cart_prbs).A, atol=1e-10)


def test_edmdc_options_and_observables_are_checked(cart_prbs, pendulum_strong_train):
    with pytest.raises(TypeError, match="n_centres"):
        ic.identify("edmdc", cart_prbs, n_centres=5)
    with pytest.raises(UnknownNameError, match="fb"):
        fit_edmdc(cart_prbs, method="ols")
    with pytest.raises(IncompatibleError, match="ridge"):
        fit_edmdc(cart_prbs, method="fb", ridge=1.0)
    with pytest.raises(IncompatibleError, match="noise_std"):
        fit_edmdc(cart_prbs, method="iv", noise_std=[1.0, 1.0])
    with pytest.raises(IncompatibleError, match="noise_std"):
        fit_edmdc(cart_prbs, method="fb", noise_std=[1.0, 1.0])
    with pytest.raises(DataError, match="noise_std"):
        fit_edmdc(cart_prbs, method="tls", noise_std=[1.0, -1.0])
    with pytest.raises(DataError, match=r"expected shape \(2,\)"):
        fit_edmdc(cart_prbs, method="tls", noise_std=[1.0, 1.0, 1.0])
    with pytest.raises(DataError, match="angle"):
        ic.identify("edmdc", cart_prbs, observables="trig")
    with pytest.raises(UnknownNameError, match="rbf"):
        ic.identify("edmdc", cart_prbs, observables="fourier")
    with pytest.raises(DataError, match="disagree"):
        bad = ("g", lambda x: x[:, 0] ** 2, lambda x: x[0] ** 3)
        ic.identify("edmdc", pendulum_strong_train, observables=["trig", bad])
    with pytest.raises(DataError, match="twice"):
        ic.identify("edmdc", pendulum_strong_train, observables=["auto", "trig"])
    with pytest.raises(DataError, match="degree"):
        ic.identify("edmdc", cart_prbs, observables="polynomial", degree=1)
    with pytest.raises(DataError, match="trig_states"):
        ic.identify("edmdc", pendulum_strong_train, observables="trig", trig_states=["phi"])


def test_edmdc_tls_fb_iv_reduce_noise_bias():
    # A system that is exactly linear in the lifting z = [x1, x2, x1^2] (Brunton et al.
    # 2016's example with an input on x2): x1+ = a x1, x2+ = b x2 + c x1^2 + u, so
    # (x1^2)+ = a^2 x1^2.  Noise on x is noise on the regressors Z: least squares
    # shrinks A (too much damping); TLS, forward-backward and instrumental variables on
    # the lifted pairs do not.
    a, b, c = 0.95, 0.8, 0.5
    A_true = np.array([[a, 0, 0], [0, b, c], [0, 0, a * a]])
    square = ("x1_sq", lambda x: x[:, 0] ** 2, lambda x: x[0] ** 2)
    err = {m: [] for m in ("lstsq", "tls", "fb", "iv")}
    for seed in range(3):
        rng = np.random.default_rng(seed)
        trajs = []
        for _ in range(60):
            x = np.empty((51, 2))
            x[0] = rng.uniform(-1, 1, 2)
            u = rng.uniform(-1, 1, (50, 1))
            for k in range(50):
                x[k + 1] = [a * x[k, 0], b * x[k, 1] + c * x[k, 0] ** 2 + u[k, 0]]
            trajs.append(Trajectory(x=x + 0.05 * rng.standard_normal(x.shape), u=u, dt=0.1))
        for method in err:
            model = ic.identify("edmdc", trajs, observables=[square], method=method)
            assert model.info["method"] == method
            err[method].append(np.linalg.norm(model.A - A_true) / np.linalg.norm(A_true))
    mean = {m: float(np.mean(v)) for m, v in err.items()}
    print("mean relative error of A:", mean)
    assert mean["lstsq"] > 0.025           # least squares is visibly biased here
    assert mean["tls"] < mean["lstsq"] / 3
    assert mean["fb"] < mean["lstsq"] / 3
    assert mean["iv"] < mean["lstsq"] / 3


def test_edmdc_robust_methods_agree_with_lstsq_on_clean_data(pendulum_strong_train):
    ref = ic.identify("edmdc", pendulum_strong_train)
    for method in ("tls", "fb", "iv"):
        model = ic.identify("edmdc", pendulum_strong_train, method=method)
        X, U, Y = (np.vstack(a) for a in zip(*(tr.transitions() for tr in pendulum_strong_train)))
        rmse = np.sqrt(((model.predict(X, U) - Y) ** 2).mean(axis=0))
        rmse_ref = np.sqrt(((ref.predict(X, U) - Y) ** 2).mean(axis=0))
        # TLS and FB trade some variance on clean data for no noise bias: a few times
        # the least-squares residual, not more.
        assert np.all(rmse < 3 * rmse_ref + 1e-6), (method, rmse, rmse_ref)


# --- spectra --------------------------------------------------------------------------------

def test_spectrum_of_oscillator():
    A, B = _oscillator(dt=0.05, f=0.5, zeta=0.02)
    rng = np.random.default_rng(0)
    x, u = _linear_record(A, B, 300, rng)
    model = ic.identify("dmdc", Trajectory(x=x, u=u, dt=0.05))
    spec = spectrum(model)
    assert isinstance(spec, Spectrum)
    np.testing.assert_allclose(spec.natural_frequency, [0.5, 0.5], rtol=1e-6)
    np.testing.assert_allclose(spec.frequency, [0.5 * np.sqrt(1 - 0.02**2)] * 2, rtol=1e-6)  # damped
    np.testing.assert_allclose(spec.damping, [0.02, 0.02], rtol=1e-6)
    np.testing.assert_allclose(np.exp(spec.continuous * spec.dt), spec.eigenvalues, rtol=1e-12)
    # modes are eigenvectors: A W = W diag(lambda)
    np.testing.assert_allclose(model.A @ spec.modes, spec.modes * spec.eigenvalues, atol=1e-10)
    assert spec.spectral_radius < 1
    assert "damping" in spec.table()


def test_spectrum_of_lifted_model_and_linearisation(pendulum_strong_train):
    edmdc = ic.identify("edmdc", pendulum_strong_train)
    spec = spectrum(edmdc)
    assert spec.eigenvalues.shape == (edmdc.n_z,) and spec.modes.shape == (4, edmdc.n_z)
    true = ic.identify("true", plant="pendulum")
    with pytest.raises(IncompatibleError, match="x_eq"):
        spectrum(true)
    lin = spectrum(true, np.zeros(4), np.zeros(1))
    assert lin.spectral_radius > 1  # the upright pendulum is unstable


def test_plot_eigenvalues(pendulum_strong_train):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    models = {"DMDc": ic.identify("dmdc", pendulum_strong_train), "EDMDc": ic.identify("edmdc", pendulum_strong_train)}
    ax = plot_eigenvalues(models)
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels[0] == "unit circle" and any(l.startswith("DMDc") for l in labels) \
        and any(l.startswith("EDMDc") for l in labels)
    assert "Re" in ax.get_xlabel() and "Im" in ax.get_ylabel()
    plt.close("all")
