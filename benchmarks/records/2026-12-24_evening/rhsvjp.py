import time, sys
from hyriso_jax.cli import _setup_jax
_setup_jax(cache=False)
import numpy as np, jax, jax.numpy as jnp, dataclasses
import hyriso_jax.objective as O
import hyriso_jax.simulation as S
from hyriso_jax.config import load_tune
from hyriso_jax.gains import initial_z
from jax.flatten_util import ravel_pytree
tc = load_tune("tuning/circle_adaptive")
p = dataclasses.replace(tc.problem, gradient="forward"); z = initial_z(p.specs, p.nominal)
sc = O.sample_scenario(p, 0, z)
cost = O.TrackingCost(p.objective.transient, p.objective.margin)
y0 = S.initial_state(sc); y0["cost"] = cost.initial(sc)
yf, yunr = ravel_pytree(y0)
N = 4000
def f(y):
    return ravel_pytree(S.vector_field(jnp.asarray(0.3), yunr(y), (sc, cost)))[0]
def loopv(y):
    return jax.lax.fori_loop(0, N, lambda i, y: y + 1e-9 * jnp.sum(f(y)), y)
def loopj(y, ty):
    def body(i, c):
        y, ty = c
        o, to = jax.jvp(f, (y,), (ty,))
        return y + 1e-9 * jnp.sum(o), ty + 1e-9 * to
    return jax.lax.fori_loop(0, N, body, (y, ty))
def loopr(y, ct):
    def body(i, c):
        y, ct = c
        o, vjp = jax.vjp(f, y)
        (g,) = vjp(ct)
        return y + 1e-9 * jnp.sum(o), ct + 1e-9 * g
    return jax.lax.fori_loop(0, N, body, (y, ct))
def tm(fn, *a, n=9):
    fn = jax.jit(fn)
    t = time.perf_counter(); r = jax.block_until_ready(fn(*a)); first = time.perf_counter() - t
    best = 1e9
    for _ in range(n):
        t = time.perf_counter(); r = jax.block_until_ready(fn(*a)); best = min(best, time.perf_counter() - t)
    return best / N * 1e6, first
for rep in range(2):
    v, fv = tm(loopv, yf); j, fj = tm(loopj, yf, jnp.ones_like(yf) * 1e-3); r, fr = tm(loopr, yf, jnp.ones_like(yf) * 1e-3)
    print(f"primal {v:.2f} us, jvp {j:.2f} us ({j/v:.1f}x), vjp {r:.2f} us ({r/v:.1f}x); compile {fv:.1f} / {fj:.1f} / {fr:.1f} s", flush=True)
