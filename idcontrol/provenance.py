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

The same code can still give other numbers on another **numerical stack**: other versions
of the numerical libraries (:data:`NUMERICAL_PACKAGES`) or another BLAS kernel.  OpenBLAS
picks its kernel for the CPU it runs on (``OPENBLAS_CORETYPE`` forces one); two kernels
round differently (1e-15 relative), and a warm-started solver or a fallback decision can
turn that into another iteration count or another fallback step.  Every row therefore
records the BLAS libraries loaded in the process that computed it (:class:`BLASLibrary`,
from threadpoolctl), and :meth:`Provenance.stack_differences` names what differs between
two rows' stacks.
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

__all__ = ["VERSIONED_PACKAGES", "NUMERICAL_PACKAGES", "BLASLibrary", "Provenance", "library_versions",
           "blas_libraries", "machine_info", "code_fingerprint", "source_hash", "current_provenance"]

#: the libraries whose version can change a computed number: a row computed with another
#: version of one of them was computed on another numerical stack
NUMERICAL_PACKAGES = ("numpy", "scipy", "osqp", "daqp", "casadi", "control", "pysindy", "pykoopman",
                      "scikit-learn", "torch")

#: packages whose versions a run records
VERSIONED_PACKAGES = ("idcontrol", *NUMERICAL_PACKAGES, "threadpoolctl", "gymnasium", "matplotlib", "dask",
                      "distributed")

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


@dataclass(frozen=True)
class BLASLibrary:
    """One BLAS library loaded in a process, as threadpoolctl reports it.

    Attributes
    ----------
    library : str
        File name of the shared library (``"libscipy_openblas64_-32a4b2a6.so"``): numpy and
        scipy each load their own.
    api : str
        Its implementation (threadpoolctl's ``internal_api``: ``"openblas"``, ``"mkl"``, ...).
    version : str or None
    architecture : str or None
        The kernel in use (OpenBLAS's ``"Haswell"``, ``"SandyBridge"``, ...); None where the
        library does not say (MKL).
    num_threads : int
        Threads it may use (recorded; not part of the comparison of stacks).
    """

    library: str
    api: str
    version: str | None = None
    architecture: str | None = None
    num_threads: int = 1

    @property
    def label(self) -> str:
        """``"openblas 0.3.31.188.0 (Haswell)"``."""
        kernel = f" ({self.architecture})" if self.architecture else ""
        return f"{self.api} {self.version or '?'}{kernel}"


def blas_libraries() -> tuple[BLASLibrary, ...]:
    """The BLAS libraries loaded in this process, sorted by file name.

    numpy's and scipy's BLAS are loaded first (``scipy.linalg``), so that the record does
    not depend on which computation ran before; others (torch's, once a neural model was
    built) appear when they are loaded.

    Returns
    -------
    tuple of BLASLibrary
        Empty when threadpoolctl is not installed.
    """
    try:
        import threadpoolctl
    except ImportError:
        return ()
    import numpy  # noqa: F401 - loads numpy's BLAS
    import scipy.linalg  # noqa: F401 - loads scipy's BLAS
    out = []
    for lib in threadpoolctl.threadpool_info():
        if lib.get("user_api") != "blas":
            continue
        out.append(BLASLibrary(library=Path(str(lib.get("filepath", "?"))).name, api=str(lib.get("internal_api", "?")),
                               version=None if lib.get("version") is None else str(lib["version"]),
                               architecture=None if lib.get("architecture") is None else str(lib["architecture"]),
                               num_threads=int(lib.get("num_threads") or 1)))
    return tuple(sorted(out, key=lambda b: b.library))


def machine_info() -> dict[str, Any]:
    """The machine this process runs on.

    Returns
    -------
    dict
        ``hostname``, ``platform``, ``machine`` (architecture), ``cpu`` (model name),
        ``cpu_count`` (logical CPUs), ``usable_cpus`` (those this process may run on) and
        ``blas`` (:func:`blas_libraries`, each as a dict: the kernel OpenBLAS chose for
        this CPU).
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
            "cpu": cpu, "cpu_count": os.cpu_count(), "usable_cpus": usable,
            "blas": [dataclasses.asdict(b) for b in blas_libraries()]}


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
    blas : tuple of BLASLibrary
        :func:`blas_libraries` of the process that computed the row (empty in rows written
        before it was recorded).
    """

    idcontrol: str | None
    fingerprint: str
    source_hash: str
    libraries: dict = field(default_factory=dict)
    blas: tuple[BLASLibrary, ...] = ()

    @property
    def label(self) -> str:
        """One short name for tables: ``"0.3.0 @ git:1a2b3c4d"``."""
        fp = self.fingerprint
        kind, _, value = fp.partition(":")
        return f"{self.idcontrol or '?'} @ {kind}:{value[:12]}" if value else f"{self.idcontrol or '?'} @ {fp}"

    def same_code(self, other: "Provenance | None") -> bool:
        """Both rows come from the same package sources and idcontrol version."""
        return other is not None and (self.source_hash, self.idcontrol) == (other.source_hash, other.idcontrol)

    def stack_differences(self, other: "Provenance") -> list[str]:
        """How ``other``'s numerical stack differs from this one, one phrase each (empty: the same).

        Compared: the versions of :data:`NUMERICAL_PACKAGES` and, for each BLAS library
        loaded in both processes (the same file name), its implementation, version and
        kernel.  A library loaded in only one of the two processes is not a difference
        (torch's BLAS loads with the first neural model); the thread counts are not compared.

        Parameters
        ----------
        other : Provenance
            The provenance of a stored row; ``self`` is usually :func:`current_provenance`.

        Returns
        -------
        list of str
            ``"openblas kernel SandyBridge (here: Haswell) in libscipy_openblas64_-32a4b2a6.so"``,
            ``"osqp 1.1.2 (here: 1.1.3)"``, ...
        """
        out = []
        for name in NUMERICAL_PACKAGES:
            mine, theirs = self.libraries.get(name), other.libraries.get(name)
            if mine != theirs:
                out.append(f"{name} {theirs or 'not installed'} (here: {mine or 'not installed'})")
        here = {b.library: b for b in self.blas}
        for b in other.blas:
            h = here.get(b.library)
            if h is None:
                continue
            if (b.api, b.version) != (h.api, h.version):
                out.append(f"BLAS {b.api} {b.version} (here: {h.api} {h.version}) in {b.library}")
            elif b.architecture != h.architecture:
                out.append(f"{b.api} kernel {b.architecture} (here: {h.architecture}) in {b.library}")
        return out

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@functools.lru_cache(maxsize=1)
def _code_provenance() -> Provenance:
    versions = library_versions()
    return Provenance(idcontrol=versions.get("idcontrol"), fingerprint=code_fingerprint(),
                      source_hash=source_hash(), libraries=versions)


def current_provenance() -> Provenance:
    """The :class:`Provenance` of the code running in this process.

    The code and the library versions are computed once per process; the BLAS libraries at
    each call, so that a row records the thread count its computation ran with.
    """
    return dataclasses.replace(_code_provenance(), blas=blas_libraries())
