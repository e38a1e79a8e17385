"""The steady-state target (idcontrol.control.target) against references computed here.

For a linear model the target is one linear solve and its Riccati solution scipy's DARE;
along a reference, the linearisation's targets are steady states of the affine model
the QP predicts with; a controller holds its target and replaces it on a change.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import scipy.linalg

import idcontrol as ic
from idcontrol.control import Reference, Task
from idcontrol.control.offset_free import offset_free_model
from idcontrol.control.target import Target
from idcontrol.errors import ModelError
from idcontrol.models import LinearModel

DT = 0.1
A = np.array([[1.0, DT], [-2.0 * DT, 1.0 - 0.5 * DT]])          # a damped mass on a spring
B = np.array([[0.0], [DT]])
Q, R = np.diag([10.0, 1.0]), np.array([[0.1]])


def _task(**kw):
    return Task(x_ref=[0.4, 0.0], Q=Q, R=R, u_min=[-5.0], u_max=[5.0], horizon=20, **kw)


def test_the_target_of_a_linear_model_is_the_linear_steady_state_and_the_dare_solution():
    target = Target.compute(LinearModel(A, B, dt=DT), _task())
    # [A - I, B; e_1', 0] [x; u] = [0; r]: the equilibrium with the position on the reference
    M = np.vstack([np.hstack([A - np.eye(2), B]), [[1.0, 0.0, 0.0]]])
    x_u = np.linalg.solve(M, [0.0, 0.0, 0.4])
    np.testing.assert_allclose(target.x_s, x_u[:2], atol=1e-12)
    np.testing.assert_allclose(target.u_s, x_u[2:], atol=1e-12)
    assert target.residual < 1e-12 and not target.lifted and target.along is None
    np.testing.assert_allclose(target.riccati.P, scipy.linalg.solve_discrete_are(A, B, Q, R), rtol=1e-9)
    np.testing.assert_allclose(target.prediction(), target.x_s, atol=1e-12)
    assert not target.x_s.flags.writeable and not target.u_s.flags.writeable
    assert target.preview(0, 5) is None


def test_the_linearisation_targets_along_a_reference_are_an_affine_map_through_the_target():
    model = ic.identify("true", plant="pendulum")
    task = ic.control.TASKS["pendulum_tracking"]()
    target = Target.compute(model, task, tracking="linearisation")
    refs, X, U = target.preview(7, task.horizon)
    np.testing.assert_allclose(refs, task.reference.window(7 * model.dt, task.horizon, model.dt))
    np.testing.assert_allclose(X[:, task.tracked], refs[:, task.tracked], atol=1e-12)
    # at the nominal reference the target itself; between two points, the mean of theirs
    X0, U0 = target.along(task.x_ref[None, :])
    np.testing.assert_allclose(X0[0], target.x_s, atol=1e-12)
    np.testing.assert_allclose(U0[0], target.u_s, atol=1e-12)
    Xm, Um = target.along(0.5 * (refs[:1] + refs[-1:]))
    np.testing.assert_allclose(Xm[0], 0.5 * (X[0] + X[-1]), atol=1e-12)
    np.testing.assert_allclose(Um[0], 0.5 * (U[0] + U[-1]), atol=1e-12)
    # the model's own targets (solved per point) are near the linearisation's on this small reference
    _, X_m, U_m = Target.compute(model, task, tracking="model").preview(7, task.horizon)
    np.testing.assert_allclose(X_m[:, task.tracked], refs[:, task.tracked], atol=1e-12)
    assert np.max(np.abs(U_m - U)) < 0.05 * (task.u_max - task.u_min)[0]


def test_a_linear_model_has_the_same_targets_along_a_reference_either_way():
    task = _task(reference=Reference.sines([0.4, 0.0], [0.2, 0.0], 4.0))
    model = LinearModel(A, B, dt=DT)
    _, X1, U1 = Target.compute(model, task, tracking="model").preview(3, 20)
    _, X2, U2 = Target.compute(model, task, tracking="linearisation").preview(3, 20)
    np.testing.assert_allclose(X1, X2, atol=1e-12)
    np.testing.assert_allclose(U1, U2, atol=1e-12)


def test_a_new_input_disturbance_shifts_the_target_and_keeps_the_linearisation():
    base = offset_free_model(LinearModel(A, B, dt=DT))
    target = Target.compute(base, _task())
    moved = base.with_theta([0.3])
    shifted = target.input_shifted(moved)
    assert shifted.A_s is target.A_s and shifted.riccati is target.riccati and shifted.model is moved
    fresh = Target.compute(moved, _task())
    np.testing.assert_allclose(shifted.x_s, fresh.x_s, atol=1e-12)
    np.testing.assert_allclose(shifted.u_s, fresh.u_s, atol=1e-12)       # u_s + d holds the same equilibrium
    np.testing.assert_allclose(shifted.u_s, target.u_s - 0.3, atol=1e-12)
    # another model is not a shift
    assert target.input_shifted(offset_free_model(LinearModel(A, 2 * B, dt=DT))) is None


def test_a_model_without_a_finite_steady_state_is_refused_with_the_reference_named():
    class Exploding(LinearModel):
        def predict(self, x, u):
            return np.full_like(np.asarray(x, dtype=float), np.inf)

    with pytest.raises(ModelError, match=r"ctrl: .*x_ref = \[0.4, 0.0\]"):
        Target.compute(Exploding(A, B, dt=DT), _task(), where="ctrl")


def test_a_controller_holds_its_target_and_replaces_it_on_a_change():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ctrl = ic.make_controller("mpc", LinearModel(A, B, dt=DT), _task())
    first = ctrl.target
    assert ctrl.x_s is first.x_s and ctrl.u_s is first.u_s and ctrl.steady_residual == first.residual
    assert ctrl.set_reference([0.2, 0.0]) and ctrl.target is not first
    np.testing.assert_allclose(ctrl.x_s[0], 0.2, atol=1e-12)
    assert ctrl.target.riccati is first.riccati      # the same Riccati equation: not solved again
    overflowing = LinearModel(np.full((2, 2), 1e200), B, dt=DT)       # its predictions overflow: no target
    assert not ctrl.update_model(overflowing) and ctrl.target.model is ctrl.model is not overflowing
    np.testing.assert_allclose(ctrl.x_s[0], 0.2, atol=1e-12)
