#!/usr/bin/env python
"""Scenario 'robustness' (same as `idcontrol run robustness`): see idcontrol/scenarios/sweeps.py.

    python scenarios/robustness.py [--config scenarios/robustness.toml] [--identifier NAME] [--controller NAME]
                           [--signal NAME] [--seed N] [--out DIR] [--smoke] [--workers N]
"""
import sys

from idcontrol.scenarios.common import main_wrapper
from idcontrol.scenarios.sweeps import run_robustness

if __name__ == "__main__":
    sys.exit(main_wrapper(run_robustness))
