"""Scenario ``pendulum``: collect, identify, control, compare with the oracle, on the inverted pendulum.

The data is recorded in closed loop (a stabilising gain plus the excitation signal as
dither: open-loop data of an unstable plant ends when the pole falls); SINDYc + NMPC
by default, compared with linear MPC and LQR on the same model, each against the same
controller kind on the true model.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ._single import SingleConfig, run_single
from .base import Result
from .common import cli_main

NAME = "pendulum"
DESCRIPTION = "inverted pendulum (closed-loop excitation): collect, identify, control, compare with the oracle"


@dataclass(frozen=True)
class Config(SingleConfig):
    """Settings of the ``pendulum`` scenario (the fields of :class:`~idcontrol.scenarios._single.SingleConfig`,
    with the pendulum's defaults: SINDYc + NMPC, compared with MPC and LQR, 1000 samples in 2
    episodes, 250 steps)."""

    plant: str = "pendulum"
    task: str = "pendulum"
    identifier: str = "sindyc"
    controller: str = "nmpc"
    compare: list[str] = field(default_factory=lambda: ["mpc", "lqr"])
    n_train: int = 1000
    n_episodes: int = 2
    n_steps: int = 250


#: what ``--smoke`` changes
SMOKE = {"n_train": 400, "n_steps": 50, "n_episodes": 1}


def run(config: Config = Config(), *, out=None, workers: int = 1) -> Result:
    """Run the ``pendulum`` scenario; with ``out``, write ``results.json``, the closed loops and figures there.

    ``workers`` is accepted for the common signature; the runs are a handful and run in turn.
    """
    return run_single(NAME, config, out)


def main(argv=None) -> int:
    """``idcontrol run pendulum [options]``: the exit status (2 with one line for a bad option or config)."""
    return cli_main(NAME, DESCRIPTION, Config(), run, argv, smoke=SMOKE, workers=False)
