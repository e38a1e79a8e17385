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
from .direct import direct_section
from .goals import goals as evaluate_goals
from .grid import grid_breakdown, grid_section
from .records import SpeedResult
from .sections import fit_section, linear_section, nmpc_section

#: packages whose versions the run records
_VERSIONED = ("idcontrol", "numpy", "scipy", "osqp", "casadi", "daqp", "do-mpc", "deepctools", "pysindy",
              "pykoopman", "scikit-learn", "torch", "gymnasium")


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

def run_speed(config: SpeedConfig | None = None, out=None, *, log=None,
              command: str = "idcontrol speed") -> SpeedResult:
    """Measure everything ``config`` asks for; write ``speed.json`` and ``speed.md`` to ``out``.

    Parameters
    ----------
    config : SpeedConfig, optional
        Default: the full run (``SpeedConfig()``).
    out : path-like, optional
        Output folder (default ``out/speed``); the benchmark runs use sub-folders.
    log : callable, optional
        Progress messages (default: stderr).
    command : str
        The command line that ran it, named in ``speed.md``.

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
    timings, checks, fits, grids, notes, peers, kinds, phases, ratio_rows = [], [], [], [], [], [], [], [], []
    extras: dict[str, dict] = {"linear": {}, "nmpc": {}}
    runs = []
    if "linear" in config.sections:
        runs += [("linear", linear_section, t) for t in config.linear_tasks]
    if "nmpc" in config.sections:
        runs += [("nmpc", nmpc_section, t) for t in config.nmpc_tasks]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")          # fallbacks are counted in the tables instead
        for section, fn, task in runs:
            for noise in config.noise:
                tm, ck, pr, kd, ratios, rr, nt = fn(config, task, noise, log)
                ratio_rows += rr
                timings += tm
                checks += ck
                peers += pr
                kinds += kd
                extras[section][(task, noise)] = ratios
                notes += [n for n in nt if n not in notes]
    direct = []
    extras["deepc"] = {}
    if "deepc" in config.sections:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for case in config.deepc_cases:
                tm, ck, pr, costs, ratios, nt = direct_section(config, case, log)
                timings += tm
                checks += ck
                peers += pr
                direct += costs
                extras["deepc"][(case, 0.0)] = ratios
                notes += [n for n in nt if n not in notes]
    load["after_controllers"] = _loadavg()
    if "fit" in config.sections:
        fits = fit_section(config, log)
    if "benchmark" in config.sections:
        grids, store = grid_section(config, out, log)
        phases = grid_breakdown(config, grids[-1], store, log)
    load["end"] = _loadavg()
    machine["loadavg"] = load
    goals = evaluate_goals(extras, grids)
    result = SpeedResult(config=config, machine=machine, timings=tuple(timings), checks=tuple(checks),
                         fits=tuple(fits), grids=tuple(grids), goals=tuple(goals), notes=tuple(notes),
                         wall_time=time.perf_counter() - t_start, peers=tuple(peers), kinds=tuple(kinds),
                         phases=tuple(phases), command=command, ratios=tuple(ratio_rows), direct=tuple(direct))
    doc = result.to_dict()
    doc["goal_inputs"] = {sec: {f"{task}@noise={noise:g}": r for (task, noise), r in by.items()}
                     for sec, by in extras.items()}
    write_json(out / "speed.json", doc)
    (out / "speed.md").write_text(result.markdown() + "\n")
    return result
