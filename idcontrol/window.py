"""The recent input/output window a controller or a delay model needs: ``T_ini`` inputs and outputs.

A direct data-driven controller (DeePC, SPC) and a model on delay coordinates both
start each step from the most recent samples of the closed loop.  With the convention
of every idcontrol loop -- the output ``y_t`` is measured before the input ``u_t`` is
applied, so ``u_t`` acts first on ``y_{t+1}`` -- the window at step ``t`` holds

* the last ``T_ini`` applied inputs ``u_{t-T_ini}, ..., u_{t-1}``, and
* the last ``T_ini`` measured outputs ``y_{t-T_ini+1}, ..., y_t`` (``y_t`` included),

oldest first.  :class:`IOWindow` keeps them: ``push_output(y_t)`` when a measurement
arrives, ``push_input(u_t)`` once the input is applied.

**Warm-up.** Until ``T_ini`` inputs have been applied since :meth:`IOWindow.reset`, the
window is padded: the missing inputs with a given input (a controller pads with its
steady-state input), the missing outputs with the oldest output measured -- the plant
taken to have rested at its first measurement before the episode started.
:attr:`IOWindow.full` says when the padding is over.
"""

from __future__ import annotations

import numpy as np

from .errors import DataError, ShapeError, check_int

__all__ = ["IOWindow"]


class IOWindow:
    """The last ``length`` inputs and outputs of a loop, oldest first.

    Parameters
    ----------
    n_u, n_y : int
        Input and output dimensions.
    length : int
        ``T_ini``: samples kept of each.
    """

    def __init__(self, n_u: int, n_y: int, length: int):
        self.n_u = check_int("IOWindow", "n_u", n_u, 1, error=DataError)
        self.n_y = check_int("IOWindow", "n_y", n_y, 1, error=DataError)
        self.length = check_int("IOWindow", "length", length, 1, error=DataError)
        self._u = np.zeros((self.length, self.n_u))
        self._y = np.zeros((self.length, self.n_y))
        self.reset()

    def reset(self) -> None:
        """Forget every sample (a new episode)."""
        self.n_inputs = 0       # inputs pushed since reset
        self.n_outputs = 0      # outputs pushed since reset

    @property
    def full(self) -> bool:
        """True once ``length`` inputs and outputs are real samples (no padding)."""
        return self.n_inputs >= self.length and self.n_outputs >= self.length

    def push_output(self, y) -> None:
        """Record the output ``y_t`` (n_y,) just measured."""
        y = np.asarray(y, dtype=float).reshape(-1)
        if y.shape != (self.n_y,):
            raise ShapeError(f"IOWindow.push_output: expected shape ({self.n_y},), received {y.shape}")
        self._y[:-1] = self._y[1:]
        self._y[-1] = y
        self.n_outputs += 1

    def push_input(self, u) -> None:
        """Record the input ``u_t`` (n_u,) just applied."""
        u = np.asarray(u, dtype=float).reshape(-1)
        if u.shape != (self.n_u,):
            raise ShapeError(f"IOWindow.push_input: expected shape ({self.n_u},), received {u.shape}")
        self._u[:-1] = self._u[1:]
        self._u[-1] = u
        self.n_inputs += 1

    def past(self, u_pad) -> tuple[np.ndarray, np.ndarray]:
        """``(u_ini (length, n_u), y_ini (length, n_y))``, padded during the warm-up.

        Missing inputs are ``u_pad`` (n_u,); missing outputs repeat the oldest output
        measured.  New arrays (the caller may keep them).
        """
        if self.n_outputs == 0:
            raise DataError("IOWindow.past: no output measured since reset; push_output(y) first")
        u, y = self._u.copy(), self._y.copy()
        missing_u = self.length - min(self.n_inputs, self.length)
        if missing_u:
            u[:missing_u] = np.asarray(u_pad, dtype=float).reshape(self.n_u)
        missing_y = self.length - min(self.n_outputs, self.length)
        if missing_y:
            y[:missing_y] = y[missing_y]
        return u, y

    def __repr__(self) -> str:
        return (f"IOWindow(n_u={self.n_u}, n_y={self.n_y}, length={self.length}, inputs={self.n_inputs}, "
                f"outputs={self.n_outputs})")
