"""The scenario base: one Result of rows and findings for every scenario, the plant facts it reads, and the
benchmark's executors for the scenarios whose runs are independent."""

from __future__ import annotations

import ast
import json
import math
import operator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from idcontrol.benchmark.executors import map_jobs
from idcontrol.control import TASKS
from idcontrol.envs import PLANT_SPECS
from idcontrol.scenarios import SCENARIOS, scenario_module
from idcontrol.scenarios._sweep import Summary
from idcontrol.scenarios.base import Result, Row, plant_of, state_scales, task_start

PACKAGE = Path(__file__).resolve().parents[1] / "idcontrol" / "scenarios"


@dataclass(frozen=True)
class _Config:
    seeds: int = 2


@dataclass(frozen=True)
class _Row(Row):
    KEY = ("identifier", "controller")
    OMIT_NONE = True

    identifier: str
    controller: str
    summary: Summary | None = None
    error: str | None = None


@dataclass(frozen=True)
class _Findings:
    breaks: tuple
    ok: bool = True


def _summary(ratio):
    return Summary(n=2, median_ratio=ratio, p25=ratio, p75=ratio, success_pct=100.0, failed=0, violations=0.0)


def test_a_result_writes_its_rows_and_findings_and_prints_its_table(tmp_path):
    rows = (_Row("dmdc", "mpc", _summary(1.25)), _Row("sindyc", "mpc", error="skipped: no"))
    res = Result("toy", _Config(), rows, _Findings(breaks=("dmdc + mpc: holds",)), wall_time=1.5,
                 header="toy: a header", columns=(("identifier", "model"), ("median_ratio", "median cost ratio")),
                 footer="a footer", artifacts={"runs": {"dmdc": "a closed loop"}})
    doc = res.to_dict()
    # a nested Summary is flattened into its row; a None field of an OMIT_NONE row is left out
    assert doc["rows"][0]["median_ratio"] == 1.25 and doc["rows"][0]["n"] == 2 and "error" not in doc["rows"][0]
    assert doc["rows"][1] == {"identifier": "sindyc", "controller": "mpc", "error": "skipped: no"}
    assert doc["config"] == {"seeds": 2} and doc["breaks"] == ["dmdc + mpc: holds"] and doc["wall_time"] == 1.5
    # the findings and the artifacts read as attributes; a row reads as the dict it is written as
    assert res.breaks == ("dmdc + mpc: holds",) and res.runs == {"dmdc": "a closed loop"} and res.ok
    assert res.row("sindyc")["error"] == "skipped: no" and "error" not in res.row("dmdc", "mpc")
    with pytest.raises(KeyError):
        res.row("mlp")
    with pytest.raises(AttributeError, match="has no 'nothing'"):
        res.nothing
    text = res.summary()
    assert text.startswith("toy: a header\n\n| model") and "1.25" in text and text.endswith("a footer")
    drawn = []
    res.write(tmp_path / "out", {"toy.png": lambda: drawn.append(1)})      # a drawing that returns no figure
    assert drawn == [1] and not (tmp_path / "out" / "toy.png").exists()
    assert json.loads((tmp_path / "out" / "results.json").read_text()) == json.loads(json.dumps(doc))
    assert res.write(None) is None
    assert not Result("toy", _Config(), findings=_Findings(breaks=(), ok=False)).ok


def test_the_plant_facts_of_a_scenario_are_its_plants_spec():
    for name, spec in PLANT_SPECS.items():
        for task in spec.tasks:
            x0 = TASKS[task]().x0
            assert plant_of(task) == name and task_start(task) == (None if x0 is None else tuple(x0))
        if spec.state_scales is not None:
            np.testing.assert_array_equal(state_scales(name), spec.state_scales)
    assert task_start("pendulum", [0.0, 0.0, 0.2, 0.0]) == (0.0, 0.0, 0.2, 0.0)    # the config's own start wins


def test_map_jobs_returns_in_order_on_worker_processes_and_raises_a_jobs_error():
    jobs = [(i, 3) for i in range(5)]
    assert map_jobs(operator.pow, jobs, workers=2) == [i ** 3 for i in range(5)]
    assert map_jobs(operator.pow, jobs, workers=1) == [i ** 3 for i in range(5)]
    with pytest.raises(ZeroDivisionError):
        map_jobs(operator.truediv, [(1, 1), (1, 0)], workers=2)
    assert math.isclose(map_jobs(math.hypot, [(3.0, 4.0)])[0], 5.0) and map_jobs(math.hypot, []) == []


def test_no_scenario_starts_processes_of_its_own_or_keeps_a_results_class_or_a_table_of_plant_facts():
    for path in sorted(PACKAGE.glob("*.py")):
        if path.name == "stress.py":
            continue
        tree = ast.parse(path.read_text())
        imported = {a.name for n in ast.walk(tree) if isinstance(n, (ast.Import, ast.ImportFrom)) for a in n.names}
        assert not imported & {"ProcessPoolExecutor", "Pool", "multiprocessing"}, path.name
        assert not imported & {"STATE_SCALES", "TASK_X0"}, path.name
        classes = {n.name for n in tree.body if isinstance(n, ast.ClassDef)}
        assert path.name == "base.py" or "Result" not in classes, path.name
    for name in SCENARIOS:
        if name != "stress":
            assert scenario_module(name).Result is Result, name
