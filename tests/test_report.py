"""Benchmark reports: numbers from the store, figures, a self-contained HTML page."""

import base64
import dataclasses
import json
import math
import re
import shutil
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from _html import html_problems
from _markdown import md_tables

from idcontrol.benchmark import RESULTS_FILE, RUN_FILE, load_results
from idcontrol.report import fit_score, leaderboard, write_report
from idcontrol.report.tables import fmt_ratio
from idcontrol.results import ResultsError, read_results

#: rows written by the benchmark before the results schema existed: an oracle, a cell, a failed cell
OLD_ROWS = Path(__file__).resolve().parent / "data" / "results_before_schema.jsonl"


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    """``idcontrol benchmark --smoke``, as a user runs it."""
    from idcontrol.cli import main
    out = tmp_path_factory.mktemp("smoke")
    assert main(["benchmark", "--smoke", "--out", str(out), "--workers", "2", "--no-progress"]) == 0
    return out


def test_smoke_benchmark_writes_a_report_with_the_numbers_of_that_run(smoke_run):
    out = smoke_run
    md = (out / "report.md").read_text()
    rows = load_results(out)
    cells = [r for r in rows if r.role == "cell"]
    assert cells and all(r.status == "ok" for r in rows)
    # recompute each leaderboard entry from the raw rows, independently of the report code
    groups = defaultdict(list)
    for r in cells:
        oracle = next(o for o in rows if o.key == r.oracle_key)
        # no ratio to an oracle that fell (LQR on the hard pendulum): its cost covers fewer steps
        ratio = math.nan if oracle.terminated else math.inf if r.terminated else r.cost / oracle.cost
        groups[(r.plant, r.condition, r.identifier, r.controller)].append(ratio)
    tables = [t for t in md_tables(md) if t[0][:4] == ["identifier", "controller", "cells", "median cost ratio"]]
    assert sum(1 for v in groups.values() if not math.isnan(v[0])) >= len(groups) / 2  # mostly real numbers
    seen = 0
    plants_in_order = [p for p in ("cart", "pendulum") if any(r.plant == p for r in cells)]
    conditions = ["nominal", "low-data"]
    assert len(tables) == len(plants_in_order) * len(conditions)
    for table, (plant, cond) in zip(tables, [(p, c) for p in plants_in_order for c in conditions]):
        for ident, ctrl, n, med, *_ in table[1:]:
            ratios = groups[(plant, cond, ident, ctrl)]
            assert int(n) == len(ratios) == 2
            known = [v for v in ratios if not math.isnan(v)]
            assert med == (fmt_ratio(float(np.median(known))) if known else "–")
            seen += 1
    assert seen == len(groups)
    # the solve times in the table are this run's
    lb = leaderboard(rows, "cart", "nominal")
    dmdc_mpc = next(b for b in lb if (b.identifier, b.controller) == ("dmdc", "mpc"))
    p50 = np.median([r.solve_time.p50 for r in cells if r.plant == "cart" and r.condition == "nominal"
                     and (r.identifier, r.controller) == ("dmdc", "mpc")])
    assert dmdc_mpc.solve_p50_ms == pytest.approx(1e3 * p50)
    # versions, machine and the command that reproduces it
    run = json.loads((out / RUN_FILE).read_text())
    assert "idcontrol benchmark --smoke" in md and run["command"] in md
    assert f"| numpy | {np.__version__} |" in md
    assert "usable_cpus" in md


def test_report_figures_exist_and_the_html_is_self_contained(smoke_run):
    out = smoke_run
    html = (out / "report.html").read_text()
    figures = sorted((out / "figures").glob("*.png"))
    names = {f.stem for f in figures}
    assert {"heatmap_cart", "heatmap_pendulum", "data_efficiency", "fit_vs_cost", "signal_vs_cost", "solve_times",
            "best_worst_cart", "best_worst_pendulum"} <= names
    srcs = re.findall(r'<img [^>]*src="([^"]+)"', html)
    assert len(srcs) == len(figures)
    for src in srcs:
        assert src.startswith("data:image/png;base64,")
        assert base64.b64decode(src.split(",", 1)[1])[:8] == b"\x89PNG\r\n\x1a\n"
    assert not re.search(r'(src|href)="(https?:|//)', html)  # nothing fetched from elsewhere
    for f in figures:
        assert f.stat().st_size > 10_000  # a drawn figure, not an empty canvas
    md = (out / "report.md").read_text()
    for f in figures:
        assert f"](figures/{f.name})" in md


def test_the_report_of_the_smoke_benchmark_is_valid_html(smoke_run):
    assert html_problems(smoke_run / "report.html") == []


def test_report_of_a_store_alone_and_into_another_folder(smoke_run, tmp_path):
    # a copy of the results without run.json: every row is reported, labelled by its own condition
    src = tmp_path / "copy"
    src.mkdir()
    shutil.copy(smoke_run / RESULTS_FILE, src / RESULTS_FILE)
    shutil.copytree(smoke_run / "trajectories", src / "trajectories")
    paths = write_report(src / RESULTS_FILE, tmp_path / "elsewhere")
    assert paths.markdown.parent == tmp_path / "elsewhere" and paths.html.exists()
    assert paths.n_rows == len(load_results(smoke_run))
    assert "| machine |" in paths.markdown.read_text()


_, _CELL, _FAILED = read_results(OLD_ROWS).values()


def _row(key, ratio, *, ident="dmdc", ctrl="mpc", status="ok", success=True, cond="nominal", n_viol=0):
    """A cart cell with the given cost ratio (the stored cell of OLD_ROWS with these fields changed)."""
    exp = dataclasses.replace(_CELL.experiment, identifier=ident, controller=ctrl)
    if status != "ok":
        return dataclasses.replace(_FAILED, key=key, condition=cond, experiment=exp, error="boom")
    return dataclasses.replace(
        _CELL, key=key, condition=cond, experiment=exp, cost_ratio=ratio, fit_time=0.01,
        metrics=dataclasses.replace(_CELL.metrics, success=success, n_violations=n_viol),
        solve_time=dataclasses.replace(_CELL.solve_time, p50=1e-3, p95=2e-3))


def test_leaderboard_counts_failures_and_falls_as_infinitely_expensive():
    rows = [_row("a", 1.01), _row("b", 1.03), _row("c", math.inf, success=False), _row("d", None, status="failed"),
            _row("e", 1.02, n_viol=4),
            _row("f", 1.5, ident="sindyc"), _row("g", 1.6, ident="sindyc")]
    board = leaderboard(rows, "cart")
    # 2 of 5 dmdc cells are inf: median 1.03; ranked rows (every cell succeeded) come first (issue 14)
    assert [b.identifier for b in board] == ["sindyc", "dmdc"]
    assert board[0].ranked and not board[1].ranked
    d = board[1]
    assert d.n == 5 and d.n_failed == 1 and d.median_ratio == pytest.approx(1.03)
    assert d.ratio_p25 == pytest.approx(1.02) and math.isinf(d.ratio_p75)
    assert d.success_rate == pytest.approx(3 / 5)
    assert d.violations == pytest.approx(4 / 4)  # mean over the cells that ran
    worse = leaderboard(rows + [_row("h", math.inf, success=False)], "cart")
    assert math.isinf(next(b for b in worse if b.identifier == "dmdc").median_ratio)
    assert fmt_ratio(math.inf) == "∞" and fmt_ratio(float("nan")) == "–" and fmt_ratio(1.00049) == "1.0005"
    assert leaderboard(rows, "pendulum") == []


def test_fit_score_uses_the_k_step_error_nearest_the_mpc_horizon():
    scores = dataclasses.replace(_CELL.scores, horizons=(1, 25, 50),
                                 k_step_nrmse=((0.1, 0.3), (0.2, math.nan), (9.0, 9.0)))
    value, name = fit_score(dataclasses.replace(_CELL, scores=scores))
    assert value == pytest.approx(0.2) and name.startswith("25-step")
    assert math.isnan(fit_score(dataclasses.replace(_CELL, scores=None))[0])
    # no k-step score: the free-run error
    free = dataclasses.replace(scores, horizons=(), k_step_nrmse=(), free_run_nrmse_per_state=(0.5, 1.5))
    value, name = fit_score(dataclasses.replace(_CELL, scores=free))
    assert value == pytest.approx(1.0) and name.startswith("free-run")


def test_report_of_an_empty_store_says_so(tmp_path):
    (tmp_path / RESULTS_FILE).write_text("")
    with pytest.raises(Exception, match="no result rows"):
        write_report(tmp_path / RESULTS_FILE)
    with pytest.raises(FileNotFoundError, match="results"):
        write_report(tmp_path / "nowhere")


def test_a_row_that_breaks_the_schema_stops_the_report_naming_file_line_and_field(tmp_path):
    lines = OLD_ROWS.read_text().splitlines()
    doc = json.loads(lines[1])
    doc["metrics"]["n_violations"] = "several"
    (tmp_path / RESULTS_FILE).write_text("\n".join([lines[0], json.dumps(doc), lines[2]]) + "\n")
    with pytest.raises(ResultsError, match=r"results\.jsonl:2: metrics\.n_violations: expected an int, "
                                           r"received 'several'"):
        write_report(tmp_path)


def test_report_of_rows_written_before_the_schema(tmp_path):
    shutil.copy(OLD_ROWS, tmp_path / RESULTS_FILE)
    paths = write_report(tmp_path)
    md = paths.markdown.read_text()
    assert paths.n_rows == 3
    # the failed cell is listed with its reason and counts as infinitely costly beside the cell that ran: every
    # quartile of (1.0, ∞) lies above the finite value (interpolating towards ∞ gave 2.5e+299 before)
    assert "| cart | nominal | dmdc | mpc | 0 | OptionError: identify('dmdc') got unknown option(s) 'svd_rnak'" in md
    tables = [t for t in md_tables(md) if t[0][:4] == ["identifier", "controller", "cells", "median cost ratio"]]
    assert [row[:5] for row in tables[0][1:]] == [["dmdc", "mpc", "2", "∞", "∞ – ∞"]]
    # none of them carries a stored verdict: each is judged from its stored metrics, and the report says so
    assert "3 of 3 rows were written before rows stored their verdict" in md
    assert "3 rows carry no stored verdict (written before rows stored one) and are judged from their stored " \
           "metrics: cart/dmdc+mpc, cart/true+mpc." in md
