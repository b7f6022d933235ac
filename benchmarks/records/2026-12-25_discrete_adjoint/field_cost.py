"""The closed loop's vector field in a fori_loop of 20 000 evaluations (sample 0 of a tuning job,
t = 0.1): the primal, one jvp, six vmapped jvps (jax.jacfwd's layout), the vjp along the state
only, and the vjp along the state and the parameters, in one process, best of 3.

    python benchmarks/records/2026-12-25_discrete_adjoint/field_cost.py CONFIG [gains]

With "gains" the parameters are the tuned gains z (read through apply_gains); without, every
floating-point leaf of the scenario and running cost.
"""
import sys, time
import jax
jax.config.update("jax_enable_x64", True)
from hyriso_jax.xla_flags import enable_cpu_loop_kernels
enable_cpu_loop_kernels()
import jax.numpy as jnp, equinox as eqx
from jax.flatten_util import ravel_pytree
from hyriso_jax import tune as T
from hyriso_jax import objective as O
from hyriso_jax.simulation import vector_field, initial_state
from hyriso_jax.config import load_tune
p = load_tune("configs/tuning/" + sys.argv[1] + ".toml").problem
z = T.initial_z(p.specs, p.nominal)
sc = O.sample_scenario(p, 0, z)
cost = O.TrackingCost(p.objective.transient, p.objective.margin)
y0 = initial_state(sc); y0["cost"] = cost.initial(sc)
x0, unravel = ravel_pytree(y0)
args = (sc, cost)
dyn, stat = eqx.partition(args, eqx.is_inexact_array)
flat_d, unr_d = ravel_pytree(dyn)
from hyriso_jax.gains import apply_gains
zf, unr_z = ravel_pytree(z)
if len(sys.argv) > 2:
    flat_d = zf
    def f(x, d): return ravel_pytree(vector_field(0.1, unravel(x), (apply_gains(sc, unr_z(d), p.specs), cost)))[0]
else:
    def f(x, d): return ravel_pytree(vector_field(0.1, unravel(x), eqx.combine(unr_d(d), stat)))[0]
print("state", x0.size, "parameters", flat_d.size)
N = 20000
def run(kind):
    @jax.jit
    def loop(x, d):
        def body(i, c):
            x, d = c
            if kind == "f":
                return x + 1e-9 * f(x, d), d
            if kind == "vjp":
                fx, vj = jax.vjp(f, x, d)
                a, b = vj(x)
                return x + 1e-9 * (fx + a), d + 1e-12 * b
            if kind == "vjpx":
                fx, vj = jax.vjp(lambda x: f(x, d), x)
                (a,) = vj(x)
                return x + 1e-9 * (fx + a), d
            if kind == "jvp1":
                fx, t = jax.jvp(f, (x, d), (x, d))
                return x + 1e-9 * (fx + t), d
            if kind == "jvp6":
                fx, t = jax.vmap(lambda dx: jax.jvp(f, (x, d), (dx, jnp.zeros_like(d))), out_axes=(None, 0))(jnp.tile(x, (6, 1)) * jnp.arange(1., 7.)[:, None])
                return x + 1e-9 * (fx + t.sum(0)), d
        return jax.lax.fori_loop(0, N, body, (x, d))
    jax.block_until_ready(loop(x0, flat_d)); ts = []
    for _ in range(3):
        t0 = time.perf_counter(); jax.block_until_ready(loop(x0, flat_d)); ts.append(time.perf_counter() - t0)
    return min(ts) / N * 1e6
base = None
for k in ("f", "jvp1", "jvp6", "vjpx", "vjp"):
    us = run(k); base = base or us
    print(f"{k}: {us:.2f} us  ({us / base:.1f}x f)", flush=True)
