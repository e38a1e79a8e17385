import subprocess
import sys
from dataclasses import dataclass, field

import pytest

from idcontrol import cli
from idcontrol.config import from_mapping, load_config
from idcontrol.errors import ConfigError
from idcontrol.scenarios import SCENARIOS


@dataclass(frozen=True)
class Demo:
    name: str = "a"
    n: int = 1
    gain: float = 1.0
    items: list[str] = field(default_factory=list)
    opts: dict = field(default_factory=dict)
    maybe: int | None = None


def test_config_strict_keys_types_and_values(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text('name = "b"\nn = 3\ngain = 2\nitems = ["x", "y"]\nopts = { k = 1 }\n')
    cfg = load_config(path, Demo)
    assert cfg == Demo(name="b", n=3, gain=2, items=["x", "y"], opts={"k": 1})
    path.write_text('nme = "b"\n')
    with pytest.raises(ConfigError, match="unknown key 'nme'.*valid keys: gain, items, maybe, n, name, opts"):
        load_config(path, Demo)
    with pytest.raises(ConfigError, match="n: expected int, received 'three'"):
        from_mapping(Demo, {"n": "three"})
    with pytest.raises(ConfigError, match="n: expected int"):
        from_mapping(Demo, {"n": True})
    with pytest.raises(ConfigError, match="items"):
        from_mapping(Demo, {"items": [1, 2]})
    path.write_text('name = \n')
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(path, Demo)
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "missing.toml", Demo)
    assert from_mapping(Demo, {"maybe": None}).maybe is None


def _run(*args, **kw):
    return subprocess.run([sys.executable, "-m", "idcontrol.cli", *args], capture_output=True, text=True, **kw)


def test_list_names_everything(capsys):
    assert cli.main(["list"]) == 0
    out = capsys.readouterr().out
    for name in ("cart", "pendulum", "prbs", "schroeder", "sindyc", "dmdc", "edmdc", "mlp", "residual", "true",
                 "lqr", "mpc", "nmpc", "koopman_mpc", "signals", "data_efficiency", "robustness", "episodic",
                 "online", "experiment_design", "stress", "bench_controllers"):
        assert f"  {name} " in out


@pytest.mark.parametrize("args, match", [
    (["frobnicate"], "unknown command 'frobnicate'"),
    (["run", "cartt"], "unknown scenario 'cartt'; expected one of: "),
    (["run", "cart", "--bogus"], "unrecognized arguments: --bogus"),
    (["run", "cart", "--seed", "x"], "invalid int value"),
    (["run", "cart", "--identifier", "sindy"], "unknown identifier 'sindy'"),
    (["run", "cart", "--identifier", "sindyc", "--controller", "koopman_mpc"],
     "koopman_mpc needs a model that is linear in a lifted space"),
])
def test_bad_command_lines_exit_2_with_one_line(args, match, capsys):
    assert cli.main(args) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert match in err


def test_bad_config_file_exits_2_naming_the_key(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text('identifier = "dmdc"\nhorizont = 3\n')
    assert cli.main(["run", "cart", "--config", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "unknown key 'horizont'" in err and str(path) in err


def test_module_entry_point_exit_status():
    proc = _run("run", "nope")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr


def test_run_returns_the_scenarios_exit_status(monkeypatch, tmp_path, capsys):
    """A scenario whose own check fails (stress: a NaN input was applied) makes ``idcontrol run`` exit 1."""
    from idcontrol.scenarios import stress

    def broken(config, progress=False):
        return stress.StressResult(steps=10, episodes=1, nan_actions=1, out_of_bounds_actions=0, fallback_steps=0,
                                   failed_solves=0, terminated_episodes=0, wall_time=0.0, per_combination={},
                                   config=config)

    monkeypatch.setattr(stress, "run_stress", broken)
    assert cli.main(["run", "stress", "--smoke", "--out", str(tmp_path)]) == 1
    assert "FAIL: NaN or out-of-bound inputs were applied" in capsys.readouterr().out
    assert cli.main(["run", "stress", "--workers", "2"]) == 2
    assert "unrecognized arguments: --workers" in capsys.readouterr().err


def test_help_lists_every_command_and_each_command_has_its_own(capsys):
    assert cli.main(["--help"]) == 0
    top = capsys.readouterr().out
    for command in cli.COMMANDS:
        assert f"\n  {command}" in top
        for flag in ("--help", "-h"):
            assert cli.main([command, flag]) == 0, (command, flag)
            captured = capsys.readouterr()
            assert captured.out.startswith(f"usage: idcontrol {command}") and not captured.err, command
    assert cli.main(["run", "--help"]) == 0
    listed = capsys.readouterr().out
    assert all(f"\n  {name} " in listed for name in SCENARIOS)


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_every_scenario_answers_help(name, capsys):
    assert cli.main(["run", name, "--help"]) == 0
    captured = capsys.readouterr()
    assert captured.out.startswith(f"usage: idcontrol run {name}") and "--smoke" in captured.out and not captured.err
