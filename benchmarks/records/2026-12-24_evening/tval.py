import time, sys
cfg = sys.argv[1]; seq = sys.argv[2] == "seq"; B = int(sys.argv[3])
T0 = time.perf_counter()
from hyriso_jax.cli import _setup_jax
_setup_jax(cache=False)
import numpy as np, jax
import hyriso_jax.objective as O
from hyriso_jax.config import load_tune
from hyriso_jax.gains import initial_z
orig = O.sharded_vmap
O.sharded_vmap = lambda fn, idx, ops, nd, sequential=False, **kw: orig(fn, idx, ops, nd, sequential=seq if fn is O._sample_terms else sequential, **kw)
tc = load_tune(f"tuning/{cfg}")
p = tc.problem; z = initial_z(p.specs, p.nominal)
import dataclasses
p = dataclasses.replace(p, seed=np.uint32(1))
t = time.perf_counter(); r = jax.block_until_ready(O.batch_loss(z, p, np.arange(B))); tc_ = time.perf_counter() - t
best = 1e9
for _ in range(3):
    t = time.perf_counter(); r = jax.block_until_ready(O.batch_loss(z, p, np.arange(B))); best = min(best, time.perf_counter() - t)
print(cfg, "seq" if seq else "vmap", "B", B, len(jax.devices()), "dev", f"first {tc_:.1f} s best {best:.3f} s", repr(float(r[0])), flush=True)
