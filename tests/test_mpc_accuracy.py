"""The accuracy contract of the linear MPCs, checked against an exact QP solution.

Every linear MPC (``"mpc"``, sparse; ``"koopman_mpc"``, condensed; ``"mpc"`` with its
model replaced in the loop), with either QP solver (``qp_solver="osqp"`` on
its own formulation, ``"daqp"`` on the condensed one), exposes the QP it solved at its
last step (``qp_data()``).  Along closed loops on the true plant of the ``cart``, ``pendulum`` and
``pendulum_hard`` tasks the very same QP is solved exactly by DAQP (an active-set
method, bundled with CasADi as a ``conic`` plugin), and the input the controller applied
must be within 1 % of the input range of the exact one at every step, whether it came
from the solver or from a fallback.  The loops start where the benchmark starts them and
run through the phases where the bounds are active (the cart's braking point; the hard
pendulum's tilted start): ``tests/_osqp_loops.py``, which also holds every OSQP loop of the
tests, whose worst step must stay below half of OSQP's ``max_iter`` over 5 data seeds.
``tests/test_blas_kernels.py`` runs this file again under other OpenBLAS kernels.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from _osqp_loops import DATA_SEEDS, LOOPS, OSQP_LOOPS, blas_kernel, closed_loop, run_case, training_data

import idcontrol as ic
from idcontrol.control import Task, make_controller
from idcontrol.control.linear_mpc import LinearMPC, MPCOptions
from idcontrol.models.interop import IdentityLifted

#: the contract: |u - u_exact| <= TOL * (u_max - u_min) at every step
TOL = 0.01


def _dm(M):
    import casadi as ca
    M = M.tocsc()
    M.sort_indices()
    return ca.DM(ca.Sparsity(M.shape[0], M.shape[1], M.indptr.tolist(), M.indices.tolist()), M.data)


class ExactQP:
    """DAQP on the QP of ``ctrl.qp_data()``; the solver is rebuilt when the pattern changes."""

    def __init__(self):
        self._solver, self._key = None, None

    def first_input(self, qp) -> np.ndarray:
        import casadi as ca
        H, A = _dm(qp.P_full()), _dm(qp.A)
        key = (H.sparsity().serialize(), A.sparsity().serialize())
        if key != self._key:
            self._solver = ca.conic("exact", "daqp", {"h": H.sparsity(), "a": A.sparsity()},
                                    {"error_on_fail": False, "print_time": False})
            self._key = key
        sol = self._solver(h=H, g=qp.q, a=A, lba=qp.l, uba=qp.u)
        assert self._solver.stats()["success"], self._solver.stats()["return_status"]
        return qp.first_input(np.asarray(sol["x"]).ravel())


@pytest.fixture(scope="module")
def data():
    """Training data per plant (the cart: PRBS; the pendulum: LQR plus dither), data seed 0."""
    return {plant: training_data(plant, 0) for plant in ("cart", "pendulum")}


def _closed_loop_errors(ctrl, task: Task, plant: str, x0, n_steps: int, on_step=None) -> np.ndarray:
    """Run ``ctrl`` on the true plant; per step, |u - u_exact| / (u_max - u_min) (max over inputs).

    ``u`` is the input applied, also at a step where the solver failed and a fallback gave it:
    the contract is about what reaches the plant.
    """
    exact, errors = ExactQP(), []
    span = task.u_max - task.u_min
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ic.control.ControllerWarning)    # a fallback is judged by its input
        for _, u in closed_loop(ctrl, plant, x0, n_steps, on_step):
            u_exact = np.clip(exact.first_input(ctrl.qp_data()), task.u_min, task.u_max)
            errors.append(float(np.max(np.abs(u - u_exact) / span)))
    return np.array(errors)


@pytest.mark.parametrize("qp_solver", ["osqp", "daqp"])
@pytest.mark.parametrize("task_name", list(LOOPS))
def test_mpc_first_input_is_the_exact_qp_solution(task_name, qp_solver):
    plant, x0, n = LOOPS[task_name]
    task = ic.control.TASKS[task_name]()
    ctrl = make_controller("mpc", ic.identify("true", plant=plant), task, qp_solver=qp_solver)
    assert ctrl.qp_solver == qp_solver and ctrl.condensed == (qp_solver == "daqp")
    err = _closed_loop_errors(ctrl, task, plant, x0, n)
    assert err.max() <= TOL, (int(err.argmax()), err.max())


@pytest.mark.parametrize("qp_solver", ["osqp", "daqp"])
@pytest.mark.parametrize("task_name, identifier", [("cart", "edmdc"), ("pendulum", "dmdc"),
                                                   ("pendulum_hard", "edmdc"), ("pendulum_hard", "dmdc")])
def test_koopman_mpc_first_input_is_the_exact_qp_solution(data, task_name, identifier, qp_solver):
    plant, x0, n = LOOPS[task_name]
    task = ic.control.TASKS[task_name]()
    ctrl = make_controller("koopman_mpc", ic.identify(identifier, data[plant]), task, qp_solver=qp_solver)
    err = _closed_loop_errors(ctrl, task, plant, x0, n)
    assert err.max() <= TOL, (int(err.argmax()), err.max())


def test_daqp_meets_the_soft_bound_exactly_from_a_start_outside_it():
    """The cart started 0.2 m beyond its position bound: the exact penalty brings it back and
    DAQP's first inputs are the exact QP's (the slack is active at the start)."""
    task = ic.control.cart_task()
    x0 = [task.x_max[0] + 0.2, 0.0]
    ctrl = make_controller("mpc", ic.identify("true", plant="cart"), task, qp_solver="daqp")
    err = _closed_loop_errors(ctrl, task, "cart", x0, 30)
    assert err.max() <= 1e-6, (int(err.argmax()), err.max())
    assert ctrl.history[0].predicted_x[0, 0] > task.x_max[0]


@pytest.mark.parametrize("qp_solver", ["osqp", "daqp"])
@pytest.mark.parametrize("task_name", list(LOOPS))
def test_mpc_stays_exact_while_its_model_is_replaced(data, task_name, qp_solver):
    """Every 10 steps a model fitted on another stretch of data is written into the same QP."""
    plant, x0, n = LOOPS[task_name]
    task = ic.control.TASKS[task_name]()
    traj = data[plant]
    models = [ic.identify("dmdc", traj.segment(0, 250)), ic.identify("dmdc", traj.segment(150, 400))]
    ctrl = LinearMPC(models[0], task, qp_solver=qp_solver)
    solver = ctrl.solver

    def swap(k, c):
        if k and k % 10 == 0:
            assert c.update_model(models[(k // 10) % 2])

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ic.control.ControllerWarning)
        err = _closed_loop_errors(ctrl, task, plant, x0, n, on_step=swap)
    assert ctrl.solver is solver and ctrl.n_model_updates == (n - 1) // 10
    assert err.max() <= TOL, (int(err.argmax()), err.max())


def test_qp_data_is_the_qp_of_the_current_model(data):
    """After update_model, qp_data holds the new model's dynamics and the exact solution of it
    is the first input of a controller built afresh on that model."""
    task = ic.control.pendulum_task()
    a, b = ic.identify("dmdc", data["pendulum"].segment(0, 200)), ic.identify("dmdc", data["pendulum"])
    x = np.array([0.2, 0.0, 0.08, -0.1])
    for name, qp_solver in (("mpc", "osqp"), ("koopman_mpc", "osqp"), ("mpc", "daqp"), ("koopman_mpc", "daqp")):
        ctrl = make_controller(name, a, task, qp_solver=qp_solver)
        ctrl.act(x)
        assert ctrl.update_model(b)
        ctrl.act(x)
        fresh = make_controller(name, b, task, qp_solver=qp_solver)
        fresh.act(x)
        q1, q2 = ctrl.qp_data(), fresh.qp_data()
        assert abs(q1.P - q2.P).max() < 1e-9 * abs(q2.P).max() and abs(q1.A - q2.A).max() < 1e-9
        np.testing.assert_allclose(q1.q, q2.q, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(ExactQP().first_input(q1), ExactQP().first_input(q2), atol=1e-7)


@pytest.mark.parametrize("qp_solver, tol", [("osqp", 1e-3), ("daqp", 1e-9)])
@pytest.mark.parametrize("seed", range(4))
def test_unconstrained_mpc_equals_dlqr_at_the_default_settings(seed, qp_solver, tol):
    """Without active bounds the Riccati terminal cost makes the first input dlqr's.

    At the default settings OSQP skips polishing when it finds no active bound, so the
    answer is then only as exact as its tolerances (eps_abs 1e-4, eps_rel 3e-4) make it.
    Measured as |u - u_lqr| / max(1, |u_lqr|) over 12 seeds of these systems, under the
    OpenBLAS kernels SkylakeX, Haswell and SandyBridge: sparse 2e-14, condensed 1.2e-4.
    DAQP (the default for these sizes) solves the unconstrained QP by one factorisation."""
    import control
    rng = np.random.default_rng(seed)
    n_x = 3
    A = rng.normal(size=(n_x, n_x))
    A *= 1.1 / np.max(np.abs(np.linalg.eigvals(A)))
    B = rng.normal(size=(n_x, 1))
    Q, R = np.eye(n_x), np.array([[0.5]])
    task = Task(x_ref=np.zeros(n_x), Q=Q, R=R, horizon=15)
    K, _, _ = control.dlqr(A, B, Q, R)
    for name in ("mpc", "koopman_mpc"):
        model = ic.LinearModel(A, B, dt=0.1) if name == "mpc" else IdentityLifted(A, B, dt=0.1)
        ctrl = make_controller(name, model, task, qp_solver=qp_solver)
        for _ in range(3):
            x0 = rng.normal(size=n_x)
            u, u_lqr = ctrl.act(x0), -K @ x0
            assert np.max(np.abs(u - u_lqr)) <= tol * max(1.0, np.max(np.abs(u_lqr))), (name, u, u_lqr)


def test_refinement_is_what_meets_the_contract_on_the_hard_pendulum():
    """Without the refinement of solves whose polishing failed, the tilted start of pendulum_hard
    leaves the first input more than 1 % of the range off (measured 1.9 %); with it, within 1e-6
    (measured 1e-10; both under the OpenBLAS kernels SkylakeX, Haswell, SandyBridge and Prescott)."""
    plant, x0, _ = LOOPS["pendulum_hard"]
    task = ic.control.pendulum_hard_task()
    model = ic.identify("true", plant=plant)
    plain = _closed_loop_errors(make_controller("mpc", model, task, refine=0.0, qp_solver="osqp"), task, plant, x0, 8)
    refined = _closed_loop_errors(make_controller("mpc", model, task, qp_solver="osqp"), task, plant, x0, 8)
    print(f"\npendulum_hard, first 8 steps [{blas_kernel()}]: largest error {plain.max():.2g} of the input range "
          f"without the refinement, {refined.max():.2g} with it")
    assert plain.max() > TOL and refined.max() <= 1e-6
    with pytest.raises(ic.errors.OptionError, match="refine"):
        make_controller("mpc", model, task, refine=2.0)


@pytest.mark.parametrize("case", OSQP_LOOPS, ids=lambda c: c.name)
def test_every_osqp_loop_stays_below_half_of_max_iter(case):
    """The step that takes most iterations, over 5 data seeds, takes at most half of ``max_iter``:
    a loop that ran near the cap fell back to its backup under another BLAS kernel.  The counts
    depend on the kernel, not on the machine's load; ``python -m pytest -q -s
    tests/test_mpc_accuracy.py -k half_of_max_iter`` prints them with the kernel in use, and
    ``python examples/osqp_iterations.py`` prints them for several kernels and OSQP settings."""
    cap = MPCOptions().max_iter
    seeds = DATA_SEEDS if case.uses_data else DATA_SEEDS[:1]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ic.control.ControllerWarning)
        worst = {seed: run_case(case, seed) for seed in seeds}
    print(f"\n{case.name} [{blas_kernel()}]: worst step per data seed (iterations@step) "
          + ", ".join(f"{i}@{k}" for i, k in worst.values()) + f"; max_iter {cap}")
    assert max(i for i, _ in worst.values()) <= cap // 2, worst
