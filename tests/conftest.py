"""Fixtures the test files share: the recorded data, the models identified on it, the plant set-ups.

The data (:mod:`_data`) are recorded once per test session and are immutable (a
Trajectory's arrays are read-only); the models and the environments are built once per
test module, so a test file that changes one cannot affect another.

* ``cart_prbs``: the cart under a +-10 N PRBS, 500 steps, seed 0;
* ``pendulum_train``, ``pendulum_val``: the pendulum held up by LQR with a +-3 N PRBS
  dither, two episodes of 500 steps (seeds 0, 1 and 10, 11);
* ``pendulum_data``: the pendulum under ``closed_loop_excitation``, 400 steps, seed 0,
  and ``pendulum_dmdc``, ``pendulum_sindyc`` identified on it;
* ``cart``: ``(env, cart_prbs, cart_task())``.
"""

from __future__ import annotations

import pytest
from _data import record_cart_prbs, record_pendulum_closed_loop, record_pendulum_lqr

import idcontrol as ic


@pytest.fixture(scope="session")
def cart_prbs():
    return record_cart_prbs(0)


@pytest.fixture(scope="session")
def pendulum_train():
    return record_pendulum_lqr([0, 1])          # 1000 steps in all


@pytest.fixture(scope="session")
def pendulum_val():
    return record_pendulum_lqr([10, 11])


@pytest.fixture(scope="session")
def pendulum_data():
    return record_pendulum_closed_loop(0)


@pytest.fixture(scope="module")
def pendulum_dmdc(pendulum_data):
    return ic.identify("dmdc", pendulum_data)


@pytest.fixture(scope="module")
def pendulum_sindyc(pendulum_data):
    return ic.identify("sindyc", pendulum_data)


@pytest.fixture(scope="module")
def cart(cart_prbs):
    return ic.make_env("cart"), cart_prbs, ic.control.cart_task()
