"""SINDYc on data recorded from the true plants, and the properties of its model."""

import numpy as np
import pytest
from _data import k_step_nrmse

import idcontrol as ic
from idcontrol.errors import DataError, IncompatibleError, OptionError, UnknownNameError
from idcontrol.models.sindy_library import LIBRARIES, build_library, features_casadi, features_numpy
from idcontrol.models.sparse_regression import stlsq

# --- data: cart_prbs, pendulum_train, pendulum_val (tests/conftest.py) ------------------------------

@pytest.fixture(scope="module")
def pendulum_model(pendulum_train):
    return ic.identify("sindyc", pendulum_train)


def _coef(model, state, feature):
    return model.coefficients_[model.state_names.index(state), model.feature_names_.index(feature)]


# --- required results -------------------------------------------------------------------------------

def test_cart_identity_library_recovers_the_double_integrator(cart_prbs):
    assert cart_prbs.clipped.any(), "the PRBS should drive the cart into a wall (what the masking is for)"
    model = ic.identify("sindyc", cart_prbs, library="identity")
    print(f"\ncart SINDYc fit_time {model.fit_time:.3f} s\n{model.equations(precision=6)}")
    assert model.feature_names_ == ["position", "velocity", "force"]
    # The notes got 1.002 and 0.980; masking the wall hits and the ZOH-consistent
    # derivative give the exact double integrator.
    assert abs(_coef(model, "position", "velocity") - 1.0) < 1e-3
    assert abs(_coef(model, "velocity", "force") - 1.0) < 1e-3
    expected_support = np.array([[False, True, False], [False, False, True]])
    np.testing.assert_array_equal(model.coefficients_ != 0, expected_support)
    assert "(position)' = 1.000 velocity" in model.equations()
    assert "(velocity)' = 1.000 force" in model.equations()
    assert model.is_linear


def test_cart_clipped_transitions_are_masked(cart_prbs):
    masked = ic.identify("sindyc", cart_prbs, library="identity")
    # Forward differences use one transition per row: exactly the clipped ones are left out.
    assert masked.info["n_rows"] == cart_prbs.n_steps - int(cart_prbs.clipped.sum())
    kept = ic.identify("sindyc", cart_prbs, library="identity", keep_clipped=True)
    assert kept.info["n_rows"] == cart_prbs.n_steps
    # The wall hits bias the fit when they are kept (what the notes saw).
    assert abs(_coef(kept, "velocity", "force") - 1.0) > 0.01


def test_cart_default_options_find_the_same_sparse_equations(cart_prbs):
    model = ic.identify("sindyc", cart_prbs)
    assert set(model.feature_names_) >= {"1", "position", "velocity", "force", "position^2", "force velocity"}
    active = {(s, f) for i, s in enumerate(model.state_names)
              for f, c in zip(model.feature_names_, model.coefficients_[i]) if c != 0}
    assert active == {("position", "velocity"), ("velocity", "force")}
    assert abs(_coef(model, "velocity", "force") - 1.0) < 1e-3


@pytest.mark.parametrize("options", [{"fd_order": 2}, {"differentiation": "smoothed"}])
def test_cart_other_differentiation_schemes_see_the_right_input(cart_prbs, options):
    # Central and smoothed derivatives respond to an average of u_{k-1} and u_k; pairing
    # them with u_k alone would halve the gain (0.56) or worse (0.29, smoothed).
    model = ic.identify("sindyc", cart_prbs, library="identity", **options)
    assert abs(_coef(model, "position", "velocity") - 1.0) < 0.01
    assert abs(_coef(model, "velocity", "force") - 1.0) < 0.01


def test_cart_discrete_variant_recovers_the_exact_zoh_step(cart_prbs):
    model = ic.identify("sindyc", cart_prbs, library="identity", discrete=True)
    dt = cart_prbs.dt
    assert model.discrete
    assert _coef(model, "position", "velocity") == pytest.approx(dt, rel=1e-6)
    assert _coef(model, "position", "force") == pytest.approx(0.5 * dt ** 2, rel=1e-6)
    assert _coef(model, "velocity", "force") == pytest.approx(dt, rel=1e-6)
    assert model.equations().startswith("(position)[k+1] = position + 0.033 velocity")
    x, u = np.array([1.0, -2.0]), np.array([3.0])
    np.testing.assert_allclose(model.predict(x, u), [1 - 2 * dt + 1.5 * dt ** 2, -2 + 3 * dt], atol=1e-9)


def test_pendulum_default_options_predict_25_steps_within_5_percent(pendulum_model, pendulum_val):
    nrmse = k_step_nrmse(pendulum_model, pendulum_val, k=25)
    print(f"\npendulum SINDYc (defaults) fit_time {pendulum_model.fit_time:.3f} s, "
          f"threshold {pendulum_model.info['threshold']}, {pendulum_model.info['n_terms']} terms\n"
          f"25-step NRMSE per state: {dict(zip(pendulum_model.state_names, np.round(nrmse, 5)))}\n"
          f"{pendulum_model.equations()}")
    assert np.all(nrmse < 0.05), nrmse
    # The regression found the physics' couplings, not just a fit: the gravity term of
    # the pole (g / (l (4/3 - m/M)) = 7.90 1/s^2) and the pole's pull on the cart.
    assert _coef(pendulum_model, "theta_dot", "theta") == pytest.approx(7.90, rel=0.02)
    assert _coef(pendulum_model, "x_dot", "theta") == pytest.approx(-0.718, rel=0.05)


def test_pendulum_threshold_is_chosen_by_cross_validation(pendulum_train, pendulum_val):
    auto = ic.identify("sindyc", pendulum_train)
    scores = auto.info["threshold_scores"]
    assert len(scores) > 1 and auto.info["threshold"] in [float(t) for t in scores]
    # A large fixed threshold drops the small theta couplings, and the 25-step error grows.
    coarse = ic.identify("sindyc", pendulum_train, threshold=0.05)
    assert "threshold_scores" not in coarse.info
    assert coarse.info["n_terms"] < auto.info["n_terms"]
    assert k_step_nrmse(coarse, pendulum_val).max() > 2 * k_step_nrmse(auto, pendulum_val).max()


# --- model properties -------------------------------------------------------------------------------

def test_simulate_equals_repeated_predict(pendulum_model, pendulum_val):
    tr = pendulum_val[0]
    sim = pendulum_model.simulate(tr.x[0], tr.u[:50])
    x = tr.x[0]
    for k in range(50):
        x = pendulum_model.predict(x, tr.u[k])
        np.testing.assert_allclose(sim[k + 1], x, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(sim[0], tr.x[0])


def test_linearize_matches_finite_differences_of_predict(pendulum_model):
    rng = np.random.default_rng(1)
    x0, u0 = rng.normal(0, 0.05, 4), rng.normal(0, 1.0, 1)
    A, B = pendulum_model.linearize(x0, u0)
    eps = 1e-6
    A_fd = np.column_stack([(pendulum_model.predict(x0 + eps * e, u0) - pendulum_model.predict(x0 - eps * e, u0))
                            / (2 * eps) for e in np.eye(4)])
    B_fd = ((pendulum_model.predict(x0, u0 + eps) - pendulum_model.predict(x0, u0 - eps)) / (2 * eps))[:, None]
    np.testing.assert_allclose(A, A_fd, atol=1e-6)
    np.testing.assert_allclose(B, B_fd, atol=1e-6)


_cos_theta_force = ("force cos(theta)", lambda x, u: np.cos(x[:, 2]) * u[:, 0],
                    lambda x, u: __import__("casadi").cos(x[2]) * u[0])


@pytest.mark.parametrize("options", [
    {},
    {"library": "polynomial", "degree": 3, "threshold": 0.0},
    {"library": ["control_affine", "fourier"], "n_frequencies": 2, "threshold": 0.0},
    {"library": ["identity", _cos_theta_force], "threshold": 0.0},
    {"substeps": 3, "threshold": 0.0},
    {"discrete": True, "degree": 3, "threshold": 0.0},
])
def test_casadi_step_matches_predict(pendulum_train, options):
    model = ic.identify("sindyc", pendulum_train, **options)
    f = model.casadi_step()
    rng = np.random.default_rng(2)
    for _ in range(20):
        x, u = rng.normal(0, 0.3, 4), rng.normal(0, 3.0, 1)
        np.testing.assert_allclose(np.array(f(x, u)).ravel(), model.predict(x, u), rtol=1e-9, atol=1e-9)


def test_numpy_and_casadi_features_are_identical():
    import casadi as ca
    names = ("a", "b", "c")
    terms = build_library(list(LIBRARIES), names, ("u", "v"), degree=3, n_frequencies=2, angle="b")
    assert len({t.name for t in terms}) == len(terms)            # combined without duplicates
    xs, us = ca.SX.sym("x", 3), ca.SX.sym("u", 2)
    f = ca.Function("theta", [xs, us], [features_casadi(terms, xs, us)])
    rng = np.random.default_rng(3)
    X, U = rng.normal(size=(30, 3)), rng.normal(size=(30, 2))
    got_np = features_numpy(terms, X, U)
    got_ca = np.array([np.array(f(X[i], U[i])).ravel() for i in range(30)])
    np.testing.assert_allclose(got_ca, got_np, rtol=1e-13, atol=1e-13)


def test_control_affine_library_has_no_powers_of_the_input():
    terms = build_library("control_affine", ("p", "v"), ("F",), degree=3)
    for t in terms:
        assert sum(p for kind, _, p in t.factors if kind == "u") <= 1, t.name
        assert sum(p for kind, _, p in t.factors if kind == "x") <= (2 if "F" in t.name else 3), t.name
    assert "F p v" in {t.name for t in terms} and "F^2" not in {t.name for t in terms}


def test_custom_term_is_checked_against_its_casadi_function(pendulum_train):
    wrong = ("bad", lambda x, u: np.cos(x[:, 2]), lambda x, u: __import__("casadi").sin(x[2]))
    with pytest.raises(IncompatibleError, match="bad"):
        ic.identify("sindyc", pendulum_train, library=["identity", wrong])


def test_own_stlsq_equals_pysindy_stlsq():
    import pysindy as ps
    rng = np.random.default_rng(4)
    theta = rng.normal(size=(300, 12))
    W = rng.normal(size=(3, 12)) * (rng.random((3, 12)) < 0.4)
    Y = theta @ W.T + 0.05 * rng.normal(size=(300, 3))
    for threshold in (0.0, 0.05, 0.3):
        ours = stlsq(theta, Y, threshold, alpha=0.05, max_iter=20)
        theirs = ps.STLSQ(threshold=threshold, alpha=0.05, max_iter=20).fit(theta, Y).coef_
        np.testing.assert_allclose(ours, theirs, atol=1e-9)


def test_pysindy_optimizer_and_stlsq_options_are_passed_through(cart_prbs):
    import pysindy as ps
    opt = ps.STLSQ(threshold=0.1)
    model = ic.identify("sindyc", cart_prbs, library="identity", optimizer=opt)
    assert abs(_coef(model, "velocity", "force") - 1.0) < 1e-3
    assert not hasattr(opt, "coef_")                          # the caller's optimizer is not fitted
    model = ic.identify("sindyc", cart_prbs, library="identity", threshold=0.1, ridge_kw={"solver": "svd"})
    assert abs(_coef(model, "velocity", "force") - 1.0) < 1e-3
    with pytest.raises(IncompatibleError, match="threshold"):
        ic.identify("sindyc", cart_prbs, optimizer=opt, threshold=0.1)


# --- errors -----------------------------------------------------------------------------------------

def test_unknown_option_is_rejected(cart_prbs):
    with pytest.raises(OptionError, match="treshold"):
        ic.identify("sindyc", cart_prbs, treshold=0.1)


def test_unknown_library_lists_the_valid_ones(cart_prbs):
    with pytest.raises(UnknownNameError, match="control_affine"):
        ic.identify("sindyc", cart_prbs, library="chebyshev")


def test_bad_option_values_are_rejected(cart_prbs):
    with pytest.raises(DataError, match="degree"):
        ic.identify("sindyc", cart_prbs, degree=0)
    with pytest.raises(DataError, match="threshold"):
        ic.identify("sindyc", cart_prbs, threshold="big")
    with pytest.raises(IncompatibleError, match="discrete"):
        ic.identify("sindyc", cart_prbs, discrete=True, fd_order=2)


def test_too_few_transitions_for_the_library_names_the_counts():
    traj = ic.collect(ic.make_env("cart"), ic.signals.PRBS(amplitude=5.0), n_steps=12, seed=0)
    with pytest.raises(DataError, match=r"20 features but only 12 usable"):
        ic.identify("sindyc", traj, library="polynomial", degree=3)


def test_constant_input_is_not_informative():
    from idcontrol.data import NotInformativeError
    traj = ic.collect(ic.make_env("cart"), lambda x, k: np.array([1.0]), n_steps=100, seed=0)
    with pytest.raises(NotInformativeError, match="never changes"):
        ic.identify("sindyc", traj)
