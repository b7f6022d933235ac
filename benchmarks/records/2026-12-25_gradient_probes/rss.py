import sys, time
def hwm():
    d = {}
    for line in open("/proc/self/status"):
        if line.startswith(("VmHWM:", "VmRSS:")):
            d[line.split(":")[0]] = int(line.split()[1]) // 1024
    return d
name, mode = sys.argv[1], sys.argv[2]
import jax
jax.config.update("jax_enable_x64", True)
from hyriso_jax.xla_flags import enable_cpu_loop_kernels
enable_cpu_loop_kernels()
import numpy as np
from hyriso_jax import tune as T
import hyriso_jax.objective as O
from hyriso_jax.config import load_tune
p = load_tune(f"configs/tuning/{name}.toml").problem
z = T.initial_z(p.specs, p.nominal)
idx = np.arange(16)
print("start", hwm())
if mode == "value":
    args, B = O._loss_args(z, p, idx, None)
    low = O._loss_jit.lower(*args)
else:
    low = O._lower_loss_and_grad(z, p, idx)
print("lowered", hwm())
c = low.compile()
print("compiled", hwm())
f = (lambda: T.batch_loss(z, p, idx)) if mode == "value" else (lambda: T.loss_and_grad(z, p, idx))
jax.block_until_ready(f())
print("called", hwm())
jax.block_until_ready(f())
print("called again", hwm())
