import numpy as np
import pytest

import idcontrol as ic
from idcontrol.closed_loop import (
    ClosedLoopResult,
    Disturbance,
    ReferenceSchedule,
    compute_metrics,
    cost_ratio,
    stage_costs,
)
from idcontrol.control import Task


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


class Tracker(Gain):
    """A Gain that follows ``set_reference`` and takes new models (a gain) through ``update_model``."""

    def __init__(self, K, task, refuse=()):
        super().__init__(K, task)
        self.x_ref, self.refuse = np.asarray(task.x_ref, dtype=float), set(refuse)
        self.reference_calls, self.model_calls, self.model = [], [], "initial"

    def act(self, x):
        self.k += 1
        return np.clip(self.task.u_ref - self.K @ (x - self.x_ref), self.task.u_min, self.task.u_max)

    def set_reference(self, x_ref, u_ref=None):
        self.reference_calls.append((self.k, np.array(x_ref)))
        self.x_ref = np.array(x_ref, dtype=float)
        return True

    def update_model(self, model):
        self.model_calls.append((self.k, model))
        if model in self.refuse:
            return False
        self.model, self.K = model, np.atleast_2d(model.K)
        return True


class Learner:
    """A model update that records the transitions it is fed and offers a new gain at given steps."""

    def __init__(self, at_steps):
        self.at_steps, self.seen, self.model = dict(at_steps), [], None

    def update(self, x, u, x_next):
        self.seen.append((np.array(x), np.array(u), np.array(x_next)))
        k = len(self.seen) - 1
        if k in self.at_steps:
            self.model = self.at_steps[k]
            return True
        return False


class GainModel:
    def __init__(self, K):
        self.K, self.name = K, f"gain {K}"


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


def test_a_run_starts_from_the_tasks_start_unless_told_otherwise():
    """task.x0 when no x0 is given; an explicit x0 (or reset state) wins; no start: the plant's own reset."""
    pend = Task(x_ref=[0, 0, 0, 0], Q=np.eye(4), R=[[0.1]], u_min=[-10], u_max=[10])
    A, B = ic.identify("true", plant="pendulum").linearize(np.zeros(4), np.zeros(1))
    K = ic.signals.stabilizing_gain(A, B)
    env = ic.make_env("pendulum")
    started = pend.with_(x0=[0.2, 0.0, 0.05, 0.0])
    assert ic.run_closed_loop(env, Gain(K, started), started, n_steps=3, seed=0).x[0].tolist() == [0.2, 0, 0.05, 0]
    explicit = ic.run_closed_loop(env, Gain(K, started), started, n_steps=3, seed=0, x0=[0.0, 0.0, -0.1, 0.0])
    assert explicit.x[0].tolist() == [0.0, 0.0, -0.1, 0.0]
    by_reset = ic.run_closed_loop(env, Gain(K, started), started, n_steps=3, seed=0,
                                  reset_options={"state": [0.0, 0.1, 0.0, 0.0]})
    assert by_reset.x[0].tolist() == [0.0, 0.1, 0.0, 0.0]
    # without a start: the plant's seeded reset, as a plain reset gives it
    drawn = ic.run_closed_loop(env, Gain(K, pend), pend, n_steps=3, seed=5).x[0]
    np.testing.assert_array_equal(drawn, ic.make_env("pendulum").reset(seed=5)[1]["state"])
    assert np.any(drawn != 0)


def test_the_tracking_preset_starts_on_its_reference_and_a_ruler_costs_what_the_benchmark_says():
    """``run_closed_loop(env, ctrl, TASKS["cart_tracking"]())``, as the README runs it, is the benchmark's cell:
    the cart starts on the reference, and the true model with the cart mass x1.3 costs about 1.13 times the
    oracle (the benchmark's ruler row); from rest the same ruler would look far better than it is."""
    from idcontrol.experiment import Experiment, run_experiment
    task = ic.control.TASKS["cart_tracking"]()
    env = ic.make_env("cart")
    oracle = ic.run_closed_loop(env, ic.make_controller("mpc", ic.identify("true", plant="cart"), task), task,
                                n_steps=200)
    ruler = ic.identify("true", plant=ic.make_env("cart", mass=1.3))
    res = ic.run_closed_loop(env, ic.make_controller("mpc", ruler, task), task, n_steps=200, oracle=oracle)
    assert res.x[0].tolist() == [2.5, 0.0]
    np.testing.assert_allclose(res.x[0], task.reference.at(0.0), atol=1e-12)
    assert 1.10 < res.metrics.cost_ratio < 1.17
    cell = run_experiment(Experiment(plant="cart", task="cart_tracking", identifier="true",
                                     identifier_options={"param_scale": {"mass": 1.3}}, controller="mpc",
                                     n_steps=200), evaluate=False, catch=False)
    assert cell.cost_ratio == pytest.approx(res.metrics.cost_ratio, rel=1e-9)
    rest_oracle = ic.run_closed_loop(env, ic.make_controller("mpc", ic.identify("true", plant="cart"), task), task,
                                     n_steps=200, x0=[0.0, 0.0])
    from_rest = ic.run_closed_loop(env, ic.make_controller("mpc", ruler, task), task, n_steps=200, x0=[0.0, 0.0],
                                   oracle=rest_oracle)
    assert from_rest.metrics.cost_ratio < 1.05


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


# --- the hooks: a reference schedule, a model update, a per-step callback ------------------------------------

def test_reference_schedule_is_handed_over_when_it_changes_and_scores_each_step():
    task = cart_task()
    env = ic.make_env("cart")
    dt = env.unwrapped.dt
    ref = ReferenceSchedule.shuttle([5.0, 0.0], [2.0, 0.0], 5.0, 15.0)      # 5 m, 2 m from 5 s, 5 m from 10 s
    ctrl = Tracker([3.0, 3.0], task)
    res = ic.run_closed_loop(env, ctrl, task, n_steps=450, seed=0, reference=ref)
    # handed over before the first act and at each switch (5 s = step 150, 10 s = step 300), never in between
    assert [k for k, _ in ctrl.reference_calls] == [0, 150, 300]
    assert [r[0] for _, r in ctrl.reference_calls] == [5.0, 2.0, 5.0]
    assert res.references.shape == (451, 2)
    np.testing.assert_array_equal(res.references[:450], [ref.at(k * dt) for k in range(450)])
    # the cost is the stage cost about the reference in force at each step, not about task.x_ref
    expected = sum(task.with_(x_ref=res.references[k]).stage_cost(res.x[k], res.u[k]) for k in range(450))
    assert res.cost == pytest.approx(expected, rel=1e-12)
    assert res.cost < float(np.sum(task.stage_cost(res.x[:450], res.u)))
    assert res.metrics.rmse[0] == pytest.approx(np.sqrt(np.mean((res.x[:, 0] - res.references[:, 0]) ** 2)))
    # settling and overshoot: those of the last step (2 m -> 5 m at 10 s), the same as the first (0 -> 5 m)
    first = ic.run_closed_loop(env, Tracker([3.0, 3.0], task), task, n_steps=150, seed=0)
    assert first.references is None and 0 < first.metrics.settling_time < 5.0
    assert res.metrics.settling_time > 10.0
    assert res.metrics.overshoot == pytest.approx(first.metrics.overshoot, abs=1.0)
    # the schedule is what moved the cart down to 2 m and back
    assert np.min(first.x[60:, 0]) > 4.5 and abs(res.x[299, 0] - 2.0) < 0.1 and abs(res.x[-1, 0] - 5.0) < 0.1


def test_model_update_feeds_measured_transitions_and_hands_new_models_over():
    task = cart_task()
    env = ic.make_env("cart")
    slow, fast, refused = GainModel([1.0, 1.0]), GainModel([6.0, 4.0]), GainModel([0.0, 0.0])
    learner = Learner({10: slow, 30: refused, 50: fast})
    ctrl = Tracker([3.0, 3.0], task, refuse=[refused])
    res = ic.run_closed_loop(env, ctrl, task, n_steps=80, seed=2, measurement_noise=0.01, model_update=learner)
    # one transition per step: what the controller saw, what was applied, the next measurement
    assert len(learner.seen) == 80
    for k, (y, u, y_next) in enumerate(learner.seen):
        np.testing.assert_array_equal(y, res.y[k])
        np.testing.assert_array_equal(u, res.u[k])
        np.testing.assert_array_equal(y_next, res.y[k + 1])
    # the controller is offered a model only when the learner's changed, after that step's act
    assert [(k, m) for k, m in ctrl.model_calls] == [(11, slow), (31, refused), (51, fast)]
    assert np.flatnonzero(res.updated).tolist() == [10, 50]          # the refused one is not an update
    assert res.update_times.shape == (80,) and np.all(res.update_times >= 0)
    assert res.labels["model"] == fast.name
    # the new gain is what acted from step 51 on
    k = 60
    np.testing.assert_allclose(res.u[k], np.clip(-np.atleast_2d(fast.K) @ (res.y[k] - task.x_ref), -10, 10))
    plain = ic.run_closed_loop(env, Tracker([3.0, 3.0], task), task, n_steps=80, seed=2, measurement_noise=0.01)
    assert plain.update_times is None and plain.updated is None
    np.testing.assert_array_equal(plain.x[:12], res.x[:12])          # same seed, same run until the update
    assert not np.allclose(plain.x[12:], res.x[12:])


def test_on_step_sees_every_step_after_the_update():
    task = cart_task()
    ctrl = Tracker([3.0, 3.0], task)
    seen = []
    learner = Learner({4: GainModel([2.0, 2.0])})
    res = ic.run_closed_loop(ic.make_env("cart"), ctrl, task, n_steps=8, seed=0, model_update=learner,
                             on_step=lambda k, c: seen.append((k, c.k, c.model)))
    assert [k for k, _, _ in seen] == list(range(9)) and res.n_steps == 8
    assert [acts for _, acts, _ in seen] == list(range(9))           # called after each act, reset first
    assert seen[4][2] == "initial" and seen[5][2] is learner.model   # step 4's update is seen at k = 5


def test_hooks_check_the_controller_and_their_own_shape():
    task = cart_task()
    env = ic.make_env("cart")
    with pytest.raises(ic.DataError, match="update_model"):
        ic.run_closed_loop(env, Gain([1, 1], task), task, n_steps=5, model_update=Learner({}))
    with pytest.raises(ic.DataError, match=r"update\(x, u, x_next\)"):
        ic.run_closed_loop(env, Tracker([1, 1], task), task, n_steps=5, model_update=object())
    with pytest.raises(ic.DataError, match="set_reference"):
        ic.run_closed_loop(env, Gain([1, 1], task), task, n_steps=5,
                           reference=ReferenceSchedule((0.0,), ((1.0, 0.0),)))
    with pytest.raises(ic.ShapeError, match=r"\(2,\)"):
        ic.run_closed_loop(env, Tracker([1, 1], task), task, n_steps=5,
                           reference=ReferenceSchedule((0.0,), ((1.0, 0.0, 0.0),)))
    with pytest.raises(ic.DataError, match="at\\(t\\)"):
        ic.run_closed_loop(env, Tracker([1, 1], task), task, n_steps=5, reference=[1.0, 0.0])
    with pytest.raises(ic.DataError, match="on_step"):
        ic.run_closed_loop(env, Gain([1, 1], task), task, n_steps=5, on_step="print")
    with pytest.raises(TypeError):
        ic.run_closed_loop(env, Tracker([1, 1], task), task, 5, 0, Learner({}))   # the hooks are keyword-only


def test_hook_results_roundtrip(tmp_path):
    task = cart_task()
    res = ic.run_closed_loop(ic.make_env("cart"), Tracker([3.0, 3.0], task), task, n_steps=40, seed=0,
                             reference=ReferenceSchedule.shuttle([5.0, 0.0], [2.0, 0.0], 0.5, 2.0),
                             model_update=Learner({5: GainModel([2.0, 2.0])}))
    res.save(tmp_path / "run")
    back = ClosedLoopResult.load(tmp_path / "run")
    for name in ("references", "update_times", "updated"):
        np.testing.assert_array_equal(getattr(back, name), getattr(res, name))
    assert back.updated.dtype == bool and back.metrics == res.metrics


def test_compute_metrics_with_a_schedule_settles_on_the_last_step():
    task = cart_task()
    dt = 0.1
    # at 5 m by step 40; the reference drops to 2 m at step 50, reached (undershooting to 1.7 m) by step 70
    x = np.r_[np.linspace(0, 5, 41), np.full(9, 5.0), np.linspace(5, 1.7, 16), np.linspace(1.7, 2.0, 5),
              np.full(30, 2.0)]
    X = np.column_stack([x, np.zeros_like(x)])
    refs = np.column_stack([np.where(np.arange(len(x)) < 50, 5.0, 2.0), np.zeros_like(x)])
    m = compute_metrics(X, np.zeros((len(x) - 1, 1)), dt, task, np.zeros(len(x) - 1), x_ref=refs)
    inside = np.abs(x - 2.0) <= 0.02 * 3.0
    last_out = np.flatnonzero(~inside[50:])[-1] + 50
    assert m.settling_time == pytest.approx((last_out + 1) * dt) and m.settling_time > 5.0
    assert m.overshoot == pytest.approx(100 * 0.3 / 3.0)
    costs = stage_costs(task, X[:-1], np.zeros((len(x) - 1, 1)), refs[:-1])
    assert m.cost == pytest.approx(costs.sum()) and costs[60] == pytest.approx((x[60] - 2.0) ** 2)
    # the same states about the constant task reference: the cost of being at 2 m instead of 5 m
    const = compute_metrics(X, np.zeros((len(x) - 1, 1)), dt, task, np.zeros(len(x) - 1))
    assert const.cost > m.cost and const.settling_time is None
    with pytest.raises(ic.ShapeError, match="x_ref"):
        compute_metrics(X, np.zeros((len(x) - 1, 1)), dt, task, np.zeros(len(x) - 1), x_ref=refs[:-1])


def test_plot_closed_loop_draws_the_reference_in_force():
    pytest.importorskip("matplotlib")
    from idcontrol.plotting import plot_closed_loop
    task = cart_task()
    env = ic.make_env("cart")
    ref = ReferenceSchedule.shuttle([5.0, 0.0], [2.0, 0.0], 1.0, 3.0)
    tracked = ic.run_closed_loop(env, Tracker([3.0, 3.0], task), task, n_steps=90, seed=0, reference=ref)
    plain = ic.run_closed_loop(env, Gain([3.0, 3.0], task), task, n_steps=90, seed=0)

    def drawn_reference(fig):
        line, = [ln for ln in fig.axes[0].get_lines() if ln.get_label() == "reference"]
        return np.asarray(line.get_ydata(), dtype=float)

    np.testing.assert_array_equal(drawn_reference(plot_closed_loop({"tracker": tracked, "gain": plain})),
                                  tracked.references[:, 0])
    assert set(drawn_reference(plot_closed_loop(plain))) == {5.0}
