#!/usr/bin/env python
"""Scenario 'stress' (same as `idcontrol run stress`): see idcontrol/scenarios/stress.py.

    python scenarios/stress.py [--config scenarios/stress.toml] [--seed N]
                           [--out DIR] [--smoke]
"""
import sys

from idcontrol.scenarios.stress import main

if __name__ == "__main__":
    sys.exit(main())
