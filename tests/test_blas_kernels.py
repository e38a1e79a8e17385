"""The accuracy tests again under two other OpenBLAS kernels, each in a process of its own.

OpenBLAS picks its compute kernel for the CPU when it loads (``OPENBLAS_CORETYPE`` forces one).
Two kernels round the same products differently, and a warm-started solver can turn a
difference of 1e-15 in a QP into another iteration count, so a test that passes under this
machine's kernel can fail under another's.  The main run covers the kernel in use here; this
test runs ``tests/test_mpc_accuracy.py`` under the first two of :data:`KERNELS` that differ from
it and that the CPU can run, at the same time, in subprocesses (the kernel must be chosen
before numpy loads), and checks that each process used another kernel than this one.  ``python -m
pytest -q -s tests/test_blas_kernels.py`` prints the worst OSQP iteration counts under each.
"""

from __future__ import annotations

import os
import platform
import subprocess
import sys
from pathlib import Path

import pytest

from idcontrol.provenance import blas_libraries

ROOT = Path(__file__).resolve().parents[1]

#: OpenBLAS kernels and the CPU flags (as /proc/cpuinfo names them) each needs, in the order they are tried
KERNELS = {"Haswell": ("avx2", "fma"), "SandyBridge": ("avx",), "Prescott": ("pni",)}   # pni: SSE3

_KERNEL_OF_PROCESS = ("from idcontrol.provenance import blas_libraries; "
                      "print(','.join(sorted({b.architecture or '?' for b in blas_libraries()})))")


def _cpu_flags() -> set[str]:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                return set(line.split(":", 1)[1].split())
    except OSError:
        pass
    return set()


def _kernel_here() -> str:
    return ",".join(sorted({b.architecture or "?" for b in blas_libraries()}))


def _other_kernels() -> list[str]:
    """The first two of KERNELS this CPU runs, other than the kernel of this process."""
    here = _kernel_here().lower()
    flags = _cpu_flags()
    return [k for k, need in KERNELS.items() if k.lower() != here and set(need) <= flags][:2]


@pytest.mark.slow
def test_the_accuracy_tests_pass_under_two_other_openblas_kernels():
    if platform.machine() not in ("x86_64", "AMD64") or not any(b.api == "openblas" for b in blas_libraries()):
        pytest.skip("OPENBLAS_CORETYPE chooses among x86-64 OpenBLAS kernels; numpy here uses another BLAS")
    kernels = _other_kernels()
    assert len(kernels) == 2, f"expected two OpenBLAS kernels this CPU can run besides its own, found {kernels}"
    envs = {k: dict(os.environ, OPENBLAS_CORETYPE=k) for k in kernels}
    for kernel, env in envs.items():
        used = subprocess.run([sys.executable, "-c", _KERNEL_OF_PROCESS], env=env, capture_output=True, text=True,
                              check=True).stdout.strip()
        # OpenBLAS reports some kernels by another name (Prescott runs as "Katmai"): another kernel is what counts
        assert used not in ("", "?") and used.lower() != _kernel_here().lower(), \
            f"OPENBLAS_CORETYPE={kernel}: expected another kernel than this process's {_kernel_here()}, received {used}"
    cmd = [sys.executable, "-m", "pytest", "-q", "-s", "-p", "no:cacheprovider", "tests/test_mpc_accuracy.py"]
    runs = {k: subprocess.Popen(cmd, env=env, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
            for k, env in envs.items()}
    outputs = {k: p.communicate(timeout=1200)[0] for k, p in runs.items()}
    for kernel, out in outputs.items():
        counts = [line for line in out.splitlines() if "worst step per data seed" in line]
        print(f"\nOPENBLAS_CORETYPE={kernel}:\n" + "\n".join(counts) + "\n" + out.strip().splitlines()[-1])
    for kernel, p in runs.items():
        assert p.returncode == 0, f"OPENBLAS_CORETYPE={kernel}: tests/test_mpc_accuracy.py failed:\n" \
                                  f"{outputs[kernel][-4000:]}"
