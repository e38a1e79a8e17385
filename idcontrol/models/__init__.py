"""Identification methods behind one entry point, :func:`identify`.

A new method is one new module with a ``fit_<name>(data, **options) -> Model``
function plus one line in :data:`IDENTIFIERS` (a bare module name is a module of this
package; a dotted one, ``"mypackage.mymethod"``, is imported as it is, so a method can
live outside idcontrol).  Modules are imported only when their
method is used, so ``import idcontrol`` never pays for pysindy or torch.
"""

from __future__ import annotations

import importlib

from ..errors import check_name
from .base import LiftedLinearModel, LinearModel, Model
from .ensemble import EnsembleModel
from .fitting import fit_with_uncertainty
from .interop import CasadiModel, as_model, to_statespace

#: name -> ("module", "function", one-line description)
IDENTIFIERS: dict[str, tuple[str, str, str]] = {
    "sindyc": ("sindyc", "fit_sindyc", "SINDy with control (pysindy), continuous time, sparse regression"),
    "dmdc": ("dmdc", "fit_dmdc", "DMD with control (pykoopman): linear (A, B) from snapshot pairs"),
    "edmdc": ("edmdc", "fit_edmdc",
              "extended DMDc / Koopman: linear in lifted observables (own lifting, least squares)"),
    "mlp": ("neural", "fit_mlp", "naive neural network x+ = f(x, u) (scikit-learn MLP), exported to CasADi"),
    "residual": ("residual", "fit_residual", "nominal physics model plus a learned residual"),
    "true": ("true", "fit_true", "the plant's own dynamics (oracle)"),
}


def identify(name: str, data=None, **options) -> Model:
    """Identify a model of the plant behind ``data``.

    Parameters
    ----------
    name : {"sindyc", "dmdc", "edmdc", "mlp", "residual", "true"}
    data : Trajectory or list of Trajectory
        Several episodes form one data set.  Transitions where the plant reported an
        active limit are left out unless ``keep_clipped=True``.
    ensemble : int, optional
        Also fit this many members (>= 2) on resamples of ``data`` and return an
        :class:`~idcontrol.models.ensemble.EnsembleModel` (see :mod:`idcontrol.models.ensemble`;
        ``ensemble_seed``, ``ensemble_method``, ``ensemble_block_length`` are its
        :class:`~idcontrol.models.ensemble.EnsembleOptions`).  Its predictions are those of the
        model fitted on all the data.
    calibrate : int, optional
        Also measure, on held-out folds of ``data``, per-stage factors that make the predicted
        95 % band over this many steps hold (``model.covariance_inflation``; see
        :func:`~idcontrol.models.uncertainty.calibrated_inflation`).  Costs one more fit per fold.
    **options
        Method options (see each ``fit_*`` function); an unknown one raises
        :class:`~idcontrol.errors.OptionError` naming it.

    Returns
    -------
    Model
        With ``residual_covariance`` (and ``lifted_residual_covariance`` for a lifted
        model): the one-step error covariance from the residuals on ``data``
        (:mod:`idcontrol.models.uncertainty`).
    """
    check_name("identifier", name, IDENTIFIERS)
    module, func, _ = IDENTIFIERS[name]
    fit = getattr(importlib.import_module(module if "." in module else f"{__name__}.{module}"), func)
    return fit_with_uncertainty(name, fit, data, options)


__all__ = ["identify", "IDENTIFIERS", "Model", "LinearModel", "LiftedLinearModel", "EnsembleModel", "as_model",
           "to_statespace", "CasadiModel"]
