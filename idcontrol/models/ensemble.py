"""Ensembles of identified models: what the data leaves unknown about a model, from the data itself.

``identify(name, data, ensemble=K)`` fits the nominal model on all the data, as without
``ensemble``, and ``K`` members of the same method and options on resamples of it:

* **several trajectories, at least K of them** -- each member is fitted on as many
  trajectories drawn with replacement (the bootstrap over episodes);
* **fewer trajectories than K** (one long record, say) -- the trajectories are cut into
  contiguous segments of ``ensemble_block_length`` transitions (default: the longest that
  gives at least K segments), and each member is fitted on as many segments drawn with
  replacement (a block bootstrap: the correlation of neighbouring samples, which the
  derivative stencils and the noise leave in the data, survives inside each segment, and no
  transition joins two segments);
* ``ensemble_method="bagging"`` or ``"library"`` (SINDYc only): pysindy's
  ``EnsembleOptimizer`` around STLSQ at the nominal model's threshold, bagging the
  regression rows (E-SINDy, Fasel et al. 2022) or dropping one library term per member.

The result is an :class:`EnsembleModel`: its predictions, Jacobians and CasADi step are the
nominal model's, so an ordinary controller treats it as the plain model, and its
``members`` are K models of the nominal's class and sizes, each with its own
``casadi_step()`` and residual covariance (on the whole training set), what a multistage
NMPC uses as scenarios.  :func:`~idcontrol.models.uncertainty.propagate` turns their spread
into a covariance along a plan.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from ..data import as_trajectories
from ..errors import DataError, IdcontrolError, IncompatibleError, ShapeError, check_choice
from .base import Model, attach_residual_covariances
from .sindyc import fit_sindyc_members

__all__ = ["EnsembleModel", "EnsembleOptions", "ENSEMBLE_METHODS", "MIN_SEGMENT"]

#: ``ensemble_method`` values; "bagging" and "library" are pysindy's and apply to SINDYc only
ENSEMBLE_METHODS = ("bootstrap", "bagging", "library")
#: the shortest segment of the block bootstrap, transitions: a finite-difference stencil, a
#: validation window and a regression row or two must fit in it
MIN_SEGMENT = 5


class EnsembleModel(Model):
    """A nominal model and K members of its class fitted on resamples of its data.

    Everything a controller asks of a model -- ``predict``, ``simulate``, ``linearize``,
    ``casadi_step``, ``steady_state`` and the attributes of the nominal's class (``A``,
    ``B``, ``C``, ``lift``, ...) -- is the nominal model's.

    Parameters
    ----------
    nominal : Model
        The model fitted on all the data.
    members : sequence of Model
        At least 2, each of the nominal's class with its ``n_x``, ``n_u``, ``dt`` (and
        ``n_z`` for a lifted model).
    info : dict, optional
        How the members were made (``identify`` records the method, the resampling, the
        seed).

    Raises
    ------
    DataError
        Fewer than 2 members.
    IncompatibleError
        A member of another class than the nominal.
    ShapeError
        A member of other sizes than the nominal.
    """

    def __init__(self, nominal: Model, members, *, info: dict[str, Any] | None = None, fit_time: float | None = None):
        members = tuple(members)
        where = f"EnsembleModel({nominal.name!r})"
        if len(members) < 2:
            raise DataError(f"{where}: expected at least 2 members (an ensemble of one has no spread), "
                            f"received {len(members)}")
        for j, m in enumerate(members):
            if type(m) is not type(nominal):
                raise IncompatibleError(f"{where}: member {j}: expected a {type(nominal).__name__} like the nominal "
                                        f"model, received {type(m).__name__}")
            want, got = _sizes(nominal), _sizes(m)
            if got != want:
                raise ShapeError(f"{where}: member {j}: expected the nominal model's sizes "
                                 f"{_describe(want)}, received {_describe(got)}")
        super().__init__(dt=nominal.dt, n_x=nominal.n_x, n_u=nominal.n_u, state_names=nominal.state_names,
                         input_names=nominal.input_names,
                         fit_time=nominal.fit_time if fit_time is None else fit_time,
                         info={**nominal.info, "ensemble": dict(info or {})})
        self.nominal = nominal
        self.members = members
        self.name = nominal.name
        self.is_linear = nominal.is_linear

    def __getattr__(self, name):
        # Only reached for attributes the ensemble does not have itself: those of the nominal's
        # class (A, B, C, lift, coefficients_, ...).
        if name.startswith("__") or "nominal" not in self.__dict__:
            raise AttributeError(name)
        return getattr(self.__dict__["nominal"], name)

    @property
    def size(self) -> int:
        """Number of members, K."""
        return len(self.members)

    @property
    def residual_covariance(self):
        """The nominal model's one-step error covariance (n_x, n_x)."""
        return self.nominal.residual_covariance

    @residual_covariance.setter
    def residual_covariance(self, value):
        self.nominal.residual_covariance = value

    def _predict(self, x, u):
        return self.nominal._predict(x, u)

    def _casadi_expr(self, x, u):
        return self.nominal._casadi_expr(x, u)

    def _jacobians(self, x_eq, u_eq):
        return self.nominal._jacobians(x_eq, u_eq)

    def predict(self, x, u):
        return self.nominal.predict(x, u)

    def simulate(self, x0, u_seq):
        return self.nominal.simulate(x0, u_seq)

    def linearize(self, x_eq, u_eq):
        return self.nominal.linearize(x_eq, u_eq)

    def casadi_step(self):
        return self.nominal.casadi_step()

    def steady_state(self, x_ref, u_ref=None, *, selector=None):
        return self.nominal.steady_state(x_ref, u_ref, selector=selector)

    def equations(self) -> str:
        how = self.info["ensemble"].get("method", "")
        return f"{self.nominal.equations()}\n(ensemble of {self.size} members{': ' + how if how else ''})"

    def __repr__(self) -> str:
        return (f"<EnsembleModel of {self.size} {type(self.nominal).__name__} {self.name!r} n_x={self.n_x} "
                f"n_u={self.n_u}>")


def _sizes(model) -> tuple:
    n_z = np.shape(getattr(model, "A", ()))[:1] if hasattr(model, "lift") else ()
    return (model.n_x, model.n_u, float(model.dt)) + tuple(n_z)


def _describe(sizes) -> str:
    names = ("n_x", "n_u", "dt", "n_z")
    return ", ".join(f"{n}={v:g}" if isinstance(v, float) else f"{n}={v}" for n, v in zip(names, sizes))


# --- identify(..., ensemble=K) ------------------------------------------------------------------------

@dataclass(frozen=True)
class EnsembleOptions:
    """The ensemble keywords of :func:`~idcontrol.models.identify`.

    Attributes
    ----------
    size : int
        ``ensemble=``: members, K >= 2.
    seed : int or None
        ``ensemble_seed=`` (default 0): seeds the resampling; same seed, same members.
    method : {"bootstrap", "bagging", "library"}
        ``ensemble_method=`` (default "bootstrap", every identifier): resample trajectories
        or contiguous segments and refit.  "bagging" / "library" (SINDYc only): pysindy's
        ``EnsembleOptimizer`` bagging the regression rows / dropping one library term per member.
    block_length : int or None
        ``ensemble_block_length=``: transitions per segment of the block bootstrap (>=
        :data:`MIN_SEGMENT`); default the longest giving at least K segments.
    where : str
        The caller's name in error messages.
    """

    #: identify's keyword -> field
    KEYWORDS: ClassVar[dict[str, str]] = {"ensemble": "size", "ensemble_seed": "seed", "ensemble_method": "method",
                                          "ensemble_block_length": "block_length"}

    size: int
    seed: int | None = 0
    method: str = "bootstrap"
    block_length: int | None = None
    where: str = "identify"

    def __post_init__(self):
        where = self.where
        k = self.size
        if isinstance(k, (bool, np.bool_)) or not isinstance(k, (int, np.integer)) or k < 2:
            raise DataError(f"{where}: ensemble: expected an int >= 2 members (an ensemble of one model has no "
                            f"spread; leave ensemble= out for the plain model), received {k!r}")
        if self.seed is not None and (isinstance(self.seed, (bool, np.bool_))
                                      or not isinstance(self.seed, (int, np.integer)) or self.seed < 0):
            raise DataError(f"{where}: ensemble_seed: expected an int >= 0 or None, received {self.seed!r}")
        check_choice(where, "ensemble_method", self.method, ENSEMBLE_METHODS, error=DataError)
        L = self.block_length
        if L is not None and (isinstance(L, (bool, np.bool_)) or not isinstance(L, (int, np.integer))
                              or L < MIN_SEGMENT):
            raise DataError(f"{where}: ensemble_block_length: expected an int >= {MIN_SEGMENT} transitions, "
                            f"received {L!r}")

    @classmethod
    def pop_from(cls, options: dict, where: str = "identify") -> "EnsembleOptions | None":
        """Take the ensemble keywords out of identify's ``options``; None without ``ensemble=``."""
        given = {field: options.pop(key) for key, field in cls.KEYWORDS.items() if key in options}
        if given.get("size") is None:
            extra = sorted(k for k, f in cls.KEYWORDS.items() if f in given and f != "size")
            if extra:
                raise IncompatibleError(f"{where}: {', '.join(extra)} only with ensemble=K, received no ensemble=")
            return None
        return cls(**given, where=where)


def fit_ensemble(name: str, fit, nominal: Model, data, options: dict, ens: EnsembleOptions) -> EnsembleModel:
    """The :class:`EnsembleModel` of ``nominal`` (fitted on ``data`` by ``fit(data, **options)``).

    Members are fitted by the same ``fit`` and ``options`` on resamples of ``data``
    (``ens.method="bootstrap"``), or by pysindy's ensembling (``"bagging"``, ``"library"``,
    SINDYc only); each gets its residual covariance on the whole ``data``.
    """
    where = f"identify({name!r}, ensemble={ens.size})"
    t0 = time.perf_counter()
    if data is None:
        raise DataError(f"{where}: expected data to resample, received None (an oracle built from plant= has "
                        "nothing to bootstrap)")
    trajs = as_trajectories(data)
    rng = np.random.default_rng(ens.seed)
    if ens.method != "bootstrap":
        if name != "sindyc":
            raise IncompatibleError(f"{where}: ensemble_method={ens.method!r} is pysindy's ensembling and applies to "
                                    f"'sindyc' only, received {name!r}; use ensemble_method='bootstrap'")
        members = fit_sindyc_members(nominal, trajs, options, ens.size, int(rng.integers(2**31 - 1)),
                                     library=ens.method == "library")
        info = {"method": ens.method, "seed": ens.seed, "source": "pysindy EnsembleOptimizer"}
    else:
        resamples, info = _resamples(where, trajs, ens, rng)
        members = []
        for j, sample in enumerate(resamples):
            try:
                members.append(fit(sample, **options))
            except IdcontrolError as exc:
                raise DataError(f"{where}: member {j} could not be fitted on its resample "
                                f"({info['description']}): {exc}; expected fewer members or more data") from None
    for m in members:
        attach_residual_covariances(m, trajs)
    fit_time = nominal.fit_time + time.perf_counter() - t0
    return EnsembleModel(nominal, members, info={**info, "size": ens.size}, fit_time=fit_time)


def _resamples(where, trajs, ens, rng):
    """K resampled data sets (lists of Trajectory) and a description of the resampling."""
    K = ens.size
    if len(trajs) >= K and ens.block_length is None:
        n = len(trajs)
        samples = [[trajs[i] for i in rng.integers(0, n, n)] for _ in range(K)]
        return samples, {"method": "bootstrap", "n_units": n, "seed": ens.seed,
                         "description": f"{n} trajectories"}
    total = sum(tr.n_steps for tr in trajs)
    L = ens.block_length if ens.block_length is not None else _default_block_length(trajs, K)
    if L < MIN_SEGMENT:
        raise DataError(f"{where}: the data ({total} transitions in {_n(len(trajs), 'trajectory')}) cuts into "
                        f"segments of {L} transitions for {K} members, shorter than the {MIN_SEGMENT} a segment needs; "
                        "expected fewer members or more data")
    blocks = []
    for tr in trajs:
        n = tr.n_steps // L
        for b in range(n):
            blocks.append(tr.segment(b * L, (b + 1) * L if b < n - 1 else tr.n_steps))
    if len(blocks) < K:
        raise DataError(f"{where}: expected at least {K} segments of {L} transitions (one per member), received "
                        f"{len(blocks)} from {total} transitions in {_n(len(trajs), 'trajectory')}; expected fewer "
                        "members, a shorter ensemble_block_length or more data")
    n = len(blocks)
    samples = [[blocks[i] for i in rng.integers(0, n, n)] for _ in range(K)]
    return samples, {"method": "block bootstrap", "n_units": n, "block_length": int(L),
                     "seed": ens.seed, "description": f"{n} segments of {L} transitions"}


def _n(count: int, noun: str) -> str:
    return f"{count} {noun}" if count == 1 else f"{count} {noun[:-1]}ies" if noun.endswith("y") else f"{count} {noun}s"


def _default_block_length(trajs, K) -> int:
    """The longest segment length that cuts the trajectories into at least K segments."""
    L = sum(tr.n_steps for tr in trajs) // K
    while L >= MIN_SEGMENT and sum(tr.n_steps // L for tr in trajs) < K:
        L -= 1
    return L
