"""Benchmarks of hyriso_jax (results to JSON + Markdown; never a timed unit test).

Sections:
  model  — jitted M, C·v, Y₂, forward dynamics and the closed-loop right-hand side (circle,
           each controller) of the paper robot: compile time, one call, and per state vmapped
           over 1024 states (and plants).
  batch  — the paper's circle scenario under each controller: wall time and samples/s for a
           range of batch sizes B (one jit-compiled vmapped call), the same samples as a Python
           loop of single solves, SciPy solve_ivp(LSODA) on the same model through jitted
           NumPy-callable functions, and the ratios measured in the same run; compile time cold
           and warm (persistent compilation cache, in a new process).
  solvers — explicit vs implicit/Rosenbrock solvers on the stiff robust loop: steps, wall time
           and max tip deviation from a tight-tolerance reference solve.
  startup — time to first result, each in a new process: `hyriso reproduce` cold and warm, `hyriso
           run` warm, a first `simulate`, the first chunk of the default sweep cold, trace/lower/XLA
           compile of one solve and of a sweep chunk, and LSODA on the eight paper runs; for one or
           more source trees side by side (`--trees`).
  tuning — the gradient of the tuning objective (configs/tuning/circle_adaptive.toml and
           circle_robust.toml) by forward and by reverse mode against the objective's value on the
           same batch, and the peak memory (RSS) of each, each in a fresh process.

Usage:
  python experiments/benchmark.py --out benchmarks            # model + solvers + batch (long)
  python experiments/benchmark.py --quick --out /tmp/bench    # a smoke run (CI)
  python experiments/benchmark.py --sections batch --batch-sizes 1,16,64 --horizon 24

The machine is shared and noisy: compare the ratios measured within one run, not absolute times
across runs.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import jax

from hyriso_jax.xla_flags import enable_cpu_loop_kernels  # noqa: E402

jax.config.update("jax_enable_x64", True)
enable_cpu_loop_kernels()  # as the CLI does; XLA_FLAGS with ...byte_threshold=0 measures without

import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import hyriso_jax as hj  # noqa: E402
from hyriso_jax import config as hconfig  # noqa: E402
from hyriso_jax.batch import batch_metrics, resolve_layout  # noqa: E402
from hyriso_jax.runner import RunConfig, solver_name, with_horizon  # noqa: E402
from hyriso_jax.simulation import resolve_solver  # noqa: E402
from hyriso_jax.uncertainty import make_uncertainty, sample_key  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _jit(f):
    """``jax.jit`` with the compile options of the library's own entry points, so that the model
    rows are compiled as the batch is."""
    return jax.jit(f, compiler_options=hj.xla_flags.compiler_options() or None)


def _time(f, *args, repeat=5, number=1):
    """Best-of-``repeat`` wall time of ``number`` calls (result blocked on)."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            out = f(*args)
        jax.block_until_ready(out)
        best = min(best, (time.perf_counter() - t0) / number)
    return best


def bench_model(quick: bool) -> list[dict]:
    dyn = importlib.import_module("hyriso_jax.dynamics")
    robot = hj.paper_robot()
    rng = np.random.default_rng(0)
    B = 1024
    q = jnp.asarray(rng.uniform(-1, 1, (B, 4)))
    qd = jnp.asarray(rng.uniform(-1, 1, (B, 4)))
    v = jnp.asarray(rng.uniform(-1, 1, (B, 4)))
    a = jnp.asarray(rng.uniform(-1, 1, (B, 4)))
    fns = {
        "M(q)": (lambda r, q, qd, v, a: hj.mass_matrix(r, q)),
        "C(q,qd) v": (lambda r, q, qd, v, a: hj.coriolis_matrix(r, q, qd) @ v),
        "Y2(q,qd,v,a)": (lambda r, q, qd, v, a: hj.regressor(r, q, qd, v, a)),
        "forward dynamics": (lambda r, q, qd, v, a: dyn.forward_dynamics(r, q, qd, v)),
    }
    rows = []
    from hyriso_jax.simulation import initial_state, vector_field

    for kind in ("adaptive", "robust"):  # the closed loop on 1024 states of 1024 perturbed plants
        sc = hconfig.load_run(ROOT / "configs" / "paper" / f"circle_{kind}.toml").scenario
        arrays, static = eqx.partition(sc, eqx.is_array)
        y = initial_state(sc)

        def rhs(r, q, qd, v, a, arrays=arrays, static=static, y=y):
            sc_ = eqx.combine(jax.tree.map(lambda x: x * (1.0 + 0.01 * q[0]), arrays), static)
            return vector_field(10.0 + a[0], {**y, "q": sc_.q0 + 0.1 * q, "qd": qd}, sc_)

        fns[f"closed-loop RHS ({kind})"] = rhs
    for name, f in fns.items():
        one = _jit(f)
        t0 = time.perf_counter()
        jax.block_until_ready(one(robot, q[0], qd[0], v[0], a[0]))
        compile_one = time.perf_counter() - t0
        t_one = _time(one, robot, q[0], qd[0], v[0], a[0], repeat=5, number=200 if not quick else 20)
        vm = _jit(jax.vmap(f, in_axes=(None, 0, 0, 0, 0)))
        t0 = time.perf_counter()
        jax.block_until_ready(vm(robot, q, qd, v, a))
        compile_vm = time.perf_counter() - t0
        t_vm = _time(vm, robot, q, qd, v, a, repeat=5, number=20 if not quick else 3)
        rows.append({"function": name, "compile_s": compile_one, "compile_vmap_s": compile_vm,
                     "one_call_us": t_one * 1e6, "vmap1024_per_state_us": t_vm / B * 1e6})
        print(f"  {name:18s} compile {compile_one:.2f}s  one call {t_one * 1e6:7.1f} us  vmapped {t_vm / B * 1e6:6.3f} us/state", flush=True)
    return rows


def _spatial_scenarios(horizon: float):
    """The planar paper robot on its circle and spatial_2R2S on the helix about its base axis,
    both under the adaptive law with Λ = 6, K_s = 5, Γ = 2 (tests/test_spatial_loop.py's)."""
    sk = importlib.import_module("hyriso_jax.spatial_kinematics")
    planar = hconfig.load_run(ROOT / "configs" / "paper" / "circle_adaptive.toml").scenario
    gains = dict(lam=6.0, ks=5.0, gamma=2.0)
    planar = eqx.tree_at(lambda s: (s.controller, s.t1), planar, (hj.AdaptiveController(planar.plant, **gains),
                                                                  jnp.asarray(horizon)))
    robot = hj.spatial_2r2s_robot()
    q0 = jnp.array([0.0, 0.6, 0.5, 0.2, 0.5, -0.2])
    tip = np.asarray(sk.tip_position(robot, q0))
    helix = hj.Helix(center=(0.0, 0.0, tip[2]), radius=float(np.hypot(tip[0], tip[1])), omega=0.25 * np.pi, rise=0.04,
                     phase=float(np.arctan2(tip[0], tip[1])))
    spatial = hj.Scenario(plant=robot, controller=hj.AdaptiveController(robot, **gains), reference=helix, q0=q0,
                          qd0=jnp.zeros(6), t1=jnp.asarray(horizon))
    return {"planar paper_2R2S, circle": planar, "spatial_2R2S, helix": spatial}


def bench_spatial(quick: bool, horizon: float, B: int) -> list[dict]:
    """Per-sample cost of one closed-loop solve, planar against spatial (same law and gains):
    compile, one warm solve, and a vmapped batch of B plants (lengths and masses ±5 %)."""
    rows = []
    config = hj.SolverConfig(n_save=int(10 * horizon) + 1)
    rng = np.random.default_rng(0)
    for name, sc in _spatial_scenarios(horizon).items():
        t0 = time.perf_counter()
        tr = hj.simulate(sc, config)
        jax.block_until_ready(tr.q)
        compile_one = time.perf_counter() - t0
        t_one = _time(hj.simulate, sc, config, repeat=3)
        scale = jnp.asarray(rng.uniform(0.95, 1.05, (B, 1)))
        batch = eqx.tree_at(lambda s: (s.plant.lengths, s.plant.values),
                            jax.tree.map(lambda x: jnp.broadcast_to(x, (B, *jnp.shape(x))) if eqx.is_array(x) else x, sc),
                            (sc.plant.lengths * scale, sc.plant.values * scale))
        run = eqx.filter_jit(eqx.filter_vmap(lambda s: hj.simulate(s, config)))
        t0 = time.perf_counter()
        out = run(batch)
        jax.block_until_ready(out.q)
        compile_vm = time.perf_counter() - t0
        t_vm = _time(run, batch, repeat=2)
        rows.append({"scenario": name, "n_vars": int(sc.plant.n_vars), "n_theta": int(sc.plant.structure.n_theta),
                     "horizon_s": horizon, "steps": int(tr.n_steps), "status": int(tr.status),
                     "compile_plus_first_s": compile_one, "one_solve_s": t_one, "B": B,
                     "compile_vmap_s": compile_vm, "vmap_per_sample_s": t_vm / B,
                     "batch_statuses_ok": int(np.sum(np.asarray(out.status) == 0))})
        print(f"  {name:28s} compile {compile_one:.1f}s  one solve {t_one:.3f}s  vmapped B={B} {t_vm / B:.4f} s/sample "
              f"({int(tr.n_steps)} steps, status {int(tr.status)})", flush=True)
    return rows


def _with_solver(config, name: str, **settings):
    """``config`` with the solver named ``name`` (the TOML names, ``hyriso_jax.config.SOLVERS``)."""
    fields = {f.name: getattr(config, f.name) for f in dataclasses.fields(config)}
    fields.update(settings)
    fields.pop("solver")
    return hconfig.solver_config(name, **fields)


def _versions() -> dict[str, str]:
    """The versions of the libraries the figures depend on."""
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for dist in ("hyriso_jax", "jax", "jaxlib", "diffrax", "equinox", "lineax", "optimistix", "optax", "numpy", "scipy"):
        try:
            out[dist] = version(dist)
        except PackageNotFoundError:
            out[dist] = "not installed"
    return out


def _circle_run(kind: str, horizon: float):
    rc = hconfig.load_run(ROOT / "configs" / "paper" / f"circle_{kind}.toml")
    n_save = int(round(horizon * 10)) + 1  # the metrics need only a coarse grid
    return with_horizon(rc, horizon, n_save)


def _flat_rhs(rc):
    """The closed loop as a NumPy-callable (t, y) -> dy for SciPy, jitted, plus its Jacobian."""
    from jax.flatten_util import ravel_pytree

    from hyriso_jax.simulation import initial_state, vector_field

    sc = rc.scenario
    y0, unravel = ravel_pytree(initial_state(sc))

    def f(t, y):
        return ravel_pytree(vector_field(t, unravel(y), sc))[0]

    # plain jax.jit, as a user would write it (XLA's default emitters: the 08:53 run of 2026-12-18
    # used the library's options here; one process, alternating: 0.85-0.88 s against 0.74-0.85 s)
    fj = jax.jit(f)
    jj = jax.jit(jax.jacfwd(f, argnums=1))
    return (lambda t, y: np.asarray(fj(t, y))), (lambda t, y: np.asarray(jj(t, y))), np.asarray(y0), unravel


def _scipy_solve(rc, rtol, atol, repeat=1):
    """LSODA on the closed loop of ``rc``: (min wall over ``repeat`` solves, final q, nfev, status).

    The minimum, because this machine's noise only ever adds time: a single LSODA solve of the
    adaptive circle took 0.39 s and 0.75 s within one benchmark run (2026-12-15)."""
    from scipy.integrate import solve_ivp

    fun, jac, y0, unravel = _flat_rhs(rc)
    fun(0.0, y0)
    jac(0.0, y0)  # compile outside the timing
    t1 = float(rc.scenario.t1)
    walls = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        sol = solve_ivp(fun, (0.0, t1), y0, method="LSODA", rtol=rtol, atol=atol, jac=jac, dense_output=False)
        walls.append(time.perf_counter() - t0)
    q_end = sol.y[: rc.scenario.q0.shape[0], -1]
    return min(walls), q_end, sol.nfev, sol.status


def _release_compiled():
    """Drop JAX's caches of compiled programs between benchmark rows that never reuse them.

    A run that kept them died after ~30 large programs with LLVM's "Cannot allocate memory"
    while gigabytes were free; each XLA:CPU executable holds memory maps, so the likely limit is
    vm.max_map_count (65 530 here).  With this release the same run completed."""
    import gc

    jax.clear_caches()
    gc.collect()


def bench_batch(quick: bool, batch_sizes: dict[str, list[int]], horizon: float, kinds: list[str], loop_n: int,
                scipy_n: int, save=lambda out: None, scipy_repeat: int = 1, repeat: int = 1) -> dict:
    """``save(partial)`` is called after each controller, so an interrupted run keeps those.
    Each batch is timed ``repeat`` times (the same samples) and the fastest counts,
    as LSODA's fastest of ``scipy_repeat`` solves does."""
    out = {}
    references = {}  # (kind, solver) -> the Python loop's and LSODA's figures, shared by the layouts
    for entry in kinds:
        base, _, layout = entry.partition("@")  # "robust@vmap": the batch in the given layout
        kind, _, solver = base.partition(":")  # "robust:tsit5": the robust loop on another solver
        layout = layout or "auto"
        rc = _circle_run(kind, horizon)
        if solver:
            rc = RunConfig(rc.name, rc.scenario, _with_solver(rc.solver, solver), rc.source)
        robot = rc.scenario.plant
        model = make_uncertainty(robot, default={"dist": "uniform_rel", "rel": 0.2})
        ctrls = {kind: rc.scenario.controller}
        rows = []
        # the horizon is a numeric leaf: a 0.1 s run of the same structure compiles the program
        short = eqx.tree_at(lambda s: s.t1, rc.scenario, jnp.asarray(0.1, rc.scenario.t1.dtype))
        for B in batch_sizes[entry]:
            idx = np.arange(B)
            t0 = time.perf_counter()
            jax.block_until_ready(batch_metrics(short, ctrls, model, 0, idx, rc.solver, layout=layout))
            first = time.perf_counter() - t0
            walls = []
            for _ in range(repeat):
                t0 = time.perf_counter()
                res = jax.block_until_ready(batch_metrics(rc.scenario, ctrls, model, 0, idx + B, rc.solver, layout=layout))
                walls.append(time.perf_counter() - t0)
            wall = min(walls)
            steps = np.asarray(res[kind]["n_steps"])
            rows.append({"B": B, "layout": resolve_layout(layout, ctrls, rc.solver, B), "compile_plus_first_s": first, "wall_s": wall, "walls_s": walls, "per_sample_s": wall / B,
                         "samples_per_s": B / wall, "max_steps": int(steps.max()), "mean_steps": float(steps.mean()),
                         "failed": int((np.asarray(res[kind]["status"]) != 0).sum())})
            print(f"  {kind} B={B:5d}: {wall:8.2f}s  {B / wall:8.2f} samples/s  steps mean {steps.mean():.0f} max {steps.max()}", flush=True)
            _release_compiled()
        if (kind, solver) not in references:
            # Python loop of single solves (what a user writes without vmap): B = 1 calls
            from hyriso_jax.runner import execute

            loop_times = []
            for i in range(loop_n):
                sc = model.sample_scenario(sample_key(0, 10_000 + i), rc.scenario)
                r = execute(RunConfig("loop", sc, rc.solver, "bench"))
                loop_times.append(r.wall_s)
            loop_per = float(np.median(loop_times[1:] if len(loop_times) > 1 else loop_times))
            # SciPy LSODA on the same samples
            scipy_times, agree = [], []
            for i in range(scipy_n):
                sc = model.sample_scenario(sample_key(0, 10_000 + i), rc.scenario)
                rci = RunConfig("scipy", sc, rc.solver, "bench")
                wall, q_end, nfev, status = _scipy_solve(rci, *rc.solver.tolerances(), scipy_repeat)
                scipy_times.append(wall)
                tr = hj_simulate(rci)
                valid = np.asarray(tr.valid)
                q_jax = np.asarray(tr.q)[valid][-1]
                x_j = np.asarray(hj.tip_position(sc.plant, jnp.asarray(q_jax)))
                x_s = np.asarray(hj.tip_position(sc.plant, jnp.asarray(q_end)))
                agree.append(float(np.linalg.norm(x_j - x_s)))
            scipy_per = float(np.median(scipy_times)) if scipy_times else float("nan")
            references[kind, solver] = (loop_per, scipy_per, agree)
        loop_per, scipy_per, agree = references[kind, solver]
        for row in rows:
            row["speedup_vs_lsoda"] = scipy_per / row["per_sample_s"]
            row["speedup_vs_python_loop"] = loop_per / row["per_sample_s"]
        out[entry] = {"rows": rows, "python_loop_per_sample_s": loop_per, "lsoda_per_sample_s": scipy_per, "lsoda_repeat": scipy_repeat,
                     "lsoda_tip_difference_m": agree, "horizon_s": horizon, "solver": solver_name(resolve_solver(rc.solver, rc.scenario.controller)),
                     "layout": layout,
                     **dict(zip(("rtol", "atol"), rc.solver.tolerances()))}
        print(f"  {kind}: python loop {loop_per:.3f}s/sample, LSODA {scipy_per:.3f}s/sample, tip agreement {agree}", flush=True)
        _release_compiled()
        save(out)
    return out


def hj_simulate(rc):
    from hyriso_jax.simulation import simulate

    return jax.block_until_ready(simulate(rc.scenario, rc.solver))


def bench_compile_cache(horizon: float) -> dict:
    """Cold compile, then warm from the caches in a new process, set up as the CLI sets itself up
    (``cli._setup_jax``: the persistent compilation cache in ``HYRISO_CACHE_DIR``): a single run
    (``hyriso run``'s path) and the first chunk of a sweep (B = 16, ``batch_metrics``), either
    through the program cache as ``hyriso sweep`` runs it (``cli._program_cache``: the traced
    program read from disk) or traced anew."""
    import tempfile

    cache = tempfile.mkdtemp(prefix="hyriso_cache_")
    code = (
        "import time; t0 = time.perf_counter(); import sys; from hyriso_jax.cli import _program_cache, _setup_jax; _setup_jax();"
        "import jax, numpy as np; from hyriso_jax import config as C; from hyriso_jax.runner import with_horizon, execute;"
        "from hyriso_jax.batch import batch_metrics; from hyriso_jax.uncertainty import make_uncertainty;"
        f"rc = with_horizon(C.load_run({str(ROOT / 'configs/paper/circle_adaptive.toml')!r}), {horizon}, 11);"
        "m = make_uncertainty(rc.scenario.plant, default={'dist': 'uniform_rel', 'rel': 0.2}); mode = sys.argv[1];"
        "t1 = time.perf_counter();"
        "r = execute(rc) if mode == 'run' else jax.block_until_ready(batch_metrics(rc.scenario, {'adaptive': rc.scenario.controller},"
        " m, 0, np.arange(16), rc.solver, programs=_program_cache() if mode == 'sweep' else None));"
        "t2 = time.perf_counter(); print(t1 - t0, t2 - t1, t2 - t0)"
    )
    env = dict(os.environ, HYRISO_CACHE_DIR=cache)
    env.pop("EQX_ON_ERROR", None)
    what = {"run": "one run (hyriso run)", "sweep": "sweep chunk, B = 16, program cache (hyriso sweep)",
            "sweep_traced": "sweep chunk, B = 16, traced"}
    rows = []
    for label in ("cold", "warm"):
        for mode, name in what.items():
            res = subprocess.run([sys.executable, "-c", code, mode], capture_output=True, text=True, check=True, env=env)
            imp, call, total = (float(x) for x in res.stdout.strip().splitlines()[-1].split())
            rows.append({"cache": label, "mode": mode, "what": name, "import_and_load_s": imp, "first_result_from_call_s": call,
                         "first_result_from_start_s": total})
            print(f"  {label} {mode}: imports {imp:.1f}s, first result {call:.1f}s after the call, {total:.1f}s after start",
                  flush=True)
    return {"rows": rows, "horizon_s": horizon,
            "note": "each row a new process; the cold rows fill the caches in this order, so each traced sweep chunk "
                    "is a program of its own (the program cache's compiled program differs from the traced one)"}


_STARTUP_CHILD = r"""
import json, sys, time
T0 = time.perf_counter()
mode, spec = sys.argv[1], json.loads(sys.argv[2])
out = {}
if mode == "cli":  # the hyriso command in this process, with JAX's compile events summed
    import collections
    import jax.monitoring as mon
    durations, counts = collections.defaultdict(float), collections.Counter()
    def on_duration(name, secs, **kw):
        durations[name] += secs
        counts[name] += 1
    mon.register_event_duration_secs_listener(on_duration)
    mon.register_event_listener(lambda name, **kw: counts.update([name]))
    from hyriso_jax.cli import main
    out["returncode"] = main(spec["argv"])
    short = {"/jax/core/compile/jaxpr_trace_duration": "trace_s", "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower_s",
             "/jax/core/compile/backend_compile_duration": "xla_compile_s",
             "/jax/compilation_cache/cache_retrieval_time_sec": "cache_retrieval_s"}
    out.update({v: durations.get(k, 0.0) for k, v in short.items()})
    out["n_backend_compiles"] = counts["/jax/core/compile/backend_compile_duration"]
    out["n_cache_hits"] = counts["/jax/compilation_cache/cache_hits"]
    out["n_traces"] = counts["/jax/core/compile/jaxpr_trace_duration"]
elif mode == "simulate":  # a library user's first simulate of a structure (no persistent cache)
    import jax
    jax.config.update("jax_enable_x64", True)
    from hyriso_jax.xla_flags import enable_cpu_loop_kernels
    enable_cpu_loop_kernels()
    from hyriso_jax.config import load_run
    from hyriso_jax.simulation import simulate
    rc = load_run(spec["config"])
    t1 = time.perf_counter()
    jax.block_until_ready(simulate(rc.scenario, rc.solver))
    out["first_call_s"] = time.perf_counter() - t1
elif mode == "split":  # trace vs lower vs XLA compile of one solve and of a sweep chunk (no cache)
    import jax
    jax.config.update("jax_enable_x64", True)
    from hyriso_jax.xla_flags import enable_cpu_loop_kernels, compiler_options
    enable_cpu_loop_kernels()
    import equinox as eqx, numpy as np, jax.numpy as jnp
    from hyriso_jax.config import load_run, load_sweep
    from hyriso_jax import runner, batch
    def split(fn, args):
        dynamic, static = eqx.partition(args, eqx.is_array)
        leaves, treedef = jax.tree.flatten(dynamic)
        def flat(*arrays):
            return fn(*eqx.combine(jax.tree.unflatten(treedef, arrays), static))
        jitted = jax.jit(flat, compiler_options=compiler_options() or None)
        t0 = time.perf_counter(); traced = jitted.trace(*leaves); t1 = time.perf_counter()
        lowered = traced.lower(); t2 = time.perf_counter()
        compiled = lowered.compile(); t3 = time.perf_counter()
        jax.block_until_ready(compiled(*leaves)); t4 = time.perf_counter()
        return {"trace_s": t1 - t0, "lower_s": t2 - t1, "xla_compile_s": t3 - t2, "first_run_s": t4 - t3,
                "stablehlo_chars": len(lowered.as_text())}
    for kind in ("adaptive", "robust"):
        rc = load_run(spec["run_" + kind])
        out["solve_" + kind] = split(runner._simulate_with_metrics.__wrapped__, (rc.scenario, rc.solver))
    cfg = load_sweep(spec["sweep"])
    idx, B = batch.pad_indices(np.arange(cfg.chunk), 1)
    layout = batch.resolve_layout(cfg.layout, cfg.controllers, cfg.run.solver, B)
    args = (jnp.asarray(idx), jnp.asarray(cfg.seed, jnp.uint32), cfg.run.scenario, dict(cfg.controllers), cfg.model,
            cfg.run.solver, 1, layout)
    out["batch"] = split(batch._batch_sharded.__wrapped__, args)
    out["batch"].update(B=int(B), layout=layout)
elif mode == "scipy":  # LSODA on the library's jitted closed-loop vector field, for each run
    import jax
    jax.config.update("jax_enable_x64", True)
    import numpy as np
    from jax.flatten_util import ravel_pytree
    from scipy.integrate import solve_ivp
    from hyriso_jax.paper import load_paper_runs
    from hyriso_jax.simulation import initial_state, vector_field
    runs = load_paper_runs(spec.get("configs"), quick=spec.get("quick", False))
    solve_s, rows = 0.0, {}
    for name, rc in runs.items():
        sc = rc.scenario
        y0, unravel = ravel_pytree(initial_state(sc))
        f = lambda t, y, sc=sc, unravel=unravel: ravel_pytree(vector_field(t, unravel(y), sc))[0]
        fj, jj = jax.jit(f), jax.jit(jax.jacfwd(f, argnums=1))
        fun, jac = (lambda t, y: np.asarray(fj(t, y))), (lambda t, y: np.asarray(jj(t, y)))
        t0 = time.perf_counter()
        sol = solve_ivp(fun, (0.0, float(sc.t1)), np.asarray(y0), method="LSODA", rtol=rc.solver.rtol, atol=rc.solver.atol, jac=jac,
                        t_eval=np.linspace(0.0, float(sc.t1), rc.solver.n_save))
        rows[name] = {"wall_s": time.perf_counter() - t0, "nfev": int(sol.nfev), "status": int(sol.status)}
    out["runs"] = rows
out["from_start_s"] = time.perf_counter() - T0
import hyriso_jax
out["package"] = hyriso_jax.__file__  # which tree ran
print("STARTUP-JSON " + json.dumps(out))
"""


def _startup_child(mode: str, spec: dict, env: dict) -> dict:
    """Run one measurement of the startup section in a new process; its wall time from before the
    process starts to its exit is ``wall_s`` (interpreter start and imports included)."""
    import tempfile

    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="hyriso_startup_cwd_") as cwd:  # not a checkout: `-c` puts the cwd first on sys.path
        res = subprocess.run([sys.executable, "-c", _STARTUP_CHILD, mode, json.dumps(spec)], capture_output=True, text=True,
                             env=env, cwd=cwd)
    wall = time.perf_counter() - t0
    lines = [ln for ln in res.stdout.splitlines() if ln.startswith("STARTUP-JSON ")]
    if res.returncode != 0 or not lines:
        raise RuntimeError(f"startup child {mode} failed ({res.returncode}):\n{res.stderr[-3000:]}")
    return {**json.loads(lines[-1][len("STARTUP-JSON "):]), "wall_s": wall}


STARTUP_ROWS = ("reproduce", "run", "simulate", "sweep", "split", "scipy")


def bench_startup(trees: list[str], rounds: int, quick: bool, rows_wanted=STARTUP_ROWS) -> dict:
    """Time to first result, each measurement a new process (``wall_s``: from before the process
    starts to its exit), with the caches (``HYRISO_CACHE_DIR``: JAX's persistent compilation cache
    and the program cache) in a new temporary folder per tree and round:

    - ``hyriso reproduce`` cold (empty caches), then warm (the same caches again);
    - ``hyriso run configs/paper/circle_adaptive.toml`` warm (after the reproduction filled the caches);
    - a library user's first ``simulate`` of the adaptive and of the robust circle (no persistent cache);
    - the first chunk of the default sweep (``configs/sweeps/circle_pm20.toml``: two controllers,
      chunk 64), cold;
    - trace, lowering and XLA compile of one solve (``runner.execute``'s program) and of that
      sweep chunk (one device), split by ``jax.stages``, no cache;
    - SciPy: ``solve_ivp`` LSODA (rtol/atol of the run configs, the same save grid) on the library's
      own closed-loop vector field, jit-compiled (and its ``jacfwd`` Jacobian), for each of the eight
      paper runs; its ``wall_s`` from process start includes those jit compiles.

    ``trees``: source folders put first on ``PYTHONPATH`` (e.g. main's commit and this branch); each
    round measures every tree, one after the other, so that before and after share the machine's load.
    ``rows_wanted``: the groups of rows to measure (``STARTUP_ROWS``).
    """
    import shutil
    import tempfile

    paper_dir = ROOT / "configs" / "paper"
    sweep = ROOT / "configs" / "sweeps" / "circle_pm20.toml"
    quick_flag = ["--quick"] if quick else []
    out = {"trees": trees, "rounds": [], "quick": quick}
    for r in range(rounds):
        round_rows = {}
        for tree in trees:
            cache = Path(tempfile.mkdtemp(prefix="hyriso_startup_"))
            work = Path(tempfile.mkdtemp(prefix="hyriso_startup_out_"))
            env = dict(os.environ, HYRISO_CACHE_DIR=str(cache / "cache"), PYTHONPATH=os.pathsep.join([tree, os.environ.get("PYTHONPATH", "")]))
            env.pop("EQX_ON_ERROR", None)
            rows = {}
            try:
                repro = ["reproduce", "--configs", str(paper_dir), "--no-progress", *quick_flag]
                if "reproduce" in rows_wanted:
                    rows["reproduce_cold"] = _startup_child("cli", {"argv": [*repro, "--out", str(work / "cold")]}, env)
                    rows["reproduce_warm"] = _startup_child("cli", {"argv": [*repro, "--out", str(work / "warm")]}, env)
                run = ["run", str(paper_dir / "circle_adaptive.toml"), "--out", str(work / "run")] + (["--horizon", "10"] if quick else [])
                if "run" in rows_wanted:
                    _startup_child("cli", {"argv": run}, env)  # fills the caches for this exact run (a quick reproduction has other horizons)
                    rows["run_warm"] = _startup_child("cli", {"argv": run}, env)
                env_nocache = dict(env, HYRISO_CACHE_DIR="off")
                if "simulate" in rows_wanted:
                    for kind in ("adaptive", "robust"):
                        rows[f"simulate_{kind}"] = _startup_child("simulate", {"config": str(paper_dir / f"circle_{kind}.toml")}, env_nocache)
                shutil.rmtree(cache, ignore_errors=True)
                sw = ["sweep", str(sweep), "--out", str(work / "sweep"), "--no-progress", "--samples", "64", "--chunk", "64"]
                if "sweep" in rows_wanted:
                    rows["sweep_first_chunk_cold"] = _startup_child("cli", {"argv": sw}, env)
                if "split" in rows_wanted:
                    rows["split"] = _startup_child("split", {"run_adaptive": str(paper_dir / "circle_adaptive.toml"),
                                                             "run_robust": str(paper_dir / "circle_robust.toml"), "sweep": str(sweep)},
                                                   env_nocache)
                if "scipy" in rows_wanted:
                    rows["scipy"] = _startup_child("scipy", {"configs": str(paper_dir), "quick": quick}, env_nocache)
            finally:
                shutil.rmtree(cache, ignore_errors=True)
                shutil.rmtree(work, ignore_errors=True)
            round_rows[tree] = rows
            print(f"  round {r} {tree}: " + "; ".join(f"{k} {v['wall_s']:.1f}s" for k, v in rows.items() if "wall_s" in v), flush=True)
        out["rounds"].append(round_rows)
    return out


def bench_solvers(quick: bool, horizon: float) -> list[dict]:
    from hyriso_jax.simulation import simulate

    rows = []
    for kind in ("adaptive", "robust"):
        rc = _circle_run(kind, horizon)
        rc = RunConfig(rc.name, rc.scenario, dataclasses.replace(rc.solver, n_save=int(horizon * 100) + 1), rc.source)
        ref = simulate(rc.scenario, _with_solver(rc.solver, "dopri8", rtol=1e-11, atol=1e-13, max_steps=4_000_000))
        cands = [("adams", 1e-6, 1e-8), ("tsit5", 1e-6, 1e-8), ("esdirk5", 1e-6, 1e-8)]
        if not quick:
            cands += [("diffrax_tsit5", 1e-6, 1e-8), ("dopri5", 1e-6, 1e-8), ("rodas4", 1e-5, 1e-7), ("rodas4", 1e-6, 1e-8), ("rodas4", 1e-4, 1e-6),
                      ("kvaerno5", 1e-6, 1e-8), ("esdirk5", 1e-5, 1e-7)]
        for solver, rtol, atol in cands:
            cfg = _with_solver(rc.solver, solver, rtol=rtol, atol=atol, max_steps=400_000)
            tr = jax.block_until_ready(simulate(rc.scenario, cfg))
            wall = _time(lambda: simulate(rc.scenario, cfg), repeat=2 if not quick else 1)
            dev = float(np.nanmax(np.linalg.norm(np.asarray(tr.x) - np.asarray(ref.x), axis=1)))
            rows.append({"controller": kind, "solver": solver, "rtol": rtol, "atol": atol, "steps": int(tr.n_steps),
                         "rejected": int(tr.n_rejected), "wall_s": wall, "max_tip_deviation_m": dev, "status": int(tr.status)})
            print(f"  {kind:8s} {solver:8s} rtol {rtol:g}: {int(tr.n_steps):6d} steps {wall:7.2f}s  tip dev {dev:.2e}", flush=True)
            _release_compiled()
    return rows


_TUNING_CHILD = r"""
import json, resource, sys, time, dataclasses


def peak_rss_mb():
    # VmHWM: this process's own high-water mark.  ru_maxrss is not: Linux carries it over
    # fork + execve, so a child of a large parent reports the parent's RSS (that is how all rows
    # of an earlier run showed the same 3254 MB).
    try:
        for line in open("/proc/self/status"):
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
import jax
jax.config.update("jax_enable_x64", True)
import numpy as np, equinox as eqx, jax.numpy as jnp
from hyriso_jax import tune as T
from hyriso_jax.config import load_tune
from hyriso_jax.gains import GainSpec
mode, B, horizon, ck, path, shape, repeat = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), sys.argv[4], sys.argv[5], sys.argv[6], int(sys.argv[7])
cfg = load_tune(path)
p = eqx.tree_at(lambda q: q.nominal.t1, cfg.problem, jnp.asarray(horizon))
p = dataclasses.replace(p, solver=dataclasses.replace(p.solver, checkpoints=None if ck == "none" else int(ck)),
                        gradient="forward" if mode == "value" else mode)
if shape != "config":  # every tuned gain as one number ("scalar") or per entry where it can be ("diagonal")
    specs = tuple(dataclasses.replace(g, shape=shape if shape in T.TUNABLE[g.name] else "scalar") for g in p.specs)
    p = dataclasses.replace(p, specs=specs)
z = T.initial_z(p.specs, p.nominal)
n_scalars = int(sum(np.size(v) for v in z.values()))
idx = np.arange(B)
pv = dataclasses.replace(p, gradient="forward")  # the value on the loop's own solver, as in the value's row
value = lambda: T.batch_loss(z, pv, idx)
f = value if mode == "value" else (lambda: T.loss_and_grad(z, p, idx))


def timed(fn):
    t0 = time.perf_counter(); out = jax.block_until_ready(fn()); return time.perf_counter() - t0, out


first, out = timed(f)
times = []
for _ in range(repeat):
    t, out = timed(f); times.append(t)
peak = peak_rss_mb()  # before anything else is compiled in this process
row = {"mode": mode, "n_scalars": n_scalars, "compile_plus_first_s": first, "wall_s": min(times), "calls_s": times}
if mode != "value":
    # the value compiled in this process too, then value and gradient calls in turn: a ratio
    # whose two figures saw the same machine at the same time
    timed(value)
    pairs = [(timed(value)[0], timed(f)[0]) for _ in range(repeat)]
    row.update(interleaved_value_s=min(v for v, _ in pairs), interleaved_wall_s=min(g for _, g in pairs))
    row["interleaved_ratio"] = row["interleaved_wall_s"] / row["interleaved_value_s"]
loss = out[0] if mode == "value" else out[0][0]
per = out[1][1] if mode == "value" else out[0][1][1]
grad = None if mode == "value" else {k: np.asarray(v).reshape(-1).tolist() for k, v in out[1].items()}
row.update(loss=float(loss), mean_steps=float(np.mean(per["n_steps"])), max_steps=int(np.max(per["n_steps"])), peak_rss_mb=peak, grad=grad)
print(json.dumps(row))
"""


TUNING_CONFIGS = ("circle_adaptive", "circle_robust")


def bench_tuning(batches: list[int], horizon: float | None, configs=TUNING_CONFIGS, modes=("value", "forward", "reverse"),
                 shapes=("config",), checkpoints="none", timeout: float = 1800.0, on_row=None, repeat: int = 3) -> list[dict]:
    """The value of the tuning objective against its gradient (forward and reverse mode) on the
    same batch, each in a new process (compile + first call, the fastest of ``repeat`` more calls,
    peak RSS; a gradient's process then also times ``repeat`` value and gradient calls in turn,
    the "interleaved" ratio, which a shared machine's load changes less); ``shapes`` other than
    "config" re-shape every tuned gain (e.g. "diagonal": more scalars, to find the
    forward/reverse crossover).  ``horizon`` None: the config's own.  A child that runs
    longer than ``timeout`` seconds is stopped and recorded as timed out; ``on_row(rows)`` is
    called after every row (to save partial results)."""
    rows = []
    for name in configs:
        path = str(ROOT / "configs" / "tuning" / f"{name}.toml")
        h = horizon if horizon is not None else float(hconfig.load_tune(path).problem.nominal.t1)
        for B in batches:
            for shape in shapes:
                value = None
                for mode in modes:
                    try:
                        res = subprocess.run([sys.executable, "-c", _TUNING_CHILD, mode, str(B), str(h), checkpoints, path, shape, str(repeat)],
                                             capture_output=True, text=True, timeout=timeout)
                    except subprocess.TimeoutExpired:
                        rows.append({"mode": mode, "config": name, "B": B, "horizon_s": h, "checkpoints": checkpoints,
                                     "shape": shape, "timed_out_after_s": timeout})
                        print(f"  {name} B {B} {mode}: stopped after {timeout:.0f} s", flush=True)
                        if on_row:
                            on_row(rows)
                        continue
                    if res.returncode != 0:
                        print(f"  {name} B {B} {mode}: failed\n{res.stderr[-2000:]}", flush=True)
                        continue
                    row = json.loads(res.stdout.strip().splitlines()[-1])
                    row.update(config=name, B=B, horizon_s=h, checkpoints=checkpoints, shape=shape)
                    if mode == "value":
                        value = row
                    elif value is not None:
                        row["ratio_to_value"] = row["wall_s"] / value["wall_s"]
                        row["rss_ratio_to_value"] = row["peak_rss_mb"] / value["peak_rss_mb"]
                    rows.append(row)
                    if on_row:
                        on_row(rows)
                    print(f"  {name:16s} B {B:3d} {shape:8s} {mode:8s} ({row['n_scalars']:2d} scalars): {row['wall_s']:.2f}s "
                          f"(first {row['compile_plus_first_s']:.1f}s), peak RSS {row['peak_rss_mb']:.0f} MB"
                          + (f", {row['ratio_to_value']:.2f}x value" if "ratio_to_value" in row else "")
                          + (f" ({row['interleaved_ratio']:.2f}x in turn)" if "interleaved_ratio" in row else ""), flush=True)
                fwd = next((r for r in rows[::-1] if r["config"] == name and r["B"] == B and r["shape"] == shape and r["mode"] == "forward"), None)
                rev = next((r for r in rows[::-1] if r["config"] == name and r["B"] == B and r["shape"] == shape and r["mode"] == "reverse"), None)
                if fwd and rev and fwd.get("grad") and rev.get("grad"):
                    a = np.concatenate([np.asarray(v) for v in fwd["grad"].values()])
                    b = np.concatenate([np.asarray(rev["grad"][k]) for k in fwd["grad"]])
                    fwd["max_rel_difference_to_reverse"] = float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))
    return rows


def bench_tune_cli(name: str = "circle_adaptive", steps: int | None = None) -> dict:
    """``hyriso tune configs/tuning/NAME.toml`` end to end in a new process (held-out evaluation
    included; no compilation cache), from an empty output folder."""
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "hyriso_jax.cli", "tune", str(ROOT / "configs" / "tuning" / f"{name}.toml"),
               "--out", str(Path(tmp) / "out"), "--no-progress", *(["--steps", str(steps)] if steps else [])]
        env = dict(os.environ, HYRISO_CACHE_DIR="off")
        t0 = time.perf_counter()
        res = subprocess.run(cmd, capture_output=True, text=True, env=env)
        wall = time.perf_counter() - t0
        summary = json.loads((Path(tmp) / "out" / "summary.json").read_text()) if res.returncode == 0 else {}
    row = {"mode": "cli", "config": name, "steps": summary.get("steps", steps), "wall_s": wall, "returncode": res.returncode,
           "gradient": summary.get("gradient"), "initial_loss": summary.get("initial_loss"), "best_loss": summary.get("best_loss"),
           "tuning_wall_s": summary.get("tuning_wall_s"), "devices": summary.get("devices"),
           "held_out": {k: summary.get("evaluation", {}).get(k) for k in ("initial_loss", "tuned_loss")}}
    print(f"  hyriso tune {name}: {wall:.1f} s end to end ({row['steps']} steps, {row['gradient']} mode), "
          f"loss {row['initial_loss']} -> {row['best_loss']}", flush=True)
    return row


def write_markdown(path: Path, res: dict) -> None:
    L = [f"# hyriso_jax benchmark ({res['meta']['date']}, {res['meta']['machine']})", ""]
    L += [f"Devices: {res['meta']['devices']}; float64. Ratios are measured within one run (one section).",
          f"XLA_FLAGS: `{res['meta'].get('xla_flags') or '(none)'}`; compile options of the entry points (and of the "
          f"model rows; LSODA's right-hand side is plain jax.jit after the run of 2026-12-18 08:53): `{res['meta'].get('compiler_options', '(not recorded)')}`.", ""]
    dated = {k: m["date"] for k, m in res.get("section_meta", {}).items() if m.get("date") != res["meta"]["date"]}
    if dated:
        L += ["Sections kept from earlier runs: " + ", ".join(f"{k} ({d})" for k, d in sorted(dated.items())) + ".", ""]
    if "model" in res:
        L += ["## Model (paper 2R2S robot)", "", "| function | compile [s] | one jitted call [µs] | vmapped ×1024 [µs/state] |", "|---|---|---|---|"]
        L += [f"| {r['function']} | {r['compile_s']:.2f} | {r['one_call_us']:.1f} | {r['vmap1024_per_state_us']:.3f} |" for r in res["model"]]
        L.append("")
    if "solvers" in res:
        L += ["## Solvers on the closed loop (circle)", "", "| controller | solver | rtol | steps | rejected | wall [s] | max tip deviation from reference [m] |", "|---|---|---|---|---|---|---|"]
        L += [f"| {r['controller']} | {r['solver']} | {r['rtol']:g} | {r['steps']} | {r['rejected']} | {r['wall_s']:.2f} | {r['max_tip_deviation_m']:.1e} |" for r in res["solvers"]]
        L.append("")
    if "batch" in res:
        for kind, b in res["batch"].items():
            n_rep = len(b["rows"][0].get("walls_s", [0])) if b["rows"] else 1
            L += [f"## Batch: circle, {kind} ({b['solver']}, layout {b.get('layout', 'vmap')}, rtol {b['rtol']:g}, atol {b['atol']:g}, "
                  f"{b['horizon_s']:g} s)", "",
                  "Layout: `auto` is sequential on a CPU below B = 128 and for the implicit solvers, vmap otherwise (`hyriso_jax.batch`).", "",
                  f"wall: the fastest of {n_rep} timed call(s) of the same samples.", "",
                  f"Python loop of single solves: {b['python_loop_per_sample_s']:.3f} s/sample; SciPy LSODA: {b['lsoda_per_sample_s']:.3f} s/sample "
                  f"(the median over samples of the fastest of {b.get('lsoda_repeat', 1)} solves each; tip agreement with the "
                  f"JAX solve: {', '.join(f'{x:.1e}' for x in b['lsoda_tip_difference_m'])} m).", "",
                  "| B | layout | wall [s] | samples/s | s/sample | × vs LSODA | × vs Python loop | mean/max steps | compile + 0.1 s run [s] |",
                  "|---|---|---|---|---|---|---|---|---|"]
            L += [f"| {r['B']} | {r.get('layout', 'vmap')} | {r['wall_s']:.2f} | {r['samples_per_s']:.2f} | {r['per_sample_s']:.4f} | {r['speedup_vs_lsoda']:.1f} | "
                  f"{r['speedup_vs_python_loop']:.1f} | {r['mean_steps']:.0f}/{r['max_steps']} | {r['compile_plus_first_s']:.1f} |" for r in b["rows"]]
            L.append("")
    if "spatial" in res:
        L += ["## Spatial against planar (the adaptive law, Λ = 6, K_s = 5, Γ = 2)", "",
              "| scenario | α | β | horizon [s] | steps | compile + first [s] | one solve [s] | B | vmapped [s/sample] | compile vmap [s] |",
              "|---|---|---|---|---|---|---|---|---|---|"]
        L += [f"| {r['scenario']} | {r['n_vars']} | {r['n_theta']} | {r['horizon_s']:g} | {r['steps']} | "
              f"{r['compile_plus_first_s']:.1f} | {r['one_solve_s']:.3f} | {r['B']} | {r['vmap_per_sample_s']:.4f} | "
              f"{r['compile_vmap_s']:.1f} |" for r in res["spatial"]]
        L.append("")
    if "tuning" in res:
        L += ["## Tuning: the objective's gradient against its value (configs/tuning/)", "",
              "Each row in a new process; peak RSS of that process. value: `batch_loss` on the loop's own solver; "
              "forward: forward-mode sensitivities (`jax.jacfwd` through `diffrax.ForwardMode`, same solver); reverse: "
              "`RecursiveCheckpointAdjoint` on diffrax's Tsit5 for the library's (`checkpoints` none = diffrax's default). "
              "wall: the fastest of the timed calls; × value: against the value's row; in turn: the fastest gradient "
              "against the fastest value when the gradient's process calls both alternately.", "",
              "| config | B | horizon [s] | gains | scalars | mode | wall [s] | × value | × value, in turn | compile+first [s] | "
              "mean/max steps | peak RSS [MB] | × value RSS | forward vs reverse |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in [r for r in res["tuning"] if r["mode"] != "cli"]:
            if "timed_out_after_s" in r:
                L.append(f"| {r['config']} | {r['B']} | {r['horizon_s']:g} | {r['shape']} | | {r['mode']} | "
                         f"stopped after {r['timed_out_after_s']:.0f} s | | | | | | | |")
                continue
            diff = r.get("max_rel_difference_to_reverse")
            L.append(f"| {r.get('config', 'circle_adaptive')} | {r['B']} | {r['horizon_s']:g} | {r.get('shape', 'config')} | "
                     f"{r.get('n_scalars', '')} | {r['mode']} | {r['wall_s']:.2f} | {r.get('ratio_to_value', r.get('ratio_to_forward', 1.0)):.2f} | "
                     f"{'' if 'interleaved_ratio' not in r else format(r['interleaved_ratio'], '.2f')} | {r['compile_plus_first_s']:.1f} | {r['mean_steps']:.0f}/{r['max_steps']} | {r['peak_rss_mb']:.0f} | "
                     f"{r.get('rss_ratio_to_value', 1.0):.2f} | {'' if diff is None else f'{diff:.1e}'} |")
        L.append("")
    cli_rows = [r for r in res.get("tuning", []) if r["mode"] == "cli"]
    if cli_rows:
        L += ["### `hyriso tune` end to end (new process, no compilation cache, held-out evaluation included)", "",
              "| config | steps | gradient | devices | wall [s] | of it tuning [s] | training loss | held-out loss |",
              "|---|---|---|---|---|---|---|---|"]
        for r in cli_rows:
            h = r.get("held_out") or {}
            L.append(f"| {r['config']} | {r['steps']} | {r['gradient']} | {r.get('devices') or '?'} | {r['wall_s']:.1f} | "
                     f"{r.get('tuning_wall_s') or float('nan'):.1f} | "
                     f"{r['initial_loss']:.4g} → {r['best_loss']:.4g} | {h.get('initial_loss') or float('nan'):.4g} → "
                     f"{h.get('tuned_loss') or float('nan'):.4g} |")
        L.append("")
    if "compile_cache" in res:
        c = res["compile_cache"]
        L += ["## Compilation and program caches (new process each row)", "", f"Adaptive circle, {c['horizon_s']:g} s; {c['note']}.", "",
              "| caches | what | imports + config [s] | first result after the call [s] | after process start [s] |",
              "|---|---|---|---|---|"]
        L += [f"| {r['cache']} | {r.get('what', r.get('mode', ''))} | {r['import_and_load_s']:.1f} | "
              f"{r.get('first_result_from_call_s', float('nan')):.1f} | {r.get('first_result_from_start_s', float('nan')):.1f} |"
              for r in c["rows"]]
        L.append("")
    if "startup" in res:
        st = res["startup"]
        L += ["## Time to first result (new process each row; wall time from process start)", "",
              f"{'Quick mode (shortened horizons). ' if st.get('quick') else ''}Trees side by side, alternating in each round: "
              + ", ".join(f"`{t}`" for t in st["trees"]) + ". SciPy: LSODA on the library's jitted closed-loop vector field "
              "and its jacfwd Jacobian (jit compiles included in its wall time).", "",
              "| round | tree | reproduce cold [s] (compiles) | reproduce warm [s] | run warm [s] | first simulate adaptive / robust [s] "
              "| sweep chunk cold [s] | SciPy eight runs [s] | solve trace / lower / XLA [s] | sweep chunk trace / lower / XLA [s] |",
              "|---|---|---|---|---|---|---|---|---|---|"]
        na = {"wall_s": float("nan"), "n_backend_compiles": "-", "trace_s": float("nan"), "lower_s": float("nan"),
              "xla_compile_s": float("nan")}
        for i, rnd in enumerate(st["rounds"]):
            for tree, r in rnd.items():
                g = lambda k: r.get(k, na)  # noqa: E731
                s_, b_ = r.get("split", {}).get("solve_adaptive", na), r.get("split", {}).get("batch", na)
                L.append(f"| {i} | `{tree}` | {g('reproduce_cold')['wall_s']:.1f} ({g('reproduce_cold').get('n_backend_compiles', '-')}) | "
                         f"{g('reproduce_warm')['wall_s']:.1f} | {g('run_warm')['wall_s']:.1f} | {g('simulate_adaptive')['wall_s']:.1f} / "
                         f"{g('simulate_robust')['wall_s']:.1f} | {g('sweep_first_chunk_cold')['wall_s']:.1f} | {g('scipy')['wall_s']:.1f} | "
                         f"{s_['trace_s']:.1f} / {s_['lower_s']:.1f} / {s_['xla_compile_s']:.1f} | "
                         f"{b_['trace_s']:.1f} / {b_['lower_s']:.1f} / {b_['xla_compile_s']:.1f} |")
        L.append("")
    path.write_text("\n".join(L))


ALL_SECTIONS = ("model", "solvers", "batch", "tuning", "compile_cache", "startup", "spatial")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="benchmarks", help="folder for benchmark.json and benchmark.md")
    p.add_argument("--sections", default=",".join(ALL_SECTIONS))
    p.add_argument("--fresh", action="store_true", help="drop the sections of an earlier benchmark.json that are not run now")
    p.add_argument("--quick", action="store_true", help="tiny sizes and horizons (CI smoke)")
    p.add_argument("--batch-sizes", default="1,16,64,256,1024")
    p.add_argument("--robust-batch-sizes", default="1,16,64,256,1024", help="B for the robust controller")
    p.add_argument("--explicit-batch-sizes", default="1,64",
                   help="B for the 'robust:solver' entries, e.g. 'robust:tsit5' (the robust loop on Tsit5, ~30 k steps for the "
                        "24 s circle); 'adaptive:solver' entries (e.g. 'adaptive:adams') take --batch-sizes")
    p.add_argument("--horizon", type=float, default=24.0)
    p.add_argument("--controllers", default="adaptive,adaptive@vmap,adaptive@sequential,robust,robust@vmap,adaptive:adams,robust:tsit5",
                   help="controller kinds of the batch section; 'kind:solver' overrides the config's solver, "
                        "'kind@layout' the batch layout (vmap or sequential; default auto, see hyriso_jax.batch)")
    p.add_argument("--loop-samples", type=int, default=4)
    p.add_argument("--scipy-samples", type=int, default=2)
    p.add_argument("--scipy-repeat", type=int, default=3, help="LSODA solves per sample; the fastest counts")
    p.add_argument("--batch-repeat", type=int, default=2, help="timed calls per batch size; the fastest counts")
    p.add_argument("--tuning-batches", default="16,64", help="B of the tuning section")
    p.add_argument("--tuning-configs", default=",".join(TUNING_CONFIGS), help="tuning section: configs/tuning/ names "
                   "(empty: only the `hyriso tune` rows of --tune-cli)")
    p.add_argument("--tuning-repeat", type=int, default=3, help="tuning section: timed calls per row (the fastest "
                   "counts), and value/gradient pairs in turn in a gradient's process")
    p.add_argument("--tuning-timeout", type=float, default=1800.0, help="tuning section: seconds per child before it is stopped")
    p.add_argument("--tune-cli", default="circle_adaptive", help="tuning section: `hyriso tune` end to end for these "
                   "configs/tuning/ names ('' for none)")
    p.add_argument("--tuning-shapes", default="config", help="tuning section: 'config' (the configs' gain shapes) and/or "
                   "'diagonal' (per-entry gains: more tuned scalars, for the forward/reverse crossover)")
    p.add_argument("--trees", default="", help="startup section: comma-separated source folders to measure side by side "
                   "(each first on PYTHONPATH; default: this checkout)")
    p.add_argument("--startup-rounds", type=int, default=2, help="startup section: rounds over the trees")
    p.add_argument("--startup-rows", default=",".join(STARTUP_ROWS), help="startup section: the groups of rows to measure")
    args = p.parse_args(argv)
    sections = args.sections.split(",")
    unknown = sorted(set(sections) - set(ALL_SECTIONS))
    if unknown:
        p.error(f"--sections: unknown {unknown}; allowed: {list(ALL_SECTIONS)}")
    horizon = 1.0 if args.quick else args.horizon
    parse = lambda text: [int(x) for x in text.split(",")]  # noqa: E731
    sizes = {"adaptive": parse(args.batch_sizes), "robust": parse(args.robust_batch_sizes)}
    base = lambda c: c.partition("@")[0]  # noqa: E731
    sizes = {c: [2] if args.quick else sizes.get(base(c), parse(args.batch_sizes if c.startswith("adaptive:") else args.explicit_batch_sizes))
             for c in args.controllers.split(",")}
    meta = {"date": time.strftime("%Y-%m-%d %H:%M"), "machine": f"{platform.machine()}, {os.cpu_count()} cores",
            "processor": platform.processor() or platform.machine(), "python": platform.python_version(),
            "devices": [str(d) for d in jax.devices()], "jax": jax.__version__, "versions": _versions(),
            "command": " ".join(["python", "experiments/benchmark.py", *(sys.argv[1:] if argv is None else argv)]),
            "quick": args.quick, "xla_flags": os.environ.get("XLA_FLAGS", ""),
            "compiler_options": hj.xla_flags.compiler_options()}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    stamp = time.strftime("%Y-%m-%dT%H%M")
    res = {"meta": meta, "section_meta": {}}
    old = out / "benchmark.json"
    if old.exists() and not args.fresh:  # sections not run now are kept, each with the date of its run
        prev = json.loads(old.read_text())
        if prev.get("meta", {}).get("quick") == args.quick:
            for name in ALL_SECTIONS:
                if name in prev and name not in sections:
                    res[name] = prev[name]
                    res["section_meta"][name] = prev.get("section_meta", {}).get(name, prev["meta"])

    def save():
        for name in sections:
            if name in res:
                res["section_meta"].setdefault(name, meta)
        (out / "benchmark.json").write_text(json.dumps(res, indent=2))
        write_markdown(out / "benchmark.md", res)
        # this run's own record, never overwritten: the history of the measurements
        own = {"meta": meta, **{name: res[name] for name in sections if name in res}}
        (out / "records").mkdir(exist_ok=True)
        (out / "records" / f"{stamp}_{'+'.join(sections)}.json").write_text(json.dumps(own, indent=2))

    if "model" in sections:
        print("model:", flush=True)
        res["model"] = bench_model(args.quick)
        save()
    if "solvers" in sections:
        print("solvers:", flush=True)
        res["solvers"] = bench_solvers(args.quick, min(horizon, 24.0))
        save()
    if "batch" in sections:
        print("batch:", flush=True)
        def save_batch(partial):
            res["batch"] = partial
            save()

        bench_batch(args.quick, sizes, horizon, args.controllers.split(","), 1 if args.quick else args.loop_samples,
                    1 if args.quick else args.scipy_samples, save_batch, 1 if args.quick else args.scipy_repeat,
                    1 if args.quick else args.batch_repeat)
    if "tuning" in sections:
        print("tuning:", flush=True)
        def save_tuning(rows):
            res["tuning"] = rows
            save()

        res["tuning"] = bench_tuning([2] if args.quick else parse(args.tuning_batches), 1.0 if args.quick else None,
                                     [n for n in args.tuning_configs.split(",") if n], shapes=args.tuning_shapes.split(","),
                                     timeout=args.tuning_timeout, on_row=save_tuning,
                                     repeat=1 if args.quick else args.tuning_repeat)
        save()
        if args.tune_cli and not args.quick:
            res["tuning"] += [bench_tune_cli(n) for n in args.tune_cli.split(",")]
            save()
    if "compile_cache" in sections:
        print("compile cache:", flush=True)
        res["compile_cache"] = bench_compile_cache(horizon)
        save()
    if "spatial" in sections:
        print("spatial:", flush=True)
        res["spatial"] = bench_spatial(args.quick, 1.0 if args.quick else 4.0, 2 if args.quick else 16)
        save()
    if "startup" in sections:
        print("startup:", flush=True)
        res["startup"] = bench_startup(args.trees.split(",") if args.trees else [str(ROOT)], 1 if args.quick else args.startup_rounds,
                                       args.quick, args.startup_rows.split(","))
        save()
    print(f"wrote {out / 'benchmark.json'} and {out / 'benchmark.md'}")


if __name__ == "__main__":
    main()
