"""The gate on online model updates (:class:`idcontrol.learning.GatedUpdate`).

The k-step prediction error against a hand computation; the gate on a linear plant
(a corrupted candidate is rejected, a better one accepted, a candidate that is only
less wrong or that diverges on the reference data is rejected, a model the newest
data shows to be worse than the initial one is reverted); the held-back window is
never fed to the learner; the counts reach the online result; and in closed loop the
gate keeps out the updates that make an ungated run worse.
"""

from __future__ import annotations

import tomllib
import warnings
from pathlib import Path

import numpy as np
import pytest

import idcontrol as ic
from idcontrol.config import from_mapping
from idcontrol.control.linear_mpc import LinearMPC
from idcontrol.errors import ConfigError, DataError
from idcontrol.learning import (
    GateDecision,
    GatedUpdate,
    LinearFamily,
    ParameterChange,
    ParametricModel,
    RecursiveDMDc,
    as_parametric,
    prediction_error,
    run_online,
)

ROOT = Path(__file__).resolve().parents[1]

A_TRUE = np.array([[0.95, 0.10], [-0.10, 0.90]])
B_TRUE = np.array([[0.0], [0.10]])


def _linear(A, B):
    return ParametricModel(LinearFamily(2, 1, dt=0.1), np.hstack([A, B]).reshape(-1))


def _transitions(A, B, n, seed, x0=(0.5, -0.2)):
    """A run of ``n`` contiguous transitions of ``x+ = A x + B u`` with random inputs."""
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(n, 1))
    x = np.zeros((n + 1, 2))
    x[0] = x0
    for k in range(n):
        x[k + 1] = A @ x[k] + B @ u[k]
    return x[:-1], u, x[1:]


class Scripted:
    """A learner that proposes the given model every ``every`` transitions (and counts what it was fed)."""

    def __init__(self, initial, proposals, every=5):
        self.model, self._proposals, self.every = initial, list(proposals), every
        self.fed = []

    def update(self, x, u, x_next):
        self.fed.append(np.array(x))
        if len(self.fed) % self.every or not self._proposals:
            return False
        self.model = self._proposals[0] if len(self._proposals) == 1 else self._proposals.pop(0)
        return True


def _feed(gate, x, u, x_next):
    return [gate.update(*t) for t in zip(x, u, x_next)]


# --- the k-step prediction error -------------------------------------------------------------------------

def test_prediction_error_is_the_mean_k_step_squared_error():
    x, u, xn = _transitions(A_TRUE, B_TRUE, 12, 0)
    wrong = A_TRUE + np.array([[0.0, 0.0], [0.05, 0.0]])
    w = np.array([1.0, 4.0])
    h = 3
    by_hand = []
    for i in range(12 - h + 1):
        xi = x[i]
        for j in range(h):
            xi = wrong @ xi + B_TRUE @ u[i + j]
            by_hand.append(np.mean(w * (xi - xn[i + j]) ** 2))
    assert prediction_error(_linear(wrong, B_TRUE), x, u, xn, h, w) == pytest.approx(np.mean(by_hand), rel=1e-12)
    assert prediction_error(_linear(A_TRUE, B_TRUE), x, u, xn, h, w) == pytest.approx(0.0, abs=1e-28)
    # the default weights: inverse variance of each state over the data
    assert prediction_error(_linear(wrong, B_TRUE), x, u, xn, h) == pytest.approx(
        prediction_error(_linear(wrong, B_TRUE), x, u, xn, h, 1.0 / np.var(xn, axis=0)), rel=1e-12)


def test_prediction_error_chains_only_contiguous_transitions_and_reports_divergence():
    x1, u1, xn1 = _transitions(A_TRUE, B_TRUE, 6, 1)
    x2, u2, xn2 = _transitions(A_TRUE, B_TRUE, 6, 2, x0=(3.0, 3.0))
    x, u, xn = np.vstack([x1, x2]), np.vstack([u1, u2]), np.vstack([xn1, xn2])
    # a chain across the break would start from x1's end and be compared with x2's: with the
    # break honoured, the true model is exact
    assert prediction_error(_linear(A_TRUE, B_TRUE), x, u, xn, 4) == pytest.approx(0.0, abs=1e-28)
    assert prediction_error(_linear(A_TRUE, B_TRUE), x, u, xn, 7) == np.inf      # no chain that long
    exploding = _linear(1e200 * np.eye(2), B_TRUE)
    assert prediction_error(exploding, x1, u1, xn1, 3) == np.inf
    # at most max_starts starts, evenly spaced: the first and last start are kept
    xl, ul, xnl = _transitions(A_TRUE, B_TRUE, 40, 9)
    wrong = _linear(A_TRUE + 0.02, B_TRUE)
    sub = prediction_error(wrong, xl, ul, xnl, 2, [1.0, 1.0], max_starts=2)
    ends = np.r_[0, 38]
    assert sub == pytest.approx(np.mean([prediction_error(wrong, xl[i:i + 2], ul[i:i + 2], xnl[i:i + 2], 2,
                                                          [1.0, 1.0]) for i in ends]), rel=1e-12)


# --- the gate on a linear plant ------------------------------------------------------------------------

def test_gate_rejects_a_corrupted_update_and_accepts_a_better_one():
    x, u, xn = _transitions(A_TRUE, B_TRUE, 60, 3)
    good = _linear(A_TRUE, B_TRUE)
    corrupted = _linear(A_TRUE, -B_TRUE)                      # the input's sign flipped
    # the model in use is good; the learner proposes the corrupted one: never handed on
    gate = GatedUpdate(Scripted(good, [corrupted]), holdout=20, horizon=5, margin=0.1)
    assert not any(_feed(gate, x, u, xn))
    assert gate.model is good and gate.n_rejected > 0 and gate.n_accepted == 0 and gate.n_reverted == 0
    d = gate.decisions[0]
    assert d.outcome == "rejected" and d.error_candidate > d.error_current == pytest.approx(0.0, abs=1e-25)
    # the model in use is off (but usable); the learner proposes the true one: accepted at its first judgement
    off = _linear(A_TRUE + np.array([[0.0, 0.0], [0.03, 0.0]]), B_TRUE)
    gate = GatedUpdate(Scripted(off, [good]), holdout=20, horizon=5, margin=0.1, tolerance=10.0)
    changed = _feed(gate, x, u, xn)
    assert gate.model is good and gate.decisions[0].accepted and changed.index(True) == 20 + 5 - 1
    assert all(not d.changed for d in gate.decisions[1:])     # the same model again: no change


def test_gate_holds_the_newest_transitions_back_from_the_learner():
    x, u, xn = _transitions(A_TRUE, B_TRUE, 30, 4)
    learner = Scripted(_linear(A_TRUE, B_TRUE), [], every=1)
    gate = GatedUpdate(learner, holdout=12, horizon=4)
    _feed(gate, x, u, xn)
    assert len(learner.fed) == 30 - 12
    np.testing.assert_array_equal(np.array(learner.fed), x[:18])
    hx, hu, hxn = gate.held_back()
    np.testing.assert_array_equal(hx, x[18:])
    np.testing.assert_array_equal(hxn, xn[18:])
    # with a real learner: recursive least squares has seen exactly the transitions that left the window
    rls = RecursiveDMDc(_linear(A_TRUE, B_TRUE), forgetting=1.0, P0=10.0)
    gate = GatedUpdate(rls, holdout=12, horizon=4)
    _feed(gate, x, u, xn)
    assert rls.n_updates == 18 and len(gate.decisions) == 18 - 0


def test_gate_refuses_a_candidate_that_is_only_less_wrong():
    x, u, xn = _transitions(A_TRUE, B_TRUE, 60, 5)
    bad = _linear(A_TRUE, -B_TRUE)
    less_bad = _linear(A_TRUE, -0.5 * B_TRUE)
    with_tol = GatedUpdate(Scripted(bad, [less_bad]), holdout=20, horizon=5, margin=0.1)
    _feed(with_tol, x, u, xn)
    d = with_tol.decisions[0]
    assert d.error_candidate < 0.9 * d.error_current and d.error_candidate > with_tol.tolerance
    assert d.outcome == "rejected" and with_tol.model is bad
    loose = GatedUpdate(Scripted(bad, [less_bad]), holdout=20, horizon=5, margin=0.1, tolerance=1e6)
    _feed(loose, x, u, xn)
    assert loose.decisions[0].accepted and loose.model is less_bad


def _unexcited_second_state(a1, n, seed):
    """Transitions of ``x1+ = a1 x1 + 0.1 u``, ``x2+ = 0.95 x2`` with x2 at rest, and a rich run moving x2."""
    A, B = np.array([[a1, 0.0], [0.0, 0.95]]), np.array([[0.1], [0.0]])
    x, u, xn = _transitions(A, B, n, seed, x0=(0.5, 0.0))
    xr = np.zeros((41, 2))
    xr[0] = (0.5, 1.0)
    for k in range(40):
        xr[k + 1] = A @ xr[k]
    return (x, u, xn), ic.Trajectory(x=xr, u=np.zeros((40, 1)), dt=0.1), A, B


def test_gate_refuses_a_candidate_that_diverges_on_the_reference_data():
    # held-back data in which the second state never moves: a candidate unstable in it predicts
    # that data exactly, and the well-excited reference data shows what it is
    (x, u, xn), rich, A, B = _unexcited_second_state(0.9, 60, 6)
    initial = _linear(np.array([[0.8, 0.0], [0.0, 0.95]]), B)
    unstable = _linear(np.array([[0.9, 0.0], [0.0, 1.3]]), B)
    gate = GatedUpdate(Scripted(initial, [unstable]), holdout=20, horizon=10, reference=rich)
    _feed(gate, x, u, xn)
    d = gate.decisions[0]
    assert d.error_candidate < 1e-20 < d.error_current                # it does predict the held-back data
    assert d.error_reference > gate.tolerance and d.outcome == "rejected" and gate.model is initial
    without = GatedUpdate(Scripted(initial, [unstable]), holdout=20, horizon=10)
    _feed(without, x, u, xn)
    assert without.model is unstable and np.isnan(without.decisions[0].error_reference)


def test_gate_reverts_when_the_candidate_that_fits_best_fails_the_reference_test():
    # the initial model is plant P0's; the plant is P1 for a while (its model is accepted), then P0
    # again, where the learner's candidate fits as well as the initial model but is unstable in the
    # unexcited state: the gate goes back to the initial model rather than keep P1's
    (x1, u1, xn1), _, A1, B = _unexcited_second_state(0.8, 40, 7)
    (x0, u0, xn0), rich, A0, _ = _unexcited_second_state(0.9, 60, 8)
    initial, model_p1 = _linear(A0, B), _linear(A1, B)
    unstable = _linear(np.array([[0.9, 0.0], [0.0, 1.3]]), B)
    gate = GatedUpdate(Scripted(initial, [model_p1, unstable]), holdout=15, horizon=5, margin=0.1, tolerance=5.0,
                       reference=rich)
    _feed(gate, x1, u1, xn1)
    assert gate.model is model_p1 and gate.decisions[0].accepted
    _feed(gate, x0, u0, xn0)
    assert gate.model is initial and gate.n_reverted == 1
    reverted = next(d for d in gate.decisions if d.outcome == "reverted")
    assert reverted.error_reference > gate.tolerance                   # the candidate failed the reference test


def test_gate_reverts_to_the_initial_model_when_the_newest_data_favours_it():
    # plant A, then plant B; the initial model is A's, the learner proposes B's (right, then wrong)
    A2 = np.array([[0.95, 0.10], [-0.20, 0.85]])
    xa, ua, xna = _transitions(A2, B_TRUE, 40, 7)
    xb, ub, xnb = _transitions(A_TRUE, B_TRUE, 40, 8, x0=tuple(xna[-1]))
    model_a, model_b = _linear(A_TRUE, B_TRUE), _linear(A2, B_TRUE)
    gate = GatedUpdate(Scripted(model_a, [model_b]), holdout=15, horizon=5, margin=0.1, tolerance=10.0)
    _feed(gate, xa, ua, xna)
    assert gate.model is model_b and gate.n_accepted >= 1
    _feed(gate, xb, ub, xnb)
    assert gate.model is model_a and gate.n_reverted == 1
    assert [d.outcome for d in gate.decisions if d.changed] == ["accepted", "reverted"]
    # without the fall-back the better-than-nothing proposal stays
    keep = GatedUpdate(Scripted(model_a, [model_b]), holdout=15, horizon=5, margin=0.1, tolerance=10.0,
                       keep_initial=False)
    _feed(keep, np.vstack([xa, xb]), np.vstack([ua, ub]), np.vstack([xna, xnb]))
    assert keep.model is model_b and keep.n_reverted == 0


def test_gate_checks_its_options():
    learner = Scripted(_linear(A_TRUE, B_TRUE), [])
    with pytest.raises(DataError, match="learner: expected an object with update"):
        GatedUpdate(object())
    with pytest.raises(DataError, match="holdout: expected an int >= 30"):
        GatedUpdate(learner, holdout=10)
    with pytest.raises(DataError, match=r"margin: expected a number in \[0, 1\), received 1"):
        GatedUpdate(learner, margin=1)
    with pytest.raises(DataError, match="tolerance"):
        GatedUpdate(learner, tolerance=0.0)
    with pytest.raises(DataError, match="weights: expected finite numbers >= 0"):
        GatedUpdate(learner, weights=[1.0, -1.0])
    with pytest.raises(DataError, match="keep_initial: expected True or False"):
        GatedUpdate(learner, keep_initial="yes")
    with pytest.raises(DataError, match="reference: expected at least horizon = 30 transitions, received 5"):
        GatedUpdate(learner, reference=ic.Trajectory(x=np.zeros((6, 2)), u=np.zeros((5, 1)), dt=0.1))
    x, u, xn = _transitions(A_TRUE, B_TRUE, 3, 0)
    gate = GatedUpdate(learner, holdout=2, horizon=1)
    assert gate.update(np.array([np.nan, 0.0]), u[0], xn[0]) is False and not learner.fed


# --- in the online loop ----------------------------------------------------------------------------------

class Corrupted:
    """Recursive least squares whose every new model has the input matrix's sign flipped (a broken update)."""

    def __init__(self, rls):
        self.rls = rls

    @property
    def model(self):
        m = self.rls.model
        return ParametricModel(m.family, np.hstack([m.A, -m.B]).reshape(-1))

    @property
    def theta(self):
        return self.model.theta

    def update(self, x, u, x_next):
        return self.rls.update(x, u, x_next)


def test_run_online_records_the_gate_decisions(pendulum_dmdc, pendulum_data):
    task = ic.control.pendulum_task()
    env = ParameterChange(ic.make_env("pendulum"), 20, {"length": 1.5})
    gate = GatedUpdate(RecursiveDMDc(pendulum_dmdc, data=pendulum_data), holdout=10, horizon=5, margin=0.0,
                       tolerance=1e6)
    res = run_online(env, LinearMPC(as_parametric(pendulum_dmdc), task), task, 60, estimator=gate,
                     x0=[0, 0, 0.05, 0])
    assert res.decisions == tuple(gate.decisions) and all(isinstance(d, GateDecision) for d in res.decisions)
    assert len(res.decisions) == 60 - 10                        # one judgement per step once the window is full
    assert res.n_accepted == gate.n_accepted and res.n_rejected == gate.n_rejected
    assert res.n_accepted > 0 and res.n_rejected > 0
    assert res.updated.sum() == gate.n_accepted + gate.n_reverted
    assert res.rejected.shape == (60,) and not np.any(res.rejected & res.updated)
    assert not res.rejected[:10].any() and not res.updated[:10].any()    # the window filling: nothing judged
    # a second run with the same gate counts only its own decisions
    again = run_online(ParameterChange(ic.make_env("pendulum"), 20, {"length": 1.5}),
                       LinearMPC(as_parametric(pendulum_dmdc), task), task, 15, estimator=gate, x0=[0, 0, 0.05, 0])
    assert len(again.decisions) == 15 and again.n_rejected + again.n_accepted + again.n_reverted == 15
    # without a gate: no decisions, nothing rejected, accepted = updates
    plain = run_online(ParameterChange(ic.make_env("pendulum"), 20, {"length": 1.5}),
                       LinearMPC(as_parametric(pendulum_dmdc), task), task, 20,
                       estimator=RecursiveDMDc(pendulum_dmdc, data=pendulum_data), x0=[0, 0, 0.05, 0])
    assert plain.decisions == () and plain.n_rejected == 0 and plain.n_accepted == 20


def test_gate_keeps_a_broken_update_out_of_the_closed_loop(pendulum_dmdc, pendulum_data):
    """A broken learner (its models' input sign flipped) brings the pole down ungated; gated, the run is fixed."""
    task = ic.control.pendulum_task()
    n = 150

    def run(estimator):
        env = ParameterChange(ic.make_env("pendulum", max_steps=n + 1), 50, {"masscart": 1.8, "masspole": 0.15})
        return run_online(env, LinearMPC(as_parametric(pendulum_dmdc), task), task, n, estimator=estimator,
                          x0=[0.3, 0, 0.05, 0])

    fixed = run(None)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ungated = run(Corrupted(RecursiveDMDc(pendulum_dmdc, data=pendulum_data)))
    gated = run(GatedUpdate(Corrupted(RecursiveDMDc(pendulum_dmdc, data=pendulum_data)), holdout=20, horizon=10,
                            reference=pendulum_data))
    assert not fixed.terminated
    assert ungated.terminated or ungated.cost > 2 * fixed.cost
    assert gated.n_accepted == 0 and gated.n_rejected == n - 20
    np.testing.assert_array_equal(gated.x, fixed.x)              # every broken model kept out


@pytest.mark.slow
def test_gate_prevents_the_degradation_of_sliding_window_sindyc():
    """The heavier-cart case, reduced (SINDYc only, 8 s, seed 3): ungated refits bring the pole down, gated not."""
    from idcontrol.scenarios import online
    cfg = online.Config(**{**_case(), "identifiers": ["sindyc"], "duration": 8.0, "seed": 3})
    res = online.run(cfg)
    rows = {r["run"]: r for r in res.rows}
    fixed, gated, ungated = rows[online.FIXED], rows[online.ONLINE], rows[online.UNGATED]
    assert not fixed["pole_fell"] and not gated["pole_fell"]
    assert ungated["pole_fell"] or ungated["ratio_after"] > fixed["ratio_after"] + 0.05
    assert gated["ratio_after"] <= fixed["ratio_after"] + 0.02
    assert gated["n_rejected"] > 0 and gated["n_updates"] + gated["n_rejected"] > 0


# --- the scenario's case ---------------------------------------------------------------------------------

def _case() -> dict:
    return tomllib.loads((ROOT / "scenarios" / "online_heavier_cart.toml").read_text())


def test_heavier_cart_case_is_a_valid_config_with_a_goal():
    from idcontrol.scenarios import online
    cfg = from_mapping(online.Config, _case(), where="online_heavier_cart")
    assert cfg.changes == {"masscart": 1.8, "masspole": 0.15} and cfg.change_time == 4.0
    assert cfg.positions == [0.8, -0.4] and cfg.gate and cfg.compare_ungated and cfg.max_excess is not None
    with pytest.raises(ConfigError, match="gate_horizon: expected at most holdout"):
        online.Config(holdout=10, gate_horizon=20)
    with pytest.raises(ConfigError, match="compare_ungated"):
        online.Config(gate=False, compare_ungated=True)
    with pytest.raises(ConfigError, match="margin"):
        online.Config(margin=1.0)
