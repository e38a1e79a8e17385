"""Tests of idcontrol.signals: properties of the excitation signals, not just shapes."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import numpy as np
import pytest

from idcontrol import signals as sg
from idcontrol.errors import DataError, IdcontrolError, IncompatibleError, OptionError, UnknownNameError

DT = 0.01
OPEN_LOOP = [name for name, cls in sg.SIGNALS.items() if issubclass(cls, sg.OpenLoopSignal)]
RANDOM = ["prbs", "arma", "uniform", "sum_of_sines"]


def runs(column):
    """Lengths of the runs of equal consecutive values of a 1-D array."""
    change = np.flatnonzero(np.diff(column) != 0)
    edges = np.concatenate([[0], change + 1, [column.size]])
    return np.diff(edges)


# ------------------------------------------------------------------ registry and import

def test_import_does_not_import_scipy():
    code = "import sys, idcontrol.signals; print('scipy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_registry_names_and_classes():
    expected = {"step", "prbs", "mls", "arma", "sine", "sum_of_sines", "schroeder", "schroeder_notes",
                "chirp", "uniform", "closed_loop", "energy_pumping"}
    assert set(sg.SIGNALS) == expected
    assert sg.SIGNALS["schroeder"] is sg.SchroederSweep
    assert sg.SIGNALS["closed_loop"] is sg.ClosedLoopExcitation
    for cls in sg.SIGNALS.values():
        assert issubclass(cls, sg.Signal)


def test_make_signal_unknown_name_lists_valid_names():
    with pytest.raises(UnknownNameError) as info:
        sg.make_signal("pbrs")
    message = str(info.value)
    assert "'pbrs'" in message
    for name in sg.SIGNALS:
        assert name in message


def test_make_signal_unknown_option_is_type_error_naming_it():
    with pytest.raises(TypeError) as info:
        sg.make_signal("prbs", amplitude=1.0, min_hodl=3)
    assert isinstance(info.value, OptionError)
    assert "min_hodl" in str(info.value) and "min_hold" in str(info.value)
    # the notes' variant fixes `variant`: it is not an option there
    with pytest.raises(OptionError, match="variant"):
        sg.make_signal("schroeder_notes", variant="schroeder")


def test_make_signal_passes_options():
    sig = sg.make_signal("prbs", amplitude=2.0, min_hold=4, n_u=2)
    assert sig == sg.PRBS(amplitude=2.0, min_hold=4, n_u=2)


# ------------------------------------------------------------------ common interface

@pytest.mark.parametrize("name", OPEN_LOOP)
@pytest.mark.parametrize("n_u", [1, 3])
def test_sample_shape_finite_and_same_seed_same_sample(name, n_u):
    sig = sg.make_signal(name, n_u=n_u)
    u = sig.sample(300, DT, rng=7)
    assert u.shape == (300, n_u) and u.dtype == np.float64
    assert np.all(np.isfinite(u))
    np.testing.assert_array_equal(u, sig.sample(300, DT, rng=7))
    np.testing.assert_array_equal(u, sig.sample(300, DT, rng=np.random.default_rng(7)))


@pytest.mark.parametrize("name", RANDOM)
def test_random_signals_differ_between_seeds_and_channels(name):
    sig = sg.make_signal(name, n_u=2)
    u0, u1 = sig.sample(400, DT, rng=0), sig.sample(400, DT, rng=1)
    assert not np.array_equal(u0, u1)
    assert not np.array_equal(u0[:, 0], u0[:, 1])  # channels are independent


def test_a_generator_is_consumed():
    rng = np.random.default_rng(3)
    sig = sg.UniformRandom()
    assert not np.array_equal(sig.sample(50, DT, rng), sig.sample(50, DT, rng))


def test_offset_and_per_input_amplitude():
    u = sg.PRBS(amplitude=[1.0, 3.0], offset=[10.0, -5.0], n_u=2).sample(200, DT, 0)
    assert set(np.unique(u[:, 0])) == {9.0, 11.0}
    assert set(np.unique(u[:, 1])) == {-8.0, -2.0}


def test_signals_are_frozen_and_hashable():
    sig = sg.PRBS(amplitude=[1.0, 2.0], n_u=2)
    with pytest.raises(dataclasses.FrozenInstanceError):
        sig.amplitude = 3.0
    assert hash(sig) == hash(sg.PRBS(amplitude=(1.0, 2.0), n_u=2))


@pytest.mark.parametrize("kwargs, argument", [
    (dict(amplitude=-1.0), "amplitude"),
    (dict(amplitude=float("nan")), "amplitude"),
    (dict(amplitude=float("inf")), "amplitude"),
    (dict(amplitude=[1.0, 2.0]), "amplitude"),   # wrong length for n_u = 1
    (dict(offset=float("nan")), "offset"),
    (dict(n_u=0), "n_u"),
    (dict(n_u=1.5), "n_u"),
    (dict(min_hold=0), "min_hold"),
    (dict(switch_prob=0.0), "switch_prob"),
    (dict(switch_prob=1.5), "switch_prob"),
    (dict(u_min=1.0, u_max=-1.0), "u_min"),
    (dict(u_max=float("nan")), "u_max"),
])
def test_bad_fields_give_errors_naming_the_argument(kwargs, argument):
    with pytest.raises(DataError, match=argument):
        sg.PRBS(**kwargs)


@pytest.mark.parametrize("n_steps, dt, argument", [
    (0, DT, "n_steps"), (-5, DT, "n_steps"), (10.0, DT, "n_steps"),
    (10, 0.0, "dt"), (10, -0.1, "dt"), (10, float("nan"), "dt"),
])
def test_bad_record_gives_errors_naming_the_argument(n_steps, dt, argument):
    with pytest.raises(DataError, match=argument):
        sg.Sine(frequency=1.0).sample(n_steps, dt)


@pytest.mark.parametrize("make, where, argument", [
    (lambda: sg.PRBS(min_hold=0), "PRBS", "min_hold"),
    (lambda: sg.PRBS(switch_prob=1.5), "PRBS", "switch_prob"),
    (lambda: sg.MLS(nbits=40), "MLS", "nbits"),
    (lambda: sg.Sine(phase=float("nan")), "Sine", "phase"),
    (lambda: sg.Sine(frequency=True), "Sine", "frequency"),
    (lambda: sg.Sine().sample(0, DT), "Sine.sample", "n_steps"),
    (lambda: sg.Chirp(method="logarithmic", f0=0.0), "Chirp", "f0"),
    (lambda: sg.SchroederSweep(period=-1.0), "SchroederSweep", "period"),
    (lambda: sg.UniformRandom(hold=2.5), "UniformRandom", "hold"),
    (lambda: sg.EnergyPumping(level_min=1.0, level_max=0.5), "EnergyPumping", "level_max"),
    (lambda: sg.EnergyPumping().policy(10, -DT), "EnergyPumping.policy", "dt"),
])
def test_field_errors_name_the_signal_the_field_and_what_was_expected(make, where, argument):
    with pytest.raises(DataError) as info:
        make()
    message = str(info.value)
    assert message.startswith(f"{where}: ") and argument in message
    assert "expected" in message and "received" in message


def test_bad_rng_is_rejected():
    with pytest.raises(DataError, match="rng"):
        sg.PRBS().sample(10, DT, rng="seed")


def test_frequency_above_nyquist_is_rejected():
    with pytest.raises(DataError, match="Nyquist"):
        sg.Sine(frequency=60.0).sample(100, DT)   # Nyquist is 50 Hz
    with pytest.raises(DataError, match="Nyquist"):
        sg.SchroederSweep(n_harmonics=60).sample(100, DT)   # 60 harmonics need > 120 samples


def test_saturation_clips_to_bounds():
    sig = sg.UniformRandom(amplitude=2.0, u_min=-0.5, u_max=1.0)
    u = sig.sample(2000, DT, 0)
    assert u.min() == -0.5 and u.max() == 1.0
    unclipped = sg.UniformRandom(amplitude=2.0).sample(2000, DT, 0)
    np.testing.assert_array_equal(u, np.clip(unclipped, -0.5, 1.0))


def test_with_bounds_intersects_with_own_bounds():
    sig = sg.PRBS(amplitude=2.0, u_max=0.5)
    bounded = sig.with_bounds(-1.0, 1.0)
    assert isinstance(bounded, sg.PRBS) and bounded.u_min == -1.0 and bounded.u_max == 0.5
    assert set(np.unique(bounded.sample(100, DT, 0))) == {-1.0, 0.5}
    per_input = sg.PRBS(n_u=2).with_bounds([-1.0, -np.inf], [np.inf, 0.3])
    assert per_input.u_min == (-1.0, -np.inf) and per_input.u_max == (np.inf, 0.3)
    assert sig.with_bounds() == sig


@pytest.mark.parametrize("name", OPEN_LOOP)
def test_policy_returns_row_k_and_ignores_state(name):
    sig = sg.make_signal(name, n_u=2)
    u = sig.sample(50, DT, rng=5)
    policy = sig.policy(50, DT, rng=5)
    for k in (0, 17, 49):
        np.testing.assert_array_equal(policy(np.zeros(4), k), u[k])
        assert policy(None, k).shape == (2,)
    with pytest.raises(DataError, match="k"):
        policy(None, 50)


# ------------------------------------------------------------------ individual signals

def test_step():
    u = sg.Step(amplitude=2.0, offset=1.0, step_time=0.3).sample(10, 0.1)[:, 0]
    np.testing.assert_array_equal(u, [1.0] * 3 + [3.0] * 7)
    np.testing.assert_array_equal(sg.Step().sample(4, DT)[:, 0], np.ones(4))
    with pytest.raises(DataError, match="step_time"):
        sg.Step(step_time=-1.0)


@pytest.mark.parametrize("min_hold", [1, 3, 7])
def test_prbs_levels_exact_and_holds_at_least_min_hold(min_hold):
    a = 1.7
    u = sg.PRBS(amplitude=a, min_hold=min_hold, n_u=3).sample(3000, DT, 11)
    assert set(np.unique(u)) == {-a, a}
    for j in range(3):
        lengths = runs(u[:, j])
        assert np.all(lengths[:-1] % min_hold == 0)   # the last run may be cut by the record end
        assert lengths[:-1].min() == min_hold          # and the minimum is reached


def test_prbs_switch_probability():
    u = sg.PRBS(min_hold=2, switch_prob=1.0).sample(20, DT, 0)[:, 0]
    np.testing.assert_array_equal(runs(u), [2] * 10)
    u = sg.PRBS(min_hold=1, switch_prob=0.2).sample(20000, DT, 0)[:, 0]
    assert np.mean(runs(u)) == pytest.approx(1 / 0.2, rel=0.05)


def test_mls_period_balance_and_autocorrelation():
    nbits, period = 6, 63
    u = sg.MLS(amplitude=2.0, nbits=nbits).sample(3 * period, DT)[:, 0]
    assert set(np.unique(u)) == {-2.0, 2.0}
    np.testing.assert_array_equal(u[:period], u[period:2 * period])
    assert not np.array_equal(u[:period], u[1:period + 1])
    s = u[:period] / 2.0
    assert np.sum(s > 0) == 2 ** (nbits - 1) and np.sum(s < 0) == 2 ** (nbits - 1) - 1
    autocorrelation = [np.dot(s, np.roll(s, lag)) for lag in range(period)]
    assert autocorrelation[0] == period and all(c == -1 for c in autocorrelation[1:])


def test_mls_hold_and_default_nbits():
    u = sg.MLS(nbits=4, hold=3).sample(90, DT)[:, 0]
    assert np.all(u[0::3] == u[1::3]) and np.all(u[0::3] == u[2::3])
    np.testing.assert_array_equal(u[:45], u[45:])             # period 15 bits * 3 steps
    # default: the smallest register whose period covers the record (2**7 - 1 = 127 >= 100)
    assert sg.MLS().resolved_nbits(100) == 7 and sg.MLS(hold=2).resolved_nbits(100) == 6
    np.testing.assert_array_equal(sg.MLS().sample(100, DT), sg.MLS(nbits=7).sample(100, DT))


def test_mls_channels_nearly_uncorrelated():
    u = sg.MLS(nbits=8, n_u=2).sample(255, DT)
    assert abs(np.dot(u[:, 0], u[:, 1])) == 1.0


def test_arma_std_and_correlation():
    u = sg.ARMA(amplitude=2.5, ar=(0.9,), offset=1.0).sample(40000, DT, 0)[:, 0]
    assert np.std(u) == pytest.approx(2.5, rel=0.05)
    assert np.mean(u) == pytest.approx(1.0, abs=0.25)
    x = u - u.mean()
    assert np.dot(x[1:], x[:-1]) / np.dot(x, x) == pytest.approx(0.9, abs=0.02)
    # stationary from the start: the first samples have the same spread as the rest
    starts = sg.ARMA(n_u=400).sample(5, DT, 1)[0]
    assert np.std(starts) == pytest.approx(1.0, rel=0.15)


def test_arma_with_ma_and_white_noise():
    u = sg.ARMA(amplitude=1.0, ar=(0.5, -0.3), ma=(0.4,)).sample(40000, DT, 2)
    assert np.std(u) == pytest.approx(1.0, rel=0.05)
    white = sg.ARMA(ar=()).sample(40000, DT, 3)[:, 0]
    assert np.std(white) == pytest.approx(1.0, rel=0.03)
    assert abs(np.dot(white[1:], white[:-1]) / np.dot(white, white)) < 0.03


@pytest.mark.parametrize("ar", [(1.1,), (1.0,), (0.5, 0.6), (-1.2,)])
def test_arma_unstable_ar_rejected(ar):
    with pytest.raises(DataError, match="ar") as info:
        sg.ARMA(ar=ar)
    assert "unit circle" in str(info.value)


def test_sine_formula():
    u = sg.Sine(amplitude=2.0, frequency=1.5, phase=0.3, offset=1.0).sample(200, DT)[:, 0]
    t = np.arange(200) * DT
    np.testing.assert_allclose(u, 1.0 + 2.0 * np.sin(2 * np.pi * 1.5 * t + 0.3), atol=1e-12)


def test_sum_of_sines_peak_and_formula():
    sig = sg.SumOfSines(amplitude=3.0, frequencies=(0.5, 1.0, 2.0, 4.0))
    for seed in range(10):
        assert np.max(np.abs(sig.sample(1000, DT, seed))) <= 3.0
    fixed = sg.SumOfSines(amplitude=2.0, frequencies=(1.0, 3.0), phases=(0.0, 1.0))
    t = np.arange(100) * DT
    expected = (np.sin(2 * np.pi * t) + np.sin(2 * np.pi * 3 * t + 1.0))
    np.testing.assert_allclose(fixed.sample(100, DT)[:, 0], expected, atol=1e-12)
    with pytest.raises(DataError, match="phases"):
        sg.SumOfSines(frequencies=(1.0, 2.0), phases=(0.0,))


# ------------------------------------------------------------------ Schroeder multisine

@pytest.mark.parametrize("power", [1.0, 0.3, 7.0])
def test_schroeder_power_is_exact_over_whole_periods(power):
    u = sg.SchroederSweep(n_harmonics=5, power=power).sample(600, DT)
    assert sg.signal_power(u) == pytest.approx(power, abs=1e-9)
    # three periods in the record
    u3 = sg.SchroederSweep(n_harmonics=7, power=power, period=2.0).sample(600, DT)
    assert sg.signal_power(u3) == pytest.approx(power, abs=1e-9)
    np.testing.assert_allclose(u3[:200], u3[200:400], atol=1e-12)


def test_schroeder_per_input_power_offset_and_channels():
    u = sg.SchroederSweep(power=[1.0, 4.0], offset=2.0, n_u=2).sample(600, DT)
    np.testing.assert_allclose(sg.signal_power(u - 2.0), [1.0, 4.0], atol=1e-9)
    assert not np.allclose(u[:, 0], u[:, 1] / 2)
    np.testing.assert_allclose(sg.peak_factor(u - 2.0), sg.peak_factor(u[:, :1] - 2.0))


def test_schroeder_excites_exactly_the_harmonics():
    n_harmonics, n_steps = 6, 512
    u = sg.SchroederSweep(n_harmonics=n_harmonics).sample(n_steps, DT)[:, 0]
    spectrum = np.abs(np.fft.rfft(u)) / n_steps
    excited = np.flatnonzero(spectrum > 1e-9)
    np.testing.assert_array_equal(excited, np.arange(1, n_harmonics + 1))
    np.testing.assert_allclose(spectrum[excited], np.sqrt(2.0 / n_harmonics) / 2)


def test_schroeder_peak_factor_below_random_phases_and_notes():
    n_harmonics, n_steps, power = 5, 600, 2.0
    schroeder = sg.peak_factor(sg.SchroederSweep(n_harmonics=n_harmonics, power=power).sample(n_steps, DT))
    notes = sg.SchroederNotes(n_harmonics=n_harmonics, power=power).sample(n_steps, DT)
    rng = np.random.default_rng(0)
    t, k = np.arange(n_steps) / n_steps, np.arange(1, n_harmonics + 1)
    amplitude = np.sqrt(2 * power / n_harmonics)
    random_pf = []
    for _ in range(50):
        phases = rng.uniform(0, 2 * np.pi, n_harmonics)
        u = (amplitude * np.cos(2 * np.pi * np.outer(t, k) + phases)).sum(axis=1)
        assert sg.signal_power(u) == pytest.approx(power, abs=1e-9)
        random_pf.append(sg.peak_factor(u))
    assert schroeder < np.median(random_pf) - 0.2
    assert schroeder < sg.peak_factor(notes) - 1.0
    # the numbers quoted in the SchroederSweep docstring
    assert round(schroeder, 2) == 1.79 and round(sg.peak_factor(notes), 2) == 3.16


def test_schroeder_notes_variant_has_half_the_power():
    for power in (1.0, 5.0):
        u = sg.make_signal("schroeder_notes", power=power).sample(600, DT)
        assert sg.signal_power(u) == pytest.approx(power / 2, abs=1e-9)
    assert sg.SchroederSweep(variant="notes") == dataclasses.replace(sg.SchroederSweep(), variant="notes")
    np.testing.assert_array_equal(sg.SchroederSweep(variant="notes").sample(600, DT),
                                  sg.SchroederNotes().sample(600, DT))


def test_schroeder_phases_formulas():
    k = np.arange(1, 6)
    np.testing.assert_allclose(sg.SchroederSweep().phases(600, DT), -np.pi * k * (k - 1) / 5)
    notes = sg.SchroederNotes().phases(600, DT)
    assert notes[0] == 0.0
    np.testing.assert_allclose(np.diff(notes), -np.pi * k[1:] ** 2 / 600)


def test_schroeder_period_and_frequency_options():
    by_frequency = sg.SchroederSweep(frequency=0.5).sample(600, DT)
    by_period = sg.SchroederSweep(period=2.0).sample(600, DT)
    np.testing.assert_allclose(by_frequency, by_period, atol=1e-12)
    assert sg.SchroederSweep().fundamental_period(600, DT) == pytest.approx(6.0)
    with pytest.raises(IncompatibleError, match="period"):
        sg.SchroederSweep(period=2.0, frequency=0.5)
    with pytest.raises(OptionError, match="power"):
        sg.SchroederSweep(amplitude=1.0)
    with pytest.raises(UnknownNameError, match="notes"):
        sg.SchroederSweep(variant="paper")


# ------------------------------------------------------------------ chirp and uniform

def test_chirp_matches_scipy_and_repeats():
    from scipy.signal import chirp

    t = np.arange(500) * DT
    u = sg.Chirp(amplitude=2.0, f0=0.5, f1=10.0).sample(500, DT)[:, 0]
    np.testing.assert_allclose(u, 2.0 * chirp(t, f0=0.5, t1=5.0, f1=10.0), atol=1e-12)
    repeated = sg.Chirp(f0=1.0, f1=4.0, method="logarithmic", duration=1.0).sample(300, DT)[:, 0]
    np.testing.assert_allclose(repeated[:100], repeated[100:200], atol=1e-9)
    with pytest.raises(UnknownNameError, match="linear"):
        sg.Chirp(method="cubic")
    with pytest.raises(DataError, match="f0"):
        sg.Chirp(f0=0.0, method="logarithmic")


def test_uniform_range_and_hold():
    u = sg.UniformRandom(amplitude=0.5, offset=2.0, hold=4).sample(4000, DT, 0)[:, 0]
    assert u.min() >= 1.5 and u.max() <= 2.5
    assert u.min() < 1.52 and u.max() > 2.48
    assert np.all(runs(u)[:-1] == 4)
    with pytest.raises(DataError, match="hold"):
        sg.UniformRandom(hold=0)


# ------------------------------------------------------------------ closed-loop excitation

A_UNSTABLE, B_UNSTABLE = np.array([[1.05]]), np.array([[0.1]])


def rollout(policy, n_steps, x0=0.0):
    x = np.array([x0])
    xs = [x]
    for k in range(n_steps):
        x = A_UNSTABLE @ x + B_UNSTABLE @ policy(x, k)
        xs.append(x)
    return np.array(xs)


def test_stabilizing_gain_is_a_discrete_lqr_gain():
    K = sg.stabilizing_gain(A_UNSTABLE, B_UNSTABLE)
    assert K.shape == (1, 1)
    assert np.max(np.abs(np.linalg.eigvals(A_UNSTABLE - B_UNSTABLE @ K))) < 1.0
    K2 = sg.stabilizing_gain(np.array([[1.0, DT], [0.0, 1.0]]), np.array([[0.0], [DT]]), R=[[0.1]])
    assert K2.shape == (1, 2)
    with pytest.raises(DataError, match="B"):
        sg.stabilizing_gain(A_UNSTABLE, np.ones((2, 1)))


def test_closed_loop_excitation_keeps_an_unstable_plant_bounded():
    dither = sg.PRBS(amplitude=0.5, min_hold=3)
    excitation = sg.ClosedLoopExcitation(sg.stabilizing_gain(A_UNSTABLE, B_UNSTABLE), dither)
    closed = rollout(excitation.policy(500, DT, rng=0), 500, x0=1.0)
    assert np.max(np.abs(closed)) < 5.0
    assert np.std(closed[100:]) > 0.01            # and it is still excited
    opened = rollout(dither.policy(500, DT, rng=0), 500, x0=1.0)
    assert np.max(np.abs(opened)) > 1e6


def test_closed_loop_policy_formula_and_bounds():
    gain = np.array([[1.0, 2.0], [0.0, -1.0]])
    dither = sg.UniformRandom(n_u=2, amplitude=0.1)
    x_eq, u_eq = np.array([1.0, -1.0]), np.array([0.5, 0.0])
    excitation = sg.ClosedLoopExcitation(gain, dither, x_eq=x_eq, u_eq=u_eq)
    policy = excitation.policy(20, DT, rng=4)
    d = dither.sample(20, DT, rng=4)
    np.testing.assert_array_equal(policy.u, d)
    x = np.array([2.0, 0.5])
    np.testing.assert_allclose(policy(x, 3), u_eq - gain @ (x - x_eq) + d[3])
    np.testing.assert_allclose(policy(x_eq, 0), u_eq + d[0])
    bounded = excitation.with_bounds(-1.0, 1.0).policy(20, DT, rng=4)
    np.testing.assert_allclose(bounded(100 * x, 3), np.clip(policy(100 * x, 3), -1.0, 1.0))
    assert excitation.n_u == 2 and excitation.n_x == 2
    with pytest.raises(DataError, match="x"):
        policy(np.zeros(3), 0)


def test_closed_loop_sample_raises_and_bad_arguments():
    excitation = sg.ClosedLoopExcitation([[1.0]], sg.PRBS())
    with pytest.raises(sg.NeedsStateError, match="policy") as info:
        excitation.sample(10, DT)
    assert isinstance(info.value, TypeError) and isinstance(info.value, IdcontrolError)
    with pytest.raises(IncompatibleError, match="dither"):
        sg.ClosedLoopExcitation([[1.0]], sg.PRBS(n_u=2))
    with pytest.raises(DataError, match="dither"):
        sg.ClosedLoopExcitation([[1.0]], excitation)
    with pytest.raises(DataError, match="gain"):
        sg.ClosedLoopExcitation([1.0, 2.0], sg.PRBS())
    with pytest.raises(DataError, match="x_eq"):
        sg.ClosedLoopExcitation([[1.0]], sg.PRBS(), x_eq=[0.0, 1.0])
    made = sg.make_signal("closed_loop", gain=[[1.0]], dither=sg.PRBS(), u_eq=[0.2])
    assert made == sg.ClosedLoopExcitation([[1.0]], sg.PRBS(), u_eq=[0.2])


# ------------------------------------------------------------------ utilities

def test_peak_factor_and_power():
    t = np.arange(1000) * DT
    sine = np.sin(2 * np.pi * t)
    assert sg.peak_factor(sine) == pytest.approx(np.sqrt(2), rel=1e-6)
    assert sg.signal_power(sine) == pytest.approx(0.5)
    assert isinstance(sg.peak_factor(sine[:, None]), float)
    both = np.column_stack([sine, np.sign(sine + 0.5)])
    np.testing.assert_allclose(sg.signal_power(both), [0.5, 1.0])
    assert sg.peak_factor(both).shape == (2,) and sg.peak_factor(both)[1] == 1.0
    with pytest.raises(DataError, match="rms"):
        sg.peak_factor(np.zeros(10))
    with pytest.raises(DataError, match="u"):
        sg.signal_power(np.zeros((2, 2, 2)))
