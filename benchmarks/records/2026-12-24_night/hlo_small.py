import os, sys
HERE = os.path.dirname(os.path.abspath(__file__))
REC = os.path.join(HERE, "..", "2026-12-24_evening")
src = open(os.path.join(HERE, "parts4.py")).read().split("src = open")[0]
exec(src.split("ADD = '''")[0])
ADD = src.split("ADD = '''")[1].split("'''")[0]
ADD3 = open(os.path.join(HERE, "parts3.py")).read().split("ADD = '''")[1].split("'''")[0]
body = open(os.path.join(REC, "vjpparts.py")).read()
body = body.replace('os.path.join(os.path.dirname(os.path.abspath(__file__)), "rhs2.py")', repr(os.path.join(REC, "rhs2.py")))
body = body.split("for name in sys.argv[1:]:")[0]
exec(body.replace("def loopv(y, name):", ADD3 + ADD + "def loopv(y, name):", 1))
for name in sys.argv[1:]:
    for kind, f, args in (("primal", loopv, (yf,)), ("jvp", loopj, (yf, jnp.ones_like(yf))), ("vjp", loopr, (yf, jnp.ones_like(yf)))):
        c = jax.jit(f, static_argnums=len(args)).lower(*args, name).compile()
        txt = c.as_text()
        print(f"{name} {kind}: small_call {txt.count('xla_cpu_small_call')}, fusions {txt.count(' fusion(')}, whiles {txt.count(' while(')}, bytes {len(txt)}", flush=True)
