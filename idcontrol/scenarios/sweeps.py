"""The sweep scenarios' former home: ``signals``, ``data_efficiency`` and ``robustness`` are modules of their own.

Kept so that the scenario registry, the scripts in ``scenarios/`` and user code that
import from here go on working: each ``run_*`` is the scenario's ``main(argv) -> int``
and each ``*Config`` its ``Config``.  New code imports
:mod:`idcontrol.scenarios.signals`, :mod:`~idcontrol.scenarios.data_efficiency` or
:mod:`~idcontrol.scenarios.robustness` and calls ``run(config, out=..., workers=...)``.
"""

from __future__ import annotations

from . import data_efficiency, robustness, signals

__all__ = ["run_signals", "run_data_efficiency", "run_robustness", "SignalsConfig", "DataEfficiencyConfig",
           "RobustnessConfig"]

run_signals = signals.main
run_data_efficiency = data_efficiency.main
run_robustness = robustness.main

SignalsConfig = signals.Config
DataEfficiencyConfig = data_efficiency.Config
RobustnessConfig = robustness.Config
