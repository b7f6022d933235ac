import time, sys
cfgname = sys.argv[1]
from hyriso_jax.cli import _setup_jax
_setup_jax(cache=False)
import numpy as np, jax, jax.numpy as jnp, dataclasses
import hyriso_jax.objective as O
from hyriso_jax.config import load_tune
from hyriso_jax.gains import initial_z
from jax.flatten_util import ravel_pytree
tc = load_tune(f"tuning/{cfgname}")
p = dataclasses.replace(tc.problem, gradient="forward"); z = initial_z(p.specs, p.nominal)
flat, unravel = ravel_pytree(z)
n = flat.size
def total(v, i):
    return O._sample_terms(i, (unravel(v), p))["total"]
def tm(name, f, *a, n=7):
    f = jax.jit(f)
    t = time.perf_counter(); r = jax.block_until_ready(f(*a)); first = time.perf_counter() - t
    best = 1e9
    for _ in range(n):
        t = time.perf_counter(); r = jax.block_until_ready(f(*a)); best = min(best, time.perf_counter() - t)
    print(f"{name}: first {first:.1f} best {best*1e3:.1f} ms", flush=True)
    return best
i = jnp.asarray(0)
v = tm("value", total, flat, i)
for k in [1, 2, 4, n, 8]:
    T = jnp.eye(max(n, 8))[:k, :n]
    g = tm(f"vmap jvp {k} tangents", lambda x, i, T: jax.vmap(lambda t: jax.jvp(lambda y: total(y, i), (x,), (t,))[1])(T), flat, i, T)
    print("   ratio", g / v)
