"""One speed run: every section the config asks for, the machine it ran on, ``speed.json`` and ``speed.md``."""

from __future__ import annotations

import os
import platform
import sys
import time
import warnings
from importlib import metadata
from pathlib import Path

from ..provenance import machine_info
from ..scenarios.common import default_out, write_json
from .config import SpeedConfig
from .goals import goals as evaluate_goals
from .records import SpeedResult
from .sections import fit_section, grid_section, linear_section, nmpc_section

#: packages whose versions the run records
_VERSIONED = ("idcontrol", "numpy", "scipy", "osqp", "casadi", "control", "do-mpc", "pysindy", "pykoopman",
              "scikit-learn", "torch", "gymnasium")


def machine_description() -> dict:
    """CPU model, cores, OS, Python and library versions of this machine."""
    info = machine_info()
    versions = {}
    for pkg in _VERSIONED:
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            versions[pkg] = None
    return {"cpu": info["cpu"], "cpu_count": info["cpu_count"], "usable_cpus": info["usable_cpus"],
            "platform": info["platform"], "python": platform.python_version(), "versions": versions}


def _loadavg():
    try:
        return [float(v) for v in os.getloadavg()]
    except (AttributeError, OSError):
        return None


# --- the run -------------------------------------------------------------------------------------

def run_speed(config: SpeedConfig | None = None, out=None, *, log=None) -> SpeedResult:
    """Measure everything ``config`` asks for; write ``speed.json`` and ``speed.md`` to ``out``.

    Parameters
    ----------
    config : SpeedConfig, optional
        Default: the full run (``SpeedConfig()``).
    out : path-like, optional
        Output folder (default ``out/speed``); the benchmark runs use sub-folders.
    log : callable, optional
        Progress messages (default: stderr).

    Returns
    -------
    SpeedResult
    """
    config = config or SpeedConfig()
    out = Path(out) if out is not None else default_out("speed")
    out.mkdir(parents=True, exist_ok=True)
    log = log or (lambda msg: print(f"[speed] {msg}", file=sys.stderr, flush=True))
    t_start = time.perf_counter()
    machine = machine_description()
    load = {"start": _loadavg()}
    timings, checks, fits, grids, notes = [], [], [], [], []
    extras: dict[str, dict] = {"linear": {}, "nmpc": {}}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")          # fallbacks are counted in the tables instead
        if "linear" in config.sections:
            for t in config.tasks:
                tm, ck, ex = linear_section(config, t, log)
                timings += tm
                checks += ck
                extras["linear"][t] = ex
        if "nmpc" in config.sections:
            for t in config.tasks:
                tm, ck, ex = nmpc_section(config, t, log)
                timings += tm
                checks += ck
                extras["nmpc"][t] = ex
                if "dompc_missing" in ex and ex["dompc_missing"] not in notes:
                    notes.append(ex["dompc_missing"])
    load["after_controllers"] = _loadavg()
    if "fit" in config.sections:
        fits = fit_section(config, log)
    if "benchmark" in config.sections:
        grids = grid_section(config, out, log)
    load["end"] = _loadavg()
    machine["loadavg"] = load
    goals = evaluate_goals(extras, grids)
    result = SpeedResult(config=config, machine=machine, timings=tuple(timings), checks=tuple(checks),
                         fits=tuple(fits), grids=tuple(grids), goals=tuple(goals), notes=tuple(notes),
                         wall_time=time.perf_counter() - t_start)
    doc = result.to_dict()
    doc["ratios"] = extras
    write_json(out / "speed.json", doc)
    (out / "speed.md").write_text(result.markdown() + "\n")
    return result
