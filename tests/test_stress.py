"""The stress test counts what solvers propose before the safety layer, apart from the safety layer's work."""

import dataclasses
import warnings

import numpy as np
import pytest

import idcontrol as ic
from idcontrol.control.base import Plan
from idcontrol.scenarios import stress
from idcontrol.scenarios.stress import StressConfig, StressResult, count_interventions, probe_controller


def _controller(task_name="cart_tracking", kind="mpc"):
    model = ic.identify("true", plant="cart")
    return ic.make_controller(kind, model, ic.control.TASKS[task_name]())


def _run(ctrl, n=20):
    task = ctrl.task
    env = ic.make_env("cart", max_steps=n)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return ic.run_closed_loop(env, ctrl, task, n_steps=n, seed=0, x0=[2.5, 0.0])


def _assert_applied_inputs_are_safe(res, task):
    assert np.all(np.isfinite(res.u))
    assert np.all(res.u >= task.u_min - 1e-12) and np.all(res.u <= task.u_max + 1e-12)


def test_a_sound_controller_proposes_nothing_bad():
    ctrl = _controller()
    counts = probe_controller(ctrl)
    res = _run(ctrl)
    count_interventions(counts, res)
    assert counts.solves == 20 and counts.bad_proposals == 0 and counts.fallbacks == 0


def test_a_controller_whose_solver_returns_nan_is_counted_before_the_safety_layer_hides_it():
    ctrl = _controller()
    N = ctrl.task.horizon
    ctrl._solve = lambda x: Plan(u=np.full((N, 1), np.nan), x=None, status="solved", success=True)
    counts = probe_controller(ctrl)
    res = _run(ctrl)
    count_interventions(counts, res)
    _assert_applied_inputs_are_safe(res, ctrl.task)  # the safety layer did its job ...
    assert counts.nan_proposals == 20  # ... and the count sees what it hid
    assert counts.fallbacks == 20  # every step came from a fallback (LQR: no accepted plan to shift)


def test_a_controller_that_plans_outside_the_bounds_is_counted_and_clipped():
    ctrl = _controller()
    N = ctrl.task.horizon
    ctrl._solve = lambda x: Plan(u=np.full((N, 1), 50.0), x=None, status="solved", success=True)
    counts = probe_controller(ctrl)
    res = _run(ctrl)
    count_interventions(counts, res)
    _assert_applied_inputs_are_safe(res, ctrl.task)
    assert counts.out_of_bounds_proposals == 20 and counts.clipped == 20
    assert np.allclose(res.u, ctrl.task.u_max)


def test_a_solver_that_raises_is_counted():
    ctrl = _controller()

    def boom(x):
        raise np.linalg.LinAlgError("singular")
    ctrl._solve = boom
    counts = probe_controller(ctrl)
    res = _run(ctrl, n=5)
    count_interventions(counts, res)
    _assert_applied_inputs_are_safe(res, ctrl.task)
    assert counts.solver_exceptions == 5 and counts.fallbacks == 5


def test_an_lqr_saturating_is_an_intervention_not_a_defect():
    ctrl = _controller("cart", "lqr")  # from rest to 29 m: the LQR asks for far more than 10 N
    counts = probe_controller(ctrl)
    _run(ctrl, n=10)
    assert counts.out_of_bounds_proposals == 0 and counts.clipped > 0


def test_the_verdict_fails_on_a_sound_models_bad_proposal_or_an_unexplained_build_error():
    base = StressResult(steps=10, episodes=1, nan_actions=0, out_of_bounds_actions=0, fallback_steps=0,
                        failed_solves=0, terminated_episodes=0, wall_time=0.1, per_combination={})
    assert base.ok and "PASS" in base.summary()
    broken = dataclasses.replace(base, nan_proposals=4)  # on a deliberately broken model: expected
    assert broken.ok
    sound = dataclasses.replace(base, nan_proposals=4, sound_bad_proposals=4)
    assert not sound.ok and "sound model proposed NaN" in sound.summary()
    assert not dataclasses.replace(base, build_errors=1).ok
    assert not dataclasses.replace(base, nan_actions=1).ok


def test_a_reduced_stress_run_counts_sound_and_broken_models_apart(monkeypatch):
    """The counts of a run add up per combination, the broken models' apart; the applied inputs stay safe.

    The pool keeps the true model and the broken ones (the identified models take long to fit)."""
    def fast_pool(plant, rng):
        return {"true": ic.identify("true", plant=plant), **stress.broken_models(plant)}
    monkeypatch.setattr(stress, "_model_pool", fast_pool)
    res = stress.run_stress(StressConfig(total_steps=400, episode_steps=20, seed=3))
    assert res.nan_actions == 0 and res.out_of_bounds_actions == 0
    broken = {k: v for k, v in res.per_combination.items() if k.split("/")[1] in stress.BROKEN_MODELS
              and "episodes" in v}
    assert broken, "the draw should include a broken model"
    # the safety layer worked on the broken models (a wrong-signed model's inputs hit the bounds)
    assert sum(v["fallbacks"] + v["clipped"] for v in broken.values()) > 0
    assert res.clipped_steps == sum(v.get("clipped", 0) for v in res.per_combination.values())
    total_bad = res.nan_proposals + res.out_of_bounds_proposals + res.solver_exceptions
    assert total_bad >= sum(v["proposed_bad"] for v in broken.values())
    assert total_bad - res.sound_bad_proposals == sum(v["proposed_bad"] for v in broken.values())
    assert "bad proposals" in res.summary()


def test_the_draw_takes_its_plants_from_the_configured_tasks_and_starts_where_the_plant_runs():
    from idcontrol.errors import ConfigError, UnknownNameError
    with pytest.raises(UnknownNameError, match="unknown task 'cartt'"):
        StressConfig(tasks=["cartt"])
    with pytest.raises(ConfigError, match="tasks: expected a non-empty list"):
        StressConfig(tasks=[])
    env = ic.make_env("pendulum")
    task = ic.control.TASKS["pendulum_hard"]()              # 0.3 rad: a 30 % move of 0.42 rad may pass 0.419
    rng = np.random.default_rng(0)
    starts = np.array([stress.random_start(env, task, rng) for _ in range(200)])
    assert not any(env.unwrapped.terminates(x) for x in starts)
    assert np.all(np.abs(starts - task.x0) <= 0.3 * ic.envs.plant_spec("pendulum").state_scale(4) + 1e-12)
    assert np.ptp(starts[:, 2]) > 0.1                          # it still moves the start about
