"""The hard pendulum preset is where linear and nonlinear models part ways (and near upright they do not)."""

import pytest

from idcontrol.experiment import Experiment, run_experiment


def _ratio(identifier, task, **kw):
    er = run_experiment(Experiment(plant="pendulum", task=task, identifier=identifier, controller="nmpc",
                                   n_train=1000, n_episodes=2, n_steps=250, seed=0, **kw), evaluate=False,
                        catch=False)
    return er.cost_ratio, er.result.metrics.n_violations


@pytest.mark.slow
def test_hard_preset_separates_linear_and_nonlinear_models():
    lin, lin_viol = _ratio("dmdc", "pendulum_hard")
    nonlin, nonlin_viol = _ratio("edmdc", "pendulum_hard")
    assert lin > 1.005 and nonlin < 1.003          # measured: 1.014 and 1.001
    assert lin_viol > nonlin_viol == 0             # the linear model plans through the angle bound
    easy_lin, _ = _ratio("dmdc", "pendulum")
    easy_nonlin, _ = _ratio("edmdc", "pendulum")
    assert abs(easy_lin - 1) < 1e-3 and abs(easy_nonlin - 1) < 1e-3
