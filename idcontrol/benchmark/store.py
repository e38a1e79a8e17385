"""The store of a benchmark: one JSON line per finished cell, resumable after a kill.

The main process appends one fsynced line per finished cell (a
:class:`~idcontrol.results.CellResult`), so a killed benchmark loses at most the
cells that were running, and running it again computes only the cells that are not
stored.  On load a torn last line is ignored (and cut off by :meth:`ResultStore.repair`
before the next append), and a key stored twice counts once (the last line wins).
Trajectories are written atomically beside it, before their row.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..results import CellResult, read_results
from ..storage import append_line

__all__ = ["ResultStore", "save_arrays"]


class ResultStore:
    """The JSON-lines store of a benchmark: one :class:`~idcontrol.results.CellResult` per finished cell.

    Parameters
    ----------
    path : path-like
        The ``results.jsonl`` file (created on the first append).
    """

    def __init__(self, path):
        self.path = Path(path)

    def load(self) -> dict[str, CellResult]:
        """Rows by key (the last row of a key wins); a torn line is skipped.

        Raises
        ------
        ResultsError
            A complete line that does not follow the schema (naming file, line, field).
        """
        return read_results(self.path)

    def repair(self) -> int:
        """Cut a torn last line (a kill during a write) so the next append starts a fresh line.

        Returns the number of bytes removed.
        """
        if not self.path.exists():
            return 0
        with open(self.path, "rb+") as f:
            data = f.read()
            if not data or data.endswith(b"\n"):
                return 0
            cut = data.rfind(b"\n") + 1
            f.truncate(cut)
            f.flush()
            os.fsync(f.fileno())
            return len(data) - cut

    def append(self, row: CellResult) -> None:
        """Append one row and fsync it before returning."""
        append_line(self.path, row.to_json())


def save_arrays(path: Path, arrays: dict) -> None:
    """Atomic npz write: a reader never sees a half-written file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if tmp.exists():
            tmp.unlink()
        raise
