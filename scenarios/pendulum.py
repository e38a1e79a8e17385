#!/usr/bin/env python
"""Scenario 'pendulum' (same as `idcontrol run pendulum`): see idcontrol/scenarios/single.py.

    python scenarios/pendulum.py [--config scenarios/pendulum.toml] [--identifier NAME] [--controller NAME]
                           [--signal NAME] [--seed N] [--out DIR] [--smoke]
"""
import sys

from idcontrol.scenarios.common import main_wrapper
from idcontrol.scenarios.single import run_pendulum

if __name__ == "__main__":
    sys.exit(main_wrapper(run_pendulum))
