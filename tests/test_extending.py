"""Adding an identification method or a controller is one file plus one registry line.

Each test below registers a toy one exactly as the README's "How the code is laid out"
section says (the toy lives in its own module, ``tests/_toys.py``), uses it through the
public entry points, and unregisters it.  The plant case is in ``test_plant_registry``.
"""

from pathlib import Path

import numpy as np
import pytest

import idcontrol as ic
from idcontrol.control import CONTROLLERS
from idcontrol.errors import UnknownNameError
from idcontrol.models import IDENTIFIERS


@pytest.fixture(autouse=True)
def _importable_tests(monkeypatch):
    # the registry imports "tests._toys" by its dotted name, as it would "mypackage.mymethod"
    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[1]))


@pytest.fixture
def cart_data():
    env = ic.make_env("cart")
    return ic.collect(env, ic.signals.PRBS(amplitude=5.0), n_steps=300, seed=0)


def test_a_registered_identifier_goes_through_identify(cart_data):
    IDENTIFIERS["toy_lstsq"] = ("tests._toys", "fit_toy_lstsq", "least squares on [x u] (a test's toy)")
    try:
        model = ic.identify("toy_lstsq", cart_data)
        A, B = model.linearize(np.zeros(2), np.zeros(1))
        dt = cart_data.dt
        # the cart is an exact double integrator under zero-order hold
        np.testing.assert_allclose(A, [[1, dt], [0, 1]], atol=1e-9)
        np.testing.assert_allclose(B, [[dt**2 / 2], [dt]], atol=1e-9)
        ctrl = ic.make_controller("mpc", model, ic.control.cart_task())
        res = ic.run_closed_loop(ic.make_env("cart"), ctrl, ctrl.task, n_steps=60, seed=0)
        assert res.x[-1, 0] > 5.0          # it drives towards the goal at 29 m
    finally:
        del IDENTIFIERS["toy_lstsq"]
    with pytest.raises(UnknownNameError):
        ic.identify("toy_lstsq", cart_data)


def test_a_registered_controller_goes_through_make_controller(cart_data):
    CONTROLLERS["toy_pd"] = ("tests._toys", "ToyPD", "a saturated PD law (a test's toy)")
    try:
        model = ic.identify("true", cart_data)
        task = ic.control.cart_task()
        ctrl = ic.make_controller("toy_pd", model, task, kp=2.0)
        res = ic.run_closed_loop(ic.make_env("cart"), ctrl, task, n_steps=300, seed=0)
        assert abs(res.x[-1, 0] - task.x_ref[0]) < 0.5
        assert np.all(np.abs(res.u) <= 10.0 + 1e-12)
        with pytest.raises(TypeError, match="kd_typo"):
            ic.make_controller("toy_pd", model, task, kd_typo=1.0)
    finally:
        del CONTROLLERS["toy_pd"]
    with pytest.raises(UnknownNameError):
        ic.make_controller("toy_pd", model, task)
