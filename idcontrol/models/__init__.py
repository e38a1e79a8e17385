"""Identification methods behind one entry point, :func:`identify`.

A new method is one new module with a ``fit_<name>(data, **options) -> Model``
function plus one line in :data:`IDENTIFIERS` (a bare module name is a module of this
package; a dotted one, ``"mypackage.mymethod"``, is imported as it is, so a method can
live outside idcontrol).  Modules are imported only when their
method is used, so ``import idcontrol`` never pays for pysindy or torch.
"""

from __future__ import annotations

from ..registry import registered
from .base import LiftedLinearModel, LinearModel, Model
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
    **options
        Method options (see each ``fit_*`` function); an unknown one raises
        :class:`~idcontrol.errors.OptionError` naming it.

    Returns
    -------
    Model
    """
    return registered("identifier", name, IDENTIFIERS, __name__)(data, **options)


__all__ = ["identify", "IDENTIFIERS", "Model", "LinearModel", "LiftedLinearModel", "as_model", "to_statespace",
           "CasadiModel"]
