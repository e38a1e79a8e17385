"""idcontrol on a plant it has never seen: Gymnasium's own Pendulum-v1.

Pendulum-v1 observes [cos(theta), sin(theta), theta_dot] (theta = 0 upright), takes a
torque in [-2, 2] N m and samples at dt = 0.05 s. Any gymnasium env with Box
observation and action spaces works the same way: the observation is taken as the
state and the action bounds come from the action space.

    python examples/gym_pendulum.py
"""

import warnings

import gymnasium as gym
import numpy as np

import idcontrol as ic


def main(n_episodes: int = 5, n_steps: int = 200, identifiers=("sindyc", "dmdc"), controllers=("lqr", "nmpc")):
    env = gym.make("Pendulum-v1")
    # Random torques from random starts all around the circle: the data covers the
    # whole nonlinear range (Pendulum-v1 never terminates, so open loop is fine here).
    data = [ic.collect(env, ic.signals.UniformRandom(amplitude=2.0, hold=2), n_steps=n_steps, seed=s)
            for s in range(n_episodes)]
    # Balance upright: x_ref = [cos 0, sin 0, 0]. The task is the user's: idcontrol has no preset for it.
    task = ic.Task(x_ref=[1.0, 0.0, 0.0], Q=np.diag([1.0, 1.0, 0.1]), R=[[0.01]],
                   u_min=env.action_space.low, u_max=env.action_space.high, horizon=20)
    rows = []
    for name in identifiers:
        model = ic.identify(name, data)
        for ctrl_name in controllers:
            with warnings.catch_warnings():
                # (cos, sin, theta_dot) are redundant coordinates: the Riccati equation has a
                # mode on the unit circle and the controller falls back to another terminal
                # cost, with a warning that is expected here.
                warnings.simplefilter("ignore")
                ctrl = ic.make_controller(ctrl_name, model, task)
            res = ic.run_closed_loop(env, ctrl, task, n_steps=100, seed=0,
                                     reset_options={"x_init": 0.5, "y_init": 0.5})
            theta = np.arctan2(res.x[:, 1], res.x[:, 0])
            rows.append({"model": name, "controller": ctrl_name, "cost": res.cost,
                         "final |theta| [rad]": abs(theta[-1]), "upright": bool(abs(theta[-1]) < 0.05)})
    return rows


if __name__ == "__main__":
    from idcontrol.scenarios.common import table
    print(table(main()))
