import sys, time
tag = sys.argv[1]
from hyriso_jax.cli import _setup_jax
_setup_jax(cache=False)
import numpy as np, jax
from hyriso_jax.config import load_run
from hyriso_jax.batch import batch_metrics
from hyriso_jax.uncertainty import make_uncertainty
for kind in ("adaptive", "robust"):
    rc = load_run(f"paper/circle_{kind}")
    model = make_uncertainty(rc.scenario.plant, default={"dist": "uniform_rel", "rel": 0.2})
    for B in (1, 16, 256):
        idx = np.arange(B)
        t = time.perf_counter(); jax.block_until_ready(batch_metrics(rc.scenario, {kind: rc.scenario.controller}, model, 0, idx, rc.solver)); tc = time.perf_counter() - t
        best = 1e9
        for _ in range(3):
            t = time.perf_counter(); out = jax.block_until_ready(batch_metrics(rc.scenario, {kind: rc.scenario.controller}, model, 0, idx, rc.solver)); best = min(best, time.perf_counter() - t)
        print(tag, kind, "B", B, f"first {tc:.1f} s, best {best:.3f} s, {best/B*1e3:.2f} ms/sample", flush=True)
