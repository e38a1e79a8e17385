#!/usr/bin/env python
"""Speed against the peers, measured side by side (same as `idcontrol speed`): see idcontrol/speed/.

    python scenarios/speed.py [--smoke] [--out DIR] [--tasks cart,pendulum] [--sections linear,nmpc,fit,benchmark]
                              [--states N] [--repeats N] [--peer-states N] [--fit-sizes 500,5000]
                              [--fit-repeats N] [--grid smoke|default|tiny|FILE.toml] [--workers 1,2]

The full run (the README's table) takes a few minutes; do-mpc is the optional `peers`
extra (pip install -e ".[peers]"); without it its rows are reported as not measured.
"""
import sys

from idcontrol.speed import main

if __name__ == "__main__":
    sys.exit(main())
