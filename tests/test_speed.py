"""The speed scenario (``idcontrol speed``): it runs, reports every section and the answers agree.

Times are never asserted (they depend on the machine); the tests check that every
section is measured with finite numbers, that the compared controllers return the
same first inputs, and that the naive and exact QPs the scenario builds are the QP the
controller solves.
"""

import json
import math

import numpy as np
import pytest

import idcontrol as ic
from idcontrol import cli
from idcontrol.speed import SAME_ANSWER_TOL, SECTIONS, SpeedConfig


def _finite(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    out = tmp_path_factory.mktemp("speed")
    code = cli.main(["speed", "--smoke", "--out", str(out)])
    return code, out, json.loads((out / "speed.json").read_text())


def test_smoke_run_writes_every_section_with_finite_numbers(smoke):
    code, out, doc = smoke
    assert code == 0
    assert set(doc["config"]["sections"]) == set(SECTIONS)
    timings = doc["timings"]
    for section, kinds in (("linear MPC", ("idcontrol mpc", "naive OSQP", "python-control", "exact QP")),
                           ("nonlinear MPC", ("idcontrol nmpc (IPOPT)", "idcontrol nmpc (sqpmethod)"))):
        for task in doc["config"]["tasks"]:
            rows = [t for t in timings if t["section"] == section and t["task"] == task]
            for kind in kinds:
                row = next(t for t in rows if t["controller"].startswith(kind))
                assert row["n"] >= 1 and all(_finite(row[k]) for k in ("median_ms", "p95_ms", "cpu_median_ms"))
                assert row["p95_ms"] >= row["median_ms"] > 0
    fits = doc["fits"]
    assert {f["method"] for f in fits} == set(doc["config"]["fit_methods"])
    assert all(_finite(f["median_s"]) and f["median_s"] > 0 for f in fits)
    grids = doc["grids"]
    assert [g["workers"] for g in grids] == doc["config"]["workers"]
    assert all(_finite(g["wall_s"]) and g["n_computed"] > 0 for g in grids)
    for g in doc["goals"]:
        assert g["met"] is None or (_finite(g["measured"]) and _finite(g["margin"]))
    assert (out / "speed.md").read_text().count("|") > 20


def test_smoke_run_compares_the_same_answers(smoke):
    _, _, doc = smoke
    checks = doc["checks"]
    pairs = {(c["task"], c["b"]) for c in checks}
    for task in doc["config"]["tasks"]:
        for b in ("naive OSQP", "python-control", "exact QP (DAQP)", "idcontrol nmpc (sqpmethod)"):
            assert (task, b) in pairs
    for c in checks:
        assert _finite(c["max_du"]) and c["max_du"] <= SAME_ANSWER_TOL and c["passed"], c
    assert doc["checks_passed"] is True


def test_dompc_is_compared_when_installed_and_reported_missing_otherwise(smoke):
    _, _, doc = smoke
    have = any(c["b"] == "do-mpc" for c in doc["checks"])
    goals = [g for g in doc["goals"] if g["name"].startswith("NMPC step: do-mpc")]
    assert len(goals) == 2 * len(doc["config"]["tasks"])      # the default solver and the SQP option
    try:
        import do_mpc  # noqa: F401
        installed = True
    except ImportError:
        installed = False
    assert have == installed
    assert all((g["met"] is None) != installed for g in goals)
    if not installed:
        assert any("do-mpc" in n for n in doc["notes"])


@pytest.mark.parametrize("task_name", ["cart", "pendulum"])
def test_rebuilt_qp_is_the_controllers_qp(task_name):
    """The naive pattern and the exact reference solve the very QP of LinearMPC."""
    import scipy.sparse as sp
    from idcontrol.control import TASKS, make_controller
    from idcontrol.speed.peers import SparseQP
    plant = "cart" if task_name == "cart" else "pendulum"
    ctrl = make_controller("mpc", ic.identify("true", plant=plant), TASKS[task_name](), qp_solver="osqp")
    x = np.array([3.0, 1.0]) if plant == "cart" else np.array([0.2, 0.1, 0.05, -0.1])
    ctrl.act(x)
    H, q, A, lo, hi = SparseQP(ctrl).build(x)
    cache = ctrl.solver._derivative_cache            # what OSQP holds after setup and the last update
    assert abs(sp.triu(cache["P"]) - H).max() == 0
    assert abs(cache["A"] - A).max() < 1e-15
    np.testing.assert_array_equal(cache["q"], q)
    for ours, theirs in ((lo, cache["l"]), (hi, cache["u"])):
        both_inf = np.isinf(ours) & (np.abs(theirs) >= 1e20)
        np.testing.assert_allclose(np.where(both_inf, 0, ours), np.where(both_inf, 0, theirs), atol=1e-12)


@pytest.mark.parametrize("argv, message", [
    (["--tasks", "cartt"], "cartt"),
    (["--sections", "linear,speedy"], "speedy"),
    (["--states", "1"], "n_states"),
    (["--fit-sizes", "500,abc"], "fit-sizes"),
    (["--grid", "no/such/grid.toml"], "grid"),
    (["--workers", "0"], "workers"),
    (["--bogus"], "unrecognized"),
])
def test_bad_options_exit_2_with_one_line(argv, message, capsys):
    assert cli.main(["speed", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err


def test_config_rejects_bad_values_naming_the_field():
    from idcontrol.errors import ConfigError
    with pytest.raises(ConfigError, match="repeats"):
        SpeedConfig(repeats=0)
    with pytest.raises(ConfigError, match="tasks"):
        SpeedConfig(tasks="cart")


def test_only_the_speed_command_loads_the_speed_package():
    """``idcontrol list`` and the scenarios' registry do not import idcontrol.speed or its peers' libraries."""
    import subprocess
    import sys
    code = ("import sys, io, contextlib; from idcontrol import cli\n"
            "with contextlib.redirect_stdout(io.StringIO()): assert cli.main(['list']) == 0\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('control', 'do_mpc', 'osqp', 'casadi') "
            "or m.startswith('idcontrol.speed')))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"
    import idcontrol.speed as speed
    assert {"run_speed", "SpeedConfig", "main"} <= set(speed.__all__)
    assert speed.run_speed.__module__ == "idcontrol.speed.run"


# --- the hot-loop helpers the speed work added (idcontrol/control/_osqp.py) ---------------------------

def test_shift_index_gathers_what_shift_blocks_computes():
    from idcontrol.control._osqp import shift_blocks, shift_index
    rng = np.random.default_rng(0)
    blocks = [(0, 6, 2), (12, 5, 1), (17, 5, 0), (17, 4, 3)]
    v = rng.normal(size=29)
    for steps in (1, 2, 7):
        np.testing.assert_array_equal(v[shift_index(blocks, v.size, steps)], shift_blocks(v, blocks, steps))


def test_osqp_loop_matches_the_public_api_and_falls_back_to_it():
    """Solving through the compiled solver gives what OSQP.solve gives, also when it is unavailable."""
    import osqp
    import scipy.sparse as sp
    from idcontrol.control._osqp import OSQPLoop, run_osqp
    P = sp.csc_matrix(np.array([[4.0, 1.0], [0.0, 2.0]]))
    A = sp.csc_matrix(np.array([[1.0, 1.0], [1.0, 0.0], [0.0, 1.0]]))
    args = (P, np.array([1.0, 1.0]), A, np.array([1.0, 0.0, 0.0]), np.array([1.0, 0.7, 0.7]))
    ref, fast, slow = osqp.OSQP(), osqp.OSQP(), osqp.OSQP()
    for s in (ref, fast, slow):
        s.setup(*args, verbose=False, eps_abs=1e-9, eps_rel=1e-9, polishing=True, adaptive_rho_interval=25)
    loop_fast, loop_slow = OSQPLoop(fast), OSQPLoop(slow)
    loop_slow._ext = None                           # as if the compiled object were not there
    res, ok, status, iters, _ = run_osqp(ref)
    for loop in (loop_fast, loop_slow):
        x, y, success, st, it, t = loop.solve()
        np.testing.assert_allclose(x, res.x, atol=1e-8)
        np.testing.assert_allclose(y, res.y, atol=1e-8)
        assert (success, st, it) == (ok, status, iters) and success and t > 0
    for loop in (loop_fast, loop_slow):             # new bounds and a warm start go through the public methods
        loop.update(l=np.array([0.5, 0.0, 0.0]), u=np.array([0.5, 0.7, 0.7]))
        loop.warm_start(x=np.array([0.2, 0.3]), y=np.zeros(3))
    assert np.allclose(loop_fast.solve()[0], loop_slow.solve()[0], atol=1e-8)
