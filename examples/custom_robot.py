"""A custom robot from TOML: load it, print its model, track a small circle with the adaptive law.

    python examples/custom_robot.py           # 8 s of tracking
    python examples/custom_robot.py --quick   # 1 s (what the tests run)
"""

import argparse
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)  # before any computation

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import hyriso_jax as hj  # noqa: E402
from hyriso_jax.config import load_robot  # noqa: E402

hj.enable_cpu_loop_kernels()  # optional: faster XLA:CPU code for the solver loops

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--quick", action="store_true", help="a 1 s horizon")
args = parser.parse_args()

robot = load_robot(Path(__file__).with_name("three_link_RRS.toml"))  # validated: errors name the file and field
print(hj.describe(robot))

# start slightly bent; the circle (radius 0.15 m) starts at the tip, so it is reachable throughout
q0 = jnp.array([0.3, -0.6, 0.4])
tip0 = np.asarray(hj.tip_position(robot, q0))
radius = 0.15
reference = hj.Circle(center=tip0 - np.array([0.0, radius]), radii=(radius, radius), omega=0.5 * np.pi)

controller = hj.AdaptiveController(robot, lam=18.0, ks=1.0, gamma=2.75, theta0=0.05)
horizon = 1.0 if args.quick else 8.0
scenario = hj.Scenario(plant=robot, controller=controller, reference=reference, q0=q0, qd0=jnp.zeros(robot.n_vars),
                       t1=jnp.asarray(horizon))
trajectory = hj.simulate(scenario, hj.SolverConfig(n_save=int(100 * horizon) + 1))
m = hj.run_metrics(trajectory, scenario)
print(f"status {int(m['status'])}, rms error {float(m['rms_error']):.4g} m, "
      f"final error {float(np.linalg.norm(np.asarray(trajectory.e)[-1])):.3g} m over {horizon:g} s")
