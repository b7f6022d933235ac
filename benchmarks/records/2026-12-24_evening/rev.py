import time, sys
ck = None if sys.argv[1] == "none" else int(sys.argv[1]); solvername = sys.argv[2]
from hyriso_jax.cli import _setup_jax
_setup_jax(cache=False)
import numpy as np, jax, jax.numpy as jnp, dataclasses, diffrax
import hyriso_jax.objective as O
import hyriso_jax.solvers as SV
from hyriso_jax.config import load_tune
from hyriso_jax.gains import initial_z
from jax.flatten_util import ravel_pytree
tc = load_tune("tuning/circle_adaptive")
p = tc.problem
solver = {"lib": SV.Tsit5(), "diffrax": diffrax.Tsit5()}[solvername]
p = dataclasses.replace(p, solver=dataclasses.replace(p.solver, checkpoints=ck, solver=solver), gradient="reverse"); z = initial_z(p.specs, p.nominal)
flat, unravel = ravel_pytree(z)
def total(v, i):
    return O._sample_terms(i, (unravel(v), p))["total"]
def tm(name, f, *a, n=3):
    f = jax.jit(f)
    t = time.perf_counter(); r = jax.block_until_ready(f(*a)); first = time.perf_counter() - t
    best = 1e9
    for _ in range(n):
        t = time.perf_counter(); r = jax.block_until_ready(f(*a)); best = min(best, time.perf_counter() - t)
    print(f"ck={ck} {solvername} {name}: first {first:.1f} best {best*1e3:.1f} ms", flush=True)
    return best, r
i = jnp.asarray(0)
v, r = tm("value", total, flat, i)
g, r = tm("grad", jax.grad(total), flat, i)
print("  ratio", g / v, r[:3])
