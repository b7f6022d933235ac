import time, sys
import os
exec(open(os.path.join(os.path.dirname(os.path.abspath(__file__)), "rhs2.py")).read().split("def loopv")[0])
def loopv(y, name):
    return jax.lax.fori_loop(0, N, lambda i, y: y + 1e-9 * jnp.sum(part(name, y)), y)
def loopj(y, ty, name):
    def body(i, c):
        y, ty = c
        o, to = jax.jvp(lambda y: part(name, y), (y,), (ty,))
        return y + 1e-9 * jnp.sum(o), ty + 1e-9 * jnp.sum(to)
    return jax.lax.fori_loop(0, N, body, (y, ty))
def loopr(y, ct, name):
    def body(i, c):
        y, ct = c
        o, vjp = jax.vjp(lambda y: part(name, y), y)
        (g,) = vjp(jnp.ones_like(o) * ct[0])
        return y + 1e-9 * jnp.sum(o), ct + 1e-9 * g
    return jax.lax.fori_loop(0, N, body, (y, ct))
def tm(fn, *a, n=7):
    t = time.perf_counter(); r = jax.block_until_ready(fn(*a)); first = time.perf_counter() - t
    best = 1e9
    for _ in range(n):
        t = time.perf_counter(); r = jax.block_until_ready(fn(*a)); best = min(best, time.perf_counter() - t)
    return best / N * 1e6, first
for name in sys.argv[1:]:
    v, fv = tm(jax.jit(loopv, static_argnums=1), yf, name)
    j, fj = tm(jax.jit(loopj, static_argnums=2), yf, jnp.ones_like(yf) * 1e-3, name)
    r, fr = tm(jax.jit(loopr, static_argnums=2), yf, jnp.ones_like(yf) * 1e-3, name)
    print(f"{name}: primal {v:.2f} us, jvp {j:.2f} us ({j/v:.1f}x), vjp {r:.2f} us ({r/v:.1f}x); compile {fv:.1f} / {fj:.1f} / {fr:.1f} s", flush=True)
