"""The batch loss (value only) of a tuning job, best and median of N calls after the first;
B = 16 samples on one device, cache off; the denominator of the gradient's ratio.

    python value_calls.py CONFIG [N]    (from the repository root; CONFIG in configs/tuning/)
"""
import sys
import time

from hyriso_jax.cli import _setup_jax

import jax

_setup_jax(cache=False)
import numpy as np  # noqa: E402

import hyriso_jax.objective as O  # noqa: E402
from hyriso_jax.config import load_tune  # noqa: E402
from hyriso_jax.gains import initial_z  # noqa: E402

name = sys.argv[1]
n_calls = int(sys.argv[2]) if len(sys.argv) > 2 else 8
p = load_tune(f"configs/tuning/{name}.toml").problem
z = initial_z(p.specs, p.nominal)
idx = np.arange(16)
r = jax.block_until_ready(O.batch_loss(z, p, idx, n_devices=1))
ts = []
for _ in range(n_calls):
    a = time.perf_counter()
    jax.block_until_ready(O.batch_loss(z, p, idx, n_devices=1))
    ts.append(time.perf_counter() - a)
print(f"{name} value: best {min(ts):.3f} s median {sorted(ts)[len(ts) // 2]:.3f} s; loss {float(r[0])!r}")
