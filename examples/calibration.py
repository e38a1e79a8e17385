"""Calibration of the uncertainty identified models carry: the table and the figure of docs/identification.md.

    python examples/calibration.py                 # 3 data seeds, 100 held-out trajectories each
    python examples/calibration.py --quick         # 1 seed, 30 trajectories (a smoke run)
    python examples/calibration.py --bagging       # also pysindy's ensembling of SINDYc

Training data is the benchmark's for ``pendulum_hard`` (``idcontrol.experiment.collect_training_data``:
closed-loop excitation of the pendulum, one episode): "nominal" 500 samples, "low-data" 100 samples,
"noisy" 500 samples with measurement noise of 2 % of the state scales, identified with the benchmark's
noise-robust options (SINDYc smoothed derivatives, DMDc total least squares, EDMDc RTS-smoothed states).
The held-out trajectories are recorded on the true plant, noise-free, under the same kind of excitation
with other seeds: each is 30 steps from a random time of a fresh episode, so its start is a random state
of those the excited plant visits and its inputs are random.

For each model (SINDYc, DMDc, EDMDc), plain or ``ensemble=10``, with and without ``calibrate=30``, the
table gives the share of held-out trajectories inside the predicted 95 % band
(:func:`idcontrol.evaluation.calibration`): averaged over the 30 steps and the 4 states, and at the
worst step (averaged over the states), each the mean over the data seeds; and the band's half width
on the pole angle at step 30.  The figure (``--figure``, default ``calibration.png``) shows the
coverage per step of the calibrated models, per condition.
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np

import idcontrol as ic
from idcontrol.evaluation import calibration
from idcontrol.experiment import Experiment, collect_training_data

HORIZON = 30
LEVEL = 0.95
CONDITIONS = {
    "nominal": dict(n_train=500, train_noise=0.0, options={}),
    "low-data": dict(n_train=100, train_noise=0.0, options={}),
    "noisy": dict(n_train=500, train_noise=0.02,
                  options={"sindyc": {"differentiation": "smoothed"}, "dmdc": {"method": "tls"},
                           "edmdc": {"denoise": "rts"}}),
}
MODELS = ("sindyc", "dmdc", "edmdc")
#: label -> identify keywords
VARIANTS = {"plain": {}, "plain, calibrated": {"calibrate": HORIZON}, "ensemble": {"ensemble": 10},
            "ensemble, calibrated": {"ensemble": 10, "calibrate": HORIZON}}


def held_out_trajectories(n: int, seed: int, horizon: int = HORIZON) -> list:
    """``n`` noise-free pendulum records of ``horizon`` steps, each the end of a fresh excited episode.

    Each episode runs the training data's kind of excitation (LQR plus a PRBS dither of 3 N
    held for at least 3 steps, of another seed) for a random 0 to 199 steps before the
    ``horizon`` steps kept: a random start among the states the excited plant visits, and
    random inputs after it.
    """
    rng = np.random.default_rng(seed)
    out, k = [], 0
    while len(out) < n:
        env = ic.make_env("pendulum")
        policy = ic.signals.closed_loop_excitation(env, dither=ic.signals.PRBS(amplitude=3.0, min_hold=3))
        offset = int(rng.integers(0, 200))
        tr = ic.collect(env, policy, n_steps=offset + horizon, seed=100_000 + 1000 * seed + k)
        k += 1
        if tr.n_steps == offset + horizon:   # an episode the feedback could not hold ends early
            out.append(tr.segment(offset, offset + horizon))
    return out


#: ``--bagging``: pysindy's ensembling of SINDYc, beside the block bootstrap
PYSINDY_VARIANTS = {f"ensemble ({m})": {"ensemble": 10, "ensemble_method": m} for m in ("bagging", "library")}
PYSINDY_VARIANTS.update({f"ensemble ({m}), calibrated": {"ensemble": 10, "ensemble_method": m, "calibrate": HORIZON}
                         for m in ("bagging", "library")})


def measure(seeds, n_held_out, bagging=False):
    """rows[(condition, model, variant)] = list over seeds of (mean, minimum, half width theta, per_step)."""
    rows = {}
    for seed in seeds:
        held = held_out_trajectories(n_held_out, seed)
        for cond, spec in CONDITIONS.items():
            exp = Experiment(plant="pendulum", task="pendulum_hard", identifier="dmdc", controller="mpc",
                             n_train=spec["n_train"], train_noise=spec["train_noise"], seed=seed)
            data = collect_training_data(exp)
            for name in MODELS:
                variants = {**VARIANTS, **(PYSINDY_VARIANTS if bagging and name == "sindyc" else {})}
                for variant, kw in variants.items():
                    t0 = time.perf_counter()
                    try:
                        model = ic.identify(name, data, **spec["options"].get(name, {}), **kw)
                    except ic.IdcontrolError as exc:       # calibrate= refuses when the fold models blow up
                        rows.setdefault((cond, name, variant), []).append(f"{type(exc).__name__}: {exc}")
                        continue
                    cal = calibration(model, held, HORIZON, LEVEL)
                    width = cal.half_width[-1, list(cal.state_names).index("theta")]
                    rows.setdefault((cond, name, variant), []).append(
                        (cal.mean, cal.minimum, width, cal.per_step, cal.method, time.perf_counter() - t0))
                    print(f"  seed {seed} {cond} {name} {variant}: {cal.summary()}", flush=True)
    return rows


def print_table(rows, seeds, n_held_out):
    print(f"coverage of the {100 * LEVEL:g} % band over {HORIZON} steps, {n_held_out} held-out trajectories, "
          f"mean over data seeds {list(seeds)}")
    print("| condition | model | variant | propagation | mean | worst step | half width theta, k=30 [rad] |")
    print("|---|---|---|---|---|---|---|")
    for (cond, name, variant), runs in rows.items():
        vals = [v for v in runs if not isinstance(v, str)]
        if len(vals) < len(runs):
            print(f"| {cond} | {name} | {variant} | refused on {len(runs) - len(vals)} of {len(runs)} seeds | "
                  f"{_scores(vals)} |")
            continue
        print(f"| {cond} | {name} | {variant} | {vals[0][4]} | {_scores(vals)} |")
    for (cond, name, variant), runs in rows.items():
        for v in runs:
            if isinstance(v, str):
                print(f"{cond}, {name}, {variant}: {v}")


def _scores(vals) -> str:
    if not vals:
        return "- | - | -"
    mean = np.mean([v[0] for v in vals])
    worst = np.mean([v[1] for v in vals])
    width = np.median([v[2] for v in vals])
    return f"{100 * mean:.1f} % | {100 * worst:.1f} % | {width:.3g}"


def figure(rows, path):
    from idcontrol.plotting import _plt, plot_calibration

    plt = _plt()
    fig, axes = plt.subplots(1, len(CONDITIONS), figsize=(5 * len(CONDITIONS), 4.2), sharey=True)
    colours = dict(zip(MODELS, ("tab:blue", "tab:orange", "tab:green")))
    for ax, cond in zip(axes, CONDITIONS):
        cals, styles = {}, {}
        for name in MODELS:
            for variant, ls in (("plain, calibrated", "-"), ("ensemble, calibrated", "--"), ("plain", ":")):
                vals = [v for v in rows[(cond, name, variant)] if not isinstance(v, str)]
                if not vals:
                    continue
                per_step = np.mean([v[3] for v in vals], axis=0)
                label = f"{name}, {variant}"
                cals[label] = _Curve(per_step)
                styles[label] = {"color": colours[name], "ls": ls, "lw": 1.4}
        plot_calibration(cals, ax=ax, title=cond, styles=styles)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    print(f"figure written to {path}")


class _Curve:
    """The part of a Calibration the figure reads, for a per-step coverage averaged over seeds."""

    level = LEVEL
    horizon = HORIZON

    def __init__(self, per_step):
        self.per_step = per_step


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="1 data seed and 30 held-out trajectories")
    parser.add_argument("--figure", default="calibration.png", help="where the figure goes")
    parser.add_argument("--bagging", action="store_true",
                        help="also SINDYc ensembles by pysindy's EnsembleOptimizer (bagging, library)")
    args = parser.parse_args(argv)
    seeds, n_held_out = ((0,), 30) if args.quick else ((0, 1, 2), 100)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rows = measure(seeds, n_held_out, bagging=args.bagging)
    print_table(rows, seeds, n_held_out)
    figure(rows, args.figure)


if __name__ == "__main__":
    main()
