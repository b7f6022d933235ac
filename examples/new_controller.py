"""A new controller class: a task-space PD law on top of the nominal model,

    p = Y₂(q, q̇, v, a) Θ₀ − K_s s − k_p Jᵀ e,

written as an equinox module (a subclass of hyriso_jax.AbstractController).  It runs wherever a
built-in controller does: simulate (here), batch_metrics, sweeps and the tuner.

    python examples/new_controller.py           # 8 s on a circle of radius 0.3 m
    python examples/new_controller.py --quick   # 1 s (what the tests run)
"""

import argparse

import jax

jax.config.update("jax_enable_x64", True)  # before any computation

import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from jaxtyping import Array, Float  # noqa: E402

import hyriso_jax as hj  # noqa: E402

hj.enable_cpu_loop_kernels()  # optional: faster XLA:CPU code for the solver loops


class TaskPD(hj.AbstractController):
    """The nominal model Y₂ Θ₀ plus a joint-space damping K_s s and a task-space spring k_p Jᵀ e.

    Fields are the gains (arrays: they are leaves, so changing them never recompiles); ``lam`` is
    the task-space Λ of the reference signals (v = J⁺(ẋ_d − Λ e) + null-space terms) and the two
    ``pinv_*`` fields configure the damped pseudo-inverse, as for the built-in laws."""

    lam: Float[Array, "2 2"]
    kp: Float[Array, ""]
    ks: Float[Array, " n"]
    theta0: Float[Array, " beta"]
    pinv_threshold: Float[Array, ""]
    pinv_max_damping: Float[Array, ""]
    feedforward: bool = eqx.field(static=True, default=True)

    def control(self, inputs, state):
        q, qd = jnp.stack(inputs.q), jnp.stack(inputs.qd)
        rs = inputs.reference
        v, a, e, s = (jnp.stack(x) for x in (rs.v, rs.a, rs.e, inputs.s))
        J = jnp.stack([jnp.stack(row) for row in rs.J])
        Y = hj.regressor(inputs.plant, q, qd, v, a)
        return Y @ self.theta0 - self.ks * s - self.kp * (J.T @ e), None  # (input p, no controller state)


def task_pd(robot, lam=8.0, kp=5.0, ks=1.0, theta0=None):
    """The law's gains as arrays; Θ₀ defaults to the model's own Θ₂ (hj.theta: an exact model; pass
    your estimate instead — with the paper's crude Θ₀ = 0.05·1 this PD law loses the circle)."""
    f = lambda x: jnp.asarray(x, float)  # noqa: E731
    theta0 = hj.theta(robot) if theta0 is None else jnp.broadcast_to(f(theta0), hj.theta(robot).shape)
    return TaskPD(lam=f(lam * np.eye(2)), kp=f(kp), ks=f(np.full(robot.n_vars, ks)), theta0=f(theta0),
                  pinv_threshold=f(0.0), pinv_max_damping=f(0.0))


parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--quick", action="store_true", help="a 1 s horizon")
args = parser.parse_args()

robot = hj.paper_robot()
horizon = 1.0 if args.quick else 8.0
q0 = jnp.array([-np.pi / 16, -np.pi / 6, np.pi / 5, np.pi / 3])
tip0 = np.asarray(hj.tip_position(robot, q0))
reference = hj.Circle(center=tip0 - np.array([0.0, 0.3]), radii=(0.3, 0.3), omega=0.25 * np.pi)  # starts at the tip
scenario = hj.Scenario(plant=robot, controller=task_pd(robot), reference=reference, q0=q0, qd0=jnp.zeros(4),
                       t1=jnp.asarray(horizon))
trajectory = hj.simulate(scenario, hj.SolverConfig(n_save=int(100 * horizon) + 1))
m = hj.run_metrics(trajectory, scenario)
assert trajectory.controller_state is None  # the PD law keeps no state of its own
print(f"TaskPD: status {int(m['status'])}, rms error {float(m['rms_error']):.4g} m, "
      f"final error {float(np.linalg.norm(np.asarray(trajectory.e)[-1])):.3g} m over {horizon:g} s")
