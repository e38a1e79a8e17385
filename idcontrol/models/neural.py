"""The naive deep-learning baseline: ``x_{k+1} = x_k + f_theta(x_k, u_k)``, a small MLP.

scikit-learn's ``MLPRegressor`` learns the state increment from standardised states
and inputs.  Its weights are then exported: the forward pass is written once for
numpy and once for CasADi from ``coefs_``/``intercepts_`` with the same
standardisation, so ``casadi_step`` equals ``predict`` to rounding and an NMPC can
differentiate through the network (``tanh``, the default activation, is smooth).

:class:`StandardizedMLP` is the reusable part (the residual model of
:mod:`idcontrol.models.residual` fits one to its residuals).
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from ..data import as_trajectories, require_informative, stack_transitions
from ..errors import DataError, check_bool, check_name
from .base import Model, options_check, options_from

ACTIVATIONS = ("tanh", "relu", "logistic", "identity")
#: MLPRegressor parameters accepted as options (``seed`` is its ``random_state``).
MLP_OPTIONS = ("hidden_layer_sizes", "activation", "solver", "alpha", "max_iter", "seed", "early_stopping",
               "validation_fraction", "n_iter_no_change", "learning_rate_init", "batch_size", "tol", "max_fun")
MLP_DEFAULTS = {"hidden_layer_sizes": (64, 64), "activation": "tanh", "solver": "lbfgs", "alpha": 1e-4,
                "max_iter": 500, "seed": 0, "early_stopping": False, "validation_fraction": 0.1,
                "n_iter_no_change": 10, "learning_rate_init": 1e-3, "batch_size": "auto", "tol": 1e-6,
                "max_fun": 15000}


@dataclass(frozen=True)
class StandardizedMLP:
    """A fitted MLP ``t = net((z - z_mean) / z_std) * t_std + t_mean``.

    Attributes
    ----------
    weights, biases : tuple of ndarray
        Layer ``i`` maps ``a -> act(a @ weights[i] + biases[i])`` (no activation on the
        last layer), as scikit-learn's ``coefs_`` and ``intercepts_``.
    activation : str
        Hidden-layer activation, one of :data:`ACTIVATIONS`.
    z_mean, z_std : ndarray, shape (n_in,)
        Standardisation of the network input.
    t_mean, t_std : ndarray, shape (n_out,)
        Standardisation of the target.
    """

    weights: tuple
    biases: tuple
    activation: str
    z_mean: np.ndarray
    z_std: np.ndarray
    t_mean: np.ndarray
    t_std: np.ndarray

    def __call__(self, z: np.ndarray) -> np.ndarray:
        """Output for z (N, n_in) -> (N, n_out)."""
        a = (z - self.z_mean) / self.z_std
        act = _NP_ACT[self.activation]
        for i, (W, b) in enumerate(zip(self.weights, self.biases)):
            a = a @ W + b
            if i < len(self.weights) - 1:
                a = act(a)
        return a * self.t_std + self.t_mean

    def casadi(self, z):
        """The same map on a CasADi column ``z`` (n_in, 1) -> (n_out, 1)."""
        import casadi as ca
        a = (z - ca.DM(self.z_mean)) / ca.DM(self.z_std)
        for i, (W, b) in enumerate(zip(self.weights, self.biases)):
            a = ca.mtimes(ca.DM(W.T), a) + ca.DM(b)
            if i < len(self.weights) - 1:
                a = _casadi_act(self.activation, a)
        return a * ca.DM(self.t_std) + ca.DM(self.t_mean)

    @property
    def n_parameters(self) -> int:
        return int(sum(W.size + b.size for W, b in zip(self.weights, self.biases)))


_NP_ACT = {"tanh": np.tanh, "relu": lambda a: np.maximum(a, 0.0),
           "logistic": lambda a: 1.0 / (1.0 + np.exp(-a)), "identity": lambda a: a}


def _casadi_act(name, a):
    import casadi as ca
    if name == "tanh":
        return ca.tanh(a)
    if name == "relu":
        return ca.fmax(a, 0.0)
    if name == "logistic":
        return 1.0 / (1.0 + ca.exp(-a))
    return a


def _std(a):
    s = a.std(axis=0)
    # A constant column carries no information; dividing by 1 keeps it finite.
    return np.where(s > 1e-12 * np.maximum(1.0, np.abs(a).max(axis=0)), s, 1.0)


def validate_mlp_options(where: str, opts: dict) -> dict:
    """Check MLP options (already merged with :data:`MLP_DEFAULTS`); returns a clean copy."""
    opts = dict(opts)
    sizes = opts["hidden_layer_sizes"]
    if isinstance(sizes, (int, np.integer)) and not isinstance(sizes, bool):
        sizes = (int(sizes),)
    if not (isinstance(sizes, (tuple, list)) and sizes and
            all(isinstance(n, (int, np.integer)) and not isinstance(n, bool) and n >= 1 for n in sizes)):
        raise DataError(f"{where}: hidden_layer_sizes: expected a tuple of positive ints such as (64, 64), "
                        f"received {opts['hidden_layer_sizes']!r}")
    opts["hidden_layer_sizes"] = tuple(int(n) for n in sizes)
    check_name("MLP activation", opts["activation"], ACTIVATIONS)
    check_name("MLP solver", opts["solver"], ("lbfgs", "adam", "sgd"))
    for name in ("alpha", "tol", "learning_rate_init", "validation_fraction"):
        v = opts[name]
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) or not np.isfinite(v) or v < 0:
            raise DataError(f"{where}: {name}: expected a finite number >= 0, received {v!r}")
    for name in ("max_iter", "n_iter_no_change", "max_fun"):
        v = opts[name]
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise DataError(f"{where}: {name}: expected an int >= 1, received {v!r}")
    seed = opts["seed"]
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer))):
        raise DataError(f"{where}: seed: expected an int or None, received {seed!r}")
    if not isinstance(opts["early_stopping"], (bool, np.bool_)):
        raise DataError(f"{where}: early_stopping: expected True or False, received {opts['early_stopping']!r}")
    return opts


def fit_standardized_mlp(Z: np.ndarray, T: np.ndarray, opts: dict) -> tuple[StandardizedMLP, dict]:
    """Fit ``T ~ net(Z)`` with inputs and targets standardised; returns the network and fit info."""
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.neural_network import MLPRegressor

    z_mean, z_std = Z.mean(axis=0), _std(Z)
    t_mean, t_std = T.mean(axis=0), _std(T)
    reg = MLPRegressor(hidden_layer_sizes=opts["hidden_layer_sizes"], activation=opts["activation"],
                       solver=opts["solver"], alpha=opts["alpha"], max_iter=opts["max_iter"],
                       random_state=opts["seed"], early_stopping=opts["early_stopping"],
                       validation_fraction=opts["validation_fraction"], n_iter_no_change=opts["n_iter_no_change"],
                       learning_rate_init=opts["learning_rate_init"], batch_size=opts["batch_size"],
                       tol=opts["tol"], max_fun=opts["max_fun"])
    from threadpoolctl import threadpool_limits
    # One BLAS thread: these matrices are small, so threads only add overhead (5x slower
    # on a busy 2-core machine), and the summation order -- hence the fitted weights --
    # would otherwise depend on the machine's core count.
    with warnings.catch_warnings(record=True) as caught, threadpool_limits(limits=1, user_api="blas"):
        # Running out of iterations is normal for a baseline; it is reported in info.
        warnings.simplefilter("always", ConvergenceWarning)
        reg.fit((Z - z_mean) / z_std, (T - t_mean) / t_std)
    converged = not any(issubclass(w.category, ConvergenceWarning) for w in caught)
    net = StandardizedMLP(tuple(np.array(W, dtype=float) for W in reg.coefs_),
                          tuple(np.array(b, dtype=float) for b in reg.intercepts_),
                          opts["activation"], z_mean, z_std, t_mean, t_std)
    info = {"n_iter": int(reg.n_iter_), "converged": converged, "loss": float(reg.loss_),
            "n_parameters": net.n_parameters}
    return net, info


class MLPModel(Model):
    """``x_{k+1} = x_k + net([x_k, u_k])`` with a standardised MLP ``net``.

    Attributes
    ----------
    net : StandardizedMLP
        The fitted network (weights, activation, standardisation).
    """

    name = "mlp"

    def __init__(self, net: StandardizedMLP, **kwargs):
        super().__init__(**kwargs)
        self.net = net

    def _predict(self, x, u):
        return x + self.net(np.hstack([x, u]))

    def _casadi_expr(self, x, u):
        import casadi as ca
        return x + self.net.casadi(ca.vertcat(x, u))

    def equations(self) -> str:
        sizes = " -> ".join(str(W.shape[0]) for W in self.net.weights) + f" -> {self.net.weights[-1].shape[1]}"
        return (f"x[k+1] = x[k] + MLP([x[k], u[k]]): layers {sizes}, activation {self.net.activation}, "
                f"{self.net.n_parameters} parameters")


@dataclass(frozen=True)
class MLPOptions:
    """Options of ``identify("mlp")`` (see :func:`fit_mlp` for their meaning).

    The fields are :data:`MLP_OPTIONS` (the ``MLPRegressor`` parameters, defaults
    :data:`MLP_DEFAULTS`) and ``keep_clipped``; validated on construction.
    """

    where: ClassVar[str] = "identify('mlp')"

    hidden_layer_sizes: Any = MLP_DEFAULTS["hidden_layer_sizes"]
    activation: str = MLP_DEFAULTS["activation"]
    solver: str = MLP_DEFAULTS["solver"]
    alpha: float = MLP_DEFAULTS["alpha"]
    max_iter: int = MLP_DEFAULTS["max_iter"]
    seed: int | None = MLP_DEFAULTS["seed"]
    early_stopping: bool = MLP_DEFAULTS["early_stopping"]
    validation_fraction: float = MLP_DEFAULTS["validation_fraction"]
    n_iter_no_change: int = MLP_DEFAULTS["n_iter_no_change"]
    learning_rate_init: float = MLP_DEFAULTS["learning_rate_init"]
    batch_size: Any = MLP_DEFAULTS["batch_size"]
    tol: float = MLP_DEFAULTS["tol"]
    max_fun: int = MLP_DEFAULTS["max_fun"]
    keep_clipped: bool = False

    def __post_init__(self):
        check_bool(self.where, "keep_clipped", self.keep_clipped, error=DataError)
        clean = validate_mlp_options(self.where, {name: getattr(self, name) for name in MLP_OPTIONS})
        for name, value in clean.items():
            object.__setattr__(self, name, value)


def fit_mlp(data, **options) -> MLPModel:
    """Identify the MLP baseline (``identify("mlp", data, **options)``).

    Parameters
    ----------
    data : Trajectory or list of Trajectory
        Transitions flagged ``clipped`` are left out unless ``keep_clipped``.
    hidden_layer_sizes : tuple of int, default (64, 64)
    activation : {"tanh", "relu", "logistic", "identity"}, default "tanh"
        ``tanh`` is smooth, so the CasADi derivatives an NMPC uses are meaningful.
    solver : {"lbfgs", "adam", "sgd"}, default "lbfgs"
        L-BFGS suits the small, noise-free data sets of system identification (full
        batch, deterministic); ``adam`` with ``early_stopping`` for large ones.
    alpha : float, default 1e-4
        L2 penalty on the weights (standardised units).
    max_iter : int, default 500
    seed : int or None, default 0
        ``random_state`` of the weight initialisation (and of the data shuffling).
    early_stopping, validation_fraction, n_iter_no_change, learning_rate_init,
    batch_size, tol, max_fun
        Passed to ``sklearn.neural_network.MLPRegressor``.
    keep_clipped : bool, default False

    Returns
    -------
    MLPModel
        ``info`` has ``n_iter``, ``converged``, ``loss``, ``n_parameters``.
    """
    mlp_options = options_from(MLPOptions, options)
    t0 = time.perf_counter()
    keep_clipped = mlp_options.keep_clipped
    opts = {name: getattr(mlp_options, name) for name in MLP_OPTIONS}
    trajs = as_trajectories(data)
    require_informative(trajs, "identify('mlp')")
    X, U, Y = stack_transitions(trajs, keep_clipped)
    n_min = 2 * (trajs[0].n_x + trajs[0].n_u)
    if X.shape[0] < n_min:
        raise DataError(f"identify('mlp'): expected at least {n_min} usable transitions, received {X.shape[0]}")
    net, info = fit_standardized_mlp(np.hstack([X, U]), Y - X, opts)
    first = trajs[0]
    model = MLPModel(net, dt=first.dt, n_x=first.n_x, n_u=first.n_u, state_names=first.state_names,
                     input_names=first.input_names,
                     info={**info, "n_transitions": int(X.shape[0]), "options": opts})
    model.fit_time = time.perf_counter() - t0
    return model


fit_mlp.check_options = options_check(MLPOptions)   # its options checked without data


__all__ = ["fit_mlp", "MLPModel", "MLPOptions", "StandardizedMLP", "fit_standardized_mlp", "validate_mlp_options",
           "MLP_DEFAULTS", "MLP_OPTIONS", "ACTIVATIONS"]
