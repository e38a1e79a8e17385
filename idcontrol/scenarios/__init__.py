"""Runnable scenarios: ``idcontrol run NAME [options]`` or ``python scenarios/NAME.py``.

Every scenario takes ``--identifier``, ``--controller``, ``--signal``, ``--seed``,
``--out DIR``, ``--smoke`` and ``--config FILE`` (TOML, validated strictly), prints a
short table and writes its results and figures to the output folder.
"""

from __future__ import annotations

import importlib

from ..errors import check_name

#: name -> (module, function, one-line description)
SCENARIOS: dict[str, tuple[str, str, str]] = {
    "cart": ("single", "run_cart", "cart: collect, identify, control, compare with the oracle"),
    "pendulum": ("single", "run_pendulum", "inverted pendulum (closed-loop excitation): the same"),
    "signals": ("sweeps", "run_signals", "which excitation signal gives the best closed loop for a data budget"),
    "data_efficiency": ("sweeps", "run_data_efficiency", "closed-loop cost ratio against training length"),
    "robustness": ("sweeps", "run_robustness", "success rate under measurement noise and parameter mismatch"),
    "episodic": ("learning", "run_episodic",
                 "learning between episodes: refit on all data so far, rebuild, run again (poor data; mismatch)"),
    "online": ("learning", "run_online", "model updated inside the loop (RLS DMDc + MPC in place; "
               "sliding-window SINDYc + NMPC parameters) across a plant change"),
    "experiment_design": ("learning", "run_experiment_design",
                          "excitation chosen by informativity for a fixed budget and bound, judged in closed loop"),
    "stress": ("..stress", "run", "randomised closed-loop stress test: no NaN, no input outside its bounds"),
}


def run_scenario(name: str, argv=None):
    """Run scenario ``name`` with command-line arguments ``argv``."""
    check_name("scenario", name, SCENARIOS)
    module, func, _ = SCENARIOS[name]
    target = f"{__package__.rsplit('.', 1)[0]}.{module[2:]}" if module.startswith("..") else f"{__name__}.{module}"
    return getattr(importlib.import_module(target), func)(argv)
