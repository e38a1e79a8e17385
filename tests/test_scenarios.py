import json

import pytest

from idcontrol import cli


def _rows(out):
    return json.loads((out / "results.json").read_text())["rows"]


@pytest.mark.parametrize("identifier", ["sindyc", "dmdc", "edmdc", "mlp", "residual"])
def test_cart_scenario_smoke_swaps_identifier(identifier, tmp_path, capsys):
    out = tmp_path / identifier
    assert cli.main(["run", "cart", "--smoke", "--identifier", identifier, "--out", str(out)]) == 0
    rows = _rows(out)
    assert {r["controller"] for r in rows} == {"mpc", "lqr"}
    main = next(r for r in rows if r["controller"] == "mpc")
    assert "error" not in main, main
    assert main["cost"] > 0 and main["oracle_cost"] > 0 and main["cost_ratio"] == pytest.approx(
        main["cost"] / main["oracle_cost"])
    for fig in ("closed_loop.png", "phase.png", "solve_times.png"):
        assert (out / fig).stat().st_size > 10_000
    printed = capsys.readouterr().out
    assert "cost ratio" in printed and identifier in printed


def test_pendulum_scenario_smoke(tmp_path):
    out = tmp_path / "pend"
    assert cli.main(["run", "pendulum", "--smoke", "--out", str(out)]) == 0
    rows = _rows(out)
    nmpc = next(r for r in rows if r["controller"] == "nmpc")
    assert "error" not in nmpc and not nmpc["terminated"]


def test_koopman_mpc_runs_on_a_lifted_model(tmp_path):
    out = tmp_path / "k"
    assert cli.main(["run", "cart", "--smoke", "--identifier", "edmdc", "--controller", "koopman_mpc",
                     "--out", str(out)]) == 0
    main = next(r for r in _rows(out) if r["controller"] == "koopman_mpc")
    assert "error" not in main and main["cost_ratio"] < 1.5


def test_scenario_config_file(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text('identifier = "sindyc"\ncompare = []\nn_train = 150\nn_steps = 40\n')
    out = tmp_path / "o"
    assert cli.main(["run", "cart", "--config", str(cfg), "--out", str(out)]) == 0
    rows = _rows(out)
    assert [r["controller"] for r in rows] == ["mpc"] and rows[0]["identifier"] == "sindyc"


@pytest.mark.parametrize("name", ["signals", "data_efficiency", "robustness"])
def test_sweep_scenarios_smoke(name, tmp_path, capsys):
    out = tmp_path / name
    assert cli.main(["run", name, "--smoke", "--out", str(out), "--workers", "2"]) == 0
    rows = _rows(out)
    assert rows and all(r["n"] >= 2 and r["median_ratio"] is not None for r in rows)
    assert all(r["failed"] == 0 for r in rows)
    assert (out / f"{name}.png").stat().st_size > 10_000
    assert "median cost ratio" in capsys.readouterr().out or name == "robustness"


def test_sweep_flags_pick_one_value(tmp_path):
    out = tmp_path / "one"
    assert cli.main(["run", "data_efficiency", "--smoke", "--identifier", "edmdc", "--seed", "3",
                     "--out", str(out)]) == 0
    rows = _rows(out)
    assert {r["identifier"] for r in rows} == {"edmdc"} and all(r["n"] == 1 for r in rows)


def test_scenario_toml_files_are_valid():
    from pathlib import Path

    from idcontrol.config import from_mapping
    from idcontrol.scenarios import single, sweeps
    import tomllib
    root = Path(__file__).resolve().parents[1] / "scenarios"
    classes = {"cart": single.SingleConfig, "pendulum": single.SingleConfig, "signals": sweeps.SignalsConfig,
               "data_efficiency": sweeps.DataEfficiencyConfig, "robustness": sweeps.RobustnessConfig}
    for name, cls in classes.items():
        from_mapping(cls, tomllib.loads((root / f"{name}.toml").read_text()), where=name)
