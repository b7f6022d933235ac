"""The eight paper runs on their own programs and on share_programs' four: max relative difference
(of an array's largest value) and step counts.  python sharing.py TAG quick|full (XLA_FLAGS as you set them)."""
import sys, time, os
tag = sys.argv[1]; quick = sys.argv[2] == "quick"
from hyriso_jax.cli import _setup_jax
_setup_jax(cache=False)
import numpy as np
from pathlib import Path
from hyriso_jax.paper import load_paper_runs
from hyriso_jax.batch import share_programs
from hyriso_jax.runner import execute
runs = load_paper_runs(Path(__file__).resolve().parents[3] / "configs" / "paper", quick=quick)
shared = share_programs(runs)
ARR = ("q", "qd", "x", "xd", "e", "p", "s", "sigma_min")
out = {}
t0 = time.perf_counter()
for n in runs:
    a = execute(runs[n]); b = execute(shared[n])
    worst = 0.0
    for k in ARR:
        x, y = np.asarray(getattr(a.trajectory, k), float), np.asarray(getattr(b.trajectory, k), float)
        out[f"{n}/{k}"] = x
        sc = np.nanmax(np.abs(x)); d = np.nanmax(np.abs(x - y))
        worst = max(worst, d / sc if sc > 0 else d)
    print(tag, n, "own vs shared max rel", f"{worst:.2e}", "steps", a.metrics.get("n_steps"), b.metrics.get("n_steps"), flush=True)
np.savez(f"sharing_{tag}_{sys.argv[2]}.npz", **out)  # the own programs' arrays, for compare.py
print(tag, "total", time.perf_counter() - t0)
