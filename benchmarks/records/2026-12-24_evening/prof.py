import time, sys
cfgname = sys.argv[1]; B = int(sys.argv[2])
from hyriso_jax.cli import _setup_jax
_setup_jax(cache=False)
import numpy as np, jax
import hyriso_jax.objective as O
from hyriso_jax.config import load_tune
from hyriso_jax.gains import initial_z
tc = load_tune(f"tuning/{cfgname}")
p = tc.problem; z = initial_z(p.specs, p.nominal)
idx = np.arange(B)
def tm(f, n=3):
    t = time.perf_counter(); r = jax.block_until_ready(f()); first = time.perf_counter() - t
    best = 1e9
    for _ in range(n):
        t = time.perf_counter(); r = jax.block_until_ready(f()); best = min(best, time.perf_counter() - t)
    return first, best, r
import dataclasses
pf = dataclasses.replace(p, gradient="forward")
f1, b1, r = tm(lambda: O.batch_loss(z, pf, idx))
steps = np.asarray(r[1][1]["n_steps"])
print("value vmap(forward solver)", f"first {f1:.1f} best {b1:.3f}", "steps", steps.min(), steps.max(), steps.mean(), flush=True)
orig = O.sharded_vmap
O.sharded_vmap = lambda fn, idx, ops, nd, sequential=False, **kw: orig(fn, idx, ops, nd, sequential=True, **kw)
O._loss_jit = O.filter_jit(O._batch_loss.__wrapped__ if hasattr(O._batch_loss, "__wrapped__") else O._batch_loss)
f2, b2, r = tm(lambda: O.batch_loss(z, pf, idx))
print("value sequential", f"first {f2:.1f} best {b2:.3f}", flush=True)
f3, b3, r = tm(lambda: O.loss_and_grad(z, pf, idx))
print("grad forward sequential", f"first {f3:.1f} best {b3:.3f}", "ratio to vmapped value", b3 / b1, "to seq value", b3 / b2, flush=True)
