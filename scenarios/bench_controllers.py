#!/usr/bin/env python
"""Scenario 'bench_controllers' (same as `idcontrol run bench_controllers`):
see idcontrol/scenarios/bench_controllers.py.

    python scenarios/bench_controllers.py [--config scenarios/bench_controllers.toml] [--controller NAME] [--seed N]
        [--steps N] [--repeat R] [--quick]
                           [--out DIR] [--smoke]
"""
import sys

from idcontrol.scenarios.bench_controllers import main

if __name__ == "__main__":
    sys.exit(main())
