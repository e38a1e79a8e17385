#!/usr/bin/env python
"""Scenario 'signals' (same as `idcontrol run signals`): see idcontrol/scenarios/sweeps.py.

    python scenarios/signals.py [--config scenarios/signals.toml] [--identifier NAME] [--controller NAME]
                           [--signal NAME] [--seed N] [--out DIR] [--smoke] [--workers N]
"""
import sys

from idcontrol.scenarios.common import main_wrapper
from idcontrol.scenarios.sweeps import run_signals

if __name__ == "__main__":
    sys.exit(main_wrapper(run_signals))
