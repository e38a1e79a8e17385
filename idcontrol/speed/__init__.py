"""``idcontrol speed``: controller speed against the peers, measured side by side on equal terms.

One run, one process, one machine.  Every controller solves the same sequence of
problems: the states of idcontrol's own closed loop on the true model (the task
preset's start), once noise-free and once with 1 % measurement noise (the noisy
measurements the controller saw), in order, so that warm starts see what they see in
closed loop.  Every pass -- an untimed warm-up, then ``repeats`` timed ones -- builds
every peer afresh: nothing a solver learned in one pass (warm start, OSQP's adapted
step size, do-mpc's last solution) reaches the next.  The step times are reported for
all the states and for three kinds of them: the transient (before the loop first
comes within 5 % of each state's scale of the target), near the target, and with an
input or state bound active in the reference plan.

* **linear MPC** (``cart``, ``pendulum``): idcontrol's ``"mpc"`` with its defaults (and
  with ``qp_solver="osqp"`` / its DAQP variant where the controller has that option)
  against the **bare condensed DAQP solve** -- the condensed QP, ``daqp.Model`` set up
  once, updated and solved each step, nothing else: the near-limit reference -- and the
  **naive rebuild** (the sparse QP assembled with scipy.sparse and OSQP set up and
  solved every step; its assembly and its OSQP time reported apart).  Answers: the
  exact solution of the very QP the controller solved (``ctrl.qp_data()``, DAQP).
* **nonlinear MPC** (``pendulum``, ``pendulum_hard``): idcontrol's ``"nmpc"`` (IPOPT;
  and its fast mode, a real-time iteration, where the controller has it) against the
  **same NLP written by hand** with ``casadi.nlpsol`` (idcontrol's IPOPT options, the
  same shifted warm start), **do-mpc** with idcontrol's IPOPT options and the shifted
  warm start, and do-mpc with its own defaults (the optional ``peers`` extra:
  ``pip install -e ".[peers]"``).  Answers: a tightly converged IPOPT solve (tol 1e-10).
* **fit time** of each identification method on 500 and 5000 samples;
* **the benchmark grid** on 2 workers (each worker count in a fresh process), and
  where its time goes (oracles, training data, fit, open-loop evaluation, controller
  build, closed loop, one-off imports, outside the cells) from the stored rows and
  one instrumented re-run of a cell per group.

At every compared state the first inputs must agree with the reference within
``1e-2`` of the input range (:data:`SAME_ANSWER_TOL`); a failed check is printed and
makes the exit status 1.  The goals of issue 15 are evaluated on ratios measured in
this run, never on absolute times.  Step times are wall-clock (``perf_counter``)
around the call; the thread's CPU time is recorded beside it.  python-control's MPC
is no longer compared (about 2000 times slower, with the same answers: no longer a
goal).

Output: ``speed.md`` (Markdown to paste into the docs as it is: the command, the
machine, the goals, the tables, the peers with their options) and ``speed.json``
(everything).

Where each part lives: :mod:`~idcontrol.speed.config` (what a run measures),
:mod:`~idcontrol.speed.records` (what it found), :mod:`~idcontrol.speed.passes` (the
states, their kinds, the timed passes), :mod:`~idcontrol.speed.sections` (linear MPC,
nonlinear MPC, fit times), :mod:`~idcontrol.speed.grid` (the benchmark grid and its
time), :mod:`~idcontrol.speed.goals`, :mod:`~idcontrol.speed.report` (the Markdown),
:mod:`~idcontrol.speed.run` (the run and the machine), :mod:`~idcontrol.speed.cli`
(``idcontrol speed``), and :mod:`~idcontrol.speed.peers`, one module per peer.
Nothing in the core package imports this subpackage: only ``idcontrol speed`` loads it.
"""

from __future__ import annotations

from .cli import main
from .config import SAME_ANSWER_TOL, SECTIONS, SMOKE, STATE_KINDS, SpeedConfig
from .records import (
                      FitTiming,
                      Goal,
                      GridTiming,
                      PeerRecord,
                      PhaseTime,
                      Ratio,
                      SameAnswer,
                      SpeedResult,
                      StateKinds,
                      Timing,
)
from .report import render_markdown
from .run import machine_description, run_speed

__all__ = ["SpeedConfig", "SpeedResult", "Timing", "SameAnswer", "FitTiming", "GridTiming", "Goal", "PeerRecord",
           "PhaseTime", "Ratio", "StateKinds", "run_speed", "main", "SECTIONS", "SAME_ANSWER_TOL", "SMOKE",
           "STATE_KINDS", "render_markdown", "machine_description"]
