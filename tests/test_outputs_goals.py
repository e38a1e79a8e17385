"""The goals of control from outputs on reduced cases: the recipes of ``examples/outputs_goals.py``, fewer seeds.

The full measurement (more seeds, the figures in docs/outputs.md) is
``OMP_NUM_THREADS=1 python examples/outputs_goals.py``; each test here runs the same
recipe on the first seeds and asserts the goal's property.  The offset-free goal is
``tests/test_outputs_control.py::test_offset_free_holds_the_cart_target_on_a_foreign_cart_pole_with_as_many_disturbances_as_outputs``.
"""

from __future__ import annotations

import importlib.util
import warnings
from pathlib import Path

import numpy as np
import pytest

_spec = importlib.util.spec_from_file_location(
    "outputs_goals", Path(__file__).resolve().parents[1] / "examples" / "outputs_goals.py")
goals = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(goals)


@pytest.fixture(autouse=True)
def _quiet():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        yield


@pytest.mark.slow
def test_cart_tracking_from_the_position_is_within_one_percent_of_the_same_measurement_oracle():
    rows = [goals.cart_seed(seed) for seed in (0, 1, 2)]
    for label in rows[0]:
        ratio = float(np.median([row[label] for row in rows]))
        print(f"\ncart_tracking, position only, noise 0.3 m: {label} median ratio {ratio:.4f}")
        assert abs(ratio - 1.0) < 0.01


@pytest.mark.slow
def test_pendulum_tracking_from_positions_keeps_the_pole_up_near_the_oracle():
    models = [m for m in goals.PENDULUM_MODELS if m[0] in ("dmdc", "n4sid")]
    rows = [goals.pendulum_seed(seed, models=models, n_steps=200) for seed in (0, 1)]
    for label in rows[0]:
        ratios = np.array([row[label] for row in rows])
        print(f"\npendulum_tracking, positions only, noise 0.01: {label} ratios {np.round(ratios, 4).tolist()}")
        assert np.all(np.isfinite(ratios)) and np.median(ratios) <= 1.05


@pytest.mark.slow
def test_pendulum_swingup_from_positions_with_reconstructed_sindyc():
    row = goals.swingup_seed(0)
    print(f"\npendulum_swingup from positions: success {row['success']}, upright at {row['upright']} s")
    assert row["success"] and row["samples"] <= 2000
