"""idcontrol: controllers from identified models, judged in closed loop on the true plant.

The public names are re-exported here and resolved lazily (PEP 562), so that
``import idcontrol`` stays fast and the cart/SINDYc path never imports torch.

>>> import idcontrol as ic
>>> env = ic.make_env("cart")
>>> traj = ic.collect(env, ic.signals.PRBS(amplitude=10.0), n_steps=500, seed=0)
>>> model = ic.identify("dmdc", traj)
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

# public name -> module that defines it
_EXPORTS = {
    "make_env": "envs",
    "Trajectory": "data", "collect": "data", "informativity": "data", "train_val_split": "data",
    "identify": "models", "Model": "models", "LinearModel": "models", "LiftedLinearModel": "models",
    "IDENTIFIERS": "models", "EnsembleModel": "models",
    "evaluate_model": "evaluation", "ModelScores": "evaluation", "plot_simulation": "evaluation",
    "calibration": "evaluation", "Calibration": "evaluation",
    "spectrum": "models.spectra", "plot_eigenvalues": "models.spectra",
    "Task": "control", "make_controller": "control", "CONTROLLERS": "control",
    "run_closed_loop": "closed_loop", "ClosedLoopResult": "closed_loop",
    "learn_episodic": "learning",
    "make_estimator": "estimation", "ESTIMATORS": "estimation",
}
_SUBMODULES = {"signals", "envs", "data", "models", "evaluation", "control", "closed_loop", "plotting",
               "errors", "benchmark", "report", "scenarios", "learning", "config", "experiment",
               "estimation", "verdict"}

# Registering the Gymnasium ids needs only the (light) envs module.
from . import envs as envs  # noqa: E402
from .envs import make_env as make_env  # noqa: E402
from .errors import ConfigError as ConfigError  # noqa: E402  (re-exported: the public exceptions)
from .errors import DataError as DataError  # noqa: E402
from .errors import IdcontrolError as IdcontrolError  # noqa: E402
from .errors import IncompatibleError as IncompatibleError  # noqa: E402
from .errors import ModelError as ModelError  # noqa: E402
from .errors import OptionError as OptionError  # noqa: E402
from .errors import ShapeError as ShapeError  # noqa: E402
from .errors import UnknownNameError as UnknownNameError  # noqa: E402


def __getattr__(name):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)
        globals()[name] = value
        return value
    if name in _SUBMODULES:
        mod = importlib.import_module(f"{__name__}.{name}")
        globals()[name] = mod
        return mod
    raise AttributeError(f"module 'idcontrol' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS) | _SUBMODULES)


__all__ = sorted(set(_EXPORTS) | {"make_env", "signals", "IdcontrolError", "DataError", "ShapeError",
                                  "UnknownNameError", "OptionError", "ConfigError", "IncompatibleError",
                                  "ModelError"})
