"""The same-measurement oracle: the true model, measured as the plant measures it, behind an EKF.

A controller on an identified model from output measurements pays for two things: not
measuring the state, and the model.  The full-state oracle (the same controller kind on
the true model, fed the true state) has neither; the **same-measurement oracle** has only
the first: the true model with the plant's own output map (``identify("true",
plant=env)`` on a plant that measures outputs), an extended Kalman filter on it that
measures the same outputs with the same noise, and the same controller kind.  The ratio of
a run's cost to it is what the model costs.

:func:`same_measurement_oracle` runs it with :func:`~idcontrol.closed_loop.run_closed_loop`
on the plant and the task of the run it judges (same seed, start and noise, so the same
measurement noise sequence).
"""

from __future__ import annotations

import numpy as np

from ..control import make_controller
from ..envs.registry import PLANT_SPECS
from ..errors import DataError, as_array
from ..estimation import make_estimator
from ..models import identify
from .loop import run_closed_loop
from .result import ClosedLoopResult

__all__ = ["same_measurement_oracle", "ORACLE_Q_W"]

#: the oracle's process-noise variance per state, relative to the square of the plant's state
#: scale (``PlantSpec.state_scales``, else 1): the model is exact, so the filter trusts it almost
#: entirely and keeps only enough gain to forget its prior
ORACLE_Q_W = 1e-8

#: controller kinds without a form on the true model (a lifted-linear one): their oracle is this kind
_ORACLE_KIND = {"koopman_mpc": "mpc"}


def _measurement_std(env, n_obs: int, extra) -> np.ndarray:
    """The standard deviation of what the controller sees: the plant's own noise and the run's added noise."""
    try:
        own = env.get_wrapper_attr("measurement_noise")
    except AttributeError:
        own = getattr(getattr(env, "unwrapped", env), "measurement_noise", 0.0)
    own = np.broadcast_to(np.asarray(own, dtype=float), (n_obs,))
    extra = np.broadcast_to(as_array("measurement_noise", 0.0 if extra is None else extra), (n_obs,))
    return np.sqrt(own**2 + extra**2)


def same_measurement_oracle(env, task, controller: str = "mpc", n_steps: int = 300, seed: int | None = 0, *,
                            estimator: str = "ekf", controller_options: dict | None = None,
                            estimator_options: dict | None = None, **run_options) -> ClosedLoopResult:
    """Run the same-measurement oracle of a closed loop on ``env`` (module docstring).

    Parameters
    ----------
    env : gymnasium.Env
        An idcontrol plant that measures outputs (``make_env(plant, observe=...)``); on a
        plant that measures its state this is the full-state oracle behind a filter.
    task : Task
        The task of the run it judges (on the state or on the outputs).
    controller : str
        The controller kind of that run; ``"koopman_mpc"`` (no form on the true model)
        is judged against ``"mpc"``.
    n_steps, seed
        As in :func:`~idcontrol.closed_loop.run_closed_loop`.
    estimator : {"ekf", "kf", "mhe"}
        The filter on the true model (default the EKF).
    controller_options, estimator_options : dict, optional
        Options of the controller and the estimator.  By default the estimator's
        measurement noise ``R_v`` is the plant's own plus the run's ``measurement_noise``
        (both known to the experimenter), and its process noise ``Q_w`` is
        :data:`ORACLE_Q_W` times the squared state scales.
    **run_options
        The other options of ``run_closed_loop`` (``x0``, ``measurement_noise``,
        ``disturbance``, ``plant_params``, ...), as in the run judged.

    Returns
    -------
    ClosedLoopResult
        Labelled ``{"oracle": "same-measurement"}``.
    """
    plant = getattr(env, "unwrapped", env)
    if not hasattr(plant, "plant_name"):
        raise DataError(f"same_measurement_oracle: env: expected an idcontrol plant (make_env(..., observe=...)), "
                        f"whose true model is known, received {type(plant).__name__}")
    model = identify("true", plant=env)
    n_obs = int(np.prod(env.observation_space.shape))
    opts = dict(estimator_options or {})
    if "R_v" not in opts:
        opts["R_v"] = np.maximum(_measurement_std(env, n_obs, run_options.get("measurement_noise")), 1e-6) ** 2
    if "Q_w" not in opts:
        spec = PLANT_SPECS.get(plant.plant_name)
        scales = np.ones(model.n_x) if spec is None or spec.state_scales is None else np.asarray(spec.state_scales)
        opts["Q_w"] = ORACLE_Q_W * scales**2
    est = make_estimator(estimator, model, **opts)
    kind = _ORACLE_KIND.get(controller, controller)
    ctrl = make_controller(kind, model, task, **dict(controller_options or {}))
    labels = {**dict(run_options.pop("labels", None) or {}), "oracle": "same-measurement"}
    return run_closed_loop(env, ctrl, task, n_steps=n_steps, seed=seed, estimator=est, labels=labels, **run_options)
