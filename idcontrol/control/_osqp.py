"""OSQP plumbing shared by the linear MPC formulations (sparse and condensed).

* :class:`OSQPOptions` -- the solver settings exposed as controller options.
* :class:`PatternedMatrix` -- a CSC matrix whose sparsity pattern is fixed at setup
  and whose values are later refreshed through ``OSQP.update(Ax=...)`` (OSQP needs the
  values in its own CSC order, and scipy drops explicit zeros: the pattern is built
  from entry ids, so an entry whose value happens to be 0 keeps its slot).
* :class:`FixedPattern` -- the same for dense blocks (the condensed MPC), from a
  structural mask: a new model changes values only.
* :func:`shift_blocks`, :func:`shift_index` -- re-exported from
  :mod:`idcontrol.control.base`, where the warm-start bookkeeping of every controller lives.
* :class:`OSQPLoop` -- the per-step calls (``update``, ``warm_start``, ``solve``) of a
  problem set up once; ``solve`` calls OSQP's compiled solver object directly and,
  when asked, refines a solve whose polishing failed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import OptionError, check_bool, check_fraction, check_int, check_positive
from .base import shift_blocks as shift_blocks  # re-exported: the shift helpers lived here before base.py
from .base import shift_index as shift_index

__all__ = ["OSQPOptions", "PatternedMatrix", "FixedPattern", "shift_blocks", "shift_index", "osqp_settings",
           "osqp_status", "run_osqp", "OSQPLoop"]


@dataclass(frozen=True)
class OSQPOptions:
    """OSQP settings of the linear MPC controllers.

    Three defaults differ from OSQP 1.x's own, each for the iterations of a warm-started
    solve in closed loop: with them no step of the tests' OSQP loops takes more than half of
    ``max_iter`` over 5 data seeds (``tests/test_mpc_accuracy.py``; ``python
    examples/osqp_iterations.py`` prints each loop's worst step under several OpenBLAS kernels,
    and with ``--option`` under OSQP's own choices, for comparison):

    * ``check_dualgap=False``: OSQP 1.x also waits for the duality gap to fall below the
      tolerances.  The soft bounds' exact penalty puts 1e3 in the linear cost, so the
      objective is a large number, and solves whose residuals had met the tolerances ran on
      for thousands of iterations with no better answer.
    * ``adaptive_rho_interval=50``, ``adaptive_rho_tolerance=1``: the step size is
      re-estimated every 50 iterations and the estimate is used whatever it is.  A warm start
      carries the step size adapted in an earlier phase of the manoeuvre; with OSQP's
      tolerance of 5 an estimate 2 to 4 times larger was ignored while the primal residual
      stalled just above its tolerance.

    Attributes
    ----------
    eps_abs, eps_rel : float
        Absolute and relative tolerances (OSQP's defaults).  On the cart task 1e-4
        changes the closed-loop cost by less than 1e-5 (relative) but needs up to ten
        times the iterations in the saturated phase of the manoeuvre.
    max_iter : int
        Iteration cap; reaching it is a failed solve (the fallback is used).
    adaptive_rho_interval : int
        Iterations between step-size updates.  Fixed (not OSQP's time-based 0) so that
        iteration counts, and so the closed loop, are repeatable run to run.
    adaptive_rho_tolerance : float
        The step-size estimate is used when it differs from the step size in use by more
        than this factor (>= 1; OSQP's default 5).
    check_dualgap : bool
        Also require the duality gap below the tolerances to stop (OSQP 1.x's default True).
    polishing : bool
        Polish the solution (an extra linear solve on the active set; off for speed).
    warm_start : bool
        Start each solve from the previous solution shifted one step.
    slack_l1, slack_l2 : float
        Exact penalty of the soft state bounds: ``slack_l1 * s + slack_l2 * s^2`` per
        unit of violation ``s`` (state units).  ``slack_l1`` must exceed the Lagrange
        multipliers of the hard-constrained problem for the bounds to be met whenever
        they can be.
    osqp_settings : dict
        Any further OSQP setting by its OSQP name (for example ``{"sigma": 1e-6}``).
    """

    eps_abs: float = 1e-3
    eps_rel: float = 1e-3
    max_iter: int = 4000
    adaptive_rho_interval: int = 50
    adaptive_rho_tolerance: float = 1.0
    check_dualgap: bool = False
    polishing: bool = False
    warm_start: bool = True
    slack_l1: float = 1e4
    slack_l2: float = 1e2
    osqp_settings: dict[str, Any] = field(default_factory=dict)

    def _validate(self, where: str) -> None:
        check_positive(where, "eps_abs", self.eps_abs, allow_zero=True)
        check_positive(where, "eps_rel", self.eps_rel, allow_zero=True)
        check_int(where, "max_iter", self.max_iter, 1)
        check_int(where, "adaptive_rho_interval", self.adaptive_rho_interval, 0)
        check_fraction(where, "adaptive_rho_tolerance", self.adaptive_rho_tolerance, 1.0, np.inf, low_open=False)
        check_bool(where, "check_dualgap", self.check_dualgap)
        check_bool(where, "polishing", self.polishing)
        check_bool(where, "warm_start", self.warm_start)
        check_positive(where, "slack_l1", self.slack_l1, allow_zero=True)
        check_positive(where, "slack_l2", self.slack_l2, allow_zero=True)
        if not isinstance(self.osqp_settings, dict):
            raise OptionError(f"{where}: osqp_settings: expected a dict, received {type(self.osqp_settings).__name__}")
        if self.osqp_settings:          # checked where they enter, even when another QP solver is chosen
            osqp_settings(self, where)


_OWN = {"verbose", "eps_abs", "eps_rel", "max_iter", "adaptive_rho_interval", "adaptive_rho_tolerance", "check_dualgap",
        "polishing", "warm_starting"}


def osqp_settings(opts: OSQPOptions, where: str) -> dict[str, Any]:
    """The keyword settings for ``OSQP.setup`` (unknown ``osqp_settings`` keys raise OptionError)."""
    import osqp
    probe = osqp.OSQP()
    valid = {k for k in probe.ext.OSQPSettings.__dict__ if not k.startswith("_")} | {"solver_type"}
    unknown = sorted(set(opts.osqp_settings) - valid)
    if unknown:
        raise OptionError(f"{where}: osqp_settings: unknown OSQP setting(s) {unknown}; valid: {sorted(valid)}")
    clash = sorted(set(opts.osqp_settings) & _OWN)
    if clash:
        raise OptionError(f"{where}: osqp_settings: {clash} are controller options; pass them directly")
    settings = dict(verbose=False, eps_abs=opts.eps_abs, eps_rel=opts.eps_rel, max_iter=opts.max_iter,
                    adaptive_rho_interval=opts.adaptive_rho_interval,
                    adaptive_rho_tolerance=opts.adaptive_rho_tolerance, check_dualgap=opts.check_dualgap,
                    polishing=opts.polishing, warm_starting=opts.warm_start,
                    # residuals every 10 iterations (default 25): small QPs often converge in < 25
                    check_termination=10)
    settings.update(opts.osqp_settings)
    return settings


class PatternedMatrix:
    """Build a sparse matrix entry block by entry block, keeping every entry's slot.

    ``add(r0, c0, M)`` places the dense block ``M`` (all of its entries, zeros
    included) and returns the slice of those entries in :attr:`values`; after
    changing ``values[slice]`` call :meth:`csc_data` for OSQP's ``update(Ax=...)``.
    """

    def __init__(self, shape):
        self.shape = tuple(shape)
        self._rows, self._cols, self._vals = [], [], []
        self._n = 0
        self._perm = None

    def add(self, r0: int, c0: int, M, *, upper: bool = False) -> slice:
        M = np.atleast_2d(np.asarray(M, dtype=float))
        r, c = np.indices(M.shape)
        keep = (r <= c) if upper else np.ones(M.shape, dtype=bool)
        self._rows.append((r0 + r)[keep])
        self._cols.append((c0 + c)[keep])
        self._vals.append(M[keep])
        start = self._n
        self._n += int(keep.sum())
        return slice(start, self._n)

    def add_diag(self, r0: int, c0: int, d) -> slice:
        d = np.atleast_1d(np.asarray(d, dtype=float))
        idx = np.arange(d.size)
        self._rows.append(r0 + idx)
        self._cols.append(c0 + idx)
        self._vals.append(d)
        start = self._n
        self._n += d.size
        return slice(start, self._n)

    def build(self):
        """The scipy CSC matrix (``csc_matrix``, as OSQP checks for it)."""
        import scipy.sparse as sp
        rows = np.concatenate(self._rows) if self._rows else np.zeros(0, int)
        cols = np.concatenate(self._cols) if self._cols else np.zeros(0, int)
        self.values = np.concatenate(self._vals) if self._vals else np.zeros(0)
        ids = np.arange(1, self._n + 1, dtype=float)
        M = sp.csc_matrix((ids, (rows, cols)), shape=self.shape)
        M.sort_indices()
        if M.nnz != self._n:
            raise RuntimeError("PatternedMatrix: two blocks overlap")  # a bug in the formulation
        self._perm = M.data.astype(np.int64) - 1
        M.data = self.values[self._perm]
        self._indices, self._indptr = M.indices.copy(), M.indptr.copy()
        return M

    def csc_data(self) -> np.ndarray:
        """Current :attr:`values` in CSC order."""
        return self.values[self._perm]

    def matrix(self, data=None):
        """The CSC matrix with the current :attr:`values` (or ``data`` in CSC order); after :meth:`build`."""
        import scipy.sparse as sp
        data = self.csc_data() if data is None else np.array(data, dtype=float)
        return sp.csc_matrix((data, self._indices.copy(), self._indptr.copy()), shape=self.shape)


class FixedPattern:
    """A CSC sparsity pattern fixed once from a boolean mask; values are read from dense matrices.

    The condensed MPC's matrices are dense blocks whose exact zeros depend on the model:
    the pattern is structural, so a new model changes values only (``OSQP.update(Px=, Ax=)``).
    """

    def __init__(self, mask):
        import scipy.sparse as sp
        mask = np.asarray(mask, dtype=bool)
        M = sp.csc_matrix(mask.astype(float))
        M.sort_indices()
        self.shape = mask.shape
        self._indices, self._indptr = M.indices.copy(), M.indptr.copy()
        self._rows = M.indices.copy()
        self._cols = np.repeat(np.arange(mask.shape[1]), np.diff(M.indptr))

    @property
    def nnz(self) -> int:
        return self._rows.size

    def covers(self, D) -> bool:
        """True when every nonzero of the dense ``D`` lies on the pattern."""
        D = np.asarray(D, dtype=float)
        mask = np.zeros(self.shape, dtype=bool)
        mask[self._rows, self._cols] = True
        return not np.any(D[~mask])

    def data(self, D) -> np.ndarray:
        """The entries of the dense ``D`` on the pattern, in CSC order."""
        return np.asarray(D, dtype=float)[self._rows, self._cols]

    def matrix(self, D=None, *, data=None):
        """CSC matrix on the pattern with the entries of ``D`` (or ``data`` in CSC order)."""
        import scipy.sparse as sp
        vals = self.data(D) if data is None else np.array(data, dtype=float)
        return sp.csc_matrix((vals, self._indices.copy(), self._indptr.copy()), shape=self.shape)


class OSQPLoop:
    """The per-step calls of an OSQP problem that was set up once.

    ``osqp.OSQP.solve`` (osqp 1.x) does Python work on every call on top of the
    compiled solver: it copies every field of the solver info into a new namespace
    and caches the results for OSQP's adjoint derivatives.  Measured on the MPC
    problems here that is 20-35 us a step, as much as a warm-started solve near steady
    state.  :meth:`solve` calls the compiled solver object (``solver._solver``)
    directly and reads only the fields it needs; if that object is missing or lacks
    a method (another osqp version), it uses the public ``solve`` instead, with the
    same results.  Updates and warm starts go through the public methods
    (``OSQP.update`` clips infinite bounds to +-``OSQP_INFTY``, which the compiled
    solver expects).  OSQP's adjoint derivatives (``adjoint_derivative_compute``)
    are not available on a solver solved through this class.

    Parameters
    ----------
    solver : osqp.OSQP
        A solver on which ``setup`` has been called.
    """

    _METHODS = ("solve", "info", "solution")

    def __init__(self, solver):
        import osqp
        self.solver = solver
        ext = getattr(solver, "_solver", None)
        self._ext = ext if ext is not None and all(hasattr(ext, a) for a in self._METHODS) else None
        self._solved = int(osqp.SolverStatus.OSQP_SOLVED)

    def update(self, **kwargs) -> None:
        """``OSQP.update`` (new bounds ``l``, ``u``, vector ``q``, matrix values ``Px``, ``Ax``)."""
        self.solver.update(**kwargs)

    def warm_start(self, x, y) -> None:
        """Primal and dual starting point of the next solve."""
        self.solver.warm_start(x=x, y=y)

    def solve(self):
        """Solve; returns ``(x, y, success, status, iterations, solver_time)``.

        As :func:`run_osqp`: ``success`` is strict (only OSQP's ``"solved"``), ``status``
        is OSQP's status named as OSQP names it (:func:`osqp_status`: ``"osqp: solved"``)
        and ``solver_time`` is OSQP's own update + solve + polish time of this step, s.
        ``x`` and ``y`` are new arrays (the solver's own buffers are not exposed).
        With ``refine`` set (see :meth:`set_refine`), a solve whose polishing failed is
        continued from its own iterate at the tighter tolerances, within its iteration
        budget, and polished again; ``iterations`` counts both.
        """
        out = self._solve_once()
        if self._refine is not None and out[2] and self._polish_failed():
            cap = int(self.solver.settings.max_iter)
            self.solver.update_settings(eps_abs=self._refine[0], eps_rel=self._refine[1],
                                        max_iter=cap if self._refine_iter is None else self._refine_iter)
            try:
                fine = self._solve_once()
            finally:
                self.solver.update_settings(eps_abs=self._eps[0], eps_rel=self._eps[1], max_iter=cap)
            # a refinement that does not converge within its budget leaves the first (solved) answer standing
            best = fine if fine[2] else out
            out = best[:4] + (out[4] + fine[4], out[5] + fine[5])
        return out

    def set_refine(self, eps, refine_eps, max_iter: int | None = None) -> None:
        """Refine a solve whose polishing failed: tolerances ``eps = (abs, rel)`` become ``refine_eps``.

        Polishing guesses the active set from the ADMM iterate; when the guess is
        wrong (OSQP ``status_polish`` < 0) the answer is only as accurate as the ADMM
        tolerances, which near an active state bound left the first input percents of
        the input range off.  The tighter solve starts from the iterate already found
        (warm start), so it costs only where polishing failed.

        Parameters
        ----------
        eps, refine_eps : (float, float)
            The solver's ``(eps_abs, eps_rel)`` and those of the refinement.
        max_iter : int, optional
            Iterations the refinement may take (default: the solver's ``max_iter``).  ADMM
            converges slowly to tight tolerances; a refinement that runs out leaves the
            first answer standing, so the budget bounds what a step can cost.
        """
        self._eps, self._refine = tuple(eps), tuple(refine_eps)
        self._refine_iter = None if max_iter is None else int(max_iter)

    _refine = None

    def _polish_failed(self) -> bool:
        info = self._ext.info if self._ext is not None else self._info
        return int(getattr(info, "status_polish", 1)) < 0

    def _solve_once(self):
        if self._ext is None:
            res, success, status, iters, t = run_osqp(self.solver)
            self._info = res.info
            return np.array(res.x, dtype=float), np.array(res.y, dtype=float), success, status, iters, t
        ext = self._ext
        ext.solve()
        info = ext.info
        sol = ext.solution
        t = float(info.update_time + info.solve_time + info.polish_time)
        return (np.asarray(sol.x, dtype=float), np.asarray(sol.y, dtype=float), info.status_val == self._solved,
                osqp_status(info.status), int(info.iter), t)


def osqp_status(status) -> str:
    """The status a step records for OSQP's status string: ``"osqp: primal infeasible"``."""
    return f"osqp: {status}"


def run_osqp(solver):
    """Solve and return ``(result, success, status, iterations, solver_time)``.

    ``success`` is strict: ``"solved inaccurate"`` and ``"maximum iterations reached"``
    are failures.  ``status`` is OSQP's own (:func:`osqp_status`).  ``solver_time`` is
    OSQP's own time for this step: the data update (a refactorisation when matrix values
    changed), the solve and the polish.
    """
    import osqp
    res = solver.solve(raise_error=False)
    info = res.info
    success = info.status_val == osqp.SolverStatus.OSQP_SOLVED
    t = float(info.update_time + info.solve_time + info.polish_time)
    return res, bool(success), osqp_status(info.status), int(info.iter), t
