"""The swing-up scenario: the smoke config runs end to end, writes its results and filmstrip, the oracle succeeds."""

from __future__ import annotations

import json

import numpy as np
import pytest

from idcontrol import plotting
from idcontrol.errors import ConfigError, UnknownNameError
from idcontrol.scenarios import SCENARIOS, run_scenario, swingup


def test_smoke_config_runs_writes_results_and_filmstrip(tmp_path, capsys):
    out = tmp_path / "swingup"
    assert run_scenario("swingup", ["--smoke", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "| true " in printed and "| sindyc " in printed
    doc = json.loads((out / "results.json").read_text())
    assert doc["config"]["identifiers"] == swingup.SMOKE["identifiers"]
    rows = {r["identifier"]: r for r in doc["rows"]}
    truth = rows["true"]
    assert truth["success_rate"] == 1.0 and truth["cost_ratio"] == pytest.approx(1.0)
    assert 0.0 < truth["time_to_upright"] < 5.0 and truth["n_train"] == 0
    assert truth["solve_p50_ms"] > 0 and truth["period_ms"] == pytest.approx(20.0)
    assert rows["sindyc"]["n_train"] == swingup.SMOKE["n_train"]
    runs = [r for r in doc["runs"] if r["identifier"] == "true"]
    assert len(runs) == 1 and runs[0]["success"] and not runs[0]["terminated"]
    for name in ("swingup_filmstrip.png", "swingup_states.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_config_is_strict():
    assert "swingup" in SCENARIOS
    with pytest.raises(UnknownNameError, match="sindy_x"):
        swingup.Config(identifiers=["sindy_x"])
    with pytest.raises(ConfigError, match="n_seeds"):
        swingup.Config(n_seeds=0)
    with pytest.raises(ConfigError, match="identifiers"):
        swingup.Config(identifiers=[])
    assert run_scenario("swingup", ["--smoke", "--n-seeds", "3"]) == 2          # unknown flag: exit status 2


class _Run:
    def __init__(self, theta):
        self.x = np.column_stack([np.linspace(0, 1, len(theta)), np.zeros(len(theta)), theta, np.zeros(len(theta))])
        self.dt = 0.02


def test_filmstrip_draws_the_pole_where_the_state_puts_it():
    fig = plotting.plot_filmstrip(_Run(np.linspace(np.pi, 0.0, 50)), n_frames=8)
    axes = [ax for ax in fig.axes if ax.get_title()]
    assert len(axes) == 8 and axes[0].get_title() == "t = 0.00 s" and axes[-1].get_title() == "t = 0.98 s"
    pole = [ln for ln in axes[0].lines if ln.get_linewidth() == 3][0]      # hanging: tip below the pivot
    assert pole.get_ydata()[1] == pytest.approx(-2.0)
    pole = [ln for ln in axes[-1].lines if ln.get_linewidth() == 3][0]     # upright at x = 1: tip above the cart
    assert pole.get_xdata()[1] == pytest.approx(1.0) and pole.get_ydata()[1] == pytest.approx(2.0)
    with pytest.raises(ValueError, match="n_frames"):
        plotting.plot_filmstrip(_Run(np.zeros(5)), n_frames=0)
