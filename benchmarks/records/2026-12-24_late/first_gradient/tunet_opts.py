import time, sys, functools, os
T0 = time.perf_counter()
def stamp(msg): print(f"[{time.perf_counter()-T0:7.1f}] {msg}", flush=True)
import hyriso_jax.tune as TU, hyriso_jax.objective as O, hyriso_jax.sweep as SW
def wrap(mod, name):
    f = getattr(mod, name)
    @functools.wraps(f)
    def g(*a, **k):
        t = time.perf_counter(); r = f(*a, **k)
        import jax; jax.block_until_ready(r)
        stamp(f"{name} {time.perf_counter()-t:.2f} s"); return r
    setattr(mod, name, g)
for n in ("batch_loss", "run_sweep", "_nominal_terms", "_write_report", "loss_and_grad"):
    for m in (TU,):
        if hasattr(m, n): wrap(m, n)
import hyriso_jax.xla_flags as XF; XF.CPU_COMPILER_OPTIONS = {**XF.CPU_COMPILER_OPTIONS, **eval(os.environ.get("OPTS", "{}"))}; print(XF.CPU_COMPILER_OPTIONS)
from hyriso_jax import cli
stamp("imports")
OUT = os.environ.get("TOUT", "tune_out")
sys.argv = ["hyriso", "tune", "configs/tuning/circle_adaptive.toml", "--out", OUT, "--no-progress"] + sys.argv[1:]
import shutil; shutil.rmtree(OUT, ignore_errors=True)
import os; os.environ["HYRISO_CACHE_DIR"] = "off"
try:
    cli.main()
except SystemExit: pass
stamp("end")
