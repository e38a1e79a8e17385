#!/usr/bin/env python
"""Scenario 'data_efficiency' (same as `idcontrol run data_efficiency`):
see idcontrol/scenarios/ (the registry names its module).

    python scenarios/data_efficiency.py [--config scenarios/data_efficiency.toml] [--identifier NAME] [--controller
        NAME]
                           [--signal NAME] [--seed N] [--out DIR] [--smoke] [--workers N]
"""
import sys

from idcontrol.scenarios import run_scenario

if __name__ == "__main__":
    sys.exit(run_scenario("data_efficiency", sys.argv[1:]))
