import sys, time, collections
from hyriso_jax.cli import _setup_jax
import jax
_setup_jax(cache=False)
import numpy as np
from jax._src.interpreters import ad, batching
from jax._src.lax.control_flow import loops
import hyriso_jax.objective as O
from hyriso_jax.config import load_tune
from hyriso_jax.gains import initial_z
log = []
orig_jvp = loops._while_loop_jvp
def wjvp(primals, tangents, **params):
    t = time.perf_counter(); r = orig_jvp(primals, tangents, **params)
    log.append(("while_jvp", len(params["body_jaxpr"].jaxpr.eqns), round(time.perf_counter() - t, 2))); return r
ad.primitive_jvps[loops.while_p] = wjvp
orig_b = batching.fancy_primitive_batchers.get(loops.while_p) or batching.primitive_batchers[loops.while_p]
cnt = collections.Counter()
ojj = ad.jvp_jaxpr
def jj(jaxpr, nonzeros, *a, **k):
    t = time.perf_counter(); r = ojj(jaxpr, nonzeros, *a, **k); dt = time.perf_counter() - t
    if len(jaxpr.jaxpr.eqns) > 200: log.append(("jvp_jaxpr", len(jaxpr.jaxpr.eqns), id(jaxpr), sum(nonzeros), len(nonzeros), round(dt, 3)))
    return r
loops.ad.jvp_jaxpr = jj
obj = batching.batch_jaxpr
def bj(closed_jaxpr, *a, **k):
    t = time.perf_counter(); r = obj(closed_jaxpr, *a, **k); dt = time.perf_counter() - t
    if len(closed_jaxpr.jaxpr.eqns) > 200: log.append(("batch_jaxpr", len(closed_jaxpr.jaxpr.eqns), id(closed_jaxpr), round(dt, 3)))
    return r
loops.batching.batch_jaxpr = bj
tc = load_tune("tuning/" + (sys.argv[1] if len(sys.argv) > 1 else "circle_adaptive"))
p = tc.problem; z = initial_z(p.specs, p.nominal)
idx, w, nd = O._prepare_indices(np.arange(16), 1)
t = time.perf_counter(); O._value_and_grad.lower(z, p, idx, w, nd); print("lower", time.perf_counter() - t)
for l in log: print(l)
for k, v in sorted(cnt.items(), key=lambda kv: -kv[0][1])[:20]: print(k, v)
