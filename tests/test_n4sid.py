"""N4SID: the poles of noise-free linear data against nfoursid and the true plant, its Kalman gain, its options."""

import numpy as np
import pandas as pd
import pytest

import idcontrol as ic
from idcontrol.errors import DataError

A3 = np.array([[0.9, 0.2, 0.0], [-0.2, 0.9, 0.1], [0.0, 0.0, 0.7]])
B3 = np.array([[1.0, 0.0], [0.5, 0.2], [0.0, 1.0]])
C3 = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


def _lti(n=600, seed=0, noise=0.0, process=0.0):
    rng = np.random.default_rng(seed)
    u = rng.standard_normal((n, 2))
    x, ys = np.zeros(3), []
    for k in range(n):
        ys.append(C3 @ x)
        x = A3 @ x + B3 @ u[k] + process * rng.standard_normal(3)
    ys.append(C3 @ x)
    y = np.array(ys) + noise * rng.standard_normal((n + 1, 2))
    return ic.Trajectory(y=y, u=u, dt=0.1, output_names=("y0", "y1"), input_names=("u0", "u1"))


def _poles(A):
    return np.sort_complex(np.linalg.eigvals(A))


def test_poles_match_nfoursid_and_the_system_on_noise_free_data():
    from nfoursid.nfoursid import NFourSID
    tr = _lti()
    model = ic.identify("n4sid", tr, block_rows=5)
    assert model.info["order"] == 3 and model.info["order_from"] == "singular-value gap"
    df = pd.DataFrame(np.hstack([tr.u, tr.y[:-1]]), columns=["u0", "u1", "y0", "y1"])
    ref = NFourSID(df, output_columns=["y0", "y1"], input_columns=["u0", "u1"], num_block_rows=5)
    ref.subspace_identification()
    ref_model, _ = ref.system_identification(rank=3)
    np.testing.assert_allclose(_poles(model.A), _poles(ref_model.a), atol=1e-6)
    np.testing.assert_allclose(_poles(model.A), _poles(A3), atol=1e-6)
    # the same input-output behaviour: Markov parameters C A^j B
    for j in range(4):
        np.testing.assert_allclose(model.C @ np.linalg.matrix_power(model.A, j) @ model.B,
                                   C3 @ np.linalg.matrix_power(A3, j) @ B3, atol=1e-8)
    assert model.output_names == ("y0", "y1") and np.array_equal(model.output_matrix, model.C)
    np.testing.assert_array_equal(model.D, np.zeros((2, 2)))


def test_the_cart_from_its_position_alone_is_a_double_integrator():
    import control as ct
    env = ic.make_env("cart", observe=("position",))
    data = [ic.collect(env, ic.signals.PRBS(amplitude=2.0, min_hold=3), n_steps=300, seed=s) for s in (0, 1)]
    model = ic.identify("n4sid", data)
    assert model.n_x == 2
    true = ct.c2d(ct.ss([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], [[1.0, 0.0]], 0.0), data[0].dt)
    # a double pole at 1 moves by sqrt(rounding) under any perturbation: compare the characteristic polynomial
    np.testing.assert_allclose(np.poly(model.A), np.poly(true.A), atol=1e-8)
    np.testing.assert_allclose(np.abs(np.linalg.eigvals(model.A)), 1.0, atol=1e-6)
    Gm, Gt = ct.ss2tf(model.to_statespace()), ct.ss2tf(true)
    np.testing.assert_allclose(np.ravel(Gm.num[0][0])[-2:], np.ravel(Gt.num[0][0])[-2:], rtol=1e-6)


def test_the_kalman_gain_gives_a_stable_predictor_better_than_the_free_run():
    tr = _lti(n=2000, seed=1, noise=0.05, process=0.05)
    model = ic.identify("n4sid", tr, block_rows=8)
    assert model.info["order"] == 3
    assert np.max(np.abs(np.linalg.eigvals(model.A - model.K @ model.C))) < 1.0
    val = _lti(n=500, seed=2, noise=0.05, process=0.05)
    s_pred, s_free = np.zeros(3), np.zeros(3)
    e_pred, e_free = [], []
    for k in range(val.n_steps):
        e_pred.append(val.y[k] - model.C @ s_pred)
        e_free.append(val.y[k] - model.C @ s_free)
        s_pred = model.A @ s_pred + model.B @ val.u[k] + model.K @ e_pred[-1]
        s_free = model.A @ s_free + model.B @ val.u[k]
    rms = lambda e: float(np.sqrt(np.mean(np.square(e[50:]))))  # noqa: E731
    print(f"one-step predictor RMS {rms(e_pred):.4f}, free run RMS {rms(e_free):.4f}")
    assert rms(e_pred) < 0.8 * rms(e_free)
    est = ic.make_estimator("kf", model, Q_w=model.noise["Q"], R_v=model.noise["R"])
    assert est.n_y == 2 and np.array_equal(est.C, model.C)


def test_order_option_episodes_and_bad_options():
    data = [_lti(n=300, seed=s) for s in (3, 4)]
    model = ic.identify("n4sid", data, order=3, block_rows=4)
    assert model.info["order_from"] == "given" and model.info["n_windows"] == 2 * (300 - 8 + 1)
    np.testing.assert_allclose(_poles(model.A), _poles(A3), atol=1e-6)
    with pytest.raises(DataError, match="expected at most block_rows \\* n_y = 4"):
        ic.identify("n4sid", data, order=5, block_rows=2)
    with pytest.raises(DataError, match="expected at least 64 windows"):
        ic.identify("n4sid", data[0].segment(0, 40), block_rows=8)
    with pytest.raises(TypeError, match="bogus"):
        ic.identify("n4sid", data, bogus=1)
