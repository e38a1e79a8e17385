"""``idcontrol speed``: controller speed against the peers, measured side by side.

One run, one process, one machine.  On each task (cart and pendulum by default) with
the true model, the same weights, bounds and horizon:

* **linear MPC** -- idcontrol's ``"mpc"`` (OSQP, set up once, updated every step)
  against python-control's MPC (``control.optimal.OptimalControlProblem`` on the same
  discrete linear system, built once, ``compute_trajectory`` every step -- what
  ``create_mpc_iosystem`` calls), against the naive pattern that builds the same sparse
  QP with scipy.sparse and calls OSQP ``setup`` + ``solve`` every step, and against
  the exact solution of that QP (active-set DAQP through CasADi, the reference of the
  answers); and idcontrol's ``act`` wall time against OSQP's own time for the same
  step (the Python overhead);
* **nonlinear MPC** -- idcontrol's ``"nmpc"`` (IPOPT) against do-mpc's MPC on the same
  discrete model (``model.casadi_step()``) and horizon (do-mpc is the optional
  ``peers`` extra: ``pip install -e ".[peers]"``), and IPOPT against the
  ``solver="sqpmethod"`` option;
* **fit time** of each identification method on 500 and 5000 samples;
* **the benchmark grid** on 1 and 2 worker processes.

Every controller solves the same sequence of problems: the states of the oracle closed
loop (idcontrol's controller of that kind on the true model, from the task preset's
start), in order, so that warm starts see what they would see in closed loop.  The
controllers are interleaved state by state, so a load change on the machine hits all
of them alike.  python-control is slow (seconds a step): it solves a subset of the
states (``peer_states``, evenly spaced), each warm-started from idcontrol's plan at the
previous state shifted one step (what ``create_mpc_iosystem`` does with its own plan),
and its ratio is taken against idcontrol's times at the same states.

At every compared state the first inputs must agree within ``1e-2`` of the input range
(:data:`SAME_ANSWER_TOL`), so that speed is compared on the same answer; a failed check
is printed and makes the exit status 1.  The goals of the issue are evaluated on ratios
measured in this run, never on absolute times, and a goal that is not met says by how
much.  Step times are wall-clock (``perf_counter``) around the call; the thread's CPU
time is recorded beside it, which a busy machine does not inflate (its preemptions
show up as 4 ms steps in the wall-clock p95).

Output: the tables (Markdown) on stdout and in ``speed.md``, everything in
``speed.json`` (config, machine, load average, per-controller timings, checks, goals).

Where each part lives: :mod:`~idcontrol.speed.config` (what a run measures),
:mod:`~idcontrol.speed.records` (what it found), :mod:`~idcontrol.speed.passes` (the
timed passes over the oracle states), :mod:`~idcontrol.speed.sections` (linear MPC,
nonlinear MPC, fit times, benchmark grid), :mod:`~idcontrol.speed.goals`,
:mod:`~idcontrol.speed.report` (the Markdown), :mod:`~idcontrol.speed.run` (the run and
the machine), :mod:`~idcontrol.speed.cli` (``idcontrol speed``), and
:mod:`~idcontrol.speed.peers`, one module per peer solver.  Nothing in the core package
imports this subpackage: only ``idcontrol speed`` loads it.
"""

from __future__ import annotations

from .cli import main
from .config import SAME_ANSWER_TOL, SECTIONS, SMOKE, SpeedConfig
from .records import FitTiming, GridTiming, Goal, SameAnswer, SpeedResult, Timing
from .report import render_markdown
from .run import machine_description, run_speed

__all__ = ["SpeedConfig", "SpeedResult", "Timing", "SameAnswer", "FitTiming", "GridTiming", "Goal", "run_speed",
           "main", "SECTIONS", "SAME_ANSWER_TOL", "SMOKE", "render_markdown", "machine_description"]
