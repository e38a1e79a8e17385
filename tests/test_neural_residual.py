"""The MLP baseline and the physics-plus-residual model."""

import numpy as np
import pytest
from _data import k_step_nrmse, record_cart_prbs

import idcontrol as ic
from idcontrol.errors import DataError, IncompatibleError, OptionError, UnknownNameError

# --- data: cart_prbs, pendulum_train, pendulum_val (tests/conftest.py) ------------------------------

@pytest.fixture(scope="module")
def cart_train(cart_prbs):
    return [cart_prbs]


@pytest.fixture(scope="module")
def cart_val():
    return [record_cart_prbs(5)]


@pytest.fixture(scope="module")
def pendulum_mlp(pendulum_train):
    return ic.identify("mlp", pendulum_train)


@pytest.fixture(scope="module")
def wrong_physics():
    # The cart-pole's equations with a pole twice as heavy and 30 % shorter.
    return ic.identify("true", plant=ic.envs.PendulumParams(masspole=0.2, length=0.7))


def one_step_rms(model, trajs):
    X, U, Y = ic.data.stack_transitions(trajs)
    return np.sqrt(np.mean((model.predict(X, U) - Y) ** 2, axis=0))


def persistence_rms(trajs):
    """Error of the baseline that predicts x_{k+1} = x_k."""
    X, _, Y = ic.data.stack_transitions(trajs)
    return np.sqrt(np.mean((X - Y) ** 2, axis=0))


def assert_casadi_matches_predict(model, scale, u_scale, n=20, seed=0):
    f = model.casadi_step()
    rng = np.random.default_rng(seed)
    for _ in range(n):
        x, u = rng.normal(0, scale, model.n_x), rng.normal(0, u_scale, model.n_u)
        np.testing.assert_allclose(np.array(f(x, u)).ravel(), model.predict(x, u), rtol=1e-9, atol=1e-9)


# --- MLP --------------------------------------------------------------------------------------------

def test_mlp_beats_the_persistence_baseline_on_the_cart(cart_train, cart_val):
    model = ic.identify("mlp", cart_train)
    ratio = one_step_rms(model, cart_val) / persistence_rms(cart_val)
    print(f"\ncart MLP fit_time {model.fit_time:.2f} s, {model.info['n_iter']} iterations, "
          f"one-step RMS / persistence: {np.round(ratio, 4)}")
    assert np.all(ratio < 0.3), ratio


def test_mlp_beats_the_persistence_baseline_on_the_pendulum(pendulum_mlp, pendulum_val):
    ratio = one_step_rms(pendulum_mlp, pendulum_val) / persistence_rms(pendulum_val)
    print(f"\npendulum MLP fit_time {pendulum_mlp.fit_time:.2f} s, one-step RMS / persistence: {np.round(ratio, 4)}, "
          f"25-step NRMSE {np.round(k_step_nrmse(pendulum_mlp, pendulum_val), 4)}")
    assert np.all(ratio < 0.1), ratio


def test_mlp_casadi_step_matches_predict(pendulum_mlp):
    assert_casadi_matches_predict(pendulum_mlp, scale=0.3, u_scale=3.0)
    A, B = pendulum_mlp.linearize(np.zeros(4), np.zeros(1))
    eps = 1e-6
    B_fd = (pendulum_mlp.predict(np.zeros(4), [eps]) - pendulum_mlp.predict(np.zeros(4), [-eps])) / (2 * eps)
    np.testing.assert_allclose(B[:, 0], B_fd, atol=1e-7)


@pytest.mark.parametrize("activation", ["relu", "logistic"])
def test_mlp_other_activations_export_to_casadi(cart_train, activation):
    model = ic.identify("mlp", cart_train, hidden_layer_sizes=(8,), activation=activation, max_iter=50)
    assert_casadi_matches_predict(model, scale=5.0, u_scale=5.0)


def test_exported_forward_pass_equals_sklearn(cart_train):
    from sklearn.neural_network import MLPRegressor

    from idcontrol.models.neural import MLP_DEFAULTS, fit_standardized_mlp
    X, U, Y = ic.data.stack_transitions(cart_train)
    Z, T = np.hstack([X, U]), Y - X
    opts = {**MLP_DEFAULTS, "hidden_layer_sizes": (16, 16), "max_iter": 100}
    net, _ = fit_standardized_mlp(Z, T, opts)
    reg = MLPRegressor(hidden_layer_sizes=(16, 16), activation="tanh", solver="lbfgs", alpha=opts["alpha"],
                       max_iter=100, tol=opts["tol"], random_state=0)
    import warnings

    from threadpoolctl import threadpool_limits
    with warnings.catch_warnings(), threadpool_limits(limits=1, user_api="blas"):
        warnings.simplefilter("ignore")
        reg.fit((Z - net.z_mean) / net.z_std, (T - net.t_mean) / net.t_std)
    np.testing.assert_allclose(net(Z), reg.predict((Z - net.z_mean) / net.z_std) * net.t_std + net.t_mean,
                               rtol=1e-6, atol=1e-9)


def test_mlp_same_seed_same_model(cart_train):
    options = {"hidden_layer_sizes": (16,), "max_iter": 100}
    a = ic.identify("mlp", cart_train, seed=3, **options)
    b = ic.identify("mlp", cart_train, seed=3, **options)
    c = ic.identify("mlp", cart_train, seed=4, **options)
    x, u = np.array([[1.0, 2.0], [-3.0, 0.5]]), np.array([[1.0], [-4.0]])
    np.testing.assert_array_equal(a.predict(x, u), b.predict(x, u))
    assert not np.allclose(a.predict(x, u), c.predict(x, u))


def test_mlp_rejects_bad_options(cart_train):
    with pytest.raises(OptionError, match="hidden_layers"):
        ic.identify("mlp", cart_train, hidden_layers=(3,))
    with pytest.raises(DataError, match="hidden_layer_sizes"):
        ic.identify("mlp", cart_train, hidden_layer_sizes=(0,))
    with pytest.raises(UnknownNameError, match="tanh"):
        ic.identify("mlp", cart_train, activation="gelu")


# --- residual ---------------------------------------------------------------------------------------

def test_residual_corrects_wrong_physics(pendulum_train, pendulum_val, wrong_physics):
    model = ic.identify("residual", pendulum_train, nominal=wrong_physics)
    std = np.concatenate([tr.x for tr in pendulum_val]).std(axis=0)
    one_nom, one_res = one_step_rms(wrong_physics, pendulum_val) / std, one_step_rms(model, pendulum_val) / std
    k_nom, k_res = k_step_nrmse(wrong_physics, pendulum_val), k_step_nrmse(model, pendulum_val)
    print(f"\nresidual (sparse) fit_time {model.fit_time:.3f} s, corrects {model.info['corrected_states']}\n"
          f"one-step NRMSE nominal {np.round(one_nom, 5)} -> residual {np.round(one_res, 5)}\n"
          f"25-step NRMSE nominal {np.round(k_nom, 4)} -> residual {np.round(k_res, 4)}\n{model.equations()}")
    assert one_res.max() < 0.1 * one_nom.max()
    assert k_res.max() < 0.1 * k_nom.max()
    assert np.all(one_res <= one_nom + 1e-12)
    # The wrong masses and length only change the accelerations; the kinematic rows
    # (x+ = x + dt x_dot) are exact in the nominal model and left alone.
    assert model.info["corrected_states"] == ["x_dot", "theta_dot"]
    assert_casadi_matches_predict(model, scale=0.3, u_scale=3.0)


def test_residual_mlp_corrects_wrong_physics(pendulum_train, pendulum_val, wrong_physics):
    model = ic.identify("residual", pendulum_train, nominal=wrong_physics, residual="mlp",
                        hidden_layer_sizes=(32, 32))
    k_nom, k_res = k_step_nrmse(wrong_physics, pendulum_val), k_step_nrmse(model, pendulum_val)
    print(f"\nresidual (mlp) fit_time {model.fit_time:.2f} s, 25-step NRMSE {np.round(k_res, 4)}")
    assert k_res.max() < 0.1 * k_nom.max()
    assert_casadi_matches_predict(model, scale=0.3, u_scale=3.0)


def test_residual_nominal_from_metadata_with_overrides(pendulum_train, pendulum_val, wrong_physics):
    by_params = ic.identify("residual", pendulum_train, nominal="true",
                            nominal_params={"masspole": 0.2, "length": 0.7})
    by_model = ic.identify("residual", pendulum_train, nominal=wrong_physics)
    X, U, _ = ic.data.stack_transitions(pendulum_val)
    np.testing.assert_allclose(by_params.predict(X, U), by_model.predict(X, U), atol=1e-12)
    assert "masspole" in by_params.info["nominal"]


def test_residual_default_nominal_is_the_linearised_physics(pendulum_train, pendulum_val):
    model = ic.identify("residual", pendulum_train)
    assert isinstance(model.nominal, ic.LinearModel)
    assert "linearised" in model.info["nominal"]
    A, B = ic.identify("true", pendulum_train).linearize(np.zeros(4), np.zeros(1))
    np.testing.assert_allclose(model.nominal.A, A)
    # The residual adds what the linearisation misses.
    assert k_step_nrmse(model, pendulum_val).max() < k_step_nrmse(model.nominal, pendulum_val).max()
    assert_casadi_matches_predict(model, scale=0.3, u_scale=3.0)


def test_residual_needs_a_nominal_when_the_plant_is_unknown(pendulum_train):
    tr = pendulum_train[0]
    anonymous = ic.Trajectory(x=tr.x, u=tr.u, dt=tr.dt)              # no metadata
    with pytest.raises(DataError, match="nominal="):
        ic.identify("residual", anonymous)


def test_residual_rejects_bad_nominals_and_options(pendulum_train, wrong_physics):
    with pytest.raises(OptionError, match="massspole"):
        ic.identify("residual", pendulum_train, nominal="true", nominal_params={"massspole": 0.2})
    with pytest.raises(IncompatibleError, match="nominal_params"):
        ic.identify("residual", pendulum_train, nominal=wrong_physics, nominal_params={"masspole": 0.2})
    with pytest.raises(IncompatibleError, match="n_x=2"):
        ic.identify("residual", pendulum_train, nominal=ic.identify("true", plant="cart"))
    with pytest.raises(UnknownNameError, match="linearized"):
        ic.identify("residual", pendulum_train, nominal="physics")
    with pytest.raises(OptionError, match="hidden_layer_sizes"):
        ic.identify("residual", pendulum_train, residual="sparse", hidden_layer_sizes=(3,))
    with pytest.raises(UnknownNameError, match="sparse"):
        ic.identify("residual", pendulum_train, residual="gp")
