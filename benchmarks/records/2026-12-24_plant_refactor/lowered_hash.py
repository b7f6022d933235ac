import hashlib, re
from hyriso_jax.cli import _setup_jax
_setup_jax(cache=False)
from hyriso_jax.config import load_run
from hyriso_jax.simulation import simulate
from hyriso_jax.paper import RUN_NAMES
for n in RUN_NAMES:
    rc = load_run(f"paper/{n}")
    txt = simulate.lower(rc.scenario, rc.solver).as_text()
    txt = re.sub(r"loc\(.*?\)", "", txt)  # source locations differ between the trees
    txt = re.sub(r'#loc\d* = .*\n', '', txt)
    print(n, hashlib.sha256(txt.encode()).hexdigest()[:16], len(txt))
