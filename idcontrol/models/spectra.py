"""Eigenvalues, frequencies, damping and modes of linear and lifted models.

The Koopman mode decomposition view: a linear(ised) model ``z+ = A z + B u`` with
``A = W diag(lambda) W^-1`` evolves as a sum of modes ``W[:, i]``, each growing or
decaying as ``lambda_i^k``.  For a lifted model the modes are projected to the states
with ``C`` (the DMD modes ``C W``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import DataError, IncompatibleError, as_array
from .base import LiftedLinearModel, LinearModel


@dataclass(frozen=True, eq=False)
class Spectrum:
    """Modal decomposition of a discrete-time state matrix.

    Attributes
    ----------
    name : str
        Label (the model's name).
    dt : float
        Sampling period, s.
    eigenvalues : ndarray of complex, shape (n_z,)
        Discrete-time eigenvalues ``lambda`` of ``A``, sorted by decreasing magnitude.
    continuous : ndarray of complex, shape (n_z,)
        ``log(lambda) / dt``, 1/s (``-inf`` for ``lambda = 0``).
    frequency : ndarray, shape (n_z,)
        Damped frequency ``|Im(log lambda)| / (2 pi dt)``, Hz (at most the Nyquist
        frequency ``1/(2 dt)``).
    natural_frequency : ndarray, shape (n_z,)
        Undamped natural frequency ``|log lambda| / (2 pi dt)``, Hz
        (``frequency = natural_frequency * sqrt(1 - damping^2)`` for oscillating modes).
    damping : ndarray, shape (n_z,)
        Damping ratio ``-Re(s) / |s|`` with ``s = log(lambda)/dt`` (1 for ``lambda = 0``,
        NaN for ``lambda = 1`` where it is undefined); negative for growing modes.
    modes : ndarray of complex, shape (n_x, n_z)
        DMD modes: eigenvectors of ``A`` projected to the states (``C W``).
    spectral_radius : float
        ``max |lambda|``; > 1 means unstable.
    """

    name: str
    dt: float
    eigenvalues: np.ndarray
    continuous: np.ndarray
    frequency: np.ndarray
    natural_frequency: np.ndarray
    damping: np.ndarray
    modes: np.ndarray
    spectral_radius: float

    def table(self) -> str:
        """One line per mode: |lambda|, angle, frequency, damping."""
        lines = [f"{self.name}: spectral radius {self.spectral_radius:.6g}",
                 f"{'mode':>4} {'|lambda|':>10} {'arg (rad)':>10} {'f (Hz)':>10} {'damping':>10}"]
        for i, lam in enumerate(self.eigenvalues):
            lines.append(f"{i:>4} {abs(lam):>10.6f} {np.angle(lam):>10.5f} {self.frequency[i]:>10.5g} "
                         f"{self.damping[i]:>10.5g}")
        return "\n".join(lines)


def spectrum_of_matrix(A, dt: float, C=None, name: str = "A") -> Spectrum:
    """:class:`Spectrum` of a discrete-time state matrix ``A`` (``C`` projects the modes)."""
    A = as_array("A", A, ndim=2)
    if A.shape[0] != A.shape[1]:
        raise DataError(f"A: expected a square matrix, received shape {A.shape}")
    if not (np.isscalar(dt) and np.isfinite(dt) and dt > 0):
        raise DataError(f"dt: expected a sampling period > 0 in seconds, received {dt!r}")
    C = np.eye(A.shape[0]) if C is None else as_array("C", C, shape=(None, A.shape[0]))
    lam, W = np.linalg.eig(A)
    order = np.lexsort((-np.angle(lam), -np.abs(lam)))
    lam, W = lam[order], W[:, order]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.log(lam.astype(complex)) / dt
        freq = np.abs(s.imag) / (2 * np.pi)
        natural = np.abs(s) / (2 * np.pi)
        damping = -s.real / np.abs(s)
    zero = lam == 0
    freq[zero] = 0.0
    natural[zero] = np.inf
    damping[zero] = 1.0
    return Spectrum(name=name, dt=float(dt), eigenvalues=lam, continuous=s, frequency=freq,
                    natural_frequency=natural, damping=damping,
                    modes=C @ W, spectral_radius=float(np.max(np.abs(lam))) if lam.size else 0.0)


def spectrum(model, x_eq=None, u_eq=None) -> Spectrum:
    """Spectrum of a linear or lifted model (or of a linearisation of any model).

    Parameters
    ----------
    model : Model
        A :class:`~idcontrol.models.base.LiftedLinearModel` (DMDc, EDMDc: the lifted
        ``A``, modes projected with ``C``) or a :class:`~idcontrol.models.base.LinearModel`.
        Any other model is linearised at ``(x_eq, u_eq)``, which must then be given.
    x_eq : array-like, shape (n_x,), optional
    u_eq : array-like, shape (n_u,), optional

    Returns
    -------
    Spectrum
    """
    name = getattr(model, "name", type(model).__name__)
    if x_eq is None and u_eq is None:
        if isinstance(model, LiftedLinearModel):
            return spectrum_of_matrix(model.A, model.dt, model.C, name=name)
        if isinstance(model, LinearModel):
            return spectrum_of_matrix(model.A, model.dt, name=name)
        raise IncompatibleError(f"spectrum: {type(model).__name__} {name!r} is not linear; pass x_eq= and u_eq= "
                                "to take the spectrum of its linearisation")
    if x_eq is None or u_eq is None:
        raise DataError("spectrum: expected both x_eq and u_eq (or neither, for a linear or lifted model), "
                        f"received x_eq={x_eq!r}, u_eq={u_eq!r}")
    A, _ = model.linearize(x_eq, u_eq)
    return spectrum_of_matrix(A, model.dt, name=f"{name} (linearised)")


def plot_eigenvalues(models_or_spectra, ax=None):
    """Eigenvalues of one or several models in the complex plane, with the unit circle.

    Parameters
    ----------
    models_or_spectra : Model, Spectrum, a list of them, or dict label -> Model/Spectrum
        Each gets its own marker and legend entry.
    ax : matplotlib Axes, optional

    Returns
    -------
    matplotlib Axes
    """
    import matplotlib.pyplot as plt
    if isinstance(models_or_spectra, dict):
        items = list(models_or_spectra.items())
    elif isinstance(models_or_spectra, (list, tuple)):
        items = [(None, m) for m in models_or_spectra]
    else:
        items = [(None, models_or_spectra)]
    if not items:
        raise DataError("plot_eigenvalues: expected at least one model or spectrum, received none")
    if ax is None:
        _, ax = plt.subplots(figsize=(5, 5))
    t = np.linspace(0, 2 * np.pi, 400)
    ax.plot(np.cos(t), np.sin(t), color="0.5", lw=1, ls="--", label="unit circle")
    markers = "oxs^vD+*"
    for i, (label, obj) in enumerate(items):
        spec = obj if isinstance(obj, Spectrum) else spectrum(obj)
        lam = spec.eigenvalues
        ax.plot(lam.real, lam.imag, ls="none", marker=markers[i % len(markers)], ms=7, mfc="none",
                label=f"{label or spec.name} (rho = {spec.spectral_radius:.4f})")
    ax.axhline(0, color="0.8", lw=0.5)
    ax.axvline(0, color="0.8", lw=0.5)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel(r"Re $\lambda$ (discrete time)")
    ax.set_ylabel(r"Im $\lambda$")
    ax.set_title("Eigenvalues (Koopman / DMD spectrum)")
    ax.legend(loc="best", fontsize="small")
    return ax


__all__ = ["Spectrum", "spectrum", "spectrum_of_matrix", "plot_eigenvalues"]
