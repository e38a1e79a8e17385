"""Issue 14's verdict: tracking presets that see model errors, rulers, a near-optimal oracle, honest ranking."""

import dataclasses
import math
import warnings
from pathlib import Path

import numpy as np
import pytest

import idcontrol as ic
from idcontrol.benchmark import load_results
from idcontrol.errors import DataError
from idcontrol.experiment import Experiment, identifier_label, make_task, run_experiment
from idcontrol.report.document import _headline
from idcontrol.report.tables import best_rows, leaderboard
from idcontrol.results import closed_loop_group, read_results, with_absolute_ratios
from idcontrol.verdict import told_apart

OLD_ROWS = Path(__file__).resolve().parent / "data" / "results_before_schema.jsonl"
_, _CELL, _FAILED = read_results(OLD_ROWS).values()


# --- rulers ------------------------------------------------------------------------------------------

def test_a_ruler_is_the_true_model_with_the_wrong_parameter():
    from_env = ic.identify("true", plant=ic.make_env("cart", mass=1.3))
    scaled = ic.identify("true", plant="cart", param_scale={"mass": 1.3})
    set_ = ic.identify("true", plant="cart", plant_params={"mass": 1.3})
    nominal = ic.identify("true", plant="cart")
    assert from_env.params.mass == pytest.approx(1.3) and scaled.params.mass == pytest.approx(1.3)
    x, u = np.array([[0.5, -1.0]]), np.array([[4.0]])
    assert np.allclose(from_env.predict(x, u), scaled.predict(x, u))
    assert np.allclose(set_.predict(x, u), scaled.predict(x, u))
    # the velocity step is dt F / m: the ruler's is the nominal one divided by 1.3
    dv = (scaled.predict(x, u) - nominal.predict(x, np.zeros((1, 1))))[0, 1]
    dv0 = (nominal.predict(x, u) - nominal.predict(x, np.zeros((1, 1))))[0, 1]
    assert dv == pytest.approx(dv0 / 1.3)
    # scaling applies to the plant it is given (the pendulum's cart mass)
    pend = ic.identify("true", plant=ic.make_env("pendulum", masscart=2.0), param_scale={"masscart": 0.7})
    assert pend.params.masscart == pytest.approx(1.4)
    with pytest.raises(DataError, match=r"expected a parameter of CartParams \(dt, mass.*received 'masscart'"):
        ic.identify("true", plant="cart", param_scale={"masscart": 1.3})
    with pytest.raises(DataError, match="param_scale: expected parameter name -> finite number > 0"):
        ic.identify("true", plant="cart", param_scale={"mass": -1.0})


def test_a_ruler_is_labelled_by_its_error_and_the_oracle_by_its_name():
    ruler = Experiment(identifier="true", identifier_options={"param_scale": {"mass": 1.3}})
    assert identifier_label(ruler) == "true (mass ×1.3)"
    assert identifier_label(Experiment(identifier="true")) == "true"
    assert identifier_label(Experiment(identifier="dmdc")) == "dmdc"
    assert identifier_label(Experiment(identifier="true", identifier_options={"plant_params": {"mass": 2}})) \
        == "true (mass = 2)"
    # its oracle is the true model itself, with the same controller
    assert ruler.oracle().identifier_options == {} and ruler.oracle().controller == ruler.controller


def _ratios(task, plant, controller, n_steps=200):
    """Cost ratios of the two rulers and of DMDc / SINDYc (500 clean samples, seed 0) on a task."""
    param = "mass" if plant == "cart" else "masscart"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        oracle = run_experiment(Experiment(plant=plant, task=task, identifier="true", controller=controller,
                                           n_steps=n_steps), evaluate=False, catch=False).result
        out = {}
        for f in (0.7, 1.3):
            r = run_experiment(Experiment(plant=plant, task=task, identifier="true", controller=controller,
                                          identifier_options={"param_scale": {param: f}}, n_steps=n_steps),
                               oracle=oracle, evaluate=False, catch=False)
            out[f] = r.cost_ratio
        for ident in ("dmdc", "sindyc"):
            r = run_experiment(Experiment(plant=plant, task=task, identifier=ident, controller=controller,
                                          n_steps=n_steps), oracle=oracle, evaluate=False, catch=False)
            out[ident] = r.cost_ratio
    return oracle, out


@pytest.mark.parametrize("task, plant", [("cart_tracking", "cart"), ("pendulum_tracking", "pendulum")])
def test_on_the_tracking_presets_a_30_percent_mass_error_costs_5_percent_and_good_models_stay_within_1(task, plant):
    oracle, r = _ratios(task, plant, "mpc")
    assert not oracle.terminated and oracle.metrics.n_violations == 0
    # the input does not saturate most of the time: the model's feed-forward decides the cost
    u_max = make_task(Experiment(plant=plant, task=task)).u_max[0]
    assert np.mean(np.abs(oracle.u[:, 0]) >= 0.99 * u_max) < 0.1
    assert r[0.7] >= 1.05 and r[1.3] >= 1.05, r
    assert abs(r["dmdc"] - 1) <= 0.01 and abs(r["sindyc"] - 1) <= 0.01, r


# --- a near-optimal oracle -----------------------------------------------------------------------------

# The swing-up is left out: a linear MPC cannot swing the pole up (its NMPC oracle's horizon check is the
# benchmark's, in scenarios/benchmark_swingup.toml; docs/swingup.md).  So is the arm: a linear MPC on its true
# model is linearised at one angle of a strongly nonlinear range; its oracle is NMPC (tests/test_arm.py).
@pytest.mark.parametrize("task", sorted(set(ic.control.TASKS) - {"pendulum_swingup", "arm_tracking"}))
def test_doubling_each_presets_horizon_changes_the_oracles_cost_by_less_than_1_percent(task):
    """MPC on the true model (the cheapest controller with a horizon), 200 steps, at N and 2N."""
    from idcontrol.envs.registry import TASK_PLANTS
    plant = TASK_PLANTS[task]
    exp = Experiment(plant=plant, task=task, identifier="true", controller="mpc", n_steps=200)
    horizon = make_task(exp).horizon
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        short = run_experiment(exp, evaluate=False, catch=False).result
        long = run_experiment(dataclasses.replace(exp, task_options={"horizon": 2 * horizon}), evaluate=False,
                              catch=False).result
    assert not short.terminated and not long.terminated
    assert abs(long.cost - short.cost) / short.cost < 0.01, (task, short.cost, long.cost)


# --- two ratios ------------------------------------------------------------------------------------------

def _oracle(key, controller, cost, *, success=True, seed=0):
    exp = dataclasses.replace(_CELL.experiment, identifier="true", identifier_options={}, controller=controller,
                              seed=seed)
    return dataclasses.replace(_CELL, key=key, role="oracle", condition="", oracle_key=None, experiment=exp,
                               cost=cost, cost_ratio=1.0, scores=None,
                               metrics=dataclasses.replace(_CELL.metrics, success=success))


def _cell(key, controller, cost, ratio, *, ident="dmdc", status="ok", success=True, seed=0, n_viol=0, opts=None):
    exp = dataclasses.replace(_CELL.experiment, identifier=ident, controller=controller, seed=seed,
                              identifier_options=opts or {})
    if status != "ok":
        return dataclasses.replace(_FAILED, key=key, condition="nominal", experiment=exp, error="boom")
    return dataclasses.replace(_CELL, key=key, condition="nominal", experiment=exp, cost=cost, cost_ratio=ratio,
                               metrics=dataclasses.replace(_CELL.metrics, success=success, n_violations=n_viol))


def test_every_cell_carries_a_ratio_to_its_kind_and_one_to_the_best_controller_on_the_true_model():
    rows = [_oracle("o-lqr", "lqr", 20.0), _oracle("o-mpc", "mpc", 10.0),
            _oracle("o-nmpc", "nmpc", 5.0, success=False),  # cheaper, but broke a bound: not the yardstick
            _cell("c1", "lqr", 22.0, 1.1), _cell("c2", "mpc", 12.0, 1.2), _cell("c3", "mpc", None, None, status="x"),
            _cell("c4", "mpc", 30.0, 3.0, seed=1)]  # another closed loop (seed): no oracle of its group
    out = {r.key: r for r in with_absolute_ratios(rows)}
    assert out["c1"].cost_ratio == 1.1 and out["c1"].absolute_ratio == pytest.approx(2.2)
    assert out["c2"].cost_ratio == 1.2 and out["c2"].absolute_ratio == pytest.approx(1.2)
    assert out["c1"].absolute_oracle == "mpc"
    assert math.isinf(out["c3"].absolute_ratio)  # a failed cell is never cheap
    assert out["c4"].absolute_ratio is None and out["c4"].absolute_oracle is None
    # the oracles themselves: kinds compared on the true model
    assert out["o-lqr"].absolute_ratio == pytest.approx(2.0) and out["o-mpc"].absolute_ratio == 1.0
    assert closed_loop_group(out["c4"].experiment) != closed_loop_group(out["c2"].experiment)


def test_load_results_fills_in_the_absolute_ratio():
    rows = load_results(OLD_ROWS)
    oracle, cell = rows[0], rows[1]
    assert oracle.role == "oracle" and cell.absolute_ratio == pytest.approx(cell.cost / oracle.cost)


# --- ranking rules ---------------------------------------------------------------------------------------

def test_only_rows_that_kept_every_bound_are_ranked_and_a_ratio_below_one_is_never_best():
    rows = ([_cell(f"a{i}", "mpc", 9.0, 0.95, ident="mlp", n_viol=3, success=False) for i in range(3)]
            + [_cell(f"b{i}", "mpc", 9.0, 0.97, ident="residual") for i in range(3)]  # kept bounds, still below 1
            + [_cell(f"c{i}", "mpc", 10.0, 1.001 + 0.001 * i, ident="sindyc") for i in range(3)]
            + [_cell(f"d{i}", "mpc", 10.0, 1.002 + 0.001 * i, ident="dmdc") for i in range(3)]
            + [_cell(f"e{i}", "mpc", 10.0, 1.2, ident="true", opts={"param_scale": {"mass": 1.3}}) for i in range(3)])
    board = leaderboard(rows, "cart", "nominal")
    by = {b.identifier: b for b in board}
    assert not by["mlp"].ranked and by["mlp"].below_one
    assert by["residual"].ranked and by["residual"].below_one
    assert by["true (mass ×1.3)"].ruler and not by["true (mass ×1.3)"].identified
    assert board[-1].identifier == "mlp"  # not ranked: after every ranked row, cheap as it is
    best = best_rows(board)
    assert [b.identifier for b in best] == ["sindyc", "dmdc"]  # neither the lucky ones nor the ruler
    assert not told_apart(best[0], best[1], None).apart  # IQRs 1.0015-1.0025 and 1.0025-1.0035 touch
    text = _headline("cart_tracking", "nominal", board, "")
    assert "best sindyc + mpc" in text and "not told apart" in text
    assert "below 1 (beat their oracle, never called best): residual + mpc 0.9700" in text
    assert "mlp + mpc 0.9500 with 3.00 violating steps" in text
    assert "rulers: true (mass ×1.3) + mpc 1.2000" in text
    far = [_cell(f"f{i}", "mpc", 10.0, 1.05 + 0.001 * i, ident="edmdc") for i in range(3)]
    board2 = leaderboard([r for r in rows if r.identifier == "sindyc"] + far, "cart", "nominal")
    assert told_apart(*best_rows(board2), None).apart
    assert "by more than their spread over seeds" in _headline("cart_tracking", "nominal", board2, "")
    # nothing ranked: the headline says so rather than naming a best
    bad = leaderboard(rows[:3], "cart", "nominal")
    assert "no identified model succeeded in every seed" in _headline("cart_tracking", "nominal", bad, "")


# --- the report of a grid with rulers ------------------------------------------------------------------

def test_a_grid_with_rulers_reports_what_a_known_error_costs_and_how_near_optimal_the_oracle_is(tmp_path):
    from idcontrol.benchmark import BenchmarkConfig, run_benchmark
    from idcontrol.config import from_mapping
    from idcontrol.report import write_report
    cfg = from_mapping(BenchmarkConfig, dict(
        plants=["cart"], tasks=["cart_tracking"], identifiers=["dmdc"], controllers=["mpc"], seeds=1,
        rulers={"cart": [{"mass": 0.7}, {"mass": 1.3}]}, check_horizon=True, evaluate=False,
        plant_options={"cart": {"n_steps": 200}}))
    run = run_benchmark(cfg, tmp_path, workers=1, executor="serial", progress=False, report=write_report)
    assert run.complete and run.n_cells == 5  # oracle, horizon check, dmdc, two rulers
    rows = load_results(tmp_path)
    rulers = {r.identifier_label: r for r in rows if r.is_ruler}
    assert set(rulers) == {"true (mass ×0.7)", "true (mass ×1.3)"}
    assert all(r.cost_ratio >= 1.05 and r.absolute_ratio == pytest.approx(r.cost_ratio) for r in rulers.values())
    md = run.report.markdown.read_text()
    headline = next(line for line in md.splitlines() if line.startswith("- **cart_tracking, nominal**"))
    assert "best dmdc + mpc" in headline
    assert "rulers: " in headline
    assert "true (mass ×0.7) + mpc 1.1" in headline and "true (mass ×1.3) + mpc 1.1" in headline
    assert "| true (mass ×1.3) | mpc | 1 |" in md
    check = next(r for r in rows if r.role == "horizon_check")
    oracle = next(r for r in rows if r.role == "oracle")
    change = abs(check.cost - oracle.cost) / oracle.cost
    assert change < 0.01 and f"{100 * change:.2g} % (N = 60 → 120)" in md


def test_the_grids_new_settings_are_validated_naming_the_field():
    from idcontrol.benchmark import BenchmarkConfig
    from idcontrol.config import from_mapping
    from idcontrol.errors import ConfigError
    cases = [(dict(rulers={"cart": [{"masscart": 1.3}]}), r"rulers\.cart: expected a parameter of CartParams"),
             (dict(rulers={"cart": [{"mass": 0}]}), r"rulers\.cart\.mass: expected a factor > 0, received 0"),
             (dict(rulers={"cart": []}), r"rulers\.cart: expected a non-empty list"),
             (dict(plants=["cart"], tasks=["pendulum_tracking"]),
              r"tasks: task 'pendulum_tracking' runs on plant 'pendulum': expected that plant in "
              r"BenchmarkConfig\.plants, received \['cart'\]"),
             (dict(tasks=["nope"]), r"tasks: unknown task 'nope'"),
             (dict(conditions=[{"name": "m", "mismatch": {"cart": {"mass": "x"}}}]),
              r"mismatch\.cart: expected a table of plant parameter = number"),
             (dict(check_horizon="yes"), r"check_horizon: expected bool, received .yes.")]
    for fields, message in cases:
        with pytest.raises(ConfigError, match=message):
            from_mapping(BenchmarkConfig, fields)
