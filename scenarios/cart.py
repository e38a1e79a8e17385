#!/usr/bin/env python
"""Scenario 'cart' (same as `idcontrol run cart`): see idcontrol/scenarios/cart.py.

    python scenarios/cart.py [--config scenarios/cart.toml] [--identifier NAME] [--controller NAME] [--signal NAME]
        [--seed N]
                           [--out DIR] [--smoke]
"""
import sys

from idcontrol.scenarios.cart import main

if __name__ == "__main__":
    sys.exit(main())
