"""Any gymnasium plant with Box spaces: the README's worked example, end to end."""

import importlib.util
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import idcontrol as ic


def _example():
    path = Path(__file__).resolve().parents[1] / "examples" / "gym_pendulum.py"
    spec = importlib.util.spec_from_file_location("gym_pendulum", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_readme_example_on_gymnasium_pendulum():
    rows = _example().main(n_episodes=4, n_steps=150, identifiers=("sindyc", "dmdc"), controllers=("lqr", "nmpc"))
    by = {(r["model"], r["controller"]): r for r in rows}
    # SINDYc finds the pendulum's (polynomial in cos, sin) vector field: both controllers balance it
    assert by["sindyc", "lqr"]["upright"] and by["sindyc", "nmpc"]["upright"]
    # one global linear model of data from all around the circle cannot
    assert not by["dmdc", "lqr"]["upright"]


def test_collect_takes_dt_and_bounds_from_the_env():
    env = gym.make("Pendulum-v1")
    tr = ic.collect(env, ic.signals.PRBS(amplitude=5.0), n_steps=20, seed=0)
    assert tr.dt == 0.05 and np.abs(tr.u).max() == 2.0 and tr.metadata["plant"] == "Pendulum-v1"
    with pytest.raises(ic.DataError, match="true model exists only for"):
        ic.identify("true", tr)


def test_non_box_env_is_refused():
    with pytest.raises(ic.DataError, match="Box observation and action spaces"):
        ic.collect(gym.make("CartPole-v1"), ic.signals.PRBS(), n_steps=5)
