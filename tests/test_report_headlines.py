"""The report's first screen and its figures: the headline table, the document's order, the heat maps' colour
scale, the direct-against-identified figure, and the HTML checked by a parser and a conformance checker.

The rows are made up from a stored cell (nothing is run: fast); every number the tests
expect is computed here from the ratios the rows are given.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import html5lib
import numpy as np
import pytest
from _html import html_problems
from _markdown import md_tables

from idcontrol.benchmark import RESULTS_FILE, ResultStore
from idcontrol.control import CONTROLLERS
from idcontrol.report import figures as report_figures
from idcontrol.report import write_report
from idcontrol.report.tables import (
    HEADLINE_COLUMNS,
    HeadlineColumn,
    LeaderboardRow,
    fmt,
    fmt_ratio,
    headline,
    headline_table,
    is_direct,
    leaderboard,
)
from idcontrol.results import read_results
from idcontrol.verdict import judge

OLD_ROWS = Path(__file__).resolve().parent / "data" / "results_before_schema.jsonl"
_ORACLE, _CELL, _ = read_results(OLD_ROWS).values()
N_STEPS = _CELL.metrics.n_steps
NBSP = "\u00a0"


def _cell(key, ratio, *, ident="dmdc", ctrl="mpc", cond="nominal", seed=0, opts=None, fallbacks=0, violation=0.0,
          terminated=False, n_train=500, train_noise=0.0):
    """A stored cart cell with this cost ratio and these counts, judged by the verdict as the benchmark does."""
    exp = dataclasses.replace(_CELL.experiment, identifier=ident, identifier_options=opts or {}, controller=ctrl,
                              seed=seed, n_train=n_train, train_noise=train_noise)
    cost = _ORACLE.cost * ratio
    metrics = dataclasses.replace(_CELL.metrics, cost=cost, terminated=terminated, n_fallbacks=fallbacks,
                                  max_violation=violation, n_violations=3 if violation else 0)
    return dataclasses.replace(_CELL, key=key, condition=cond, experiment=exp, cost=cost, terminated=terminated,
                               cost_ratio=ratio, metrics=metrics, verdict=judge(metrics, cost_ratio=ratio),
                               trajectory=None)


#: condition -> (identifier, controller, the ruler's mass factor) -> per seed: ratio, or (ratio, changes of _cell)
GRID = {
    # told apart: SINDYc's interquartile range lies 5 % above DMDc's; a ruler 13 % above the oracle
    "nominal": {("dmdc", "mpc", None): [1.0010, 1.0012, 1.0014],
                ("sindyc", "mpc", None): [1.0500, 1.0510, 1.0520],
                ("true", "mpc", 1.3): [1.1300, 1.1300, 1.1300]},
    # not told apart: the two ranges overlap
    "noisy": {("dmdc", "mpc", None): [1.0100, 1.0110, 1.0120],
              ("sindyc", "mpc", None): [1.0105, 1.0115, 1.0125]},
    # fallback-heavy: DMDc's solver failed in half of its steps (the backup LQR made it cheap); SINDYc fell back
    # in 2 of 60 steps, within the 5 % the rule allows
    "starved": {("dmdc", "mpc", None): [(1.0005, {"fallbacks": N_STEPS // 2})] * 3,
                ("sindyc", "mpc", None): [(1.0300, {"fallbacks": 2})] * 3},
    # nothing ranked: DMDc fell in one seed, SINDYc broke a bound in every seed
    "hard": {("dmdc", "mpc", None): [(math.inf, {"terminated": True}), 1.0200, 1.0300],
             ("sindyc", "mpc", None): [(1.0100, {"violation": 0.5})] * 3},
}


def _rows(grid) -> list:
    rows = [_ORACLE]
    for cond, combos in grid.items():
        for (ident, ctrl, mass), seeds in combos.items():
            opts = {"param_scale": {"mass": mass}} if mass else None
            for seed, spec in enumerate(seeds):
                ratio, changes = spec if isinstance(spec, tuple) else (spec, {})
                rows.append(_cell(f"{cond}-{ident}-{ctrl}-{mass}-{seed}", ratio, ident=ident, ctrl=ctrl, cond=cond,
                                  seed=seed, opts=opts, **changes))
    return rows


def _store(base: Path, rows) -> Path:
    store = ResultStore(base / RESULTS_FILE)
    for r in rows:
        store.append(r)
    return base


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    """The report of the small store of :data:`GRID`."""
    base = _store(tmp_path_factory.mktemp("headlines"), _rows(GRID))
    return write_report(base)


def _headline_rows(md: str) -> dict[str, dict[str, str]]:
    table = next(t for t in md_tables(md) if t[0][:3] == ["task", "condition", "best identified"])
    return {line[1]: dict(zip(table[0], line)) for line in table[1:]}


def _quartiles(values):
    return np.percentile(values, [25, 50, 75])


# --- the headline table -----------------------------------------------------------------------------------

def test_the_headline_table_has_one_row_per_task_and_condition_with_the_best_model_and_its_rulers(report):
    md = report.markdown.read_text()
    rows = _headline_rows(md)
    assert list(rows) == list(GRID)
    assert list(next(iter(rows.values()))) == [c.head for c in HEADLINE_COLUMNS if c.shown is None]
    nominal = rows["nominal"]
    p25, med, p75 = _quartiles(GRID["nominal"][("dmdc", "mpc", None)])
    assert nominal["best identified"] == "dmdc + mpc" and nominal["cost ratio"] == fmt_ratio(med)
    assert nominal["IQR over seeds"] == f"{fmt_ratio(p25)} – {fmt_ratio(p75)}"
    second = np.median(GRID["nominal"][("sindyc", "mpc", None)])
    assert nominal["second"] == f"sindyc + mpc {fmt_ratio(second)}"
    assert nominal["told apart"] == "yes (no horizon check)"         # the store has no horizon checks
    assert nominal["bounds kept"] == "100 %" and nominal["fallback steps"] == "0 %"
    assert nominal["rulers"] == NBSP.join(["mass", "×1.3", fmt_ratio(1.13)])
    assert rows["noisy"]["told apart"] == "no: within spread" and rows["noisy"]["rulers"] == "–"


def test_a_fallback_heavy_model_is_not_best_however_cheap_and_the_best_shows_its_own_fallback_share(report):
    starved = _headline_rows(report.markdown.read_text())["starved"]
    # DMDc's median (1.0005) is lower, but half its steps came from the backup: SINDYc is the best model
    assert starved["best identified"] == "sindyc + mpc" and starved["cost ratio"] == fmt_ratio(1.03)
    share = fmt(100 * 2 / N_STEPS)
    assert starved["fallback steps"] == f"{share} % / {share} %"
    assert starved["second"] == "–" and starved["told apart"] == "–"


def test_without_a_ranked_model_the_row_names_the_closest_and_the_share_of_seeds_that_kept_the_bounds(report):
    hard = _headline_rows(report.markdown.read_text())["hard"]
    # DMDc succeeded in 2 of 3 seeds, SINDYc in none: DMDc is the closest; its fall counts as leaving the bounds
    assert hard["best identified"] == f"none ranked; closest: dmdc{NBSP}+{NBSP}mpc, 2/3 ok"
    assert hard["cost ratio"] == fmt_ratio(1.03) and hard["IQR over seeds"] == f"{fmt_ratio(1.025)} – ∞"
    assert hard["bounds kept"] == "67 %"
    board = leaderboard(_rows({"hard": GRID["hard"]}), task="cart", condition="hard")
    assert {b.identifier: b.bounds_kept for b in board} == {"dmdc": pytest.approx(2 / 3), "sindyc": 0.0}


def _board_row(ident, p25, med, p75, controller="mpc"):
    return LeaderboardRow(identifier=ident, controller=controller, n=5, median_ratio=med, ratio_p25=p25,
                          ratio_p75=p75, success_rate=1.0, violations=0.0, solve_p50_ms=1.0, solve_p95_ms=1.0,
                          fit_ms=1.0, n_failed=0, successes=(True,) * 5, bounds_kept=1.0, fallback_median=0.0,
                          fallback_max=0.0)


def test_told_apart_in_the_table_weighs_the_oracles_horizon_error_and_a_column_is_one_line_to_add():
    first, second = _board_row("dmdc", 1.0000, 1.0005, 1.0010), _board_row("sindyc", 1.0015, 1.0023, 1.0030)
    within = headline("cart", "nominal", [first, second], horizon={"mpc": 0.003})
    beyond = headline("cart", "nominal", [first, second], horizon={"mpc": 0.001})
    head, body = headline_table([within, beyond])
    told = head.index("told apart")
    assert [line[told] for line in body] == ["no: within horizon error (0.3 %)", "yes"]
    seeds = HeadlineColumn("seeds", lambda h: str(h.shown.n))
    head, body = headline_table([within], HEADLINE_COLUMNS + (seeds,))
    assert head[-1] == "seeds" and body[0][-1] == "5"


# --- the document's order ---------------------------------------------------------------------------------

def _body_children(path: Path):
    tree = html5lib.parse(path.read_bytes(), namespaceHTMLElements=False)
    return [el for el in tree.find("body")]


def test_the_page_opens_with_the_title_one_paragraph_and_the_headline_table(report):
    children = _body_children(report.html)
    assert [el.tag for el in children[:3]] == ["h1", "p", "table"]
    assert children[2].get("id") == "headlines"
    assert len(" ".join(children[1].itertext()).split()) <= 60              # one short paragraph
    # the sentences of the headlines and the definitions follow, folded
    folds = [el for el in children if el.tag == "details"]
    assert [" ".join(f.find("summary").itertext()) for f in folds[:2]] == [
        "The headlines in words", "How to read this report: the run, the cost ratio, success, fallbacks"]
    assert all(f.get("open") is None for f in folds[:2])
    words = [li for li in folds[0].iter("li")]
    assert len(words) == len(GRID) and "".join(words[0].itertext()).startswith("cart, nominal: best dmdc + mpc")
    # then data efficiency (no direct rows: no figure of them), before the leaderboards
    headings = [" ".join(el.itertext()) for el in children if el.tag == "h2"]
    assert headings[:2] == ["Data efficiency", "Leaderboard: cart"] and "Direct against identified" not in headings
    md = report.markdown.read_text().splitlines()
    assert md[0].startswith("# ") and md[1] == "" and md[2] and md[3] == "" and md[4].startswith("| task |")


# --- the colour scale of the heat maps --------------------------------------------------------------------

def test_the_colour_scale_is_logarithmic_in_the_excess_cost():
    pos = report_figures.excess_position
    lo, hi = report_figures.EXCESS_SCALE
    assert pos(1.0) == 0.0 == pos(1.0 + lo / 10) and pos(1.0 + hi) == 1.0 == pos(1e6)
    # a decade of excess cost is a fifth of the scale: 1.001, 1.01, 1.1, 2 are equally spaced
    steps = np.diff([pos(1.0 + e) for e in (1e-4, 1e-3, 1e-2, 1e-1, 1.0, 10.0)])
    assert steps == pytest.approx([0.2] * 5)
    # a 5 % ruler lies more than half the scale from a perfect model, a 30 % ruler (1.13) further
    assert pos(1.05) - pos(1.0) > 0.5 and pos(1.13) > pos(1.05) + 0.05
    assert pos(0.95) == pytest.approx(pos(1.05))          # below 1: by its distance from the oracle
    assert math.isnan(pos(math.inf)) and math.isnan(pos(math.nan))


def _heatmap_figure(monkeypatch, tmp_path, rows, **kw):
    """Draw the heat map of ``rows`` and return the figure (kept open)."""
    kept = {}
    monkeypatch.setattr(report_figures, "_save", lambda fig, path: kept.setdefault("fig", fig) and path)
    args = dict(plant="cart", conditions=["nominal"], identifiers=["dmdc", "sindyc", "edmdc"], controllers=["mpc"],
                skipped=set()) | kw
    report_figures.heatmap(rows, path=tmp_path / "h.png", **args)
    return kept["fig"]


def test_in_the_heat_map_a_5_percent_cell_and_a_perfect_one_are_far_apart_and_special_cells_have_own_colours(
        monkeypatch, tmp_path):
    import matplotlib.pyplot as plt
    from matplotlib.colors import to_rgba
    rows = ([_cell(f"d{s}", 1.0, seed=s) for s in range(3)]
            + [_cell(f"s{s}", 1.05, ident="sindyc", seed=s) for s in range(3)]
            + [_cell(f"e{s}", math.inf, ident="edmdc", seed=s, terminated=True) for s in range(3)]
            + [_cell(f"m{s}", 1.01, ident="mlp", seed=s, violation=0.5 if s == 0 else 0.0) for s in range(3)])
    # five methods: a bar tall enough for its 5 % mark
    fig = _heatmap_figure(monkeypatch, tmp_path, rows, controllers=["mpc", "lqr"],
                          identifiers=["dmdc", "sindyc", "edmdc", "mlp", "residual"])
    ax = fig.axes[0]
    rgba = ax.images[0].get_array()
    cmap = plt.get_cmap(report_figures.EXCESS_CMAP)
    perfect, ruler, fell, no_lqr = (tuple(rgba[i, j]) for i, j in ((0, 0), (1, 0), (2, 0), (0, 1)))
    assert perfect == pytest.approx(cmap(report_figures.excess_position(1.0)))
    assert ruler == pytest.approx(cmap(report_figures.excess_position(1.05)))
    assert np.linalg.norm(np.subtract(perfect[:3], ruler[:3])) > 0.6      # far apart in RGB (at most 1.73)
    assert fell == pytest.approx(to_rgba(report_figures.CELL_COLORS["∞"][0]))
    assert no_lqr == pytest.approx(to_rgba(report_figures.CELL_COLORS["n/a"][0]))
    # the numbers stay in the cells; the colour bar is labelled at the decades and at 5 %
    texts = [t.get_text() for t in ax.texts]
    assert texts[:2] == [fmt_ratio(1.0), "n/a"] and fmt_ratio(1.05) in texts and "∞\n0/3 ok" in texts
    bar = fig.axes[-1]
    labels = [t.get_text() for t in bar.get_yticklabels()]
    assert labels == ["≤ 0.01 %", "0.1 %", "1 %", "5 %", "10 %", "100 %", "≥ 1000 %"]
    assert "excess cost" in bar.get_ylabel()
    # a finite ratio whose seeds did not all succeed (MLP broke a bound in one) is outlined, not only coloured
    assert f"{fmt_ratio(1.01)}\n2/3 ok" in texts
    outlined = [p.get_xy() for p in ax.patches if p.get_linestyle() == "--"]
    assert outlined == [pytest.approx((-0.45, 3 - 0.45))]
    assert {t.get_text() for t in fig.legends[0].get_texts()} == {report_figures.CELL_COLORS[k][1]
                                                                  for k in ("∞", "n/a")} | {
        "dashed: not every seed succeeded (k/n ok)"}
    plt.close(fig)


# --- direct against identified ----------------------------------------------------------------------------

@pytest.fixture()
def toy_direct(monkeypatch):
    """A controller kind registered as built directly from data (the report knows it by its class alone)."""
    monkeypatch.setitem(CONTROLLERS, "toy_direct", ("tests._toys", "ToyDirect", "a PD law marked direct (a toy)"))
    return "toy_direct"


#: per (controller, n_train, train_noise): the seeds' ratios of the direct rows and of DMDc + MPC
DATA = {("toy_direct", 100, 0.0): [1.20, 1.30, 1.40], ("toy_direct", 500, 0.0): [1.02, 1.03, 1.04],
        ("toy_direct", 500, 0.02): [1.50, 1.60, 1.70],
        ("mpc", 100, 0.0): [1.010, 1.011, 1.012], ("mpc", 500, 0.0): [1.001, 1.002, 1.003],
        ("mpc", 500, 0.02): [1.10, 1.11, 1.12]}


def test_direct_rows_get_their_figure_first_and_a_column_of_the_headline_table(toy_direct, tmp_path, monkeypatch):
    assert is_direct(toy_direct) and not is_direct("mpc") and not is_direct("not registered")
    rows = [_ORACLE] + [_cell(f"{ctrl}-{n}-{noise}-{s}", v, ctrl=ctrl, seed=s, n_train=n, train_noise=noise,
                              cond=f"n{n} noise {noise}") for (ctrl, n, noise), vs in DATA.items()
                        for s, v in enumerate(vs)]
    kept = {}
    real_save = report_figures._save

    def keep(fig, path):
        kept[path.stem] = [(ax.get_title(), {ln.get_label(): list(ln.get_ydata()) for ln in ax.lines
                                             if not ln.get_label().startswith("_")}) for ax in fig.axes]
        return real_save(fig, path)

    monkeypatch.setattr(report_figures, "_save", keep)
    paths = write_report(_store(tmp_path, rows))
    assert "direct_vs_identified" in paths.figures
    panels = dict(kept["direct_vs_identified"])
    assert list(panels) == ["cart · training-data noise 0 %", "cart · training-data noise 2 %"]
    clean = panels["cart · training-data noise 0 %"]
    # the curves are the medians of the excess cost, per training length (a direct row is not an identified model)
    assert clean["toy_direct (direct)"] == pytest.approx([100 * 0.30, 100 * 0.03])
    assert clean["dmdc + mpc"] == pytest.approx([100 * 0.011, 100 * 0.002])
    assert panels["cart · training-data noise 2 %"]["toy_direct (direct)"] == pytest.approx([60.0])
    # the figure comes first, before data efficiency; the headline table gets a column of the best direct row
    children = _body_children(paths.html)
    headings = [" ".join(el.itertext()) for el in children if el.tag == "h2"]
    assert headings[:2] == ["Direct against identified", "Data efficiency"]
    rows_md = _headline_rows(paths.markdown.read_text())
    first = rows_md["n500 noise 0.0"]
    assert first["best identified"] == "dmdc + mpc" and first["best direct"] == f"toy_direct {fmt_ratio(1.03)}"


# --- the HTML is valid ------------------------------------------------------------------------------------

def test_the_report_is_valid_html(report):
    assert html_problems(report.html) == []
