"""Scenario ``cart``: collect, identify, control, compare with the oracle, on the cart.

The course notes' cart from rest at 0 to 29 m, wall at 30 m: PRBS data (open loop;
the cart is stable), one identification method, the main controller and the compared
ones on that model, each against the same controller kind on the true model.  From Python::

    from idcontrol.scenarios import cart
    result = cart.run(cart.Config(identifier="sindyc", n_train=200, n_steps=60))
    result.row("mpc")["cost_ratio"]
"""

from __future__ import annotations

from dataclasses import dataclass

from ._single import SingleConfig, run_single
from .base import Result
from .common import cli_main

NAME = "cart"
DESCRIPTION = "cart: collect, identify, control, compare with the oracle"


@dataclass(frozen=True)
class Config(SingleConfig):
    """Settings of the ``cart`` scenario (the fields of :class:`~idcontrol.scenarios._single.SingleConfig`,
    with the cart's defaults: DMDc + MPC, compared with LQR, 500 PRBS samples, 300 steps)."""


#: what ``--smoke`` changes
SMOKE = {"n_train": 200, "n_steps": 60}


def run(config: Config = Config(), *, out=None, workers: int = 1) -> Result:
    """Run the ``cart`` scenario; with ``out``, write ``results.json``, the closed loops and figures there.

    ``workers`` is accepted for the common signature; the runs are a handful and run in turn.
    """
    return run_single(NAME, config, out)


def main(argv=None) -> int:
    """``idcontrol run cart [options]``: the exit status (2 with one line for a bad option or config)."""
    return cli_main(NAME, DESCRIPTION, Config(), run, argv, smoke=SMOKE, workers=False)
