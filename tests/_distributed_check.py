"""Run by tests/test_distributed.py: ``batch_metrics`` of a short sweep's first samples, either in
one process with two CPU devices (``one OUT SWEEP``) or as process PID of two joined by
``jax.distributed`` with gloo collectives, one CPU device each (``two OUT SWEEP PID PORT``).
Process 0 writes the gathered per-sample results to OUT (an .npz)."""

import sys

import jax

mode, out, sweep = sys.argv[1:4]
jax.config.update("jax_enable_x64", True)
from hyriso_jax.xla_flags import enable_cpu_loop_kernels  # noqa: E402

enable_cpu_loop_kernels()
if mode == "one":
    jax.config.update("jax_num_cpu_devices", 2)
else:
    pid, port = int(sys.argv[4]), sys.argv[5]
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(coordinator_address=f"localhost:{port}", num_processes=2, process_id=pid)

import numpy as np  # noqa: E402
from jax.experimental import multihost_utils  # noqa: E402

from hyriso_jax.batch import batch_metrics  # noqa: E402
from hyriso_jax.config import load_sweep  # noqa: E402

assert len(jax.devices()) == 2 and len(jax.local_devices()) == (2 if mode == "one" else 1)
cfg = load_sweep(sweep, samples=4, chunk=4)
res = batch_metrics(cfg.run.scenario, cfg.controllers, cfg.model, cfg.seed, np.arange(4), cfg.run.solver)
flat = {}
for name, value in res.items():
    for k, v in (value.items() if isinstance(value, dict) else [("", value)]):
        flat[f"{name}/{k}" if k else name] = np.asarray(multihost_utils.process_allgather(v, tiled=True))
if jax.process_index() == 0:
    np.savez(out, **flat)
