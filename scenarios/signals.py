#!/usr/bin/env python
"""Scenario 'signals' (same as `idcontrol run signals`): see idcontrol/scenarios/ (the registry names its module).

    python scenarios/signals.py [--config scenarios/signals.toml] [--identifier NAME] [--controller NAME]
                           [--signal NAME] [--seed N] [--out DIR] [--smoke] [--workers N]
"""
import sys

from idcontrol.scenarios import run_scenario

if __name__ == "__main__":
    sys.exit(run_scenario("signals", sys.argv[1:]))
