"""Execute notebooks from their jupytext ``.py`` files and write the paired ``.ipynb`` with outputs.

    python notebooks/_execute.py                       # every notebook, full run
    python notebooks/_execute.py notebooks/pendulum_exercise.py
    IDCONTROL_NOTEBOOK_SMOKE=1 python notebooks/_execute.py --no-write   # reduced run, nothing written

The kernel is ipykernel in the interpreter running this script (no registered
kernel needed).  Needs the ``dev`` extra (jupytext, nbclient, ipykernel).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def kernel_manager():
    """A kernel manager for ipykernel in this interpreter (``sys.executable``).

    With no kernel directories to search, jupyter_client falls back on the spec that
    ipykernel builds for the running interpreter.
    """
    from jupyter_client.kernelspec import KernelSpecManager
    from jupyter_client.manager import KernelManager

    return KernelManager(kernel_name="python3", kernel_spec_manager=KernelSpecManager(kernel_dirs=[]))


def run(path: Path, *, timeout: int = 600):
    """Run the notebook ``path`` (a ``.py`` file) top to bottom in a fresh kernel.

    Returns the executed notebook (``nbformat.NotebookNode``, with outputs).  Raises
    ``nbclient.exceptions.CellExecutionError``, naming the cell, on the first error;
    ``timeout`` is per cell, s.  The kernel inherits this process's environment (so
    ``IDCONTROL_NOTEBOOK_SMOKE`` set here reaches the notebook).
    """
    import jupytext
    from nbclient import NotebookClient

    nb = jupytext.read(path)
    NotebookClient(nb, km=kernel_manager(), timeout=timeout,
                   resources={"metadata": {"path": str(path.parent)}}).execute()
    return nb


def execute(path: Path, *, write: bool = True, timeout: int = 600) -> float:
    """Run the notebook and write its ``.ipynb`` next to it; return the wall time, s."""
    import jupytext

    t0 = time.perf_counter()
    nb = run(path, timeout=timeout)
    elapsed = time.perf_counter() - t0
    if write:
        jupytext.write(nb, path.with_suffix(".ipynb"), fmt="ipynb")
    return elapsed


def notebooks() -> list[Path]:
    """The notebooks' ``.py`` files (this script and other ``_*.py`` files excluded)."""
    return sorted(p for p in HERE.glob("*.py") if not p.name.startswith("_"))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("paths", nargs="*", type=Path, help="notebook .py files (default: all)")
    parser.add_argument("--no-write", action="store_true", help="execute only, do not write the .ipynb")
    args = parser.parse_args(argv)
    for path in args.paths or notebooks():
        elapsed = execute(path, write=not args.no_write)
        print(f"{path.name}: executed in {elapsed:.1f} s" + ("" if args.no_write else f", wrote "
                                                              f"{path.with_suffix('.ipynb').name}"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
