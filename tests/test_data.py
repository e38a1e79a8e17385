import numpy as np
import pytest

import idcontrol as ic
from idcontrol.data import (
    NotInformativeError,
    as_trajectories,
    persistent_excitation_order,
    require_informative,
    stack_transitions,
)


def _traj(n=20, n_x=2, n_u=1, **kw):
    rng = np.random.default_rng(0)
    return ic.Trajectory(x=rng.normal(size=(n + 1, n_x)), u=rng.normal(size=(n, n_u)), dt=0.1, **kw)


def test_trajectory_shapes_and_time():
    tr = _traj()
    assert (tr.n_steps, tr.n_x, tr.n_u) == (20, 2, 1)
    np.testing.assert_allclose(tr.t, np.arange(21) * 0.1)
    assert tr.state_names == ("x0", "x1") and tr.clipped.shape == (20,)
    with pytest.raises(ValueError):
        tr.x[0, 0] = 1.0  # arrays are read-only


@pytest.mark.parametrize("kwargs, match", [
    (dict(x=np.zeros((5, 2)), u=np.zeros((5, 1)), dt=0.1), "len\\(x\\) == len\\(u\\) \\+ 1"),
    (dict(x=np.zeros((6, 2)), u=np.zeros((5, 1)), dt=0.0), "dt"),
    (dict(x=np.zeros((6, 2)), u=np.zeros((5, 1)), dt=None), "dt"),
    (dict(x=np.zeros((6, 2)), u=np.zeros((5, 1)), dt=-1.0), "dt"),
    (dict(x=np.full((6, 2), np.nan), u=np.zeros((5, 1)), dt=0.1), "Trajectory.x: expected finite"),
    (dict(x=np.zeros((6, 2)), u=np.array([[0.0], [np.inf], [0], [0], [0]]), dt=0.1), "Trajectory.u: expected finite"),
    (dict(x=np.zeros((6, 2, 1)), u=np.zeros((5, 1)), dt=0.1), "Trajectory.x"),
    (dict(x=np.zeros((6, 2)), u=np.zeros((5, 1)), dt=0.1, state_names=("a",)), "state_names"),
    (dict(x=np.zeros((6, 2)), u=np.zeros((5, 1)), dt=0.1, clipped=np.zeros(4)), "clipped"),
    (dict(x=np.zeros((1, 2)), u=np.zeros((0, 1)), dt=0.1), "at least 1 transition"),
])
def test_trajectory_rejects_bad_input(kwargs, match):
    with pytest.raises(ic.DataError, match=match):
        ic.Trajectory(**kwargs)


def test_save_load_roundtrip(tmp_path):
    env = ic.make_env("cart")
    tr = ic.collect(env, ic.signals.PRBS(amplitude=10.0), n_steps=50, seed=1)
    path = tr.save(tmp_path / "cart")
    back = ic.Trajectory.load(path)
    np.testing.assert_array_equal(back.x, tr.x)
    np.testing.assert_array_equal(back.u, tr.u)
    np.testing.assert_array_equal(back.clipped, tr.clipped)
    assert back.dt == tr.dt and back.metadata == tr.metadata and back.state_names == tr.state_names


def test_collect_records_metadata_and_is_deterministic():
    env = ic.make_env("cart")
    a = ic.collect(env, ic.signals.PRBS(amplitude=10.0), n_steps=100, seed=5)
    b = ic.collect(env, ic.signals.PRBS(amplitude=10.0), n_steps=100, seed=5)
    np.testing.assert_array_equal(a.x, b.x)
    assert a.metadata["plant"] == "cart" and a.metadata["params"]["max_position"] == 30.0
    assert a.metadata["stop_reason"] == "n_steps" and a.metadata["seed"] == 5
    assert set(np.unique(a.u)) <= {-10.0, 10.0}


def test_collect_masks_clipped_transitions():
    env = ic.make_env("cart", max_position=1.0, goal_position=0.5)
    tr = ic.collect(env, ic.signals.Step(amplitude=10.0), n_steps=30, seed=0)
    assert tr.clipped.any() and not tr.clipped.all()
    X, U, Y = tr.transitions()
    assert len(X) == (~tr.clipped).sum()
    assert len(tr.transitions(keep_clipped=True)[0]) == tr.n_steps


def test_collect_saturates_signal_to_action_bounds():
    tr = ic.collect(ic.make_env("cart"), ic.signals.PRBS(amplitude=50.0), n_steps=20, seed=0)
    assert np.abs(tr.u).max() == 10.0


def test_open_loop_fails_on_pendulum_closed_loop_excitation_records_full_length():
    env = ic.make_env("pendulum", max_steps=1000)
    open_loop = ic.collect(env, ic.signals.PRBS(amplitude=10.0), n_steps=1000, seed=0)
    assert open_loop.metadata["terminated"] and open_loop.n_steps < 100
    closed = ic.collect(env, ic.signals.closed_loop_excitation(env), n_steps=1000, seed=0)
    assert not closed.metadata["terminated"] and closed.n_steps == 1000
    assert ic.informativity(closed).informative
    # the dither really excites: the input is not a deterministic function of the state alone
    assert np.std(closed.u) > 1.0


def test_collect_accepts_callables_and_controllers():
    env = ic.make_env("cart")
    tr = ic.collect(env, lambda x, k: np.array([1.0 if k < 5 else -1.0]), n_steps=10, seed=0)
    assert tr.u[0, 0] == 1.0 and tr.u[-1, 0] == -1.0

    class Ctrl:
        resets = 0

        def reset(self):
            Ctrl.resets += 1

        def act(self, x):
            return -x[:1]

    ic.collect(env, Ctrl(), n_steps=3, seed=0, x0=[1.0, 0.0])
    assert Ctrl.resets == 1


def test_collect_rejects_bad_input():
    env = ic.make_env("cart")
    with pytest.raises(ic.DataError, match="n_steps"):
        ic.collect(env, ic.signals.PRBS(), n_steps=0)
    with pytest.raises(TypeError, match="n_step"):
        ic.collect(env, ic.signals.PRBS(), n_step=10)
    with pytest.raises(ic.DataError, match="signal_or_policy"):
        ic.collect(env, 3.0, n_steps=10)
    with pytest.raises(ic.DataError, match="non-finite"):
        ic.collect(env, lambda x, k: np.array([np.nan]), n_steps=10)


def test_dataset_of_several_episodes():
    env = ic.make_env("pendulum")
    trajs = [ic.collect(env, ic.signals.PRBS(amplitude=5.0), n_steps=200, seed=s) for s in range(3)]
    X, U, Y = stack_transitions(trajs)
    assert len(X) == sum(t.n_steps for t in trajs)
    train, val = ic.train_val_split(trajs)
    assert len(train) == 2 and len(val) == 1
    with pytest.raises(ic.ShapeError, match="data\\[1\\]"):
        as_trajectories([trajs[0], _traj()])
    with pytest.raises(ic.DataError, match="non-empty"):
        as_trajectories([])


def test_informativity_flags_constant_input_and_pe_order():
    env = ic.make_env("cart")
    const = ic.collect(env, ic.signals.Step(amplitude=5.0), n_steps=100, seed=0)
    info = ic.informativity(const)
    assert not info.informative and "never changes" in info.message and info.pe_order <= 1
    with pytest.raises(NotInformativeError, match="never changes"):
        require_informative(const, "identify('dmdc')")
    prbs = ic.collect(env, ic.signals.PRBS(amplitude=10.0), n_steps=300, seed=0)
    assert ic.informativity(prbs).informative
    # a sum of k sinusoids is persistently exciting of order 2k exactly
    t = np.arange(400) * 0.05
    u = np.sin(2 * np.pi * 0.5 * t) + np.sin(2 * np.pi * 1.3 * t)
    assert persistent_excitation_order(u) == 4
    f, p = ic.informativity(prbs).input_psd
    assert f.shape[0] == p.shape[0] and np.all(p >= 0)
