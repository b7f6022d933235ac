"""A discrete adjoint of the library's Tsit5 along a solve's accepted steps, against the library's
forward-mode gradient and the value, in one process (a prototype; nothing here is in the library).

    python benchmarks/records/2026-12-25_discrete_adjoint/adjoint.py CONFIG B gains|scenario [reverse]

The forward solve saves every accepted step (diffrax.SaveAt(steps=True)); a while loop then runs
back over the steps. Each step's stages are re-evaluated in a scan that keeps their jax.vjp
residuals, and a reversed scan pulls the cotangent back through them (one traced VJP of the
vector field). The step sizes are constants, as diffrax's PID controller makes them
(stop_gradient), so this is the gradient of the same discrete solve as forward mode.
"gains": cotangents only for the tuned gains (the field reads them through apply_gains);
"scenario": for every floating-point leaf of the scenario, pulled back to z at the end.
"reverse": also time the library's reverse mode (RecursiveCheckpointAdjoint on diffrax's Tsit5).
"""
import sys, time
import jax
jax.config.update("jax_enable_x64", True)
from hyriso_jax.xla_flags import enable_cpu_loop_kernels
enable_cpu_loop_kernels()
import numpy as np, jax.numpy as jnp, equinox as eqx, diffrax
from jax.flatten_util import ravel_pytree
from hyriso_jax import tune as T
from hyriso_jax import objective as O
from hyriso_jax.simulation import solve, vector_field, initial_state
from hyriso_jax.solvers import Tsit5, _T5_A, _T5_C
from hyriso_jax.config import load_tune
from hyriso_jax.xla_flags import filter_jit

name = sys.argv[1] if len(sys.argv) > 1 else "circle_adaptive"
B = int(sys.argv[2]) if len(sys.argv) > 2 else 16
WRT = sys.argv[3] if len(sys.argv) > 3 else "gains"
from hyriso_jax.gains import apply_gains
p = load_tune(f"configs/tuning/{name}.toml").problem
z = T.initial_z(p.specs, p.nominal)
idx = np.arange(B)

def adjoint_terms(index, ops):
    z, problem = ops
    obj = problem.objective
    sc, pull_z = jax.vjp(lambda z: O.sample_scenario(problem, index, z), z)
    cost = O.TrackingCost(obj.transient, obj.margin)
    sol = solve(sc, problem.solver, cost=cost, solver=Tsit5(),
                saveat=diffrax.SaveAt(t0=True, steps=True), extra_jumps=(obj.transient,))
    n = sol.stats["num_accepted_steps"]
    ts, ys = sol.ts, sol.ys
    yN = jax.tree.map(lambda x: x[n], ys)
    cN = yN["cost"]
    failed = (O.solution_status(sol) != 0).astype(sc.q0.dtype)
    # the terms and their total as objective.solve_costs forms them (which keeps no steps)
    c = {k: jnp.where(jnp.isfinite(v), v, 0.0) for k, v in cN.items()}
    c["boundary"] = O.boundary_gain(sc).astype(sc.q0.dtype)
    total = obj.w_error * c["error"] + obj.w_effort * c["effort"] + obj.w_collision * c["collision"] \
        + obj.w_boundary * c["boundary"] + obj.w_failure * failed
    lamN = jax.tree.map(jnp.zeros_like, yN)
    lamN["cost"] = {k: jnp.where(jnp.isfinite(cN[k]), getattr(obj, "w_" + k), 0.0) for k in cN}
    if WRT == "gains":
        dyn = z
        withz = lambda zz: (apply_gains(sc, zz, problem.specs), cost)  # noqa: E731
    else:
        dyn, stat = eqx.partition((sc, cost), eqx.is_inexact_array)
        withz = lambda d: eqx.combine(d, stat)  # noqa: E731
    _, unravel = ravel_pytree(yN)
    dt = yN["q"].dtype
    a = jnp.asarray(_T5_A, dt); cc = jnp.asarray(_T5_C, dt)

    def field(t, x, d):
        return ravel_pytree(vector_field(t, unravel(x), withz(d)))[0]

    def step_vjp(x0, t0, t1, lam1):
        h = t1 - t0
        def fwd(ks, j):
            xj = x0 + a[j, :6] @ ks
            fj, vjp_j = jax.vjp(lambda x, d: field(t0 + cc[j] * h, x, d), xj, dyn)
            return ks.at[j].set(h * fj), vjp_j
        ks, vjps = jax.lax.scan(fwd, jnp.zeros((6,) + x0.shape, dt), jnp.arange(6))
        def bwd(carry, inp):
            kbar, lam0, g = carry
            j, vjp_j = inp
            xbar, dbar = vjp_j(h * kbar[j])
            kbar = kbar + a[j, :6, None] * xbar[None, :]
            return (kbar, lam0 + xbar, jax.tree.map(jnp.add, g, dbar)), None
        kbar0 = a[6, :6, None] * lam1[None, :]
        g0 = jax.tree.map(jnp.zeros_like, dyn)
        (_, lam0, g), _ = jax.lax.scan(bwd, (kbar0, lam1, g0), (jnp.arange(6), vjps), reverse=True)
        return lam0, g

    def body(carry):
        i, lam, g = carry
        x = ravel_pytree(jax.tree.map(lambda v: v[i - 1], ys))[0]
        lam0, gi = step_vjp(x, ts[i - 1], ts[i], lam)
        return i - 1, lam0, jax.tree.map(jnp.add, g, gi)

    g0 = jax.tree.map(jnp.zeros_like, dyn)
    _, lam0, gdyn = jax.lax.while_loop(lambda c: c[0] > 0, body, (n, ravel_pytree(lamN)[0], g0))
    lam0 = unravel(lam0)
    _, vjp0 = jax.vjp(lambda d: initial_state(withz(d)[0]), dyn)
    (g_init,) = vjp0({k: v for k, v in lam0.items() if k != "cost"})
    gb = jax.grad(lambda d: obj.w_boundary * O.boundary_gain(withz(d)[0]))(dyn)
    gdyn = jax.tree.map(lambda *x: sum(x), gdyn, g_init, gb)
    gz = gdyn if WRT == "gains" else pull_z(gdyn[0])[0]
    return {"total": total, "n": n}, gz

@filter_jit
def adj_batch(z, problem, idx):
    per, g = jax.lax.map(lambda i: adjoint_terms(i, (z, problem)), idx)
    return jnp.mean(per["total"]), jax.tree.map(lambda x: jnp.mean(x, 0), g), per["n"]

fw = dict(val=lambda: T.batch_loss(z, p, idx), fwd=lambda: T.loss_and_grad(z, p, idx), adj=lambda: adj_batch(z, p, jnp.asarray(idx)))
if len(sys.argv) > 4 and sys.argv[4] == "reverse":
    import dataclasses
    p_rev = dataclasses.replace(p, gradient="reverse")
    fw["rev"] = lambda: T.loss_and_grad(z, p_rev, idx)
out, res = {}, {}
for k, f in fw.items():
    t0 = time.perf_counter(); r = jax.block_until_ready(f()); first = time.perf_counter() - t0
    res[k] = r; out[k] = [first]
for _ in range(3):
    for k, f in fw.items():
        t0 = time.perf_counter(); jax.block_until_ready(f()); out[k].append(time.perf_counter() - t0)
for k in out:
    print(k, "first %.1f s, best %.3f s" % (out[k][0], min(out[k][1:])))
print("steps", int(res["adj"][2].sum()))
print("ratio to the value:", ", ".join("%s %.1f" % (k, min(out[k][1:]) / min(out["val"][1:])) for k in out if k != "val"))
gf = res["fwd"][1]; ga = res["adj"][1]
print("loss", float(res["fwd"][0][0]), float(res["adj"][0]))
for kk in gf:
    if "rev" in res:
        a_, b_ = np.asarray(gf[kk]), np.asarray(res["rev"][1][kk])
        print("gradient", kk, "max |forward - reverse| / max |forward|", np.max(np.abs(a_ - b_)) / np.max(np.abs(a_)))
    a_, b_ = np.asarray(gf[kk]), np.asarray(ga[kk])
    print("gradient", kk, "max |forward - adjoint| / max |forward|", np.max(np.abs(a_ - b_)) / np.max(np.abs(a_)))
