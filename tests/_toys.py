"""Toys registered by tests/test_extending.py: one identifier and one controller, each in one place."""

from dataclasses import dataclass

import numpy as np

from idcontrol.control.base import Controller, Plan
from idcontrol.models import LinearModel


def fit_toy_lstsq(data, **options):
    """x+ = A x + B u by least squares on all transitions (no masking, no options)."""
    if options:
        raise TypeError(f"fit_toy_lstsq got unknown option(s) {sorted(options)}")
    X, U, Y = data.x[:-1], data.u, data.x[1:]
    theta, *_ = np.linalg.lstsq(np.hstack([X, U]), Y, rcond=None)
    n_x = X.shape[1]
    return LinearModel(theta[:n_x].T, theta[n_x:].T, dt=data.dt)


@dataclass(frozen=True)
class ToyPDOptions:
    kp: float = 1.0
    kd: float = 2.0


class ToyPD(Controller):
    """u = -kp (x0 - x_ref0) - kd x1, saturated by the base class."""

    name = "toy_pd"
    Options = ToyPDOptions

    def _setup(self):
        pass

    def _solve(self, x):
        u = np.array([-self.options.kp * (x[0] - self.task.x_ref[0]) - self.options.kd * x[1]])
        return Plan(u=u[None, :], x=None, status="solved", success=True)


class ToyDirect(ToyPD):
    """The PD law registered as a controller built directly from data (``direct = True``, as DeePC and SPC):
    the report tests mark its rows "direct" by this class attribute alone."""

    name = "toy_direct"
    direct = True
