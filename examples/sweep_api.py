"""A Monte-Carlo sweep through the Python API: the paper's circle, both controllers, every
physical parameter and actuator gain uniform within ±20 %; prints each controller's failure rate.

    python examples/sweep_api.py --out sweep_out            # 64 samples, the paper's 24 s circle
    python examples/sweep_api.py --out sweep_out --quick    # 2 samples, 1 s (what the tests run)

Re-running the same command resumes from the finished chunks in --out.
"""

import argparse

import jax

jax.config.update("jax_enable_x64", True)  # before any computation

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import hyriso_jax as hj  # noqa: E402

hj.enable_cpu_loop_kernels()  # optional: faster XLA:CPU code for the solver loops

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--out", default="sweep_out", help="output folder (summary.json, report.md)")
parser.add_argument("--quick", action="store_true", help="2 samples over 1 s")
args = parser.parse_args()

robot = hj.paper_robot()
horizon = 1.0 if args.quick else 24.0
q0 = jnp.array([-np.pi / 16, -np.pi / 6, np.pi / 5, np.pi / 3])  # the paper's initial pose (Sec. V-B-1)
scenario = hj.Scenario(plant=robot, controller=hj.AdaptiveController(robot), reference=hj.paper_circle(), q0=q0,
                       qd0=jnp.zeros(4), t1=jnp.asarray(horizon))
nominal = hj.RunConfig("circle", scenario, hj.SolverConfig(rtol=1e-6, atol=1e-8, n_save=int(10 * horizon) + 1))

controllers = {
    "adaptive": hj.AdaptiveController(robot, lam=18.0, ks=1.0, gamma=2.75, theta0=0.05),
    "robust": hj.RobustController(robot, lam=12.0, rho=8.0, eps=0.1, theta0=0.05),
}
model = hj.make_uncertainty(robot, default={"dist": "uniform_rel", "rel": 0.2})
samples, chunk = (2, 2) if args.quick else (64, 16)
cfg = hj.SweepConfig("circle_pm20_api", nominal, controllers, model, samples, chunk, seed=0)

summary = hj.run_sweep(cfg, args.out, progress=not args.quick)
for name, entry in summary["controllers"].items():
    print(f"{name}: failure rate {entry['failure_rate']:.3g} over {summary['n_samples']} samples, "
          f"rms error p50 {entry['metrics']['rms_error']['p50']:.4g} m")
print(f"wrote {args.out}/summary.json")
