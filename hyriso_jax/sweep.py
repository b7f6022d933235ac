"""Monte-Carlo sweeps: chunked, resumable, aggregated (``hyriso sweep``).

Samples ``0 … N−1`` run in chunks of B (each one jit-compiled ``batch_metrics`` call); every
finished chunk is written atomically to ``DIR/chunks/`` next to ``DIR/manifest.json``.  Running
the same command again skips the finished chunks, so an interrupted sweep (Ctrl-C, ``kill -9``)
loses at most the chunk in flight and ends with results identical to an uninterrupted run.  A
different config (or N, B, seed) for an existing DIR is refused.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import jax
import numpy as np

from .batch import _compile_batch_metrics, batch_metrics, resolve_layout
from .controllers import AbstractController
from .metrics import status_name
from .plotting import save_ecdf
from .programs import ProgramCache
from .runner import (
    RunConfig,
    atomic_write_bytes,
    atomic_write_text,
    hash_tree,
    remove_stale_temporaries,
    solver_name,
    to_jsonable,
)
from .simulation import resolve_solver
from .uncertainty import UncertaintyModel

STAT_METRICS = ("rms_error", "rms_error_after_transient", "max_error_after_transient", "final_error", "effort",
                "min_obstacle_distance", "time_inside_r", "min_body_distance", "min_body_clearance", "min_singular_value_J",
                "n_steps", "theta_error_norm")
# 2: metrics gained t_near_singular; 3: controllers, references, subtasks and solvers as classes
# (the fingerprint hashes their structure, so a version-2 folder's fingerprint cannot be recomputed)
MANIFEST_VERSION = 3
# metric names before version 3, as chunk files of older folders hold them
# More samples (or a wider chunk) than this is a typo, not a sweep.
MAX_SAMPLES = 1_000_000_000
# A chunk's saved trajectories (chunk × n_save points, see trajectory_bytes_per_point) above this
# do not fit in the memory of any machine this runs on: refused before anything is compiled.
MAX_CHUNK_BYTES = 8 * 2**30
_OLD_METRIC_NAMES = {"rms_error_after_4s": "rms_error_after_transient", "max_error_after_4s": "max_error_after_transient",
                     "final_theta_hat": "final_controller_state"}


@dataclasses.dataclass
class SweepConfig:
    """A sweep: the nominal ``run``, the ``controllers`` to compare on every sampled plant, the
    uncertainty ``model``, N = ``samples`` in chunks of B = ``chunk`` from ``seed``, the batch
    ``layout`` ("auto", "vmap" or "sequential"), a ``name``, a ``source`` label, ``raw``, a
    JSON-able record of how it was configured (kept in the manifest, not hashed), and ``cluster``,
    where the config asks it to run (``{"scheduler": ADDRESS}`` or ``{"workers": N}``; None: in
    this process; neither hashed nor recorded)."""

    name: str
    run: RunConfig
    controllers: Mapping[str, AbstractController]
    model: UncertaintyModel
    samples: int
    chunk: int
    seed: int
    source: str = "<python>"
    raw: dict = dataclasses.field(default_factory=dict)
    layout: str = "auto"
    cluster: Mapping[str, Any] | None = None

    def __post_init__(self):
        for name in ("samples", "chunk"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name}: expected an integer >= 1, got {v!r}")
            if v > MAX_SAMPLES:
                raise ValueError(f"{name}: at most {MAX_SAMPLES:_} samples, got {v:_}")
        if not self.controllers:
            raise ValueError("controllers: need at least one controller")
        width = min(self.chunk, self.samples)
        n_save = self.run.solver.n_save
        per_point = trajectory_bytes_per_point(self.run.scenario, self.controllers)
        need = width * n_save * per_point
        if need > MAX_CHUNK_BYTES:
            raise ValueError(
                f"chunk × solver.n_save: a chunk of {width} samples × {n_save} save points × ~{per_point} bytes per point "
                f"(every Trajectory array of the widest controller) needs ~{need / 2**30:.1f} GiB, more than the "
                f"{MAX_CHUNK_BYTES / 2**30:.0f} GiB allowed; lower chunk (at most "
                f"{max(MAX_CHUNK_BYTES // (n_save * per_point), 0)} here) or solver.n_save")


def trajectory_bytes_per_point(scenario, controllers: Mapping[str, AbstractController]) -> int:
    """A rough size in bytes of one save point of a sample's trajectory under the widest of
    ``controllers``: every :class:`~hyriso_jax.simulation.Trajectory` array (t, q, q̇, p, s, x,
    X_d, e, σ_min, μ², the controller state, obstacle distances, valid) plus the solver's saved
    state (q, q̇, controller state), in float64.  Nothing is computed (the state's shape comes
    from ``jax.eval_shape``)."""
    plant = scenario.plant
    n = plant.n_vars
    widest = 0
    for ctrl in controllers.values():
        try:
            shapes = jax.eval_shape(ctrl.initial_state, plant)
            size = sum(int(np.prod(x.shape)) for x in jax.tree.leaves(shapes))
        except Exception:  # a user controller whose state cannot be shaped without data: assume Θ̂
            size = plant.structure.n_theta
        widest = max(widest, size)
    obs = scenario.obstacles
    n_dist = 0 if obs is None else len(obs.links) * int(obs.centers.shape[0])
    floats = (1 + 4 * n + 3 * 2 + 2 + widest + n_dist) + (2 * n + widest)
    return 8 * floats + 1


class SweepError(RuntimeError):
    """A sweep cannot proceed (e.g. DIR holds a different sweep)."""


def fingerprint(cfg: SweepConfig) -> str:
    """A hash of everything that decides the results: the nominal scenario, the controllers and
    the uncertainty model as built (every numeric leaf and the static structure, so an edited
    robot file or a change made in Python counts too), the solver settings (with the solver that
    ``"auto"`` stands for under each controller), N, B and the seed."""
    h = hashlib.sha256()
    hash_tree(h, (cfg.run.scenario, cfg.controllers, cfg.model))
    h.update(repr((cfg.run.solver, cfg.samples, cfg.chunk, cfg.seed, MANIFEST_VERSION)).encode())
    h.update(repr(sorted(resolved_solvers(cfg).items())).encode())
    if resolved_layout(cfg) == "sequential":  # (the bytes of the layout's earlier name: "lanes")
        h.update(b"layout=lanes")
    return h.hexdigest()


def resolved_layout(cfg: SweepConfig) -> str:
    """The layout the sweep's chunks run in (``"auto"`` resolved; see :mod:`hyriso_jax.batch`)."""
    return resolve_layout(cfg.layout, cfg.controllers, cfg.run.solver, cfg.chunk)


def resolved_solvers(cfg: SweepConfig) -> dict[str, str]:
    """The solver each controller of the sweep runs on (the controller's default where the solver
    config leaves it open), by name."""
    return {name: solver_name(resolve_solver(cfg.run.solver, ctrl)) for name, ctrl in cfg.controllers.items()}


def _chunk_path(out: Path, start: int, stop: int) -> Path:
    return out / "chunks" / f"chunk_{start:08d}_{stop:08d}.npz"


def chunk_plan(n: int, b: int) -> list[tuple[int, int]]:
    """The chunks of a sweep of ``n`` samples in chunks of ``b``: ``(start, stop)`` index ranges,
    the last one shorter if ``b`` does not divide ``n``."""
    return [(s, min(s + b, n)) for s in range(0, n, b)]


def _flatten(out: dict) -> dict[str, np.ndarray]:
    flat = {}
    for k, v in out.items():
        if isinstance(v, dict):
            for m, arr in v.items():
                flat[f"{k}/{m}"] = np.asarray(arr)
        else:
            flat[k] = np.asarray(v)
    return flat


def _record(manifest: dict) -> dict:
    """What a manifest records of how its sweep was configured, with the names of before
    version 3 (layout "lanes") under today's."""
    rec = {k: manifest.get(k) for k in ("name", "config", "samples", "chunk", "seed", "controllers", "solvers", "layout",
                                        "parameter_names")}
    rename = lambda v: "sequential" if v == "lanes" else v  # noqa: E731
    rec["layout"] = rename(rec["layout"] or "vmap")  # folders from before layouts ran in vmap
    if isinstance(rec["config"], dict) and "layout" in rec["config"]:
        rec["config"] = dict(rec["config"], layout=rename(rec["config"]["layout"]))
    return json.loads(json.dumps(rec))


def _manifest(cfg: SweepConfig) -> dict:
    return {
        "version": MANIFEST_VERSION, "name": cfg.name, "fingerprint": fingerprint(cfg), "config": to_jsonable(cfg.raw),
        "samples": cfg.samples, "chunk": cfg.chunk, "seed": cfg.seed, "controllers": list(cfg.controllers),
        "solvers": resolved_solvers(cfg), "layout": resolved_layout(cfg), "parameter_names": list(cfg.run.scenario.plant.parameter_names()),
    }


def check_sweep_folder(cfg: SweepConfig, out: str | Path, upgrade: bool = False) -> str:
    """Whether ``out`` can hold the sweep ``cfg``, writing nothing: ``"new"`` (no manifest yet),
    ``"same"`` (its manifest records this sweep) or ``"upgrade"`` (begun by an earlier version
    with the same record, and ``upgrade`` asked for); else a :class:`SweepError` saying why."""
    out = Path(out)
    man_path = out / "manifest.json"
    if not man_path.exists():
        return "new"
    manifest, old = _manifest(cfg), json.loads(man_path.read_text())
    if old.get("fingerprint") == manifest["fingerprint"]:
        return "same"
    legacy = old.get("version", 1) < MANIFEST_VERSION
    old_rec, new_rec = _record(old), _record(manifest)
    # a field an older manifest did not record yet (e.g. the solvers) is not compared
    if legacy and all(old_rec[k] == new_rec[k] for k in old_rec if k in old or k == "layout"):
        if upgrade:
            return "upgrade"
        raise SweepError(
            f"{out}: was begun by an earlier version of hyriso_jax (manifest version {old.get('version')}), whose "
            "fingerprint this version cannot recompute. Its record (config, samples, chunk, seed, controllers, solvers, "
            "layout) matches this sweep: if neither the code nor a robot file it names changed since, resume it with "
            "`hyriso sweep ... --upgrade` (run_sweep(..., upgrade=True)), which re-stamps the manifest; otherwise use "
            "another --out folder")
    raise SweepError(
        f"{out}: holds a different sweep ({old.get('name')!r}: its config, samples, chunk or seed differ, "
        "or the solver or layout that \"auto\" stands for); use another --out folder or delete this one")


def _prepare(out: Path, cfg: SweepConfig, upgrade: bool = False) -> dict:
    state = check_sweep_folder(cfg, out, upgrade)
    out.mkdir(parents=True, exist_ok=True)
    (out / "chunks").mkdir(exist_ok=True)
    manifest = _manifest(cfg)
    man_path = out / "manifest.json"
    if state == "new":
        atomic_write_text(man_path, json.dumps(manifest, indent=2))
    elif state == "upgrade":
        old = json.loads(man_path.read_text())
        atomic_write_text(man_path, json.dumps(dict(manifest, upgraded_from=old), indent=2))
    return manifest


def compute_chunk(cfg: SweepConfig, out: str | Path, start: int, stop: int,
                  programs: ProgramCache | str | Path | None = None) -> int:
    """Compute samples ``start`` to ``stop`` of the sweep and write their chunk file into ``out``
    atomically (a killed process leaves no partial chunk; a chunk computed twice is written twice
    with the same bytes).  The chunk is padded to B samples, so that every chunk of a sweep reuses
    one compiled program.  Returns the number of samples written.  This is one task of a sweep
    on a cluster (:mod:`hyriso_jax.cluster`)."""
    out = Path(out)
    if programs is not None and not isinstance(programs, ProgramCache):
        programs = ProgramCache(programs)
    idx = np.minimum(np.arange(start, start + cfg.chunk), stop - 1)
    res = batch_metrics(cfg.run.scenario, cfg.controllers, cfg.model, cfg.seed, idx, cfg.run.solver,
                        programs=programs, layout=cfg.layout)
    flat = {k: v[: stop - start] for k, v in _flatten(res).items()}
    buf = io.BytesIO()
    np.savez(buf, **flat)
    atomic_write_bytes(_chunk_path(out, start, stop), buf.getvalue())
    return stop - start


def _compile_chunk(cfg: SweepConfig) -> None:
    """Compile, without running it, the program that :func:`compute_chunk` runs for every chunk
    of ``cfg`` (see :func:`hyriso_jax.batch._compile_batch_metrics`)."""
    _compile_batch_metrics(cfg.run.scenario, cfg.controllers, cfg.model, cfg.seed, np.arange(cfg.chunk),
                           cfg.run.solver, layout=cfg.layout)


def prepare_sweep(cfg: SweepConfig, out: str | Path, upgrade: bool = False) -> list[tuple[int, int]]:
    """Create or check ``out``'s manifest (a :class:`SweepError` if the folder holds another
    sweep), remove what a killed process was writing, and return the chunks still to compute."""
    out = Path(out)
    _prepare(out, cfg, upgrade)
    for folder in (out, out / "chunks"):  # what a killed run was writing when it died
        remove_stale_temporaries(folder)
    return [(s, e) for s, e in chunk_plan(cfg.samples, cfg.chunk) if not _chunk_path(out, s, e).exists()]


def finish_sweep(cfg: SweepConfig, out: str | Path, wall_s: float, report: bool = True, devices: int | None = None) -> dict:
    """Add this session's ``wall_s`` to ``timing.json``; if every chunk is there, aggregate them
    into ``summary.json`` (and ``report.md`` with ``report``) and return the summary, else
    ``{"complete": False, "chunks_done": …}``.  ``devices``: of the session (default: this process's)."""
    out = Path(out)
    plan = chunk_plan(cfg.samples, cfg.chunk)
    timing_path = out / "timing.json"
    timing = json.loads(timing_path.read_text()) if timing_path.exists() else {"wall_s": 0.0, "sessions": 0}
    timing = {"wall_s": timing["wall_s"] + wall_s, "sessions": timing["sessions"] + 1}
    atomic_write_text(timing_path, json.dumps(timing))
    missing = sum(not _chunk_path(out, s, e).exists() for s, e in plan)
    if missing:
        return {"complete": False, "chunks_done": len(plan) - missing}
    summary = aggregate(out, cfg)
    summary["wall_s"] = timing["wall_s"]
    summary["devices"] = len(jax.devices()) if devices is None else devices  # of the session that completed it
    atomic_write_text(out / "summary.json", json.dumps(to_jsonable(summary), indent=2))
    if report:
        write_report(out, summary)
    return summary


def run_sweep(cfg: SweepConfig, out: str | Path, progress: bool = True, max_chunks: int | None = None,
              report: bool = True, programs: ProgramCache | str | Path | None = None, upgrade: bool = False) -> dict:
    """Run (or resume) a sweep into ``out`` in this process; returns the summary (also written to disk).

    ``max_chunks`` stops after that many newly computed chunks (for tests of resumption);
    ``report=False`` skips ``report.md`` and its figures (summary.json is always written);
    ``programs`` (a :class:`~hyriso_jax.programs.ProgramCache` or its folder) keeps the traced
    chunk program on disk, so that the next sweep of the same structure skips tracing
    (``hyriso sweep`` uses ``HYRISO_CACHE_DIR/programs``).  ``upgrade`` resumes a folder begun
    by an earlier version whose manifest records the same configuration (see the error it
    raises otherwise).  :func:`hyriso_jax.cluster.run_sweep_on_cluster` runs the same chunks as
    tasks on a Dask cluster.
    """
    out = Path(out)
    if programs is not None and not isinstance(programs, ProgramCache):
        programs = ProgramCache(programs)
    todo = prepare_sweep(cfg, out, upgrade)
    done0 = cfg.samples - sum(e - s for s, e in todo)
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=cfg.samples, initial=done0, desc=cfg.name, unit="sample", smoothing=0.1)
    t0 = time.perf_counter()
    computed = 0
    try:
        for s, e in todo:
            if max_chunks is not None and computed >= max_chunks:
                break
            n = compute_chunk(cfg, out, s, e, programs)
            computed += 1
            if bar is not None:
                bar.update(n)
    finally:
        if bar is not None:
            bar.close()
    return finish_sweep(cfg, out, time.perf_counter() - t0, report)


def load_results(out: str | Path) -> dict[str, np.ndarray]:
    """All finished chunks of a sweep folder, concatenated in sample order.

    A metric that only some chunks hold (a folder begun before the metric existed and resumed
    after) is NaN on the samples of the others (as float; a boolean metric becomes 0.0 / 1.0 /
    NaN); a metric that no chunk holds is absent."""
    out = Path(out)
    files = sorted((out / "chunks").glob("chunk_*.npz"))
    parts = [{_new_name(k): v for k, v in np.load(f).items()} for f in files]
    if not parts:
        return {}
    keys = list(dict.fromkeys(k for p in parts for k in p))
    res = {}
    for k in keys:
        if all(k in p for p in parts):
            res[k] = np.concatenate([p[k] for p in parts])
            continue
        like = next(p[k] for p in parts if k in p)
        n = [len(p["index"]) for p in parts]
        res[k] = np.concatenate([p[k].astype(float) if k in p else np.full((m, *like.shape[1:]), np.nan)
                                 for p, m in zip(parts, n)])
    return res


def _new_name(key: str) -> str:
    """A chunk file's result key under today's metric names (older folders used other names)."""
    head, _, metric = key.rpartition("/")
    metric = _OLD_METRIC_NAMES.get(metric, metric)
    return f"{head}/{metric}" if head else metric


def _stats(x: np.ndarray) -> dict[str, float]:
    if x.size == 0:
        return {k: float("nan") for k in ("mean", "std", "p5", "p50", "p95", "max")}
    return {"mean": float(np.mean(x)), "std": float(np.std(x)), "p5": float(np.percentile(x, 5)),
            "p50": float(np.percentile(x, 50)), "p95": float(np.percentile(x, 95)), "max": float(np.max(x))}


def aggregate(out: str | Path, cfg: SweepConfig) -> dict[str, Any]:
    """Statistics per controller and metric over the successful samples, failure and collision
    rates, the robust bound (11), and paired comparisons of the controllers."""
    r = load_results(out)
    idx = r["index"]
    names = list(cfg.controllers)
    summary: dict[str, Any] = {"name": cfg.name, "n_samples": int(idx.size), "controllers": {}, "paired": {}}
    ok = {}
    n_failed_any = np.zeros(idx.size, bool)
    for c in names:
        status = r[f"{c}/status"]
        ok[c] = status == 0
        n_failed_any |= ~ok[c]
        entry: dict[str, Any] = {
            "n_failed": int((~ok[c]).sum()),
            "failure_rate": float((~ok[c]).mean()),
            "failures": [{"index": int(i), "reason": status_name(s)} for i, s in zip(idx[~ok[c]], status[~ok[c]])],
            "collision_rate": float(r[f"{c}/collided"][ok[c]].mean()) if ok[c].any() else float("nan"),
            "body_collision_rate": _defined_rate(r.get(f"{c}/body_collided"), ok[c]),
            "bound_violation_rate": float((~r[f"{c}/bound_holds"]).mean()) if f"{c}/bound_holds" in r else float("nan"),
            "metrics": {m: _stats(_finite(r[f"{c}/{m}"][ok[c]])) for m in STAT_METRICS
                        if f"{c}/{m}" in r and np.isfinite(r[f"{c}/{m}"][ok[c]].astype(float)).any()},
        }
        summary["controllers"][c] = entry
    summary["n_failed"] = int(n_failed_any.sum())
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            for m in ("rms_error", "rms_error_after_transient"):
                # the samples both controllers solved and where the metric is defined for both
                both = ok[a] & ok[b] & np.isfinite(r[f"{a}/{m}"]) & np.isfinite(r[f"{b}/{m}"])
                xa, xb = r[f"{a}/{m}"][both], r[f"{b}/{m}"][both]
                summary["paired"][f"{a} vs {b}: {m}"] = {
                    "n": int(both.sum()),
                    "fraction_a_better": float(np.mean(xa < xb)) if both.any() else float("nan"),
                    "median_difference_a_minus_b": float(np.median(xa - xb)) if both.any() else float("nan"),
                }
    # the most influential sampled parameters (|Spearman ρ| with the RMS error), per controller
    pnames = cfg.run.scenario.plant.parameter_names()
    params = r["params"]
    infl = {}
    for c in names:
        y = r[f"{c}/rms_error"][ok[c]]
        scores = {}
        for k, pn in enumerate(pnames):
            x = params[ok[c], k]
            if y.size > 2 and np.ptp(x) > 0:
                scores[pn] = float(abs(np.corrcoef(_rank(x), _rank(y))[0, 1]))
        infl[c] = dict(sorted(scores.items(), key=lambda kv: -kv[1])[:5])
    summary["influence"] = infl
    return summary


def _defined_rate(x, ok) -> float:
    """Mean of a 0/1 metric over the ``ok`` samples; NaN if none, or if the metric is missing on
    any of them (a folder from before the metric existed)."""
    if x is None or not ok.any():
        return float("nan")
    x = np.asarray(x, dtype=float)[ok]
    return float(x.mean()) if np.isfinite(x).all() else float("nan")


def _finite(x):
    x = np.asarray(x, dtype=float)
    return x[np.isfinite(x)]


def _rank(x):
    return np.argsort(np.argsort(x)).astype(float)


def write_report(out: Path, summary: dict) -> None:
    """Plots (ECDF of the RMS error; error against the most influential parameters) and
    ``report.md`` embedding them."""
    from matplotlib.figure import Figure

    out = Path(out)
    r = load_results(out)
    names = list(summary["controllers"])
    save_ecdf(out / "ecdf_rms_error.png", {c: r[f"{c}/rms_error"][r[f"{c}/status"] == 0] for c in names},
              "RMS tracking error [m]")
    pnames = json.loads((out / "manifest.json").read_text())["parameter_names"]
    fig = Figure(figsize=(4 * 3, 3.2 * len(names)))
    for row, c in enumerate(names):
        ok = r[f"{c}/status"] == 0
        top = list(summary["influence"][c])[:3]
        for col, pn in enumerate(top):
            ax = fig.add_subplot(len(names), 3, row * 3 + col + 1)
            ax.scatter(r["params"][ok, pnames.index(pn)], r[f"{c}/rms_error"][ok], s=4, alpha=0.5)
            ax.set_xlabel(pn)
            ax.set_ylabel(f"{c}: RMS error [m]")
            ax.set_yscale("log")
    fig.tight_layout()
    fig.savefig(out / "error_vs_parameters.png", dpi=110)
    lines = [f"# Sweep {summary['name']}", "", f"{summary['n_samples']} samples, {summary['n_failed']} failed in at least one controller,"
             f" {summary.get('wall_s', float('nan')):.1f} s of compute"
             + (f" (completed on {summary['devices']} device(s))." if "devices" in summary else "."), "",
             "| controller | failure rate | collision rate (3 points) | collision rate (whole body) | bound (11) violated "
             "| RMS error p5 | p50 | p95 | max |",
             "|---|---|---|---|---|---|---|---|---|"]
    nan_stats = {k: float("nan") for k in ("p5", "p50", "p95", "max")}
    for c, e in summary["controllers"].items():
        s = e["metrics"].get("rms_error", nan_stats)  # absent when every sample failed
        body = e.get("body_collision_rate", float("nan"))  # NaN: not computed (a folder from before the metric)
        lines.append(f"| {c} | {e['failure_rate']:.3g} | {e['collision_rate']:.3g} | {body:.3g} | {e['bound_violation_rate']:.3g} | "
                     f"{s['p5']:.4g} | {s['p50']:.4g} | {s['p95']:.4g} | {s['max']:.4g} |")
    lines += ["", "## Paired comparisons (same samples)", "", "| comparison | n | fraction A better | median A − B |", "|---|---|---|---|"]
    for k, v in summary["paired"].items():
        lines.append(f"| {k} | {v['n']} | {v['fraction_a_better']:.3g} | {v['median_difference_a_minus_b']:.4g} |")
    lines += ["", "![ECDF of the RMS error](ecdf_rms_error.png)", "", "## Most influential parameters (|Spearman ρ| with the RMS error)", ""]
    for c, d in summary["influence"].items():
        lines.append(f"- {c}: " + ", ".join(f"{k} ({v:.2f})" for k, v in d.items()))
    lines += ["", "![error against parameters](error_vs_parameters.png)", ""]
    fails = [(c, f) for c, e in summary["controllers"].items() for f in e["failures"]]
    if fails:
        lines += ["## Failed samples", "", "Re-run one alone: `hyriso run-sample SWEEP.toml INDEX` (sample INDEX of this seed).", ""]
        lines += [f"- {c}: sample {f['index']} ({f['reason']})" for c, f in fails[:200]]
    atomic_write_text(out / "report.md", "\n".join(lines) + "\n")
