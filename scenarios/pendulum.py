#!/usr/bin/env python
"""Scenario 'pendulum' (same as `idcontrol run pendulum`): see idcontrol/scenarios/pendulum.py.

    python scenarios/pendulum.py [--config scenarios/pendulum.toml] [--identifier NAME] [--controller NAME]
        [--signal NAME] [--seed N]
                           [--out DIR] [--smoke]
"""
import sys

from idcontrol.scenarios.pendulum import main

if __name__ == "__main__":
    sys.exit(main())
