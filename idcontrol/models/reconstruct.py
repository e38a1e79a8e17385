"""Physical states rebuilt from measured positions: ``identify(name, traj, reconstruct=True)``.

A mechanical plant measured by position sensors (a cart-pole's encoders) has for state
the positions and their rates.  The rates are estimated from the measured positions,
the named identifier is fitted on the rebuilt states as if they had been measured, and
the model's output map selects the positions:

* for outputs ``("x", "theta")`` of the registered ``pendulum`` the rebuilt state is
  ``("x", "x_dot", "theta", "theta_dot")``, the plant's own states in its own order
  (each plant declares which state is the rate of which, ``PlantEnv.velocities``), so a
  full-state task applies to the model;
* for other data the rate of output ``p`` is named ``p_dot`` and follows it (or
  ``velocities={"p": "v"}`` names them).

The positions are first smoothed by a Savitzky-Golay filter (``scipy.signal.savgol_filter``:
a local polynomial of degree ``polyorder`` over ``window`` samples; the default
``window=3, polyorder=2`` leaves them as measured, a wider window smooths against
measurement noise).  Then, with ``rates="forward"`` (the default), the rate at ``t_k``
is ``(p_{k+1} - p_k) / dt``: exact for a plant whose positions advance by their rates
over one step (explicit Euler, as the idcontrol cart-pole and Gymnasium's CartPole do);
for an exactly discretised plant it is the mean rate over the step, ``v_k + a_k dt / 2``,
which mixes the input ``u_k`` into the state and biases the input gains toward zero.  The
last sample of each trajectory has no forward difference and is dropped.
``rates="central"`` is the filter's derivative at ``t_k`` (the central difference for
``window=3``): right at ``t_k`` for a smooth motion, off by about ``(a_k - a_{k-1}) dt / 4``
across a jump of the acceleration, which on the cart-pole's closed-loop-excited data
costs far more than the forward difference's bias (``tests/test_reconstruct.py``).

A state estimator on the model (``make_estimator("ekf", model)``) measures what its
output map selects, the positions, and estimates the rates in closed loop; the rebuilt
rates are a fit to the record, using later samples, and never what a controller sees.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any, ClassVar

import numpy as np

from ..data import Trajectory, as_trajectories
from ..envs.registry import PLANTS
from ..errors import DataError, check_choice, check_int, check_options
from .base import Model

__all__ = ["ReconstructOptions", "reconstruct_states", "fit_reconstructed"]


@dataclass(frozen=True, eq=False)
class ReconstructOptions:
    """Options of ``identify(..., reconstruct=...)`` (``True`` takes them all by default, a dict sets some).

    Attributes
    ----------
    window : int
        Savitzky-Golay window in samples (odd, > ``polyorder``; default 3, which leaves
        the positions as measured), at most the samples of the shortest trajectory.
        Wider against noise.
    polyorder : int
        Degree of the local polynomial (>= 1, default 2).
    rates : {"forward", "central"}
        How a rate is taken from the smoothed positions (module docstring).
    velocities : dict, optional
        Output name -> the name of its rate.  Default: the plant's own rates
        (``PlantEnv.velocities`` of the plant the data's metadata names), else ``<name>_dot``.
    """

    where: ClassVar[str] = "identify(..., reconstruct=...)"

    window: int = 3
    polyorder: int = 2
    rates: str = "forward"
    velocities: Any = None

    def __post_init__(self):
        w = check_int(self.where, "window", self.window, 3, error=DataError)
        p = check_int(self.where, "polyorder", self.polyorder, 1, error=DataError)
        if w % 2 == 0 or p >= w:
            raise DataError(f"{self.where}: window: expected an odd number of samples > polyorder = {p}, "
                            f"received {w}")
        check_choice(self.where, "rates", self.rates, ("forward", "central"), error=DataError)
        if self.velocities is not None and not (isinstance(self.velocities, dict) and all(
                isinstance(k, str) and isinstance(v, str) for k, v in self.velocities.items())):
            raise DataError(f"{self.where}: velocities: expected a dict output name -> rate name, "
                            f"received {self.velocities!r}")


def reconstruct_options(value) -> ReconstructOptions:
    """``reconstruct=`` as options: True, a dict of :class:`ReconstructOptions` fields, or the options."""
    if isinstance(value, ReconstructOptions):
        return value
    if value is True:
        return ReconstructOptions()
    if isinstance(value, dict):
        check_options(ReconstructOptions.where, value, [f.name for f in fields(ReconstructOptions)])
        return ReconstructOptions(**value)
    raise DataError(f"{ReconstructOptions.where}: expected True, a dict of options (window, polyorder, rates, "
                    f"velocities) "
                    f"or ReconstructOptions, received {value!r}")


def _layout(first: Trajectory, velocities) -> tuple[tuple[str, ...], dict[str, str]]:
    """The rebuilt state's names and the rate name of each output that gets one."""
    outputs = tuple(first.output_names)
    plant_cls = PLANTS.get(first.metadata.get("plant"))
    plant_rates = dict(getattr(plant_cls, "velocities", {}) or {})
    if velocities is not None:
        missing = [p for p in outputs if p not in velocities and p not in velocities.values()]
        if missing:
            raise DataError(f"{ReconstructOptions.where}: velocities: expected a rate name for every output "
                            f"{outputs}, received none for {missing}")
        rates = {p: velocities[p] for p in outputs if p in velocities}
    elif plant_rates and all(p in plant_rates or p in plant_rates.values() for p in outputs):
        rates = {p: plant_rates[p] for p in outputs if p in plant_rates}
    else:
        rates = {p: f"{p}_dot" for p in outputs}
    rates = {p: v for p, v in rates.items() if v not in outputs}     # a measured rate is not rebuilt
    names = [n for p in outputs for n in ((p, rates[p]) if p in rates else (p,))]
    if len(set(names)) != len(names):
        raise DataError(f"{ReconstructOptions.where}: expected distinct names for the rebuilt states, received "
                        f"{names}")
    plant_order = tuple(getattr(plant_cls, "state_names", ()) or ())
    if plant_cls is not None and set(names) <= set(plant_order):
        names = [n for n in plant_order if n in names]
    return tuple(names), rates


def reconstruct_states(data, options: ReconstructOptions | None = None) -> list[Trajectory]:
    """The trajectories with the states rebuilt from their outputs (module docstring).

    Parameters
    ----------
    data : Trajectory or list of Trajectory
        Measured outputs (positions) and inputs.
    options : ReconstructOptions, optional

    Returns
    -------
    list of Trajectory
        Each with ``x`` the rebuilt state (positions and rates), ``y`` the measured
        outputs as they were (both without the last sample for ``rates="forward"``),
        and ``metadata["reconstructed"]`` the filter used.
    """
    from scipy.signal import savgol_filter
    opts = options or ReconstructOptions()
    trajs = as_trajectories(data)
    forward = opts.rates == "forward"
    shortest = min(tr.n_steps + 1 for tr in trajs)
    if opts.window > shortest or (forward and shortest < 3):
        raise DataError(f"{ReconstructOptions.where}: window: expected at most the samples of the shortest "
                        f"trajectory ({shortest}) and at least 3 samples in each, received window {opts.window}")
    names, rates = _layout(trajs[0], opts.velocities)
    out = []
    for tr in trajs:
        smooth = savgol_filter(tr.y, opts.window, opts.polyorder, axis=0, mode="interp")
        if forward:
            rate, n = np.diff(smooth, axis=0) / tr.dt, tr.n_steps      # the last sample has no successor
        else:
            rate = savgol_filter(tr.y, opts.window, opts.polyorder, deriv=1, delta=tr.dt, axis=0, mode="interp")
            n = tr.n_steps + 1
        cols = {p: smooth[:n, i] for i, p in enumerate(tr.output_names)}
        cols.update({rates[p]: rate[:n, i] for i, p in enumerate(tr.output_names) if p in rates})
        m = n - 1                                                        # transitions kept
        out.append(Trajectory(x=np.column_stack([cols[k] for k in names]), y=tr.y[:n], u=tr.u[:m], dt=tr.dt,
                              state_names=names, output_names=tr.output_names, input_names=tr.input_names,
                              clipped=tr.clipped[:m],
                              metadata={**tr.metadata, "reconstructed": {"window": opts.window,
                                                                         "polyorder": opts.polyorder,
                                                                         "rates": opts.rates,
                                                                         "names": dict(rates)}}))
    return out


def fit_reconstructed(name: str, fit, data, reconstruct, **options) -> Model:
    """``identify(name, data, reconstruct=..., **options)``: the named identifier on rebuilt states.

    Returns
    -------
    Model
        Its state is the rebuilt one; ``output_matrix`` selects the measured outputs
        and ``info["reconstructed"]`` records the filter and the rates.
    """
    opts = reconstruct_options(reconstruct)
    if data is None:
        raise DataError(f"identify({name!r}, reconstruct=...): expected data (a Trajectory or a list of them), "
                        f"received None")
    rebuilt = reconstruct_states(data, opts)
    model = fit(rebuilt, **options)
    names = rebuilt[0].state_names
    outputs = rebuilt[0].output_names
    C = np.zeros((len(outputs), len(names)))
    for i, p in enumerate(outputs):
        C[i, names.index(p)] = 1.0
    model.set_output_map(C, outputs)
    model.info["reconstructed"] = rebuilt[0].metadata["reconstructed"]
    return model
