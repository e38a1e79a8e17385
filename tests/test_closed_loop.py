import numpy as np
import pytest

import idcontrol as ic
from idcontrol.closed_loop import ClosedLoopResult, Disturbance, compute_metrics, cost_ratio
from idcontrol.control.task import Task


class Gain:
    """A plain state feedback u = u_ref - K (x - x_ref), saturated: enough to test the runner."""

    name = "gain"

    def __init__(self, K, task, nan_after=None):
        self.K, self.task, self.nan_after, self.k = np.atleast_2d(K), task, nan_after, 0

    def reset(self):
        self.k = 0

    def act(self, x):
        self.k += 1
        if self.nan_after is not None and self.k > self.nan_after:
            return np.array([np.nan])
        u = self.task.u_ref - self.K @ (x - self.task.x_ref)
        return np.clip(u, self.task.u_min, self.task.u_max)


def cart_task(**kw):
    return Task(x_ref=[5.0, 0.0], Q=np.diag([1.0, 0.1]), R=[[0.01]], u_min=[-10], u_max=[10],
                x_min=[-30, -10], x_max=[5.5, 10], **kw)


def test_cost_is_the_task_cost_on_true_states_and_applied_inputs():
    task = cart_task()
    env = ic.make_env("cart")
    res = ic.run_closed_loop(env, Gain([3.0, 3.0], task), task, n_steps=120, seed=0,
                             measurement_noise=0.05)
    assert res.x.shape == (121, 2) and res.u.shape == (120, 1) and res.y.shape == (121, 2)
    expected = sum(task.stage_cost(res.x[k], res.u[k]) for k in range(120))
    assert res.cost == pytest.approx(expected, rel=1e-12)
    # the controller saw noisy states, the cost used the true ones
    assert not np.allclose(res.y[:-1], res.x[:-1])
    # a true-state replay with the recorded inputs reproduces res.x exactly
    x = res.x[0]
    for k in range(120):
        x = env.dynamics(x, res.u[k])
    np.testing.assert_allclose(x, res.x[-1], atol=1e-12)


def test_metrics_settling_overshoot_and_violations():
    task = cart_task()
    res = ic.run_closed_loop(ic.make_env("cart"), Gain([3.0, 3.0], task), task, n_steps=300, seed=0)
    m = res.metrics
    assert m.settling_time is not None and 0 < m.settling_time < 10
    assert np.abs(res.x[-1, 0] - 5.0) < 0.1
    assert m.overshoot >= 0 and not m.terminated and m.success
    # an aggressive gain overshoots past the bound at 5.5 -> violations are counted and sized
    aggressive = ic.run_closed_loop(ic.make_env("cart"), Gain([30.0, 1.0], task), task, n_steps=300, seed=0)
    am = aggressive.metrics
    assert am.overshoot > m.overshoot
    assert am.n_violations > 0 and am.max_violation > 0 and aggressive.constraint_violations == am.n_violations
    assert len(res.solve_times) == 300 and m.solve_time_p95 >= m.solve_time_median > 0


def test_pendulum_termination_and_cost_ratio():
    task = Task(x_ref=[0, 0, 0, 0], Q=np.eye(4), R=[[0.1]], u_min=[-10], u_max=[10])
    env = ic.make_env("pendulum")
    fall = ic.run_closed_loop(env, Gain([0.0, 0.0, 0.0, 0.0], task), task, n_steps=300, seed=0,
                              x0=[0, 0, 0.1, 0])
    assert fall.terminated and fall.metrics.terminated and fall.n_steps < 300 and not fall.metrics.success
    A, B = ic.identify("true", plant="pendulum").linearize(np.zeros(4), np.zeros(1))
    K = ic.signals.stabilizing_gain(A, B)
    up = ic.run_closed_loop(env, Gain(K, task), task, n_steps=300, seed=0, x0=[0, 0, 0.1, 0])
    assert not up.terminated
    assert cost_ratio(fall, up) == float("inf")
    assert up.with_oracle(up).metrics.cost_ratio == 1.0


def test_invalid_actions_are_replaced_and_counted():
    task = cart_task()
    res = ic.run_closed_loop(ic.make_env("cart"), Gain([3.0, 3.0], task, nan_after=10), task, n_steps=30)
    assert res.metrics.n_invalid_actions == 20 and np.all(np.isfinite(res.u)) and not res.metrics.success


def test_disturbance_and_mismatch_are_seeded_and_change_the_run():
    task = cart_task()
    env = ic.make_env("cart")
    ctrl = Gain([3.0, 3.0], task)
    base = ic.run_closed_loop(env, ctrl, task, n_steps=100, seed=1)
    push = ic.run_closed_loop(env, ctrl, task, n_steps=100, seed=1,
                              disturbance=Disturbance("impulse", magnitude=5.0, start=1.0))
    white = [ic.run_closed_loop(env, ctrl, task, n_steps=100, seed=1,
                                disturbance=Disturbance("white", magnitude=1.0, target="state", index=1))
             for _ in range(2)]
    np.testing.assert_array_equal(white[0].x, white[1].x)
    assert not np.allclose(push.x, base.x) and not np.allclose(white[0].x, base.x)
    heavy = ic.run_closed_loop(env, ctrl, task, n_steps=100, seed=1, plant_params={"mass": 3.0})
    assert not np.allclose(heavy.x, base.x)


def test_save_and_load_roundtrip(tmp_path):
    task = cart_task()
    res = ic.run_closed_loop(ic.make_env("cart"), Gain([3.0, 3.0], task), task, n_steps=50, seed=0,
                             labels={"model": "hand"})
    js, npz = res.save(tmp_path / "run")
    assert js.exists() and npz.exists()
    back = ClosedLoopResult.load(tmp_path / "run")
    np.testing.assert_array_equal(back.x, res.x)
    assert back.metrics == res.metrics and back.labels["model"] == "hand"


def test_bad_arguments():
    task = cart_task()
    env = ic.make_env("cart")
    with pytest.raises(TypeError, match="x_0"):
        ic.run_closed_loop(env, Gain([1, 1], task), task, n_steps=10, x_0=[0, 0])
    with pytest.raises(ic.DataError, match="n_steps"):
        ic.run_closed_loop(env, Gain([1, 1], task), task, n_steps=0)
    with pytest.raises(ic.DataError, match="n_x=4"):
        ic.run_closed_loop(ic.make_env("pendulum"), Gain([1, 1], task), task, n_steps=10)
    with pytest.raises(ic.DataError, match="kind"):
        Disturbance("ramp")


def test_compute_metrics_never_settles_when_it_leaves_the_band():
    task = cart_task()
    X = np.column_stack([np.r_[np.linspace(0, 5, 50), np.full(50, 6.0)], np.zeros(100)])
    m = compute_metrics(X, np.zeros((99, 1)), 0.1, task, np.zeros(99))
    assert m.settling_time is None and m.overshoot == pytest.approx(20.0)


def test_success_requires_the_state_bounds():
    task = cart_task()
    ok = ic.run_closed_loop(ic.make_env("cart"), Gain([3.0, 3.0], task), task, n_steps=300, seed=0)
    crash = ic.run_closed_loop(ic.make_env("cart"), Gain([30.0, 1.0], task), task, n_steps=300, seed=0)
    assert ok.metrics.success and ok.metrics.max_violation == 0
    assert crash.metrics.max_violation > 1e-3 and not crash.metrics.success and not crash.terminated
