"""Closed-loop runs on the true plant: :func:`run_closed_loop` and :class:`ClosedLoopResult`.

The verdict on an identified model is given here: its controller runs on the true
plant, and every controller is scored the same way from the true states and the
inputs actually applied (``ClosedLoopResult.cost``), never from its own predictions.

There is one step loop in the package, :func:`run_closed_loop`.  What the other
runners need goes in through its keyword-only hooks: a ``model_update`` (an online
learner fed every measured transition, whose new model goes to
``controller.update_model``), a ``reference`` schedule (handed to
``controller.set_reference`` when it changes; the cost is taken about the reference in
force at each step) and an ``on_step`` callback (for per-step records).

A tracking task (``task.reference``) is scored about the reference at each step: the
stage cost is ``(x_k - r_k)' Q (x_k - r_k) + (u_k - u_r,k)' R (u_k - u_r,k)`` with
``r_k = task.reference.at(k dt)`` and ``u_r,k`` the **true plant's** steady-state input
at ``r_k`` (for an idcontrol plant; the task's ``u_ref`` for another env).  The input
reference comes from the plant, not from the controller's model, so that every model is
scored about the same references (a model with a wrong mass would otherwise be
charged about its own, wrong, feed-forward).
:func:`idcontrol.learning.run_online` is this loop with those hooks.

The package holds one concept per module: :mod:`.loop` (:func:`run_closed_loop`),
:mod:`.feedback` (what the controller acts on: the measurement, an estimate, a delay
window), :mod:`.oracle` (:func:`same_measurement_oracle`),
:mod:`.perturbations` (:class:`Disturbance`, :class:`ParameterChange`,
:class:`ReferenceSchedule`), :mod:`.metrics` (:class:`ClosedLoopMetrics` and how a run is
scored) and :mod:`.result` (:class:`ClosedLoopResult` and its files).
"""

from __future__ import annotations

from ..errors import IdcontrolError
from .loop import run_closed_loop
from .metrics import VIOLATION_TOL, ClosedLoopMetrics, compute_metrics, cost_ratio, estimation_metrics, stage_costs
from .oracle import same_measurement_oracle
from .perturbations import Disturbance, ParameterChange, ReferenceSchedule
from .result import ClosedLoopResult

__all__ = ["run_closed_loop", "same_measurement_oracle", "ClosedLoopResult", "ClosedLoopMetrics", "Disturbance",
           "ParameterChange", "ReferenceSchedule", "cost_ratio", "compute_metrics", "estimation_metrics", "stage_costs",
           "IdcontrolError", "VIOLATION_TOL"]
