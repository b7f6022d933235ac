"""Beyond the paper's runs (``hyriso gallery``): the Fig. 1 designs in closed loop, the paper's
robot in the vertical plane, bending limits held by the joint-limit subtask, and a spatial robot
avoiding a sphere.

Every scenario is a shipped config (``configs/fig1``, ``configs/extended``, ``configs/spatial``,
``configs/sweeps``);
this module runs them, judges them by rules fixed here before any run, and writes the figures,
``gallery.json`` and ``gallery.md``.

Verdicts (the same three words as :mod:`hyriso_jax.paper`):

* **Claims (a) and (b) in the vertical plane** are judged by the paper's rules on the four
  vertical circle runs, and by the study's per-sample rules (:func:`hyriso_jax.study.judge_a`,
  :func:`~hyriso_jax.study.judge_b`) on ±20 % sweeps, next to the same verdicts in the
  horizontal plane (the paper's circle runs and the same sweeps of them).
* **Joint limits** (:func:`judge_limits`): per controller, the run without the subtask exceeds
  the limits (``joint_limit_violation`` > 0); with it, no limited variable leaves its interval
  (violation = 0, the run succeeded) and the tracking converges (final error ≤ ``FINAL_ERROR``).
  Reproduced if every condition holds (on ≥ 90 % of the plants of a sweep), and so on, as in
  :mod:`hyriso_jax.study`.
* **The spatial demonstration** (:func:`judge_collision`): per controller, without the obstacle
  subtask some part of the arm comes within the sphere's r (``body_collided``, the exact
  whole-body clearance); with it none does (the run succeeded) and the tip tracks the helix
  (RMS error after the transient ≤ ``SPATIAL_TRACKING``).
* **The Fig. 1 designs** get no verdict: their table reports each run's status and errors, and
  each design's sweep its failure rate and error quantiles.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from .config import load_run, load_sweep
from .paper import shortened
from .plotting import save_coordinate_figure, save_ecdf, save_error_figure, save_pose_grid, save_spatial_pose_grid
from .programs import ProgramCache
from .runner import (
    RunConfig,
    atomic_write_text,
    execute_each,
    run_fingerprint,
    save_run,
    to_jsonable,
    trajectory_arrays,
    with_poses,
)
from .study import _claim, _ok, judge_a, judge_b, nominal_table, table_from_results
from .sweep import check_sweep_folder, load_results, run_sweep

PARTS = ("fig1", "vertical", "limits", "spatial")
FIG1_DESIGNS = ("RSRRSS_arc", "RRRRSS_arc")
CONTROLLERS = ("adaptive", "robust")
PLANES = {"horizontal": "paper/circle_{c}{d}", "vertical": "extended/vertical_circle_{c}{d}"}
LIMIT_RUNS = {"without": "extended/lines_{c}_limits", "with": "extended/lines_{c}_limits_subtask"}
SPATIAL_RUNS = {"without": "spatial/helix_{c}", "with": "spatial/helix_{c}_subtask"}
SWEEPS = {
    "fig1": {d: f"sweeps/{d}_circle_pm20" for d in FIG1_DESIGNS},
    "vertical": {"horizontal": "sweeps/circle_pm20", "horizontal_disturbed": "sweeps/circle_disturbed_pm20",
                 "vertical": "sweeps/vertical_circle_pm20", "vertical_disturbed": "sweeps/vertical_circle_disturbed_pm20"},
    "limits": {"without": "sweeps/lines_limits_pm20", "with": "sweeps/lines_limits_subtask_pm20"},
    "spatial": {"without": "sweeps/spatial_helix_pm20", "with": "sweeps/spatial_helix_subtask_pm20"},
}
QUICK_HORIZON = 8.0  # --quick: every run and sweep on at most 8 s (the paper's force acts from 8 s: (b) is not judged)
FINAL_ERROR = 0.01  # [m] "the tracking converges": the error at t₁ with the joint-limit subtask
SPATIAL_TRACKING = 0.1  # [m] "the tip tracks the helix": RMS error after the transient with the obstacle subtask


def _run_names(part: str) -> dict[str, str]:
    """The shipped run configs of one part: output name → config name."""
    if part == "fig1":
        return {f"{d}_{task}_{c}": f"fig1/{d}_{task}_{c}" for d in FIG1_DESIGNS for task in ("circle", "lines")
                for c in CONTROLLERS}
    if part == "vertical":
        return {Path(tpl.format(c=c, d=d)).name: tpl.format(c=c, d=d)
                for tpl in PLANES.values() for d in ("", "_disturbed") for c in CONTROLLERS}
    if part in ("limits", "spatial"):
        runs = LIMIT_RUNS if part == "limits" else SPATIAL_RUNS
        return {Path(tpl.format(c=c)).name: tpl.format(c=c) for tpl in runs.values() for c in CONTROLLERS}
    raise ValueError(f"gallery part: unknown {part!r}; allowed: {list(PARTS)}")


def _check_parts(parts: Sequence[str]) -> tuple[str, ...]:
    parts = tuple(parts)
    bad = [p for p in parts if p not in PARTS]
    if bad or not parts:
        raise ValueError(f"gallery parts: unknown {bad} (or none given); allowed: {list(PARTS)}")
    return parts


def _judge_each_controller(key: str, statement: str, without, with_, judge_one) -> dict:
    """A claim over the tables without and with a subtask (the same samples): ``judge_one(c, off,
    on)`` gives controller c's conditions, evidence and text."""
    cond, ev, parts = {}, {}, []
    for c in CONTROLLERS:
        conditions, ev[c], text = judge_one(c, without[c], with_[c])
        cond.update(conditions)
        parts.append(text)
    ev["n"] = int(np.asarray(without[CONTROLLERS[0]]["status"]).shape[0])
    return _claim(key, statement, cond, ev, "; ".join(parts))


def judge_limits(without: Mapping[str, Mapping[str, np.ndarray]], with_: Mapping[str, Mapping[str, np.ndarray]]) -> dict:
    """The joint-limit claim from the tables without and with the subtask (the same samples;
    ``{controller: {metric: (N,) array}}``, :func:`hyriso_jax.study.nominal_table` for one run each)."""

    def one(c, off, on):
        v_off = np.asarray(off["joint_limit_violation"], float)
        v_on = np.asarray(on["joint_limit_violation"], float)
        fin = np.asarray(on["final_error"], float)
        cond = {f"{c} exceeds the limits without subtask": _ok(off, "joint_limit_violation") & (v_off > 0),
                f"{c} within the limits with subtask": _ok(on, "joint_limit_violation") & (v_on == 0),
                f"{c} tracks with subtask (final error <= {FINAL_ERROR:g} m)": _ok(on, "final_error") & (fin <= FINAL_ERROR)}
        e = {"median_violation_without": float(np.nanmedian(v_off)), "max_violation_with": float(np.nanmax(v_on)),
             "median_final_error_with": float(np.nanmedian(fin)),
             "failure_rate_with": float(np.mean(np.asarray(on["status"]) != 0))}
        return cond, e, (f"{c}: median excess without the subtask {e['median_violation_without']:.3g} rad, largest with "
                         f"it {e['max_violation_with']:.3g} rad; median final error with it {e['median_final_error_with']:.3g} m")

    return _judge_each_controller("limits", "the unconstrained line run exceeds the bending limits; with the joint-limit "
                                  "subtask it stays within them and still tracks", without, with_, one)


def judge_collision(without: Mapping[str, Mapping[str, np.ndarray]], with_: Mapping[str, Mapping[str, np.ndarray]]) -> dict:
    """The spatial obstacle claim from the tables without and with the obstacle subtask (the same
    samples; ``{controller: {metric: (N,) array}}``)."""

    def one(c, off, on):
        rms = np.asarray(on["rms_error_after_transient"], float)
        cond = {f"{c} collides without subtask": _ok(off, "min_body_clearance") & np.asarray(off["body_collided"], bool),
                f"{c} clear of the sphere with subtask": (_ok(on, "min_body_clearance")
                                                          & ~np.asarray(on["body_collided"], bool)),
                f"{c} tracks with subtask (RMS error after the transient <= {SPATIAL_TRACKING:g} m)": (
                    _ok(on, "rms_error_after_transient") & (rms <= SPATIAL_TRACKING))}
        e = {"median_clearance_without": float(np.nanmedian(np.asarray(off["min_body_clearance"], float))),
             "min_clearance_with": float(np.nanmin(np.asarray(on["min_body_clearance"], float))),
             "median_rms_error_with": float(np.nanmedian(rms)),
             "failure_rate_with": float(np.mean(np.asarray(on["status"]) != 0))}
        return cond, e, (f"{c}: median whole-body clearance D − r without the subtask {e['median_clearance_without']:.3g} "
                         f"m, least with it {e['min_clearance_with']:.3g} m; median RMS error with it "
                         f"{e['median_rms_error_with']:.3g} m")

    return _judge_each_controller("spatial", "without the obstacle subtask the spatial arm runs into the sphere; with it "
                                  "the whole arm stays clear and the tip still tracks the helix", without, with_, one)


def _run_tables(part: str, m: Mapping[str, Mapping]) -> dict[str, dict]:
    """The part's single runs (metrics ``m`` by output name) as the claims' tables of one sample
    each, keyed as the part's sweeps are (``SWEEPS[part]``); runs not in ``m`` are left out."""
    if part == "vertical":
        names = {f"{plane}{d}": Path(tpl).name.format(c="{c}", d=d) for plane, tpl in PLANES.items()
                 for d in ("", "_disturbed")}
    elif part in ("limits", "spatial"):
        names = {k: Path(tpl).name for k, tpl in (LIMIT_RUNS if part == "limits" else SPATIAL_RUNS).items()}
    else:
        names = {}
    return {k: nominal_table(m, {c: n.format(c=c) for c in CONTROLLERS}) for k, n in names.items()
            if n.format(c=CONTROLLERS[0]) in m}


def _claims(part: str, tables: Mapping[str, Mapping]) -> dict[str, dict]:
    """The part's verdicts from its tables (:func:`_run_tables`, or its sweeps'); claim (b) only
    where the disturbed tables are there."""
    if part == "vertical":
        return {f"{plane} (a)": judge_a(tables[plane]) for plane in PLANES} | {
            f"{plane} (b)": judge_b(tables[plane], tables[f"{plane}_disturbed"]) for plane in PLANES
            if f"{plane}_disturbed" in tables}
    if part == "limits":
        return {"limits": judge_limits(tables["without"], tables["with"])}
    if part == "spatial":
        return {"spatial": judge_collision(tables["without"], tables["with"])}
    return {}


def load_gallery_runs(parts: Sequence[str] = PARTS, quick: bool = False) -> dict[str, dict[str, RunConfig]]:
    """Every run config of the chosen parts, validated (``quick``: on at most ``QUICK_HORIZON``)."""
    out = {}
    for part in _check_parts(parts):
        runs = {name: load_run(cfg) for name, cfg in _run_names(part).items()}
        out[part] = {n: shortened(rc, QUICK_HORIZON) if quick else rc for n, rc in runs.items()}
    if quick and "vertical" in out:  # the force starts at 8 s: no disturbed runs on the quick horizon
        out["vertical"] = {n: rc for n, rc in out["vertical"].items() if not n.endswith("_disturbed")}
    return out


def _read_back(where: Path, rc: RunConfig) -> tuple[dict, dict] | None:
    """A finished run's metrics and arrays, read back from ``where`` if a run of the same config
    finished there (its ``fingerprint.txt``, written last, equals :func:`run_fingerprint`), else
    None (and any unfinished fingerprint removed)."""
    mark = where / "fingerprint.txt"
    if mark.is_file() and mark.read_text() == run_fingerprint(rc):
        metrics = {k: float(v) if v in ("nan", "inf", "-inf") else v  # (to_jsonable's strings for them)
                   for k, v in json.loads((where / "summary.json").read_text())["metrics"].items()}
        with np.load(where / "trajectory.npz") as z:
            arrays = dict(z)
        valid = np.isfinite(arrays["q"]).all(1) & np.isfinite(arrays["qd"]).all(1)
        return metrics, with_poses(arrays, rc.scenario, valid)
    mark.unlink(missing_ok=True)  # what is there now is not a finished run of this config
    return None


def _write(where: Path, rc: RunConfig, res) -> tuple[dict, dict]:
    """Write an executed run into ``where``, its fingerprint last; its metrics and arrays."""
    arrays = trajectory_arrays(res, rc.scenario)
    save_run(where, res, rc.scenario, arrays)
    atomic_write_text(where / "fingerprint.txt", run_fingerprint(rc))
    return res.metrics, arrays


def _figures(out: Path, part: str, runs: Mapping[str, RunConfig], arrays: Mapping[str, Mapping]) -> list[str]:
    """The part's figures in the paper's style (poses side by side, error norms)."""
    written = []

    def poses(name, names, obstacles=None):
        kinds = runs[names[0]].scenario.plant.structure.kinds
        save_pose_grid(out / f"{name}_poses.png", {n: arrays[n] for n in names}, kinds, obstacles)
        written.append(f"{name}_poses.png")

    def errors(name, names):  # runs on one time grid
        save_error_figure(out / f"{name}_errors.png", {n: arrays[n] for n in names}, f"{name}: tracking error")
        written.append(f"{name}_errors.png")

    if part == "fig1":
        for d in FIG1_DESIGNS:
            poses(d, [n for n in runs if n.startswith(d)])
            for task in ("circle", "lines"):
                errors(f"{d}_{task}", [n for n in runs if n.startswith(f"{d}_{task}")])
    elif part == "vertical":
        poses("vertical", [n for n in runs if n.startswith("vertical")])
        errors("vertical", [n for n in runs if n.startswith("vertical")])
    elif part == "limits":
        names = list(runs)
        o = runs[names[0]].scenario.obstacles
        poses("limits", names, (np.asarray(o.centers), np.asarray(o.r), np.asarray(o.R)) if o is not None else None)
        errors("limits", names)
        lim = runs[names[0]].scenario.limits
        idx = [i for i, a in enumerate(lim.active) if a]
        save_coordinate_figure(out / "limits_angles.png", {n: arrays[n] for n in names}, idx,
                               [f"q{i + 1} [rad]" for i in idx], np.asarray(lim.q_min)[idx], np.asarray(lim.q_max)[idx],
                               "limited bending angles and their limits (dashed)")
        written.append("limits_angles.png")
    elif part == "spatial":
        names = list(runs)
        o = runs[names[0]].scenario.obstacles
        save_spatial_pose_grid(out / "spatial_poses.png", {n: arrays[n] for n in names},
                               runs[names[0]].scenario.plant.structure.kinds,
                               (np.asarray(o.centers), np.asarray(o.r), np.asarray(o.R)))
        written.append("spatial_poses.png")
        errors("spatial", names)
    return written


def _sweep_configs(part: str, samples: int, quick: bool) -> dict:
    """The part's sweeps: the shipped configs with ``samples`` plants in chunks of min(samples, 16)
    (``quick``: on the quick horizon, without the disturbed ones)."""
    out = {}
    for key, name in SWEEPS[part].items():
        if quick and key.endswith("_disturbed"):
            continue
        cfg = load_sweep(name, samples=samples, chunk=min(samples, 16))
        out[key] = dataclasses.replace(cfg, run=shortened(cfg.run, QUICK_HORIZON)) if quick else cfg
    return out


def _sweep_part(out: Path, part: str, cfgs: Mapping, progress: bool, programs) -> dict:
    """Run (or resume) the part's sweeps into ``out/sweeps/NAME``; their tables and summaries."""
    tables, summaries = {}, {}
    for key, cfg in cfgs.items():
        where = out / "sweeps" / cfg.name
        summaries[key] = run_sweep(cfg, where, progress=progress, programs=programs)
        tables[key] = table_from_results(load_results(where), list(cfg.controllers))
        metric = "joint_limit_violation" if part == "limits" else "rms_error_after_transient"
        save_ecdf(out / f"{cfg.name}_ecdf.png",
                  {c: np.asarray(t[metric], float)[np.asarray(t["status"]) == 0] for c, t in tables[key].items()}, metric,
                  log=part != "limits")
    return {"tables": tables, "summaries": summaries}


def gallery(out: str | Path, parts: Sequence[str] = PARTS, samples: int = 64, quick: bool = False,
            progress: bool = True, programs: ProgramCache | None = None) -> dict:
    """Run the chosen ``parts`` (``PARTS``: ``"fig1"``, ``"vertical"``, ``"limits"``, ``"spatial"``) into ``out``: each
    run's folder (``runs/NAME``), the figures, ``samples`` plants of each ±20 % sweep
    (``sweeps/NAME``), ``gallery.json`` and ``gallery.md``.  Every config is validated before
    anything runs.  Resumable: a run finished earlier with the same config is read back, a
    sweep resumes from its chunks, so an interrupted gallery run again loses no finished work
    and writes the same ``gallery.json`` (but for its wall time).  ``quick``: horizons of at most ``QUICK_HORIZON`` (a smoke
    run; without the disturbed runs, so without claim (b))."""
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 0:
        raise ValueError(f"gallery samples: expected a whole number >= 0, got {samples!r}")
    all_runs = load_gallery_runs(parts, quick)  # raises before any output is written
    out = Path(out)
    sweeps = {part: _sweep_configs(part, samples, quick) if samples else {} for part in all_runs}
    for cfgs in sweeps.values():  # no sweep folder holding another sweep (before anything runs)
        for cfg in cfgs.values():
            check_sweep_folder(cfg, out / "sweeps" / cfg.name)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=sum(len(r) for r in all_runs.values()), desc="gallery runs", unit="run")
    result: dict = {"quick": quick, "samples": samples, "parts": {}}
    for part, runs in all_runs.items():
        metrics, arrays, todo = {}, {}, {}

        def done(name):
            if bar is not None:
                bar.set_postfix_str(f"{name}: {metrics[name]['status_name']}")
                bar.update()

        for name, rc in runs.items():
            back = _read_back(out / "runs" / name, rc)
            if back is None:
                todo[name] = rc
            else:
                metrics[name], arrays[name] = back
                done(name)
        each = execute_each(todo, programs)  # side by side, written here as they finish
        try:
            for name, res in each:
                metrics[name], arrays[name] = _write(out / "runs" / name, runs[name], res)
                done(name)
        finally:
            each.close()
        metrics, arrays = {n: metrics[n] for n in runs}, {n: arrays[n] for n in runs}
        entry = {"metrics": metrics, "figures": _figures(out, part, runs, arrays),
                 "claims": _claims(part, _run_tables(part, metrics))}
        if samples:
            sw = _sweep_part(out, part, sweeps[part], progress, programs)
            entry["sweep_claims"] = _claims(part, sw["tables"])
            entry["sweeps"] = sw["summaries"]
        result["parts"][part] = entry
    if bar is not None:
        bar.close()
    result["wall_s"] = time.perf_counter() - t0
    atomic_write_text(out / "gallery.json", json.dumps(to_jsonable(result), indent=2))
    atomic_write_text(out / "gallery.md", gallery_markdown(result))
    return result


_RUN_KEYS = ("status_name", "rms_error_after_transient", "max_error_after_transient", "final_error",
             "joint_limit_violation", "min_singular_value_J", "n_steps")


def _cell(v) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def gallery_markdown(result: Mapping) -> str:
    """``gallery.md``: per part its verdicts (single runs, and sweeps), its runs and its figures."""
    lines = ["# Beyond the paper's runs", ""]
    if result["quick"]:
        lines += ["**Quick mode** (horizons of at most 8 s, no disturbed runs: a smoke run, not the results).", ""]
    titles = {"fig1": "The Fig. 1 designs with arc mass", "vertical": "The vertical plane",
              "limits": "Joint limits on the bending angles", "spatial": "A spatial robot: a helix around a sphere"}
    for part, e in result["parts"].items():
        lines += [f"## {titles[part]}", ""]
        verdicts = [("one run each", e["claims"])]
        if "sweep_claims" in e:
            verdicts.append((f"±20 %, {result['samples']} plants", e["sweep_claims"]))
        if any(c for _, c in verdicts):
            lines += ["| claim | on | verdict | evidence |", "|---|---|---|---|"]
            for on, claims in verdicts:
                lines += [f"| {k} | {on} | **{c['verdict']}** | {c['text']} |" for k, c in claims.items()]
            lines.append("")
        lines += ["| run | " + " | ".join(_RUN_KEYS) + " |", "|---" * (len(_RUN_KEYS) + 1) + "|"]
        for name, m in e["metrics"].items():
            lines.append(f"| {name} | " + " | ".join(_cell(m.get(k)) for k in _RUN_KEYS) + " |")
        lines.append("")
        for s in e.get("sweeps", {}).values():
            for c, ce in s["controllers"].items():
                q = ce["metrics"].get("rms_error_after_transient", {})
                lines.append(f"- sweep {s['name']} ({s['n_samples']} plants), {c}: failure rate {ce['failure_rate']:.3g}, "
                             f"RMS error after 4 s p50 {q.get('p50', float('nan')):.4g} m, p95 {q.get('p95', float('nan')):.4g} m")
        if e.get("sweeps"):
            lines.append("")
        lines += ["Figures: " + ", ".join(f"`{f}`" for f in e["figures"]) + ".", ""]
    lines += [f"Wall time: {result['wall_s']:.1f} s (compile included). Each run's folder `runs/NAME` holds its "
              "`summary.json`, `trajectory.npz` and figures; each sweep's folder `sweeps/NAME` its `summary.json` and "
              "`report.md`.", ""]
    return "\n".join(lines)
