"""Estimators in the experiment pipeline (issue 16, items 4 and 5): Experiment.estimator.

Fast: the cart (two states), short runs.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import warnings

import numpy as np
import pytest

from idcontrol.errors import ConfigError, IncompatibleError, UnknownNameError
from idcontrol.experiment import Experiment, run_experiment
from idcontrol.results import CellResult
from idcontrol.scenarios import robustness

#: the fields an Experiment had before the estimator fields (their order on main before issue 16)
OLD_FIELDS = ("plant", "task", "signal", "signal_options", "n_train", "n_episodes", "train_noise", "identifier",
              "identifier_options", "controller", "controller_options", "n_steps", "x0", "noise", "mismatch", "seed")

NOISY_CART = dict(plant="cart", task="cart", identifier="dmdc", controller="mpc", n_train=300, n_steps=60,
                  train_noise=0.05, noise=0.05, seed=1)
NOISY_PENDULUM = dict(plant="pendulum", task="pendulum", identifier="dmdc", identifier_options={"method": "tls"},
                      controller="mpc", n_train=600, n_steps=60, train_noise=0.01, noise=0.01, seed=1)


def _old_key(exp: Experiment) -> str:
    """The key as Experiment.key() computed it from the old field set."""
    doc = {k: v for k, v in dataclasses.asdict(exp).items() if k in OLD_FIELDS}
    return hashlib.sha1(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()[:16]


def test_default_experiments_keep_their_keys():
    plain = Experiment()
    pend = Experiment(plant="pendulum", task="pendulum", identifier="sindyc", controller="nmpc", noise=0.01,
                      train_noise=0.01, mismatch={"masspole": 0.13}, seed=3)
    # the keys stored benchmark results have (computed with the code before the estimator fields)
    assert plain.key() == _old_key(plain) == "f37ae83824e0facc"
    assert pend.key() == _old_key(pend) == "3a9f5d77cf8bb078"
    assert set(OLD_FIELDS) < {f.name for f in dataclasses.fields(Experiment)}


def test_an_estimator_changes_the_key():
    base = Experiment(**NOISY_CART)
    kf = dataclasses.replace(base, estimator="kf")
    kf_d = dataclasses.replace(kf, estimator_options={"disturbance": "input"})
    assert len({base.key(), kf.key(), kf_d.key()}) == 3
    assert base.key() == _old_key(base)


def test_the_experiment_builds_the_estimator_and_it_changes_the_outcome():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        raw = run_experiment(Experiment(**NOISY_PENDULUM), evaluate=False, catch=False)
        est = run_experiment(Experiment(**NOISY_PENDULUM, estimator="kf"), evaluate=False, catch=False)
    assert raw.result.x_hat is None and raw.result.metrics.estimation_rmse is None
    assert est.result.x_hat is not None and est.result.x_hat.shape == (60, 4)
    m = est.result.metrics
    # the filter (covariances from the noisy training data) sees the state better than the raw measurement
    assert np.all(np.asarray(m.estimation_rmse) < 0.8 * np.asarray(m.measurement_rmse)), m
    # the controller acted on the estimate: another input sequence, another cost
    assert not np.allclose(raw.result.u, est.result.u)
    assert est.result.cost != pytest.approx(raw.result.cost, rel=1e-6)
    # the oracle ran with the same estimator kind on the true model
    assert est.oracle.x_hat is not None and raw.oracle.x_hat is None


def test_offset_free_flows_through_the_experiment():
    exp = Experiment(plant="cart", task="cart", identifier="dmdc", controller="mpc", n_train=300, n_steps=40,
                     controller_options={"offset_free": True}, mismatch={"mass": 1.3})
    with pytest.raises(IncompatibleError, match="disturbance='input'"):
        run_experiment(exp, evaluate=False, catch=False)
    ok = run_experiment(dataclasses.replace(exp, estimator="kf", estimator_options={"disturbance": "input"}),
                        evaluate=False, catch=False)
    assert ok.result.x_hat is not None and not ok.result.terminated


@pytest.mark.parametrize("fields, error, match", [
    ({"estimator": "ukf"}, UnknownNameError, "ukf"),
    ({"estimator_options": {"disturbance": "input"}}, ConfigError, "without an estimator"),
    ({"estimator": "kf", "estimator_options": "input"}, ConfigError, "expected a dict"),
])
def test_bad_estimator_fields(fields, error, match):
    with pytest.raises(error, match=match):
        Experiment(**fields)


def test_rows_written_before_the_estimator_fields_load():
    row = CellResult(key="k", role="cell", condition="nominal", experiment=Experiment(), status="failed",
                     error="x").to_dict()
    assert row["estimator"] is None
    old = {k: v for k, v in row.items() if k not in ("estimator", "estimator_options")}
    back = CellResult.from_dict(json.loads(json.dumps(old)))
    assert back.experiment == Experiment() and back.experiment.key() == "f37ae83824e0facc"


@pytest.mark.parametrize("variants, match", [
    ([{"name": "a", "identifier": "dmdc", "controller": "mpc", "estimator": "ukf"}], "ukf"),
    ([{"name": "a", "identifier": "dmdc", "controller": "mpc", "filter": "kf"}], "unknown key 'filter'"),
    ([{"name": "a", "identifier": "dmdc", "controller": "mpc", "conditions": "some"}], "conditions"),
    ([{"name": "a", "identifier": "dmdc", "controller": "mpc"}] * 2, "distinct names"),
    ([{"identifier": "dmdc", "controller": "mpc"}], "name"),
])
def test_robustness_variants_are_checked(variants, match):
    with pytest.raises(ConfigError, match=match):
        robustness.Config(variants=variants)


def test_a_robustness_variant_runs_with_its_estimator(tmp_path):
    variant = {"name": "dmdc tls + kf", "identifier": "dmdc", "identifier_options": {"method": "tls"},
               "controller": "mpc", "estimator": "kf"}
    cfg = robustness.Config(seeds=1, n_steps=30, n_train=300, raw=False, noise_levels=[0.01],
                            mismatch=[{"masspole": 0.13}], variants=[variant, {**variant, "name": "only mismatch",
                                                                                 "conditions": "mismatch"}])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = robustness.run(cfg, out=tmp_path)
    got = {(r.identifier, r.condition) for r in result.rows}
    assert got == {("dmdc tls + kf", "noise 0.01"), ("dmdc tls + kf", "masspole +30%"),
                   ("only mismatch", "masspole +30%")}
    from idcontrol.benchmark import load_results
    stored = [r for r in load_results(next((tmp_path / "variants" / "dmdc_tls___kf" / "grid").rglob("results.jsonl")))
              if r.role == "cell"]
    assert stored and all(r.experiment.estimator == "kf" and r.experiment.identifier_options == {"method": "tls"}
                          for r in stored)


def test_the_estimation_benchmark_grid_runs_with_and_without_the_estimator():
    from pathlib import Path

    from idcontrol.benchmark import BenchmarkConfig
    from idcontrol.benchmark.grid import expand_grid
    from idcontrol.config import load_config
    path = Path(__file__).resolve().parents[1] / "scenarios" / "benchmark_estimation.toml"
    grid = expand_grid(load_config(path, BenchmarkConfig))
    by_condition = {}
    for cell in grid.cells:
        e = cell.experiment
        by_condition.setdefault(cell.condition, set()).add(
            (e.estimator, e.controller_options.get("offset_free", False), e.estimator_options.get("disturbance")))
    assert by_condition["noisy"] == {(None, False, None)} and by_condition["mismatch"] == {(None, False, None)}
    assert by_condition["noisy + kf"] == {("kf", False, None)}
    assert by_condition["mismatch + offset-free"] == {("kf", True, "input")}
    # an oracle per estimator setting: the yardstick runs the same estimator kind on the true model
    assert {(o.experiment.estimator, o.experiment.controller_options.get("offset_free", False))
            for o in grid.oracles} == {(None, False), ("kf", False), ("kf", True)}
