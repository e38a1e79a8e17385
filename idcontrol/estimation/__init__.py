"""State estimators: the Kalman filter, the extended Kalman filter and moving-horizon estimation.

>>> est = ic.make_estimator("kf", model, data=traj)       # covariances from the training data
>>> est.reset(x0)
>>> x_hat = est.update(y0)                                 # first measurement: no input yet
>>> x_hat = est.update(y1, u0)                             # then the input applied since the last one

``run_closed_loop(env, ctrl, task, estimator=est)`` puts an estimator between the
plant's measurements and the controller.  The timing convention, the augmented
(disturbance) state and the fallbacks are in :mod:`idcontrol.estimation.base`; the
default noise covariances in :mod:`idcontrol.estimation.covariance`.

A new estimator is one new module with an :class:`Estimator` subclass plus one line
in :data:`ESTIMATORS`.  The estimator modules (and CasADi, python-control) are
loaded only when an estimator of that kind is made.
"""

from __future__ import annotations

import dataclasses

from ..errors import check_options
from ..registry import registered
from .base import DISTURBANCES, EstimateInfo, Estimator, EstimatorOptions, EstimatorWarning
from .covariance import check_covariance, covariances_from_data

#: name -> ("module", "class", one-line description)
ESTIMATORS: dict[str, tuple[str, str, str]] = {
    "kf": ("kalman", "KalmanFilter",
           "Kalman filter on a linear, lifted (DMDc/EDMDc) or linearised model; stationary gain from control.dlqe"),
    "ekf": ("ekf", "ExtendedKalmanFilter", "extended Kalman filter, CasADi Jacobians of the model's one-step map"),
    "mhe": ("mhe", "MovingHorizonEstimator",
            "moving-horizon estimation with state bounds, EKF arrival cost (CasADi/IPOPT)"),
}


def estimator_class(name: str) -> type[Estimator]:
    """The class registered under ``name`` (imports its module)."""
    return registered("estimator", name, ESTIMATORS, __name__)


def make_estimator(name: str, model, **options) -> Estimator:
    """Build a state estimator on ``model``.

    Parameters
    ----------
    name : {"kf", "ekf", "mhe"}
    model : Model
        Any idcontrol model (or what :func:`idcontrol.models.as_model` accepts).
    **options
        The fields of the estimator's ``Options`` dataclass
        (:class:`EstimatorOptions`: ``Q_w``, ``R_v``, ``Q_d``, ``P0``, ``C``,
        ``disturbance``, ``data``, ``x_eq``, ``u_eq``; ``"kf"`` adds ``steady_state``,
        ``"mhe"`` adds ``horizon``, ``x_min``, ``x_max``, ``max_iter``, ``tol``); an
        unknown one raises :class:`~idcontrol.errors.OptionError`.

    Returns
    -------
    Estimator
        Call ``reset(x0)`` at the start of an episode and ``update(y, u)`` every step.
    """
    return estimator_class(name)(model, **options)


def check_estimator_options(name: str, options) -> None:
    """Check the keyword options ``make_estimator(name, model, **options)`` would get, without a model.

    Their names (the fields of the estimator's ``Options``) and their values (validated
    as the estimator validates them).

    Raises
    ------
    UnknownNameError
        ``name`` is not an estimator.
    OptionError
        An option the estimator does not take; the message names it and the valid ones.
    """
    cls = estimator_class(name)
    where = f"make_estimator({name!r})"
    check_options(where, options, [f.name for f in dataclasses.fields(cls.Options)])
    cls.Options(**options)._validate(where)


__all__ = ["make_estimator", "check_estimator_options", "ESTIMATORS", "estimator_class", "Estimator",
           "EstimatorOptions", "EstimateInfo", "EstimatorWarning", "DISTURBANCES", "check_covariance",
           "covariances_from_data"]
