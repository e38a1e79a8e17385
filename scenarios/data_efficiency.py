#!/usr/bin/env python
"""Scenario 'data_efficiency' (same as `idcontrol run data_efficiency`): see idcontrol/scenarios/sweeps.py.

    python scenarios/data_efficiency.py [--config scenarios/data_efficiency.toml] [--identifier NAME] [--controller NAME]
                           [--signal NAME] [--seed N] [--out DIR] [--smoke] [--workers N]
"""
import sys

from idcontrol.scenarios.common import main_wrapper
from idcontrol.scenarios.sweeps import run_data_efficiency

if __name__ == "__main__":
    sys.exit(main_wrapper(run_data_efficiency))
