"""NMPC on coarse stages (``stage_steps``): the same NLP as NMPC on a composed model, RTI on it, a swing-up."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

import idcontrol as ic
from idcontrol.control import make_controller
from idcontrol.errors import OptionError
from idcontrol.models.composed import compose

TIGHT = dict(tol=1e-10, max_iter=1000)
K, N = 4, 30                                   # 30 stages of 4 plant steps: 2.4 s at 0.02 s


@pytest.fixture(scope="module")
def truth():
    return ic.identify("true", plant="pendulum_swingup")


def _tracking_task():
    base = ic.control.pendulum_task(x_target=0.0)
    ref = ic.control.Reference.sines(base.x_ref, amplitude=[0.3, 0.0, 0.0, 0.0], period=3.0, rates={0: 1})
    return base.with_(reference=ref)


@pytest.mark.parametrize("case", ["swingup from hanging", "tilted upright", "tracking"])
def test_stage_steps_is_nmpc_on_the_composed_model(truth, case):
    """The option builds the NLP of NMPC on ``compose(model, k)`` with ``horizon`` stages (same stage
    map, terminal weight, cold start and, on a tracking task, targets at the stage boundaries):
    the first input and the plan at the stage boundaries agree to the solver's tolerance."""
    if case == "tracking":
        model, task, x0 = ic.identify("true", plant="pendulum"), _tracking_task(), np.array([0.1, 0.0, 0.05, 0.0])
    elif case == "tilted upright":
        model, task, x0 = truth, ic.control.TASKS["pendulum_swingup"](), np.array([0.2, 0.0, 0.4, -0.5])
    else:
        model, task, x0 = truth, ic.control.TASKS["pendulum_swingup"](), np.array([0.0, 0.0, math.pi, 0.0])
    staged = make_controller("nmpc", model, task, stage_steps=K, horizon=N, **TIGHT)
    by_hand = make_controller("nmpc", compose(model, K), task.with_(horizon=N), **TIGHT)
    np.testing.assert_allclose(staged.P, by_hand.P, rtol=1e-6, atol=1e-8)
    u_staged, u_hand = staged.act(x0), by_hand.act(x0)
    assert staged.last_info.success and by_hand.last_info.success
    span = float(task.u_max[0] - task.u_min[0])
    assert abs(float(u_staged[0] - u_hand[0])) / span <= 1e-6, (u_staged, u_hand)
    # the plan at the plant's rate: each stage's input held K steps, the stage states every K-th
    info, ref = staged.last_info, by_hand.last_info
    assert info.predicted_u.shape == (N * K, 1) and info.predicted_x.shape == (N * K + 1, 4)
    np.testing.assert_allclose(info.predicted_u[::K], ref.predicted_u, atol=1e-6 * span)
    np.testing.assert_allclose(info.predicted_x[::K], ref.predicted_x, atol=1e-5)
    assert info.cpu_time > 0.0


def test_rti_on_coarse_stages_converges_to_the_ipopt_answer_when_iterated(truth):
    """Gauss-Newton SQP steps repeated to convergence within a sample reach the NLP's solution:
    along a loop from a pole tilted 0.3 rad (the warm start interpolated between stages every
    sample), RTI iterated to a tiny step matches IPOPT at tol 1e-10 on the same coarse NLP.
    (From 0.6 rad the undamped Gauss-Newton iteration cycled at some samples: no line search.)"""
    task = ic.control.TASKS["pendulum_swingup"]()
    opts = dict(stage_steps=K, horizon=N)
    rti = make_controller("nmpc", truth, task, solver="rti", rti_max_iter=60, rti_step_tol=1e-7, **opts)
    exact = make_controller("nmpc", truth, task, **opts, **TIGHT)
    one = make_controller("nmpc", truth, task, solver="rti", rti_max_iter=1, **opts)
    env = ic.make_env("pendulum_swingup")
    x, _ = env.reset(options={"state": [0.0, 0.0, 0.3, 0.0]})
    span = float(task.u_max[0] - task.u_min[0])
    errors, one_step = [], []
    for k in range(12):
        u, u_one = rti.act(x), one.act(x)
        assert rti.last_info.success
        if k > 0:
            assert "above rti_step_tol" not in rti.last_info.status, rti.last_info.status
            u_exact = exact.act(x)
            assert exact.last_info.success
            errors.append(abs(float(u[0] - u_exact[0])) / span)
            one_step.append(abs(float(u_one[0] - u_exact[0])) / span)
        x, *_ = env.step(u)
    assert max(errors) <= 1e-6, errors
    # one step a sample is an approximation; iterating removes it
    assert max(one_step) > 100 * max(errors), (one_step, errors)
    assert rti.n_rescues == 0


def test_real_time_swingup_on_the_true_model(truth):
    """RTI on 30 stages of 4 steps swings the true plant up (the task's upright rule, 5.6 s run),
    every sample after the first a real-time iteration, no fallback."""
    task = ic.control.TASKS["pendulum_swingup"]()
    ctrl = make_controller("nmpc", truth, task, solver="rti", stage_steps=K, horizon=N, max_iter=1000)
    res = ic.run_closed_loop(ic.make_env("pendulum_swingup", max_steps=280), ctrl, task, n_steps=280, seed=0,
                             x0=[0.0, 0.0, math.pi, 0.0])
    assert res.metrics.success and res.metrics.time_to_upright < 4.5, res.metrics.time_to_upright
    assert res.metrics.n_fallbacks == 0 and ctrl.n_rescues == 0
    statuses = [h.status for h in ctrl.history]
    assert statuses[0].startswith("ipopt (first sample)") and all(s.startswith("rti") for s in statuses[1:])
    assert all(h.cpu_time > 0.0 for h in ctrl.history)


def test_a_failed_solve_holds_the_stage_input_for_its_plant_steps(truth):
    """The shifted-plan fallback walks the plan at the plant's rate: after a failure the next
    input is the one the stage plan holds at that plant step."""
    task = ic.control.TASKS["pendulum_swingup"]()
    ctrl = make_controller("nmpc", truth, task, stage_steps=K, horizon=N, max_iter=1000)
    x = np.array([0.0, 0.0, math.pi, 0.0])
    ctrl.act(x)
    plan = ctrl.last_info.predicted_u
    assert plan[3, 0] == plan[0, 0] and plan[4, 0] == plan[7, 0] and plan[4, 0] != plan[3, 0]
    ctrl.solver = lambda **_: (_ for _ in ()).throw(RuntimeError("forced"))
    with pytest.warns(ic.control.ControllerWarning):
        applied = [ctrl.act(x)[0] for _ in range(6)]
    assert all(h.fallback == "shifted_plan" for h in ctrl.history[1:])
    np.testing.assert_array_equal(applied, plan[1:7, 0])


@pytest.mark.parametrize("options, match", [({"stage_steps": 0}, "stage_steps"), ({"stage_steps": 1.5}, "stage_steps"),
                                            ({"horizon": 0}, "horizon"), ({"horizon": True}, "horizon")])
def test_stage_options_are_checked(truth, options, match):
    with pytest.raises(OptionError, match=match):
        make_controller("nmpc", truth, ic.control.TASKS["pendulum_swingup"](), **options)


# --- the scenario's real-time rows and its time limit ---------------------------------------------

def test_scenario_names_the_real_time_configurations():
    from idcontrol.scenarios import swingup
    assert swingup.MODELS["sindyc_rt"][3] == swingup.REAL_TIME
    assert swingup.REAL_TIME["solver"] == "rti" and swingup.REAL_TIME["stage_steps"] * swingup.REAL_TIME["horizon"] \
        == ic.control.TASKS["pendulum_swingup"]().horizon                 # the same 2.4 s look-ahead
    assert swingup.MODELS["mlp"][3] == swingup.MLP_REAL_TIME
    assert "mlp" in swingup.Config().identifiers and "sindyc_rt" in swingup.Config().identifiers
    for bad in (-1.0, "10", True):
        with pytest.raises(ic.errors.ConfigError, match="time_limit"):
            swingup.Config(time_limit=bad)


def test_a_run_over_the_time_limit_is_a_failure_with_its_reason():
    """The limit stops the model's run (not the oracle's); the row says why and the CPU time a
    step is recorded for the oracle's NMPC."""
    from idcontrol.scenarios import swingup
    cfg = swingup.Config(identifiers=["dmdc", "true"], n_seeds=1, n_train=200, n_steps=40, time_limit=0.05)
    result = swingup.run(cfg)
    run = next(r for r in result.runs if r["identifier"] == "dmdc")
    assert not run["success"] and "RunTimeLimitExceeded" in run["error"] and "0.05 s" in run["error"]
    assert "time limit" in result.row("dmdc")["failure"]
    truth = next(r for r in result.runs if r["identifier"] == "true")
    assert "error" not in truth and 0.0 < truth["cpu_p50_ms"] <= truth["cpu_p95_ms"]
    assert result.row("true")["cpu_p50_ms"] == truth["cpu_p50_ms"]


def _busy(seconds: float) -> None:
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        pass


def test_a_time_limit_dropped_on_its_way_still_fails_the_run():
    """Where the exception is dropped (a finaliser prints and drops it), the limit is kept all the same."""
    from idcontrol.scenarios.swingup import RunTimeLimitExceeded, _time_limit
    with pytest.raises(RunTimeLimitExceeded, match="0.02 s"):
        with _time_limit(0.02):
            try:
                _busy(0.3)
            except RunTimeLimitExceeded:
                pass                # what a finaliser does with it


def test_a_time_limit_lets_an_import_finish(tmp_path, monkeypatch):
    """A limit that runs out inside an import raises after it: the module is whole for the rest of the process."""
    import sys

    from idcontrol.scenarios.swingup import RunTimeLimitExceeded, _time_limit
    (tmp_path / "idcontrol_slow_import_toy.py").write_text("import time\ntime.sleep(0.3)\nDONE = True\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(RunTimeLimitExceeded):
        with _time_limit(0.02):
            import idcontrol_slow_import_toy  # noqa: F401
            _busy(0.5)
    assert sys.modules["idcontrol_slow_import_toy"].DONE
    del sys.modules["idcontrol_slow_import_toy"]
