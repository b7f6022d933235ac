import collections
import sys, time, dataclasses
from hyriso_jax.cli import _setup_jax
import jax, jax.numpy as jnp
_setup_jax(cache=False)
import numpy as np
import diffrax, equinox as eqx
from hyriso_jax.config import load_tune
from hyriso_jax.gains import initial_z
import hyriso_jax.objective as O
import hyriso_jax.simulation as S
import hyriso_jax.solvers as SV
from jax._src.interpreters import ad, batching
from jax._src.lax.control_flow import loops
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
mode = sys.argv[1]
cfgname = sys.argv[2] if len(sys.argv) > 2 else "circle_adaptive"

def _fl(t):
    return [l for l in jax.tree.leaves(t) if eqx.is_inexact_array(l)]

@jax.custom_jvp
def anchor(x, a):
    return x

@anchor.defjvp
def _anchor_jvp(primals, tangents):
    x, a = primals
    xd, ad = tangents
    s = sum(jnp.sum(l) for l in jax.tree.leaves(ad) if l.dtype != jax.dtypes.float0)
    return x, jax.tree.map(lambda d: jnp.where(True, d, s.astype(d.dtype)), xd)

def anchor_f(x, a):
    xs, xt = eqx.partition(x, eqx.is_inexact_array)
    al = _fl(a)
    return eqx.combine(anchor(xs, al), xt)

if mode in ("y0", "both"):
    orig = diffrax.diffeqsolve
    def dsolve(terms, solver, t0, t1, dt0, y0, args=None, **kw):
        return orig(terms, solver, t0, t1, dt0, anchor_f(y0, args), args=args, **kw)
    S.diffrax = type("D", (), {k: getattr(diffrax, k) for k in dir(diffrax) if not k.startswith("__")})
    S.diffrax.diffeqsolve = staticmethod(dsolve)
if mode in ("f0", "both"):
    oinit = SV.Tsit5.init
    def init(self, terms, t0, t1, y0, args):
        first, f0 = oinit(self, terms, t0, t1, y0, args)
        return first, anchor_f(f0, y0)
    SV.Tsit5.init = init

tc = load_tune(f"configs/tuning/{cfgname}.toml")
p = tc.problem
z = initial_z(p.specs, p.nominal)
idx = np.arange(16)
t = time.perf_counter(); low = O._lower_loss_and_grad(z, p, idx); t1 = time.perf_counter()
c = low.compile(); t2 = time.perf_counter()
r = jax.block_until_ready(O.loss_and_grad(z, p, idx)); t3 = time.perf_counter()
ts = []
for _ in range(3):
    a = time.perf_counter(); jax.block_until_ready(O.loss_and_grad(z, p, idx)); ts.append(time.perf_counter() - a)
g = np.concatenate([np.ravel(l) for l in jax.tree.leaves(r[1])])
print(f"{mode} {cfgname}: lower {t1-t:.2f} compile {t2-t1:.2f} first call {t3-t2:.2f} best {min(ts):.3f} loss {float(r[0][0])!r} grad {g.tolist()} hlo {len(low.as_text())}")

for l in log: print(l)
