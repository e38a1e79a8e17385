"""Where linear and nonlinear models part ways: NMPC on each model, `pendulum_hard` and `pendulum` presets.

    python examples/hard_preset.py

Prints, for each model, the NMPC cost ratio to NMPC on the true model and the number of
steps outside the angle bound (1000 closed-loop-excited training samples, 250 closed-loop
steps, seed 0) -- the numbers quoted in docs/control.md.
"""

from idcontrol.experiment import Experiment, run_experiment

MODELS = [("dmdc", {}), ("edmdc", {}), ("sindyc", {}), ("sindyc", {"library": ["control_affine", "trig"]}),
          ("sindyc", {"library": "trig"}), ("mlp", {})]


def main():
    print(f"{'model':28} {'task':14} {'cost ratio':>10} {'violating steps':>16}")
    for task in ("pendulum_hard", "pendulum"):
        for identifier, options in MODELS:
            er = run_experiment(Experiment(plant="pendulum", task=task, identifier=identifier, controller="nmpc",
                                           identifier_options=options, n_train=1000, n_episodes=2, n_steps=250,
                                           seed=0), evaluate=False, catch=False)
            label = identifier + (f" ({', '.join(f'{k}={v}' for k, v in options.items())})" if options else "")
            print(f"{label:28} {task:14} {er.cost_ratio:10.4f} {er.result.metrics.n_violations:16d}")


if __name__ == "__main__":
    main()
