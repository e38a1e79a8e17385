"""The scenarios: one shape for all (Config, run, Result, main), their reduced runs, their command lines.

The reduced runs check the direction of each scenario's claim, not its numbers.
"""

import ast
import dataclasses
import inspect
import json
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import idcontrol as ic
from idcontrol import cli
from idcontrol.errors import ConfigError, UnknownNameError
from idcontrol.scenarios import SCENARIOS, run_scenario, scenario_module
from idcontrol.scenarios.common import UsageError, main_wrapper

ROOT = Path(__file__).resolve().parents[1]
#: the scenarios whose entry point is the module's ``main`` (the common shape)
MODULE_SCENARIOS = [name for name, (_, entry, _) in SCENARIOS.items() if entry == "main"]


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
    import tomllib

    from idcontrol.config import from_mapping
    root = ROOT / "scenarios"
    classes = {name: scenario_module(name).Config for name in MODULE_SCENARIOS}
    assert {"signals", "data_efficiency", "robustness"} <= set(classes)
    for name, cls in classes.items():
        from_mapping(cls, tomllib.loads((root / f"{name}.toml").read_text()), where=name)


# --- one shape for every scenario -------------------------------------------------------------------------

@pytest.mark.parametrize("name", MODULE_SCENARIOS)
def test_every_scenario_module_has_the_common_shape(name):
    mod = scenario_module(name)
    assert dataclasses.is_dataclass(mod.Config) and mod.Config.__dataclass_params__.frozen
    cfg = mod.Config()
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(cfg, dataclasses.fields(cfg)[0].name, None)
    assert dataclasses.is_dataclass(mod.Result) and callable(mod.Result.to_dict) and callable(mod.Result.summary)
    assert list(inspect.signature(mod.run).parameters) == ["config", "out", "workers"]
    assert mod.NAME == name and isinstance(mod.SMOKE, dict)
    assert set(mod.SMOKE) <= {f.name for f in dataclasses.fields(mod.Config)}, name


@pytest.mark.parametrize("name", MODULE_SCENARIOS)
def test_unknown_config_key_exits_2_naming_it(name, tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text("no_such_setting = 3\n")
    assert run_scenario(name, ["--config", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "unknown key 'no_such_setting'" in err and str(path) in err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("name", MODULE_SCENARIOS)
def test_bad_option_exits_2_with_one_line(name, capsys):
    mod = scenario_module(name)
    assert mod.main(["--bogus"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "unrecognized arguments: --bogus" in err


def test_registry_runs_each_name_and_rejects_unknown_ones(capsys):
    with pytest.raises(UnknownNameError, match="unknown scenario 'nope'; expected one of: "):
        run_scenario("nope", [])
    for name in SCENARIOS:
        mod = scenario_module(name)
        assert callable(getattr(mod, SCENARIOS[name][1])), name


def test_cart_scenario_from_python_without_argv(tmp_path, capsys):
    """run(config) needs no argv, writes nothing without ``out``, and results.json is its to_dict()."""
    from idcontrol.scenarios import cart
    cfg = cart.Config(n_train=150, n_steps=40, compare=[])
    res = cart.run(cfg)
    assert capsys.readouterr().out == ""                     # the table is main's to print
    assert [r["controller"] for r in res.rows] == ["mpc"] and res.row("mpc")["cost_ratio"] > 0
    assert set(res.runs) == {"mpc"} and res.equations.startswith("DMDc")
    assert "cost ratio" in res.summary()
    out = tmp_path / "cart"
    res2 = cart.run(cfg, out=out)
    doc = json.loads((out / "results.json").read_text())
    assert doc["rows"] == json.loads(json.dumps(res2.to_dict()["rows"]))
    assert doc["config"] == dataclasses.asdict(cfg)
    assert res2.row("mpc")["cost"] == pytest.approx(res.row("mpc")["cost"])   # same config, same result


def test_pendulum_config_has_its_own_defaults():
    from idcontrol.scenarios import cart, pendulum
    assert (pendulum.Config().plant, pendulum.Config().controller, pendulum.Config().compare) == \
        ("pendulum", "nmpc", ["mpc", "lqr"])
    assert (cart.Config().plant, cart.Config().controller) == ("cart", "mpc")
    with pytest.raises(UnknownNameError, match="unknown controller 'mcp'"):
        cart.Config(compare=["mcp"])
    with pytest.raises(ConfigError, match="n_steps: expected an int >= 1, received 0"):
        pendulum.Config(n_steps=0)


# --- the learning scenarios (reduced runs): the direction of each claim ---------------------------------------

def _doc(out):
    return json.loads((out / "results.json").read_text())


@pytest.mark.slow
def test_episodic_scenario_smoke(tmp_path, capsys):
    from idcontrol.scenarios import episodic
    out = tmp_path / "episodic"
    assert episodic.main(["--smoke", "--out", str(out)]) == 0
    doc = _doc(out)
    for name in ("poor data", "mismatch"):
        ratios = np.array(doc["runs"][name]["cost_ratios"], dtype=float)
        assert np.isfinite(ratios[-1]) and ratios[-1] <= ratios[0], (name, ratios)
    # the poor first model is measurably worse than the oracle, and the loop gets close to it
    assert doc["runs"]["poor data"]["first_ratio"] > 1.2 and doc["runs"]["poor data"]["last_ratio"] < 1.1
    for fig in ("cost_ratio.png", "episodes.png"):
        assert (out / fig).stat().st_size > 10_000
    assert "cost ratio" in capsys.readouterr().out


@pytest.mark.slow
def test_online_scenario_smoke(tmp_path):
    from idcontrol.scenarios import online
    out = tmp_path / "online"
    res = online.run(online.Config(**online.SMOKE), out=out)
    rows = {r["run"]: r for r in _doc(out)["rows"]}
    fixed, onl, oracle = rows[online.FIXED], rows[online.ONLINE], rows[online.ORACLE]
    assert not onl["pole_fell"] and not oracle["pole_fell"]
    assert fixed["pole_fell"] or fixed["cost_after"] > onl["cost_after"]
    assert onl["ratio_last"] < 1.5 and onl["n_updates"] > 0 and onl["update_p50_ms"] > 0
    assert res.row(online.ONLINE).to_dict() == onl
    for fig in ("online_dmdc_states.png", "online_dmdc_parameters.png"):
        assert (out / fig).stat().st_size > 10_000


@pytest.mark.slow
def test_experiment_design_scenario_smoke(tmp_path):
    from idcontrol.scenarios import experiment_design
    out = tmp_path / "design"
    assert experiment_design.main(["--smoke", "--out", str(out)]) == 0
    doc = _doc(out)
    assert doc["designed"]["score"] >= doc["default"]["score"]
    ranked = doc["rows"]                                   # sorted by score, most informative first
    assert ranked[0]["ratio_median"] <= ranked[-1]["ratio_median"]
    assert (out / "informativity.png").stat().st_size > 10_000


def test_episodic_on_the_swingup_starts_from_open_loop_swings_about_the_hanging_rest():
    from idcontrol.scenarios import episodic
    sig = {"amplitude": 3.0, "min_hold": 5}
    cfg = episodic.Config(plant="pendulum_swingup", task="pendulum_swingup", initial="open_loop",
                          identifier_options={"library": "circle", "degree": 2, "denominator": "circle",
                                              "discrete": True},
                          controller_options={"max_iter": 1000}, signal_options=sig, n_initial=100, n_episodes=1,
                          n_steps=10, mismatch={})
    res = episodic.run(cfg)
    first = res.runs["poor data"].data[0]
    # the signal itself drove the plant from its hanging reset (no stabilising feedback)
    ref = ic.collect(ic.make_env("pendulum_swingup", max_steps=100), ic.signals.make_signal("prbs", **sig),
                     n_steps=100, seed=0)
    np.testing.assert_array_equal(first.x, ref.x)
    assert abs(first.x[0, 2] - np.pi) < 0.1
    assert res.runs["poor data"].episodes[0].result.n_steps == 10
    with pytest.raises(ConfigError, match="expected a task of plant 'pendulum_swingup', received 'pendulum_hard'"):
        episodic.Config(plant="pendulum_swingup", task="pendulum_hard")
    with pytest.raises(ConfigError, match="initial: expected one of"):
        episodic.Config(initial="closed")


def test_learning_scenario_options_are_checked(tmp_path, capsys):
    from idcontrol.scenarios import episodic, online
    assert online.main(["--smoke", "--workers", "2", "--out", str(tmp_path)]) == 2
    assert "--workers" in capsys.readouterr().err
    with pytest.raises(UsageError, match="--workers does not apply to scenario 'online'"):
        online.run(online.Config(), workers=2)
    with pytest.raises(UsageError, match="--workers does not apply to scenario 'episodic'"):
        episodic.run(episodic.Config(), workers=2)
    assert online.main(["--smoke", "--controller", "mpc", "--out", str(tmp_path)]) == 2
    assert "--controller does not apply" in capsys.readouterr().err
    cfg = tmp_path / "bad.toml"
    cfg.write_text('identifiers = ["mlp"]\n')
    assert online.main(["--config", str(cfg), "--out", str(tmp_path)]) == 2
    assert "identifiers: expected entries from ['dmdc', 'sindyc'], received 'mlp'" in capsys.readouterr().err
    cfg.write_text('n_episode = 3\n')
    assert main_wrapper(episodic.main, ["--config", str(cfg), "--out", str(tmp_path)]) == 2
    assert "unknown key 'n_episode'" in capsys.readouterr().err
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ConfigError, match="change_time"):
            online.Config(change_time=20.0)


# --- stress and bench_controllers as scenarios ---------------------------------------------------------------

def test_stress_scenario_command_line_writes_its_counts(tmp_path, capsys):
    cfg = tmp_path / "stress.toml"
    cfg.write_text("total_steps = 120\nepisode_steps = 30\nseed = 2\n")
    out = tmp_path / "stress"
    assert cli.main(["run", "stress", "--config", str(cfg), "--out", str(out)]) == 0
    doc = _doc(out)
    assert doc["steps"] == 120 and doc["ok"] is True and doc["nan_actions"] == 0
    assert doc["config"]["total_steps"] == 120
    assert sum(v.get("steps", 0) for v in doc["per_combination"].values()) == 120
    assert "PASS" in capsys.readouterr().out


def test_stress_config_refuses_a_negative_noise_level():
    from idcontrol.scenarios import stress
    with pytest.raises(ConfigError, match="noise_levels"):
        stress.Config(noise_levels=[-0.1])


def test_bench_controllers_smoke_counts_no_osqp_setup_in_the_loop(tmp_path, capsys):
    out = tmp_path / "bench"
    assert run_scenario("bench_controllers", ["--smoke", "--steps", "8", "--out", str(out)]) == 0
    rows = _doc(out)["rows"]
    assert {(r["plant"], r["model"]) for r in rows} == {("cart", "true"), ("cart", "dmdc"), ("pendulum", "true"),
                                                        ("pendulum", "sindyc")}   # --smoke is --quick: no EDMDc
    labels = {r["controller"] for r in rows}
    assert {"lqr", "mpc", "nmpc ipopt", "nmpc sqp/qrqp", "mpc relin"} <= labels
    # koopman_mpc only where the model is linear in a lifted space (DMDc: the identity lift)
    assert {(r["plant"], r["model"]) for r in rows if r["controller"] == "koopman_mpc"} == {("cart", "dmdc")}
    for r in rows:
        assert r["osqp_setups_in_loop"] == 0 and r["p95_ms"] >= r["median_ms"] > 0 and np.isfinite(r["cost"]), r
    assert _doc(out)["config"]["n_steps"] == 8
    for plant in ("cart", "pendulum"):
        assert (out / f"solve_times_{plant}.png").stat().st_size > 10_000
    assert "median [ms]" in capsys.readouterr().out


def test_bench_controllers_picks_one_controller_kind(tmp_path):
    from idcontrol.scenarios import bench_controllers as bc
    res = bc.run(bc.Config(plants=["cart"], controllers=["mpc"], n_steps=5, quick=True))
    assert {r["controller"] for r in res.rows} == {"mpc"}
    assert {r["model"] for r in res.rows} == {"true", "dmdc"}


# --- the top-level scenarios/ folder ---------------------------------------------------------------------------

SCRIPTS = sorted((ROOT / "scenarios").glob("*.py"))


def test_scenarios_folder_holds_only_configs_and_thin_scripts():
    assert {p.suffix for p in (ROOT / "scenarios").iterdir() if p.is_file()} <= {".py", ".toml"}
    for script in SCRIPTS:
        tree = ast.parse(script.read_text())
        defs = [n for n in tree.body if isinstance(n, (ast.FunctionDef, ast.ClassDef))]
        assert not defs, f"{script.name} defines {[d.name for d in defs]}: the code belongs in idcontrol/"
        imports = [n for n in tree.body if isinstance(n, ast.ImportFrom)]
        assert any(n.module.startswith("idcontrol") and [a.name for a in n.names] in (["main"], ["run_scenario"])
                   for n in imports), script.name


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.stem)
def test_every_script_takes_smoke_and_out(script):
    proc = subprocess.run([sys.executable, str(script), "--help"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "--smoke" in proc.stdout and "--out" in proc.stdout
