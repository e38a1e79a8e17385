"""Identification methods behind one entry point, :func:`identify`.

A new method is one new module with a ``fit_<name>(data, **options) -> Model``
function plus one line in :data:`IDENTIFIERS` (a bare module name is a module of this
package; a dotted one, ``"mypackage.mymethod"``, is imported as it is, so a method can
live outside idcontrol).  Modules are imported only when their
method is used, so ``import idcontrol`` never pays for pysindy or torch.
"""

from __future__ import annotations

import inspect
from collections.abc import Mapping
from typing import Any

from ..errors import check_options
from ..registry import registered
from .base import LiftedLinearModel, LinearModel, Model
from .ensemble import EnsembleModel
from .fitting import fit_with_uncertainty
from .interop import CasadiModel, as_model, to_statespace
from .outputs import fit_from_outputs, require_states

#: name -> ("module", "function", one-line description)
IDENTIFIERS: dict[str, tuple[str, str, str]] = {
    "sindyc": ("sindyc", "fit_sindyc", "SINDy with control (pysindy), continuous time, sparse regression"),
    "dmdc": ("dmdc", "fit_dmdc", "DMD with control (pykoopman): linear (A, B) from snapshot pairs"),
    "edmdc": ("edmdc", "fit_edmdc",
              "extended DMDc / Koopman: linear in lifted observables (own lifting, least squares)"),
    "mlp": ("neural", "fit_mlp", "naive neural network x+ = f(x, u) (scikit-learn MLP), exported to CasADi"),
    "residual": ("residual", "fit_residual", "nominal physics model plus a learned residual"),
    "true": ("true", "fit_true", "the plant's own dynamics (oracle)"),
    "n4sid": ("n4sid", "fit_n4sid", "subspace identification (N4SID) from (u, y): A, B, C, D and a Kalman gain"),
}


def identify(name: str, data=None, *, delays: int | None = None, reconstruct=False, **options) -> Model:
    """Identify a model of the plant behind ``data``.

    Parameters
    ----------
    name : {"sindyc", "dmdc", "edmdc", "mlp", "residual", "true", "n4sid"}
    data : Trajectory or list of Trajectory
        Several episodes form one data set.  Transitions where the plant reported an
        active limit are left out unless ``keep_clipped=True``.  Output-only data
        (``x`` None) needs ``delays`` or ``reconstruct``, or ``"n4sid"``.
    delays : int, optional
        Fit the identifier on delay coordinates of the outputs and inputs,
        ``z_k = [y_k ... y_{k-d}, u_{k-1} ... u_{k-d}]`` (:mod:`idcontrol.models.delays`).
    reconstruct : bool or dict
        Fit it on the physical state rebuilt from measured positions (their rates
        estimated; a dict sets :class:`~idcontrol.models.reconstruct.ReconstructOptions`).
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
        Its output map (``output_matrix``, ``output_names``) says what of its state is
        measured: all of it for a full-state model.  With ``residual_covariance`` (and
        ``lifted_residual_covariance`` for a lifted model): the one-step error covariance from
        the residuals on ``data``, in the model's own state (delay coordinates, rebuilt
        states) (:mod:`idcontrol.models.uncertainty`).
    """
    method = registered("identifier", name, IDENTIFIERS, __name__)
    if delays is not None or reconstruct is not False:
        # the uncertainty is taken on the data in the model's own state: the delay-coordinate or rebuilt trajectories
        return fit_from_outputs(name, method, data, delays, reconstruct, options,
                                fit=lambda d, **o: fit_with_uncertainty(name, method, d, o))
    require_states(name, method, data)
    return fit_with_uncertainty(name, method, data, options)


#: keywords of identify() itself, taken by every method
_IDENTIFY_KEYWORDS = ("delays", "reconstruct", "ensemble", "ensemble_seed", "ensemble_method", "ensemble_block_length",
                      "calibrate")


def check_identifier_options(name: str, options: Mapping[str, Any]) -> None:
    """Check the keyword options ``identify(name, data, **options)`` would get, without data.

    A method whose ``fit_<name>`` has a ``check_options(options)`` attribute (every
    built-in one) has the names and values of its options checked by it; another one,
    the names against its signature (nothing, when it takes ``**options``).  ``delays``
    and ``reconstruct`` (and the uncertainty keywords ``ensemble``, ``ensemble_seed``,
    ``ensemble_method``, ``ensemble_block_length``, ``calibrate``) are :func:`identify`'s own.

    Raises
    ------
    UnknownNameError
        ``name`` is not an identifier.
    OptionError
        An option the method does not take; the message names it and the valid ones.
    """
    fit = registered("identifier", name, IDENTIFIERS, __name__)
    own = {k: v for k, v in options.items() if k not in _IDENTIFY_KEYWORDS}
    check = getattr(fit, "check_options", None)
    if check is not None:
        check(own)
        return
    params = list(inspect.signature(fit).parameters.values())[1:]          # after the data
    if not any(p.kind is p.VAR_KEYWORD for p in params):
        check_options(f"identify({name!r})", own, [*(p.name for p in params if p.kind in (
            p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)), *_IDENTIFY_KEYWORDS])


__all__ = ["identify", "check_identifier_options", "IDENTIFIERS", "Model", "LinearModel", "LiftedLinearModel",
           "EnsembleModel", "as_model", "to_statespace", "CasadiModel"]
