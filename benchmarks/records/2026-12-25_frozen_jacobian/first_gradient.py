"""The first forward-mode gradient of a tuning job, in phases: trace and lower, XLA compile,
first call, then the best and median of N calls (default 5); B = 16 samples on one device,
cache off.

    python first_gradient.py CONFIG [N]    (from the repository root; CONFIG in configs/tuning/)
"""
import resource
import sys
import time

from hyriso_jax.cli import _setup_jax

import jax

_setup_jax(cache=False)
import numpy as np  # noqa: E402

import hyriso_jax  # noqa: E402
import hyriso_jax.objective as O  # noqa: E402
from hyriso_jax.config import load_tune  # noqa: E402
from hyriso_jax.gains import initial_z  # noqa: E402

name = sys.argv[1]
n_calls = int(sys.argv[2]) if len(sys.argv) > 2 else 5
tc = load_tune(f"configs/tuning/{name}.toml")
p = tc.problem
z = initial_z(p.specs, p.nominal)
idx = np.arange(16)
t0 = time.perf_counter()
lowered = O._lower_loss_and_grad(z, p, idx)
t1 = time.perf_counter()
lowered.compile()
t2 = time.perf_counter()
r = jax.block_until_ready(O.loss_and_grad(z, p, idx))
t3 = time.perf_counter()
ts = []
for _ in range(n_calls):
    a = time.perf_counter()
    jax.block_until_ready(O.loss_and_grad(z, p, idx))
    ts.append(time.perf_counter() - a)
g = np.concatenate([np.ravel(x) for x in jax.tree.leaves(r[1])])
rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(f"{hyriso_jax.__file__.split('/hyriso_jax/')[0]} {name}: lower {t1 - t0:.2f} s, compile {t2 - t1:.2f} s, "
      f"first call {t3 - t2:.2f} s, first gradient {t3 - t0:.2f} s; calls best {min(ts):.3f} s median "
      f"{sorted(ts)[len(ts) // 2]:.3f} s; peak RSS {rss:.0f} MB; loss {float(r[0][0])!r}; gradient {g.tolist()}")
