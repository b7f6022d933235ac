"""value and forward gradient of a tuning job at B, loop kernels on/off (argv[3]: on|off), one device."""
import sys, time, json
name, B, lk = sys.argv[1], int(sys.argv[2]), sys.argv[3]
import jax
jax.config.update("jax_enable_x64", True)
if lk == "on":
    from hyriso_jax.xla_flags import enable_cpu_loop_kernels
    enable_cpu_loop_kernels()
import numpy as np
from hyriso_jax import tune as T
from hyriso_jax.config import load_tune
p = load_tune(f"configs/tuning/{name}.toml").problem
z = T.initial_z(p.specs, p.nominal)
idx = np.arange(B)
out = {}
for mode, f in (("value", lambda: T.batch_loss(z, p, idx)), ("grad", lambda: T.loss_and_grad(z, p, idx))):
    t0 = time.perf_counter(); jax.block_until_ready(f()); first = time.perf_counter() - t0
    ts = []
    for _ in range(3):
        t0 = time.perf_counter(); jax.block_until_ready(f()); ts.append(time.perf_counter() - t0)
    out[mode] = (round(first, 1), round(min(ts), 3))
print(name, B, "loop kernels", lk, out, "ratio %.1f" % (out["grad"][1] / out["value"][1]), flush=True)
