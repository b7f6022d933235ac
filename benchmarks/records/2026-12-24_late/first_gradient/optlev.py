import sys, time, collections
OPTS = eval(sys.argv[1]); ND = int(sys.argv[2]); B = int(sys.argv[3]) if len(sys.argv) > 3 else 16
from hyriso_jax.cli import _setup_jax
import jax
if ND > 1:
    jax.config.update("jax_num_cpu_devices", ND)
_setup_jax(cache=False)
import hyriso_jax.xla_flags as XF
XF.CPU_COMPILER_OPTIONS = {**XF.CPU_COMPILER_OPTIONS, **OPTS}
dur = collections.defaultdict(float)
jax.monitoring.register_event_duration_secs_listener(lambda ev, d, **kw: dur.__setitem__(ev, dur[ev] + d))
import numpy as np
from hyriso_jax.config import load_tune
from hyriso_jax.gains import initial_z
import hyriso_jax.objective as O
tc = load_tune("tuning/" + (sys.argv[4] if len(sys.argv) > 4 else "circle_adaptive"))
p = tc.problem; z = initial_z(p.specs, p.nominal)
t = time.perf_counter(); r = jax.block_until_ready(O.loss_and_grad(z, p, np.arange(B), n_devices=ND)); first = time.perf_counter()-t
d = {k.split('/')[-1]: round(v, 2) for k, v in dur.items() if 'duration' in k and v > 0.2}
ts = []
for _ in range(5):
    t = time.perf_counter(); r2 = jax.block_until_ready(O.loss_and_grad(z, p, np.arange(B), n_devices=ND)); ts.append(time.perf_counter()-t)
print(f"{OPTS} ND={ND} B={B}: first {first:.1f} s {d}; best {min(ts):.3f} median {sorted(ts)[2]:.3f}; loss {float(r[0][0])!r} g {float(jax.tree.leaves(r[1])[0])!r}", flush=True)
