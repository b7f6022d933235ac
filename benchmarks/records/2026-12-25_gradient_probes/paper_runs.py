"""Simulate the eight paper runs and save every trajectory array to OUT.npz (from the tree's root)."""
import sys
import numpy as np
from hyriso_jax.cli import _setup_jax
_setup_jax(cache=False)
import jax
from hyriso_jax.config import load_run
from hyriso_jax.simulation import simulate
from hyriso_jax.paper import RUN_NAMES
out = {}
for n in RUN_NAMES:
    rc = load_run(f"paper/{n}")
    tr = jax.block_until_ready(simulate(rc.scenario, rc.solver))
    for i, leaf in enumerate(jax.tree.leaves(tr)):
        out[f"{n}/{i}"] = np.asarray(leaf)
np.savez(sys.argv[1], **out)
print("saved", len(out))
