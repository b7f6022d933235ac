import sys, time, cProfile, pstats
from hyriso_jax.cli import _setup_jax
import jax
_setup_jax(cache=False)
import numpy as np
from hyriso_jax.config import load_tune
from hyriso_jax.gains import initial_z
import hyriso_jax.objective as O
tc = load_tune("tuning/circle_adaptive")
p = tc.problem; z = initial_z(p.specs, p.nominal)
idx, w, nd = O._prepare_indices(np.arange(16), 1)
pr = cProfile.Profile(); t = time.perf_counter(); pr.enable()
tr = O._value_and_grad._jit(True).trace(z, p, idx, w, nd) if hasattr(O._value_and_grad._jit(True), "trace") else O._value_and_grad.lower(z, p, idx, w, nd)
pr.disable(); print("trace", time.perf_counter() - t)
st = pstats.Stats(pr); st.sort_stats("cumulative").print_stats("hyriso_jax|diffrax", 60)
