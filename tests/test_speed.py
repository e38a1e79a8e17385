"""The speed suite (``idcontrol speed``): it compares on equal terms and the answers agree.

Times are never asserted (they depend on the machine).  The tests check the answers
(every peer's first input against the exact QP or a converged NLP; the bare condensed
DAQP, the hand-written NLP and do-mpc solve the problem idcontrol solves) and the
structure of a fair comparison: a fresh solver object for every pass, noise-free and
noisy states, do-mpc given idcontrol's IPOPT options and the shifted warm start, the
grid's time split into phases that add up.
"""

import json
import math

import numpy as np
import pytest

import idcontrol as ic
from idcontrol import cli
from idcontrol.control import TASKS, make_controller
from idcontrol.speed import SAME_ANSWER_TOL, SECTIONS, SpeedConfig
from idcontrol.speed.config import STATE_KINDS
from idcontrol.speed.passes import Peer, PeerStep, closed_loop_states, passes, state_kinds
from idcontrol.speed.sections import NMPC_FAST_CANDIDATES, supports

LINEAR_TASK, NMPC_TASK = "cart", "pendulum_hard"


def _finite(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _osqp(kind="mpc"):
    """Options of the sparse OSQP formulation, whatever the default becomes."""
    return {"qp_solver": "osqp"} if supports(kind, {"qp_solver": "osqp"}) else {}


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    out = tmp_path_factory.mktemp("speed")
    argv = ["speed", "--smoke", "--grid", "tiny", "--linear-tasks", LINEAR_TASK, "--nmpc-tasks", NMPC_TASK,
            "--out", str(out)]
    code = cli.main(argv)
    return code, out, json.loads((out / "speed.json").read_text())


def test_smoke_run_measures_every_peer_on_noise_free_and_noisy_states(smoke):
    code, out, doc = smoke
    assert code == 0
    cfg = doc["config"]
    assert set(cfg["sections"]) == set(SECTIONS) and cfg["noise"] == [0.0, 0.01]
    timings = doc["timings"]
    expected = {("linear MPC", LINEAR_TASK): ("idcontrol mpc (defaults)", "bare condensed DAQP", "naive OSQP rebuild"),
                ("nonlinear MPC", NMPC_TASK): ("idcontrol nmpc (defaults", "hand-written CasADi NLP",
                                               "do-mpc (idcontrol's IPOPT options", "do-mpc (its defaults)")}
    for (section, task), labels in expected.items():
        for noise in cfg["noise"]:
            rows = [t for t in timings if t["section"] == section and t["task"] == task and t["noise"] == noise
                    and t["kind"] == "all"]
            for label in labels:
                row = next(t for t in rows if t["controller"].startswith(label))
                assert row["n"] == cfg["n_states"] * cfg["repeats"]
                assert all(_finite(row[k]) for k in ("median_ms", "p95_ms", "cpu_median_ms", "build_ms"))
                assert row["p95_ms"] >= row["median_ms"] > 0
    naive = next(t for t in timings if t["controller"].startswith("naive OSQP") and t["kind"] == "all")
    assert [name for name, _ in naive["parts"]] == ["assembly", "osqp setup + solve"]
    assert all(ms > 0 for _, ms in naive["parts"])
    kinds = doc["kinds"]
    assert {(k["section"], k["noise"]) for k in kinds} == {(s, n) for s in ("linear MPC", "nonlinear MPC")
                                                          for n in cfg["noise"]}
    assert all([name for name, _ in k["counts"]] == list(STATE_KINDS) for k in kinds)
    md = (out / "speed.md").read_text()
    assert "idcontrol speed --smoke --grid tiny" in md and doc["machine"]["cpu"] in md


def test_every_pass_builds_every_peer_afresh(smoke):
    _, _, doc = smoke
    n_passes = doc["config"]["repeats"] + 1
    assert doc["peers"]
    for p in doc["peers"]:
        assert len(p["object_ids"]) == n_passes and len(set(p["object_ids"])) == n_passes, p


def test_passes_give_each_pass_a_new_object_that_starts_cold():
    """A peer that remembers (a step counter) starts from zero in every pass: nothing is reused."""
    built = []

    class Counting:
        def __init__(self):
            self.k = 0
            built.append(self)

        def step(self, x):
            self.k += 1
            return np.array([float(self.k)]), PeerStep(ok=True)

    rec = passes([Peer("counter", "", Counting)], np.zeros((4, 2)), repeats=2)["counter"]
    assert len(built) == 3 and len({id(b) for b in built}) == 3
    assert len(rec.wall) == 2 and [len(w) for w in rec.wall] == [4, 4]
    np.testing.assert_array_equal(np.ravel(rec.u), [1, 2, 3, 4])      # the first timed pass counted from 1


def test_smoke_run_compares_the_same_answers(smoke):
    _, _, doc = smoke
    checks = doc["checks"]
    labels = {(t["task"], t["noise"], t["controller"]) for t in doc["timings"]}
    assert {(c["task"], c["noise"], c["a"]) for c in checks} == labels    # every peer checked, on every set of states
    for c in checks:
        assert c["b"] in ("exact QP (DAQP)", "converged IPOPT (tol 1e-10)", "exact DeePC problem in g (DAQP)")
        assert _finite(c["max_du"]) and c["max_du"] <= SAME_ANSWER_TOL and c["passed"], c
    assert doc["checks_passed"] is True


def test_ratios_are_the_peers_times_over_the_reference_peers(smoke):
    _, _, doc = smoke
    med = {(t["section"], t["task"], t["noise"], t["kind"], t["controller"]): t for t in doc["timings"]}
    ratios = doc["ratios"]
    assert {q["reference"] for q in ratios} == {"bare condensed DAQP (near-limit reference)",
                                               "hand-written CasADi NLP (nlpsol IPOPT, idcontrol's options)"}
    for q in ratios:
        assert q["peer"] != q["reference"]
        a = med[(q["section"], q["task"], q["noise"], q["kind"], q["peer"])]
        b = med[(q["section"], q["task"], q["noise"], q["kind"], q["reference"])]
        assert q["median"] == pytest.approx(a["median_ms"] / b["median_ms"])
        assert q["p95"] == pytest.approx(a["p95_ms"] / b["p95_ms"])


def test_goals_are_measured_or_say_why_not(smoke):
    _, _, doc = smoke
    goals = doc["goals"]
    mpc = [g for g in goals if "bare condensed DAQP" in g["name"]]
    labels = {g["name"].split(" / ")[0] for g in mpc}
    assert "idcontrol mpc (defaults)" in labels and not any("qp_solver=osqp" in label for label in labels)
    assert len(mpc) == len(labels) * 2 * 2 * len(doc["config"]["noise"])     # median and p95, transient and all
    assert all(g["met"] is not None and _finite(g["measured"]) for g in mpc)
    nmpc = [g for g in goals if g["name"].startswith("NMPC fast mode")]
    assert len(nmpc) == 4 * len(doc["config"]["noise"])
    has_fast = any(supports("nmpc", c) for c in NMPC_FAST_CANDIDATES)
    assert all((g["met"] is None) != has_fast for g in nmpc)
    if not has_fast:
        assert all("no fast NMPC mode" in g["detail"] for g in nmpc)
        assert any("nmpc" in n and "fast variant is not timed" in n for n in doc["notes"])


def test_deepc_section_runs_deepctools_on_the_same_problem(smoke):
    """idcontrol's deepc and deepctools in closed loop: the same costs, both checked against the exact problem."""
    _, _, doc = smoke
    rows = {(r["case"], r["controller"]): r for r in doc["direct"]}
    case = doc["config"]["deepc_cases"][0]
    labels = {c for k, c in rows if k == case}
    assert labels == {"idcontrol deepc", "deepctools (idcontrol's IPOPT options)", "deepctools (IPOPT defaults)"}
    for label in labels:
        r = rows[(case, label)]
        assert r["n_steps"] == doc["config"]["deepc_steps"] and not r["terminated"] and r["failures"] == 0
        assert abs(r["ratio"] - 1.0) < 1e-4, r               # the same problem: the same closed loop
    checks = [c for c in doc["checks"] if c["task"] == case]
    assert {c["a"] for c in checks} == labels and all(c["b"] == "exact DeePC problem in g (DAQP)" for c in checks)
    goals = [g for g in doc["goals"] if g["task"] == case]
    assert len(goals) == 3 and all(g["met"] is not None for g in goals)


def test_grid_time_is_split_into_phases_from_stored_times_that_fit_the_measured_run(smoke):
    """The phases are split from each cell's stored times; those are checked against clocks they are not made from:
    a cell's wall time against its start and end stamps, the cells' span against the run's wall time measured
    around run_benchmark, a cell's fit and controller time against its own wall time."""
    _, out, doc = smoke
    from idcontrol.results import read_results
    from idcontrol.speed.grid import PHASES
    (grid,) = doc["grids"]
    phases = {p["phase"]: p for p in doc["phases"]}
    assert list(phases) == list(PHASES) and {p["source"] for p in phases.values()} == {"stored", "measured"}
    assert all(_finite(p["seconds"]) and p["seconds"] >= 0 for p in phases.values())
    assert sum(p["share"] for p in phases.values()) == pytest.approx(1.0)
    rows = list(read_results(out / f"benchmark-{grid['workers']}-workers" / "results.jsonl").values())
    assert len(rows) == grid["n_cells"] == grid["n_computed"]
    for r in rows:      # a stored wall time lies inside the cell's start and end stamps, taken with another clock
        assert 0 < r.wall_time <= r.finished - r.started + 0.005, r.key
    span = max(r.finished for r in rows) - min(r.started for r in rows)
    assert span <= grid["wall_s"] and sum(r.wall_time for r in rows) <= grid["workers"] * grid["wall_s"]
    for r in rows:      # the parts of a cell are inside it
        controller = r.solve_time.mean * r.solve_time.n if r.solve_time is not None else 0.0
        assert (r.fit_time or 0.0) + controller <= r.wall_time, r.key
    # every stored second is in one phase of the cells, and the rest of the workers' time outside them
    in_cells = sum(p["seconds"] for name, p in phases.items() if name != "outside the cells")
    assert in_cells == pytest.approx(sum(r.wall_time for r in rows), rel=1e-6)
    assert phases["outside the cells"]["seconds"] == pytest.approx(
        grid["workers"] * grid["wall_s"] - sum(r.wall_time for r in rows), rel=1e-6)


def test_a_fast_variant_is_timed_and_judged_when_the_controller_has_its_option(tmp_path):
    """Stand-ins for the DAQP MPC and the RTI NMPC (options that exist today) go through the same path."""
    from idcontrol.speed import run_speed
    cfg = SpeedConfig(linear_tasks=("cart",), nmpc_tasks=("pendulum",), noise=(0.01,), sections=("linear", "nmpc"),
                      n_states=5, repeats=1, mpc_fast={"max_iter": 4001}, nmpc_fast={"solver": "sqpmethod"})
    r = run_speed(cfg, tmp_path, log=lambda msg: None)
    labels = {t.controller for t in r.timings}
    assert "idcontrol mpc (max_iter=4001)" in labels and "idcontrol nmpc fast mode (solver=sqpmethod)" in labels
    nmpc = [g for g in r.goals if g.name.startswith("NMPC fast mode")]
    assert len(nmpc) == 4 and all(g.met is not None and g.measured > 0 for g in nmpc)
    mpc = [g for g in r.goals if g.name.startswith("idcontrol mpc (max_iter=4001)")]
    assert len(mpc) == 4 and all(g.met is not None for g in mpc)
    assert r.checks_passed
    assert not any("fast variant is not timed" in n for n in r.notes)


def test_fast_options_from_the_command_line(capsys):
    assert cli.main(["speed", "--nmpc-fast", "solver=no-such-mode", "--sections", "nmpc"]) == 2
    assert "--nmpc-fast" in capsys.readouterr().err
    assert cli.main(["speed", "--mpc-fast", "qp_solver"]) == 2          # no value
    err = capsys.readouterr().err
    assert "--mpc-fast" in err and "qp_solver" in err


# --- the peers solve idcontrol's problem ---------------------------------------------------------------

@pytest.mark.parametrize("task_name", ["cart", "pendulum"])
def test_rebuilt_qp_is_the_qp_the_controller_reports(task_name):
    """The naive peer assembles the very QP of LinearMPC (``qp_data()``), not a copy that drifted."""
    import scipy.sparse as sp

    from idcontrol.speed.peers import SparseQP
    plant = "cart" if task_name == "cart" else "pendulum"
    ctrl = make_controller("mpc", ic.identify("true", plant=plant), TASKS[task_name](), **_osqp())
    x = np.array([3.0, 1.0]) if plant == "cart" else np.array([0.2, 0.1, 0.05, -0.1])
    ctrl.act(x)
    H, q, A, lo, hi = SparseQP(ctrl).build(x)
    qp = ctrl.qp_data()
    assert abs(sp.triu(qp.P) - H).max() < 1e-12
    assert abs(qp.A - A).max() < 1e-12
    np.testing.assert_allclose(qp.q, q, atol=1e-12)
    for ours, theirs in ((lo, qp.l), (hi, qp.u)):
        both_inf = np.isinf(ours) & (np.abs(theirs) >= 1e20)
        np.testing.assert_allclose(np.where(both_inf, 0, ours), np.where(both_inf, 0, theirs), atol=1e-12)


@pytest.mark.parametrize("task_name", ["cart", "pendulum"])
def test_bare_condensed_daqp_gives_the_exact_first_input(task_name):
    pytest.importorskip("daqp")
    from idcontrol.speed.peers import CondensedDAQP, SparseQP, exact_first_input
    plant = "cart" if task_name == "cart" else "pendulum"
    model, task = ic.identify("true", plant=plant), TASKS[task_name]()
    X = closed_loop_states("mpc", model, task, task_name, 60, 0, 0.01)
    ctrl = make_controller("mpc", model, task, **_osqp())
    peer = CondensedDAQP(SparseQP(ctrl))
    worst, saturated = 0.0, 0
    for x in X:
        ctrl.act(x)
        u_exact, ok = exact_first_input(ctrl.qp_data())
        u, step = peer.step(x)
        assert ok and step.ok
        worst = max(worst, float(np.max(np.abs(u - u_exact))) / 20.0)
        saturated += bool(np.any(np.abs(u_exact) >= 10.0 - 1e-6))
    assert worst < 1e-6
    if task_name == "cart":
        assert saturated > 10                  # the comparison covers active input bounds


def test_hand_written_nlp_takes_idcontrols_iterations_to_the_same_answer():
    """Same NLP, same IPOPT options, same shifted warm start: the same iterations step by step."""
    from idcontrol.speed.peers import HandNLP
    model, task = ic.identify("true", plant="pendulum"), TASKS["pendulum"]()
    X = closed_loop_states("nmpc", model, task, "pendulum", 15, 0, 0.01)
    ctrl = make_controller("nmpc", model, task)
    ctrl.reset()
    hand = HandNLP(ctrl)
    its = []
    for x in X:
        u = ctrl.act(x)
        u_hand, step = hand.step(x)
        assert step.ok
        np.testing.assert_allclose(u_hand, u, atol=1e-6 * 20)
        its.append((ctrl.last_info.iterations, step.iterations))
    assert [a for a, _ in its[1:]] == [b for _, b in its[1:]]        # the cold first step starts elsewhere


def test_dompc_gets_idcontrols_ipopt_options_and_the_shifted_warm_start():
    pytest.importorskip("do_mpc")
    import casadi as ca

    from idcontrol.speed.peers import DoMPC, ipopt_options
    model, task = ic.identify("true", plant="pendulum"), TASKS["pendulum"]()
    X = closed_loop_states("nmpc", model, task, "pendulum", 4, 0, 0.0)
    ctrl = make_controller("nmpc", model, task)
    same = ipopt_options(ctrl)
    dm = DoMPC(ctrl, float(model.dt), X[0], same, shifted=True)
    given = dm.mpc.settings.nlpsol_opts
    assert all(given[k] == v for k, v in same.items() if k != "print_time")
    assert given["ipopt.mu_init"] == 1e-7 and given["ipopt.warm_start_init_point"] == "yes"
    default = DoMPC(ctrl, float(model.dt), X[0], None, shifted=False)
    assert "ipopt.mu_init" not in default.mpc.settings.nlpsol_opts
    ctrl.reset()
    for x in X[:2]:
        u, step = dm.step(x)
        assert step.ok and np.max(np.abs(u - ctrl.act(x))) / 20 < 1e-4
    prev = dm.mpc._opt_x(ca.DM(dm.mpc.opt_x_num.cat))
    dm.shift_warm_start(X[2])
    now = dm.mpc.opt_x_num
    v = lambda dm: dm.full().ravel()  # noqa: E731
    np.testing.assert_allclose(v(now["_x", 0, 0, -1]), X[2])
    N = task.horizon
    for k in range(1, N + 1):
        np.testing.assert_allclose(v(now["_x", k, 0, -1]), v(prev["_x", min(k + 1, N), 0, -1]))
    for k in range(N):
        np.testing.assert_allclose(v(now["_u", k, 0]), v(prev["_u", min(k + 1, N - 1), 0]))


# --- states, kinds, options ------------------------------------------------------------------------------

def test_noisy_states_are_the_noisy_measurements():
    model, task = ic.identify("true", plant="pendulum"), TASKS["pendulum"]()
    clean = closed_loop_states("mpc", model, task, "pendulum", 20, 0, 0.0)
    noisy = closed_loop_states("mpc", model, task, "pendulum", 20, 0, 0.01)
    d0 = np.abs(noisy[0] - clean[0]) / ic.envs.plant_spec("pendulum").state_scale(4)  # the same start, with noise
    assert 0 < d0.max() < 0.05
    assert not np.allclose(noisy, clean)


def test_state_kinds_follow_their_definitions():
    task = TASKS["cart"]()
    X = np.array([[0.0, 0.0], [20.0, 5.0], [28.9, 0.05], [29.0, 0.0], [27.0, -1.0]])
    N = task.horizon
    free = np.zeros((N, 1))
    at_bound = free.copy()
    at_bound[3] = task.u_max
    near_wall = np.zeros((N + 1, 2))
    near_wall[5, 0] = task.x_max[0] - 1e-4
    plans_u = [free, at_bound, free, free, free]
    plans_x = [np.zeros((N + 1, 2)), None, near_wall, np.zeros((N + 1, 2)), None]
    k = state_kinds(X, plans_u, plans_x, task, "cart")
    np.testing.assert_array_equal(k["near target"], [False, False, True, True, False])
    np.testing.assert_array_equal(k["transient"], [True, True, False, False, False])
    np.testing.assert_array_equal(k["bounds active"], [False, True, True, False, False])
    assert k["all"].all() and list(k) == list(STATE_KINDS)


def test_supports_reads_the_options_dataclass():
    assert supports("nmpc", {"solver": "ipopt"}) and supports("mpc", {"eps_abs": 1e-4})
    assert not supports("nmpc", {"solver": "no-such-solver"})
    assert not supports("mpc", {"no_such_option": 1})


@pytest.mark.parametrize("argv, message", [
    (["--tasks", "cartt"], "cartt"),
    (["--nmpc-tasks", "pendulum_hardd"], "pendulum_hardd"),
    (["--sections", "linear,speedy"], "speedy"),
    (["--states", "1"], "n_states"),
    (["--noise", "0,2"], "noise"),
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
    with pytest.raises(ConfigError, match="linear_tasks"):
        SpeedConfig(linear_tasks="cart")
    with pytest.raises(ConfigError, match="nmpc_fast"):
        SpeedConfig(nmpc_fast="rti")


def test_only_the_speed_command_loads_the_speed_package():
    """``idcontrol list`` and the scenarios' registry do not import idcontrol.speed or its peers' libraries."""
    import subprocess
    import sys
    code = ("import sys, io, contextlib; from idcontrol import cli\n"
            "with contextlib.redirect_stdout(io.StringIO()): assert cli.main(['list']) == 0\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('control', 'do_mpc', 'osqp', 'casadi', "
            "'daqp') or m.startswith('idcontrol.speed')))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"
    import idcontrol.speed as speed
    assert {"run_speed", "SpeedConfig", "main"} <= set(speed.__all__)
    assert speed.run_speed.__module__ == "idcontrol.speed.run"


# --- the hot-loop helpers the speed work added (idcontrol/control/_osqp.py) ---------------------------

def test_shift_index_gathers_what_shift_blocks_computes():
    from idcontrol.control.base import shift_blocks, shift_index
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
