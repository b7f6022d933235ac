import time, sys
cfgname, solvername = sys.argv[1], sys.argv[2]
from hyriso_jax.cli import _setup_jax
_setup_jax(cache=False)
import numpy as np, jax, jax.numpy as jnp, dataclasses, diffrax
import hyriso_jax.objective as O
import hyriso_jax.solvers as SV
from hyriso_jax.config import load_tune
from hyriso_jax.gains import initial_z
from jax.flatten_util import ravel_pytree
import equinox.internal as eqxi

class Tsit5U(SV.Tsit5):
    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        first, f0 = solver_state
        eval0 = eqxi.unvmap_any(first | made_jump)
        h = t1 - t0
        A, C, E = SV._T5_A, SV._T5_C, SV._T5_E
        f0 = jax.lax.cond(eval0, lambda: terms.vf(t0, y0, args), lambda: f0)
        ks = [jax.tree.map(lambda f: h * f, f0)]
        fi = f0
        for i in range(1, 7):
            yi = jax.tree.map(lambda y, *k: y + sum(float(A[i, j]) * k[j] for j in range(i)), y0, *ks)
            ti = t1 if i == 6 else t0 + float(C[i]) * h
            fi = terms.vf(ti, yi, args)
            ks.append(jax.tree.map(lambda f: h * f, fi))
        y1 = yi
        y_error = jax.tree.map(lambda *k: sum(float(E[j]) * k[j] for j in range(7)), *ks)
        kst = jax.tree.map(lambda *k: jnp.stack(k), *ks)
        return y1, y_error, dict(y0=y0, y1=y1, k=kst), (jnp.array(False), fi), diffrax.RESULTS.successful

solver = {"lib": None, "diffrax": diffrax.Tsit5(), "unrolled": Tsit5U()}[solvername]
tc = load_tune(f"tuning/{cfgname}")
p = tc.problem
if solver is not None:
    p = dataclasses.replace(p, solver=dataclasses.replace(p.solver, solver=solver))
p = dataclasses.replace(p, gradient="forward"); z = initial_z(p.specs, p.nominal)
flat, unravel = ravel_pytree(z)
n = flat.size
def total(v, i):
    t = O._sample_terms(i, (unravel(v), p))
    return t["total"], t["n_steps"]
def tm(name, f, *a, n=3):
    f = jax.jit(f)
    t = time.perf_counter(); r = jax.block_until_ready(f(*a)); first = time.perf_counter() - t
    best = 1e9
    for _ in range(n):
        t = time.perf_counter(); r = jax.block_until_ready(f(*a)); best = min(best, time.perf_counter() - t)
    print(f"{solvername} {name}: first {first:.1f} best {best*1e3:.1f} ms", flush=True)
    return best, r
i = jnp.asarray(0)
v, r = tm("value", total, flat, i); print("  ", r)
for k in [1, n]:
    T = jnp.eye(n)[:k]
    g, r = tm(f"vmap jvp {k} tangents", lambda x, i, T: jax.vmap(lambda t: jax.jvp(lambda y: total(y, i)[0], (x,), (t,)))(T), flat, i, T)
    print("   ratio", g / v, r[1][:3])
