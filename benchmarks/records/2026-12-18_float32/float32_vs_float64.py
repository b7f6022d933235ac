"""The paper's eight runs in float32 against float64 (the measurements of docs/design.md, "float32").

    python benchmarks/records/2026-12-18_float32/float32_vs_float64.py OUT.json [--tol RTOL:ATOL]
        [--tol64 RTOL:ATOL] [--runs a,b]

starts one process per dtype (JAX_ENABLE_X64=1 / 0).  float64 runs the paper configs unchanged
(or at ``--tol64``); float32 runs them with the ``[solver]`` tolerances removed (the float32
defaults) or at ``--tol`` (which must be at least the float32 floor).  Each run is executed twice (the first
call compiles); OUT.json holds per run and dtype: steps, rejected steps, status, the metrics,
the wall time of both calls, and the largest distance between the two tip paths.
"""

import json
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve()


def worker(dtype: str, tol: str | None, tol64: str | None, runs: list[str], out: str):
    import jax

    jax.config.update("jax_enable_x64", dtype == "float64")
    import numpy as np

    from hyriso_jax.config import run_from_dict
    from hyriso_jax.paper import default_config_dir
    from hyriso_jax.runner import execute
    from hyriso_jax.toml_io import read_run_toml
    from hyriso_jax.xla_flags import enable_cpu_loop_kernels

    enable_cpu_loop_kernels()
    rows, paths = {}, {}
    for name in runs:
        path = default_config_dir() / f"{name}.toml"
        data = read_run_toml(path)
        if dtype == "float64" and tol64:
            data["solver"]["rtol"], data["solver"]["atol"] = map(float, tol64.split(":"))
        if dtype == "float32":
            if tol is None:
                data["solver"].pop("rtol", None)
                data["solver"].pop("atol", None)
            else:
                data["solver"]["rtol"], data["solver"]["atol"] = map(float, tol.split(":"))
        rc = run_from_dict(data, str(path), path.parent)
        t0 = time.perf_counter()
        res = execute(rc)
        first = time.perf_counter() - t0
        t0 = time.perf_counter()
        res = execute(rc)
        again = time.perf_counter() - t0
        m = res.metrics
        keep = ("rms_error", "rms_error_after_transient", "max_error_after_transient", "final_error", "min_obstacle_distance",
                "collided", "effort", "min_singular_value_J", "n_steps", "status_name", "t_end", "solver")
        row = {k: (m[k].item() if hasattr(m[k], "item") else m[k]) for k in keep}
        row.update(rtol_atol=list(rc.solver.tolerances(rc.scenario.q0.dtype)), n_rejected=int(res.trajectory.n_rejected),
                   first_call_s=first, run_s=again, dtype=str(rc.scenario.q0.dtype))
        rows[name] = row
        paths[name] = np.asarray(res.trajectory.x, dtype=np.float64)
        print(json.dumps({name: row}), flush=True)
    np.savez(out + f".{dtype}.npz", **paths)
    Path(out + f".{dtype}.json").write_text(json.dumps(rows))


def main():
    out = sys.argv[1]
    args = sys.argv[2:]
    tol = args[args.index("--tol") + 1] if "--tol" in args else None
    tol64 = args[args.index("--tol64") + 1] if "--tol64" in args else None
    from hyriso_jax.paper import RUN_NAMES

    runs = args[args.index("--runs") + 1].split(",") if "--runs" in args else list(RUN_NAMES)
    for dtype in ("float64", "float32"):
        env = dict(os.environ, JAX_ENABLE_X64="1" if dtype == "float64" else "0")
        subprocess.run([sys.executable, str(HERE), "--worker", dtype, tol or "", tol64 or "", ",".join(runs), out], env=env,
                       check=True)
    import numpy as np

    rows = {d: json.loads(Path(out + f".{d}.json").read_text()) for d in ("float64", "float32")}
    paths = {d: np.load(out + f".{d}.npz") for d in ("float64", "float32")}
    result = {"float32_tolerances": tol or "defaults", "float64_tolerances": tol64 or "paper", "runs": {}}
    for name in runs:
        a, b = rows["float64"][name], rows["float32"][name]
        xa, xb = paths["float64"][name], paths["float32"][name]
        ok = np.all(np.isfinite(xa), -1) & np.all(np.isfinite(xb), -1)
        ra, rb = a["rms_error_after_transient"], b["rms_error_after_transient"]
        result["runs"][name] = {"float64": a, "float32": b, "max_tip_distance_m": float(np.max(np.linalg.norm(xa[ok] - xb[ok], axis=-1))),
                                "rms_after_transient_rel_diff": abs(rb / ra - 1) if ra else None,
                                "steps_ratio": b["n_steps"] / a["n_steps"], "run_s_ratio": b["run_s"] / a["run_s"]}
    import jax

    result["meta"] = {"jax": jax.__version__, "machine": os.uname().machine, "cpus": os.cpu_count(),
                      "date": time.strftime("%Y-%m-%d"), "note": "shared 2-core machine: ratios within one run, not absolute times"}
    Path(out).write_text(json.dumps(result, indent=1))
    for f in ("float64", "float32"):
        for ext in ("json", "npz"):
            os.unlink(out + f".{f}.{ext}")


if __name__ == "__main__":
    if sys.argv[1] == "--worker":
        worker(sys.argv[2], sys.argv[3] or None, sys.argv[4] or None, sys.argv[5].split(","), sys.argv[6])
    else:
        main()
