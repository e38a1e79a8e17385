"""Benchmark grids: configuration, expansion, the store, resuming, executors."""

import dataclasses
import io
import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from idcontrol.benchmark import (
    RESULTS_FILE,
    BenchmarkConfig,
    ResultStore,
    default_config,
    expand_grid,
    load_results,
    run_benchmark,
)
from idcontrol.benchmark.progress import Progress
from idcontrol.config import from_mapping, load_config
from idcontrol.errors import ConfigError, OptionError
from idcontrol.experiment import make_task
from idcontrol.results import read_results

ROOT = Path(__file__).resolve().parents[1]
#: rows written by the benchmark before the results schema existed: an oracle, a cell, a failed cell
OLD_ROWS = Path(__file__).resolve().parent / "data" / "results_before_schema.jsonl"

# A grid small enough to run in a couple of seconds in this process.
TINY = dict(plants=["cart"], identifiers=["dmdc"], controllers=["lqr", "mpc"], seeds=2,
            conditions=[{"name": "nominal"}, {"name": "low-data", "n_train": 40}],
            plant_options={"cart": {"n_steps": 60}}, evaluate=False)


def tiny(**changes) -> BenchmarkConfig:
    return from_mapping(BenchmarkConfig, {**TINY, **changes})


def lines(path: Path) -> list[str]:
    return path.read_text().splitlines()


# --- configuration --------------------------------------------------------------------------------

@pytest.mark.parametrize("smoke, name", [(False, "benchmark_default.toml"), (True, "benchmark_smoke.toml")])
def test_scenario_files_are_the_built_in_grids(smoke, name):
    assert load_config(ROOT / "scenarios" / name, BenchmarkConfig) == default_config(smoke=smoke)


def test_default_grid_covers_what_the_issue_asks():
    """Issue 14's second edition: the tracking presets and the hard pendulum, four conditions, the rulers,
    at least 5 seeds, a horizon check per task and controller kind; and issue 17's swing-up."""
    cfg = default_config()
    grid = expand_grid(cfg)
    assert set(cfg.plants) == {"cart", "pendulum", "pendulum_swingup"}
    assert {"sindyc", "dmdc"} <= set(cfg.identifiers)
    assert len(cfg.seed_list) >= 5
    names = [c["name"] for c in cfg.conditions]
    assert {"nominal", "low-data", "noisy", "mismatch"} <= set(names)
    assert {c.experiment.task for c in grid.cells} == {"cart_tracking", "pendulum_tracking", "pendulum_hard",
                                                       "pendulum_swingup"}
    # the swing-up: every identifier under the real-time NMPC, nominal data from energy pumping
    swing = [c for c in grid.cells if c.experiment.task == "pendulum_swingup"]
    assert len(swing) == 5 * 3 and {c.condition for c in swing} == {"nominal"}
    assert {c.experiment.identifier for c in swing} == {"sindyc", "dmdc", "edmdc"}
    for c in swing:
        e = c.experiment
        assert (e.plant, e.controller, e.signal, e.n_train, e.n_steps) == ("pendulum_swingup", "nmpc",
                                                                           "energy_pumping", 1000, 350)
        assert e.controller_options == {"solver": "rti", "stage_steps": 2, "horizon": 60, "max_iter": 1000}
        if e.identifier == "sindyc":
            assert e.identifier_options["denominator"] == "circle"
    tasks = {"cart_tracking", "pendulum_tracking", "pendulum_hard"}
    # every task has both rulers (cart mass x0.7 and x1.3) with every controller it runs, nominal and mismatch
    for task in tasks:
        ctrls = {c.experiment.controller for c in grid.cells if c.experiment.task == task}
        rulers = {(c.experiment.controller, c.condition, json.dumps(c.experiment.identifier_options, sort_keys=True))
                  for c in grid.cells if c.experiment.task == task and c.experiment.identifier == "true"}
        param = "mass" if task.startswith("cart") else "masscart"
        for ctrl in ctrls:
            for cond in ("nominal", "mismatch"):
                for f in (0.7, 1.3):
                    assert (ctrl, cond, json.dumps({"param_scale": {param: f}})) in rulers, (task, ctrl, cond, f)
        # identified models in every condition (offset-free control only on the tracking tasks)
        expected = set(names) - ({"mismatch + offset-free"} if task == "pendulum_hard" else set())
        for ident in ("sindyc", "dmdc"):
            assert {c.condition for c in grid.cells if c.experiment.task == task and c.experiment.identifier == ident
                    } == expected
    # a ruler is compared with the same controller kind on the true model, not with itself
    ruler = next(c for c in grid.cells if c.experiment.identifier == "true")
    oracle = next(o for o in grid.oracles if o.key == ruler.oracle_key)
    assert oracle.role == "oracle" and oracle.experiment.identifier_options == {}
    assert oracle.experiment.controller == ruler.experiment.controller
    # one horizon check per task x controller kind, at twice the horizon
    checks = [c for c in grid.oracles if c.role == "horizon_check"]
    assert {(c.experiment.task, c.experiment.controller) for c in checks} == {
        (c.experiment.task, c.experiment.controller) for c in grid.oracles if c.role == "oracle"}
    for c in checks:
        base = next(o for o in grid.oracles if o.key == c.oracle_key)
        own = base.experiment.controller_options.get("horizon")
        if own is not None:   # the swing-up's NMPC sets its own horizon (in stages): that is what doubles
            assert c.experiment.controller_options["horizon"] == 2 * own and not c.experiment.task_options
        else:
            assert c.experiment.task_options["horizon"] == 2 * make_task(base.experiment).horizon


def test_default_grid_runs_mismatch_with_and_without_offset_free_control():
    """Issue 16, item 5: every offset-free cell has its plain "mismatch" twin (same plant change, model,
    controller and seed), so the report sets the two side by side."""
    grid = expand_grid(default_config())
    free = [c for c in grid.cells if c.condition == "mismatch + offset-free"]
    plain = {(c.experiment.plant, c.experiment.task, c.experiment.identifier, c.experiment.controller,
              c.experiment.seed): c for c in grid.cells if c.condition == "mismatch"}
    assert {(c.experiment.task, c.experiment.controller) for c in free} == {
        ("cart_tracking", "mpc"), ("pendulum_tracking", "mpc"), ("pendulum_tracking", "nmpc")}
    assert {c.experiment.identifier for c in free} == {"sindyc", "dmdc", "edmdc"}
    for c in free:
        e = c.experiment
        twin = plain[(e.plant, e.task, e.identifier, e.controller, e.seed)].experiment
        assert e.mismatch == twin.mismatch and e.mismatch
        assert (e.estimator, e.estimator_options, e.controller_options) == ("kf", {"disturbance": "input"},
                                                                             {"offset_free": True})
        assert (twin.estimator, twin.controller_options) == (None, {})
        oracle = next(o for o in grid.oracles if o.key == c.oracle_key).experiment
        assert oracle.identifier == "true" and oracle.controller_options == {"offset_free": True}
        assert oracle.mismatch == e.mismatch


def test_smoke_config_is_a_fixpoint_and_to_toml_round_trips(tmp_path):
    s = default_config(smoke=True)
    assert s.smoke() == s
    big = dataclasses.replace(default_config(), seeds=7, n_train=(50, 100, 200))
    assert big.smoke().seed_list == (0, 1) and big.smoke().n_train == (50, 100)
    path = tmp_path / "c.toml"
    cfg = tiny(exclude=[{"controller": "lqr", "condition": ["low-data"]}], mismatch=[{}, {"mass": 1.2}],
               controller_options={"mpc": {"max_iter": 2000}}, noise=[0.0, 0.01], seeds=[3, 5])
    path.write_text(cfg.to_toml())
    assert load_config(path, BenchmarkConfig) == cfg


@pytest.mark.parametrize("changes, message", [
    ({"plantz": ["cart"]}, "unknown key 'plantz'"),
    ({"plants": ["kart"]}, "kart"),
    ({"identifiers": ["dmdc", "dmdc"]}, "appears twice"),
    ({"seeds": 0}, "seeds"),
    ({"seeds": [0, -1]}, "seeds"),
    ({"conditions": []}, "at least one condition"),
    ({"conditions": [{"n_train": 10}]}, "'name'"),
    ({"conditions": [{"name": "a"}, {"name": "a"}]}, "appears twice"),
    ({"conditions": [{"name": "a", "n_trian": 10}]}, "unknown key 'n_trian'"),
    ({"conditions": [{"name": "a", "n_train": 0}]}, "n_train"),
    ({"conditions": [{"name": "a", "task": "nope"}]}, "nope"),
    ({"conditions": [{"name": "a", "controller_options": {"mpcc": {}}}]}, "mpcc"),
    ({"plant_options": {"cart": {"horizon": 5}}}, "unknown key 'horizon'"),
    ({"plant_options": {"pendel": {}}}, "pendel"),
    ({"exclude": [{"colour": "red"}]}, "unknown key 'colour'"),
    ({"noise": [-0.1]}, "noise"),
    ({"mismatch": [{"mass": "heavy"}]}, "mismatch"),
    ({"evaluate": "yes"}, "evaluate"),
])
def test_bad_configurations_name_the_offending_key(changes, message):
    with pytest.raises(ConfigError, match=message):
        tiny(**changes)


@pytest.mark.parametrize("changes, path, bad, valid", [
    ({"controller_options": {"mpc": {"horizn": 3}}}, "controller_options.mpc", "horizn", "max_iter"),
    ({"conditions": [{"name": "a"}, {"name": "b", "controller_options": {"lqr": {"offset_fre": True}}}]},
     "conditions[1].controller_options.lqr", "offset_fre", "offset_free"),
    ({"identifier_options": {"dmdc": {"svd_rnak": 2}}}, "identifier_options.dmdc", "svd_rnak", "svd_rank"),
    ({"plant_options": {"cart": {"identifier_options": {"dmdc": {"methd": "tls"}}}}},
     "plant_options.cart.identifier_options.dmdc", "methd", "method"),
    ({"signal_options": {"prbs": {"amplitud": 3.0}}}, "signal_options.prbs", "amplitud", "amplitude"),
    ({"conditions": [{"name": "a", "estimator": "kf", "estimator_options": {"disturbanc": "input"}}]},
     "conditions[0].estimator_options", "disturbanc", "disturbance"),
    ({"plant_options": {"cart": {"estimator": "kf", "n_steps": 60}},
      "conditions": [{"name": "a", "estimator_options": {"R_w": 1.0}}]},
     "conditions[0].estimator_options", "R_w", "R_v"),
    ({"plant_options": {"cart": {"task_options": {"horizn": 3}}}}, "plant_options.cart.task_options", "horizn",
     "horizon"),
    ({"tasks": ["cart_tracking"], "conditions": [{"name": "a", "task_options": {"goal_position": 3.0}}]},
     "conditions[0].task_options", "goal_position", "amplitude"),
])
def test_nested_options_are_checked_against_their_owner_before_any_cell(changes, path, bad, valid):
    """A typo in an option table of a controller, identifier, signal, estimator or task preset is refused when the
    grid is read or expanded, naming the key path, the bad option and the valid ones, in one line."""
    with pytest.raises(ConfigError) as err:
        expand_grid(tiny(**changes))
    message = str(err.value)
    assert message.startswith(f"BenchmarkConfig.{path}: ") and len(message.splitlines()) == 1
    assert f"unknown option(s) '{bad}'" in message
    assert valid in message.split("valid options: ")[1].split(", ")


def test_a_bad_nested_option_value_is_refused_too():
    with pytest.raises(ConfigError, match=r"controller_options\.mpc: make_controller\('mpc'\): qp_solver: "
                                          r"expected one of \['auto', 'osqp', 'daqp'\], received 'qpoases'"):
        tiny(controller_options={"mpc": {"qp_solver": "qpoases"}})
    with pytest.raises(ConfigError, match=r"plant_options\.cart\.task_options: cart_task: goal_position"):
        expand_grid(tiny(plant_options={"cart": {"task_options": {"goal_position": 40.0}}}))


def test_a_typo_in_a_toml_grid_exits_non_zero_before_the_first_cell(tmp_path, capsys):
    from idcontrol import cli
    path = tmp_path / "grid.toml"
    path.write_text('plants = ["cart"]\nidentifiers = ["dmdc"]\ncontrollers = ["mpc"]\nseeds = 1\n'
                    'controller_options = { mpc = { horizn = 3 } }\n')
    out = tmp_path / "out"
    assert cli.main(["benchmark", "--config", str(path), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert "controller_options.mpc" in err and "'horizn'" in err and "valid options: " in err
    assert not (out / RESULTS_FILE).exists()          # no cell ran


def test_a_config_file_with_an_unknown_key_is_refused(tmp_path):
    path = tmp_path / "grid.toml"
    path.write_text('plants = ["cart"]\nsedes = 3\n')
    with pytest.raises(ConfigError, match="sedes"):
        load_config(path, BenchmarkConfig)


# --- the grid ---------------------------------------------------------------------------------------

def test_grid_expansion_counts_skips_and_shares_oracles():
    cfg = tiny(identifiers=["dmdc", "sindyc"], controllers=["lqr", "mpc", "koopman_mpc"], seeds=3)
    grid = expand_grid(cfg)
    # sindyc + koopman_mpc is refused: recorded once as skipped, not as cells or failures
    assert [(s["identifier"], s["controller"]) for s in grid.skipped] == [("sindyc", "koopman_mpc")]
    assert "lifted" in grid.skipped[0]["reason"]
    assert len(grid.cells) == (2 * 2 + 1) * 2 * 3  # (identifier, controller) pairs x conditions x seeds
    # the oracle depends on the closed loop only: one per controller kind (koopman_mpc -> mpc) and seed,
    # shared by both conditions (which change the training data only)
    assert len(grid.oracles) == 2 * 3
    by_key = {c.key: c for c in grid.oracles}
    for cell in grid.cells:
        ora = by_key[cell.oracle_key].experiment
        exp = cell.experiment
        assert ora.identifier == "true" and ora.seed == exp.seed and ora.n_steps == exp.n_steps
        assert ora.controller == ("mpc" if exp.controller == "koopman_mpc" else exp.controller)
    assert len({c.key for c in grid.all}) == len(grid)


def test_conditions_axes_and_exclusions():
    cfg = tiny(n_train=[30, 80], noise=[0, 0.01], conditions=[{"name": "nominal"}, {"name": "big", "n_train": 200}],
               exclude=[{"controller": "lqr", "noise": 0.01}])
    grid = expand_grid(cfg)
    exps = [c.experiment for c in grid.cells]
    # the condition wins over the axis: "big" collapses both n_train values into one cell
    assert {e.n_train for e, c in zip(exps, grid.cells) if c.condition == "big"} == {200}
    assert {e.n_train for e, c in zip(exps, grid.cells) if c.condition == "nominal"} == {30, 80}
    assert not any(e.controller == "lqr" and e.noise == 0.01 for e in exps)
    assert grid.n_excluded > 0
    # closed-loop noise changes the oracle, so there is one oracle per noise level
    assert {c.experiment.noise for c in grid.oracles} == {0.0, 0.01}
    # 0 and 0.0 name the same cell
    assert expand_grid(tiny(noise=[0])).cells[0].key == expand_grid(tiny(noise=[0.0])).cells[0].key


def test_per_name_options_reach_the_experiments():
    cfg = tiny(controller_options={"mpc": {"max_iter": 2000}},
               conditions=[{"name": "nominal"}, {"name": "short", "controller_options": {"mpc": {"max_iter": 500}}}])
    grid = expand_grid(cfg)
    got = {(c.condition, c.experiment.controller): c.experiment.controller_options for c in grid.cells}
    assert got[("nominal", "mpc")] == {"max_iter": 2000}
    assert got[("short", "mpc")] == {"max_iter": 500}
    assert got[("nominal", "lqr")] == {}


# --- the store ----------------------------------------------------------------------------------------

def test_store_round_trips_inf_ignores_a_torn_line_and_dedupes(tmp_path):
    _, ok, failed = read_results(OLD_ROWS).values()
    store = ResultStore(tmp_path / RESULTS_FILE)
    store.append(dataclasses.replace(ok, key="a", cost_ratio=math.inf, worker="inf",
                                     metrics=dataclasses.replace(ok.metrics, overshoot=-math.inf)))
    store.append(dataclasses.replace(failed, key="b"))
    store.append(dataclasses.replace(ok, key="b", cost_ratio=1.5))
    text = store.path.read_text()
    assert "Infinity" not in text and "NaN" not in text  # strict JSON, readable by any tool
    json.loads(text.splitlines()[0])
    with open(store.path, "a") as f:
        f.write('{"key": "c", "status": "o')  # a kill in the middle of a write
    rows = store.load()
    assert set(rows) == {"a", "b"}
    assert rows["a"].cost_ratio == math.inf and rows["a"].metrics.overshoot == -math.inf
    assert rows["a"].worker == "inf"  # a text field is not turned into a number
    assert rows["b"].cost_ratio == 1.5 and rows["b"].ok  # the last row of a key wins
    assert rows["a"].metrics == dataclasses.replace(ok.metrics, overshoot=-math.inf)  # read back as it was
    assert store.repair() > 0
    store.append(dataclasses.replace(ok, key="d"))
    assert set(store.load()) == {"a", "b", "d"}
    assert store.path.read_text().endswith("\n")


# --- runs -----------------------------------------------------------------------------------------------

def test_serial_run_records_every_cell_then_resumes_and_grows(tmp_path):
    cfg = tiny()
    run = run_benchmark(cfg, tmp_path, executor="serial", progress=False, report=False)
    grid = expand_grid(cfg)
    assert run.complete and run.n_cells == len(grid) and run.n_computed == len(grid) and run.n_failed == 0
    rows = {r.key: r for r in load_results(tmp_path)}
    assert set(rows) == {c.key for c in grid.all}
    for c in grid.cells:
        r, o = rows[c.key], rows[c.oracle_key]
        assert r.status == "ok" and r.fit_time > 0 and r.wall_time > 0
        assert r.experiment == c.experiment and r.condition == c.condition and r.oracle_key == c.oracle_key
        assert r.oracle_cost == o.cost  # the stored oracle was used, not a recomputed one
        assert r.cost_ratio == pytest.approx(r.cost / o.cost, rel=1e-12)
        assert r.metrics.n_steps == 60 and r.solve_time.p95 >= r.solve_time.p50 > 0
        assert (tmp_path / r.trajectory).exists()
    assert json.loads((tmp_path / "run.json").read_text())["status"] == "complete"
    before = lines(tmp_path / RESULTS_FILE)
    again = run_benchmark(cfg, tmp_path, executor="serial", progress=False, report=False)
    assert again.n_computed == 0 and again.n_reused == len(grid)
    assert lines(tmp_path / RESULTS_FILE) == before
    # a grown grid computes only its new cells (one more seed: its oracles and cells)
    grown = dataclasses.replace(cfg, seeds=3)
    more = run_benchmark(grown, tmp_path, executor="serial", progress=False, report=False)
    n_new = len(expand_grid(grown)) - len(grid)
    assert more.n_computed == n_new and more.n_reused == len(grid)
    assert lines(tmp_path / RESULTS_FILE)[:len(before)] == before


def test_a_failing_cell_is_recorded_with_its_reason_and_the_rest_runs(tmp_path):
    # a valid option the data cannot satisfy (the cart's [x, u] has 3 dimensions): the fit fails in every cell
    cfg = tiny(identifier_options={"dmdc": {"svd_rank": 5}}, seeds=1)
    run = run_benchmark(cfg, tmp_path, executor="serial", progress=False, report=False)
    rows = load_results(tmp_path)
    cells = [r for r in rows if r.role == "cell"]
    assert run.complete and cells and all(r.status == "failed" for r in cells)
    assert all("svd_rank" in r.error and r.cost is None and r.metrics is None for r in cells)
    assert all(r.status == "ok" for r in rows if r.role == "oracle")
    assert run.n_failed == len(cells)
    # a failure is a result: not computed again, unless asked for
    assert run_benchmark(cfg, tmp_path, executor="serial", progress=False, report=False).n_computed == 0
    fixed = dataclasses.replace(cfg, identifier_options={}, retry_failed=True)
    retried = run_benchmark(fixed, tmp_path, executor="serial", progress=False, report=False)
    assert retried.n_failed == 0 and retried.n_computed == len(expand_grid(fixed).cells)


def test_max_cells_stops_and_a_second_run_completes_without_recomputing(tmp_path, capsys):
    cfg = tiny()
    first = run_benchmark(cfg, tmp_path, executor="serial", progress=True, report=False, max_cells=3)
    assert not first.complete and first.n_computed == 3
    err = capsys.readouterr().err
    # stderr is no terminal here: no bar, only the one-line summary
    assert err.splitlines() == [next(line for line in err.splitlines() if line.startswith("benchmark: 3/12 cells"))]
    assert "INCOMPLETE" in first.summary()
    kept = lines(tmp_path / RESULTS_FILE)
    second = run_benchmark(cfg, tmp_path, executor="serial", progress=False, report=False)
    assert second.complete and second.n_reused == 3 and second.n_computed == len(expand_grid(cfg)) - 3
    after = lines(tmp_path / RESULTS_FILE)
    assert after[:3] == kept
    keys = [json.loads(line)["key"] for line in after]
    assert len(keys) == len(set(keys)) == len(expand_grid(cfg))


_KILL_SCRIPT = textwrap.dedent("""
    import sys
    from idcontrol.benchmark import run_benchmark
    from idcontrol.config import from_mapping
    from idcontrol.benchmark import BenchmarkConfig
    import json
    cfg = from_mapping(BenchmarkConfig, json.loads(sys.argv[2]))
    run_benchmark(cfg, sys.argv[1], workers=2, progress=False, report=False)
""")


@pytest.mark.slow
def test_sigkill_midway_then_rerun_completes_every_cell_exactly_once(tmp_path):
    cfg_doc = {**TINY, "seeds": 4, "plant_options": {"cart": {"n_steps": 150}}}
    cfg = from_mapping(BenchmarkConfig, cfg_doc)
    n_total = len(expand_grid(cfg))
    store = tmp_path / RESULTS_FILE
    proc = subprocess.Popen([sys.executable, "-c", _KILL_SCRIPT, str(tmp_path), json.dumps(cfg_doc)],
                            start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if store.exists() and len(lines(store)) >= 4:
                break
            if proc.poll() is not None:
                break
            time.sleep(0.02)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)  # the benchmark and its worker processes, all at once
        proc.wait(timeout=10)
    assert proc.returncode == -signal.SIGKILL, "the benchmark finished before it could be killed"
    before = [line for line in lines(store) if line.endswith("}")]
    assert 4 <= len(before) < n_total
    run = run_benchmark(cfg, tmp_path, workers=2, progress=False, report=False)
    assert run.complete
    stored_keys = list(ResultStore(store).load())
    assert len(stored_keys) == n_total
    complete_lines = [json.loads(line) for line in lines(store) if line.strip()]
    keys = [r["key"] for r in complete_lines]
    assert len(keys) == len(set(keys)) == n_total  # none lost, none duplicated
    # rows finished before the kill are kept as they were, not recomputed
    assert run.n_computed == n_total - len(before)
    assert lines(store)[:len(before)] == before


def test_process_pool_gives_the_same_numbers_as_serial(tmp_path):
    cfg = tiny(seeds=1)
    run_benchmark(cfg, tmp_path / "serial", executor="serial", progress=False, report=False)
    run_benchmark(cfg, tmp_path / "pool", workers=2, progress=False, report=False)
    a = {r.key: r for r in load_results(tmp_path / "serial")}
    b = {r.key: r for r in load_results(tmp_path / "pool")}
    assert set(a) == set(b)
    for key in a:
        assert a[key].cost == b[key].cost and a[key].cost_ratio == b[key].cost_ratio
        assert a[key].worker != b[key].worker  # it really ran elsewhere


def test_dask_local_cluster_gives_the_same_numbers(tmp_path):
    distributed = pytest.importorskip("distributed", reason='the "distributed" extra is not installed')
    cfg = tiny(seeds=1)
    run_benchmark(cfg, tmp_path / "serial", executor="serial", progress=False, report=False)
    run = run_benchmark(cfg, tmp_path / "dask", executor="dask", workers=2, progress=False, report=False)
    assert run.complete and run.n_computed == len(expand_grid(cfg))
    a = {r.key: r for r in load_results(tmp_path / "serial")}
    b = {r.key: r for r in load_results(tmp_path / "dask")}
    assert set(a) == set(b)
    assert all(a[k].cost == b[k].cost for k in a)
    # an existing cluster, by its scheduler's address (how a grid larger than one machine runs)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cl:
        grown = dataclasses.replace(cfg, seeds=2)
        more = run_benchmark(grown, tmp_path / "dask", executor="dask", scheduler_address=cl.scheduler_address,
                             progress=False, report=False)
    assert more.complete and more.n_reused == len(a) and more.n_computed == len(expand_grid(grown)) - len(a)


def _free_port() -> int:
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_dask_without_a_scheduler_is_one_line_exit_2_and_a_failed_run(tmp_path, capsys):
    pytest.importorskip("distributed", reason='the "distributed" extra is not installed')
    import dask

    from idcontrol import cli
    from idcontrol.benchmark.record import read_run
    path = tmp_path / "grid.toml"
    path.write_text(tiny(seeds=1).to_toml())
    address = f"tcp://127.0.0.1:{_free_port()}"           # nothing listens there
    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):
        status = cli.main(["benchmark", "--config", str(path), "--out", str(tmp_path / "out"), "--executor", "dask",
                           "--scheduler-address", address, "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert status == 2 and len(err.splitlines()) == 1 and "Traceback" not in err
    assert f"executor 'dask' (scheduler {address}) did not start" in err
    record = read_run(tmp_path / "out")
    assert record.status == "failed" and f"executor 'dask' (scheduler {address}) did not start" in record.reason
    assert record.finished is not None and not (tmp_path / "out" / RESULTS_FILE).exists()


def test_an_executor_that_fails_to_start_or_a_run_that_breaks_is_recorded_as_failed(tmp_path, monkeypatch):
    from idcontrol.benchmark import run as run_module
    from idcontrol.benchmark.record import read_run
    from idcontrol.errors import ExecutorError

    def no_pool(executor, workers, scheduler_address):
        raise RuntimeError("no workers today\nsecond line of the story")
    monkeypatch.setattr(run_module, "make_executor", no_pool)
    with pytest.raises(ExecutorError, match=r"executor 'serial' did not start: RuntimeError: no workers today "
                                            r"\(recorded in .*run.json\)$"):
        run_benchmark(tiny(seeds=1), tmp_path / "a", executor="serial", progress=False, report=False)
    assert read_run(tmp_path / "a").status == "failed"
    monkeypatch.undo()

    def broken_store(self, row):
        raise OSError("disk full")
    monkeypatch.setattr(ResultStore, "append", broken_store)
    with pytest.raises(OSError, match="disk full"):
        run_benchmark(tiny(seeds=1), tmp_path / "b", executor="serial", progress=False, report=False)
    record = read_run(tmp_path / "b")
    assert (record.status, record.reason) == ("failed", "OSError: disk full")


def test_the_run_schema_knows_its_statuses(tmp_path):
    from idcontrol.benchmark.record import RUN_STATUSES, RunRecord
    from idcontrol.results import to_json_value
    from idcontrol.results.json_values import ResultsError
    assert RUN_STATUSES == ("running", "complete", "incomplete", "failed")
    doc = to_json_value(RunRecord(status="failed", reason="executor 'dask' did not start: OSError: ...").to_dict())
    assert RunRecord.from_dict(doc).reason.startswith("executor 'dask'")
    with pytest.raises(ResultsError, match=r"status: expected one of running, complete, incomplete, failed, "
                                           r"received 'crashed'"):
        RunRecord.from_dict({**doc, "status": "crashed"})


def test_run_options_are_checked(tmp_path):
    with pytest.raises(Exception, match="executor"):
        run_benchmark(tiny(), tmp_path, executor="slurm", report=False)
    with pytest.raises(OptionError, match="workers"):
        run_benchmark(tiny(), tmp_path, workers=0, report=False)
    with pytest.raises(OptionError, match="scheduler_address"):
        run_benchmark(tiny(), tmp_path, scheduler_address="tcp://x:1", report=False)
    # the benchmark does not import the report: a report is a function the caller passes
    with pytest.raises(OptionError, match="write_report"):
        run_benchmark(tiny(), tmp_path, report=True)


def test_the_report_hook_gets_the_output_folder_of_a_complete_run(tmp_path):
    seen = []
    run = run_benchmark(tiny(seeds=1), tmp_path, executor="serial", progress=False,
                        report=lambda out: seen.append(out) or "the report")
    assert seen == [tmp_path] and run.report == "the report" and "the report" in run.summary()
    partial = run_benchmark(tiny(seeds=2), tmp_path / "b", executor="serial", progress=False, max_cells=1,
                            report=lambda out: seen.append(out))
    assert partial.report is None and seen == [tmp_path]  # an incomplete grid gets no report


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_progress_draws_a_bar_on_a_terminal_and_only_a_summary_elsewhere():
    tty, log = _Terminal(), io.StringIO()
    for stream in (tty, log):
        bar = Progress(4, True, stream=stream)
        for failed in (False, True, False, False):
            bar.update(failed)
        bar.close()
    assert "\r" in tty.getvalue() and "cell" in tty.getvalue().split("\n")[0]  # tqdm redrew its bar in place
    assert log.getvalue().splitlines() == [log.getvalue().strip()]  # one line, no bar
    for stream in (tty, log):
        assert stream.getvalue().rstrip().splitlines()[-1].startswith("benchmark: 4/4 cells, 1 failed, ")
    quiet = io.StringIO()
    bar = Progress(4, False, stream=quiet)
    bar.update(False)
    bar.close()
    assert quiet.getvalue() == ""
