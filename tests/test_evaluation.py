"""Open-loop model scores (idcontrol.evaluation)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from _data import record_pendulum_lqr

import idcontrol as ic
from idcontrol.data import Trajectory
from idcontrol.errors import DataError, IncompatibleError, OptionError, ShapeError
from idcontrol.evaluation import ModelScores, evaluate_model, plot_simulation, recorded_in_closed_loop
from idcontrol.models import LinearModel, Model


@pytest.fixture(scope="module")
def cart_val():
    # Short enough not to reach the walls: the smooth true model is then exact.
    tr = ic.collect(ic.make_env("cart"), ic.signals.PRBS(amplitude=2.0, min_hold=5), n_steps=150, seed=1)
    assert not tr.clipped.any()
    return tr


@pytest.fixture(scope="module")
def cart_true(cart_val):
    return ic.identify("true", cart_val)


@pytest.fixture(scope="module")
def pendulum_closed_loop():
    return record_pendulum_lqr((4, 5), amplitude=6.0, min_hold=5, n_steps=300)


class _Diverging(Model):
    """x+ = 1000 x + u: overflows to inf after about 100 steps."""

    name = "diverging"

    def _predict(self, x, u):
        return 1e3 * x + u.sum(axis=1, keepdims=True)

    def _casadi_expr(self, x, u):
        return 1e3 * x + u[0]


class _Raising(_Diverging):
    name = "raising"

    def _predict(self, x, u):
        if np.abs(x).max() > 0.2:
            raise FloatingPointError("state left the fitted region")
        return x + 0.01 * u


def test_perfect_model_scores(cart_val, cart_true):
    s = evaluate_model(cart_true, cart_val)
    assert isinstance(s, ModelScores)
    assert s.one_step_mse < 1e-20 and max(s.one_step_mse_per_state) < 1e-20
    assert max(s.free_run_nrmse_per_state) < 1e-9
    assert min(s.fit_percent_per_state) > 100 - 1e-7
    assert min(s.r2_per_state) > 1 - 1e-12
    assert np.max(s.k_step_nrmse) < 1e-9
    assert s.prediction_horizon == cart_val.n_steps
    assert s.prediction_horizon_s == pytest.approx(cart_val.n_steps * cart_val.dt)
    assert s.warnings == ()
    assert s.n_transitions == cart_val.n_steps and s.horizons == (1, 5, 10, 25, 50)


def test_perfect_model_on_closed_loop_data_warns_about_the_free_run(pendulum_closed_loop):
    true = ic.identify("true", pendulum_closed_loop)
    s = evaluate_model(true, pendulum_closed_loop)
    assert s.n_trajectories == 2 and s.n_transitions == sum(t.n_steps for t in pendulum_closed_loop)
    assert max(s.one_step_nrmse_per_state) < 1e-12 and np.max(s.k_step_nrmse) < 1e-9
    assert min(s.fit_percent_per_state) > 99.99
    assert any("closed loop" in w and "k-step" in w for w in s.warnings)
    assert s.spectral_radius > 1  # the upright pendulum


def test_wrong_input_gain_scores_worse(cart_val, cart_true):
    A, B = cart_true.linearize(np.zeros(2), np.zeros(1))
    wrong = LinearModel(A, 1.5 * B, dt=cart_val.dt, state_names=cart_val.state_names)
    good, bad = evaluate_model(cart_true, cart_val), evaluate_model(wrong, cart_val)
    assert bad.one_step_mse > good.one_step_mse + 1e-8
    assert all(b < g for b, g in zip(bad.fit_percent_per_state, good.fit_percent_per_state))
    assert all(b < g for b, g in zip(bad.r2_per_state, good.r2_per_state))
    assert np.all(np.asarray(bad.k_step_nrmse) > np.asarray(good.k_step_nrmse))
    assert bad.prediction_horizon < good.prediction_horizon
    # k-step errors grow with k for a model with a wrong gain
    assert bad.k_step(50)[0] > bad.k_step(5)[0] > bad.k_step(1)[0]


def test_definitions_match_an_independent_computation(cart_val, cart_true):
    A, B = cart_true.linearize(np.zeros(2), np.zeros(1))
    model = LinearModel(A, 1.2 * B, dt=cart_val.dt)
    s = evaluate_model(model, cart_val, horizons=(7,))
    x, u = cart_val.x, cart_val.u
    std = x.std(axis=0)
    one = model.predict(x[:-1], u) - x[1:]
    np.testing.assert_allclose(s.one_step_mse_per_state, (one**2).mean(axis=0), rtol=1e-12)
    np.testing.assert_allclose(s.one_step_nrmse_per_state, np.sqrt((one**2).mean(axis=0)) / std, rtol=1e-12)
    inc = x[1:] - x[:-1]
    r2 = 1 - (one**2).sum(axis=0) / ((inc - inc.mean(axis=0)) ** 2).sum(axis=0)
    np.testing.assert_allclose(s.r2_per_state, r2, rtol=1e-12)
    sim = model.simulate(x[0], u)
    e = sim[1:] - x[1:]
    np.testing.assert_allclose(s.free_run_nrmse_per_state, np.sqrt((e**2).mean(axis=0)) / std, rtol=1e-12)
    fit = 100 * (1 - np.linalg.norm(e, axis=0) / np.linalg.norm(x[1:] - x[1:].mean(axis=0), axis=0))
    np.testing.assert_allclose(s.fit_percent_per_state, fit, rtol=1e-12)
    k = 7
    ek = np.array([model.simulate(x[j], u[j:j + k])[-1] - x[j + k] for j in range(cart_val.n_steps - k + 1)])
    np.testing.assert_allclose(s.k_step(k), np.sqrt((ek**2).mean(axis=0)) / std, rtol=1e-9)


def test_prediction_horizon_of_a_constant_drift(cart_val, cart_true):
    A, B = cart_true.linearize(np.zeros(2), np.zeros(1))
    std_pos = cart_val.x[:, 0].std()
    d = 0.003 * std_pos
    drift = LinearModel(A, B, dt=cart_val.dt, c=[d, 0.0])   # position error after k steps: k d
    s = evaluate_model(drift, cart_val, tolerance=0.1)
    # the steps k with k d <= 0.1 std are within tolerance (0.1 / 0.003 = 33.3)
    assert s.prediction_horizon == 33


def test_diverging_model_warns_instead_of_raising(cart_val):
    s = evaluate_model(_Diverging(dt=cart_val.dt, n_x=2, n_u=1), cart_val, horizons=(1, 120))
    assert any("diverged (non-finite after" in w for w in s.warnings)
    assert np.all(np.isnan(s.free_run_nrmse_per_state)) and np.isnan(s.free_run_mse)
    assert np.isnan(s.k_step(120)).all() and np.isfinite(s.k_step(1)).all()
    assert any("120-step prediction blew up" in w for w in s.warnings)
    assert s.prediction_horizon < 10
    assert any("unstable" in w for w in s.warnings)
    json.dumps(s.to_dict(), allow_nan=False)


def test_model_that_raises_gets_nan_scores(cart_val):
    s = evaluate_model(_Raising(dt=cart_val.dt, n_x=2, n_u=1), cart_val)
    assert any("FloatingPointError" in w for w in s.warnings)
    assert np.isnan(s.one_step_mse)
    assert "raising" in s.summary()


def test_unstable_model_where_data_was_stable(cart_val, cart_true):
    A, B = cart_true.linearize(np.zeros(2), np.zeros(1))
    unstable = LinearModel(1.02 * A, B, dt=cart_val.dt)
    s = evaluate_model(unstable, cart_val)
    assert s.spectral_radius == pytest.approx(1.02)
    assert any(w.startswith("model is unstable") and "where the data was stable" in w for w in s.warnings)
    assert not any("unstable" in w for w in evaluate_model(cart_true, cart_val).warnings)


def test_open_loop_unstable_plant_points_to_k_step_scores():
    # The pendulum falls in open loop: the record terminates early.
    tr = ic.collect(ic.make_env("pendulum"), ic.signals.PRBS(amplitude=1.0), n_steps=300, seed=0)
    assert tr.metadata["terminated"] and recorded_in_closed_loop(tr) is False
    s = evaluate_model(ic.identify("true", tr), tr)
    assert any("not meaningful" in w and "unstable" in w for w in s.warnings)


def test_clipped_validation_data_is_flagged():
    tr = ic.collect(ic.make_env("cart"), ic.signals.PRBS(amplitude=10.0), n_steps=500, seed=0)
    true = ic.identify("true", tr)
    s = evaluate_model(true, tr)
    assert any("plant limits" in w for w in s.warnings)
    assert s.n_transitions == tr.n_steps - tr.clipped.sum()
    assert s.one_step_mse < 1e-20 and np.max(s.k_step_nrmse) < 1e-9   # clipped windows left out
    assert evaluate_model(true, tr, keep_clipped=True).one_step_mse > 1e-6


def test_scores_to_dict_and_summary(cart_val, cart_true):
    s = evaluate_model(cart_true, cart_val, horizons=(3, 1))
    d = json.loads(json.dumps(s.to_dict(), allow_nan=False))
    assert d["horizons"] == [1, 3] and set(d["k_step_nrmse"]) == {"1", "3"}
    assert set(d["fit_percent_per_state"]) == {"position", "velocity"}
    text = s.summary()
    assert "position" in text and "3-step NRMSE" in text and "prediction horizon" in text


def test_long_horizon_without_data_is_nan(cart_val, cart_true):
    s = evaluate_model(cart_true, cart_val, horizons=(1, 1000))
    assert np.isnan(s.k_step(1000)).all() and np.isfinite(s.k_step(1)).all()
    assert any("1000-step" in w for w in s.warnings)


def test_bad_arguments(cart_val, cart_true, pendulum_closed_loop):
    with pytest.raises(TypeError, match="horizon"):
        evaluate_model(cart_true, cart_val, horizon=5)
    with pytest.raises(OptionError):
        ic.evaluate_model(cart_true, cart_val, n_steps=3)
    with pytest.raises(DataError, match="horizons"):
        evaluate_model(cart_true, cart_val, horizons=(0, 5))
    with pytest.raises(DataError, match="tolerance"):
        evaluate_model(cart_true, cart_val, tolerance=-1)
    with pytest.raises(ShapeError):
        evaluate_model(cart_true, pendulum_closed_loop)
    other_dt = Trajectory(x=cart_val.x, u=cart_val.u, dt=0.1)
    with pytest.raises(IncompatibleError, match="dt"):
        evaluate_model(cart_true, other_dt)
    with pytest.raises(DataError):
        evaluate_model(cart_true, [])


def test_plot_simulation(cart_val, cart_true):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    A, B = cart_true.linearize(np.zeros(2), np.zeros(1))
    models = {"true": cart_true, "wrong B": LinearModel(A, 1.5 * B, dt=cart_val.dt),
              "diverging": _Diverging(dt=cart_val.dt, n_x=2, n_u=1)}
    axes = plot_simulation(models, cart_val)
    assert len(axes) == 2
    assert axes[0].get_ylabel() == "position (m)" and axes[1].get_ylabel() == "velocity (m/s)"
    assert axes[1].get_xlabel() == "time (s)"
    first = axes[0].get_lines()[0]
    assert first.get_color() == "black" and first.get_label() == "validation data"
    labels = [t.get_text() for t in axes[0].get_legend().get_texts()]
    assert any(l.startswith("diverging (diverged") for l in labels)
    with pytest.raises(ShapeError):
        plot_simulation(models, cart_val, ax=[axes[0]])
    plt.close("all")


def test_r2_is_undefined_not_garbage_for_a_constant_increment():
    import idcontrol as ic
    env = ic.make_env("cart")
    train = ic.collect(env, ic.signals.PRBS(amplitude=10.0), n_steps=300, seed=0)
    step = ic.collect(env, ic.signals.Step(amplitude=5.0), n_steps=40, seed=0)  # constant velocity increment
    scores = ic.evaluate_model(ic.identify("dmdc", train), step)
    r2 = dict(zip(scores.state_names, scores.r2_per_state))
    assert any("R2 undefined for velocity" in w for w in scores.warnings)
    assert np.isnan(r2["velocity"]) and r2["position"] > 0.99
