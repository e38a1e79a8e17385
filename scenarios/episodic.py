#!/usr/bin/env python
"""Scenario 'episodic' (same as `idcontrol run episodic`): see idcontrol/scenarios/learning.py.

    python scenarios/episodic.py [--config scenarios/episodic.toml] [--identifier NAME] [--controller NAME] [--signal NAME] [--seed N] [--out DIR] [--smoke]
"""
import sys

from idcontrol.scenarios.common import main_wrapper
from idcontrol.scenarios.learning import run_episodic

if __name__ == "__main__":
    sys.exit(main_wrapper(run_episodic))
