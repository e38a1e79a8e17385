#!/usr/bin/env python
"""Scenario 'episodic' (same as `idcontrol run episodic`): see idcontrol/scenarios/episodic.py.

    python scenarios/episodic.py [--config scenarios/episodic.toml] [--identifier NAME] [--controller NAME]
        [--signal NAME] [--seed N]
                           [--out DIR] [--smoke]
"""
import sys

from idcontrol.scenarios.episodic import main

if __name__ == "__main__":
    sys.exit(main())
