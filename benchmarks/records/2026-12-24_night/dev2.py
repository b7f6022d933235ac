import sys, time
ND = int(sys.argv[1]); B = int(sys.argv[2]) if len(sys.argv) > 2 else 16
from hyriso_jax.cli import _setup_jax
import jax
if ND > 1:
    jax.config.update("jax_num_cpu_devices", ND)
_setup_jax(cache=False)
import numpy as np, jax.numpy as jnp
from hyriso_jax.config import load_tune
from hyriso_jax.gains import initial_z
import hyriso_jax.objective as O
tc = load_tune("tuning/circle_adaptive")
p = tc.problem; z = initial_z(p.specs, p.nominal)
print(jax.devices(), p.gradient)
t = time.perf_counter(); r = jax.block_until_ready(O.loss_and_grad(z, p, np.arange(B), n_devices=ND)); print(f"first {time.perf_counter()-t:.1f} s")
ts = []
for _ in range(5):
    t = time.perf_counter(); r2 = jax.block_until_ready(O.loss_and_grad(z, p, np.arange(B), n_devices=ND)); ts.append(time.perf_counter()-t)
print(f"ND={ND} B={B}: best {min(ts):.3f} s median {sorted(ts)[2]:.3f} s; loss {float(r[0][0])!r} grad {jax.tree.leaves(r[1])[0]!r}")
