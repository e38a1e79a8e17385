#!/usr/bin/env python
"""Scenario 'cart' (same as `idcontrol run cart`): see idcontrol/scenarios/single.py.

    python scenarios/cart.py [--config scenarios/cart.toml] [--identifier NAME] [--controller NAME]
                           [--signal NAME] [--seed N] [--out DIR] [--smoke]
"""
import sys

from idcontrol.scenarios.common import main_wrapper
from idcontrol.scenarios.single import run_cart

if __name__ == "__main__":
    sys.exit(main_wrapper(run_cart))
