import sys, time, json
from hyriso_jax.cli import _setup_jax
_setup_jax(cache=False)
import jax, numpy as np
from hyriso_jax.config import load_run
from hyriso_jax.simulation import simulate
from hyriso_jax.batch import batch_metrics
out = {}
for n in ("circle_adaptive", "circle_robust"):
    rc = load_run(f"paper/{n}")
    jax.block_until_ready(simulate(rc.scenario, rc.solver).q)
    ts = []
    for _ in range(7):
        t = time.perf_counter(); jax.block_until_ready(simulate(rc.scenario, rc.solver).q); ts.append(time.perf_counter() - t)
    out[n] = float(np.median(ts))
print(json.dumps(out))
