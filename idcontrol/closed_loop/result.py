"""One closed-loop run: :class:`ClosedLoopResult`, its files (``save``, ``load``) and its cost ratio to an oracle."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..storage import atomic_write_text, json_default
from .metrics import ClosedLoopMetrics, cost_ratio

__all__ = ["ClosedLoopResult"]

#: arrays of a ClosedLoopResult that may be None (not written then; None when read back from a file without them)
_OPTIONAL_ARRAYS = ("x_min", "x_max", "u_min", "u_max", "references", "update_times", "updated", "x_hat",
                    "estimate_times", "u_references", "outputs")


@dataclass(frozen=True, eq=False)
class ClosedLoopResult:
    """One closed-loop run on the true plant.

    Attributes
    ----------
    x : ndarray, shape (n + 1, n_x)
        True states (row 0 initial).
    y : ndarray, shape (n + 1, n_obs)
        What the plant measured, measurement noise added (the state, or the outputs of a
        plant that measures outputs).
    u : ndarray, shape (n, n_u)
        Inputs applied (after the controller's own saturation).
    dt : float
    x_ref, u_ref : ndarray
        The task's references; for a task on outputs ``x_ref`` is its ``y_ref`` (and
        ``x_min``, ``x_max``, ``references`` are of the outputs too, the signals scored).
    cost : float
        See :class:`ClosedLoopMetrics`.
    terminated : bool
    constraint_violations : int
        Number of steps that violated a state bound.
    solve_times : ndarray, shape (n,)
        Wall time of each ``act`` call, s.
    step_info : tuple
        The controller's per-step info (``controller.last_info``), where it has one.
    metrics : ClosedLoopMetrics
    x_min, x_max, u_min, u_max : ndarray or None
        The task's bounds (for figures).
    labels : dict
        Controller, model, plant names and run options.
    references : ndarray, shape (n + 1, n_x), or None
        With a ``reference`` schedule: the reference in force at every step (the last
        row repeats the last step's); on a tracking task (``task.reference``, no
        schedule): ``task.reference.at(k dt)``, k = 0..n.  The cost and metrics are
        taken about it.  None for a run about the task's constant ``x_ref``.
    u_references : ndarray, shape (n, n_u), or None
        On a tracking task: the input reference of each step's stage cost, the true
        plant's steady-state input at ``references[k]`` (the task's ``u_ref`` for an env
        that is not an idcontrol plant).  None otherwise (the cost uses ``u_ref``).
    update_times : ndarray, shape (n,), or None
        With a ``model_update``: wall time of each step's model update (the learner's
        ``update`` plus the controller's ``update_model``), s, apart from
        ``solve_times``.  None without one.
    updated : ndarray of bool, shape (n,), or None
        With a ``model_update``: the steps after which the controller was given (and
        accepted) a new model.  None without one.
    x_hat : ndarray, shape (n, n_x), or None
        With an ``estimator``: ``x_hat[k]``, the estimate of ``x[k]`` the controller
        acted on at step k (from the measurements ``y[0] ... y[k]``).  None without one.
    estimate_times : ndarray, shape (n,), or None
        With an ``estimator``: wall time of each ``estimator.update``, s, apart from
        ``solve_times``.  None without one.
    outputs : ndarray, shape (n + 1, n_y), or None
        For a task on outputs: the true plant's outputs the run is scored on (noise-free),
        named ``output_names``.  None for a task on the state.
    output_names : tuple of str
    """

    x: np.ndarray
    y: np.ndarray
    u: np.ndarray
    dt: float
    x_ref: np.ndarray
    u_ref: np.ndarray
    cost: float
    terminated: bool
    constraint_violations: int
    solve_times: np.ndarray
    metrics: ClosedLoopMetrics
    step_info: tuple = ()
    x_min: np.ndarray | None = None
    x_max: np.ndarray | None = None
    u_min: np.ndarray | None = None
    u_max: np.ndarray | None = None
    state_names: tuple = ()
    input_names: tuple = ()
    labels: dict = field(default_factory=dict)
    references: np.ndarray | None = None
    update_times: np.ndarray | None = None
    updated: np.ndarray | None = None
    x_hat: np.ndarray | None = None
    estimate_times: np.ndarray | None = None
    u_references: np.ndarray | None = None
    outputs: np.ndarray | None = None
    output_names: tuple = ()

    @property
    def t(self) -> np.ndarray:
        return np.arange(self.x.shape[0]) * self.dt

    @property
    def n_steps(self) -> int:
        return self.u.shape[0]

    def with_oracle(self, oracle: "ClosedLoopResult") -> "ClosedLoopResult":
        """The same result with ``metrics.cost_ratio`` against ``oracle``."""
        ratio = cost_ratio(self, oracle)
        return dataclasses.replace(self, metrics=dataclasses.replace(self.metrics, cost_ratio=ratio))

    def summary(self) -> str:
        m = self.metrics
        ratio = "" if m.cost_ratio is None else f", cost ratio {m.cost_ratio:.4f}"
        settle = "never" if m.settling_time is None else f"{m.settling_time:.2f} s"
        return (f"{self.labels.get('controller', '?')} on {self.labels.get('model', '?')}: cost {m.cost:.4g}{ratio}, "
                f"settling {settle}, violations {m.n_violations}, terminated {m.terminated}, "
                f"solve p50/p95 {1e3 * m.solve_time_median:.2f}/{1e3 * m.solve_time_p95:.2f} ms")

    # --- files --------------------------------------------------------------------------------------
    def save(self, path) -> tuple[Path, Path]:
        """Write ``<path>.json`` (metrics, labels) and ``<path>.npz`` (trajectories)."""
        path = Path(path)
        stem = path.with_suffix("") if path.suffix in (".json", ".npz") else path
        arrays = {k: getattr(self, k) for k in ("x", "y", "u", "x_ref", "u_ref", "solve_times")}
        for k in _OPTIONAL_ARRAYS:
            if getattr(self, k) is not None:
                arrays[k] = getattr(self, k)
        npz = stem.with_suffix(".npz")
        tmp = npz.with_name(npz.name + ".tmp.npz")
        np.savez(tmp, **arrays)
        tmp.replace(npz)
        doc = {"dt": self.dt, "cost": self.cost, "terminated": self.terminated,
               "constraint_violations": self.constraint_violations, "metrics": self.metrics.to_dict(),
               "state_names": list(self.state_names), "input_names": list(self.input_names),
               "output_names": list(self.output_names), "labels": self.labels}
        js = stem.with_suffix(".json")
        atomic_write_text(js, json.dumps(doc, indent=2, default=json_default))
        return js, npz

    @classmethod
    def load(cls, path) -> "ClosedLoopResult":
        path = Path(path)
        stem = path.with_suffix("") if path.suffix in (".json", ".npz") else path
        doc = json.loads(stem.with_suffix(".json").read_text())
        m = doc["metrics"]
        m["rmse"] = tuple(m["rmse"])
        for key in ("estimation_rmse", "measurement_rmse"):
            if m.get(key) is not None:
                m[key] = tuple(m[key])
        with np.load(stem.with_suffix(".npz")) as f:
            arrays = {k: f[k] for k in f.files}
        return cls(dt=doc["dt"], cost=doc["cost"], terminated=doc["terminated"],
                   constraint_violations=doc["constraint_violations"], metrics=ClosedLoopMetrics(**m),
                   state_names=tuple(doc["state_names"]), input_names=tuple(doc["input_names"]),
                   output_names=tuple(doc.get("output_names", ())), labels=doc["labels"], **{k: arrays.get(k) for k in
                                            ("x", "y", "u", "x_ref", "u_ref", "solve_times", *_OPTIONAL_ARRAYS)})
