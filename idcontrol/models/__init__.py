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
    **options
        Method options (see each ``fit_*`` function); an unknown one raises
        :class:`~idcontrol.errors.OptionError` naming it.

    Returns
    -------
    Model
        Its output map (``output_matrix``, ``output_names``) says what of its state is
        measured: all of it for a full-state model.
    """
    fit = registered("identifier", name, IDENTIFIERS, __name__)
    if delays is not None or reconstruct is not False:
        return fit_from_outputs(name, fit, data, delays, reconstruct, options)
    require_states(name, fit, data)
    return fit(data, **options)


#: keywords of identify() itself, taken by every method
_IDENTIFY_KEYWORDS = ("delays", "reconstruct")


def check_identifier_options(name: str, options: Mapping[str, Any]) -> None:
    """Check the keyword options ``identify(name, data, **options)`` would get, without data.

    A method whose ``fit_<name>`` has a ``check_options(options)`` attribute (every
    built-in one) has the names and values of its options checked by it; another one,
    the names against its signature (nothing, when it takes ``**options``).  ``delays``
    and ``reconstruct`` are :func:`identify`'s own.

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
           "as_model", "to_statespace", "CasadiModel"]
