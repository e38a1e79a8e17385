"""The results schema: CellResult rows written by the benchmark, read back (and checked) by the report."""

import ast
import dataclasses
import json
import math
from pathlib import Path

import pytest

from idcontrol.benchmark import BenchmarkConfig, default_config, expand_grid
from idcontrol.benchmark.grid import Cell
from idcontrol.benchmark.record import (
    GRID_SETTINGS,
    RUN_FILE,
    GridEntry,
    GridSummary,
    RunRecord,
    load_results,
    read_run,
)
from idcontrol.closed_loop import ClosedLoopMetrics
from idcontrol.results import RESULTS_FILE, CellResult, ResultsError, SolveTimeStats, read_results, to_json_value

HERE = Path(__file__).resolve().parent
PACKAGE = HERE.parent / "idcontrol"
#: rows written by the benchmark before the results schema existed: an oracle, a cell, a failed cell
OLD_ROWS = HERE / "data" / "results_before_schema.jsonl"


def _docs() -> list[dict]:
    return [json.loads(line) for line in OLD_ROWS.read_text().splitlines()]


def test_rows_written_before_the_schema_load_and_are_written_back_unchanged():
    rows = list(read_results(OLD_ROWS).values())
    assert [(r.role, r.status) for r in rows] == [("oracle", "ok"), ("cell", "ok"), ("cell", "failed")]
    oracle, cell, failed = rows
    assert cell.experiment.identifier == "dmdc" and cell.plant == "cart" and cell.oracle_key == oracle.key
    assert cell.metrics.n_steps == 60 and cell.solve_time.n == 60 and cell.scores.horizons == (1, 5, 10, 25, 50)
    assert failed.cost is None and failed.metrics is None and "svd_rnak" in failed.error
    for doc, row in zip(_docs(), rows):
        again = json.loads(row.to_json())
        # every old field written back as it was; metrics added since (with defaults) are written at their defaults
        assert {k: again[k] for k in doc if k != "metrics"} == {k: v for k, v in doc.items() if k != "metrics"}
        if doc.get("metrics") is not None:
            old_m, new_m = doc["metrics"], again["metrics"]
            assert {k: new_m[k] for k in old_m} == old_m
            defaults = {f.name: f.default if f.default is not dataclasses.MISSING else f.default_factory()
                        for f in dataclasses.fields(ClosedLoopMetrics)
                        if f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING}
            assert set(new_m) - set(old_m) <= set(defaults)
            assert all(new_m[k] == defaults[k] for k in set(new_m) - set(old_m))
        # the fields an old row left out (a failed row has no cost, no estimator) are written empty
        assert all(again[k] in (None, [], {}) for k in set(again) - set(doc))
        assert CellResult.from_dict(again) == row


def test_non_finite_numbers_are_strict_json_and_read_back():
    _, cell, _ = read_results(OLD_ROWS).values()
    row = dataclasses.replace(cell, cost_ratio=math.inf, oracle_cost=math.nan,
                              metrics=dataclasses.replace(cell.metrics, rmse=(math.nan, 1.0, -math.inf, 0.0)))
    text = row.to_json()
    assert "Infinity" not in text and "NaN" not in text
    back = CellResult.from_dict(json.loads(text))
    assert back.cost_ratio == math.inf and math.isnan(back.oracle_cost)
    assert math.isnan(back.metrics.rmse[0]) and back.metrics.rmse[1:] == (1.0, -math.inf, 0.0)


def _broken(change) -> dict:
    doc = _docs()[1]
    change(doc)
    return doc


@pytest.mark.parametrize("change, message", [
    (lambda d: d.pop("seed"), r"seed: missing field"),
    (lambda d: d.pop("key"), r"key: missing field"),
    (lambda d: d.update(cost="cheap"), r"cost: expected a number .*received 'cheap'"),
    (lambda d: d.update(terminated=0), r"terminated: expected true or false, received 0"),
    (lambda d: d.update(colour="red"), r"colour: unknown field"),
    (lambda d: d.update(status="done"), r"status: expected one of \['ok', 'failed'\], received 'done'"),
    (lambda d: d.update(role="judge"), r"role: expected one of"),
    (lambda d: d.pop("metrics"), r"metrics: missing field \(a row with status 'ok' has it\)"),
    (lambda d: d["metrics"].pop("success"), r"metrics\.success: missing field"),
    (lambda d: d["metrics"].update(n_violations=1.5), r"metrics\.n_violations: expected an int, received 1\.5"),
    (lambda d: d["solve_time"].update(p50=None), r"solve_time\.p50: expected a number"),
    (lambda d: d["scores"]["one_step_nrmse_per_state"].pop("position"), r"scores\.one_step_nrmse_per_state: expected a "
                                                                 r"table with one number per state"),
    (lambda d: d["scores"]["k_step_nrmse"].pop("25"), r"scores\.k_step_nrmse: expected a table with one entry"),
    (lambda d: d.update(plant="kart"), r"the cell's experiment is not valid: .*kart"),
    (lambda d: d.update(warnings=[1]), r"warnings\[0\]: expected a str, received 1"),
])
def test_a_row_that_breaks_the_schema_is_refused_naming_the_field(change, message):
    with pytest.raises(ResultsError, match=r"^results\.jsonl:7: " + message):
        CellResult.from_dict(_broken(change), where="results.jsonl:7")


def test_a_cell_result_is_checked_when_made_too():
    _, cell, _ = read_results(OLD_ROWS).values()
    with pytest.raises(ResultsError, match="metrics: expected a value in a row with status 'ok'"):
        dataclasses.replace(cell, metrics=None)
    with pytest.raises(ResultsError, match="role"):
        dataclasses.replace(cell, role="judge")


def test_a_store_skips_a_torn_line_but_refuses_a_broken_row_naming_its_line(tmp_path):
    lines = OLD_ROWS.read_text().splitlines()
    store = tmp_path / RESULTS_FILE
    store.write_text("\n".join(lines) + "\n" + lines[1][:40])  # the last line cut by a kill
    assert len(read_results(store)) == 3
    doc = json.loads(lines[2])
    doc["fit_time"] = "slow"
    store.write_text("\n".join([lines[0], lines[1], json.dumps(doc)]) + "\n")
    with pytest.raises(ResultsError, match=rf"{RESULTS_FILE}:3: fit_time: expected a number"):
        read_results(store)


def test_load_results_keeps_the_grid_of_run_json_in_its_order_and_labels(tmp_path):
    oracle, cell, failed = read_results(OLD_ROWS).values()
    (tmp_path / RESULTS_FILE).write_text(OLD_ROWS.read_text())
    record = RunRecord(status="complete", cells=(GridEntry(failed.key, "cell", "renamed", oracle.key),
                                                 GridEntry(oracle.key, "oracle", "")))
    (tmp_path / RUN_FILE).write_text(json.dumps(record.to_dict()))
    rows = load_results(tmp_path)
    assert [r.key for r in rows] == [failed.key, oracle.key] and rows[0].condition == "renamed"
    assert len(load_results(tmp_path, grid_only=False)) == 3
    assert read_run(tmp_path) == record
    bad = record.to_dict() | {"workers": "two"}
    (tmp_path / RUN_FILE).write_text(json.dumps(bad))
    with pytest.raises(ResultsError, match=r"run\.json: workers: expected an int, received 'two'"):
        load_results(tmp_path)


def test_solve_time_stats_of_no_steps_and_of_some():
    assert SolveTimeStats.from_times([], 0.02) == SolveTimeStats(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0, 0.02)
    st = SolveTimeStats.from_times([0.001, 0.003, 0.002], 0.02)
    assert st.p50 == 0.002 and st.max == 0.003 and st.n == 3 and st.mean == pytest.approx(0.002)


def _imports(module_dir: Path) -> set[str]:
    """The idcontrol modules imported by the files of a folder (or by one file), resolved to absolute names."""
    files = [module_dir] if module_dir.suffix == ".py" else sorted(module_dir.glob("*.py"))
    out = set()
    for path in files:
        # the package a relative import starts from: the folder of the file (``__init__.py`` included)
        package = ".".join(path.relative_to(PACKAGE.parent).parts[:-1])
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                base = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                name = f"{base}.{node.module}" if node.level and node.module else (node.module or base)
                out.add(name)
                out.update(f"{name}.{a.name}" for a in node.names)
            elif isinstance(node, ast.Import):
                out.update(a.name for a in node.names)
    return {n for n in out if n.startswith("idcontrol")}


def test_the_benchmark_never_imports_the_report_which_reads_only_its_record_and_results_imports_neither():
    bench, report, results = (_imports(PACKAGE / "benchmark"), _imports(PACKAGE / "report"),
                              _imports(PACKAGE / "results"))
    assert "idcontrol.results" in bench and "idcontrol.results" in report  # both use the one schema
    assert not any(n.startswith("idcontrol.report") for n in bench), sorted(bench)
    # the report reads run.json and the rows through the benchmark's record, and never runs a cell
    assert "idcontrol.benchmark.record" in report
    assert all(n.startswith("idcontrol.benchmark.record") for n in report if n.startswith("idcontrol.benchmark")), \
        sorted(report)
    assert not any(n.startswith(("idcontrol.report", "idcontrol.benchmark", "idcontrol.scenarios")) for n in results)


def test_a_grid_entry_is_a_cell_without_its_experiment():
    cells = expand_grid(default_config(smoke=True)).all
    names = [f.name for f in dataclasses.fields(Cell) if f.name != "experiment"]
    assert [f.name for f in dataclasses.fields(GridEntry)] == names
    for cell in cells:
        entry = GridEntry.of(cell)
        assert all(getattr(entry, name) == getattr(cell, name) for name in names)
    # the record of a grid is written and read back, every entry checked against the cell's types
    record = RunRecord(status="complete", cells=tuple(GridEntry.of(c) for c in cells))
    assert RunRecord.from_dict(json.loads(json.dumps(record.to_dict()))) == record
    assert GridEntry("k", "oracle", "").oracle_key is None
    with pytest.raises(ResultsError, match=r"run\.json: cells\[0\]\.role: expected a str, received 1"):
        RunRecord.from_dict({"cells": [{"key": "k", "role": 1, "condition": ""}]})


def test_the_grid_summary_reads_fields_of_the_benchmark_config():
    config = {f.name for f in dataclasses.fields(BenchmarkConfig)}
    axes = {f.name for f in dataclasses.fields(GridSummary)} - {"settings"}
    assert axes <= config and set(GRID_SETTINGS) <= config
    smoke = default_config(smoke=True)
    summary = GridSummary.from_config(to_json_value(dataclasses.asdict(smoke)), "run.json")   # as run.json has it
    assert summary.plants == tuple(smoke.plants)
    assert summary.condition_names == tuple(c["name"] for c in smoke.conditions)
