"""Choosing DeePC's regularisation by validation on held-out data.

DeePC's ``lambda_g`` and ``lambda_y`` trade the fit of the recorded data against noise;
the literature chooses them on data the predictor was not built from (Dörfler, Coulson
& Markovsky 2022; Breschi, Chiuso & Formentin 2023).  :func:`tune` does that:

1. the data are split -- whole trajectories when there are several, else in time
   (:func:`~idcontrol.data.train_val_split`, 70 % for training);
2. for every pair of a log-spaced grid, the *regularised predictor* of the training
   data -- ``y_f = Y_f g*`` with ``g*`` the minimiser of ``lambda_g ||g||^2 + lambda_y
   ||Y_p g - y_ini||^2 + lambda_proj ||(I - Pi) g||^2`` subject to
   ``U_p g = u_ini``, ``U_f g = u_f`` (the DeePC problem without its tracking cost) --
   predicts every window of the held-out data from its past and its inputs, open loop,
   ``N`` steps ahead;
3. the pair with the smallest mean prediction error, weighted by the task's ``Q``
   (``mean_k (y_k - y_hat_k)' Q (y_k - y_hat_k)``), is chosen.

``make_controller("deepc", data, task, lambda_g="validate")`` (or ``lambda_y="validate"``)
calls it on the controller's data and horizon and builds the controller on all the data
with the chosen values; ``ctrl.tuning`` keeps the whole grid.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..data import train_val_split
from ..errors import DataError, OptionError
from .deepc_qp import gamma_space, reduce_deepc
from .hankel import hankel_data

__all__ = ["Tuning", "tune", "GRID_G", "GRID_Y"]

#: the default grid of lambda_g
GRID_G = tuple(10.0 ** np.arange(-4, 3))
#: the default grid of lambda_y
GRID_Y = tuple(10.0 ** np.arange(1, 8))


@dataclass(frozen=True)
class Tuning:
    """What :func:`tune` found.

    Attributes
    ----------
    lambda_g, lambda_y : float
        The chosen values.
    grid_g, grid_y : tuple of float
        The values tried (a single value where it was given).
    errors : ndarray, shape (len(grid_g), len(grid_y))
        Mean held-out prediction error (task-``Q``-weighted, per predicted step) of each pair.
    n_train, n_validation : int
        Windows (Hankel columns) the predictor was built from and validated on.
    """

    lambda_g: float
    lambda_y: float
    grid_g: tuple
    grid_y: tuple
    errors: np.ndarray
    n_train: int
    n_validation: int

    def describe(self) -> str:
        return (f"lambda_g = {self.lambda_g:g}, lambda_y = {self.lambda_y:g} (held-out {self.n_validation} windows, "
                f"mean Q-weighted prediction error {float(np.min(self.errors)):.4g})")


def tune(data, task, *, T_ini: int = 3, horizon: int | None = None, lambda_g: float | None = None,
         lambda_y: float | None = None, lambda_proj: float = 0.0, norm_g: str = "l2", order: int | None = None,
         grid_g=GRID_G, grid_y=GRID_Y, validation=None, train_fraction: float = 0.7) -> Tuning:
    """Choose ``lambda_g`` and/or ``lambda_y`` of DeePC by held-out prediction error.

    Parameters
    ----------
    data : Trajectory or list of Trajectory
    task : Task
        Its ``Q`` weighs the prediction error; its horizon is the default ``horizon``.
    T_ini, horizon, lambda_proj, order
        As the controller's options.
    lambda_g, lambda_y : float or None
        None: chosen from ``grid_g`` / ``grid_y``; a number: held at it.
    norm_g : {"l2"}
        Only the l2 regulariser is tuned (the l1 one has no linear predictor).
    grid_g, grid_y : sequence of float
        The values tried.
    validation : Trajectory or list, optional
        Held-out data; default: a split of ``data`` (whole trajectories when there are
        several, else the last ``1 - train_fraction`` of it).
    train_fraction : float
        The training share of the split.

    Returns
    -------
    Tuning
    """
    where = "tune"
    if norm_g != "l2":
        raise OptionError(f"{where}: norm_g: validation tunes the l2 regulariser; expected 'l2' (give lambda_g for "
                          f"norm_g='l1'), received {norm_g!r}")
    N = task.horizon if horizon is None else int(horizon)
    train, held = (data, validation) if validation is not None else train_val_split(data, train_fraction)
    hk = hankel_data(train, T_ini, N, order=order, where=f"{where} (training part)")
    try:
        val = hankel_data(held, T_ini, N, where=f"{where} (held-out part)", check=False)
    except DataError as exc:
        raise DataError(f"{exc}; the held-out part needs at least T_ini + N = {T_ini + N} samples: give more data or "
                        f"validation=") from None
    gg = tuple(float(v) for v in (grid_g if lambda_g is None else (lambda_g,)))
    gy = tuple(float(v) for v in (grid_y if lambda_y is None else (lambda_y,)))
    if not gg or not gy or min(gg) < 0 or min(gy) <= 0:
        raise OptionError(f"{where}: expected non-empty grids of lambda_g >= 0 and lambda_y > 0, received "
                          f"{gg}, {gy}")
    m, p = hk.n_u, hk.n_y
    P_val = np.vstack([val.U_p, val.Y_p])                    # (T_ini (m + p), n_val) windows' pasts
    U_val, Y_val = val.U_f, val.Y_f
    Qbar = np.kron(np.eye(N), task.Q)
    space = gamma_space(hk)
    W0 = np.zeros((N * (m + p), N * (m + p)))
    errors = np.empty((len(gg), len(gy)))
    for i, lg in enumerate(gg):
        for j, ly in enumerate(gy):
            red = reduce_deepc(hk, W0, np.zeros(0, dtype=int), lg, ly, lambda_proj, where=where, space=space,
                               check_convex=False)
            E = Y_val - (red.Y_p @ P_val + red.Y_v[:, :N * m] @ U_val)
            errors[i, j] = float(np.einsum("ik,ij,jk->", E, Qbar, E)) / (N * E.shape[1])
    errors = np.where(np.isfinite(errors), errors, np.inf)
    i, j = np.unravel_index(int(np.argmin(errors)), errors.shape)
    return Tuning(lambda_g=gg[i], lambda_y=gy[j], grid_g=gg, grid_y=gy, errors=errors, n_train=hk.n_col,
                  n_validation=val.n_col)
