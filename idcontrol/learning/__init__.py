"""Learning-based control: refine the model from closed-loop data, and design the experiment.

The notes define learning-based control as adapting the controller from data,
*offline* between trials or episodes, or *online* during closed-loop operation, and
system identification as including the design of experiments that make data
informative.  This package does all three:

* :func:`learn_episodic` (:mod:`.episodic`): refit the model on all data so far after
  every episode, rebuild the controller, run the next episode; per-episode models,
  closed-loop results and cost ratios to the oracle.
* :func:`run_online` (:mod:`.online`) with an online model learner (:mod:`.learners`:
  :class:`RecursiveDMDc`, recursive least squares with forgetting;
  :class:`SlidingWindowSINDYc`, periodic refits on a sliding window) and a controller
  updated in place (any of :mod:`idcontrol.control`: ``"mpc"``, the
  :class:`~idcontrol.control.linear_mpc.LinearMPC`, writes new matrices into its
  existing QP; ``"nmpc"`` with ``parametric=True`` has the model's coefficients as
  parameters of its CasADi NLP); :class:`ParameterChange` makes a plant whose
  parameters change mid-run.  The loop itself is :func:`idcontrol.run_closed_loop`
  with its ``model_update=`` and ``reference=`` hooks (``run_online`` sets them and
  records the controller's model at every step); an estimator can be handed to
  ``run_closed_loop`` directly.  :class:`GatedUpdate` wraps any estimator so that a new model reaches the
  controller only when it predicts recent transitions, held back from the
  estimator, better than the model in use (and well in absolute terms, and still
  predicts reference data); otherwise it is rejected, or the gate goes back to the
  initial model when the newest data favours it.  The online result counts the
  decisions (``n_accepted``, ``n_rejected``, ``n_reverted``).
* :func:`design_excitation` (:mod:`.design`): score candidate excitations for a fixed
  data budget and input bound by an informativity criterion (log-determinant of the
  information matrix of the identifier's regression, ...), then
  :func:`evaluate_excitation` judges them in closed loop.

Example::

    import idcontrol as ic
    env = ic.make_env("pendulum")
    out = ic.learn_episodic(env, "sindyc", "nmpc", ic.control.pendulum_hard_task(), n_episodes=4,
                            dither=ic.signals.PRBS(amplitude=0.5, min_hold=3), x0=[0, 0, 0.1, 0])
    out.cost_ratios        # per episode, against NMPC on the true model
"""

from __future__ import annotations

from ..models.parametric import (
                                FixedFamily,
                                LinearFamily,
                                ModelFamily,
                                ParametricModel,
                                SINDyCFamily,
                                as_parametric,
                                family_of,
)
from .design import (
                     Candidate,
                     DesignResult,
                     candidate_grid,
                     design_excitation,
                     evaluate_excitation,
                     informativity_score,
                     regression_matrix,
)
from .episodic import Dithered, EpisodeRecord, EpisodicResult, learn_episodic
from .learners import GateDecision, GatedUpdate, KnownModels, RecursiveDMDc, SlidingWindowSINDYc, prediction_error
from .online import OnlineResult, ParameterChange, ReferenceSchedule, Switched, run_online

__all__ = ["learn_episodic", "EpisodicResult", "EpisodeRecord", "Dithered",
           "run_online", "OnlineResult", "ParameterChange", "ReferenceSchedule", "Switched",
           "RecursiveDMDc", "SlidingWindowSINDYc", "KnownModels", "GatedUpdate", "GateDecision", "prediction_error",
           "ModelFamily", "LinearFamily", "SINDyCFamily", "FixedFamily", "ParametricModel", "as_parametric",
           "family_of",
           "design_excitation", "evaluate_excitation", "DesignResult", "Candidate", "candidate_grid",
           "informativity_score", "regression_matrix"]
