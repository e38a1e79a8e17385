"""Measured outputs: plants made with observe=, the Observe wrapper, output-only trajectories and logs."""

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest
from gymnasium.utils.env_checker import check_env

import idcontrol as ic
from idcontrol.errors import DataError, ShapeError, UnknownNameError


def _rollout(env, seed, n=30):
    obs, info = env.reset(seed=seed)
    ys, states = [obs], [info["state"]]
    for k in range(n):
        obs, _, term, trunc, info = env.step(np.array([np.sin(0.3 * k)], dtype=env.action_space.dtype))
        ys.append(obs)
        states.append(info["state"])
        if term or trunc:
            break
    return np.array(ys), np.array(states)


def test_observed_plant_passes_check_env_and_measures_the_named_states():
    env = ic.make_env("pendulum", observe=("x", "theta"))
    check_env(env, skip_render_check=True)
    assert env.observation_space.shape == (2,) and env.state_space.shape == (4,)
    assert env.output_names == ("x", "theta") and not env.measures_state
    y, x = _rollout(env, seed=3)
    np.testing.assert_array_equal(y, x[:, [0, 2]])       # noise-free: the outputs are those states exactly
    np.testing.assert_array_equal(env.output_matrix @ x.T, y.T)


def test_measurement_noise_acts_on_each_output_with_its_own_scale():
    env = ic.make_env("cart", observe=("position",), measurement_noise=[0.05])
    y, x = _rollout(env, seed=0, n=400)
    noise = y[:, 0] - x[:, 0]
    assert 0.045 < noise.std() < 0.055
    env = ic.make_env("pendulum_swingup", observe=("theta", "x"), measurement_noise=[0.001, 0.1])
    y, x = _rollout(env, seed=1, n=400)
    std = (y - x[:, [2, 0]]).std(axis=0)
    assert len(y) > 100 and 0.00085 < std[0] < 0.00115 and 0.085 < std[1] < 0.115
    with pytest.raises(DataError, match=r"one per output: theta, x"):
        ic.make_env("pendulum", observe=("theta", "x"), measurement_noise=[0.1, 0.1, 0.1, 0.1])


@pytest.mark.filterwarnings("ignore:.*is different from the unwrapped version")
def test_observe_wrapper_passes_check_env_and_is_deterministic_under_a_seed():
    env = ic.envs.Observe(gym.make("Pendulum-v1"), outputs=[0, 2], measurement_noise=0.01)
    check_env(env, skip_render_check=True)
    assert env.observation_space.shape == (2,) and env.observation_space.dtype == np.float32
    np.testing.assert_array_equal(env.observation_space.high, [1.0, 8.0])
    a, sa = _rollout(env, seed=5)
    b, sb = _rollout(env, seed=5)
    c, _ = _rollout(env, seed=6)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(sa, sb)
    assert not np.array_equal(a, c)
    # the full observation of a foreign env is its state: the verdict finds it in info["state"]
    assert sa.shape[1] == 3 and np.max(np.abs(a - sa[:, [0, 2]])) < 0.1


def test_observe_wrapper_takes_names_and_a_measurement_matrix_with_its_interval_bounds():
    named = ic.envs.Observe(ic.make_env("pendulum"), outputs=["theta"])
    assert named.output_names == ("theta",)
    y, x = _rollout(named, seed=2)
    np.testing.assert_array_equal(y[:, 0], x[:, 2])
    C = np.array([[1.0, -2.0], [0.0, 0.5]])
    box = gym.wrappers.TransformObservation(
        ic.make_env("cart"), lambda o: o,
        gym.spaces.Box(np.array([-1.0, -3.0]), np.array([2.0, 4.0]), dtype=np.float64))
    env = ic.envs.Observe(box, outputs=C, names=("p", "v"))
    # y0 = p - 2 v over p in [-1, 2], v in [-3, 4]: [-1 - 8, 2 + 6]; y1 = v / 2: [-1.5, 2]
    np.testing.assert_allclose(env.observation_space.low, [-9.0, -1.5])
    np.testing.assert_allclose(env.observation_space.high, [8.0, 2.0])
    y, x = _rollout(env, seed=0)
    np.testing.assert_allclose(y, x @ C.T)
    with pytest.raises(ShapeError, match=r"expected a matrix C of shape \(n_y, 2\)"):
        ic.envs.Observe(ic.make_env("cart"), outputs=np.ones((1, 3)))


def test_collect_on_an_observed_plant_never_records_the_true_state():
    seen = []

    def policy(y, k):
        seen.append(np.array(y))
        return np.array([3.0 * np.sign(np.sin(0.2 * k))])

    env = ic.make_env("pendulum_swingup", observe=("x", "theta"))
    tr = ic.collect(env, policy, n_steps=60, seed=4)
    assert tr.x is None and not tr.has_state and tr.state_names is None
    assert tr.output_names == ("x", "theta") and tr.y.shape == (61, 2)
    assert all(s.shape == (2,) for s in seen)              # the policy saw the outputs, never the state
    full = ic.collect(ic.make_env("pendulum_swingup"), policy, n_steps=60, seed=4)
    np.testing.assert_array_equal(tr.y, full.x[:, [0, 2]])
    assert tr.metadata["outputs"] == ["x", "theta"] and tr.metadata["state_names"] == list(full.state_names)
    flat = np.concatenate([tr.y.ravel(), tr.u.ravel()])
    for velocity in (full.x[1:, 1], full.x[1:, 3]):       # no recorded number is a velocity
        assert not np.isin(velocity[velocity != 0], flat).any()
    with pytest.raises(DataError, match="pass outputs=True"):
        tr.transitions()


def test_full_state_trajectory_has_y_as_x():
    tr = ic.collect(ic.make_env("cart"), ic.signals.PRBS(amplitude=2.0), n_steps=20, seed=0)
    assert tr.y is tr.x and tr.output_names == tr.state_names and tr.n_y == tr.n_x == 2
    seg = tr.segment(2, 9)
    assert seg.y is seg.x and seg.output_names == tr.state_names
    X, U, Y = tr.transitions()
    Xo, Uo, Yo = tr.transitions(outputs=True)
    np.testing.assert_array_equal(X, Xo)


def test_output_only_trajectory_segments_saves_and_checks_its_data_set(tmp_path):
    env = ic.make_env("cart", observe=("position",), measurement_noise=0.01)
    tr = ic.collect(env, ic.signals.PRBS(amplitude=2.0), n_steps=40, seed=1)
    seg = tr.segment(5, 25)
    np.testing.assert_array_equal(seg.y, tr.y[5:26])
    back = ic.Trajectory.load(tr.save(tmp_path / "outputs"))
    assert back.x is None and back.output_names == ("position",) and back.metadata == tr.metadata
    np.testing.assert_array_equal(back.y, tr.y)
    Y, U, Yn = ic.data.stack_transitions([tr, seg], outputs=True)
    assert Y.shape == (60, 1)
    full = ic.collect(ic.make_env("cart"), ic.signals.PRBS(amplitude=2.0), n_steps=40, seed=1)
    with pytest.raises(DataError, match=r"data\[1\]: expected outputs only"):
        ic.data.as_trajectories([tr, full])
    with pytest.raises(ShapeError, match="n_y=1"):
        ic.data.as_trajectories([tr, ic.Trajectory(y=np.zeros((5, 2)), u=np.ones((4, 1)), dt=tr.dt)])
    info = ic.informativity(tr)
    assert info.informative and info.state_psd[1].shape[1] == 1
    with pytest.raises(DataError, match="Trajectory.y: expected finite values, received nan"):
        ic.Trajectory(y=np.array([[0.0], [np.nan], [1.0]]), u=np.zeros((2, 1)), dt=0.1)


def test_observe_of_a_trajectory_is_what_the_sensors_would_have_recorded():
    full = ic.collect(ic.make_env("pendulum"), ic.signals.closed_loop_excitation(ic.make_env("pendulum")),
                      n_steps=40, seed=2)
    obs = full.observe(("x", "theta"))
    assert obs.x is None and obs.metadata["outputs"] == ["x", "theta"]
    np.testing.assert_array_equal(obs.y, full.x[:, [0, 2]])
    with pytest.raises(UnknownNameError, match="expected one of: x, x_dot, theta, theta_dot"):
        full.observe(("x", "phi"))


def test_dataframe_round_trip_of_output_only_and_full_state_data():
    env = ic.make_env("cart", observe=("position",), max_position=0.3, goal_position=0.0)
    tr = ic.collect(env, ic.signals.PRBS(amplitude=10.0), n_steps=60, seed=0)
    assert tr.clipped.any()                                 # the walls act: the flags travel too
    df = tr.to_dataframe()
    assert list(df.columns) == ["t", "position", "force", "clipped"] and np.isnan(df["force"].iloc[-1])
    back = ic.Trajectory.from_dataframe(df, inputs=["force"], outputs=["position"], clipped="clipped")
    assert back.x is None and back.dt == tr.dt and back.metadata == tr.metadata
    for name in ("y", "u", "clipped"):
        np.testing.assert_array_equal(getattr(back, name), getattr(tr, name))
    full = ic.collect(ic.make_env("pendulum"), ic.signals.closed_loop_excitation(ic.make_env("pendulum")),
                      n_steps=30, seed=0)
    back = ic.Trajectory.from_dataframe(full.to_dataframe(), inputs=["force"], states=list(full.state_names))
    np.testing.assert_array_equal(back.x, full.x)
    assert back.y is back.x and back.state_names == full.state_names


def test_from_dataframe_reads_a_users_log_and_names_what_is_wrong():
    t = 0.05 * np.arange(11)
    log = pd.DataFrame({"time": t, "angle": np.sin(t), "motor": np.cos(t)})
    tr = ic.Trajectory.from_dataframe(log, inputs=["motor"], outputs=["angle"], time="time")
    assert tr.n_steps == 10 and abs(tr.dt - 0.05) < 1e-12 and tr.output_names == ("angle",)
    np.testing.assert_array_equal(tr.u[:, 0], np.cos(t[:-1]))
    jitter = log.assign(time=t + np.r_[0, 0, 0, 0.004, 0, 0, 0, 0, 0, 0, 0])
    with pytest.raises(DataError, match=r"column 'time': expected uniform sampling \(every step within 1 % of "
                                        r"dt = 0.05 s\), received a step of 0.054 s between rows 2 and 3"):
        ic.Trajectory.from_dataframe(jitter, inputs=["motor"], outputs=["angle"], time="time")
    ok = ic.Trajectory.from_dataframe(jitter, inputs=["motor"], outputs=["angle"], time="time", time_tolerance=0.1)
    assert ok.n_steps == 10
    with pytest.raises(DataError, match=r"expected increasing time, received t = 0.1 at row 3"):
        ic.Trajectory.from_dataframe(log.assign(time=np.r_[t[:3], t[2:-1]]), inputs=["motor"], outputs=["angle"],
                                     time="time")
    with pytest.raises(DataError, match=r"missing \['speed'\]"):
        ic.Trajectory.from_dataframe(log, inputs=["motor"], outputs=["angle", "speed"], time="time")
    with pytest.raises(DataError, match=r"column 'angle': expected finite values, received nan at row 4"):
        ic.Trajectory.from_dataframe(log.assign(angle=np.where(np.arange(11) == 4, np.nan, 1.0)),
                                     inputs=["motor"], outputs=["angle"], time="time")
