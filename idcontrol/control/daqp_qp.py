"""DAQP plumbing of the condensed linear MPC: the dense QP set up once, updated and warm-started each step.

DAQP (Arnström, Bemporad & Axehill 2022) is a dual active-set solver for dense QPs
``min 1/2 v'Hv + f'v  s.t.  bl <= [I; A] v <= bu``: its first rows are simple bounds
on the variables, the others general rows.  On the small condensed MPC problems (a
few hundred variables at most) it solves exactly (to its primal tolerance 1e-6, with
the active set identified) in a few microseconds when it starts from the right active
set, which the previous plan shifted one step usually is.

:class:`DAQPLoop` holds one ``daqp.Model``.  The condensed formulation
(:class:`~idcontrol.control.qp_condensed.CondensedQP`) permutes its rows (inputs, soft
upper, soft lower, slacks) into DAQP's order (simple bounds of ``v = [du, s]`` first)
once at setup; per step the loop takes the new linear term and bounds, already in
DAQP's order, and starts from an active set:

* ``"previous"`` (the controller's default): the active set of the last solve, as
  DAQP's workspace holds it *with its factorisation*, so a step whose active set has
  not changed costs one update and one iteration;
* ``"shifted"``: the previous plan's active set shifted one step forward (``sense``
  flags: 1 = active at the upper bound, 3 = at the lower bound), shifted by the
  controller's :class:`~idcontrol.control.base.Shift`.  DAQP then factorises that
  active set anew at every step.

On the cart transient (the input saturated over most of the horizon, 45 active
bounds) both start from nearly the right set and need the same iterations (median 1),
so the refactorisation of ``"shifted"`` is pure cost, several times the solve itself.
The controller uses the shifted active set where the previous one is stale:
after a fallback (the plan is more than one step old).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import OptionError, SolverError

__all__ = ["DAQPLoop", "daqp_settings", "daqp_status", "active_set", "DAQP_EXITFLAGS",
           "DAQP_WARM_STARTS"]

#: values of the option ``daqp_warm_start``
DAQP_WARM_STARTS = ("previous", "shifted")

#: DAQP's exit flags and their names, as DAQP's documentation lists them ("Exit flags" on its
#: parameters page), in lower case
DAQP_EXITFLAGS = {2: "soft optimal", 1: "optimal", -1: "infeasible", -2: "cycling detected",
                  -3: "unbounded problem", -4: "iteration limit reached", -5: "nonconvex problem",
                  -6: "initial working set overdetermined", -7: "time limit reached", -8: "unsupported problem"}


def daqp_status(flag: int) -> str:
    """The status a step records for DAQP's exit flag: ``"daqp: infeasible (-1)"``.

    The name is DAQP's own (:data:`DAQP_EXITFLAGS`); a flag DAQP's documentation does not
    list is recorded by its number (``"daqp: exit flag -9"``).
    """
    flag = int(flag)
    name = DAQP_EXITFLAGS.get(flag)
    return f"daqp: {name} ({flag})" if name is not None else f"daqp: exit flag {flag}"


def _own_diagnosis(H, bl, bu) -> str:
    """What idcontrol finds wrong with the QP itself (beside DAQP's flag); empty when nothing.

    A Cholesky factorisation of the symmetric part of ``H`` (numpy's LAPACK) tells whether
    the Hessian is numerically positive definite; the bounds are checked for NaN and for a
    lower bound above its upper bound.
    """
    H = np.asarray(H, dtype=float)
    found = []
    if not np.all(np.isfinite(H)):
        found.append("the Hessian has non-finite entries")
    else:
        try:
            np.linalg.cholesky(0.5 * (H + H.T))
        except np.linalg.LinAlgError:
            found.append(f"the Hessian is not numerically positive definite (Cholesky fails; largest entry "
                         f"{np.max(np.abs(H)):.3g})")
    bl, bu = np.asarray(bl, dtype=float), np.asarray(bu, dtype=float)
    if np.isnan(bl).any() or np.isnan(bu).any():
        found.append("a bound is NaN")
    crossed = int(np.sum(bl > bu))
    if crossed:
        found.append(f"{crossed} lower bound(s) above their upper bound")
    return "; ".join(found)

# sense flags of DAQP: ACTIVE = 1, LOWER = 2, SOFT = 8
_ACTIVE_UPPER, _ACTIVE_LOWER, SOFT = 1, 3, 8


def daqp_settings(extra: dict[str, Any], where: str) -> dict[str, Any]:
    """DAQP settings: ``iter_limit`` high enough for a cold start, plus ``extra`` (unknown keys raise)."""
    import daqp
    valid = set(daqp.Model().settings)
    unknown = sorted(set(extra) - valid)
    if unknown:
        raise OptionError(f"{where}: daqp_settings: unknown DAQP setting(s) {unknown}; valid: {sorted(valid)}")
    return {"iter_limit": 2000, **extra}


class DAQPLoop:
    """A dense QP in DAQP, set up once; per step new ``f``, bounds and warm-start active set.

    Parameters
    ----------
    H : ndarray, shape (n, n)
        Hessian (symmetric positive definite).
    A : ndarray, shape (m, n)
        The general rows (after the ``n`` simple bounds).
    f, bl, bu : ndarray, shapes (n,), (n + m,), (n + m,)
        Linear term and bounds (simple bounds first).
    settings : dict
        DAQP settings (:func:`daqp_settings`).
    soft : (rows, rho, w), optional
        Rows that are soft constraints and their penalty: a violation ``s`` of row ``i``
        costs ``w[i] s + s^2 / (2 rho[i])`` (DAQP's soft constraints; ``rho = 1/(2 l2)``,
        ``w = l1`` is the exact penalty ``l1 s + l2 s^2`` of the NMPC's slacks, without
        slack variables).

    Raises
    ------
    SolverError
        When DAQP's setup returns a negative exit flag; the message names it as DAQP does
        (``"DAQP setup failed: daqp: infeasible (-1)"``), followed by what idcontrol's own
        check of the QP finds (a Hessian that is not numerically positive definite, crossed
        bounds), if anything.  :meth:`set_matrices` raises the same on a failed update.

    Notes
    -----
    The arrays passed to :meth:`solve` are read by DAQP as they are; the caller owns them.
    """

    def __init__(self, H, A, f, bl, bu, settings: dict[str, Any], *, soft=None):
        import daqp
        self.model = daqp.Model()
        self.model.settings = settings
        self._A = np.ascontiguousarray(A, dtype=float)
        self._n = int(np.shape(H)[0])
        # the constant flags of each row (SOFT for the soft rows), OR'ed into every warm start
        self._base = np.zeros(np.shape(bu)[0], dtype=np.int32)
        if soft is not None:
            rows, rho, w = soft
            self._base[rows] = SOFT
        flag, _ = self.model.setup(np.ascontiguousarray(H, dtype=float), np.asarray(f, dtype=float),
                                   self._A, np.asarray(bu, dtype=float), np.asarray(bl, dtype=float),
                                   self._base.copy())
        if soft is not None:
            rho_all, w_all = np.zeros(self._base.size), np.zeros(self._base.size)
            rho_all[rows], w_all[rows] = rho, w
            self.model.soft_weights(rho_l=rho_all, rho_u=rho_all, w_l=w_all, w_u=w_all)
        if flag < 0:
            raise SolverError(self._failure("setup", flag, H, bl, bu), status=daqp_status(flag))

    def set_matrices(self, H, A) -> None:
        """New Hessian and general rows (a new model), same shapes."""
        H = np.ascontiguousarray(H, dtype=float)
        if np.shape(A)[0] == 0:
            flag = self.model.update(H=H)      # no general rows (daqp indexes into an empty A)
        else:
            flag = self.model.update(H=H, A=np.ascontiguousarray(A, dtype=float))
        if flag is not None and flag < 0:
            raise SolverError(self._failure("update", flag, H), status=daqp_status(flag))

    @staticmethod
    def _failure(stage: str, flag: int, H, bl=None, bu=None) -> str:
        """``"DAQP setup failed: daqp: infeasible (-1)"``, then what idcontrol's own checks find."""
        text = f"DAQP {stage} failed: {daqp_status(flag)}"
        own = _own_diagnosis(H, np.zeros(0) if bl is None else bl, np.zeros(0) if bu is None else bu)
        return f"{text} (idcontrol's check of the QP: {own})" if own else text

    def solve(self, f, bl, bu, sense=None):
        """Solve with linear term ``f`` and bounds ``bl``, ``bu``.

        ``sense`` (int32, one flag per row) is the active set to start from; None starts
        from the active set of the previous solve as DAQP's workspace holds it, with its
        factorisation (an explicit ``sense`` makes DAQP factorise that active set anew).

        Returns ``(v, lam, success, status, iterations, solver_time)``: the solution, its
        multipliers (positive where an upper bound is active, negative at a lower one),
        success (exit flag 1, or 2 where soft rows are relaxed), DAQP's status
        (:func:`daqp_status`: ``"daqp: optimal (1)"``), iterations and its own solve time, s.
        """
        if sense is None:
            self.model.update(f=f, bupper=bu, blower=bl)
        else:
            self.model.update(f=f, bupper=bu, blower=bl, sense=sense | self._base)
        v, _, flag, info = self.model.solve()
        # 2: optimal with soft constraints relaxed (the exact penalty at work), a solution too
        return v, info["lam"], flag == 1 or flag == 2, daqp_status(flag), info["iterations"], info["solve_time"]


def active_set(lam: np.ndarray) -> np.ndarray:
    """DAQP ``sense`` flags of the active set of multipliers ``lam``: 1 at an upper bound, 3 at a lower one."""
    out = np.zeros(lam.shape[0], dtype=np.int32)
    out[lam > 0] = _ACTIVE_UPPER
    out[lam < 0] = _ACTIVE_LOWER
    return out
