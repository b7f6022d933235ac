import sys, time, os
os.environ["XLA_FLAGS"] = "--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=0"
import jax
jax.config.update("jax_enable_x64", True)
import numpy as np
from hyriso_jax import tune as T
import hyriso_jax.objective as O
from hyriso_jax.config import load_tune
p = load_tune("configs/tuning/circle_robust.toml").problem
z = T.initial_z(p.specs, p.nominal)
idx = np.arange(16)
t0 = time.perf_counter(); low = O._lower_loss_and_grad(z, p, idx); t1 = time.perf_counter(); c = low.compile(); t2 = time.perf_counter()
a = O._grad_args(z, p, idx, None)
ts = []
for _ in range(2):
    s = time.perf_counter(); jax.block_until_ready(c(*a)); ts.append(time.perf_counter() - s)
print(f"loop kernels off: lower {t1-t0:.1f} compile {t2-t1:.1f} calls {min(ts):.2f}")
