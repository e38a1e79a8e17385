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
# # Swinging the cart-pole up with an identified model
#
# The pendulum exercise balances a pole that starts almost upright. Here the pole
# starts **hanging down**, and the controller has to swing it up over half a circle
# and catch it at the top, with the force bounded at 10 N and the cart on a ±2.4 m
# track. A model fitted near one operating point cannot do that: it has to be right
# over the whole circle.
#
# 1. Data for the whole circle: energy-pumping excitation.
# 2. SINDYc with the rational circle library recovers the cart-pole's equations.
# 3. NMPC on that model swings the true plant up, next to NMPC on the true model.
# 4. A linear model (DMDc) on the same data cannot, and why.
#
# Only the public API of `idcontrol` is used.

# %%
import os
import time
import warnings

import numpy as np

import idcontrol as ic
from idcontrol import plotting

# The tests run this notebook in a reduced mode (less data, a shorter run); the
# numbers quoted in the text are those of the full run.
SMOKE = os.environ.get("IDCONTROL_NOTEBOOK_SMOKE", "0") == "1"
N_TRAIN = 300 if SMOKE else 1000    # energy-pumping samples (0.02 s each)
N_STEPS = 220 if SMOKE else 350     # closed-loop steps (7 s in the full run)
t_start = time.perf_counter()

# %% [markdown]
# ## 1. Data that covers the circle
#
# Small random inputs about the hanging rest never bring the pole near the top.
# `EnergyPumping` drives the pole's energy toward random target levels, from swings of
# about 70° to turns over the top, while a PD term keeps the cart on the track.

# %%
env = ic.make_env("pendulum_swingup", max_steps=10_000)
data = ic.collect(env, ic.signals.EnergyPumping.for_plant(env), n_steps=N_TRAIN, seed=0)
wrapped = np.angle(np.exp(1j * data.x[:, 2]))
print(f"{len(data.u)} samples; "
      f"smallest |angle from upright|: {np.min(np.abs(wrapped)):.2f} rad")
fig = plotting.plot_trajectory(data, title="energy-pumping data")

# %% [markdown]
# ## 2. The cart-pole's equations, identified
#
# The accelerations of a cart-pole are rational in cos θ: a numerator of terms in
# cos θ, sin θ, θ̇² and F over 1 + D cos² θ. SINDYc's `library="circle"` holds those
# terms, and `denominator="circle"` fits the rational form by multiplying the
# denominator out (one sparse regression per equation). The plant is an explicit Euler
# step, hence `discrete=True`.

# %%
model = ic.identify("sindyc", data, library="circle", degree=2, denominator="circle", discrete=True)
print(model.equations())

# %% [markdown]
# ## 3. Swing-up on the true plant
#
# NMPC with a 120-step horizon (2.4 s), on the identified model and on the true model
# (the oracle), both acting on the true plant from hanging. The first solve from
# hanging needs about 200 IPOPT iterations, hence `max_iter=1000`.

# %%
task = ic.control.TASKS["pendulum_swingup"]()
runs = {}
for name, m in (("SINDYc (rational)", model), ("true model", ic.identify("true", plant="pendulum_swingup"))):
    ctrl = ic.make_controller("nmpc", m, task, max_iter=1000)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ic.errors.ControllerWarning)
        runs[name] = ic.run_closed_loop(ic.make_env("pendulum_swingup", max_steps=N_STEPS), ctrl, task,
                                        n_steps=N_STEPS, seed=0, x0=(0.0, 0.0, np.pi, 0.0))
for name, res in runs.items():
    m = res.metrics
    print(f"{name:18s} success {m.success}, upright from {m.time_to_upright} s, cost {m.cost:.1f}, "
          f"solve p50 {1e3 * m.solve_time_median:.1f} ms")
print(f"cost ratio: {runs['SINDYc (rational)'].metrics.cost / runs['true model'].metrics.cost:.4f}")

# %%
fig = plotting.plot_filmstrip(runs["SINDYc (rational)"], title="NMPC on the identified model")

# %%
fig = plotting.plot_closed_loop(runs, title="swing-up on the true plant")

# %% [markdown]
# ## 4. A linear model cannot do it
#
# DMDc fits one linear map to the same data. Hanging and upright are two equilibria
# with opposite stability, and a linear model has one: whatever it predicts near the
# top is wrong near the bottom. NMPC on it plans with the wrong dynamics; the pole
# may pass the top, but it is not caught and held there.

# %%
dmdc = ic.identify("dmdc", data)
ctrl = ic.make_controller("nmpc", dmdc, task, max_iter=1000)
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    lin = ic.run_closed_loop(ic.make_env("pendulum_swingup", max_steps=N_STEPS), ctrl, task, n_steps=N_STEPS,
                             seed=0, x0=(0.0, 0.0, np.pi, 0.0))
print(f"DMDc + NMPC: success {lin.metrics.success}, terminated {lin.metrics.terminated}, "
      f"closest to upright {np.min(np.abs(np.angle(np.exp(1j * lin.x[:, 2])))):.2f} rad, "
      f"|angle from upright| over the last second: {np.max(np.abs(np.angle(np.exp(1j * lin.x[-50:, 2])))):.2f} rad")
fig = plotting.plot_filmstrip(lin, title="NMPC on DMDc")

# %% [markdown]
# `idcontrol run swingup` repeats this over ten seeds for every identifier (see
# `docs/swingup.md` for the table).

# %%
print(f"notebook run time: {time.perf_counter() - t_start:.1f} s (smoke mode: {SMOKE})")
