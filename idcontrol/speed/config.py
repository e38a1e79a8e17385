"""What one speed run measures: :class:`SpeedConfig`, the sections, the same-answer tolerance."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..control import TASKS
from ..envs import PLANTS
from ..errors import ConfigError, check_name
from ..models import IDENTIFIERS

#: the parts of a run, in order
SECTIONS = ("linear", "nmpc", "fit", "benchmark")
#: compared first inputs must agree within this fraction of the input range
SAME_ANSWER_TOL = 1e-2
#: packages whose versions the run records

@dataclass(frozen=True)
class SpeedConfig:
    """What one speed run measures.

    Attributes
    ----------
    tasks : tuple of str
        Task presets (``ic.control.TASKS``); the plant follows from the name.
    sections : tuple of str
        Parts to run, a subset of :data:`SECTIONS`.
    n_states : int
        Closed-loop states per task (the oracle's first ``n_states`` steps).
    repeats : int
        Timed passes over the states of the fast controllers (after one untimed
        warm-up pass); do-mpc gets the same number of passes.
    peer_states : int
        States (evenly spaced, never the cold first one) python-control solves.
    fit_plants : tuple of str
        Plants whose data the identification methods are fitted on.
    fit_methods : tuple of str
        Identification methods timed (``ic.models.IDENTIFIERS``).
    fit_sizes : tuple of int
        Training samples; episodes of 500 samples each (one episode below 500).
    fit_repeats : int
        Fits per method and size; the median is reported.  One untimed fit on a small
        data set first takes each method's one-off imports out of the timing.
    grid : str
        The benchmark grid: ``"default"`` (``default_config()``: the benchmark itself,
        about 15 minutes for both worker counts on 2 cores), ``"smoke"``
        (``default_config(smoke=True)``, about 30 s; too small to show a parallel
        speed-up: the worker processes' start-up, imports and shut-down take about 4 s),
        ``"tiny"`` (what ``--smoke`` uses) or the path of a TOML grid.
    workers : tuple of int
        Worker counts the grid is run with (the first is the baseline).
    seed : int
        Seed of the closed loops and the training data.
    """

    tasks: tuple[str, ...] = ("cart", "pendulum")
    sections: tuple[str, ...] = SECTIONS
    n_states: int = 200
    repeats: int = 3
    peer_states: int = 12
    fit_plants: tuple[str, ...] = ("cart", "pendulum")
    fit_methods: tuple[str, ...] = ("sindyc", "dmdc", "edmdc", "mlp", "residual")
    fit_sizes: tuple[int, ...] = (500, 5000)
    fit_repeats: int = 3
    grid: str = "default"
    workers: tuple[int, ...] = (1, 2)
    seed: int = 0

    def __post_init__(self):
        for name in ("tasks", "sections", "fit_plants", "fit_methods", "fit_sizes", "workers"):
            value = getattr(self, name)
            if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple)) or not value:
                raise ConfigError(f"SpeedConfig.{name}: expected a non-empty list, received {value!r}")
            object.__setattr__(self, name, tuple(value))
        for t in self.tasks:
            check_name("task", t, TASKS)
        for s in self.sections:
            check_name("section", s, SECTIONS)
        for p in self.fit_plants:
            check_name("plant", p, PLANTS)
        for m in self.fit_methods:
            check_name("identifier", m, [k for k in IDENTIFIERS if k != "true"])
        for name, minimum in (("n_states", 2), ("repeats", 1), ("peer_states", 1), ("fit_repeats", 1),
                              ("seed", 0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
                raise ConfigError(f"SpeedConfig.{name}: expected an int >= {minimum}, received {v!r}")
        for name, minimum in (("fit_sizes", 50), ("workers", 1)):
            for v in getattr(self, name):
                if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
                    raise ConfigError(f"SpeedConfig.{name}: expected ints >= {minimum}, received {v!r}")
        if not isinstance(self.grid, str) or not self.grid:
            raise ConfigError(f"SpeedConfig.grid: expected 'smoke', 'default', 'tiny' or a TOML path, "
                              f"received {self.grid!r}")
        if self.grid not in ("smoke", "default", "tiny") and not Path(self.grid).is_file():
            raise ConfigError(f"SpeedConfig.grid: expected 'smoke', 'default', 'tiny' or an existing TOML file, "
                              f"received {self.grid!r}")


#: what ``--smoke`` changes: every code path, a few states, a tiny grid (well under 30 s)
SMOKE = dict(n_states=6, repeats=1, peer_states=1, fit_methods=("dmdc", "sindyc"), fit_plants=("cart",),
             fit_sizes=(100, 300), fit_repeats=1, grid="tiny")

