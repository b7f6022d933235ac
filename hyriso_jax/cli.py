"""The ``hyriso`` command line: ``describe``, ``run``, ``reproduce``, ``gallery``, ``sweep``,
``run-sample``, ``tune``.

Every sub-command validates its inputs before any compute starts (a bad config writes no
output) and calls the same library functions that the experiments and tests call.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path


def _cache_dir() -> Path | None:
    """``HYRISO_CACHE_DIR`` (default ``~/.cache/hyriso_jax``); None if it says ``off``."""
    where = os.environ.get("HYRISO_CACHE_DIR", str(Path.home() / ".cache" / "hyriso_jax"))
    return None if where.strip().lower() in ("off", "0", "none", "") else Path(where).expanduser()


def _setup_jax(cache: bool = True, cpu_devices: bool = False) -> None:
    """Everything the CLI sets for its own process, in one place; ``main`` calls it before it
    imports anything heavy (the package's ``__init__`` imports neither jax nor equinox):

    - ``EQX_ON_ERROR=nan`` in the environment, with the cache on, unless you set a mode and
      unless equinox is imported already (it reads the variable when it is imported).  diffrax
      validates the traced save grid with equinox run-time checks, which are host callbacks in
      equinox's default mode, and a program with host callbacks is neither written to the
      persistent compilation cache nor exportable to the program cache.  The checks cannot fail
      here (the grid is built increasing), so equinox's documented ``nan`` mode loses nothing.
      Called in-process after equinox was imported (as the tests do), the mode stays and such
      programs run traced, with the program cache's warning.
    - with ``cpu_devices`` (the sweeps and the tuner): one JAX CPU device per core
      (:func:`_cpu_devices_per_core`);
    - float64 (``jax_enable_x64``);
    - XLA:CPU loop kernels (:func:`hyriso_jax.xla_flags.enable_cpu_loop_kernels`);
    - JAX's persistent compilation cache in ``_cache_dir()``, for every program however quick
      to compile (a warm start reads the small ones too: the whole-body clearance, the robot
      shapes of the figures); the commands keep their traced programs in its ``programs/``
      folder (:func:`_program_cache`).
    """
    where = _cache_dir() if cache else None
    if where is not None and "EQX_ON_ERROR" not in os.environ and "equinox" not in sys.modules:
        os.environ["EQX_ON_ERROR"] = "nan"
    import jax

    from .xla_flags import enable_cpu_loop_kernels

    if cpu_devices:
        _cpu_devices_per_core()
    jax.config.update("jax_enable_x64", True)
    enable_cpu_loop_kernels()
    if where is not None:
        jax.config.update("jax_compilation_cache_dir", str(where))
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
        jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


def _program_cache():
    """The :class:`~hyriso_jax.programs.ProgramCache` of ``run``, ``reproduce``, ``sweep`` and
    ``run-sample`` (``HYRISO_CACHE_DIR/programs``; None with the cache off): a new process running
    a structure seen before skips tracing."""
    from .programs import ProgramCache

    where = _cache_dir()
    return None if where is None else ProgramCache(where / "programs")


def _worker_setup(cache_dir: str | None) -> None:
    """The CLI's settings in a Dask worker of ``hyriso sweep --workers/--scheduler``: those of
    :func:`_setup_jax` with one device per worker process (the workers are the parallelism) and
    the client's cache folder (``None``: off), which must be one all workers share."""
    os.environ["HYRISO_CACHE_DIR"] = "off" if cache_dir is None else cache_dir
    _setup_jax(cpu_devices=False)


def _cpu_devices_per_core() -> None:
    """Make each CPU core a JAX device (``jax_num_cpu_devices``), so that ``batch_metrics``
    shards a sweep's chunks, and ``loss_and_grad`` a tuning step's batch, over all cores: one CPU
    device runs a solve on one core, so with a single device the other cores would sit idle.
    Per-sample results agree across device counts: the adaptive loop's to rounding, the robust
    loop's (ESDIRK5) to about its tolerance (``tests/test_batch.py``, ``tests/test_sweep.py``).
    Skipped when the user chose (``XLA_FLAGS`` with ``--xla_force_host_platform_device_count``, or
    ``HYRISO_CPU_DEVICES=n``, n ≥ 1) and when JAX is already running (the CLI called in-process).
    Only the CPU platform is affected: on a GPU machine the sweep and the tuner still run on the
    GPUs."""
    import jax

    if "xla_force_host_platform_device_count" in os.environ.get("XLA_FLAGS", ""):
        return
    want = os.environ.get("HYRISO_CPU_DEVICES", "").strip()
    if want:
        if not (want.isdigit() and int(want) >= 1):
            raise SystemExit(f"hyriso: error: HYRISO_CPU_DEVICES: expected a whole number of devices >= 1, got {want!r}")
        n = int(want)
    else:
        n = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    try:
        jax.config.update("jax_num_cpu_devices", n)
    except RuntimeError:  # backends already initialised: keep the devices JAX has
        pass


def _cmd_describe(args) -> int:
    from .config import load_robot

    print(load_robot(args.robot).describe())
    return 0


def _cmd_run(args) -> int:
    from .config import load_run
    from .runner import execute, save_run, with_horizon

    rc = load_run(args.config)  # validated before anything is computed or written
    if args.horizon is not None:
        if not (args.horizon > 0 and args.horizon < float("inf")):
            raise SystemExit(f"hyriso run: error: --horizon: expected a finite number > 0, got {args.horizon}")
        rc = with_horizon(rc, args.horizon)
    out = Path(args.out) if args.out else Path("runs") / rc.name
    res = execute(rc, programs=_program_cache())
    paths = save_run(out, res, rc.scenario)
    m = res.metrics
    print(f"{rc.name}: status {m['status_name']}, rms error {m['rms_error']:.4g} m, "
          f"after the transient {m['rms_error_after_transient']:.4g} m, steps {m['n_steps']}, {res.wall_s:.1f} s")
    print(f"wrote {paths['summary'].parent}/")
    return 0 if m["status"] == 0 else 1


def _cmd_reproduce(args) -> int:
    from .paper import reproduce

    res = reproduce(Path(args.out), quick=args.quick, config_dir=args.configs, progress=not args.no_progress,
                    programs=_program_cache())
    for c in res["claims"]:
        print(f"claim ({c.key}): {c.verdict} — {c.evidence}")
    print(f"wrote {args.out}/results.md ({res['wall_s']:.1f} s)")
    return 0


# hyriso_jax.gallery.PARTS (a test keeps them equal; the parser imports nothing heavy)
GALLERY_PARTS = ("fig1", "vertical", "limits", "spatial")


def _cmd_gallery(args) -> int:
    from .gallery import PARTS, gallery
    from .sweep import SweepError

    if args.samples < 0:
        raise SystemExit(f"hyriso gallery: error: --samples: expected a whole number >= 0, got {args.samples}")
    try:
        res = gallery(Path(args.out), parts=args.parts or PARTS, samples=args.samples,
                      quick=args.quick, progress=not args.no_progress, programs=_program_cache())
    except SweepError as exc:
        print(f"hyriso: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"\ninterrupted: finished runs and sweep chunks are kept in {args.out}; run the same command "
              "again to resume", file=sys.stderr)
        return 130
    for part, e in res["parts"].items():
        for on, claims in (("one run each", e["claims"]), (f"±20 %, {args.samples} plants", e.get("sweep_claims", {}))):
            for k, c in claims.items():
                print(f"{part}: {k} ({on}): {c['verdict']}")
    print(f"wrote {args.out}/gallery.md ({res['wall_s']:.1f} s)")
    return 0


def _cmd_sweep(args) -> int:
    from .config import load_sweep
    from .sweep import SweepError, run_sweep

    cfg = load_sweep(args.config, samples=args.samples, chunk=args.chunk, seed=args.seed, layout=args.layout)
    cluster = dict(cfg.cluster or {})
    if args.workers is not None and args.workers < 1:
        raise SystemExit(f"hyriso sweep: error: --workers: expected a whole number >= 1, got {args.workers}")
    if args.scheduler is not None and not args.scheduler.strip():
        raise SystemExit("hyriso sweep: error: --scheduler: expected an address such as tcp://host:8786, got ''")
    if args.scheduler is not None or args.workers is not None:  # the command line wins over [cluster]
        cluster = {"scheduler": args.scheduler} if args.scheduler is not None else {"workers": args.workers}
    try:
        if cluster:
            summary = _sweep_on_cluster(cfg, Path(args.out), cluster, args)
        else:
            summary = run_sweep(cfg, Path(args.out), progress=not args.no_progress, programs=_program_cache(),
                                upgrade=args.upgrade)
    except SweepError as exc:
        print(f"hyriso: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"\ninterrupted: finished chunks are kept in {args.out}; run the same command again to resume", file=sys.stderr)
        return 130
    for c, e in summary["controllers"].items():
        s = e["metrics"].get("rms_error", {"p50": float("nan"), "p95": float("nan")})
        print(f"{c}: failure rate {e['failure_rate']:.3g}, RMS error p50 {s['p50']:.4g} m, p95 {s['p95']:.4g} m")
    print(f"wrote {args.out}/summary.json and report.md ({summary['n_samples']} samples, {summary['wall_s']:.1f} s)")
    return 0


def _sweep_on_cluster(cfg, out: Path, cluster: dict, args) -> dict:
    """``hyriso sweep`` on a Dask cluster: the workers get the CLI's settings (:func:`_worker_setup`)
    and this process's cache folder."""
    import functools

    from .cluster import cluster_client, require_distributed, run_sweep_on_cluster
    from .sweep import prepare_sweep

    require_distributed()  # without Dask: its error, and nothing written
    prepare_sweep(cfg, out, args.upgrade)  # a folder of another sweep is refused before any cluster starts
    where = _cache_dir()
    where = None if where is None else where.resolve()  # the same path on every worker
    programs = None if where is None else where / "programs"
    setup = functools.partial(_worker_setup, None if where is None else str(where))
    with cluster_client(cluster.get("scheduler"), cluster.get("workers")) as client:
        return run_sweep_on_cluster(cfg, out, client, progress=not args.no_progress, programs=programs,
                                    upgrade=args.upgrade, worker_setup=setup)


def _cmd_run_sample(args) -> int:
    """Re-run sample INDEX of a sweep alone (e.g. a failed one), with every controller."""
    import equinox as eqx

    from .config import load_sweep
    from .runner import RunConfig, execute, save_run
    from .uncertainty import sample_key

    cfg = load_sweep(args.config, seed=args.seed)
    programs = _program_cache()
    sc = cfg.model.sample_scenario(sample_key(cfg.seed, args.index), cfg.run.scenario)
    for name, ctrl in cfg.controllers.items():
        rc = RunConfig(f"{cfg.name}_sample{args.index}_{name}", eqx.tree_at(lambda s: s.controller, sc, ctrl), cfg.run.solver, cfg.source)
        res = execute(rc, programs=programs)
        out = Path(args.out) / name
        save_run(out, res, rc.scenario)
        print(f"{name}: status {res.metrics['status_name']}, rms error {res.metrics['rms_error']:.4g} m -> {out}/")
    return 0


def _cmd_tune(args) -> int:
    from .config import gains_toml, load_tune
    from .tune import TuneError, run_tuning

    cfg = load_tune(args.config)  # validated before anything is computed or written
    if args.steps is not None and args.steps < 1:
        raise SystemExit("hyriso tune: error: --steps must be >= 1")
    try:
        summary = run_tuning(cfg, Path(args.out), steps=args.steps, progress=not args.no_progress, evaluate=not args.no_eval,
                             write_gains=gains_toml)
    except TuneError as exc:
        print(f"hyriso: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"\ninterrupted: the last checkpoint is kept in {args.out}; run the same command again to resume", file=sys.stderr)
        return 130
    print(f"{cfg.name}: training loss {summary['initial_loss']:.5g} -> {summary['best_loss']:.5g} "
          f"(best step {summary['best_step']} of {summary['steps']})")
    for k, v in summary["best_gains"].items():
        print(f"  {k}: {summary['initial_gains'][k]} -> {v}")
    ev = summary.get("evaluation")
    if ev:
        print(f"held-out ({ev['eval_samples']} samples, seed {ev['eval_seed']}): loss {ev['initial_loss']:.5g} -> {ev['tuned_loss']:.5g}")
    print(f"wrote {args.out}/best_gains.toml, history.csv, report.md")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from . import __version__  # the package's __init__ is light (no jax)

    p = argparse.ArgumentParser(prog="hyriso", description="Hybrid rigid-soft robot simulation and control")
    p.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    d = sub.add_parser("describe", help="print a robot's model summary (links, variables, Θ₂)")
    d.add_argument("robot", nargs="?", default="paper_2R2S", help="a built-in name or a robot TOML file")
    d.set_defaults(func=_cmd_describe)
    r = sub.add_parser("run", help="simulate one run config; write summary.json, trajectory.npz, figures")
    r.add_argument("config", help="a run TOML file (e.g. configs/paper/circle_adaptive.toml)")
    r.add_argument("--out", help="output folder (default runs/NAME)")
    r.add_argument("--horizon", type=float, help="override the horizon [s]")
    r.set_defaults(func=_cmd_run)
    rp = sub.add_parser("reproduce", help="run the paper's eight runs; write figures, results.json, results.md")
    rp.add_argument("--out", default="results", help="output folder (default results/)")
    rp.add_argument("--quick", action="store_true", help="shortened horizons (a smoke run for CI)")
    rp.add_argument("--configs", type=Path, default=None,
                    help="folder of the paper's run configs (default: configs/paper if the working folder has it, "
                         "else the package's own)")
    rp.add_argument("--no-progress", action="store_true", help="no progress bar")
    rp.set_defaults(func=_cmd_reproduce)
    ga = sub.add_parser("gallery", help="beyond the paper: the Fig. 1 designs, the vertical plane, joint limits, a "
                                       "spatial robot; "
                                       "figures, verdicts, ±20 %% sweeps; write gallery.md")
    ga.add_argument("--out", default="gallery",
                    help="output folder (default gallery/; re-run the same command to resume: finished runs are read "
                         "back, sweeps resume from their chunks)")
    ga.add_argument("--parts", nargs="+", choices=GALLERY_PARTS, help="which scenarios (default: all four)")
    ga.add_argument("--samples", type=int, default=64, help="plants per ±20 %% sweep (default 64; 0: no sweeps)")
    ga.add_argument("--quick", action="store_true", help="horizons of at most 8 s, no disturbed runs (a smoke run)")
    ga.add_argument("--no-progress", action="store_true", help="no progress bar")
    ga.set_defaults(func=_cmd_gallery)
    sw = sub.add_parser("sweep", help="Monte-Carlo sweep over sampled plants (chunked, resumable)")
    sw.add_argument("config", help="a sweep TOML file (e.g. configs/sweeps/circle_pm20.toml)")
    sw.add_argument("--out", required=True, help="output folder (re-run the same command to resume)")
    sw.add_argument("--samples", type=int, help="number of samples N (overrides the config)")
    sw.add_argument("--chunk", type=int, help="chunk size B (overrides the config)")
    sw.add_argument("--seed", type=int, help="seed (overrides the config)")
    sw.add_argument("--layout", choices=("auto", "vmap", "sequential", "lanes"),
                    help="samples side by side in vmapped solves, or one after the other on each device (default: "
                         "the config's, else auto: on a CPU sequential below chunk 128 and when a controller runs on "
                         "an implicit solver, vmap otherwise; 'lanes' is the old name of 'sequential')")
    where = sw.add_mutually_exclusive_group()
    where.add_argument("--scheduler", metavar="ADDRESS",
                    help="run the chunks as tasks on the Dask cluster at ADDRESS (e.g. tcp://host:8786; needs "
                         "pip install 'hyriso_jax[cluster]'); OUT must be on a filesystem all workers share")
    where.add_argument("--workers", type=int, metavar="N",
                    help="run the chunks on a new local Dask cluster of N worker processes (one device each)")
    sw.add_argument("--upgrade", action="store_true",
                    help="resume a folder begun by an earlier version whose manifest records this same sweep")
    sw.add_argument("--no-progress", action="store_true", help="no progress bar")
    sw.set_defaults(func=_cmd_sweep)
    rs = sub.add_parser("run-sample", help="re-run one sample of a sweep alone (all its controllers)")
    rs.add_argument("config", help="the sweep TOML file")
    rs.add_argument("index", type=int, help="the sample index")
    rs.add_argument("--seed", type=int, help="seed (overrides the config)")
    rs.add_argument("--out", default="runs/sample", help="output folder")
    rs.set_defaults(func=_cmd_run_sample)
    tu = sub.add_parser("tune", help="tune controller gains by gradient descent through the solve (resumable)")
    tu.add_argument("config", help="a tuning TOML file (e.g. configs/tuning/circle_adaptive.toml)")
    tu.add_argument("--out", required=True, help="output folder (re-run the same command to resume)")
    tu.add_argument("--steps", type=int, help="number of optimiser steps (overrides the config)")
    tu.add_argument("--no-eval", action="store_true", help="skip the held-out evaluation")
    tu.add_argument("--no-progress", action="store_true", help="no progress bar")
    tu.set_defaults(func=_cmd_tune)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    _setup_jax(cpu_devices=args.func in (_cmd_sweep, _cmd_gallery, _cmd_tune))  # first: before jax and equinox are imported

    from .cluster import ClusterError
    from .config import ConfigError
    from .robot import RobotError

    try:
        return args.func(args)
    except (ConfigError, RobotError, ClusterError) as exc:
        print(f"hyriso: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
