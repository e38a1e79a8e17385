"""The plant registry: a plant is one file's worth of code plus one register_plant call."""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

import idcontrol as ic
from idcontrol.envs import PLANT_DESCRIPTIONS, PLANTS, PlantSpec, default_task, register_plant, unregister_plant
from idcontrol.envs.base import PlantEnv, make_params
from idcontrol.errors import ConfigError, UnknownNameError

# --- a toy plant: everything a new plant's file holds ------------------------------------------

@dataclass(frozen=True)
class TankParams:
    """A leaky tank: level x (m), inflow u (m/s)."""

    dt: float = 0.1
    leak: float = 0.2
    max_inflow: float = 2.0
    max_steps: int = 200


def tank_dynamics(x, u, p: TankParams):
    x, u = np.asarray(x, dtype=float), np.asarray(u, dtype=float)
    inflow = np.clip(u[..., 0], -p.max_inflow, p.max_inflow)
    level = x[..., 0] + p.dt * (-p.leak * x[..., 0] + inflow)
    return level[..., None], {"inflow": np.abs(u[..., 0]) > p.max_inflow}


def tank_dynamics_casadi(x, u, p: TankParams, saturate: bool = True):
    import casadi as ca
    inflow = ca.fmin(ca.fmax(u[0], -p.max_inflow), p.max_inflow) if saturate else u[0]
    return ca.vertcat(x[0] + p.dt * (-p.leak * x[0] + inflow))


class TankEnv(PlantEnv):
    params_class = TankParams
    state_names = ("level",)
    input_names = ("inflow",)
    plant_name = "tank"
    limit_fields = ("max_inflow",)
    linear_without_limits = True
    _dynamics = staticmethod(tank_dynamics)
    _casadi_dynamics = staticmethod(tank_dynamics_casadi)

    def __init__(self, *, process_noise=0.0, measurement_noise=0.0, noise_seed=None, render_mode=None, **params):
        super().__init__(make_params(TankParams, "make_env('tank')", params), process_noise=process_noise,
                         measurement_noise=measurement_noise, noise_seed=noise_seed, render_mode=render_mode)
        p = self.params
        self.action_space = spaces.Box(-p.max_inflow, p.max_inflow, shape=(1,), dtype=np.float64)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(1,), dtype=np.float64)

    def _reset_state(self, rng):
        return np.zeros(1)

    def _reward(self, x, u):
        return -abs(x[0] - 3.0)

    def _draw(self, r):
        return r.frame()


def tank_task(level: float = 3.0, horizon: int = 20) -> ic.Task:
    return ic.Task(x_ref=[level], Q=[[1.0]], R=[[0.1]], u_min=[-2.0], u_max=[2.0], x_min=[-1.0], x_max=[5.0],
                   horizon=horizon, name="tank", x0=[0.5])


TANK = PlantSpec("tank", TankEnv, "idcontrol_test/Tank-v0", "a leaky tank, dt = 0.1 s",
                 tasks={"tank_fill": tank_task}, state_scales=(2.5,), signal_options={"prbs": {"amplitude": 1.5}})


@pytest.fixture
def tank():
    from idcontrol.control import TASKS  # imported before the registration: must see it all the same
    register_plant(TANK)
    try:
        yield TASKS
    finally:
        unregister_plant("tank")


# --- tests -----------------------------------------------------------------------------------------

def test_a_registered_toy_plant_runs_the_whole_path(tank):
    TASKS = tank
    env = ic.make_env("tank", leak=0.3)
    assert env.params.leak == 0.3
    genv = gym.make("idcontrol_test/Tank-v0")
    assert isinstance(genv.unwrapped, TankEnv)
    assert "tank" in PLANT_DESCRIPTIONS and "idcontrol_test/Tank-v0" in PLANT_DESCRIPTIONS["tank"]
    assert default_task("tank") == "tank_fill"

    # the oracle, from a name, from the data's metadata and from the env
    truth = ic.identify("true", plant="tank")
    traj = ic.collect(env, ic.signals.PRBS(amplitude=1.0), n_steps=40, seed=0)
    from_data = ic.identify("true", traj)
    assert from_data.params.leak == 0.3 and from_data.is_linear
    x, u = np.array([1.0]), np.array([5.0])            # beyond the clip: the smooth oracle does not clip
    assert np.allclose(truth.predict(x, u), 1.0 + 0.1 * (-0.2 + 5.0))
    assert np.allclose(ic.identify("true", plant=env, saturate=True).predict(x, u), 1.0 + 0.1 * (-0.3 + 2.0))
    A, B = truth.linearize(x, np.zeros(1))               # through the CasADi form
    assert np.allclose(A, [[0.98]]) and np.allclose(B, [[0.1]])

    task = TASKS["tank_fill"]()
    for kind in ("lqr", "mpc"):
        ctrl = ic.make_controller(kind, truth, task)
        res = ic.run_closed_loop(ic.make_env("tank"), ctrl, task, n_steps=60, seed=0)
        assert not res.terminated
        assert abs(res.x[-1, 0] - 3.0) < 0.05, (kind, res.x[-1])
        assert np.all(np.abs(res.u) <= 2.0 + 1e-9)


def test_unregister_removes_every_trace():
    from idcontrol.control import TASKS
    register_plant(TANK)
    unregister_plant("tank")
    assert "tank" not in PLANTS and "tank_fill" not in TASKS
    assert "idcontrol_test/Tank-v0" not in gym.registry
    with pytest.raises(UnknownNameError, match="cart, pendulum"):
        ic.make_env("tank")


def test_registration_conflicts_are_refused(tank):
    with pytest.raises(ConfigError, match="already registered"):
        register_plant(TANK)
    with pytest.raises(ConfigError, match=r"\['cart'\] already belong"):
        register_plant(PlantSpec("tank2", type("Tank2Env", (TankEnv,), {"plant_name": "tank2"}),
                                 "idcontrol_test/Tank2-v0", "x", tasks={"cart": tank_task}))
    assert "tank2" not in PLANTS
    with pytest.raises(ConfigError, match="plant_name"):
        PlantSpec("other", TankEnv, "idcontrol_test/Other-v0", "x")
    with pytest.raises(ConfigError, match="default_task"):
        PlantSpec("tank", TankEnv, "idcontrol_test/Tank-v0", "x", tasks={"a": tank_task}, default_task="b")
    with pytest.raises(ConfigError, match="gymnasium.Env"):
        PlantSpec("tank", object, "idcontrol_test/Tank-v0", "x")


def test_builtin_plants_declare_their_tasks_and_defaults():
    from idcontrol.control import TASKS
    from idcontrol.envs import plant_spec
    assert set(TASKS) >= {"cart", "pendulum", "pendulum_hard"}
    assert default_task("cart") == "cart" and default_task("pendulum") == "pendulum_hard"
    assert plant_spec("pendulum").closed_loop_excitation and not plant_spec("cart").closed_loop_excitation
    assert TASKS["pendulum_hard"]().x0.tolist() == [0.0, 0.0, 0.3, 0.0]
    assert ic.control.Task is ic.Task
    from idcontrol.task import Task
    assert Task is ic.Task


def test_a_benchmark_grid_on_the_toy_plant_runs_and_reports_with_the_facts_of_its_spec(tank, tmp_path, monkeypatch):
    """A tiny grid on the tank through run_benchmark and the report: its signal options, its state scales (the
    meaning of a noise level) and its task's start come from the tank's PlantSpec and task, nowhere else."""
    from idcontrol import experiment
    from idcontrol.benchmark import BenchmarkConfig, run_benchmark
    from idcontrol.report import write_report

    signals_made = []
    make_signal = experiment.signals.make_signal

    def recording(name, **options):
        signals_made.append((name, options))
        return make_signal(name, **options)
    monkeypatch.setattr(experiment.signals, "make_signal", recording)
    # DMDc by total least squares: pykoopman's DMDc regressor (method "lstsq") does not take a single state
    cfg = BenchmarkConfig(name="tank grid", plants=("tank",), signals=("prbs",), identifiers=("dmdc",),
                          identifier_options={"dmdc": {"method": "tls"}}, controllers=("mpc",), seeds=1,
                          evaluate=False,
                          conditions=({"name": "nominal"}, {"name": "noisy", "noise": 0.04}),
                          plant_options={"tank": {"n_steps": 40, "n_train": 100}})
    run = run_benchmark(cfg, tmp_path, executor="serial", progress=False, report=write_report)
    assert run.complete and run.n_failed == 0
    rows = {(r.role, r.condition): r for r in run.rows()}
    assert {r.experiment.task for r in rows.values()} == {"tank_fill"}           # the spec's default task
    assert signals_made and all(s == ("prbs", {"amplitude": 1.5}) for s in signals_made)
    for key in (("cell", "nominal"), ("cell", "noisy")):
        row = rows[key]
        assert row.ok and row.cost_ratio is not None and 0.99 < row.cost_ratio < 1.2, (key, row.cost_ratio)
        with np.load(tmp_path / row.trajectory) as arrays:
            assert arrays["x"][0].tolist() == [0.5]                              # the task's start
    noisy = dict(np.load(tmp_path / rows[("cell", "noisy")].trajectory))
    seen = noisy["y"][:-1, 0] - noisy["x"][:-1, 0]       # what the controller saw minus the true level
    assert 0.6 * 0.04 * 2.5 < np.std(seen) < 1.5 * 0.04 * 2.5                    # noise x the state's scale 2.5
    report = (tmp_path / "report.md").read_text()
    assert "tank" in report and "dmdc" in report
