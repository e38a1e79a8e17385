#!/usr/bin/env python
"""Scenario 'swingup' (same as `idcontrol run swingup`): see idcontrol/scenarios/swingup.py.

    python scenarios/swingup.py [--config scenarios/swingup.toml] [--identifier NAME] [--controller NAME]
        [--signal NAME] [--seed N] [--out DIR] [--smoke] [--workers N]
"""
import sys

from idcontrol.scenarios.swingup import main

if __name__ == "__main__":
    sys.exit(main())
