"""Recognising a model that is linear in a lifted space (DMDc, EDMDc).

A :class:`~idcontrol.models.LiftedLinearModel` predicts with the linear recursion
``z+ = A z + B u``, ``x = C z`` from ``z0 = lift(x)``; LQR and Koopman MPC then work
on the lifted state.  The check is structural (duck typing), so a lifted model from
elsewhere with ``A``, ``B``, ``C`` and ``lift`` qualifies too.
"""

from __future__ import annotations

import numpy as np

__all__ = ["is_lifted"]


def is_lifted(model) -> bool:
    """True for a model linear in a lifted space (has ``A``, ``B``, ``C`` and ``lift``)."""
    A, B, C = (getattr(model, k, None) for k in ("A", "B", "C"))
    if A is None or B is None or C is None or not callable(getattr(model, "lift", None)):
        return False
    A, B, C = np.asarray(A), np.asarray(B), np.asarray(C)
    return (A.ndim == 2 and B.ndim == 2 and C.ndim == 2 and A.shape[0] == A.shape[1] == B.shape[0] == C.shape[1]
            and C.shape[0] == model.n_x)
