"""Time-varying references (idcontrol.reference.Reference) and Task.reference."""

import numpy as np
import pytest

import idcontrol as ic
from idcontrol.errors import DataError, ShapeError
from idcontrol.reference import Reference


def test_sines_with_a_rate_state_is_the_derivative_of_its_position():
    ref = Reference.sines([1.0, 0.0], amplitude=[2.0, 0.0], period=4.0, rates={0: 1})
    t = np.linspace(0, 8, 2001)
    X = ref.at(t)
    np.testing.assert_allclose(X[:, 0], 1.0 + 2.0 * np.sin(2 * np.pi * t / 4.0), atol=1e-12)
    # central differences of the position equal the velocity reference
    dpos = np.gradient(X[:, 0], t)
    np.testing.assert_allclose(dpos[5:-5], X[5:-5, 1], atol=1e-3)


def test_window_is_at_on_the_sampling_grid():
    ref = Reference.square([0.0], amplitude=[1.0], period=2.0)
    W = ref.window(t0=0.9, n=3, dt=0.1)
    np.testing.assert_array_equal(W[:, 0], [1.0, -1.0, -1.0, -1.0])   # switches at t = 1 s
    assert W.shape == (4, 1)


def test_steps_and_sampled():
    ref = Reference.steps([0.0, 1.0, 2.5], [[0.0], [1.0], [-1.0]])
    np.testing.assert_array_equal(ref.at(np.array([0.0, 0.99, 1.0, 2.6, 10.0]))[:, 0], [0, 0, 1, -1, -1])
    s = Reference.sampled([0.0, 1.0], [[0.0, 0.0], [2.0, 4.0]])
    np.testing.assert_allclose(s.at(0.25), [0.5, 1.0])
    np.testing.assert_allclose(s.at(3.0), [2.0, 4.0])                  # the last sample is held
    h = Reference.sampled([0.0, 1.0], [[0.0], [2.0]], interpolate=False)
    np.testing.assert_allclose(h.at(0.9), [0.0])


@pytest.mark.parametrize("build, error", [
    (lambda: Reference.sines([0.0, 0.0], [1.0, 1.0], 1.0, rates={0: 1}), DataError),
    (lambda: Reference.sines([0.0], [1.0], -1.0), DataError),
    (lambda: Reference.steps([0.5, 1.0], [[0.0], [1.0]]), DataError),
    (lambda: Reference.steps([0.0, 1.0], [[0.0]]), ShapeError),
    (lambda: Reference.sampled([0.0, 0.0], [[0.0], [1.0]]), DataError),
])
def test_bad_references_are_refused(build, error):
    with pytest.raises(error):
        build()


def test_task_with_a_reference():
    task = ic.control.cart_task()
    ref = Reference.sines([10.0, 0.0], [2.5, 0.0], 6.0, rates={0: 1})
    tracking = task.with_(reference=ref)
    np.testing.assert_allclose(tracking.reference_at(1.5), ref.at(1.5))
    np.testing.assert_allclose(task.reference_at(np.array([0.0, 1.0])), np.tile(task.x_ref, (2, 1)))
    assert tracking == task.with_(reference=Reference.sines([10.0, 0.0], [2.5, 0.0], 6.0, rates={0: 1}))
    assert tracking != task
    with pytest.raises(ShapeError, match="2 states like x_ref, received one of 3"):
        task.with_(reference=Reference.constant([0.0, 0.0, 0.0]))
    with pytest.raises(DataError, match="expected an idcontrol Reference"):
        task.with_(reference=lambda t: t)
