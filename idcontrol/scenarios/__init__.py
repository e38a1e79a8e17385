"""Runnable scenarios: ``idcontrol run NAME [options]``, ``python scenarios/NAME.py`` or from Python.

Each scenario is one module ``idcontrol.scenarios.NAME`` with a frozen ``Config``
dataclass, ``run(config, *, out=None, workers=1) -> Result`` and a thin
``main(argv=None) -> int`` (see :mod:`idcontrol.scenarios.common`).  Every scenario
takes ``--out DIR``, ``--smoke`` and ``--config FILE`` (TOML, validated strictly) and,
where they apply, ``--identifier``, ``--controller``, ``--signal``, ``--seed`` and
``--workers``; it prints a short table and writes ``results.json`` and its figures to
the output folder.  From Python::

    from idcontrol.scenarios import cart
    result = cart.run(cart.Config(identifier="sindyc", n_train=200), out="out/cart")
    result.row("mpc")["cost_ratio"]

Adding a scenario is one module with that shape plus one line in :data:`SCENARIOS`.
The registry names modules, it does not import them, so ``idcontrol list`` stays fast.
"""

from __future__ import annotations

from ..registry import registered, registered_module
from .common import main_wrapper

#: name -> (module in this package, entry point, one-line description).  The entry point is the
#: module's ``main(argv) -> int``; a ``run_*(argv)`` function (one that raises on bad input)
#: is run through :func:`~idcontrol.scenarios.common.main_wrapper`.
SCENARIOS: dict[str, tuple[str, str, str]] = {
    "cart": ("cart", "main", "cart: collect, identify, control, compare with the oracle"),
    "pendulum": ("pendulum", "main", "inverted pendulum (closed-loop excitation): the same"),
    "signals": ("signals", "main", "which excitation signal gives the best closed loop for a data budget"),
    "data_efficiency": ("data_efficiency", "main", "closed-loop cost ratio against training length"),
    "robustness": ("robustness", "main", "success rate under measurement noise and parameter mismatch"),
    "episodic": ("episodic", "main",
                 "learning between episodes: refit on all data so far, rebuild, run again (poor data; mismatch)"),
    "online": ("online", "main", "model updated inside the loop (RLS DMDc + MPC in place; "
               "sliding-window SINDYc + NMPC parameters) across a plant change"),
    "experiment_design": ("experiment_design", "main",
                          "excitation chosen by informativity for a fixed budget and bound, judged in closed loop"),
    "stress": ("stress", "main", "randomised closed-loop stress test: no NaN, no input outside its bounds"),
    "bench_controllers": ("bench_controllers", "main",
                          "per-step solve times of every controller on both plants (OSQP set up once, checked)"),
    "swingup": ("swingup", "main", "cart-pole swing-up from hanging: every identifier + NMPC against the oracle"),
}


def scenario_module(name: str):
    """The module of scenario ``name`` (imported on first use)."""
    return registered_module("scenario", name, SCENARIOS, __name__)


def run_scenario(name: str, argv=None) -> int:
    """Run scenario ``name`` with command-line arguments ``argv``; returns the exit status.

    0 on success, 1 when the scenario's own check failed (``stress``), 2 with one line
    on stderr for a bad option or config.  An unknown ``name`` raises
    :class:`~idcontrol.errors.UnknownNameError`.
    """
    entry = registered("scenario", name, SCENARIOS, __name__)
    if SCENARIOS[name][1] == "main":
        return entry(argv)
    return main_wrapper(entry, argv)
