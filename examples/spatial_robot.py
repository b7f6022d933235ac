"""A spatial robot: load it, print its model, check the planar special case, let it swing under
gravity and draw its poses in 3D.

    python examples/spatial_robot.py           # 4 s of motion
    python examples/spatial_robot.py --quick   # 1 s (what the tests run)
"""

import argparse

import jax

jax.config.update("jax_enable_x64", True)  # before any computation

import diffrax  # noqa: E402
import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import hyriso_jax as hj  # noqa: E402
from hyriso_jax import spatial_dynamics as sd  # noqa: E402
from hyriso_jax import spatial_kinematics as sk  # noqa: E402
from hyriso_jax.config import load_robot  # noqa: E402
from hyriso_jax.plotting import save_spatial_poses  # noqa: E402

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--quick", action="store_true", help="a 1 s horizon")
args = parser.parse_args()

robot = load_robot("robots/spatial_2R2S")  # the shipped file; errors name the file and field
print(robot.describe())

# the planar paper robot as a spatial one: on the in-plane variables the models agree
planar = hj.paper_robot()
spatial = hj.spatial_from_planar(planar)
idx = np.array(hj.planar_variables(spatial.structure))
q_planar = jnp.array([0.3, -0.5, 0.8, -0.4])
q_spatial = jnp.zeros(spatial.n_vars).at[idx].set(q_planar)
diff = np.max(np.abs(np.asarray(sd.mass_matrix(spatial, q_spatial))[np.ix_(idx, idx)]
                     - np.asarray(hj.mass_matrix(planar, q_planar))))
print(f"planar special case: max |M_spatial - M_planar| = {diff:.1e}")

# a free swing under gravity without damping or input: T + U is conserved
robot = eqx.tree_at(lambda r: r.gravity, robot.replace(d=0.0), jnp.array([0.0, 0.0, -9.81]))
q0 = jnp.array([0.4, 0.6, 0.3, -0.2, 0.5, 0.4])
horizon = 1.0 if args.quick else 4.0


def field(t, y, args):
    q, qd = y
    return qd, sd.forward_dynamics(robot, q, qd, jnp.zeros_like(q))


ts = jnp.linspace(0.0, horizon, 41)
sol = diffrax.diffeqsolve(diffrax.ODETerm(field), diffrax.Tsit5(), 0.0, horizon, 1e-3, (q0, jnp.zeros(6)),
                          saveat=diffrax.SaveAt(ts=ts), max_steps=1_000_000,
                          stepsize_controller=diffrax.PIDController(rtol=1e-10, atol=1e-10))
qs, qds = sol.ys
energy = jax.vmap(lambda q, qd: sd.kinetic_energy(robot, q, qd) + sd.potential_energy(robot, q))(qs, qds)
drift = float(jnp.max(jnp.abs(energy - energy[0])) / jnp.abs(energy[0]))
print(f"free swing over {horizon:g} s: {int(sol.stats['num_steps'])} steps, relative energy drift {drift:.1e}")

shapes = np.asarray(jax.vmap(lambda q: sk.robot_shape(robot, q))(qs[::5]))  # nine poses
tips = np.asarray(jax.vmap(lambda q: sk.tip_position(robot, q))(qs))
path = save_spatial_poses("spatial_poses.png", shapes, robot.structure.kinds, tips, "spatial_2R2S, free swing")
print(f"wrote {path}")
