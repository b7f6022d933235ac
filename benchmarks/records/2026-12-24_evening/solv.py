import time, sys
from hyriso_jax.cli import _setup_jax
_setup_jax(cache=False)
import jax, jax.numpy as jnp, diffrax
import hyriso_jax.solvers as SV
solvername = sys.argv[1]
solver = {"lib": SV.Tsit5(), "diffrax": diffrax.Tsit5()}[solvername]
A = jax.random.normal(jax.random.PRNGKey(0), (24, 24)) * 0.3
def total(th):
    def vf(t, y, args):
        return {"a": jnp.tanh(A @ y["a"]) * th[0] - y["a"] * th[1] + jnp.sin(t * 3.0) * th[2:5].sum()}
    sol = diffrax.diffeqsolve(diffrax.ODETerm(vf), solver, 0.0, 140.0, None, {"a": jnp.ones(24)},
                              saveat=diffrax.SaveAt(t1=True), stepsize_controller=diffrax.PIDController(rtol=1e-6, atol=1e-8),
                              max_steps=16384, adjoint=diffrax.ForwardMode(), throw=False)
    return jnp.sum(sol.ys["a"][-1] ** 2), sol.stats["num_steps"]
th = jnp.asarray([1.0, 1.0, 0.1, 0.1, 0.1, 0.1])
def tm(name, f, *a, n=3):
    f = jax.jit(f)
    t = time.perf_counter(); r = jax.block_until_ready(f(*a)); first = time.perf_counter() - t
    best = 1e9
    for _ in range(n):
        t = time.perf_counter(); r = jax.block_until_ready(f(*a)); best = min(best, time.perf_counter() - t)
    print(f"{solvername} {name}: first {first:.1f} best {best*1e3:.2f} ms", flush=True)
    return best, r
v, r = tm("value", total, th); print(r[1])
for k in [1, 6]:
    T = jnp.eye(6)[:k]
    g, _ = tm(f"jvp{k}", lambda x, T: jax.vmap(lambda t: jax.jvp(lambda y: total(y)[0], (x,), (t,))[1])(T), th, T)
    print("  per step us", v / r[1] * 1e6, g / r[1] * 1e6)
