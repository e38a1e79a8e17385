#!/usr/bin/env python
"""Scenario 'online' (same as `idcontrol run online`): see idcontrol/scenarios/learning.py.

    python scenarios/online.py [--config scenarios/online.toml] [--identifier NAME] [--seed N] [--out DIR] [--smoke]
"""
import sys

from idcontrol.scenarios.common import main_wrapper
from idcontrol.scenarios.learning import run_online

if __name__ == "__main__":
    sys.exit(main_wrapper(run_online))
