"""Tune two gains of the adaptive law (Λ and Γ) by gradient descent through the solve, on plants
sampled within ±20 % of the paper's robot, starting from the paper's circle run config.

    python examples/tune_two_gains.py --out tune_out           # 10 steps on 8 plants, a 6 s circle
    python examples/tune_two_gains.py --out tune_out --quick   # 2 steps on 2 plants, 1 s (the tests)

The run config is a shipped one (configs/paper/circle_adaptive.toml, found in the package from any
folder); the whole job could also come from configs/tuning/circle_adaptive.toml with
hyriso_jax.config.load_tune.  Re-running the same command resumes from the last checkpoint.
"""

import argparse

import jax

jax.config.update("jax_enable_x64", True)  # before any computation

import hyriso_jax as hj  # noqa: E402
from hyriso_jax.config import load_run  # noqa: E402
from hyriso_jax.runner import with_horizon  # noqa: E402
from hyriso_jax.tune import TuneConfig  # noqa: E402

hj.enable_cpu_loop_kernels()  # optional: faster XLA:CPU code for the solver loops

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--out", default="tune_out", help="output folder (history.csv, report.md, checkpoint)")
parser.add_argument("--quick", action="store_true", help="2 steps on 2 plants over 1 s")
args = parser.parse_args()

horizon, samples, steps = (1.0, 2, 2) if args.quick else (6.0, 8, 10)
run = with_horizon(load_run("configs/paper/circle_adaptive.toml"), horizon)
robot = run.scenario.plant
model = hj.make_uncertainty(robot, default={"dist": "uniform_rel", "rel": 0.2})
gains = [hj.GainSpec("lam", shape="scalar", low=1.0, high=60.0),  # Λ = λ I
         hj.GainSpec("gamma", shape="scalar", low=0.05, high=50.0)]  # Γ = γ I
objective = hj.make_objective(transient=0.0, w_error=1.0, w_effort=1e-6)
problem = hj.make_problem(run.scenario, model, objective, gains, 0, run.solver)
cfg = TuneConfig(name="circle_adaptive_lam_gamma", problem=problem,
                 optimizer=hj.OptimizerConfig(steps=steps, learning_rate=0.1, checkpoint_every=1),
                 samples=samples, eval_samples=samples, eval_seed=1, run_path=run.source, horizon=horizon, raw={})

summary = hj.run_tuning(cfg, args.out, progress=not args.quick, evaluate=not args.quick)
print(f"training loss {summary['initial_loss']:.5g} -> {summary['best_loss']:.5g} (best step {summary['best_step']})")
for name, value in summary["best_gains"].items():
    print(f"  {name}: {summary['initial_gains'][name]} -> {value}")
