# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.6
#   kernelspec:
#     display_name: Python 3 (ipykernel)
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Identifying the cart, then controlling it
#
# This notebook reproduces the cart section of the course notes (*Machine Learning &
# Control*, "System Identification") with idcontrol, and then goes one step further
# than the notes: it builds controllers on the identified models and runs them on the
# true cart. The notes say that for control "what really matters is not to obtain the
# best possible model that fits the data [...] but to obtain a model satisfying enough
# for the closed-loop performance"; here we measure exactly that.
#
# The path is the one of the whole library:
#
# ```
# plant --excitation--> Trajectory --identify--> Model --make_controller--> Controller --run_closed_loop--> result
# ```
#
# 1. the plant and six excitation signals (step, sinusoids at 10 Hz and 0.5 Hz,
#    Schroeder sweep, PRBS, random);
# 2. the recorded data: time series, phase portraits, power spectral densities;
# 3. SINDYc and DMDc fitted on the PRBS data and validated on the step data, with
#    their scores (the notes' Exercise 6) and simulations;
# 4. an extension: does the choice of excitation matter once the sensors are noisy?
# 5. LQR and MPC built on each model, run on the true cart, compared with the same
#    controllers built on the true model (the *oracle*).
#
# Everything below uses only the public API of `idcontrol`.

# %%
import os
import time
import warnings

import matplotlib.pyplot as plt
import numpy as np
from IPython.display import Markdown, display

import idcontrol as ic
from idcontrol.scenarios.common import table

# The tests run this notebook in a reduced mode (less data, shorter runs); the
# numbers quoted in the text are those of the full run.
SMOKE = os.environ.get("IDCONTROL_NOTEBOOK_SMOKE", "0") == "1"
N_DATA = 150 if SMOKE else 500      # samples per excitation experiment (the notes: 500)
N_CLOSED_LOOP = 60 if SMOKE else 300  # closed-loop steps (10 s at 30 Hz)
HORIZON = 15 if SMOKE else 45       # MPC horizon, steps

plt.rcParams["figure.dpi"] = 85
# The controllers warn (once per run) when they fall back on a backup input; the
# closed-loop results record it anyway (metrics.n_fallbacks), so keep the output clean.
warnings.filterwarnings("ignore", category=ic.control.ControllerWarning)
t_start = time.perf_counter()

# %% [markdown]
# ## 1. The plant
#
# The cart of the notes is a frictionless double integrator: a mass of 1 kg pushed by
# a force $F$ (N), with state $[p, v]$ (position in m, velocity in m/s) sampled every
# $\Delta t = 1/30$ s. With the force held constant over each sampling period
# (zero-order hold) the exact discrete-time model is
#
# $$
# p_{k+1} = p_k + \Delta t\, v_k + \tfrac{\Delta t^2}{2m} F_k, \qquad
# v_{k+1} = v_k + \tfrac{\Delta t}{m} F_k .
# $$
#
# The plant also has limits that no smooth model knows about: the force is clipped
# to ±10 N, the speed to ±10 m/s, and there are walls at ±30 m where the cart stops
# dead. The task later on is the notes' one: from rest at 0 to the goal at 29 m,
# without touching the wall at 30 m.

# %%
env = ic.make_env("cart", goal_position=29.0, max_position=30.0, max_steps=N_DATA)
print(env.unwrapped.params)
print("state:", env.unwrapped.state_names, " input:", env.unwrapped.input_names)

# %% [markdown]
# ## 2. Excitation signals
#
# Identification needs data in which the input moves the state in many different
# ways: the data must be *informative*. The notes try six inputs; so do we. Their
# amplitudes are the notes' choices (the step is half the maximum force, the others
# use the full ±10 N).
#
# A remark on the Schroeder sweep. The notes write it with amplitudes
# $\sqrt{P/M}$ and the phase recursion $\phi_k = \phi_{k-1} - \pi k^2 / N$ with $N$
# the number of *time steps*. A cosine of amplitude $A$ has power $A^2/2$, so that
# signal has power $P/2$, not $P$; and Schroeder's low-peak-factor phases are
# $\phi_k = -\pi k (k-1)/M$, with $M$ the number of *harmonics*. idcontrol's
# `SchroederSweep` is the correct one; the notes' version is kept as
# `SchroederNotes` for comparison only. Below both are sampled with the notes'
# settings (5 harmonics, `frequency=2`, read as a 2 Hz fundamental) and the same
# nominal power.

# %%
signals = {
    "Step": ic.signals.Step(amplitude=5.0),
    "Sinusoid @ 10 Hz": ic.signals.Sine(amplitude=10.0, frequency=10.0),
    "Sinusoid @ 0.5 Hz": ic.signals.Sine(amplitude=10.0, frequency=0.5),
    "Schroeder sweep": ic.signals.SchroederSweep(n_harmonics=5, frequency=2.0, power=25.0),
    "PRBS": ic.signals.PRBS(amplitude=10.0),
    "Random": ic.signals.UniformRandom(amplitude=10.0),
}

dt = env.unwrapped.dt
rows = []
for name, sig in {"Schroeder (idcontrol)": signals["Schroeder sweep"],
                  "Schroeder (notes' variant)": ic.signals.SchroederNotes(n_harmonics=5, frequency=2.0,
                                                                           power=25.0)}.items():
    u = sig.sample(N_DATA, dt, rng=0)
    rows.append({"signal": name, "nominal power [N^2]": 25.0, "measured power [N^2]": ic.signals.signal_power(u),
                 "peak [N]": float(np.abs(u).max()), "peak factor": ic.signals.peak_factor(u)})
display(Markdown(table(rows)))

# %% [markdown]
# The notes' variant delivers half the requested power (12.5 N² instead of 25 N²) and
# a higher peak-to-RMS ratio: for the same peak force (the actuator's limit) it puts
# less energy into the plant.
#
# Every signal is then applied to the cart for 500 steps (16.7 s), from rest at 0.
# `ic.collect` records a `Trajectory` and flags each transition in which the plant hit
# a limit (`clipped`): those transitions are not the smooth dynamics a model should
# learn, and identification leaves them out by default.

# %%
data = {name: ic.collect(env, sig, n_steps=N_DATA, seed=0) for name, sig in signals.items()}
rows = [{"signal": name, "samples": tr.n_steps, "clipped transitions": int(tr.clipped.sum()),
         "final position [m]": float(tr.x[-1, 0]), "max |velocity| [m/s]": float(np.abs(tr.x[:, 1]).max())}
        for name, tr in data.items()]
display(Markdown(table(rows)))

# %% [markdown]
# ## 3. The recorded data
#
# The time series first. The step drives the cart at constant acceleration until the
# speed limit (after 2 s) and then into the wall, where it stays; the random and PRBS
# inputs make it wander and sometimes reach a wall; the 10 Hz sinusoid barely moves it.

# %%
fig = ic.plotting.plot_trajectory(data, title="Cart: states and inputs under the six excitation signals")

# %% [markdown]
# The input row above is unreadable at this scale; here are the first 2 seconds of
# each input.

# %%
k_zoom = min(60, N_DATA)
fig, axes = plt.subplots(2, 3, figsize=(10, 4.6), sharex=True, sharey=True)
for ax, (name, tr) in zip(axes.ravel(), data.items()):
    part = tr.segment(0, k_zoom)
    ax.step(part.t[:-1], part.u[:, 0], where="post", lw=1.2)
    ax.set_title(name, fontsize="medium")
    ax.axhline(10, color="red", lw=0.8)
    ax.axhline(-10, color="red", lw=0.8)
    ax.grid(alpha=0.3)
for ax in axes[-1]:
    ax.set_xlabel("time [s]")
for ax in axes[:, 0]:
    ax.set_ylabel(ic.plotting.label("force"))
fig.suptitle("The six inputs over the first 2 s (red: the ±10 N force limit)")
fig.tight_layout()

# %% [markdown]
# Time series of the two states overlap; the phase portrait (velocity against
# position) separates the experiments better. A double integrator under a constant
# force traces parabolas; the sinusoids trace closed-ish loops; the step's trajectory
# ends with a vertical drop at the wall (velocity set to 0).

# %%
fig = ic.plotting.plot_phase_portrait(data, title="Cart: phase portraits of the six experiments (o: start)")

# %% [markdown]
# The power spectral densities (Welch) show *where in frequency* each experiment
# puts its energy. The sinusoids are single lines; the Schroeder sweep has its five
# harmonics at 2, 4, …, 10 Hz; PRBS and random inputs are broadband. The states of a
# double integrator are low-pass filtered versions of the input (−40 dB/decade for
# the position), so a 10 Hz input hardly shows in the position.

# %%
fig = ic.plotting.plot_psd(data, title="Cart: power spectral densities of input and states")

# %% [markdown]
# `ic.informativity` puts numbers on this: the order of persistent excitation of the
# input (how many shifted copies of the input are linearly independent) and the
# condition number of the regression matrix $[X\;U]$ that SINDYc and DMDc solve.
# A constant input (the step) is not persistently exciting: it cannot separate the
# effect of the input from the state dynamics.
#
# Two remarks on the table below. A single sinusoid is persistently exciting of order 2
# only (it obeys $u_{k+1} = 2\cos(\omega\Delta t)\,u_k - u_{k-1}$), less than the
# $n_x + 1 = 3$ that guarantees an informative record, so `informativity` calls it
# not informative; the regression is still well conditioned here because the cart's
# drift from rest adds the missing direction, but that is luck, not design. And the
# 10 Hz sinusoid sampled at 30 Hz is only three samples per period: 0, +8.66 N and
# −8.66 N (see the zoom above).

# %%
rows = []
for name, tr in data.items():
    info = ic.informativity(tr)
    rows.append({"signal": name, "PE order": info.pe_order, "cond [X U]": info.condition_number,
                 "informative": info.informative})
display(Markdown(table(rows)))
print(ic.informativity(data["Step"]).message)

# %% [markdown]
# ## 4. Identification: fit on PRBS, validate on the step
#
# As in the notes, the PRBS record is the training data and the step record the
# validation data.

# %%
train, validation = data["PRBS"], data["Step"]
print("training:", train)
print("validation:", validation)

# %% [markdown]
# ### 4.1 SINDYc
#
# SINDYc regresses the time derivative of the state on a library of candidate terms,
# keeping only a few (sparse regression, STLSQ). The notes use the identity library
# (the states and the input themselves) and a threshold of 0.1. idcontrol applies the
# threshold after scaling every column to unit RMS, so 0.1 means "10 % of the
# equation's scale" whatever the units.

# %%
sindyc = ic.identify("sindyc", train, library="identity", threshold=0.1)
print(sindyc.equations())

# %% [markdown]
# These are the true equations, $\dot p = v$ and $\dot v = F/m$ with $m = 1$. The
# notes' fit was $\dot p = 1.002\,v$, $\dot v = 0.980\,u$; two details most likely
# account for the difference.
#
# * The notes' `FiniteDifference(order=1)` is the forward difference
#   $(x_{k+1} - x_k)/\Delta t$, which under zero-order hold is exactly the *mean*
#   derivative over the interval; but pysindy evaluates the library at $x_k$, where
#   $\dot p$ then reads $v_k + F_k \Delta t/2$: the small force term falls under the
#   threshold and leaks into the velocity's coefficient. idcontrol evaluates the
#   library at the interval's midpoint instead.
# * The notes keep the transitions in which the cart hit a wall or the speed limit;
#   idcontrol leaves them out (`keep_clipped=False`). Keeping them reproduces the
#   notes' kind of bias on $\dot v$:

# %%
print(ic.identify("sindyc", train, library="identity", threshold=0.1, keep_clipped=True).equations())

# %% [markdown]
# ### 4.2 DMDc
#
# DMDc fits the discrete-time linear model $x_{k+1} = A x_k + B u_k$ by least
# squares, $[A\;B] = Y\,[X; U]^+$ (pykoopman's `DMDc` underneath). The notes printed
# pykoopman's matrices, which live in the coordinates of a truncated SVD of the data
# — hence their remark that they "are different from the ones we used". idcontrol
# maps them back to the physical state, where they can be compared with the exact
# zero-order-hold discretisation:

# %%
dmdc = ic.identify("dmdc", train)
print(dmdc.equations())
true_model = ic.identify("true", train)
A_true, B_true = true_model.linearize([0.0, 0.0], [0.0])
print("\nexact:  A =", A_true.round(6).tolist(), " B =", B_true.round(6).tolist())
print("max |A - A_true| = %.2e, max |B - B_true| = %.2e" % (np.abs(dmdc.A - A_true).max(),
                                                             np.abs(dmdc.B - B_true).max()))

# %% [markdown]
# ### 4.3 How good are the models? (Exercise 6)
#
# "How do we evaluate the fitted model of the system?" `ic.evaluate_model` gives three
# views, from easy to hard:
#
# * **one step**: predict $x_{k+1}$ from the recorded $(x_k, u_k)$;
# * **k steps ahead**: from every recorded state, replay the recorded inputs for $k$
#   steps; this is what an MPC with horizon $k$ relies on;
# * **free run**: simulate the whole record from its first state (what the notes'
#   MSE measured).
#
# Errors are normalised by each state's standard deviation over the validation data
# (NRMSE: 0 is perfect, 1 is as bad as predicting the mean).

# %%
scores = {name: ic.evaluate_model(model, validation)
          for name, model in {"SINDYc": sindyc, "DMDc": dmdc, "true model": true_model}.items()}
print(scores["SINDYc"].summary())

# %%
def score_row(name, s):
    return {"model": name, "one-step NRMSE (p)": s.one_step_nrmse_per_state[0],
            "25-step NRMSE (p)": s.k_step(25)[0] if 25 in s.horizons else float("nan"),
            "free-run MSE": s.free_run_mse, "free-run fit p [%]": s.fit_percent_per_state[0],
            "prediction horizon [s]": s.prediction_horizon_s}


display(Markdown(table([score_row(n, s) for n, s in scores.items()])))

# %% [markdown]
# The one-step and k-step errors are at rounding level: the models are exact. Yet the
# free run is terrible — and it is just as terrible for the **true model**. The step
# experiment reaches the speed limit after 2 s and then hits the wall; neither is in
# any smooth model, and `evaluate_model` says so in its warnings. The notes' MSEs
# (5.9 for SINDYc, 3.8 for DMDc) therefore measured the plant's limits, not the
# models. Scored on the part of the record before the first limit, the free run is
# exact too:

# %%
k_limit = int(np.argmax(validation.clipped)) if validation.clipped.any() else validation.n_steps
smooth_part = validation.segment(0, k_limit)
print(f"first limit hit at t = {validation.t[k_limit]:.2f} s (step {k_limit})")
display(Markdown(table([score_row(n, ic.evaluate_model(m, smooth_part, horizons=(1, 25)))
                        for n, m in {"SINDYc": sindyc, "DMDc": dmdc, "true model": true_model}.items()])))

# %% [markdown]
# ### 4.4 Simulation against the validation data
#
# The free runs of both models follow the step response up to the speed limit, then
# keep accelerating where the plant cannot; the true model (without limits) would do
# the same.

# %%
axes = ic.plot_simulation({"SINDYc": sindyc, "DMDc": dmdc}, validation)
axes[0].set_title("Cart: models fitted on PRBS, free run with the step input");

# %% [markdown]
# ## 5. Extension: does the excitation matter?
#
# On noise-free data every informative signal gives the exact model, so the choice of
# excitation looks irrelevant. It is not once the sensors are noisy. We repeat the
# six experiments with a measurement noise of 5 cm on the position and 5 cm/s on the
# velocity, fit both models on each record, and judge each model the way it will be
# used: MPC built on it drives the true (noise-free) cart to 29 m (the task of
# section 6). The table gives the relative error of each model's one-step increment
# map $[A - I,\;B]$ (for any model of a slowly sampled plant $A \approx I$, so the
# increment is what counts), the closed-loop cost ratio to MPC on the true model, and
# the steps spent beyond the 29.75 m bound in front of the wall (a maximum
# violation of 0.25 m means the cart hit the wall). The last column lists what the
# controller warned about while it was built or run.

# %%
task = ic.control.cart_task(horizon=HORIZON)
plant = ic.make_env("cart", max_steps=N_CLOSED_LOOP)
oracle_mpc = ic.run_closed_loop(plant, ic.make_controller("mpc", true_model, task), task,
                                n_steps=N_CLOSED_LOOP, seed=0, x0=[0.0, 0.0])

noisy_env = ic.make_env("cart", max_steps=N_DATA, measurement_noise=[0.05, 0.05], noise_seed=1)
noisy = {name: ic.collect(noisy_env, sig, n_steps=N_DATA, seed=1) for name, sig in signals.items()}


def increment_error(A, B):
    """Relative error of the one-step increment map [A - I, B] (A itself is close to I for any model)."""
    exact = np.hstack([A_true - np.eye(2), B_true])
    return np.linalg.norm(np.hstack([A - np.eye(2), B]) - exact) / np.linalg.norm(exact)


rows, noisy_models = [], {}
for name, tr in noisy.items():
    for label, options in {"SINDYc": {"library": "identity", "threshold": 0.1}, "DMDc": {}}.items():
        row = {"signal": name, "model": label}
        try:
            model = ic.identify(label.lower(), tr, **options)
        except ic.DataError as exc:  # the step is refused: a constant input is not informative
            row["model error"] = f"refused: {type(exc).__name__}"
            rows.append(row)
            continue
        noisy_models[name, label] = model
        A, B = model.linearize([0.0, 0.0], [0.0])
        with warnings.catch_warnings(record=True) as caught:  # keep what the controller says about the model
            warnings.simplefilter("always")
            res = ic.run_closed_loop(plant, ic.make_controller("mpc", model, task), task,
                                     n_steps=N_CLOSED_LOOP, seed=0, x0=[0.0, 0.0], oracle=oracle_mpc)
        row.update({"model error": f"{increment_error(A, B):.1%}",
                    "cost ratio": f"{res.metrics.cost_ratio:.4f}", "violations": res.metrics.n_violations,
                    "max violation [m]": res.metrics.max_violation,
                    "controller warnings": ", ".join(sorted({w.category.__name__ for w in caught})) or "-"})
        rows.append(row)
columns = [(k, k) for k in ("signal", "model", "model error", "cost ratio", "violations", "max violation [m]",
                            "controller warnings")]
display(Markdown(table(rows, columns)))

# %% [markdown]
# The equations behind three of the rows:

# %%
for key in [("Sinusoid @ 10 Hz", "SINDYc"), ("Sinusoid @ 10 Hz", "DMDc"), ("PRBS", "SINDYc")]:
    if key in noisy_models:
        print(f"{key[1]} fitted on the noisy {key[0]} record:")
        print(noisy_models[key].equations(), "\n")

# %% [markdown]
# Reading the table:
#
# * the step is refused outright: a constant input is not informative;
# * the broadband PRBS and random records, and the large, slow 0.5 Hz sinusoid, give
#   models whose MPC behaves exactly like the oracle's;
# * the 10 Hz sinusoid and the 2–10 Hz Schroeder sweep put their energy where the cart
#   hardly moves (the position responds as $1/\omega^2$: millimetres at 10 Hz, below
#   the 5 cm noise). SINDYc then drops the velocity from $\dot p$ altogether: its
#   model says the position cannot be changed, the controller warns that the model
#   has no stabilising Riccati solution (`RiccatiWarning`: the position is not
#   controllable), and the cart never leaves 0 (cost ratio 6.9). DMDc instead finds a
#   strongly damped velocity ($A_{22} \approx 0.72$ instead of 1): its MPC expects
#   the cart to slow down by itself, needs a fallback at some step
#   (`ControllerWarning`), brakes too late and hits the wall.
#
# The cost ratio is not very sensitive on this task, because the manoeuvre is limited
# by the ±10 N bound (nearly bang-bang whatever the model); the damage shows as
# violations or as a cart that does not move. A ratio just *below* 1 next to a wall
# hit is no paradox: the quadratic cost knows nothing of the wall, which stops the
# cart for free — that is why every result also counts the violations. *An informative experiment excites the
# plant in the frequency band the controller will use, with a good signal-to-noise
# ratio.*

# %% [markdown]
# ## 6. Control: LQR and MPC on each model, on the true cart
#
# The task (`ic.control.cart_task`) is the notes' one: from rest at 0 to 29 m, with
# $|F| \le 10$ N and the position kept below 29.75 m (a margin in front of the wall
# at 30 m). The cost is $\sum_k (x_k - x_{ref})^\top Q (x_k - x_{ref}) + R F_k^2$ with
# $Q = \mathrm{diag}(1, 0.01)$, $R = 0.001$: the force is cheap, so the best
# manoeuvre is nearly time-optimal and limited by the force bound.
#
# * **LQR** (saturated): $F = \mathrm{clip}(-K (x - x_s))$; it knows the force limit
#   only through the clip and the wall not at all.
# * **MPC** (linear, OSQP): optimises the next 45 steps (1.5 s) under the bounds at
#   every step.
#
# Each controller is built on SINDYc, on DMDc (both fitted on the clean PRBS data
# above), and on the true model — the oracle. The cost ratio is the cost on the true
# cart divided by the oracle's cost for the same controller kind.

# %%
print(task)
models = {"SINDYc": sindyc, "DMDc": dmdc, "true model": true_model}
results = {}
for kind in ("lqr", "mpc"):
    oracle = ic.run_closed_loop(plant, ic.make_controller(kind, true_model, task), task,
                                n_steps=N_CLOSED_LOOP, seed=0, x0=[0.0, 0.0])
    for name, model in models.items():
        ctrl = ic.make_controller(kind, model, task)
        results[kind, name] = ic.run_closed_loop(plant, ctrl, task, n_steps=N_CLOSED_LOOP, seed=0,
                                                 x0=[0.0, 0.0], oracle=oracle)

rows = []
for (kind, name), res in results.items():
    m = res.metrics
    rows.append({"controller": kind.upper(), "model": name, "cost": m.cost, "cost ratio": f"{m.cost_ratio:.4f}",
                 "violations": m.n_violations, "max violation [m]": m.max_violation,
                 "settling [s]": m.settling_time, "solve p95 [ms]": 1e3 * m.solve_time_p95})
display(Markdown(table(rows)))

# %% [markdown]
# Both identified models give exactly the oracle's closed loop (cost ratio 1.0000):
# on this plant, with informative noise-free data, identification is a solved
# problem. What differs is the *controller*. The saturated LQR brakes too late and
# hits the wall (the maximum violation of 0.25 m is the wall itself, where the plant
# stops the cart dead); MPC sees the bound 1.5 s ahead and brakes in time. The LQR's
# cost is even slightly lower — the wall brakes for free — which is why the bounds
# are counted separately. In the figures the MPC runs on SINDYc and DMDc lie exactly
# under the oracle's.

# %%
fig = ic.plotting.plot_closed_loop(
    {"MPC on SINDYc": results["mpc", "SINDYc"], "MPC on DMDc": results["mpc", "DMDc"],
     "LQR on SINDYc": results["lqr", "SINDYc"], "MPC on true model (oracle)": results["mpc", "true model"]},
    title="Cart: from 0 to 29 m on the true plant (red: bounds)")

# %%
fig = ic.plotting.plot_closed_loop_phase(
    {"MPC on DMDc": results["mpc", "DMDc"], "LQR on DMDc": results["lqr", "DMDc"],
     "MPC oracle": results["mpc", "true model"]},
    title="Cart: closed-loop phase portraits")
ax = fig.axes[0]
ax.axvline(task.x_max[0], color="red", lw=0.8, label="position bound 29.75 m")
ax.axvline(30.0, color="black", lw=2, label="wall 30 m")
ax.set_xlim(15.0, 30.5)  # the braking phase, where the controllers differ
ax.legend(fontsize="small", loc="lower left");

# %% [markdown]
# Is the MPC real-time? Each `act` call is timed; the budget is one sampling period
# (33 ms).

# %%
fig = ic.plotting.plot_solve_times({f"{k.upper()} on {n}": r for (k, n), r in results.items() if n != "true model"},
                                   title="Cart: controller wall time per step")

# %% [markdown]
# ## 7. Summary
#
# * With the notes' settings both SINDYc (identity library) and DMDc recover the
#   cart's exact equations from 500 PRBS samples — once the transitions where the
#   cart hits a limit are left out, and with the library evaluated at the midpoint of
#   each hold interval.
# * Open-loop scores must be read with care: the notes' free-run MSEs measured the
#   speed limit and the wall of the validation experiment, not the model errors; the
#   true model scores just as badly.
# * Which excitation is used starts to matter as soon as the data is noisy: the
#   signal must excite the band the controller works in.
# * In closed loop both models are as good as the truth (cost ratio 1.000). On this
#   plant the choice of *controller* decides: only MPC respects the wall.
#
# The pendulum notebook (`pendulum_exercise.ipynb`) solves the notes' closing exercise
# on a plant where none of this comes for free.

# %%
print(f"notebook run time: {time.perf_counter() - t_start:.1f} s (smoke mode: {SMOKE})")
