#!/usr/bin/env python
"""Scenario 'robustness' (same as `idcontrol run robustness`): see idcontrol/scenarios/ (the registry names its module).

    python scenarios/robustness.py [--config scenarios/robustness.toml] [--identifier NAME] [--controller NAME]
                           [--signal NAME] [--seed N] [--out DIR] [--smoke] [--workers N]
"""
import sys

from idcontrol.scenarios import run_scenario

if __name__ == "__main__":
    sys.exit(run_scenario("robustness", sys.argv[1:]))
