import time, sys
from hyriso_jax.cli import _setup_jax
_setup_jax(cache=False)
import numpy as np, jax, jax.numpy as jnp, dataclasses
import hyriso_jax.objective as O
import hyriso_jax.simulation as S
from hyriso_jax import _unrolled as _u
from hyriso_jax.plant import loop_model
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
KS = [1, 2, 4, 6, 8, 16]
model = loop_model(sc.plant)
n = sc.plant.structure.n_vars
def part(name, y):
    yy = yunr(y)
    ql, qdl = _u.unstack(yy["q"]), _u.unstack(yy["qd"])
    if name == "rhs":
        return ravel_pytree(S.vector_field(jnp.asarray(0.3), yy, (sc, cost)))[0]
    ck = model.kinematics(sc.plant, ql, qdl)
    if name == "kin":
        return ravel_pytree(ck)[0]
    if name == "mass":
        ck = _u.barrier(ck)
        M, b = model.mass_and_bias(sc.plant, ck, ql, qdl)
        return ravel_pytree((_u.stack(M, ql[0]), _u.stack(b, ql[0])))[0]
    if name == "solve":
        from hyriso_jax.dynamics import solve_spd_unrolled
        M = [[(2.0 if i == j else 0.1) + 0.01 * ql[i] * ql[j] for j in range(n)] for i in range(n)]
        return jnp.stack(solve_spd_unrolled(M, qdl))
def loopv(y, name):
    d = jax.eval_shape(lambda y: part(name, y), y).shape[0]
    def body(i, y):
        o = part(name, y)
        return y + 1e-9 * jnp.sum(o)
    return jax.lax.fori_loop(0, N, body, y)
def loopj(y, TY, name):
    def body(i, c):
        y, ty = c
        o, to = jax.vmap(lambda t: jax.jvp(lambda y: part(name, y), (y,), (t,)), out_axes=(None, 0))(ty)
        return y + 1e-9 * jnp.sum(o), ty + 1e-9 * jnp.sum(to, axis=1, keepdims=True)
    return jax.lax.fori_loop(0, N, body, (y, TY))
def tm(fn, *a, n=9):
    t = time.perf_counter(); r = jax.block_until_ready(fn(*a)); first = time.perf_counter() - t
    best = 1e9
    for _ in range(n):
        t = time.perf_counter(); r = jax.block_until_ready(fn(*a)); best = min(best, time.perf_counter() - t)
    return best / N * 1e6
for name in sys.argv[1:]:
    v = tm(jax.jit(loopv, static_argnums=1), yf, name)
    res = [f"{name}: primal {v:.2f} us"]
    for k in KS:
        TY = jnp.ones((k, yf.size)) * 1e-3
        g = tm(jax.jit(loopj, static_argnums=2), yf, TY, name)
        res.append(f"jvp{k} {g:.2f} us ({g/v:.1f}x)")
    print(", ".join(res), flush=True)
