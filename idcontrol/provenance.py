"""Where a run happened and which code produced it: machine, library versions, code fingerprint.

A benchmark records the machine and the library versions in its ``run.json``, and every
row of its store carries a :class:`Provenance` (the idcontrol version, a fingerprint of
the code and the library versions), so that a number can be traced to the code that
produced it and a row from other code is not silently reused
(:func:`idcontrol.benchmark.run_benchmark`'s ``stale`` option).  The report lists the
code versions behind its rows; the speed measurements put the machine beside their
timings.

The code fingerprint is ``"git:<commit>"`` when the package lies in a git checkout whose
package folder has no uncommitted change, else ``"sources:<sha256 prefix>"`` of the
package's Python sources.  The source hash is always recorded too; it is what decides
whether two rows come from the same code (two commits that differ only outside the
package, in the docs say, produce the same rows).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import os
import platform
import socket
import subprocess
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

__all__ = ["VERSIONED_PACKAGES", "Provenance", "library_versions", "machine_info", "code_fingerprint",
           "source_hash", "current_provenance"]

#: packages whose versions a run records
VERSIONED_PACKAGES = ("idcontrol", "numpy", "scipy", "casadi", "osqp", "control", "pysindy", "pykoopman",
                      "scikit-learn", "torch", "gymnasium", "matplotlib", "dask", "distributed")

#: the package's own folder (what the source hash covers)
PACKAGE_DIR = Path(__file__).resolve().parent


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


def source_hash(package_dir: Path | str = PACKAGE_DIR) -> str:
    """SHA-256 (first 16 hex digits) of the package's ``.py`` files: their paths and contents, sorted.

    Parameters
    ----------
    package_dir : path-like
        The package folder (default: idcontrol's own).
    """
    root = Path(package_dir)
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        if "__pycache__" in path.parts:
            continue
        h.update(path.relative_to(root).as_posix().encode())
        h.update(b"\0")
        h.update(path.read_bytes())
        h.update(b"\0")
    return h.hexdigest()[:16]


def _git(package_dir: Path, *args: str) -> str | None:
    try:
        out = subprocess.run(["git", "-C", str(package_dir), *args], capture_output=True, text=True, timeout=10,
                             check=False)
    except (OSError, subprocess.SubprocessError):
        return None  # no git on this machine
    return out.stdout.strip() if out.returncode == 0 else None


def code_fingerprint(package_dir: Path | str = PACKAGE_DIR) -> str:
    """``"git:<commit>"`` for a clean git checkout of the package, else ``"sources:<hash>"``.

    Clean means ``git status`` lists no change under the package folder (tracked or
    untracked ``.py`` files); an installed copy outside a checkout gets the source hash.
    """
    root = Path(package_dir)
    commit = _git(root, "rev-parse", "HEAD")
    if commit:
        status = _git(root, "status", "--porcelain", "--untracked-files=all", "--", ".")
        if status == "":
            return f"git:{commit}"
    return f"sources:{source_hash(root)}"


@dataclass(frozen=True)
class Provenance:
    """The code that produced a result row.

    Attributes
    ----------
    idcontrol : str or None
        The installed idcontrol version.
    fingerprint : str
        :func:`code_fingerprint`: ``"git:<commit>"`` or ``"sources:<hash>"``.
    source_hash : str
        :func:`source_hash` of the package: equal hashes, same code.
    libraries : dict
        :func:`library_versions`.
    """

    idcontrol: str | None
    fingerprint: str
    source_hash: str
    libraries: dict = field(default_factory=dict)

    @property
    def label(self) -> str:
        """One short name for tables: ``"0.3.0 @ git:1a2b3c4d"``."""
        fp = self.fingerprint
        kind, _, value = fp.partition(":")
        return f"{self.idcontrol or '?'} @ {kind}:{value[:12]}" if value else f"{self.idcontrol or '?'} @ {fp}"

    def same_code(self, other: "Provenance | None") -> bool:
        """Both rows come from the same package sources and idcontrol version."""
        return other is not None and (self.source_hash, self.idcontrol) == (other.source_hash, other.idcontrol)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@functools.lru_cache(maxsize=1)
def current_provenance() -> Provenance:
    """The :class:`Provenance` of the code running in this process (computed once per process)."""
    versions = library_versions()
    return Provenance(idcontrol=versions.get("idcontrol"), fingerprint=code_fingerprint(),
                      source_hash=source_hash(), libraries=versions)
