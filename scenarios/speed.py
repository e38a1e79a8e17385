#!/usr/bin/env python
"""Speed against the peers, measured side by side on equal terms (same as `idcontrol speed`): see idcontrol/speed/.

    python scenarios/speed.py [--smoke] [--out DIR] [--tasks T,...] [--linear-tasks cart,pendulum]
                              [--nmpc-tasks pendulum,pendulum_hard] [--noise 0,0.01]
                              [--sections linear,nmpc,fit,benchmark] [--states N] [--repeats N]
                              [--fit-sizes 500,5000] [--fit-repeats N] [--grid default|smoke|tiny|FILE.toml]
                              [--workers 2]

The full run takes a few minutes on 2 cores, `--smoke` about one; do-mpc and daqp are
the optional `peers` extra (pip install -e ".[peers]"); without them their rows are
reported as not measured.  out/speed/speed.md is the Markdown of docs/speed.md.
"""
import sys

from idcontrol.speed import main

if __name__ == "__main__":
    sys.exit(main())
