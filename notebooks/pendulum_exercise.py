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
# # The inverted-pendulum exercise, solved
#
# The course notes end with an exercise:
#
# > **Exercise 7 (Inverted Pendulum).** Use the SINDYc and/or DMDc method to fit a
# > model on the data collected from the inverted pendulum environment.
#
# and, earlier, **Exercise 6**: *how do we evaluate the fitted model of the system?*
# This notebook answers both, and then the question the notes only state in words:
# is the model good enough *for control*? A model is judged here by building
# controllers on it and running them on the true plant, next to the same controllers
# built on the true model (the *oracle*).
#
# 1. The plant is unstable: open-loop excitation fails, closed-loop excitation works.
# 2. SINDYc (two libraries), DMDc (two estimators) and EDMDc fitted on the same data.
# 3. Exercise 6: their open-loop scores, and what those scores miss.
# 4. LQR, linear MPC and nonlinear MPC on every model, on the true pendulum; a table
#    of closed-loop cost ratios.
# 5. Which model is good enough for control, and why.
# 6. The same from position sensors only: tasks on outputs, output feedback and the
#    same-measurement oracle.
#
# Only the public API of `idcontrol` is used.

# %%
import os
import time
import warnings

import casadi as ca
import matplotlib.pyplot as plt
import numpy as np
from IPython.display import Markdown, display

import idcontrol as ic
from idcontrol.scenarios.common import table

# The tests run this notebook in a reduced mode (less data, shorter runs); the
# numbers quoted in the text are those of the full run.
SMOKE = os.environ.get("IDCONTROL_NOTEBOOK_SMOKE", "0") == "1"
N_EPISODE = 150 if SMOKE else 500     # samples per closed-loop training episode (10 s at 50 Hz)
N_EPISODES = 1 if SMOKE else 2        # training episodes
N_OPEN_LOOP = 3 if SMOKE else 10      # open-loop episodes tried in section 2
N_CLOSED_LOOP = 40 if SMOKE else 250  # closed-loop steps (5 s)
HORIZON = 10 if SMOKE else 40         # MPC / NMPC horizon, steps (0.8 s)

# Sensor noise of the rig (standard deviations): 3 mm, 1 cm/s, 0.1 degree, 0.01 rad/s.
SENSOR_NOISE = np.array([0.003, 0.01, 0.002, 0.01])

plt.rcParams["figure.dpi"] = 85
# Controllers warn once per run when they use a fallback input; the results record
# it anyway (metrics.n_fallbacks), and the tables below report it.
warnings.filterwarnings("ignore", category=ic.control.ControllerWarning)
t_start = time.perf_counter()

# %% [markdown]
# ## 1. The plant and the task
#
# The plant is a pole on a cart (Gymnasium's CartPole equations, with a continuous
# force): state $[x, \dot x, \theta, \dot\theta]$ (m, m/s, rad with 0 upright, rad/s),
# input the force on the cart (N, clipped at ±10 N), $\Delta t = 0.02$ s. The episode
# ends when the cart leaves ±3 m or the pole leans more than 24°.
#
# The task (`ic.control.pendulum_task`): start with the pole leaning 0.1 rad (6°),
# bring the cart to $x = 1$ m and keep the pole up, with the cost
# $\sum_k (x_k - x_{ref})^\top Q (x_k - x_{ref}) + R u_k^2$, $Q = \mathrm{diag}(10, 1,
# 10, 1)$, $R = 0.1$, and soft bounds at 90 % of the termination limits.
#
# All identification data below is recorded through a noisy sensor (standard
# deviations 3 mm, 1 cm/s, 0.1° and 0.01 rad/s). On noise-free simulated data every
# method of this notebook recovers the pendulum near upright so well that all cost
# ratios are 1.000 and there would be nothing to compare.
#
# Upright is an unstable equilibrium. The linearisation of the true model there has
# a real eigenvalue outside the unit circle:

# %%
env = ic.make_env("pendulum", max_steps=max(N_EPISODE, N_CLOSED_LOOP))
true_model = ic.identify("true", plant="pendulum")
print(env.unwrapped.params)
spec = ic.spectrum(true_model, np.zeros(4), np.zeros(1))
print(spec.table())
s_unstable = float(spec.continuous.real.max())
print(f"\nunstable pole s = {s_unstable:.2f} 1/s: deviations grow by e every {1 / s_unstable:.2f} s "
      f"and double every {np.log(2) / s_unstable:.2f} s")

# %% [markdown]
# ## 2. Why open-loop excitation fails
#
# On the cart we applied a signal and recorded the response. Try that here, with the
# same kinds of signal and modest amplitudes, starting exactly upright at rest:

# %%
open_loop_signals = {
    "Step 1 N": ic.signals.Step(amplitude=1.0),
    "PRBS ±3 N": ic.signals.PRBS(amplitude=3.0, min_hold=3),
    "Schroeder sweep (P = 2 N²)": ic.signals.SchroederSweep(n_harmonics=5, power=2.0),
}
open_loop = {name: ic.collect(env, sig, n_steps=N_EPISODE, seed=0, x0=np.zeros(4))
             for name, sig in open_loop_signals.items()}
display(Markdown(table([{"signal": name, "requested [s]": N_EPISODE * env.unwrapped.dt,
                         "recorded [s]": tr.n_steps * tr.dt, "why it stopped": tr.metadata["stop_reason"],
                         "final angle [deg]": np.degrees(tr.x[-1, 2])} for name, tr in open_loop.items()])))

fig = ic.plotting.plot_trajectory(open_loop, title="Pendulum, open-loop excitation: the pole falls in < 1 s")
theta_max = env.unwrapped.params.theta_threshold
for ax in fig.axes[2:3]:
    ax.axhline(theta_max, color="red", lw=0.8)
    ax.axhline(-theta_max, color="red", lw=0.8)
    ax.text(0.0, theta_max, " 24°: episode ends", va="bottom", fontsize="small", color="red")

# %% [markdown]
# Every experiment ends in under a second, with the pole past 24°. With an
# unstable pole (deviations double every 0.25 s) this is unavoidable: whatever the
# signal, the unstable mode takes over, and
#
# * the record is short and ends when the plant terminates, so the signal cannot be
#   designed: the Schroeder sweep's low harmonics are never applied;
# * the data shows the *fall* — large angles, dominated by one growing mode — and not
#   the neighbourhood of upright where the controller will work;
# * on a real rig every experiment ends in a crash.
#
# Collecting many such falls does give some data. Ten PRBS episodes with the rig's
# sensor noise, and the two simplest models fitted on them, judged by an LQR built on
# each model (cost ratio to LQR on the true model; `inf` means the pole fell):

# %%
task = ic.control.pendulum_task(horizon=HORIZON)
X0 = np.array([0.0, 0.0, 0.1, 0.0])   # the task's start: pole leaning 0.1 rad
plant = ic.make_env("pendulum", max_steps=N_CLOSED_LOOP)


def closed_loop(kind, model, oracle=None, x0=X0):
    """Run a controller of `kind` built on `model` on the true pendulum."""
    ctrl = ic.make_controller(kind, model, task)
    return ic.run_closed_loop(plant, ctrl, task, n_steps=N_CLOSED_LOOP, seed=0, x0=x0, oracle=oracle)


def fmt_ratio(res):
    r = res.metrics.cost_ratio
    return "inf (fell)" if res.terminated else f"{r:.3f}"


oracle_lqr = closed_loop("lqr", true_model)
noisy_env = ic.make_env("pendulum", max_steps=N_EPISODE, measurement_noise=SENSOR_NOISE, noise_seed=3)
falls = [ic.collect(noisy_env, ic.signals.PRBS(amplitude=3.0, min_hold=3), n_steps=N_EPISODE, seed=s)
         for s in range(N_OPEN_LOOP)]
print(f"{len(falls)} open-loop episodes, {sum(tr.n_steps for tr in falls)} samples in all, "
      f"longest {max(tr.n_steps for tr in falls) * falls[0].dt:.2f} s")
rows = []
for name, options in {"DMDc": {}, "SINDYc (identity library)": {"library": "identity"}}.items():
    model = ic.identify(name.split()[0].lower(), falls, **options)
    res = closed_loop("lqr", model, oracle_lqr)
    target = ic.make_controller("lqr", model, task)  # its target: the model's own steady state at x = 1 m
    rows.append({"model fitted on the falls": name, "LQR cost ratio": fmt_ratio(res),
                 "final x [m]": res.x[-1, 0], "settling [s]": res.metrics.settling_time,
                 "model's steady angle [deg]": np.degrees(target.x_s[2]), "model's steady force [N]": target.u_s[0]})
display(Markdown(table(rows)))

# %% [markdown]
# The least-squares DMDc model of the falls is poor: its LQR holds the pole but
# stops short of the target, at about twice the oracle's cost. The last two columns
# say why: every controller regulates to its *model's* steady state at the target,
# and the couplings DMDc fitted to the noisy falls put that "equilibrium" at a pole
# leaning several degrees, held by a constant push — no equilibrium of the real
# plant. SINDYc's sparse
# regression happens to survive this data. Neither changes the verdict on the
# *experiment*: ten crashes for 13 seconds of data, most of it on the way down.
#
# ### Closed-loop excitation
#
# The fix is to identify the plant while it is being stabilised. A rough
# first-principles model is enough for that (here: a finite-difference linearisation
# of the plant's nominal step — the role a back-of-the-envelope model plays on a real
# rig), with an LQR gain $K$ from it, and a *dither* $d_k$ added on top:
#
# $$ u_k = -K x_k + d_k . $$
#
# The feedback keeps the pole up for as long as we like; the dither (a PRBS of ±3 N
# held for 3 steps) keeps the data informative. The identified model does not
# inherit $K$: $K$ only has to work, not to be good.

# %%
DITHER = 3.0
excitation = ic.signals.closed_loop_excitation(env, dither=ic.signals.PRBS(amplitude=DITHER, min_hold=3))
print("K =", np.round(excitation.gain, 2))
train = [ic.collect(noisy_env, excitation, n_steps=N_EPISODE, seed=s) for s in range(N_EPISODES)]
validation = ic.collect(noisy_env, excitation, n_steps=N_EPISODE, seed=7)
for tr in train + [validation]:
    print(tr, "|", tr.metadata["stop_reason"], "| max |theta| = %.1f deg" % np.degrees(np.abs(tr.x[:, 2]).max()))
print(ic.informativity(train).message)

# %%
fig = ic.plotting.plot_trajectory(train[0], title="Pendulum, closed-loop excitation: 10 s with the pole up "
                                                  "(LQR on nominal physics + PRBS dither)")

# %% [markdown]
# The pole now stays within a few degrees of upright for the whole record: exactly
# the region the controller will work in.
#
# Why the dither, and how large? Without it the input is an exact linear function of
# the measured state, $u = -K x$: the regression matrix $[X\;U]$ is singular and the
# data cannot tell the effect of $u$ from that of $x$: since $u + Kx = 0$ on the data,
# $(A + EK,\; B + E)$ predicts it exactly as well as $(A, B)$, for any matrix $E$. A small dither makes the matrix invertible, but the part of $u$ that is
# independent of $x$ then competes with the sensor noise. A sweep of the dither
# amplitude, with the closed-loop verdict (LQR on each model, from the task's start):

# %%
rows = []
for amplitude in ((0.0, 3.0) if SMOKE else (0.0, 0.3, 1.0, 3.0, 5.0)):
    exc = ic.signals.closed_loop_excitation(env, dither=ic.signals.PRBS(amplitude=amplitude, min_hold=3))
    data = [ic.collect(noisy_env, exc, n_steps=N_EPISODE, seed=s, x0=[0.0, 0.0, 0.05, 0.0])
            for s in range(N_EPISODES)]
    info = ic.informativity(data)
    row = {"dither [N]": amplitude, "cond [X U]": info.condition_number, "informative": info.informative}
    with warnings.catch_warnings(record=True) as caught:  # what the controllers say about the models
        warnings.simplefilter("always")
        for name, options in {"DMDc": {}, "SINDYc": {"library": "identity"}}.items():
            model = ic.identify(name.lower(), data, **options)
            row[f"{name}: LQR cost ratio"] = fmt_ratio(closed_loop("lqr", model, oracle_lqr))
    row["controller warnings"] = ", ".join(sorted({w.category.__name__ for w in caught})) or "-"
    rows.append(row)
display(Markdown(table(rows)))

# %% [markdown]
# With no dither the data is rejected by the conditioning test, and the models are
# arbitrary along the direction $u = -Kx$ (one of them even has no stabilising
# Riccati solution: `RiccatiWarning`). Between 0.3 N and 1 N the data passes the
# test — $[X\;U]$ is well conditioned — yet the DMDc model's LQR drops the pole:
# *informative in the rank sense is not informative enough*. From 3 N on both models
# work. We use 3 N from here on.
#
# ## 3. Identification (Exercise 7)
#
# Five models, all fitted on the same two closed-loop training episodes (20 s, with
# sensor noise):
#
# * **SINDYc, identity library**: $\dot x = \Xi\,[x, \dot x, \theta, \dot\theta, u]^\top$,
#   sparse; a linear model.
# * **SINDYc, physics library**: the identity terms plus the terms that appear in the
#   cart-pole's equations: $\sin\theta$, $u\cos\theta$, $\dot\theta^2 \sin\theta$.
#   idcontrol accepts custom terms as `(name, numpy_function, casadi_function)`, so
#   that NMPC can use the fitted model symbolically.
# * **DMDc** (least squares, pykoopman): $x_{k+1} = A x_k + B u_k$.
# * **DMDc, total least squares**: the same model, but an estimator that accounts for
#   noise on the states (least squares assumes the regressors are exact, and noisy
#   regressors bias it towards too much damping).
# * **EDMDc**: DMDc on lifted observables $z = [x, \sin\theta, \cos\theta,
#   \dot\theta^2\sin\theta]$ (idcontrol's default lifting for an angle), linear in $z$.

# %%
def term(name, f):
    """A SINDYc library term from one formula written for both numpy (columns) and CasADi (symbols)."""
    return (name, lambda x, u: f(x.T, u.T, np), lambda x, u: f(x, u, ca))


physics_terms = [
    term("sin(theta)", lambda x, u, m: m.sin(x[2])),
    term("force cos(theta)", lambda x, u, m: u[0] * m.cos(x[2])),
    term("theta_dot^2 sin(theta)", lambda x, u, m: x[3] ** 2 * m.sin(x[2])),
]

t0 = time.perf_counter()
models = {
    "SINDYc (identity)": ic.identify("sindyc", train, library="identity"),
    "SINDYc (physics)": ic.identify("sindyc", train, library=["identity"] + physics_terms),
    "DMDc": ic.identify("dmdc", train),
    "DMDc (TLS)": ic.identify("dmdc", train, method="tls", noise_std=SENSOR_NOISE),
    "EDMDc": ic.identify("edmdc", train),
}
print(f"five models fitted in {time.perf_counter() - t0:.1f} s\n")
A_true, B_true = true_model.linearize(np.zeros(4), np.zeros(1))
dt = env.unwrapped.dt
print("the true model near upright (explicit Euler, so A = I + dt * Jacobian):")
print("(x_dot)' ≈ %.3f theta %+.3f force;  (theta_dot)' ≈ %.3f theta %+.3f force\n"
      % (A_true[1, 2] / dt, B_true[1, 0] / dt, A_true[3, 2] / dt, B_true[3, 0] / dt))
for name in ("SINDYc (identity)", "SINDYc (physics)"):
    print(f"{name}, threshold chosen by cross-validation: {models[name].info['threshold']}")
    print(models[name].equations(), "\n")
print(models["DMDc"].equations())

# %% [markdown]
# The identity-library SINDYc model is close to the linearised cart-pole:
# $\dot x = \dot x$ and $\dot\theta = \dot\theta$, $\ddot\theta \approx 8.3\,\theta -
# 0.75\,u$ (truth: $7.9\,\theta - 0.73\,u$). It has *dropped* the $-0.72\,\theta$ term
# of $\ddot x$: with the pole within a few degrees of upright that term is small
# against the noise, below the sparsity threshold. Keep that in mind for the closed
# loop.
#
# The physics library shows the trap of a rich library on narrow data. Within a few
# degrees of upright, $\theta$ and $\sin\theta$ differ by less than the noise, and so
# do $u$ and $u\cos\theta$: the regression cannot tell them apart and spreads the
# effect over both, with large coefficients of opposite signs that cancel on the
# data ($297\,\theta - 288\,\sin\theta$). The fit is as good as the linear one *on the
# data*; what it does away from the data, nobody knows.

# %% [markdown]
# ## 4. Exercise 6: how good are the models, open loop?
#
# `ic.evaluate_model` on the separate validation episode (also closed-loop, also
# noisy) gives one-step, k-step and free-run errors, normalised by each state's
# standard deviation (NRMSE). We add the true model as a reference and the model's
# unstable pole (the continuous-time eigenvalue of its linearisation at upright).

# %%
evaluated = {**models, "true model": true_model}
scores = {name: ic.evaluate_model(model, validation, horizons=(1, 10, HORIZON)) for name, model in evaluated.items()}
print(scores["DMDc"].summary())

# %%
rows = []
for name, s in scores.items():
    pole = ic.spectrum(evaluated[name], np.zeros(4), np.zeros(1)).continuous.real.max()
    rows.append({"model": name, "1-step NRMSE theta": s.one_step_nrmse_per_state[2],
                 f"{HORIZON}-step NRMSE theta": s.k_step(HORIZON)[2], f"{HORIZON}-step NRMSE x": s.k_step(HORIZON)[0],
                 "free-run fit theta [%]": s.fit_percent_per_state[2], "unstable pole [1/s]": pole})
display(Markdown(table(rows)))

# %% [markdown]
# What these scores say, and what they miss:
#
# * **One step** is at the noise floor for every model — the true model included.
#   On noisy data a one-step score cannot separate a good model from a poor one.
# * **The free run** is hopeless for every model, the true model included (a free-run
#   fit of minus millions of percent). The validation data was recorded under
#   feedback; replaying its inputs open loop lets the unstable mode grow from any
#   error — even the noise on the initial state — by $e^{2.7 t}$. `evaluate_model`
#   warns about exactly this. A free-run score is meaningless on an unstable plant.
# * **The k-step error at the controller's horizon** (0.8 s) is the meaningful open-loop
#   score here: it is what an MPC relies on. It separates the models a little (0.55
#   to 0.69 on $\theta$, against 0.47 for the true model, whose error is the noise
#   on the initial state grown by the unstable mode).
# * **The unstable pole** tells more: least-squares DMDc and EDMDc put it at
#   2.4 1/s instead of 2.73 — the bias of least squares with noisy regressors
#   towards too much damping (the notes' table of DMD variants lists it). SINDYc and
#   TLS-DMDc are within 7 %.
#
# What no open-loop score tells: *how much worse a controller becomes*. The
# differences of a tenth in NRMSE could mean nothing or a fallen pole. The
# free runs over the first second show the divergence:

# %%
axes = ic.plot_simulation({n: evaluated[n] for n in ("SINDYc (identity)", "DMDc", "EDMDc", "true model")},
                          validation.segment(0, min(50, validation.n_steps)))
axes[0].set_title("Pendulum: free runs from the first (noisy) validation state, first second");

# %% [markdown]
# ## 5. Is the model good enough for control?
#
# Each model gets three controllers, all built by `ic.make_controller` and run for
# 5 s on the true (noise-free) pendulum from the task's start:
#
# * **LQR**: saturated linear feedback about the model's steady state for $x = 1$ m;
# * **MPC**: linear MPC on the model's linearisation there (OSQP), horizon 0.8 s,
#   with the bounds;
# * **NMPC**: nonlinear MPC on the model itself (CasADi/IPOPT, multiple shooting).
#
# The oracle of each controller kind is the same controller on the true model; the
# cost ratio is the model's closed-loop cost over the oracle's (1 is perfect; `inf`
# means the pole fell).

# %%
oracles = {kind: closed_loop(kind, true_model) for kind in ("lqr", "mpc", "nmpc")}
results = {}
t0 = time.perf_counter()
for name, model in models.items():
    for kind in ("lqr", "mpc", "nmpc"):
        results[name, kind] = closed_loop(kind, model, oracles[kind])
print(f"{len(results)} closed-loop runs in {time.perf_counter() - t0:.1f} s")
print("oracle costs:", {k.upper(): round(r.cost, 2) for k, r in oracles.items()})

# %%
fig = ic.plotting.plot_closed_loop(
    {"NMPC on SINDYc (identity)": results["SINDYc (identity)", "nmpc"], "NMPC on DMDc": results["DMDc", "nmpc"],
     "NMPC on EDMDc": results["EDMDc", "nmpc"], "NMPC on true model (oracle)": oracles["nmpc"]},
    title="Pendulum: cart to 1 m with the pole up, on the true plant (red: bounds)")
fig.axes[0].legend(loc="lower right", fontsize="small", ncol=2);

# %% [markdown]
# All controllers keep the pole up and bring the cart to 1 m. On the least-squares
# DMDc and EDMDc models the cart overshoots by about 15 cm and swings back slowly;
# on SINDYc (identity) it lies on the oracle's, despite the $\ddot x$ term SINDYc
# dropped. The phase portrait of the pole shows the same:

# %%
fig = ic.plotting.plot_closed_loop_phase(
    {"NMPC on SINDYc (identity)": results["SINDYc (identity)", "nmpc"], "NMPC on DMDc": results["DMDc", "nmpc"],
     "NMPC oracle": oracles["nmpc"]}, 2, 3, title="Pendulum: pole angle phase portrait (closed loop)")

# %% [markdown]
# How much computation does each controller need? The budget is one sampling period
# (20 ms).

# %%
display(Markdown(table([{"controller": kind.upper(),
                         "median [ms]": 1e3 * np.median([results[n, kind].metrics.solve_time_median for n in models]),
                         "worst p95 [ms]": 1e3 * max(results[n, kind].metrics.solve_time_p95 for n in models),
                         "worst max [ms]": 1e3 * max(results[n, kind].metrics.solve_time_max for n in models)}
                        for kind in ("lqr", "mpc", "nmpc")])))
fig = ic.plotting.plot_solve_times(
    {f"{kind.upper()} on SINDYc (physics)": results["SINDYc (physics)", kind] for kind in ("lqr", "mpc", "nmpc")},
    title="Pendulum: controller wall time per step (budget 20 ms)")

# %% [markdown]
# ### The closing table: closed-loop cost ratios

# %%
def ratio_table(res_by_model_kind, names):
    rows = []
    for name in names:
        row = {"model": name}
        for kind in ("lqr", "mpc", "nmpc"):
            res = res_by_model_kind[name, kind]
            row[kind.upper()] = fmt_ratio(res) + (" *" if res.metrics.n_fallbacks else "")
        rows.append(row)
    return table(rows)


display(Markdown(ratio_table(results, models)))
if any(r.metrics.n_fallbacks for r in results.values()):
    print("* : the controller used a fallback input at some step (solver failure)")

# %% [markdown]
# ### A stress test: a start outside the data
#
# The training data never leaned more than about 6°. Start instead at 0.3 rad (17°),
# where the nonlinear terms matter and every model extrapolates:

# %%
X0_FAR = np.array([0.0, 0.0, 0.3, 0.0])
oracles_far = {kind: closed_loop(kind, true_model, x0=X0_FAR) for kind in ("lqr", "mpc", "nmpc")}
results_far = {(name, kind): closed_loop(kind, model, oracles_far[kind], x0=X0_FAR)
               for name, model in models.items() for kind in ("lqr", "mpc", "nmpc")}
display(Markdown(ratio_table(results_far, models)))

# %% [markdown]
# Most models extrapolate gracefully to 17°. The one that does not is EDMDc under
# LQR: that gain acts on the lifted state, including $\sin\theta$, $\cos\theta$ and
# $\dot\theta^2\sin\theta$, whose values at 17° the data never showed (NMPC and MPC
# on the same model do much better). The physics-library SINDYc model now costs a
# little more under NMPC than under LQR: NMPC is the controller that trusts the
# model's nonlinear terms, and those are the ones the data did not pin down.
#
# ## 6. Discussion: which model is good enough, and why?
#
# * **Every model is good enough to stabilise the pendulum** when the data was
#   recorded in closed loop with a sufficient dither: no pole falls. Open-loop data
#   (section 2) and a too-small dither are what break identification, not the choice
#   of method.
# * **The sparse SINDYc model with the identity library is as good as the truth**
#   (cost ratio within 0.2 % for all three controllers), although it dropped a term
#   of the dynamics. Sparsity is structure: it sets $\dot x = \dot x$ and
#   $\dot\theta = \dot\theta$ exactly and leaves the noise no room to create
#   spurious couplings; what it dropped is what the controller does not need.
# * **Least-squares DMDc and EDMDc cost 8–10 % more.** Their full matrices absorb the
#   sensor noise as biased couplings (errors in the regressors), which moves their
#   unstable pole and makes the cart overshoot. Accounting for the noise (TLS) fixes
#   DMDc completely: same model class, better estimator. EDMDc's extra observables do
#   not help on this data — near upright the pendulum *is* linear, and the lifting
#   only adds regressors for the noise to bias and, off the data, for the LQR gain to
#   misuse.
# * **A richer library is not a better model.** The physics library fits the data as
#   well as the identity one, but its cancelling $\theta$/$\sin\theta$ coefficients are
#   set by the noise, not by the physics. Near the data it does not matter; far from
#   it, the controller that uses the nonlinear terms (NMPC) is the one that pays.
# * **NMPC buys nothing here** over MPC and LQR: near upright the model's
#   nonlinearity is irrelevant, and NMPC costs more than ten times MPC's computation
#   per step (inside the 20 ms budget, except sometimes on its first, cold solve).
# * **Exercise 6, answered.** On an unstable plant evaluate a model by its k-step
#   error at the horizon the controller will use, and by its unstable pole; never by
#   a free run, and not by one-step errors on noisy data. The open-loop ranking here
#   (TLS-DMDc and SINDYc ahead of least-squares DMDc and EDMDc) does match the
#   closed-loop one, but the open-loop numbers cannot say whether a difference of
#   0.1 in NRMSE means 0.2 % or a fallen pole. Only the closed loop can — which is
#   what the notes say matters: a model is good enough when the controller built on
#   it performs like the one built on the truth.

# %% [markdown]
# ## 7. From position sensors only
#
# A real cart-pole has encoders for the cart position and the pole angle, not for the
# velocities. Everything above can be done from those two sensors alone; the true state is
# then read only to score the run.
#
# **Data.** The closed-loop excitation needs the state it feeds back. On a plant that
# measures outputs, `closed_loop_excitation` puts a Kalman filter on the plant's nominal
# linearisation between the encoders and the LQR (an `OutputFeedback`); the dither is the
# same ±3 N PRBS, the encoders have the rig's noise (3 mm, 0.1°).

# %%
POSITIONS = ("x", "theta")
ENCODER_NOISE = SENSOR_NOISE[[0, 2]]
encoders = ic.make_env("pendulum", observe=POSITIONS, measurement_noise=ENCODER_NOISE, noise_seed=3,
                       max_steps=N_EPISODE)
excitation_y = ic.signals.closed_loop_excitation(encoders, dither=ic.signals.PRBS(amplitude=3.0, min_hold=3))
position_data = [ic.collect(encoders, excitation_y, n_steps=N_EPISODE, seed=s) for s in range(N_EPISODES)]
print(type(excitation_y).__name__, "->", [f"{tr.n_steps} samples of {tr.output_names}, x is {tr.x}"
                                          for tr in position_data])

# %% [markdown]
# **Models.** Three ways to a state from $(u, y)$: DMDc on delay coordinates
# $z_k = [y_k, y_{k-1}, u_{k-1}]$ (an ARX model), SINDYc on states rebuilt from the
# positions (the rates as forward differences), and N4SID, whose state is latent. The
# cart-pole has order 4; N4SID's order from the singular-value gap is not reliable on noisy
# data, so it is given.
#
# **Task.** The task on the outputs: `pendulum_task().on_outputs(encoders)` weighs and bounds
# the cart position and the pole angle, the cost is on the true plant's $x$ and $	heta$.
# Each model's controller (MPC) acts through a Kalman filter (EKF for SINDYc) with the
# encoders' noise. It is judged against the **same-measurement oracle** (MPC on the true
# model behind an EKF on the same encoders) and against the full-state oracle (MPC on the
# true model fed the true state).

# %%
task_y = ic.control.pendulum_task(horizon=HORIZON).on_outputs(encoders)
rig = ic.make_env("pendulum", observe=POSITIONS, measurement_noise=ENCODER_NOISE, noise_seed=5,
                  max_steps=N_CLOSED_LOOP)
models_y = {
    "DMDc (delays=1)": (ic.identify("dmdc", position_data, delays=1), "kf"),
    "SINDYc (reconstructed)": (ic.identify("sindyc", position_data, reconstruct=True), "ekf"),
    "N4SID (order 4)": (ic.identify("n4sid", position_data, order=4, block_rows=10 if SMOKE else 20), "kf"),
}
same_measurement = ic.closed_loop.same_measurement_oracle(rig, task_y, "mpc", n_steps=N_CLOSED_LOOP, seed=0, x0=X0)
full_state = ic.run_closed_loop(plant, ic.make_controller("mpc", true_model, task_y), task_y, n_steps=N_CLOSED_LOOP,
                                seed=0, x0=X0)
results_y = {}
for name, (model, kind) in models_y.items():
    try:
        est = ic.make_estimator(kind, model, R_v=ENCODER_NOISE**2, data=position_data)
        results_y[name] = ic.run_closed_loop(rig, ic.make_controller("mpc", model, task_y), task_y,
                                             n_steps=N_CLOSED_LOOP, seed=0, x0=X0, estimator=est)
    except ic.errors.IdcontrolError as exc:    # a model too wrong to build a controller on
        results_y[name] = exc


def fmt_y(res, oracle):
    if isinstance(res, Exception):
        return f"no controller ({type(res).__name__})"
    return "inf (fell)" if res.terminated else f"{res.cost / oracle.cost:.3f}"


rows = [{"model": name, "vs same-measurement oracle": fmt_y(res, same_measurement),
         "vs full-state oracle": fmt_y(res, full_state)} for name, res in results_y.items()]
rows.append({"model": "true (same-measurement oracle)", "vs same-measurement oracle": "1.000",
             "vs full-state oracle": fmt_y(same_measurement, full_state)})
display(Markdown(table(rows)))

# %% [markdown]
# From the encoders alone, N4SID with the cart-pole's order is within a few per cent of the
# same-measurement oracle: its oblique projection is not biased by noise on the outputs, and
# its state, whatever its basis, is all a Kalman filter needs. The two models of an
# explicit state drop the pole: both regress on noisy samples (the past outputs in the delay
# vector, the rebuilt rates, where a 3 mm error in one sample is a 15 cm/s error in the rate),
# and least squares with noisy regressors is biased, as it was for the full state in section 3,
# but here the bias lands in the unstable pole. On noise-free encoders all three are within
# 1 % of the oracle (`python examples/outputs_goals.py --goal pendulum`). What not measuring
# the velocities costs is the oracle's last column: the filter on the exact model loses little.

# %%
print(f"notebook run time: {time.perf_counter() - t_start:.1f} s (smoke mode: {SMOKE})")
