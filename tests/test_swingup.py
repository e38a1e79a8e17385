"""The cart-pole swing-up: plant, success rule, circle-covering data, SINDYc library, NMPC swing-up."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import idcontrol as ic
from idcontrol.closed_loop import compute_metrics
from idcontrol.envs.pendulum import _accelerations
from idcontrol.envs.swingup import RuledTask, SwingUpEnv, UprightRule, wrap_angle
from idcontrol.errors import DataError
from idcontrol.models.composed import ComposedModel, compose
from idcontrol.signals import EnergyPumping, NeedsStateError

DT = 0.02


def true_field(x, u, p):
    """The cart-pole's continuous vector field (the Euler plant's x_{k+1} = x_k + dt f)."""
    xa, ta = _accelerations(x[:, 1], x[:, 2], x[:, 3], u[:, 0], p, np.sin, np.cos)
    return np.column_stack([x[:, 1], xa, x[:, 3], ta])


def pumped(env, n_steps, seed):
    return ic.collect(env, EnergyPumping.for_plant(env), n_steps=n_steps, seed=seed)


# --- the plant -----------------------------------------------------------------------------------

def test_check_env_and_gymnasium_id():
    check_env(ic.make_env("pendulum_swingup"), skip_render_check=True)
    env = gym.make("idcontrol/CartPoleSwingUp-v0", masspole=0.3)
    assert type(env.unwrapped) is SwingUpEnv and env.unwrapped.params.masspole == 0.3
    assert ic.envs.default_task("pendulum_swingup") == "pendulum_swingup"
    assert ic.control.TASKS["pendulum_swingup"]().x0.tolist() == [0.0, 0.0, math.pi, 0.0]


def test_reset_hangs_down_with_a_seeded_perturbation():
    env = ic.make_env("pendulum_swingup")
    x0, info = env.reset(seed=3)
    assert np.all(np.abs(x0 - [0.0, 0.0, math.pi, 0.0]) <= env.params.reset_noise)
    assert not np.allclose(x0, [0.0, 0.0, math.pi, 0.0])        # perturbed...
    assert np.array_equal(env.reset(seed=3)[0], x0)              # ...by the seed
    assert not np.array_equal(env.reset(seed=4)[0], x0)


def test_angle_is_continuous_and_only_the_track_terminates():
    env = ic.make_env("pendulum_swingup")
    env.reset(options={"state": [0.0, 0.0, 3.0, 12.0]})           # spinning fast: several turns
    x = env.state
    for _ in range(200):
        x, _, terminated, truncated, _ = env.step([-5.0 * x[0] - 5.0 * x[1]])   # cart held near 0
        assert not terminated and not truncated
    assert x[2] > 4 * math.pi                                     # not wrapped
    env.reset(options={"state": [2.95, 3.0, 0.0, 0.0]})
    terminated = [env.step([0.0])[2] for _ in range(3)]
    assert terminated[-1] and abs(env.state[0]) > env.params.x_threshold


def test_same_seed_same_rollout_and_the_oracle_is_the_step():
    env = ic.make_env("pendulum_swingup")
    a, b = pumped(env, 200, seed=1), pumped(env, 200, seed=1)
    np.testing.assert_array_equal(a.x, b.x)
    truth = ic.identify("true", plant="pendulum_swingup")
    assert truth.dt == DT
    pred = truth.predict(a.x[:-1], a.u)
    np.testing.assert_allclose(pred, a.x[1:], rtol=0, atol=1e-14)  # inside the force bound: the same function
    f = truth.casadi_step()
    got = np.array([np.asarray(f(a.x[k], a.u[k])).ravel() for k in range(0, 200, 20)])
    np.testing.assert_allclose(got, a.x[1:][::20], rtol=0, atol=1e-12)


# --- the task's success rule -------------------------------------------------------------------

def _swing(n=350, up_at=150, fall_at=None, rate=0.0):
    """Synthetic run: the angle rises from pi to 2 pi by step up_at (then stays), optionally falls back."""
    k = np.arange(n)
    theta = math.pi + math.pi * np.minimum(k / up_at, 1.0)
    if fall_at is not None:
        theta[fall_at:] = 2 * math.pi - 0.5
    x = np.zeros((n, 4))
    x[:, 2], x[:, 3] = theta, rate
    return x


def test_upright_rule_on_synthetic_runs():
    rule = UprightRule(deadline=5.0)
    # upright (wrapped angle within 0.1 rad) from the first k with 2 pi - theta <= 0.1
    first = int(np.ceil(150 * (1 - 0.1 / math.pi)))
    assert rule.time_to_upright(_swing(), DT) == pytest.approx(first * DT)
    assert rule.passed(_swing(), DT)
    assert rule.time_to_upright(_swing(fall_at=300), DT) is None        # fell again: failure
    assert not rule.passed(_swing(fall_at=300), DT)
    assert not rule.passed(_swing(rate=1.0), DT)                          # too fast to count as upright
    late = _swing(n=400, up_at=300)                                        # up at 5.8 s, after the deadline
    assert rule.time_to_upright(late, DT) > 5.0 and not rule.passed(late, DT)
    with pytest.raises(DataError, match="angle_tol"):
        UprightRule(angle_tol=0.0)


def test_metrics_report_time_to_upright_and_success_follows_the_rule():
    task = ic.control.TASKS["pendulum_swingup"]()
    assert isinstance(task, RuledTask) and isinstance(task, ic.Task)
    assert task.with_(horizon=60).success_rule == task.success_rule    # kept by with_
    u = np.zeros((349, 1))
    good = compute_metrics(_swing(), u, DT, task, np.zeros(349))
    assert good.success and good.time_to_upright == pytest.approx(146 * DT)
    fell = compute_metrics(_swing(fall_at=300), u, DT, task, np.zeros(349))
    assert not fell.success and fell.time_to_upright is None
    plain = compute_metrics(_swing(fall_at=300), u, DT, ic.Task(x_ref=task.x_ref, Q=task.Q, R=task.R), np.zeros(349))
    assert plain.success and plain.time_to_upright is None               # no rule: no verdict on the pole
    with pytest.raises(DataError, match="success_rule"):
        task.with_(success_rule="upright")


# --- data that covers the circle ---------------------------------------------------------------

def test_energy_pumping_goes_over_the_top_within_the_track():
    env = ic.make_env("pendulum_swingup", max_steps=10_000)
    task = ic.control.TASKS["pendulum_swingup"]()
    data = pumped(env, 1500, seed=0)
    assert data.n_steps == 1500                                           # never left the track
    assert np.max(np.abs(data.x[:, 0])) <= task.x_max[0]                  # inside the task's bound, too
    assert np.ptp(data.x[:, 2]) > 2 * math.pi                             # a full turn over the top
    assert np.mean(np.abs(wrap_angle(data.x[:, 2])) < math.pi / 2) > 0.2  # much time in the upper half
    assert np.all(np.abs(data.u) <= env.params.force_max)
    sig = ic.signals.make_signal("energy_pumping", length=1.0)
    assert sig.energy_level([0.0, 0.0, math.pi, 0.0]) == pytest.approx(0.0)
    assert sig.energy_level([0.0, 0.0, 0.0, 0.0]) == pytest.approx(1.0)
    with pytest.raises(NeedsStateError):
        sig.sample(10, DT)
    # without pumping (targets at the hanging level) the pole stays down: the pump does the work
    still = ic.collect(env, EnergyPumping.for_plant(env, level_min=0.0, level_max=0.0), n_steps=500, seed=0)
    assert np.max(np.abs(wrap_angle(still.x[:, 2]))) > 2.5


# --- SINDYc on the circle ----------------------------------------------------------------------

@pytest.mark.parametrize("plant_options", [{}, {"masspole": 0.5, "length": 0.5}])
def test_sindyc_circle_library_recovers_the_true_field(plant_options):
    env = ic.make_env("pendulum_swingup", max_steps=10_000, **plant_options)
    data, held_out = pumped(env, 1000, seed=1), pumped(env, 1000, seed=2)
    X, U = held_out.x[:-1], held_out.u
    F = true_field(X, U, env.params)

    def nrmse(model):
        err = model.rhs(X, U) / DT - F                                   # discrete: the increment is dt f
        return np.sqrt(np.mean(err**2, axis=0)) / np.sqrt(np.mean(F**2, axis=0))

    rational = ic.identify("sindyc", data, library="circle", degree=2, denominator="circle", discrete=True)
    assert np.all(nrmse(rational) < 1e-6), rational.equations()
    # the denominator of the accelerations is 1 + d cos^2(theta): found, and nothing else
    den = dict(zip(rational.denominator_names_, rational.denominator_coefficients_[3]))
    m, M = env.params.masspole, env.params.masspole + env.params.masscart
    assert den.pop("cos(theta)^2") == pytest.approx(-0.75 * m / M, rel=1e-6)
    assert all(abs(v) < 1e-9 for v in den.values())
    assert not np.any(rational.denominator_coefficients_[[0, 2]])        # the kinematic rows stay polynomial
    # trigonometric terms alone approximate the rational field, worse for the heavier pole
    trig = ic.identify("sindyc", data, library="circle", degree=3, discrete=True)
    assert np.all(nrmse(trig) < (2e-3 if not plant_options else 2e-2))
    assert np.max(nrmse(ic.identify("sindyc", data, library="circle", degree=1, discrete=True))) > 1e-2
    # the CasADi step of the rational model is its predict
    f = rational.casadi_step()
    np.testing.assert_allclose(np.asarray(f(X[7], U[7])).ravel(), rational.predict(X[7], U[7]), atol=1e-12)


def test_composed_model_is_k_steps_under_a_held_input():
    truth = ic.identify("true", plant="pendulum_swingup")
    model = compose(truth, 3)
    assert isinstance(model, ComposedModel) and model.dt == pytest.approx(3 * DT) and compose(truth, 1) is truth
    x, u = np.array([0.1, -0.2, 2.5, 1.0]), np.array([4.0])
    step = x
    for _ in range(3):
        step = truth.predict(step, u)
    np.testing.assert_allclose(model.predict(x, u), step, rtol=0, atol=1e-14)
    np.testing.assert_allclose(np.asarray(model.casadi_step()(x, u)).ravel(), step, atol=1e-12)
    with pytest.raises(DataError, match="k: expected an int >= 1"):
        ComposedModel(truth, 0)


# --- the swing-up in closed loop -----------------------------------------------------------------

def _swing_up(env_id_or_name, model, **plant_options):
    task = ic.control.TASKS["pendulum_swingup"]()
    ctrl = ic.make_controller("nmpc", model, task, max_iter=1000)   # the cold first solve needs ~200 iterations
    env = (gym.make(env_id_or_name, **plant_options) if "/" in env_id_or_name
           else ic.make_env(env_id_or_name, **plant_options))
    with warnings.catch_warnings():
        warnings.simplefilter("error", ic.errors.ControllerWarning)         # no fallback allowed
        return ic.run_closed_loop(env, ctrl, task, n_steps=350, seed=0)


def test_sindyc_nmpc_swings_up_from_500_samples():
    data = pumped(ic.make_env("pendulum_swingup", max_steps=10_000), 500, seed=100)
    model = ic.identify("sindyc", data, library="circle", degree=2, denominator="circle", discrete=True)
    res = _swing_up("pendulum_swingup", model)
    m = res.metrics
    assert m.success and not m.terminated and m.n_fallbacks == 0
    assert 2.0 < m.time_to_upright < 5.0
    assert np.all(np.abs(wrap_angle(res.x[-50:, 2])) < 0.1) and abs(res.x[-1, 0]) < 0.3


def test_any_cart_pole_a_heavier_shorter_pole_swings_up():
    options = {"masspole": 0.3, "length": 0.5}                               # 3 x the mass, half the length
    env = gym.make("idcontrol/CartPoleSwingUp-v0", max_steps=10_000, **options)
    model = ic.identify("sindyc", pumped(env, 1000, seed=5), library="circle", degree=2, denominator="circle",
                        discrete=True)
    res = _swing_up("idcontrol/CartPoleSwingUp-v0", model, **options)
    assert res.metrics.success and res.metrics.time_to_upright < 5.0
