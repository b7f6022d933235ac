import time, sys
sb = int(sys.argv[1]); B = int(sys.argv[2])
from hyriso_jax.cli import _setup_jax
_setup_jax(cache=False)
import numpy as np, jax
import hyriso_jax.objective as O
from hyriso_jax.config import load_tune
from hyriso_jax.gains import initial_z
orig = O.sharded_vmap
if sb > 0:
    O.sharded_vmap = lambda fn, idx, ops, nd, sequential=False, **kw: orig(fn, idx, ops, nd, sub_batch=sb if fn is O._sample_terms_and_tangents else None, sequential=False)
tc = load_tune("tuning/circle_adaptive")
p = tc.problem; z = initial_z(p.specs, p.nominal)
print(len(jax.devices()), "devices")
t = time.perf_counter(); r = jax.block_until_ready(O.loss_and_grad(z, p, np.arange(B))); tc_ = time.perf_counter() - t
best = 1e9
for _ in range(3):
    t = time.perf_counter(); r = jax.block_until_ready(O.loss_and_grad(z, p, np.arange(B))); best = min(best, time.perf_counter() - t)
(loss, _), g = r
print("sub_batch", sb, "B", B, f"first {tc_:.1f} s best {best:.2f} s", float(loss), {k: np.asarray(v).ravel()[:2] for k, v in g.items()}, flush=True)
