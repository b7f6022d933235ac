import time, sys
from hyriso_jax.cli import _setup_jax
_setup_jax(cache=False)
import jax, jax.numpy as jnp, diffrax, optimistix as optx
import hyriso_jax.solvers as SV
solvername = sys.argv[1]
solver = {"lib": SV.Tsit5(), "diffrax": diffrax.Tsit5()}[solvername]
A = jax.random.normal(jax.random.PRNGKey(0), (24, 24)) * 0.3
def vf(t, y, th):
    return {"a": jnp.tanh(A @ y["a"]) * th[0] - y["a"] * th[1] + jnp.sin(t * 3.0) * th[2:5].sum()}
def total(th):
    sol = diffrax.diffeqsolve(diffrax.ODETerm(vf), solver, 0.0, 140.0, None, {"a": jnp.ones(24)}, args=th,
                              saveat=diffrax.SaveAt(t1=True), stepsize_controller=diffrax.PIDController(rtol=1e-6, atol=1e-8),
                              max_steps=16384, adjoint=diffrax.ForwardMode(), throw=False)
    return jnp.sum(sol.ys["a"][-1] ** 2), sol.stats["num_steps"]
def aug(th, T):
    def vfa(t, ya, args):
        th, T = args
        y, Y = ya
        f, F = jax.vmap(lambda dy, dth: jax.jvp(lambda y, th: vf(t, y, th), (y, th), (dy, dth)), out_axes=(None, 0))(Y, T)
        return f, F
    norm = lambda e: optx.rms_norm(e[0])
    Y0 = jax.tree.map(lambda x: jnp.zeros((T.shape[0],) + x.shape), {"a": jnp.ones(24)})
    sol = diffrax.diffeqsolve(diffrax.ODETerm(vfa), solver, 0.0, 140.0, 0.01, ({"a": jnp.ones(24)}, Y0), args=(th, T),
                              saveat=diffrax.SaveAt(t1=True), stepsize_controller=diffrax.PIDController(rtol=1e-6, atol=1e-8, norm=norm),
                              max_steps=16384, throw=False)
    y, Y = sol.ys
    yl = y["a"][-1]; Yl = Y["a"][-1]
    return jnp.sum(yl ** 2), Yl @ (2 * yl), sol.stats["num_steps"]
def total0(th):  # with dt0 fixed as aug
    sol = diffrax.diffeqsolve(diffrax.ODETerm(vf), solver, 0.0, 140.0, 0.01, {"a": jnp.ones(24)}, args=th,
                              saveat=diffrax.SaveAt(t1=True), stepsize_controller=diffrax.PIDController(rtol=1e-6, atol=1e-8),
                              max_steps=16384, adjoint=diffrax.ForwardMode(), throw=False)
    return jnp.sum(sol.ys["a"][-1] ** 2)
th = jnp.asarray([1.0, 1.0, 0.1, 0.1, 0.1, 0.1])
def tm(name, f, *a, n=3):
    f = jax.jit(f)
    t = time.perf_counter(); r = jax.block_until_ready(f(*a)); first = time.perf_counter() - t
    best = 1e9
    for _ in range(n):
        t = time.perf_counter(); r = jax.block_until_ready(f(*a)); best = min(best, time.perf_counter() - t)
    print(f"{solvername} {name}: first {first:.1f} best {best*1e3:.2f} ms", flush=True)
    return best, r
v, r = tm("value", total, th); ns = r[1]
T = jnp.eye(6)
g, gj = tm(f"jvp6", lambda x, T: jax.vmap(lambda t: jax.jvp(total0, (x,), (t,))[1])(T), th, T)
ga, ra = tm(f"aug6", aug, th, T)
print("per step us value", v / ns * 1e6, "jvp6", g / ns * 1e6, "aug6", ga / ra[2] * 1e6, "steps", ns, ra[2])
print(gj, ra[1], jnp.max(jnp.abs(gj - ra[1]) / jnp.abs(gj)))
