"""Identification from inputs and outputs: where ``identify`` sends ``delays=`` and ``reconstruct=``.

An identifier of a state model (SINDYc, DMDc, EDMDc, the MLP, the residual model)
regresses the next state on the state, so data without states (``traj.x`` is None) needs
one of two ways to a state:

* ``delays=d`` -- the state is the recent past of outputs and inputs
  (:mod:`idcontrol.models.delays`);
* ``reconstruct=True`` -- the rates of measured positions are estimated, so the model
  keeps the physical state (:mod:`idcontrol.models.reconstruct`).

An identifier that reads the outputs itself (N4SID, whose state is latent) says so by
the attribute ``reads_outputs = True`` on its ``fit_<name>`` function; so does the
oracle, which reads only the data's metadata.
"""

from __future__ import annotations

from ..data import as_trajectories
from ..errors import DataError, IncompatibleError
from .base import Model
from .delays import fit_on_delays
from .reconstruct import fit_reconstructed

__all__ = ["fit_from_outputs", "require_states"]

#: identifiers whose model is physics that neither delay coordinates nor rebuilt states replace
_PHYSICAL = ("true", "residual")


def require_states(name: str, fit, data) -> None:
    """Raise unless ``fit`` can take ``data``: states, or an identifier that reads outputs."""
    if data is None or getattr(fit, "reads_outputs", False):
        return
    try:
        trajs = as_trajectories(data)
    except DataError:
        return      # the identifier's own check names what is wrong
    if not trajs[0].has_state:
        raise DataError(f"identify({name!r}): the data has outputs only ({', '.join(trajs[0].output_names)}; x is "
                        f"None) but {name!r} fits a model of the state; pass delays=d or reconstruct=True (delays=d: "
                        f"a model on delay coordinates [y_k ... y_(k-d), u_(k-1) ... u_(k-d)]; reconstruct=True: the "
                        f"rates of measured positions rebuilt), or use identify('n4sid', ...) (a latent state)")


def fit_from_outputs(name: str, method, data, delays, reconstruct, options: dict, *, fit=None) -> Model:
    """``identify(name, data, delays=..., reconstruct=..., **options)`` (module docstring).

    ``method`` is the identifier's ``fit_<name>`` function; ``fit`` (default: ``method``) is what is
    called on the delay-coordinate or rebuilt trajectories (``identify`` passes the fit with its
    uncertainty, so the covariances are taken in the model's own state).
    """
    fit = method if fit is None else fit
    if delays is not None and reconstruct is not False:
        raise IncompatibleError(f"identify({name!r}): expected delays= or reconstruct=, received both (delay "
                                f"coordinates replace the physical state that reconstruct= rebuilds)")
    how = "delays=" if delays is not None else "reconstruct="
    if getattr(method, "reads_outputs", False) or name in _PHYSICAL:
        why = "is the plant's physics" if name in _PHYSICAL else "identifies from the outputs itself"
        raise IncompatibleError(f"identify({name!r}, {how}...): expected an identifier of a state model "
                                f"(dmdc, edmdc, sindyc, mlp, ...), received {name!r}, which {why}; leave {how} out")
    if delays is not None:
        return fit_on_delays(name, fit, data, delays, **options)
    return fit_reconstructed(name, fit, data, reconstruct, **options)
