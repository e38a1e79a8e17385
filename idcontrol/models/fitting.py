"""What :func:`~idcontrol.models.identify` does once it has found the method: fit, then uncertainty.

1. ``fit(data, **options)``, the method's own function;
2. the one-step error covariances from the residuals on ``data``
   (:func:`~idcontrol.models.base.attach_residual_covariances`), for every method;
3. with ``ensemble=K``: the members on resamples of ``data`` (:mod:`idcontrol.models.ensemble`);
4. with ``calibrate=H``: per-stage inflation factors of the propagated covariance
   (:func:`~idcontrol.models.uncertainty.calibrated_inflation`), measured on held-out folds of
   ``data`` by repeating 1-2 on the other folds for a plain model, and in sample for an
   ensemble (its spread already is the variance a refit on less data would overstate).
"""

from __future__ import annotations

import time

import numpy as np

from ..data import as_trajectories
from ..errors import DataError
from .base import Model, attach_residual_covariances
from .ensemble import EnsembleOptions, fit_ensemble
from .uncertainty import auto_method, calibrated_inflation, calibration_folds

__all__ = ["fit_with_uncertainty", "CALIBRATION_LEVEL"]

#: the band ``calibrate=`` makes hold: 95 % of held-out windows, per step
CALIBRATION_LEVEL = 0.95


def fit_with_uncertainty(name: str, fit, data, options: dict) -> Model:
    """Fit ``name``'s model on ``data`` with its uncertainty (the steps of the module docstring).

    ``options`` are identify's keywords: ``ensemble``, ``ensemble_seed``, ``ensemble_method``,
    ``ensemble_block_length`` and ``calibrate`` are taken out, the rest goes to ``fit``.
    """
    options = dict(options)
    ensemble = EnsembleOptions.pop_from(options, f"identify({name!r})")
    horizon = _check_calibrate(name, options.pop("calibrate", None))

    def one(d) -> Model:
        model = attach_residual_covariances(fit(d, **options), d)
        return model if ensemble is None else fit_ensemble(name, fit, model, d, options, ensemble)

    model = one(data)
    if horizon is not None:
        t0 = time.perf_counter()
        where = f"identify({name!r}, calibrate={horizon})"
        if data is None:
            raise DataError(f"{where}: expected data to hold out, received None")
        method = auto_method(model)
        # an ensemble is calibrated in sample (its spread is the data's variance), a plain model on held-out folds
        refit = None if ensemble is not None else one
        model.covariance_inflation = calibrated_inflation(refit, data, horizon, level=CALIBRATION_LEVEL, method=method,
                                                          where=where, model=model)
        shortest = min(tr.n_steps for tr in as_trajectories(data))
        model.info["calibration"] = {"method": method, "horizon": horizon, "level": CALIBRATION_LEVEL,
                                     "windows": "in sample" if refit is None else "held out",
                                     "folds": 1 if refit is None else calibration_folds(shortest, horizon),
                                     "time": time.perf_counter() - t0}
    return model


def _check_calibrate(name, value):
    if value is None:
        return None
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < 1:
        raise DataError(f"identify({name!r}): calibrate: expected the horizon to calibrate over, an int >= 1 "
                        f"(or None), received {value!r}")
    return int(value)
