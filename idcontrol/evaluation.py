"""Open-loop scores of an identified model on validation data (the notes' Exercise 6).

How good is a fitted model?  Three views, from easy to hard:

* **one step**: predict ``x_{k+1}`` from the recorded ``(x_k, u_k)``;
* **k steps ahead**: from every recorded state, replay the recorded inputs for ``k``
  steps (what an MPC with horizon ``k`` relies on);
* **free run**: simulate the whole record from its first state with the recorded
  inputs (what a simulator is judged on).

Normalisation used throughout: the NRMSE of a state is its RMSE divided by the
standard deviation of that state over the whole validation data set, so 0 is perfect
and 1 is as bad as predicting the mean.  The fit is
``100 (1 - ||y - y_hat|| / ||y - mean(y)||)`` per state (100 % perfect, 0 % as good
as the mean, negative worse).

A free run replays recorded inputs open loop: on a plant that is unstable in open
loop, or on data recorded under feedback, the free-run error grows whatever the
model, and :func:`evaluate_model` says so in its ``warnings``; the k-step scores are
the ones to read there.  Predictions that blow up never raise: the affected scores are
NaN and a warning says what happened.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .data import Trajectory, as_trajectories, stack_transitions
from .errors import DataError, IncompatibleError, ModelError, ShapeError, as_array, check_options
from .models.uncertainty import check_level, normal_quantile, propagate
from .signals import SIGNALS, OpenLoopSignal

# --------------------------------------------------------------------------------------
# result
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ModelScores:
    """Open-loop scores of one model on one validation data set.

    Per-state fields are tuples in the order of ``state_names``; a score that could not
    be computed (the prediction blew up, no long enough record) is NaN and explained in
    ``warnings``.

    Attributes
    ----------
    model : str
        The model's name.
    state_names : tuple of str
    dt : float
        Sampling period, s.
    n_trajectories : int
        Validation records.
    n_transitions : int
        One-step transitions scored (clipped ones left out unless ``keep_clipped``).
    one_step_mse : float
        Mean over states of ``one_step_mse_per_state`` (mixed units; compare models
        on the same data only).
    one_step_mse_per_state : tuple of float
        Mean squared one-step error, state units squared.
    one_step_nrmse_per_state : tuple of float
        One-step RMSE / std of the state over the validation data.
    r2_per_state : tuple of float
        Coefficient of determination of the one-step *increment* ``x_{k+1} - x_k``
        (R^2 of ``x_{k+1}`` itself is ~1 for the useless model ``x_{k+1} = x_k`` at
        fast sampling, so the increment is what separates models).
    free_run_mse : float
        Mean over states of ``free_run_mse_per_state``.
    free_run_mse_per_state, free_run_nrmse_per_state : tuple of float
        Free-run simulation errors over all records (row 0, the given initial state,
        excluded).
    fit_percent_per_state : tuple of float
        Free-run fit ``100 (1 - ||y - y_hat|| / ||y - mean y||)``, %.
    horizons : tuple of int
        The k of the k-step scores.
    k_step_nrmse : tuple of tuple of float
        ``k_step_nrmse[i][j]``: NRMSE of state j, ``horizons[i]`` steps ahead from every
        validation state (windows containing a clipped transition left out unless
        ``keep_clipped``).
    prediction_horizon : int
        Number of free-run steps before the normalised error
        ``max_j |x_hat_j - x_j| / std_j`` first exceeds ``tolerance`` (the steps
        1..h are within it; the smallest over the records; a record's length when it
        never exceeds).
    prediction_horizon_s : float
        The same in seconds.
    tolerance : float
        The normalised error that ends the prediction horizon.
    spectral_radius : float
        Of the model's linearisation at the validation data's mean (NaN if unavailable).
    warnings : tuple of str
        Why some scores are NaN or should not be trusted.
    """

    model: str
    state_names: tuple[str, ...]
    dt: float
    n_trajectories: int
    n_transitions: int
    one_step_mse: float
    one_step_mse_per_state: tuple[float, ...]
    one_step_nrmse_per_state: tuple[float, ...]
    r2_per_state: tuple[float, ...]
    free_run_mse: float
    free_run_mse_per_state: tuple[float, ...]
    free_run_nrmse_per_state: tuple[float, ...]
    fit_percent_per_state: tuple[float, ...]
    horizons: tuple[int, ...]
    k_step_nrmse: tuple[tuple[float, ...], ...]
    prediction_horizon: int
    prediction_horizon_s: float
    tolerance: float
    spectral_radius: float
    warnings: tuple[str, ...]

    def k_step(self, k: int) -> np.ndarray:
        """NRMSE per state ``k`` steps ahead, shape (n_x,)."""
        if k not in self.horizons:
            raise DataError(f"k_step: expected one of the evaluated horizons {list(self.horizons)}, received {k!r}")
        return np.array(self.k_step_nrmse[self.horizons.index(k)])

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict (per-state values keyed by state name; NaN/inf as None)."""
        names = self.state_names

        def per_state(values):
            return {n: _json_float(v) for n, v in zip(names, values)}

        return {
            "model": self.model, "state_names": list(names), "dt": self.dt,
            "n_trajectories": self.n_trajectories, "n_transitions": self.n_transitions,
            "one_step_mse": _json_float(self.one_step_mse),
            "one_step_mse_per_state": per_state(self.one_step_mse_per_state),
            "one_step_nrmse_per_state": per_state(self.one_step_nrmse_per_state),
            "r2_per_state": per_state(self.r2_per_state),
            "free_run_mse": _json_float(self.free_run_mse),
            "free_run_mse_per_state": per_state(self.free_run_mse_per_state),
            "free_run_nrmse_per_state": per_state(self.free_run_nrmse_per_state),
            "fit_percent_per_state": per_state(self.fit_percent_per_state),
            "horizons": list(self.horizons),
            "k_step_nrmse": {str(k): per_state(v) for k, v in zip(self.horizons, self.k_step_nrmse)},
            "prediction_horizon": self.prediction_horizon,
            "prediction_horizon_s": _json_float(self.prediction_horizon_s),
            "tolerance": self.tolerance,
            "spectral_radius": _json_float(self.spectral_radius),
            "warnings": list(self.warnings),
        }

    def summary(self) -> str:
        """A plain-text table: one column per state, one row per score, then warnings."""
        names = self.state_names
        w = max(10, *(len(n) + 1 for n in names))
        head = f"{'':<24}" + "".join(f"{n:>{w}}" for n in names)

        def cell(v, fmt):
            text = fmt.format(v) if abs(v) < 1e5 or not math.isfinite(v) else f"{v:.3g}"
            return " " + f"{text:>{w - 1}}"

        def row(label, values, fmt="{:.4g}"):
            return f"{label:<24}" + "".join(cell(v, fmt) for v in values)

        lines = [f"open-loop scores of {self.model!r} on {self.n_trajectories} record(s), "
                 f"{self.n_transitions} transitions, dt = {self.dt:g} s", head,
                 row("one-step MSE", self.one_step_mse_per_state),
                 row("one-step NRMSE", self.one_step_nrmse_per_state),
                 row("one-step R2 (increment)", self.r2_per_state),
                 row("free-run NRMSE", self.free_run_nrmse_per_state),
                 row("free-run fit %", self.fit_percent_per_state, "{:.1f}")]
        for k, v in zip(self.horizons, self.k_step_nrmse):
            lines.append(row(f"{k}-step NRMSE", v))
        lines.append(f"prediction horizon: {self.prediction_horizon} steps ({self.prediction_horizon_s:.3g} s) "
                     f"at tolerance {self.tolerance:g}; spectral radius {self.spectral_radius:.6g}")
        lines += [f"warning: {m}" for m in self.warnings]
        return "\n".join(lines)

    def __str__(self) -> str:
        return self.summary()


def _json_float(v):
    v = float(v)
    return v if math.isfinite(v) else None


# --------------------------------------------------------------------------------------
# evaluation
# --------------------------------------------------------------------------------------

_OPTIONS = ("keep_clipped", "stability_tol")


def evaluate_model(model, validation_data, *, horizons=(1, 5, 10, 25, 50), tolerance: float = 0.1,
                   **options) -> ModelScores:
    """Score a model open loop on validation data.

    Parameters
    ----------
    model : Model
        Any idcontrol model (``predict``, ``simulate``, ``linearize``).
    validation_data : Trajectory or list of Trajectory
        Records the model was not fitted on.
    horizons : sequence of int
        k of the k-step-ahead scores (each >= 1).
    tolerance : float
        Normalised free-run error (error / state std) that ends the prediction horizon.
    keep_clipped : bool, optional
        Score transitions where the plant hit a limit too (default False, as in
        identification).
    stability_tol : float, optional
        A spectral radius above ``1 + stability_tol`` counts as unstable (default 1e-3:
        a double integrator's eigenvalues at 1 move by ~sqrt(estimation error)).

    Returns
    -------
    ModelScores
    """
    check_options("evaluate_model", options, _OPTIONS)
    keep_clipped = bool(options.get("keep_clipped", False))
    stability_tol = float(options.get("stability_tol", 1e-3))
    trajs = as_trajectories(validation_data)
    horizons = _check_horizons(horizons)
    if isinstance(tolerance, bool) or not isinstance(tolerance, (int, float)) or not (tolerance > 0) \
            or not math.isfinite(tolerance):
        raise DataError(f"tolerance: expected a number > 0 (normalised error), received {tolerance!r}")
    n_x, n_u = trajs[0].n_x, trajs[0].n_u
    if (model.n_x, model.n_u) != (n_x, n_u):
        raise ShapeError(f"evaluate_model: the model has n_x={model.n_x}, n_u={model.n_u}; the validation data "
                         f"has n_x={n_x}, n_u={n_u}")
    if not np.isclose(model.dt, trajs[0].dt, rtol=1e-9, atol=0):
        raise IncompatibleError(f"evaluate_model: the model's dt = {model.dt} s differs from the data's "
                                f"dt = {trajs[0].dt} s; a discrete-time model predicts one sample of its own dt")
    warns: list[str] = []
    name = getattr(model, "name", type(model).__name__)

    x_all = np.vstack([tr.x for tr in trajs])
    std = x_all.std(axis=0)
    const = std == 0
    if np.any(const):
        warns.append("state(s) " + ", ".join(repr(trajs[0].state_names[i]) for i in np.flatnonzero(const))
                     + " are constant in the validation data: their NRMSE and fit are undefined (NaN)")
    safe_std = np.where(const, np.nan, std)

    with np.errstate(all="ignore"):
        one = _one_step(model, trajs, keep_clipped, safe_std, warns)
        free = _free_run(model, trajs, safe_std, tolerance, warns)
        k_step = _k_step(model, trajs, horizons, keep_clipped, safe_std, warns)
    rho = _spectral_radius(model, x_all, np.vstack([tr.u for tr in trajs]))
    warns += _regime_warnings(trajs, rho, stability_tol)
    n_clipped = int(sum(tr.clipped.sum() for tr in trajs))
    if n_clipped:
        warns.append(f"the validation data hits plant limits in {n_clipped} transition(s) (walls, speed or force "
                     "limits): a smooth model cannot follow them in free run"
                     + ("" if keep_clipped else "; they are left out of the one-step and k-step scores"))

    return ModelScores(
        model=name, state_names=tuple(trajs[0].state_names), dt=float(trajs[0].dt), n_trajectories=len(trajs),
        n_transitions=one["n"], one_step_mse=_mean(one["mse"]), one_step_mse_per_state=_tup(one["mse"]),
        one_step_nrmse_per_state=_tup(one["nrmse"]), r2_per_state=_tup(one["r2"]),
        free_run_mse=_mean(free["mse"]), free_run_mse_per_state=_tup(free["mse"]),
        free_run_nrmse_per_state=_tup(free["nrmse"]), fit_percent_per_state=_tup(free["fit"]),
        horizons=horizons, k_step_nrmse=tuple(_tup(v) for v in k_step),
        prediction_horizon=int(free["horizon"]), prediction_horizon_s=float(free["horizon"] * trajs[0].dt),
        tolerance=float(tolerance), spectral_radius=float(rho) if rho is not None else float("nan"),
        warnings=tuple(dict.fromkeys(warns)))


def _check_horizons(horizons) -> tuple[int, ...]:
    try:
        hs = tuple(horizons)
    except TypeError:
        raise DataError(f"horizons: expected a sequence of ints >= 1, received {horizons!r}") from None
    for k in hs:
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
            raise DataError(f"horizons: expected ints >= 1, received {k!r} in {list(hs)}")
    return tuple(sorted(set(int(k) for k in hs)))


def _tup(v) -> tuple[float, ...]:
    return tuple(float(a) if np.isfinite(a) else float("nan") for a in np.asarray(v, dtype=float))


def _mean(v) -> float:
    v = np.asarray(v, dtype=float)
    return float(v.mean()) if np.all(np.isfinite(v)) else float("nan")


def _safe_predict(model, x, u, warns, what):
    """``model.predict`` that returns NaN instead of raising (a score must not crash a benchmark)."""
    try:
        out = np.asarray(model.predict(x, u), dtype=float)
    except Exception as exc:  # noqa: BLE001 - any failure of a model's prediction becomes a NaN score
        warns.append(f"{what}: model.predict raised {type(exc).__name__}: {exc}")
        return np.full(np.shape(x), np.nan)
    if out.shape != np.shape(x):
        warns.append(f"{what}: model.predict returned shape {out.shape}, expected {np.shape(x)}")
        return np.full(np.shape(x), np.nan)
    return out


def _one_step(model, trajs, keep_clipped, std, warns):
    X, U, Y = stack_transitions(trajs, keep_clipped=keep_clipped)
    n_x = trajs[0].n_x
    if X.shape[0] == 0:
        warns.append("no transition left for the one-step scores (all clipped)")
        nan = np.full(n_x, np.nan)
        return {"n": 0, "mse": nan, "nrmse": nan, "r2": nan}
    Yh = _safe_predict(model, X, U, warns, "one-step prediction")
    err = Yh - Y
    mse = (err**2).mean(axis=0)
    finite = np.all(np.isfinite(Yh), axis=1)
    if not np.all(finite):
        warns.append(f"one-step prediction is non-finite at {int((~finite).sum())} of {X.shape[0]} transitions")
    d = Y - X
    ss_tot = ((d - d.mean(axis=0)) ** 2).sum(axis=0)
    # A (nearly) constant increment -- e.g. a velocity under a step input -- has no variance
    # to explain: R^2 is undefined there, not huge or hugely negative from rounding.
    degenerate = ss_tot <= 1e-12 * np.maximum((d**2).sum(axis=0), 1e-300)
    if np.any(degenerate):
        names = ", ".join(str(model.state_names[i]) for i in np.flatnonzero(degenerate))
        warns.append(f"R2 undefined for {names}: its one-step increment is constant in the validation data")
    with np.errstate(all="ignore"):
        r2 = np.where(degenerate, np.nan, 1.0 - (err**2).sum(axis=0) / np.where(degenerate, 1.0, ss_tot))
    return {"n": int(X.shape[0]), "mse": mse, "nrmse": np.sqrt(mse) / std, "r2": r2}


def _safe_simulate(model, x0, u, warns):
    try:
        out = np.asarray(model.simulate(x0, u), dtype=float)
    except Exception as exc:  # noqa: BLE001 - see _safe_predict
        warns.append(f"free run: model.simulate raised {type(exc).__name__}: {exc}")
        return np.full((u.shape[0] + 1, x0.shape[0]), np.nan)
    if out.shape != (u.shape[0] + 1, x0.shape[0]):
        warns.append(f"free run: model.simulate returned shape {out.shape}, expected {(u.shape[0] + 1, x0.shape[0])}")
        return np.full((u.shape[0] + 1, x0.shape[0]), np.nan)
    return out


def _free_run(model, trajs, std, tolerance, warns):
    errs, ys, horizons = [], [], []
    for i, tr in enumerate(trajs):
        sim = _safe_simulate(model, tr.x[0], tr.u, warns)
        bad = ~np.all(np.isfinite(sim), axis=1)
        if bad.any():
            k = int(np.argmax(bad))
            where = f" (record {i})" if len(trajs) > 1 else ""
            warns.append(f"free-run simulation diverged (non-finite after {k} steps){where}")
        e = sim[1:] - tr.x[1:]
        errs.append(e)
        ys.append(tr.x[1:])
        cols = np.isfinite(std)  # constant states have no normalised error
        out = np.any(~(np.abs(e[:, cols]) / std[cols] <= tolerance), axis=1)  # NaN (diverged) is outside
        horizons.append(int(np.argmax(out)) if out.any() else tr.n_steps)
    e = np.vstack(errs)
    y = np.vstack(ys)
    mse = (e**2).mean(axis=0)
    den = np.linalg.norm(y - y.mean(axis=0), axis=0)
    with np.errstate(all="ignore"):
        fit = np.where(den > 0, 100.0 * (1.0 - np.linalg.norm(e, axis=0) / den), np.nan)
    return {"mse": mse, "nrmse": np.sqrt(mse) / std, "fit": fit, "horizon": min(horizons)}


def _k_step(model, trajs, horizons, keep_clipped, std, warns):
    n_x = trajs[0].n_x
    if not horizons:
        return []
    kmax = max(horizons)
    sq = {k: [] for k in horizons}
    for tr in trajs:
        n = tr.n_steps
        # windows [j, j+k) containing a clipped transition are left out (as one-step)
        clipped_before = np.concatenate([[0], np.cumsum(tr.clipped)])
        xh = tr.x[:n].copy()   # one prediction per start state j = 0..n-1
        for s in range(1, min(kmax, n) + 1):
            m = n - s + 1      # starts j = 0..n-s can go s steps
            xh = _safe_predict(model, xh[:m], tr.u[s - 1:s - 1 + m], warns, "k-step prediction")
            if s in sq:
                err = xh - tr.x[s:s + m]
                if not keep_clipped:
                    j = np.arange(m)
                    err = err[(clipped_before[j + s] - clipped_before[j]) == 0]
                sq[s].append(err)
    out = []
    for k in horizons:
        if not sq[k] or sum(len(e) for e in sq[k]) == 0:
            warns.append(f"{k}-step scores are NaN: no validation record (without clipped transitions) "
                         f"has {k} steps")
            out.append(np.full(n_x, np.nan))
            continue
        e = np.vstack(sq[k])
        nrmse = np.sqrt((e**2).mean(axis=0)) / std
        if not np.all(np.isfinite(e)):
            warns.append(f"{k}-step prediction blew up (non-finite) from some validation states; "
                         f"its NRMSE is NaN")
        out.append(nrmse)
    return out


def _spectral_radius(model, x_all, u_all):
    try:
        A, _ = model.linearize(x_all.mean(axis=0), u_all.mean(axis=0))
        return float(np.max(np.abs(np.linalg.eigvals(A))))
    except Exception:  # noqa: BLE001 - a model without a usable linearisation just has no radius
        return None


_CLOSED_LOOP_PREFIXES = ("ClosedLoopExcitation",)


def recorded_in_closed_loop(traj) -> bool | None:
    """Whether a Trajectory was recorded under feedback, from its metadata (None: unknown)."""
    meta = traj.metadata
    if "closed_loop" in meta:
        return bool(meta["closed_loop"])
    signal = meta.get("signal")
    if not isinstance(signal, str):
        return None
    head = signal.split("(")[0].strip()
    if head.startswith(_CLOSED_LOOP_PREFIXES):
        return True
    open_loop = {cls.__name__ for cls in SIGNALS.values() if issubclass(cls, OpenLoopSignal)}
    if head in open_loop:
        return False
    if head in ("function", "method", "partial", "builtin_function_or_method"):
        return None  # a plain callable f(x, k): cannot tell
    return True  # an object with .act(x): a controller


def _regime_warnings(trajs, rho, tol) -> list[str]:
    closed = [recorded_in_closed_loop(tr) for tr in trajs]
    terminated = any(bool(tr.metadata.get("terminated", False)) for tr in trajs)
    unstable = rho is not None and rho > 1 + tol
    out = []
    if any(c is True for c in closed):
        sig = next(tr.metadata.get("signal") for tr, c in zip(trajs, closed) if c)
        sig = sig if len(str(sig)) <= 40 else str(sig)[:37] + "..."
        out.append("a long free run is not meaningful here: the data was recorded in closed loop (metadata "
                   f"signal {sig}) and the free run replays its inputs open loop; use the k-step scores")
        if unstable:
            out.append(f"the model's linearisation at the data mean is unstable (spectral radius {rho:.6g})")
    elif unstable and not terminated:
        out.append(f"model is unstable (spectral radius of its linearisation at the data mean {rho:.6g} > 1) "
                   "where the data was stable")
    elif unstable:
        out.append(f"a long free run is not meaningful here: the model's linearisation is unstable (spectral "
                   f"radius {rho:.6g}) and the recording ended early (terminated); use the k-step scores")
    return out


# --------------------------------------------------------------------------------------
# figure
# --------------------------------------------------------------------------------------
# calibration of the predicted uncertainty
# --------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Calibration:
    """How often held-out trajectories fall inside a model's predicted band (:func:`calibration`).

    For each held-out trajectory ``j`` the model propagates its one-step error covariance
    from the trajectory's first state ``x_0`` along its recorded inputs ``u_0 .. u_{H-1}``
    (:func:`~idcontrol.models.uncertainty.propagate`, mean ``m_k``, standard deviations
    ``s_k``); the trajectory is *inside* at step ``k`` in state ``i`` when
    ``|x_{j,k,i} - m_{j,k,i}| <= q s_{j,k,i}``, with ``q`` the two-sided normal quantile of
    ``level`` (1.960 at 0.95).

    Attributes
    ----------
    model : str
    method : str
        The propagation method used.
    level : float
        The nominal coverage of the band (0.95: a 95 % band).
    horizon : int
        H, steps predicted.
    state_names : tuple of str
    n_trajectories : int
        Held-out trajectories scored.
    n_failed : int
        Of them, those whose prediction blew up; they count as outside at every step.
    coverage : ndarray, shape (H, n_x)
        ``coverage[k - 1, i]``: the share of trajectories inside at step ``k`` (1 .. H) in state ``i``.
    half_width : ndarray, shape (H, n_x)
        The band's mean half width ``q s_{k,i}`` over the trajectories whose prediction did not
        blow up, in the states' units (inf when none).
    inflated : bool
        Whether the band was inflated (by ``inflation=`` or the model's calibrated factors).
    """

    model: str
    method: str
    level: float
    horizon: int
    state_names: tuple
    n_trajectories: int
    n_failed: int
    coverage: np.ndarray
    half_width: np.ndarray
    inflated: bool = False

    @property
    def per_step(self) -> np.ndarray:
        """Coverage at each step, averaged over the states, shape (H,)."""
        return self.coverage.mean(axis=1)

    @property
    def mean(self) -> float:
        """Coverage averaged over steps and states."""
        return float(self.coverage.mean())

    @property
    def minimum(self) -> float:
        """The smallest per-step coverage (:attr:`per_step`) over the horizon."""
        return float(self.per_step.min())

    def summary(self) -> str:
        return (f"{self.model} ({self.method}): {100 * self.mean:.1f} % inside the {100 * self.level:g} % band on "
                f"average, {100 * self.minimum:.1f} % at the worst step, {self.n_trajectories} trajectories, "
                f"horizon {self.horizon}")


def calibration(model, trajectories, horizon: int = 30, level: float = 0.95, *, method: str = "auto",
                inflation=None) -> Calibration:
    """The share of held-out trajectories inside a model's predicted ``level`` band over a horizon.

    Parameters
    ----------
    model : Model
        With a ``residual_covariance`` (every model from :func:`~idcontrol.models.identify`).
    trajectories : Trajectory or list of Trajectory
        Held-out records of the true plant (not seen in training), each of at least
        ``horizon`` transitions; the first ``horizon`` steps of each are scored, predicted
        from its first state with its recorded inputs.
    horizon : int
        Steps predicted (>= 1).
    level : float
        Nominal coverage of the band, in (0, 1).
    method : str
        The propagation method (:func:`~idcontrol.models.uncertainty.propagate`; "auto"
        chooses per model).
    inflation : float or array-like, optional
        Factors on the propagated covariance (:func:`~idcontrol.models.uncertainty.propagate`);
        default the model's calibrated ``covariance_inflation`` where it has one.

    Returns
    -------
    Calibration
        ``coverage`` pointwise per step and state; ``mean`` averages it over both and
        ``minimum`` is the worst step (averaged over the states).
    """
    where = "calibration"
    level = check_level(where, level)
    if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 1:
        raise DataError(f"{where}: horizon: expected an int >= 1, received {horizon!r}")
    trajs = as_trajectories(trajectories)
    short = [j for j, tr in enumerate(trajs) if tr.n_steps < horizon]
    if short:
        raise DataError(f"{where}: expected trajectories of at least horizon={horizon} transitions, received "
                        f"{trajs[short[0]].n_steps} in trajectory {short[0]}")
    if (trajs[0].n_x, trajs[0].n_u) != (model.n_x, model.n_u):
        raise ShapeError(f"{where}: the model has n_x={model.n_x}, n_u={model.n_u}; the trajectories have "
                         f"n_x={trajs[0].n_x}, n_u={trajs[0].n_u}")
    q = normal_quantile(level, two_sided=True)
    inside = np.zeros((len(trajs), horizon, model.n_x), dtype=bool)
    width = np.zeros((len(trajs), horizon, model.n_x))
    used, failed = None, 0
    for j, tr in enumerate(trajs):
        try:
            p = propagate(model, tr.x[0], tr.u[:horizon], method=method, inflation=inflation)
        except ModelError:
            failed += 1
            width[j] = np.nan
            continue
        used = p.method
        truth = tr.x[1:horizon + 1]
        half = q * p.std[1:]
        # a zero-width band (a model with no one-step error) still holds its own rounding
        tol = 1e-9 * (1.0 + np.abs(truth))
        inside[j] = np.abs(truth - p.mean[1:]) <= half + tol
        width[j] = half
    ok = ~np.isnan(width[:, 0, 0])
    half_width = width[ok].mean(axis=0) if np.any(ok) else np.full((horizon, model.n_x), np.inf)
    return Calibration(model=model.name, method=used or method, level=level, horizon=int(horizon),
                       state_names=tuple(trajs[0].state_names), n_trajectories=len(trajs), n_failed=failed,
                       coverage=inside.mean(axis=0), half_width=half_width,
                       inflated=inflation is not None or getattr(model, "covariance_inflation", None) is not None)


# --------------------------------------------------------------------------------------

_UNITS = {"position": "m", "x": "m", "velocity": "m/s", "x_dot": "m/s", "theta": "rad", "theta_dot": "rad/s",
          "angle": "rad", "force": "N"}


def state_unit(name: str) -> str:
    """Unit of a state from its name (``""`` if unknown): position m, velocity m/s, theta rad, ..."""
    if name in _UNITS:
        return _UNITS[name]
    if name.endswith("_dot") and name[:-4] in _UNITS:
        return _UNITS[name[:-4]] + "/s"
    return ""


def plot_simulation(models, traj, ax=None):
    """Free-run simulation of several models against a validation record.

    One subplot per state; the record in black, each model from the record's first
    state with its inputs.  The vertical range follows the data, so a model that
    diverges leaves the plot instead of flattening it (its legend says when).

    Parameters
    ----------
    models : dict name -> Model
    traj : Trajectory
    ax : array of n_x matplotlib Axes, optional

    Returns
    -------
    ndarray of matplotlib Axes, shape (n_x,)
    """
    import matplotlib.pyplot as plt
    if not isinstance(traj, Trajectory):
        raise DataError(f"plot_simulation: traj: expected a Trajectory, received {type(traj).__name__}")
    if not isinstance(models, dict) or not models:
        raise DataError("plot_simulation: models: expected a non-empty dict name -> Model, received "
                        f"{type(models).__name__}")
    n_x = traj.n_x
    if ax is None:
        _, ax = plt.subplots(n_x, 1, sharex=True, figsize=(8, 2.2 * n_x), squeeze=False)
    axes = np.asarray(ax, dtype=object).reshape(-1)
    if axes.size != n_x:
        raise ShapeError(f"plot_simulation: ax: expected {n_x} axes (one per state), received {axes.size}")
    t = traj.t
    sims = {}
    for label, model in models.items():
        if (model.n_x, model.n_u) != (n_x, traj.n_u):
            raise ShapeError(f"plot_simulation: model {label!r} has n_x={model.n_x}, n_u={model.n_u}; "
                             f"the record has n_x={n_x}, n_u={traj.n_u}")
        with np.errstate(all="ignore"):
            sims[label] = _safe_simulate(model, traj.x[0], traj.u, [])
    for i, name in enumerate(traj.state_names):
        a = axes[i]
        a.plot(t, traj.x[:, i], color="black", lw=2, label="validation data")
        for label, sim in sims.items():
            bad = ~np.all(np.isfinite(sim), axis=1)
            tag = f" (diverged at step {int(np.argmax(bad))})" if bad.any() else ""
            a.plot(t, sim[:, i], lw=1.2, ls="--", label=label + tag)
        lo, hi = traj.x[:, i].min(), traj.x[:, i].max()
        pad = 0.25 * (hi - lo) if hi > lo else 1.0
        a.set_ylim(lo - pad, hi + pad)
        unit = state_unit(name)
        a.set_ylabel(f"{name} ({unit})" if unit else name)
        a.grid(alpha=0.3)
    axes[0].legend(loc="best", fontsize="small")
    axes[0].set_title("free-run simulation with the recorded inputs")
    axes[-1].set_xlabel("time (s)")
    return axes


def prediction_error_percent(model, env, *, x_low, x_high, n_trials: int = 50, horizon: float = 1.0,
                             seed: int | None = 0, lifted: bool = True, u_low=None, u_high=None) -> float:
    """The prediction metric of the Koopman literature: ``100 ||y_hat - y|| / ||y||`` over ``horizon`` s.

    From ``n_trials`` random starts (uniform in ``[x_low, x_high]``, the true plant's state)
    under random inputs (uniform in ``[u_low, u_high]``, default the plant's input bounds, a
    new value every step), the true plant is run for ``d + n`` steps (``n = horizon / dt``,
    ``d`` the model's delays, 0 for a model of the plant's state).  The model starts from
    what it would have then -- the delay window of the first ``d + 1`` outputs and ``d``
    inputs, or the true state for a model of the plant's state -- and is simulated over the
    next ``n`` inputs: with ``lifted`` (default) a model linear in a lifted space runs its
    linear recursion from ``lift(z0)`` (``simulate_lifted``: what a Koopman MPC predicts, the
    metric of Korda and Mezic 2018), otherwise its re-lifted one-step map.  ``y`` stacks the
    true outputs and ``y_hat`` the model's over all trials and steps (the norms are Frobenius
    norms of the stacks).

    Parameters
    ----------
    model : Model
        A model of the plant's outputs: on delay coordinates (``model.delays``) or on the
        plant's state.
    env : gymnasium.Env
        An idcontrol plant (reset to a given state); if it measures outputs, those are ``y``.
    x_low, x_high : array-like, shape (n_x,)
        The box of the random starts, the plant's state units.
    n_trials : int
    horizon : float
        Prediction length, s.
    seed : int or None
        Seeds the starts and the inputs.
    lifted : bool
        Predict with the lifted linear recursion where the model has one.
    u_low, u_high : array-like, shape (n_u,), optional
        The range of the random inputs.

    Returns
    -------
    float
        In percent.
    """
    where = "prediction_error_percent"
    plant = getattr(env, "unwrapped", env)
    if not hasattr(plant, "dynamics") or not hasattr(plant, "state_names"):
        raise DataError(f"{where}: env: expected an idcontrol plant (make_env), received {type(plant).__name__}")
    n_x = len(plant.state_names)
    lo, hi = as_array(f"{where}: x_low", x_low, shape=(n_x,)), as_array(f"{where}: x_high", x_high, shape=(n_x,))
    C_plant = np.asarray(getattr(plant, "output_matrix", np.eye(n_x)), dtype=float)
    coords = getattr(model, "delays", None)
    coords = coords if coords is not None and hasattr(coords, "window") else None
    d = 0 if coords is None else coords.delays
    n = max(1, int(round(horizon / plant.dt)))
    rng = np.random.default_rng(seed)
    u_lo = env.action_space.low.astype(float) if u_low is None else as_array(f"{where}: u_low", u_low).reshape(-1)
    u_hi = env.action_space.high.astype(float) if u_high is None else as_array(f"{where}: u_high", u_high).reshape(-1)
    errors, truths = [], []
    for _ in range(int(n_trials)):
        x = rng.uniform(lo, hi)
        u = rng.uniform(u_lo, u_hi, size=(d + n, u_lo.size))
        xs = [x]
        for k in range(d + n):
            xs.append(np.asarray(plant.dynamics(xs[-1], u[k]), dtype=float))
        y = np.array(xs) @ C_plant.T
        if coords is not None:
            z0 = coords.state(y[:d + 1], u[:d])
        elif model.n_x == n_x:
            z0 = xs[0]
        else:
            raise IncompatibleError(f"{where}: model: expected a model on delay coordinates of the plant's outputs or "
                                    f"on its state (n_x={n_x}), received one with n_x={model.n_x}")
        run = getattr(model, "simulate_lifted", None) if lifted else None
        z = model.simulate(z0, u[d:]) if run is None else run(z0, u[d:])
        errors.append(model.output(z)[1:] - y[d + 1:])
        truths.append(y[d + 1:])
    e, t = np.concatenate(errors), np.concatenate(truths)
    return float(100.0 * np.linalg.norm(e) / max(np.linalg.norm(t), 1e-300))


__all__ = ["ModelScores", "evaluate_model", "Calibration", "calibration", "plot_simulation", "recorded_in_closed_loop",
           "state_unit", "prediction_error_percent"]
