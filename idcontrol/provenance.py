"""Where a run happened: the machine and the library versions a result depends on.

A benchmark records both in its ``run.json``, the report prints them, and the speed
measurements put them beside their timings, so that a number can be traced to the
machine and the versions that produced it.
"""

from __future__ import annotations

import os
import platform
import socket
from importlib import metadata
from pathlib import Path
from typing import Any

__all__ = ["VERSIONED_PACKAGES", "library_versions", "machine_info"]

#: packages whose versions a run records
VERSIONED_PACKAGES = ("idcontrol", "numpy", "scipy", "casadi", "osqp", "control", "pysindy", "pykoopman",
                      "scikit-learn", "torch", "gymnasium", "matplotlib", "dask", "distributed")


def library_versions() -> dict[str, str | None]:
    """Installed versions of the libraries a benchmark depends on.

    Returns
    -------
    dict
        ``"python"`` and each of :data:`VERSIONED_PACKAGES` -> version string, None when
        the package is not installed.
    """
    out: dict[str, str | None] = {"python": platform.python_version()}
    for name in VERSIONED_PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def machine_info() -> dict[str, Any]:
    """The machine this process runs on.

    Returns
    -------
    dict
        ``hostname``, ``platform``, ``machine`` (architecture), ``cpu`` (model name),
        ``cpu_count`` (logical CPUs) and ``usable_cpus`` (those this process may run on).
    """
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass  # not Linux: platform.processor() is the best there is
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:  # macOS and Windows have no affinity mask
        usable = os.cpu_count()
    return {"hostname": socket.gethostname(), "platform": platform.platform(), "machine": platform.machine(),
            "cpu": cpu, "cpu_count": os.cpu_count(), "usable_cpus": usable}
