"""SINDYc on states rebuilt from the pendulum's positions, and an EKF that measures only those positions."""

import numpy as np
import pytest

import idcontrol as ic
from idcontrol.errors import DataError

_ENV = ic.make_env("pendulum")
_FULL = [ic.collect(_ENV, ic.signals.closed_loop_excitation(_ENV), n_steps=500, seed=s) for s in range(3)]
_POSITIONS = [tr.observe(("x", "theta")) for tr in _FULL]


@pytest.fixture(scope="module")
def model():
    return ic.identify("sindyc", _POSITIONS[:2], reconstruct=True)


def _windows_error(model, tr, horizon=50):
    """Median over windows of ||y_hat - y|| / ||y - mean y|| of free runs started from the true state."""
    errs = []
    for k0 in range(0, tr.n_steps - horizon, 25):
        y_hat = model.output(model.simulate(tr.x[k0], tr.u[k0:k0 + horizon]))
        y = tr.x[k0:k0 + horizon + 1][:, [0, 2]]
        errs.append(np.linalg.norm(y_hat - y) / np.linalg.norm(y - y.mean(axis=0)))
    return float(np.median(errs))


def test_rebuilt_states_are_the_plants_and_predict_the_held_out_positions(model):
    assert model.state_names == ("x", "x_dot", "theta", "theta_dot")
    assert model.output_names == ("x", "theta")
    np.testing.assert_array_equal(model.output_matrix, np.eye(4)[[0, 2]])
    err = _windows_error(model, _FULL[2])
    reference = ic.identify("sindyc", _FULL[:2]).set_output_map(np.eye(4)[[0, 2]], ("x", "theta"))
    print(f"median relative error of 1 s free runs: reconstructed {err:.4f}, "
          f"full state {_windows_error(reference, _FULL[2]):.4f}")
    assert err < 0.02
    central = ic.identify("sindyc", _POSITIONS[:2], reconstruct={"rates": "central"})
    assert _windows_error(central, _FULL[2]) > 10 * err     # rates off at every input switch


def test_an_ekf_on_the_position_selector_tracks_the_true_velocities(model):
    est = ic.make_estimator("ekf", model, Q_w=1e-8, R_v=1e-6)
    assert est.n_y == 2 and np.array_equal(est.C, model.output_matrix)
    val = _FULL[2]
    est.reset(np.array([val.x[0, 0], 0.0, val.x[0, 2], 0.0]))     # the velocities are not known at the start
    x_hat = np.array([est.update(val.x[k, [0, 2]], None if k == 0 else val.u[k - 1])
                      for k in range(val.n_steps + 1)])
    rmse = np.sqrt(np.mean((x_hat[50:] - val.x[50:]) ** 2, axis=0))
    spread = val.x[50:].std(axis=0)
    print(f"velocity RMSE {rmse[[1, 3]]} against spreads {spread[[1, 3]]}")
    assert np.all(rmse[[1, 3]] < 0.05 * spread[[1, 3]])


def test_naming_options_and_bad_options():
    tr = ic.Trajectory(y=np.cumsum(np.sin(0.1 * np.arange(41)))[:, None], u=np.sin(0.3 * np.arange(40)), dt=0.1,
                       output_names=("angle",))
    from idcontrol.models.reconstruct import reconstruct_states
    rebuilt = reconstruct_states(tr)[0]
    assert rebuilt.state_names == ("angle", "angle_dot") and rebuilt.n_steps == 39
    np.testing.assert_allclose(rebuilt.x[:, 1], np.diff(tr.y[:, 0]) / 0.1)
    named = ic.identify("dmdc", tr, reconstruct={"velocities": {"angle": "rate"}})
    assert named.state_names == ("angle", "rate") and named.output_names == ("angle",)
    with pytest.raises(DataError, match="window: expected an odd number"):
        ic.identify("sindyc", tr, reconstruct={"window": 4})
    with pytest.raises(TypeError, match="bogus"):
        ic.identify("sindyc", tr, reconstruct={"bogus": 1})
