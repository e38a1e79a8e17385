"""The sweep scenarios (signals, data_efficiency, robustness) as modules: Config, run(config) -> Result, main(argv)."""

import dataclasses
import json
import math
from pathlib import Path

import pytest

from idcontrol.errors import ConfigError
from idcontrol.results import read_results
from idcontrol.scenarios import data_efficiency, robustness, signals
from idcontrol.scenarios._sweep import summarize

OLD_ROWS = Path(__file__).resolve().parent / "data" / "results_before_schema.jsonl"


def test_a_failed_or_fallen_cell_counts_as_infinitely_costly_and_a_cell_without_yardstick_is_left_out():
    _, cell, failed = read_results(OLD_ROWS).values()
    rows = [dataclasses.replace(cell, cost_ratio=1.0), dataclasses.replace(cell, cost_ratio=1.2),
            dataclasses.replace(cell, cost_ratio=math.inf, terminated=True,
                                metrics=dataclasses.replace(cell.metrics, terminated=True)), failed,
            dataclasses.replace(cell, cost_ratio=None, oracle_error="the oracle terminated early")]
    s = summarize(rows)
    assert s.n == 5 and s.failed == 1
    # ratios 1.0, 1.2, inf (fell), inf (failed); the cell without a ratio is not a number to rank
    assert s.median_ratio == math.inf and s.p25 == 1.2 and s.p75 == math.inf
    assert s.kept_up_pct == pytest.approx(100 * 3 / 5)  # ran and did not terminate
    # the verdict: the fallen and the failed cells did not succeed, nor did the one of the unknown ratio
    assert s.success_pct == pytest.approx(100 * 3 / 5)
    assert s.why_not.startswith("terminated early (pole fell or cart left the track) (1/5), error: ")
    heavy = dataclasses.replace(cell, cost_ratio=1.0, metrics=dataclasses.replace(cell.metrics, n_fallbacks=20))
    assert summarize([heavy]).success_pct == 0.0 and summarize([heavy]).kept_up_pct == 100.0
    assert summarize(rows[:3]).median_ratio == 1.2  # without the failure the median is finite
    assert summarize([rows[-1]]).median_ratio is None


def test_data_efficiency_runs_from_python_and_writes_what_it_returns(tmp_path):
    cfg = data_efficiency.Config(plant="cart", task="cart", identifiers=["dmdc"], controller="lqr",
                                 n_train=[40, 100], n_steps=30, seeds=1)
    quiet = data_efficiency.run(cfg)  # no out: nothing written, the grid's store is temporary
    assert [(r.identifier, r.n_train) for r in quiet.rows] == [("dmdc", 40), ("dmdc", 100)]
    assert all(r.summary.n == 1 and r.summary.failed == 0 and r.summary.median_ratio > 0 for r in quiet.rows)
    result = data_efficiency.run(cfg, out=tmp_path, workers=1)
    assert result.rows == quiet.rows  # same seeds, same numbers
    assert json.loads((tmp_path / "results.json").read_text()) == json.loads(json.dumps(result.to_dict()))
    assert (tmp_path / "data_efficiency.png").stat().st_size > 10_000
    assert "median cost ratio" in result.summary()
    again = data_efficiency.run(cfg, out=tmp_path)  # the stored grid is reused, not computed again
    assert again.rows == result.rows


@pytest.mark.parametrize("module, changes, message", [
    (signals, {"signals": ["prbs", "chirpy"]}, "chirpy"),
    (signals, {"seeds": 0}, "seeds"),
    (data_efficiency, {"n_train": [50, 50]}, "distinct"),
    (data_efficiency, {"controller": "pid"}, "pid"),
    (robustness, {"mismatch": [{"masspoll": 0.2}]}, "masspoll"),
    (robustness, {"noise_levels": [-0.1]}, "noise_levels"),
])
def test_sweep_configs_refuse_bad_settings_naming_them(module, changes, message):
    with pytest.raises(ConfigError, match=message):
        dataclasses.replace(module.Config(), **changes)


def test_a_bad_config_file_is_one_line_and_exit_status_2(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text('signals = ["prbs"]\nsignalz = 3\n')
    assert signals.main(["--config", str(path), "--out", str(tmp_path / "o")]) == 2
    assert "signalz" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_robustness_toml_runs_the_default_variants():
    """The scenario's file and its Config defaults list the same noise-robust variants."""
    import tomllib
    from pathlib import Path
    doc = tomllib.loads((Path(__file__).resolve().parents[1] / "scenarios" / "robustness.toml").read_text())
    assert doc["variants"] == [dict(v) for v in robustness.DEFAULT_VARIANTS]
    assert all(v.get("estimator") for v in doc["variants"])
    assert doc["raw"] is False and robustness.Config().raw is True
