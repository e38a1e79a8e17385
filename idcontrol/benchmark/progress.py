"""The benchmark's progress: a tqdm bar on a terminal, and one summary line at the end."""

from __future__ import annotations

import math
import sys
import time

from tqdm import tqdm

__all__ = ["Progress"]


class Progress:
    """Progress of a benchmark's cells on stderr.

    On a terminal a tqdm bar (cells done, failures, elapsed, time left) is redrawn in
    place; elsewhere (a log file, a pipe, CI) nothing is written while cells run.  In
    both cases :meth:`close` writes one summary line:
    ``benchmark: 12/40 cells, 1 failed, 0:42 elapsed``.

    Parameters
    ----------
    total : int
        Cells to compute.
    enabled : bool
        False: write nothing at all.
    stream : file-like, optional
        Default ``sys.stderr`` (looked up when the bar is made, so a redirected
        stderr is honoured).
    """

    def __init__(self, total: int, enabled: bool, stream=None):
        self.total, self.enabled = total, enabled
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.t0 = time.perf_counter()
        self.done = self.failed = 0
        self._bar = tqdm(total=total, desc="benchmark", unit="cell", file=self.stream, leave=False,
                         disable=not (enabled and self.tty and total), dynamic_ncols=True)

    def update(self, failed: bool) -> None:
        """One more cell done (``failed``: its row is a failure)."""
        self.done += 1
        self.failed += int(failed)
        self._bar.set_postfix_str(f"{self.failed} failed", refresh=False)
        self._bar.update(1)

    def summary(self) -> str:
        """The one-line summary :meth:`close` writes."""
        el = time.perf_counter() - self.t0
        return f"benchmark: {self.done}/{self.total} cells, {self.failed} failed, {_clock(el)} elapsed"

    def close(self) -> None:
        """Remove the bar and write the summary line (when enabled and there was anything to do)."""
        self._bar.close()
        if self.enabled and self.total:
            self.stream.write(self.summary() + "\n")
            self.stream.flush()


def _clock(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    m, s = divmod(int(round(seconds)), 60)
    return f"{m:d}:{s:02d}"
