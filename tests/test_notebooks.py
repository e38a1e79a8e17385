"""Execute every teaching notebook from its paired jupytext ``.py`` file, in reduced mode.

Each notebook reads ``IDCONTROL_NOTEBOOK_SMOKE=1`` in its first code cell and shrinks
its data and horizons; the test runs it cell by cell in a fresh kernel of the
*current* interpreter (``notebooks/_execute.py``, the same code that regenerates the
committed outputs) and fails on the first error: nbclient raises
``CellExecutionError`` with the failing cell and its traceback.  The committed
``.ipynb`` files must have the same code as their ``.py`` files and hold the outputs of
a full run.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import jupytext
import nbformat
import pytest

NOTEBOOKS_DIR = Path(__file__).resolve().parents[1] / "notebooks"
NOTEBOOKS = sorted(p for p in NOTEBOOKS_DIR.glob("*.py") if not p.name.startswith("_"))
CELL_TIMEOUT = 120  # s per cell; the slowest cell of a reduced run takes a few seconds
MAX_IPYNB_BYTES = 2_000_000


def _runner():
    spec = importlib.util.spec_from_file_location("notebooks_execute", NOTEBOOKS_DIR / "_execute.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _streams(nb) -> str:
    return "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
                   if o.get("output_type") == "stream")


def _code(nb) -> list[str]:
    return [c.source.strip() for c in nb.cells if c.cell_type == "code"]


def test_the_notebooks_are_there():
    assert {p.stem for p in NOTEBOOKS} >= {"cart_identification", "pendulum_exercise", "pendulum_swingup"}


def test_the_kernel_is_this_interpreter():
    km = _runner().kernel_manager()
    assert km.kernel_spec.argv[0] == sys.executable, km.kernel_spec.argv


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs_in_reduced_mode(path, monkeypatch):
    monkeypatch.setenv("IDCONTROL_NOTEBOOK_SMOKE", "1")
    nb = _runner().run(path, timeout=CELL_TIMEOUT)  # raises on the first failing cell
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert not [o for o in outputs if o.get("output_type") == "error"]
    assert "smoke mode: True" in _streams(nb), "the notebook did not run to its end in reduced mode"
    assert any("image/png" in o.get("data", {}) for o in outputs), "the notebook drew no figure"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_committed_ipynb_matches_its_py_and_holds_a_full_run(path):
    ipynb = path.with_suffix(".ipynb")
    assert ipynb.is_file(), f"{ipynb.name} is missing: run `python notebooks/_execute.py {path.name}`"
    executed = nbformat.read(ipynb, as_version=4)
    assert _code(executed) == _code(jupytext.read(path)), \
        f"{ipynb.name} differs from {path.name}: run `python notebooks/_execute.py notebooks/{path.name}`"
    code_cells = [c for c in executed.cells if c.cell_type == "code"]
    assert not any(o.get("output_type") == "error" for c in code_cells for o in c.get("outputs", []))
    assert "smoke mode: False" in _streams(executed), f"{ipynb.name} does not hold the outputs of a full run"
    assert ipynb.stat().st_size < MAX_IPYNB_BYTES, f"{ipynb.name}: {ipynb.stat().st_size} bytes"
