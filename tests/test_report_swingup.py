"""The report of a swing-up grid: time to upright, why a seed did not succeed, and the filmstrip figure.

The rows and trajectories are made up (no NMPC is run: fast), but every number the
report prints is checked against what the rows and the trajectories say.
"""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import numpy as np
import pytest
from _markdown import md_tables

from idcontrol import plotting
from idcontrol.benchmark import RESULTS_FILE, ResultStore
from idcontrol.benchmark.store import save_arrays
from idcontrol.control import TASKS
from idcontrol.experiment import Experiment
from idcontrol.report import figures as report_figures
from idcontrol.report import write_report
from idcontrol.report.tables import why_not
from idcontrol.results import read_results
from idcontrol.verdict import describe_rule, judge

OLD_ROWS = Path(__file__).resolve().parent / "data" / "results_before_schema.jsonl"
_ORACLE, _CELL, _FAILED = read_results(OLD_ROWS).values()

DT = 0.02
N = 350
RULE = TASKS["pendulum_swingup"]().success_rule
RATIONAL = {"library": "circle", "degree": 2, "denominator": "circle", "discrete": True}


def _swing(t_up: float, x_amp: float = 0.5) -> np.ndarray:
    """States (N + 1, 4): from hanging (theta = pi) to upright by ``t_up`` s, the cart swinging by ``x_amp`` m."""
    t = np.arange(N + 1) * DT
    s = np.clip(t / t_up, 0.0, 1.0)
    theta = np.pi * (1 - s) ** 2 * (1 + 2 * s)           # smooth, 0 with zero slope at t_up
    x = x_amp * np.sin(2 * np.pi * t / t_up) * (t < t_up)
    return np.column_stack([x, np.gradient(x, DT), theta, np.gradient(theta, DT)])


def _never_up() -> np.ndarray:
    """States of a run that never gets the pole up: swings about hanging, the cart past the 2.4 m bound."""
    t = np.arange(N + 1) * DT
    theta = np.pi + 1.2 * np.sin(2.5 * t)
    x = 2.6 * np.sin(0.5 * t)
    return np.column_stack([x, np.gradient(x, DT), theta, np.gradient(theta, DT)])


def _row(base: Path, key: str, role: str, identifier: str, x: np.ndarray, *, seed: int = 0, oracle_key=None,
         cost: float, oracle_cost: float | None = None):
    """A stored row of the swing-up grid with trajectory ``x``; its metrics follow from ``x`` and the task's rule."""
    task = TASKS["pendulum_swingup"]()
    viol = np.maximum(0.0, np.maximum(x - task.x_max, task.x_min - x)).max(axis=1)
    t_up = RULE.time_to_upright(x, DT)
    success = bool(RULE.passed(x, DT) and viol.max() <= 1e-3)
    exp = Experiment(plant="pendulum_swingup", task="pendulum_swingup",
                     signal="prbs" if role == "oracle" else "energy_pumping", n_train=500 if role == "oracle" else 1000,
                     identifier=identifier, identifier_options=RATIONAL if identifier == "sindyc" else {},
                     controller="nmpc", controller_options={"max_iter": 1000}, n_steps=N, seed=seed)
    u = np.zeros((N, 1))
    save_arrays(base / "trajectories" / f"{key}.npz", {
        "x": x, "u": u, "y": x, "x_ref": np.zeros(4), "u_ref": np.zeros(1), "solve_times": np.full(N, 0.01),
        "dt": np.array(DT), "x_min": task.x_min, "x_max": task.x_max, "u_min": task.u_min, "u_max": task.u_max,
        "state_names": np.array(["x", "x_dot", "theta", "theta_dot"]), "input_names": np.array(["force"])})
    metrics = dataclasses.replace(_CELL.metrics, cost=cost, success=success, terminated=False, n_steps=N,
                                  time_to_upright=t_up, n_violations=int(np.sum(viol > 1e-9)),
                                  max_violation=float(viol.max()), n_invalid_actions=0,
                                  rule_passed=bool(RULE.passed(x, DT)), rule=describe_rule(RULE))
    template = _ORACLE if role == "oracle" else _CELL
    ratio = 1.0 if role == "oracle" else cost / oracle_cost
    return dataclasses.replace(
        template, key=key, role=role, condition="" if role == "oracle" else "nominal", experiment=exp,
        oracle_key=oracle_key, cost=cost, terminated=False, metrics=metrics, verdict=judge(metrics, cost_ratio=ratio),
        cost_ratio=ratio, oracle_cost=oracle_cost,
        oracle_terminated=None if role == "oracle" else False,
        solve_time=dataclasses.replace(_CELL.solve_time, dt=DT), trajectory=f"trajectories/{key}.npz")


@pytest.fixture()
def swingup_store(tmp_path):
    """Seed 0 of a swing-up grid: the oracle, SINDYc (up at 3.2 s), DMDc and EDMDc (never up)."""
    states = {"oracle": _swing(3.2), "sindyc": _swing(3.2, 0.52), "dmdc": _never_up(),
              "edmdc": _never_up()[:, [0, 1, 2, 3]] * [0.9, 0.9, 1.0, 1.0]}
    oracle = _row(tmp_path, "o0", "oracle", "true", states["oracle"], cost=100.0)
    rows = [oracle,
            _row(tmp_path, "s0", "cell", "sindyc", states["sindyc"], oracle_key="o0", cost=100.2, oracle_cost=100.0),
            _row(tmp_path, "d0", "cell", "dmdc", states["dmdc"], oracle_key="o0", cost=2150.0, oracle_cost=100.0),
            _row(tmp_path, "e0", "cell", "edmdc", states["edmdc"], oracle_key="o0", cost=461.0, oracle_cost=100.0)]
    store = ResultStore(tmp_path / RESULTS_FILE)
    for r in rows:
        store.append(r)
    return tmp_path, {r.key: r for r in rows}, states


def _md_table(md: str, first_header: str) -> list[list[str]]:
    """The first Markdown table of ``md`` whose first column is ``first_header`` (header row included)."""
    return next(t for t in md_tables(md) if t[0][0] == first_header)


def test_the_report_of_a_swingup_grid_has_upright_times_reasons_and_a_filmstrip(swingup_store, monkeypatch):
    base, rows, states = swingup_store
    drawn = {}
    real = report_figures.plot_filmstrip

    def spy(runs, **kw):
        fig = real(runs, **kw)
        drawn.update(runs=dict(runs), fig=fig)
        return fig

    monkeypatch.setattr(report_figures, "plot_filmstrip", spy)
    paths = write_report(base)
    md, html = paths.markdown.read_text(), paths.html.read_text()
    # the rows' own verdicts (the task's rule on the trajectories): SINDYc and the oracle up before 3.2 s,
    # DMDc and EDMDc never held upright
    t_up, t_oracle = rows["s0"].metrics.time_to_upright, rows["o0"].metrics.time_to_upright
    assert rows["s0"].success and 2.5 < t_up <= 3.2 and not rows["d0"].success
    board = _md_table(md, "identifier")
    head = board[0]
    assert "upright [s]" in head and "why not" in head
    by = {line[0]: dict(zip(head, line)) for line in board[1:]}
    assert by["sindyc"]["upright [s]"] == f"{t_up:.2f}" and by["sindyc"]["rank"] == "1"
    assert by["sindyc"]["why not"] == "–"
    assert by["dmdc"]["rank"] == "not ranked" and by["dmdc"]["success"] == "0 %"
    assert by["dmdc"]["why not"] == "never held upright (1/1), broke a state bound (1/1)"
    assert by["edmdc"]["why not"] == "never held upright (1/1)"           # its cart stayed within 2.4 m
    assert by["dmdc"]["median cost ratio"] == "21.5"      # a finite ratio, shown, but not ranked
    oracle_table = _md_table(md, "oracle (true model +)")
    assert dict(zip(oracle_table[0], oracle_table[1]))["upright [s]"] == f"{t_oracle:.2f}"
    headline = next(ln for ln in md.splitlines() if ln.startswith("- **pendulum_swingup, nominal**"))
    assert "best sindyc + nmpc" in headline and f"upright after {t_up:.2f} s" in headline
    assert "dmdc + nmpc: never held upright" in headline
    # the failures section lists the cells that ran to the end without succeeding, with the reason
    assert ("| pendulum_swingup | nominal | dmdc | nmpc | 0 | never held upright and broke a state bound "
            "(by up to 0.2) |") in md
    # the filmstrip: best successful identified model, its oracle, a failing linear model (DMDc, listed first)
    name = "filmstrip_pendulum_swingup"
    assert paths.figures[name].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert f"](figures/{name}.png)" in md
    assert re.search(r'<img alt="filmstrip pendulum_swingup" src="data:image/png;base64,', html)
    caption = next(ln for ln in md.splitlines() if ln.startswith("*pendulum_swingup: the cart and the pole at 8"))
    assert "sindyc + nmpc" in caption and "the oracle" in caption and "dmdc + nmpc, which did not succeed" in caption
    labels = list(drawn["runs"])
    assert [lab.split(" ")[0] for lab in labels] == ["sindyc", "oracle:", "dmdc"]
    assert f"upright at {t_up:.2f} s" in labels[0] and f"upright at {t_oracle:.2f} s" in labels[1]
    assert "never held upright" in labels[2]
    # each row of the figure draws its stored trajectory: the pole of every panel at that instant's angle
    fig = drawn["fig"]
    rows_of_axes = [[ax for ax in sub.axes] for sub in fig.subfigs]
    assert len(rows_of_axes) == 3 and all(len(r) == 8 for r in rows_of_axes)
    for axes, key in zip(rows_of_axes, ("sindyc", "oracle", "dmdc")):
        x = states[key]
        for ax in axes:
            k = round(float(ax.get_title().split("=")[1].split()[0]) / DT)
            pole, = [ln for ln in ax.lines if ln.get_gid() == "pole"]
            px, py = pole.get_data()
            assert px == pytest.approx([x[k, 0], x[k, 0] + 2.0 * np.sin(x[k, 2])])
            assert py == pytest.approx([0.0, 2.0 * np.cos(x[k, 2])])
    # the last frames: SINDYc's pole upright, DMDc's not
    last = [[ln for ln in axes[-1].lines if ln.get_gid() == "pole"][0] for axes in rows_of_axes]
    assert last[0].get_ydata()[1] == pytest.approx(2.0) and last[2].get_ydata()[1] < 1.0


def test_a_grid_without_a_swingup_has_no_filmstrip_and_no_upright_column(tmp_path):
    (tmp_path / RESULTS_FILE).write_text(OLD_ROWS.read_text())
    paths = write_report(tmp_path)
    md = paths.markdown.read_text()
    assert not any(name.startswith("filmstrip") for name in paths.figures)
    assert "filmstrip" not in md and "upright [s]" not in md


def test_a_task_trained_on_its_own_signal_is_compared_on_that_signal(tmp_path):
    """The default grid trains the swing-up on energy pumping and the other tasks on PRBS: each task's
    headline and heat map use the signal that task was trained on (before, only the grid's first signal
    counted, and the swing-up's cells vanished from them)."""
    x = _swing(3.2)
    store = ResultStore(tmp_path / RESULTS_FILE)
    for key, ident, cost, ratio_of in (("po", "true", 100.0, None), ("pd", "dmdc", 101.0, 100.0)):
        row = _row(tmp_path, key, "oracle" if ident == "true" else "cell", ident, x, oracle_key=None if ratio_of
                   is None else "po", cost=cost, oracle_cost=ratio_of)
        exp = dataclasses.replace(row.experiment, plant="pendulum", task="pendulum_hard", signal="prbs",
                                  identifier_options={})
        store.append(dataclasses.replace(row, experiment=exp))
    for key, ident, cost, ratio_of in (("o0", "true", 100.0, None), ("s0", "sindyc", 100.2, 100.0)):
        store.append(_row(tmp_path, key, "oracle" if ident == "true" else "cell", ident, x,
                          oracle_key=None if ratio_of is None else "o0", cost=cost, oracle_cost=ratio_of))
    md = write_report(tmp_path).markdown.read_text()
    assert "**pendulum_hard, nominal** (training signal prbs): best dmdc + nmpc" in md
    assert "**pendulum_swingup, nominal** (training signal energy_pumping): best sindyc + nmpc" in md
    assert "one panel per condition (training signal energy_pumping)" in md


def test_why_not_names_the_reason_a_seed_did_not_succeed(swingup_store):
    _, rows, _ = swingup_store
    ok, never = rows["s0"], rows["d0"]
    assert why_not(ok) is None
    assert why_not(never) == "never held upright and broke a state bound (by up to 0.2)"

    def rejudged(row, **changes):
        metrics = dataclasses.replace(row.metrics, **changes)
        return dataclasses.replace(row, metrics=metrics, verdict=judge(metrics))

    assert why_not(rejudged(ok, rule_passed=False, time_to_upright=5.5)) == "upright too late"
    assert why_not(rejudged(never, terminated=True)) == "cart left the track"
    # the same rows stored before rows carried a verdict or the rule: judged from the stored metrics alone
    late = dataclasses.replace(ok, verdict=None, metrics=dataclasses.replace(
        ok.metrics, success=False, time_to_upright=5.5, rule_passed=None, rule=""))
    assert why_not(late) == "upright too late" and late.judged.judged == "stored metrics"
    # without a success rule (the cart): a bound broken; a failed cell: its error
    cart = dataclasses.replace(_CELL, metrics=dataclasses.replace(_CELL.metrics, success=False, max_violation=0.5))
    assert why_not(cart) == "broke a state bound (by up to 0.5)"
    assert why_not(_FAILED).startswith("error: OptionError: identify('dmdc') got unknown option(s)")


def test_filmstrip_of_several_runs_draws_each_row_at_the_same_instants():
    @dataclasses.dataclass
    class Run:
        x: np.ndarray
        dt: float = DT
        x_min: np.ndarray = dataclasses.field(default_factory=lambda: np.array([-2.4, -np.inf, -np.inf, -np.inf]))
        x_max: np.ndarray = dataclasses.field(default_factory=lambda: np.array([2.4, np.inf, np.inf, np.inf]))

    long, short = _swing(3.2), _never_up()[:176]            # the second run ended at 3.5 s
    fig = plotting.plot_filmstrip({"up": Run(long), "off": Run(short)}, n_frames=6)
    first, second = (list(sub.axes) for sub in fig.subfigs)
    assert [sub._suptitle.get_text() for sub in fig.subfigs] == ["up", "off"]
    times = [ax.get_title() for ax in first]
    assert times == [f"t = {t:.2f} s" for t in np.linspace(0, 7.0, 6)]
    assert [ax.get_title() for ax in second[:3]] == times[:3]       # the same instants while both ran
    for ax in second[3:]:                                             # then: when it ended, no pole
        assert not any(ln.get_gid() == "pole" for ln in ax.lines)
        assert any("ended at\n3.50 s" == t.get_text() for t in ax.texts)
    for ax, t in zip(second[:3], np.linspace(0, 7.0, 6)[:3]):
        k = round(t / DT)
        pole, = [ln for ln in ax.lines if ln.get_gid() == "pole"]
        assert pole.get_xdata()[1] == pytest.approx(short[k, 0] + 2.0 * math.sin(short[k, 2]))
        ghosts = [ln for ln in ax.lines if ln.get_gid() == "ghost"]
        assert len(ghosts) == list(second).index(ax)                 # the earlier instants, faint
    bounds = sorted({ln.get_xdata()[0] for ln in first[0].lines if ln.get_gid() == "bound"})
    assert bounds == pytest.approx([-2.4, 2.4])
    with pytest.raises(ValueError, match="empty dict"):
        plotting.plot_filmstrip({})
    with pytest.raises(ValueError, match="run 'bad'"):
        plotting.plot_filmstrip({"bad": Run(np.zeros((5, 2)))})
