import sys, time, json
def hwm():
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) // 1024
name, mode, opts = sys.argv[1], sys.argv[2], json.loads(sys.argv[3])
import jax
jax.config.update("jax_enable_x64", True)
from hyriso_jax.xla_flags import enable_cpu_loop_kernels, compiler_options
enable_cpu_loop_kernels()
import numpy as np
from hyriso_jax import tune as T
import hyriso_jax.objective as O
from hyriso_jax.config import load_tune
p = load_tune(f"configs/tuning/{name}.toml").problem
z = T.initial_z(p.specs, p.nominal)
idx = np.arange(16)
h0 = hwm()
t0 = time.perf_counter()
if mode == "value":
    args, B = O._loss_args(z, p, idx, None)
    low = O._loss_jit.lower(*args)
    call_args = args
else:
    low = O._lower_loss_and_grad(z, p, idx)
    call_args = O._grad_args(z, p, idx, None)
t1 = time.perf_counter()
c = low.compile(compiler_options=dict(compiler_options(), **opts))
t2 = time.perf_counter()
h1 = hwm()
ts = []
for _ in range(4):
    a = time.perf_counter(); r = jax.block_until_ready(c(*call_args)); ts.append(time.perf_counter() - a)
import hyriso_jax
print(hyriso_jax.__file__.split('/hyriso_jax/')[0], name, mode, opts, f"lower {t1-t0:.1f} compile {t2-t1:.1f} s; calls best {min(ts):.3f}; HWM before {h0} after compile {h1} end {hwm()} MB; loss {float(r[0] if mode=='value' else r[0][0])!r}" + ("" if mode == "value" else " grad " + repr(np.concatenate([np.ravel(x) for x in jax.tree.leaves(r[1])]).tolist())), flush=True)
