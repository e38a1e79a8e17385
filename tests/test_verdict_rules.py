"""The verdict module: one success rule, one cost ratio, the reasons with their counts, ranking and "told apart".

The rules are checked on made-up metrics at their edges, and on real closed loops whose
solver is starved (OSQP with one iteration a solve: every step falls back), through a
benchmark store and its report.
"""

from __future__ import annotations

import dataclasses
import json
import math
import warnings
from pathlib import Path

import numpy as np
import pytest
from _markdown import md_tables

import idcontrol as ic
from idcontrol import verdict
from idcontrol.benchmark import RESULTS_FILE, ResultStore, compute_cell
from idcontrol.benchmark.compute import OracleSummary
from idcontrol.benchmark.grid import Cell
from idcontrol.benchmark.store import save_arrays
from idcontrol.experiment import Experiment
from idcontrol.report import write_report
from idcontrol.report.document import _headline
from idcontrol.report.tables import LeaderboardRow
from idcontrol.results import CellResult, ResultsError, read_results

OLD_ROWS = Path(__file__).resolve().parent / "data" / "results_before_schema.jsonl"
_, _CELL, _FAILED = read_results(OLD_ROWS).values()
#: OSQP stopped after one iteration: no solve converges, every input comes from a fallback
STARVED = {"qp_solver": "osqp", "max_iter": 1}


def _metrics(**changes):
    return dataclasses.replace(_CELL.metrics, **changes)


# --- the success rule, at its edges ---------------------------------------------------------------------

def test_a_run_on_its_fallback_for_more_than_5_percent_of_its_steps_is_not_a_success():
    at_limit = verdict.judge(_metrics(n_steps=200, n_fallbacks=10))
    assert at_limit.success and at_limit.fallback_share == pytest.approx(0.05)
    over = verdict.judge(_metrics(n_steps=200, n_fallbacks=11, solver="osqp",
                                  failed_statuses={"primal infeasible": 11}))
    assert not over.success and over.reasons == ("fallback",)
    heavy = verdict.judge(_metrics(n_steps=200, n_fallbacks=154, solver="osqp",
                                   failed_statuses={"primal infeasible": 154}))
    assert verdict.why_not(heavy) == "ran on its fallback in 154 of 200 steps (osqp: primal infeasible x154)"


@pytest.mark.parametrize("changes, kinds", [
    ({}, ()),
    ({"terminated": True}, ("terminated",)),
    ({"terminated": True, "rule_passed": False}, ("left_track",)),
    ({"cost": math.inf}, ("cost",)),
    ({"n_invalid_actions": 2}, ("invalid_input",)),
    ({"max_violation": 2 * verdict.VIOLATION_TOL}, ("bound",)),
    ({"max_violation": verdict.VIOLATION_TOL}, ()),
    ({"rule_passed": False, "time_to_upright": None}, ("never_upright",)),
    ({"rule_passed": False, "time_to_upright": 6.0, "max_violation": 0.5}, ("upright_late", "bound")),
    ({"rule_passed": True, "time_to_upright": 3.0}, ()),
])
def test_each_rule_fails_the_run_for_its_own_reason(changes, kinds):
    v = verdict.judge(_metrics(**changes))
    assert v.reasons == kinds and v.success == (not kinds)


def test_the_closed_loop_metrics_carry_the_solver_and_its_statuses_and_their_success_is_the_verdict():
    task = ic.control.TASKS["cart"]()
    model = ic.identify("true", plant="cart")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        starved = ic.run_closed_loop(ic.make_env("cart"), ic.make_controller("mpc", model, task, **STARVED), task,
                                     n_steps=40)
        nominal = ic.run_closed_loop(ic.make_env("cart"), ic.make_controller("mpc", model, task, qp_solver="osqp"),
                                     task, n_steps=40)
    m = starved.metrics
    assert m.solver == "osqp" and m.n_fallbacks == 40 == m.n_solver_failures
    # the statuses are OSQP's own words, one per failed step
    statuses = [i.status for i in starved.step_info if not i.success]
    assert m.failed_statuses == {"osqp: maximum iterations reached": 40} and len(statuses) == 40
    assert not m.success and m.success == verdict.judge(m).success
    assert not m.terminated and m.max_violation <= verdict.VIOLATION_TOL     # the backup LQR did the work
    assert nominal.metrics.success and nominal.metrics.failed_statuses == {} and nominal.metrics.n_fallbacks == 0
    # the cost ratio is the verdict's, through the closed loop's
    assert ic.closed_loop.cost_ratio(starved, nominal) == verdict.cost_ratio(m.cost, False, nominal.cost, False)


def test_the_cost_ratio_has_one_definition():
    assert verdict.cost_ratio(12.0, False, 10.0, False) == pytest.approx(1.2)
    assert verdict.cost_ratio(1.0, True, 10.0, False) == math.inf           # a fall is never cheap
    assert verdict.cost_ratio(1.0, True, 10.0, True) == pytest.approx(0.1)  # both fell: the costs compare
    assert verdict.cost_ratio(0.0, False, 0.0, False) == 1.0
    assert verdict.cost_ratio(1.0, False, 0.0, False) == math.inf
    assert math.isnan(verdict.cost_ratio(1.0, False, math.nan, False))
    assert verdict.ranking_ratio(False, 1.0) == math.inf and math.isnan(verdict.ranking_ratio(True, None))


# --- told apart --------------------------------------------------------------------------------------------

def _board_row(ident, p25, med, p75):
    return LeaderboardRow(identifier=ident, controller="mpc", n=5, median_ratio=med, ratio_p25=p25, ratio_p75=p75,
                          success_rate=1.0, violations=0.0, solve_p50_ms=1.0, solve_p95_ms=1.0, fit_ms=1.0,
                          n_failed=0, successes=(True,) * 5)


def test_two_rows_are_told_apart_only_beyond_their_spread_and_the_oracles_horizon_error():
    first, second = _board_row("dmdc", 1.0000, 1.0005, 1.0010), _board_row("sindyc", 1.0015, 1.0023, 1.0030)
    # apart by their spread, but the 0.23 % gap is inside a 0.3 % horizon error: not told apart
    assert verdict.told_apart(first, second, None).apart
    inside = verdict.told_apart(first, second, 0.003)
    assert inside.beyond_spread and not inside.beyond_horizon and not inside.apart
    assert verdict.told_apart(first, second, 0.001).apart
    text = _headline("pendulum_tracking", "nominal", [first, second], "", horizon={"mpc": 0.003})
    assert "is within the oracle's horizon error (0.3 %): the two are not told apart" in text
    text = _headline("pendulum_tracking", "nominal", [first, second], "")
    assert "by more than their spread over seeds (no horizon check: the oracle's own error is not known)" in text
    overlap = _board_row("edmdc", 1.0008, 1.0012, 1.0020)
    assert not verdict.told_apart(first, overlap, 0.0).apart


def test_horizon_errors_come_from_the_horizon_check_rows():
    oracle = dataclasses.replace(_CELL, key="o", role="oracle", oracle_key=None, cost=100.0, terminated=False)
    check = dataclasses.replace(_CELL, key="h", role="horizon_check", oracle_key="o", cost=99.5, terminated=False)
    fell = dataclasses.replace(check, key="h2", terminated=True)
    errors = verdict.horizon_errors([check], [oracle])
    assert errors == {(oracle.task, oracle.controller): pytest.approx(0.005)}
    assert verdict.horizon_errors([fell], [oracle]) == {(oracle.task, oracle.controller): None}


# --- stored with each row, read back, judged from old rows -------------------------------------------------

def test_the_verdict_is_stored_with_the_row_and_a_bad_one_is_refused_naming_the_field():
    v = verdict.judge(_metrics(n_steps=200, n_fallbacks=30, solver="daqp", failed_statuses={"cycling": 30}),
                      cost_ratio=1.3)
    row = dataclasses.replace(_CELL, verdict=v)
    again = CellResult.from_dict(json.loads(row.to_json()))
    assert again.verdict == v and again.judged is again.verdict and not again.success
    doc = json.loads(row.to_json())
    doc["verdict"]["reasons"] = ["unlucky"]
    with pytest.raises(ResultsError, match=r"row: verdict: .*expected kinds from .*received 'unlucky'"):
        CellResult.from_dict(doc)
    doc["verdict"] = {**json.loads(row.to_json())["verdict"], "failed_statuses": {"cycling": "30"}}
    with pytest.raises(ResultsError, match=r"verdict\.failed_statuses\.cycling: expected an int"):
        CellResult.from_dict(doc)


def test_a_row_written_before_rows_stored_a_verdict_is_judged_from_its_stored_metrics():
    assert _CELL.verdict is None and _CELL.judged.judged == verdict.JUDGED_FROM_METRICS and _CELL.success
    # its stored success stands for the task's rules of its time; the fallback rule applies to its counts
    heavy = dataclasses.replace(_CELL, metrics=_metrics(n_fallbacks=30))
    assert not heavy.success and verdict.why_not(heavy.judged) == "ran on its fallback in 30 of 60 steps"
    assert _FAILED.judged.reasons == ("error",) and not _FAILED.success


# --- a benchmark store with a fallback-heavy cell, and its report ----------------------------------------

@pytest.fixture(scope="module")
def starved_store(tmp_path_factory):
    """A store of the cart: the oracle, DMDc + MPC, and DMDc + MPC with a starved OSQP (the fallback-heavy cell)."""
    base = tmp_path_factory.mktemp("starved")
    exp = Experiment(plant="cart", task="cart", identifier="dmdc", controller="mpc", n_train=200, n_steps=60,
                     controller_options={"qp_solver": "osqp"})
    oracle_exp = exp.oracle()
    store = ResultStore(base / RESULTS_FILE)
    oracle = compute_cell(Cell(oracle_exp.key(), oracle_exp, "oracle", ""), None, False, True)
    summary = OracleSummary(cost=oracle.result.cost, terminated=oracle.result.terminated)
    rows = [oracle]
    for cond, e in (("nominal", exp), ("starved", dataclasses.replace(exp, controller_options=STARVED))):
        rows.append(compute_cell(Cell(e.key(), e, "cell", cond, oracle_exp.key()), summary, False, True))
    for computed in rows:
        save_arrays(base / "trajectories" / f"{computed.result.key}.npz", computed.arrays)
        store.append(dataclasses.replace(computed.result, trajectory=f"trajectories/{computed.result.key}.npz"))
    return base, [c.result for c in rows]


def test_a_fallback_heavy_cell_is_stored_as_no_success_with_the_solvers_status(starved_store):
    base, (oracle, good, starved) = starved_store
    stored = read_results(base / RESULTS_FILE)
    row = stored[starved.key]
    assert row.verdict is not None and row.verdict == starved.verdict       # stored at compute time, read back
    assert not row.success and row.judged.reasons == ("fallback",)
    assert row.judged.fallback_share == 1.0 and row.judged.failed_statuses == {"osqp: maximum iterations reached": 60}
    assert np.isfinite(row.cost_ratio)                 # it keeps its ratio: the backup LQR carried it
    assert stored[good.key].success and stored[good.key].judged.n_fallbacks == 0


def test_the_report_shows_the_fallback_share_and_the_solvers_status(starved_store):
    base, (oracle, good, starved) = starved_store
    md = write_report(base).markdown.read_text()
    html = (base / "report.html").read_text()
    boards = [t for t in md_tables(md) if t[0][0] == "identifier" and "fallback steps" in t[0]]
    dmdc = [dict(zip(t[0], line)) for t in boards for line in t[1:] if line[0] == "dmdc"]
    nominal, heavy = sorted(dmdc, key=lambda line: line["fallback steps"])   # one leaderboard per condition
    assert nominal["fallback steps"] == "0 %" and nominal["rank"] == "1"
    assert heavy["fallback steps"] == "100 % / 100 %" and heavy["rank"] == "not ranked" and heavy["success"] == "0 %"
    assert heavy["why not"] == ("ran on its fallback in more than 5 % of its steps "
                                "(1/1; osqp: maximum iterations reached x60)")
    headline = next(ln for ln in md.splitlines() if ln.startswith("- **cart, starved**"))
    assert "not ranked" in headline and "dmdc + mpc: ran on its fallback" in headline
    fallback_table = next(t for t in md_tables(md) if "fallback steps by seed" in t[0])
    assert len(fallback_table) == 2 and fallback_table[1][:4] == ["cart", "starved", "dmdc", "mpc"]
    assert fallback_table[1][4:] == ["0: 60/60", "1 of 1", "osqp: maximum iterations reached x60"]
    assert "osqp: maximum iterations reached x60" in html and "fallback steps" in html
    assert "judged from their stored metrics" not in md       # every row carries its verdict
