#!/usr/bin/env python
"""Scenario 'online' (same as `idcontrol run online`): see idcontrol/scenarios/online.py.

    python scenarios/online.py [--config scenarios/online.toml] [--identifier NAME] [--signal NAME] [--seed N]
                           [--out DIR] [--smoke]
"""
import sys

from idcontrol.scenarios.online import main

if __name__ == "__main__":
    sys.exit(main())
