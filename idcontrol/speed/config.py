"""What one speed run measures: :class:`SpeedConfig`, the sections, the same-answer tolerance."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..control import TASKS
from ..envs import PLANTS
from ..errors import ConfigError, check_name
from ..models import IDENTIFIERS

#: the cases of the DeePC section (their definitions: :func:`idcontrol.speed.direct.direct_case`)
DIRECT_CASES = ("cart_tracking", "deepctools_tutorial", "pendulum_tracking")

#: the parts of a run, in order
SECTIONS = ("linear", "nmpc", "deepc", "fit", "benchmark")
#: compared first inputs must agree within this fraction of the input range
SAME_ANSWER_TOL = 1e-2
#: the kinds of states a controller is timed on (each a subset of the closed loop's states)
STATE_KINDS = ("all", "transient", "near target", "bounds active")
#: a state is "near the target" when every component is within this fraction of its scale
NEAR_TARGET = 0.05
#: a bound is "active" in a plan when an input or a state lies within this fraction of its range of it
NEAR_BOUND = 1e-3


@dataclass(frozen=True)
class SpeedConfig:
    """What one speed run measures.

    Attributes
    ----------
    linear_tasks : tuple of str
        Task presets (``ic.control.TASKS``) of the linear MPC section; the plant follows
        from the name.
    nmpc_tasks : tuple of str
        Task presets of the nonlinear MPC section.
    noise : tuple of float
        Measurement noise of the closed loops whose states are solved, as a fraction of
        each state's scale (``Experiment.noise``; 0 = noise-free).  Each level is a
        separate closed loop and a separate set of timed passes.
    sections : tuple of str
        Parts to run, a subset of :data:`SECTIONS`.
    n_states : int
        Closed-loop states per task and noise level (the oracle's first ``n_states``
        steps).
    repeats : int
        Timed passes over the states (after one untimed warm-up pass).  Every pass,
        warm-up included, builds every controller afresh: no solver state (warm start,
        OSQP's adapted step size, do-mpc's last solution) carries over from a pass.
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
        The benchmark grid: ``"default"`` (``default_config()``, the benchmark itself),
        ``"smoke"`` (``default_config(smoke=True)``), ``"tiny"`` (a few LQR cells, for
        the tests) or the path of a TOML grid.
    workers : tuple of int
        Worker counts the grid is run with, each in a fresh process; the last run's
        stored rows give the breakdown of where the grid's time goes.
    mpc_fast : dict or None
        Options of idcontrol's ``"mpc"`` timed as its near-limit variant (for example
        ``{"qp_solver": "daqp"}``); None: found from the options the controller has
        (see :func:`idcontrol.speed.sections.variants`).
    nmpc_fast : dict or None
        Options of idcontrol's ``"nmpc"`` fast mode (a real-time iteration, for example
        ``{"solver": "rti"}``); None: found from the options the controller has.
    seed : int
        Seed of the closed loops and the training data.
    deepc_cases : tuple of str
        Cases of the DeePC section (:data:`~idcontrol.speed.direct.DIRECT_CASES`): idcontrol's
        ``"deepc"`` and deepctools in closed loop side by side.
    deepc_steps : int
        Closed-loop steps of each peer in each DeePC case.
    """

    linear_tasks: tuple[str, ...] = ("cart", "pendulum")
    nmpc_tasks: tuple[str, ...] = ("pendulum", "pendulum_hard")
    noise: tuple[float, ...] = (0.0, 0.01)
    sections: tuple[str, ...] = SECTIONS
    n_states: int = 200
    repeats: int = 3
    fit_plants: tuple[str, ...] = ("cart", "pendulum")
    fit_methods: tuple[str, ...] = ("sindyc", "dmdc", "edmdc", "mlp", "residual")
    fit_sizes: tuple[int, ...] = (500, 5000)
    fit_repeats: int = 3
    grid: str = "default"
    workers: tuple[int, ...] = (2,)
    mpc_fast: dict | None = None
    nmpc_fast: dict | None = None
    seed: int = 0
    deepc_cases: tuple[str, ...] = ("cart_tracking", "deepctools_tutorial", "pendulum_tracking")
    deepc_steps: int = 100

    def __post_init__(self):
        for name in ("linear_tasks", "nmpc_tasks", "noise", "sections", "fit_plants", "fit_methods", "fit_sizes",
                     "workers", "deepc_cases"):
            value = getattr(self, name)
            if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple)) or not value:
                raise ConfigError(f"SpeedConfig.{name}: expected a non-empty list, received {value!r}")
            object.__setattr__(self, name, tuple(value))
        for t in self.linear_tasks + self.nmpc_tasks:
            check_name("task", t, TASKS)
        for s in self.sections:
            check_name("section", s, SECTIONS)
        for c in self.deepc_cases:
            check_name("DeePC case", c, DIRECT_CASES)
        for p in self.fit_plants:
            check_name("plant", p, PLANTS)
        for m in self.fit_methods:
            check_name("identifier", m, [k for k in IDENTIFIERS if k != "true"])
        for v in self.noise:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 <= v < 1:
                raise ConfigError(f"SpeedConfig.noise: expected fractions in [0, 1), received {v!r}")
        object.__setattr__(self, "noise", tuple(float(v) for v in self.noise))
        for name, minimum in (("n_states", 2), ("repeats", 1), ("fit_repeats", 1), ("seed", 0), ("deepc_steps", 2)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
                raise ConfigError(f"SpeedConfig.{name}: expected an int >= {minimum}, received {v!r}")
        for name, minimum in (("fit_sizes", 50), ("workers", 1)):
            for v in getattr(self, name):
                if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
                    raise ConfigError(f"SpeedConfig.{name}: expected ints >= {minimum}, received {v!r}")
        for name in ("mpc_fast", "nmpc_fast"):
            v = getattr(self, name)
            if v is not None and not isinstance(v, dict):
                raise ConfigError(f"SpeedConfig.{name}: expected a dict of controller options or None, "
                                  f"received {v!r}")
        if not isinstance(self.grid, str) or not self.grid:
            raise ConfigError(f"SpeedConfig.grid: expected 'smoke', 'default', 'tiny' or a TOML path, "
                              f"received {self.grid!r}")
        if self.grid not in ("smoke", "default", "tiny") and not Path(self.grid).is_file():
            raise ConfigError(f"SpeedConfig.grid: expected 'smoke', 'default', 'tiny' or an existing TOML file, "
                              f"received {self.grid!r}")


#: what ``--smoke`` changes: every code path, a few states, one pass, the smoke grid
SMOKE = dict(n_states=8, repeats=1, fit_methods=("dmdc", "sindyc"), fit_plants=("cart",), fit_sizes=(100, 300),
             fit_repeats=1, grid="smoke", deepc_cases=("deepctools_tutorial",), deepc_steps=6)
