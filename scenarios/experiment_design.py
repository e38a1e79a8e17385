#!/usr/bin/env python
"""Scenario 'experiment_design' (same as `idcontrol run experiment_design`):
see idcontrol/scenarios/experiment_design.py.

    python scenarios/experiment_design.py [--config scenarios/experiment_design.toml] [--identifier NAME]
        [--controller NAME] [--signal NAME] [--seed N] [--workers N]
                           [--out DIR] [--smoke]
"""
import sys

from idcontrol.scenarios.experiment_design import main

if __name__ == "__main__":
    sys.exit(main())
