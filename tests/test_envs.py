import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import idcontrol as ic
from idcontrol.envs import CartParams, PendulumParams


@pytest.mark.parametrize("name", ["cart", "pendulum"])
def test_check_env_passes(name):
    check_env(ic.make_env(name), skip_render_check=True)


@pytest.mark.parametrize("name, gym_id", [("cart", "idcontrol/Cart-v0"), ("pendulum", "idcontrol/InvertedPendulum-v0")])
def test_registered_with_gymnasium(name, gym_id):
    env = gym.make(gym_id)
    assert type(env.unwrapped) is type(ic.make_env(name))


def _rollout(env, seed, n=50):
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out = [obs]
    for _ in range(n):
        obs, _, term, trunc, _ = env.step(rng.uniform(-10, 10, size=1))
        out.append(obs)
        if term or trunc:
            break
    return np.array(out)


@pytest.mark.parametrize("name", ["cart", "pendulum"])
def test_same_seed_same_rollout_even_with_noise(name):
    kw = dict(process_noise=0.01, measurement_noise=0.02)
    a = _rollout(ic.make_env(name, **kw), seed=3)
    b = _rollout(ic.make_env(name, **kw), seed=3)
    c = _rollout(ic.make_env(name, **kw), seed=4)
    np.testing.assert_array_equal(a, b)
    assert a.shape != c.shape or not np.allclose(a, c)


@pytest.mark.parametrize("name", ["cart", "pendulum"])
def test_numpy_casadi_and_step_agree(name):
    env = ic.make_env(name)
    f_ca = env.casadi_dynamics()
    rng = np.random.default_rng(0)
    for _ in range(20):
        x = rng.uniform(-1, 1, size=env.n_x) * (np.array([20, 5]) if name == "cart" else np.array([2, 1, 0.3, 1]))
        u = rng.uniform(-12, 12, size=1)
        env.reset(options={"state": x})
        obs, *_ = env.step(u)
        np.testing.assert_allclose(env.dynamics(x, u), obs, rtol=0, atol=1e-14)
        np.testing.assert_allclose(np.array(f_ca(x, u)).ravel(), obs, rtol=1e-13, atol=1e-13)


def test_cart_is_exact_double_integrator():
    p = CartParams()
    env = ic.make_env("cart")
    x, u = np.array([1.0, 2.0]), np.array([3.0])
    expected = [1.0 + 2.0 * p.dt + 0.5 * 3.0 * p.dt**2, 2.0 + 3.0 * p.dt]
    np.testing.assert_allclose(env.dynamics(x, u), expected, rtol=1e-15)


def test_cart_limits_are_reported():
    env = ic.make_env("cart")
    env.reset(options={"state": [29.99, 5.0]})
    obs, _, term, _, info = env.step([20.0])
    assert obs[0] == 30.0 and obs[1] == 0.0
    assert info["clipped"] == {"force": True, "speed": False, "wall": True} and info["clipped_any"]
    assert not term
    env.reset(options={"state": [0.0, 9.99]})
    obs, _, _, _, info = env.step([10.0])
    assert obs[1] == 10.0 and info["clipped"]["speed"] and not info["clipped"]["force"]


def test_pendulum_terminates_and_truncates():
    env = ic.make_env("pendulum", max_steps=5)
    env.reset(options={"state": [0, 0, 0.41, 0.5]})
    _, _, term, _, _ = env.step([0.0])
    assert term  # 24 degrees = 0.419 rad, passed in one step
    env.reset(options={"state": [0, 0, 0, 0]})
    for k in range(5):
        _, _, term, trunc, _ = env.step([0.0])
    assert trunc and not term


def test_terminates_says_where_the_plant_ends_an_episode():
    pend = ic.make_env("pendulum").unwrapped
    assert not pend.terminates([0.0, 0.0, 0.41, 0.0]) and pend.terminates([0.0, 0.0, 0.42, 0.0])
    assert pend.terminates([3.01, 0.0, 0.0, 0.0]) and not pend.terminates([-2.99, 5.0, 0.0, 5.0])
    assert not ic.make_env("cart").unwrapped.terminates([30.0, 10.0])           # the cart's walls only clip
    with pytest.raises(ic.errors.ShapeError, match=r"terminates: x: expected shape \(4\)"):
        pend.terminates([0.0, 0.0])


def test_pendulum_reset_is_small_and_seeded():
    env = ic.make_env("pendulum")
    a, _ = env.reset(seed=1)
    b, _ = env.reset(seed=1)
    np.testing.assert_array_equal(a, b)
    assert np.all(np.abs(a) <= 0.05) and np.any(a != 0)


def test_pendulum_mismatch_parameters_change_dynamics():
    x, u = np.array([0, 0, 0.1, 0]), np.array([1.0])
    a = ic.make_env("pendulum").dynamics(x, u)
    b = ic.make_env("pendulum", masspole=0.2).dynamics(x, u)
    assert not np.allclose(a, b)


def test_params_are_frozen_and_validated():
    p = PendulumParams()
    with pytest.raises(Exception):
        p.masspole = 1.0  # frozen dataclass
    with pytest.raises(ValueError, match="masspole"):
        PendulumParams(masspole=-1.0)
    with pytest.raises(ValueError, match="goal_position"):
        CartParams(goal_position=40.0, max_position=30.0)


def test_unknown_plant_and_option_errors():
    with pytest.raises(ic.UnknownNameError, match="cart, pendulum"):
        ic.make_env("cartpole")
    with pytest.raises(TypeError, match="masspol"):
        ic.make_env("pendulum", masspol=0.2)
    with pytest.raises(ValueError, match="state"):
        ic.make_env("cart").reset(options={"state": [1.0, 2.0, 3.0]})


def test_measurement_noise_leaves_true_state_alone():
    env = ic.make_env("cart", measurement_noise=0.5, noise_seed=0)
    obs, info = env.reset(options={"state": [1.0, 0.0]})
    assert not np.allclose(obs, [1.0, 0.0])
    np.testing.assert_array_equal(info["state"], [1.0, 0.0])


def test_render_without_pygame_says_how_to_install():
    pytest.importorskip("gymnasium")
    try:
        import pygame  # noqa: F401
        pytest.skip("pygame installed: rendering works")
    except ImportError:
        pass
    env = ic.make_env("cart", render_mode="rgb_array")
    env.reset()
    with pytest.raises(ImportError, match="pip install"):
        env.render()


def test_import_is_light():
    """`import idcontrol` must not pull in the heavy libraries (torch, pysindy, casadi, ...)."""
    code = ("import sys, idcontrol as ic; ic.make_env('cart'); "
            "heavy = [m for m in ('torch', 'pykoopman', 'pysindy', 'casadi', 'osqp', 'control', 'sklearn', 'scipy') "
            "if m in sys.modules]; print(','.join(heavy))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


@pytest.mark.parametrize("name", ["cart", "pendulum"])
def test_rgb_array_rendering_where_pygame_is_installed(name):
    pytest.importorskip("pygame")
    env = ic.make_env(name, render_mode="rgb_array")
    env.reset(seed=0)
    a = env.render()
    env.step(np.array([10.0]))
    for _ in range(10):
        env.step(np.array([10.0]))
    b = env.render()
    assert a.shape == (400, 600, 3) and a.dtype == np.uint8 and a.std() > 0
    assert np.any(a != b)  # the cart moved on the picture
    env.close()
