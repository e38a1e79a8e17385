"""The swing-up in a benchmark grid: scenarios/benchmark_swingup.toml and a grid mixing it with the pendulum.

Expansion only (no NMPC runs here): the cells, their options, the oracles, the excludes.
"""

from __future__ import annotations

from pathlib import Path

from idcontrol.benchmark import BenchmarkConfig, expand_grid
from idcontrol.config import from_mapping, load_config
from idcontrol.experiment import make_task

ROOT = Path(__file__).resolve().parents[1]
RATIONAL = {"library": "circle", "degree": 2, "denominator": "circle", "discrete": True}
SWINGUP = {"n_train": 1000, "n_steps": 350, "signal": "energy_pumping",
           "identifier_options": {"sindyc": RATIONAL}, "controller_options": {"nmpc": {"max_iter": 1000}}}


def test_the_swingup_grid_file_expands_to_nmpc_on_three_models_against_nmpc_on_the_true_model():
    cfg = load_config(ROOT / "scenarios" / "benchmark_swingup.toml", BenchmarkConfig)
    grid = expand_grid(cfg)
    oracles = [c for c in grid.oracles if c.role == "oracle"]
    checks = [c for c in grid.oracles if c.role == "horizon_check"]
    assert (len(grid.cells), len(oracles), len(checks), len(grid)) == (15, 5, 1, 21)  # as the file's comment says
    assert not grid.skipped and grid.n_excluded == 0
    by_model = {}
    for c in grid.cells:
        e = c.experiment
        assert (e.plant, e.task, e.signal, e.controller) == ("pendulum_swingup", "pendulum_swingup",
                                                             "energy_pumping", "nmpc")
        assert (e.n_train, e.n_steps, e.controller_options) == (1000, 350, {"max_iter": 1000})
        assert make_task(e).success_rule is not None                  # judged by the upright rule
        by_model.setdefault(e.identifier, []).append(e.seed)
        assert e.identifier_options == (RATIONAL if e.identifier == "sindyc" else {})
    assert {m: sorted(s) for m, s in by_model.items()} == {m: [0, 1, 2, 3, 4] for m in ("sindyc", "dmdc", "edmdc")}
    # each cell's oracle: NMPC (same options) on the true model, same closed loop, seed and start
    okeys = {c.key: c.experiment for c in oracles}
    for c in grid.cells:
        o = okeys[c.oracle_key]
        assert (o.identifier, o.controller, o.controller_options, o.seed, o.n_steps, o.task) == (
            "true", "nmpc", {"max_iter": 1000}, c.experiment.seed, 350, "pendulum_swingup")
    check, = checks
    assert check.experiment.task_options == {"horizon": 240} and check.experiment.seed == 0
    smoke = expand_grid(cfg.smoke())
    assert len(smoke.cells) == 6 and {c.experiment.seed for c in smoke.cells} == {0, 1}


def test_a_grid_with_the_swingup_beside_the_pendulum_gets_its_own_signal_options_and_excludes():
    """How the default grid takes the swing-up in: per-plant signal and options, MPC and the data conditions
    excluded on it; the other plant's cells are those of the grid without it."""
    base = dict(plants=["pendulum"], tasks=["pendulum_tracking"], signals=["prbs"], identifiers=["sindyc", "dmdc"],
                controllers=["mpc", "nmpc"], seeds=2, evaluate=False,
                conditions=[{"name": "nominal"}, {"name": "low-data", "n_train": 100},
                            {"name": "mismatch", "mismatch": {"pendulum": {"masspole": 0.13}}}],
                exclude=[{"controller": "nmpc", "condition": "low-data"}])
    with_swingup = {**base, "plants": ["pendulum", "pendulum_swingup"],
                    "tasks": ["pendulum_tracking", "pendulum_swingup"],
                    "plant_options": {"pendulum_swingup": SWINGUP},
                    "exclude": base["exclude"] + [
                        {"plant": "pendulum_swingup", "controller": "mpc"},
                        {"plant": "pendulum_swingup", "condition": ["low-data", "mismatch"]}]}
    without = expand_grid(from_mapping(BenchmarkConfig, base))
    grid = expand_grid(from_mapping(BenchmarkConfig, with_swingup))
    swing = [c for c in grid.cells if c.experiment.plant == "pendulum_swingup"]
    other = [c for c in grid.cells if c.experiment.plant != "pendulum_swingup"]
    assert {c.key for c in other} == {c.key for c in without.cells}
    assert {c.key for c in grid.all} - {c.key for c in without.all} == {
        c.key for c in grid.all if c.experiment.plant == "pendulum_swingup"}
    # on the swing-up: nominal NMPC only, energy-pumping data, the rational library for SINDYc
    assert len(swing) == 2 * 2 and {c.condition for c in swing} == {"nominal"}
    assert {c.experiment.controller for c in swing} == {"nmpc"}
    assert {c.experiment.signal for c in swing} == {"energy_pumping"} and {c.experiment.signal for c in other} == {
        "prbs"}
    assert all(c.experiment.identifier_options == RATIONAL for c in swing if c.experiment.identifier == "sindyc")
    assert all(c.experiment.identifier_options == {} for c in other)
    # excluded: swing-up MPC in every condition (2 ids x 2 seeds x 3), swing-up NMPC in low-data and mismatch (x 2)
    assert grid.n_excluded - without.n_excluded == 12 + 8
    swing_oracles = [c for c in grid.oracles if c.experiment.plant == "pendulum_swingup"]
    assert len(swing_oracles) == 2 and {c.experiment.controller for c in swing_oracles} == {"nmpc"}
