"""Identifiers on delay coordinates of (u, y): exact shift rows, ARX from DMDc, windows, NMPC on a delay model."""

import numpy as np
import pytest

import idcontrol as ic
from idcontrol.errors import DataError, IncompatibleError
from idcontrol.models.delays import DelayCoordinates, DelayModel, delay_trajectory


def _cart_positions(n=300, seeds=(0, 1)):
    env = ic.make_env("cart", observe=("position",))
    return [ic.collect(env, ic.signals.PRBS(amplitude=2.0, min_hold=2), n_steps=n, seed=s) for s in seeds]


def test_dmdc_on_delays_is_the_exact_arx_model_of_the_discretised_transfer_function():
    import control as ct
    data = _cart_positions()
    assert not any(tr.clipped.any() for tr in data)
    model = ic.identify("dmdc", data, delays=1)
    assert isinstance(model, ic.LiftedLinearModel) and model.is_linear and model.delays.delays == 1
    assert model.state_names == ("position", "position[k-1]", "force[k-1]") and model.output_names == ("position",)
    # y_{k+1} = -a1 y_k - a2 y_{k-1} + b0 u_k + b1 u_{k-1} with G(z) = (b0 z + b1) / (z^2 + a1 z + a2)
    G = ct.ss2tf(ct.c2d(ct.ss([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], [[1.0, 0.0]], 0.0), data[0].dt))
    num, den = np.ravel(G.num[0][0]), np.ravel(G.den[0][0])
    num = num[-2:] / den[0]
    np.testing.assert_allclose(model.A[0], [-den[1], -den[2], num[1]], rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose(model.B[0], [num[0]], rtol=1e-7)
    # the shift rows are the shift itself, not a fit
    np.testing.assert_array_equal(model.A[1:], [[1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    np.testing.assert_array_equal(model.B[1:], [[0.0], [1.0]])
    np.testing.assert_array_equal(model.output_matrix, [[1.0, 0.0, 0.0]])


def test_delay_trajectory_and_window_give_the_same_states():
    tr = _cart_positions(n=40, seeds=(3,))[0]
    d = 3
    z = delay_trajectory(tr, d)
    assert z.n_steps == tr.n_steps - d and z.x.shape == (tr.n_steps + 1 - d, 4 + 3)
    k = 10
    np.testing.assert_array_equal(z.x[k - d], np.r_[tr.y[k::-1][:d + 1, 0], tr.u[k - 1::-1][:d, 0]])
    coords = DelayCoordinates(d, tr.output_names, tr.input_names)
    np.testing.assert_array_equal(coords.state(tr.y[k - d:k + 1], tr.u[k - d:k]), z.x[k - d])
    win = coords.window()
    states = [win.update(tr.y[0])] + [win.update(tr.y[j], tr.u[j - 1]) for j in range(1, tr.n_steps + 1)]
    assert all(s is None for s in states[:d])              # the warm-up: d samples before the first state
    np.testing.assert_array_equal(np.array(states[d:]), z.x)
    with pytest.raises(DataError, match="expected None with the first sample"):
        coords.window().update(tr.y[0], tr.u[0])


def test_delay_trajectory_flags_every_state_whose_window_spans_a_clipped_transition():
    tr = ic.Trajectory(y=np.arange(11.0), u=np.ones(10), dt=0.1, clipped=np.arange(10) == 4)
    z = delay_trajectory(tr, 2)
    # transition k (of z_k, k = 2 ..) spans the recorded transitions k - 2 .. k
    np.testing.assert_array_equal(z.clipped, [k in (4, 5, 6) for k in range(2, 10)])


@pytest.mark.parametrize("name, options", [("sindyc", {}), ("mlp", {"hidden_layer_sizes": (16,), "max_iter": 200}),
                                           ("dmdc", {}), ("edmdc", {"observables": "rbf", "n_centers": 5})])
def test_delay_model_simulate_is_repeated_predict_and_the_past_shifts_exactly(name, options):
    data = _cart_positions(n=200)
    model = ic.identify(name, data, delays=2, **options)
    z0 = delay_trajectory(data[0], 2).x[0]
    u = data[1].u[:15]
    sim = model.simulate(z0, u)
    z = z0
    for k in range(15):
        z = model.predict(z, u[k])
        np.testing.assert_allclose(sim[k + 1], z, rtol=1e-12, atol=1e-12)
    # rows past y_k are the previous rows shifted (y_{k-1}, y_{k-2}, then u_k, u_{k-1})
    np.testing.assert_array_equal(sim[1:, 1:3], sim[:-1, 0:2])
    np.testing.assert_array_equal(sim[1:, 3], u[:, 0])
    np.testing.assert_array_equal(sim[1:, 4], sim[:-1, 3])
    assert model.output(sim).shape == (16, 1)
    if name in ("sindyc", "mlp"):
        assert isinstance(model, DelayModel)
        f = model.casadi_step()
        np.testing.assert_allclose(np.array(f(z0, u[0])).ravel(), model.predict(z0, u[0]), rtol=1e-10, atol=1e-12)


def test_nmpc_accepts_a_sindyc_delay_model():
    data = _cart_positions(n=300)
    model = ic.identify("sindyc", data, delays=1)
    assert model.inner.discrete
    A, B = model.linearize(np.zeros(3), np.zeros(1))
    np.testing.assert_allclose(A[1:], [[1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    task = ic.Task(x_ref=[0.5, 0.5, 0.0], Q=np.diag([10.0, 0.0, 0.0]), R=[[0.01]], u_min=[-2.0], u_max=[2.0],
                   horizon=15)
    ctrl = ic.make_controller("nmpc", model, task)
    ctrl.reset()
    z = np.zeros(3)
    for _ in range(40):
        u = ctrl.act(z)
        assert np.all(np.isfinite(u)) and abs(u[0]) <= 2.0 + 1e-9
        z = model.predict(z, u)
    assert abs(model.output(z)[0] - 0.5) < 0.05


def test_delays_longer_than_the_data_and_misuse_are_refused():
    data = _cart_positions(n=30, seeds=(0,))
    with pytest.raises(DataError, match="expected trajectories of more than 40 transitions"):
        ic.identify("dmdc", data, delays=40)
    with pytest.raises(IncompatibleError, match="expected discrete=True"):
        ic.identify("sindyc", data, delays=2, discrete=False)
    with pytest.raises(IncompatibleError, match="identifies from the outputs itself"):
        ic.identify("n4sid", data, delays=2)
    with pytest.raises(IncompatibleError, match="is the plant's physics"):
        ic.identify("true", data, delays=2)
    with pytest.raises(IncompatibleError, match="received both"):
        ic.identify("sindyc", data, delays=2, reconstruct=True)
    with pytest.raises(DataError, match=r"pass delays=d or reconstruct=True"):
        ic.identify("edmdc", data)
