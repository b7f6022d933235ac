"""The paper's Section V: its eight runs, the verdicts on its three claims, ``reproduce``.

The verdict rules are fixed here, before any run, and applied to whatever the simulation shows
(nothing is tuned to make a claim hold):

(a) *comparable without disturbance*: the ratio of the RMS tracking errors after the 4 s transient
    (robust / adaptive) lies in [1/2, 2] → reproduced; in [1/4, 4] → partly; else not.
(b) *under the disturbance the robust controller keeps tracking while the adaptive one degrades*:
    degradation = RMS after 4 s with / without the force.  Reproduced if the robust controller
    degrades by at most 2×, the adaptive one by at least 2×, and robust ends below adaptive
    with the force; partly if only some of these hold; not if none does.
(c) *collisions without the subtask, none with it*: per controller, "collided" without the
    subtask, no avoidance point within r with it (``collided``, the three monitored points) and
    no point of the whole robot within r with it (``body_collided``, every link's segment or
    arc).  Reproduced if all six hold, partly if some, else not.  Metrics from before
    ``body_collided`` existed: the whole-body conditions are reported as not computed and the
    verdict is taken on the other four.

Every :class:`Claim` lists its conditions (True / False; None: not computed).
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from .builtin_robots import configs_dir
from .config import ConfigError, load_run
from .plotting import save_error_figure, save_pose_grid
from .programs import ProgramCache
from .runner import RunConfig, atomic_write_text, execute_each, save_run, to_jsonable, trajectory_arrays, with_horizon

RUN_NAMES = (
    "circle_adaptive",
    "circle_robust",
    "circle_adaptive_disturbed",
    "circle_robust_disturbed",
    "lines_adaptive",
    "lines_robust",
    "lines_adaptive_subtask",
    "lines_robust_subtask",
)
QUICK_HORIZON = {"circle": 10.0, "lines": 8.0}  # --quick: long enough to include the force at 8 s
VERDICTS = ("reproduced", "partly", "not reproduced")


@dataclasses.dataclass(frozen=True)
class Claim:
    """One of the paper's claims judged on the runs: ``key`` (``"a"``, ``"b"``, ``"c"``), the
    ``statement``, the ``verdict`` (reproduced / partly / not reproduced), the
    ``evidence`` as text and each condition's outcome (None: not computed, no verdict of its own)."""

    key: str
    statement: str
    verdict: str
    evidence: str
    conditions: dict[str, bool | None] = dataclasses.field(default_factory=dict)  # None: not computed


def _rule(conditions: Mapping[str, bool | None]) -> str:
    """reproduced if every computed condition holds, partly if some, not reproduced if none."""
    held = [v for v in conditions.values() if v is not None]
    return VERDICTS[0] if all(held) else VERDICTS[1] if any(held) else VERDICTS[2]


def default_config_dir() -> Path:
    """``configs/paper`` of the working directory if it has the paper's runs (a checkout, or
    your edited copy), else the package's own (``hyriso_jax/configs/paper``, package data: an
    installed wheel finds them from any folder)."""
    cand = Path("configs/paper")
    if (cand / "circle_adaptive.toml").is_file():
        return cand
    packaged = configs_dir() / "paper"
    if (packaged / "circle_adaptive.toml").is_file():
        return packaged
    raise ConfigError(f"{packaged}: the package's paper configs are missing; pass --configs DIR")


def load_paper_runs(config_dir: Path | None = None, quick: bool = False) -> dict[str, RunConfig]:
    """The eight validated run configs (``--quick``: shortened horizons)."""
    config_dir = Path(config_dir) if config_dir else default_config_dir()
    runs = {}
    for name in RUN_NAMES:
        path = config_dir / f"{name}.toml"
        if not path.is_file():
            raise ConfigError(f"{config_dir}: missing run config {path.name} (needed: {', '.join(RUN_NAMES)})")
        rc = load_run(path)
        runs[name] = shortened(rc, QUICK_HORIZON[name.split("_")[0]]) if quick else rc
    return runs


def shortened(rc: RunConfig, horizon: float) -> RunConfig:
    """``rc`` on the horizon min(``horizon``, its own), its save grid thinned in proportion (the
    same spacing, at least 2 points): the ``--quick`` runs."""
    full = float(rc.scenario.t1)
    n_save = max(int(round((rc.solver.n_save - 1) * horizon / full)) + 1, 2)
    return with_horizon(rc, min(horizon, full), n_save)


def _ratio(a, b):
    return float(a) / float(b) if float(b) > 0 else float("inf")


def judge_claims(m: Mapping[str, Mapping[str, float]]) -> list[Claim]:
    """Verdicts on the three claims from the metrics of the eight runs (keys ``RUN_NAMES``)."""
    key = "rms_error_after_transient"
    out = []
    r = _ratio(m["circle_robust"][key], m["circle_adaptive"][key])
    v = VERDICTS[0] if 0.5 <= r <= 2 else VERDICTS[1] if 0.25 <= r <= 4 else VERDICTS[2]
    out.append(Claim("a", "without disturbance the adaptive and robust controllers perform comparably", v,
                     f"RMS error after 4 s: adaptive {m['circle_adaptive'][key]:.4g} m, robust {m['circle_robust'][key]:.4g} m (ratio {r:.3g})",
                     {"ratio in [1/2, 2]": 0.5 <= r <= 2, "ratio in [1/4, 4]": 0.25 <= r <= 4}))
    deg_r = _ratio(m["circle_robust_disturbed"][key], m["circle_robust"][key])
    deg_a = _ratio(m["circle_adaptive_disturbed"][key], m["circle_adaptive"][key])
    better = float(m["circle_robust_disturbed"][key]) < float(m["circle_adaptive_disturbed"][key])
    cond = {"robust degrades <= 2x": deg_r <= 2.0, "adaptive degrades >= 2x": deg_a >= 2.0,
            "robust below adaptive with F": better}
    out.append(Claim("b", "with the tip disturbance the robust controller keeps tracking while the adaptive one degrades",
                     _rule(cond),
                     f"degradation (RMS after 4 s, with/without F): robust {deg_r:.3g}x, adaptive {deg_a:.3g}x; "
                     f"with F: robust {m['circle_robust_disturbed'][key]:.4g} m vs adaptive {m['circle_adaptive_disturbed'][key]:.4g} m",
                     cond))
    cond, parts = {}, []
    for c in ("adaptive", "robust"):
        off, on = m[f"lines_{c}"], m[f"lines_{c}_subtask"]
        body = "body_collided" in on and "min_body_distance" in on
        cond[f"{c} collides without subtask"] = bool(off["collided"])
        cond[f"{c} clear of r with subtask"] = not bool(on["collided"])
        cond[f"{c} whole body clear of r with subtask"] = (not bool(on["body_collided"])) if body else None
        text = (f"{c}: without subtask min distance {float(off['min_obstacle_distance']):.3g} m "
                f"({'collides' if off['collided'] else 'no collision'}), with subtask {float(on['min_obstacle_distance']):.3g} m "
                f"({'collides' if on['collided'] else 'clear of r'})")
        if body:
            text += (f", whole body with subtask {float(on['min_body_distance']):.3g} m "
                     f"({'collides' if on['body_collided'] else 'clear of r'})")
        else:
            text += ", whole body not computed"
        parts.append(text)
    out.append(Claim("c", "without the subtask the robot collides with the obstacles; with it no point comes within r",
                     _rule(cond), "; ".join(parts), cond))
    return out


_TABLE_KEYS = ("rms_error", "rms_error_after_transient", "max_error_after_transient", "final_error", "min_obstacle_distance",
               "collided", "min_body_distance", "body_collided", "effort", "min_singular_value_J", "n_steps", "status_name",
               "wall_s")


def results_markdown(metrics: Mapping[str, Mapping], claims: list[Claim], quick: bool, wall_s: float) -> str:
    """``results.md`` of a reproduction: the claims with their verdicts and evidence, one table row
    per run (``metrics``: run name → its metrics) and the total wall time ``wall_s``; ``quick`` marks
    a smoke run on shortened horizons."""
    lines = ["# Reproduction of the paper's Section V", ""]
    if quick:
        lines += ["**Quick mode** (shortened horizons: a smoke run, not the reproduction).", ""]
    lines += ["## Claims", "", "| claim | verdict | evidence |", "|---|---|---|"]
    lines += [f"| ({c.key}) {c.statement} | **{c.verdict}** | {c.evidence} |" for c in claims]
    lines += ["", "## Runs", "", "| run | " + " | ".join(_TABLE_KEYS) + " | solver |", "|---" * (len(_TABLE_KEYS) + 2) + "|"]
    for name, m in metrics.items():
        cells = []
        for k in _TABLE_KEYS:
            v = m.get(k)
            cells.append(f"{v:.4g}" if isinstance(v, float) else str(v))
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {m.get('solver')} |")
    lines += ["", f"Wall time of the whole reproduction: {wall_s:.1f} s (compile included).",
              "`wall_s` per run includes the compilation of its structure unless the persistent cache held it.", ""]
    lines += ["Figures: `fig2_circle_poses.png`, `fig3_circle_errors.png`, `fig4_lines_poses.png`, `fig5_lines_errors.png`;"
              " each run's own folder holds `summary.json`, `trajectory.npz`, `pose.png`, `error.png`.", ""]
    return "\n".join(lines)


def reproduce(out: Path, quick: bool = False, config_dir: Path | None = None, progress: bool = True,
              programs: ProgramCache | None = None, workers: int | None = None) -> dict:
    """Run the eight paper runs, write their outputs, the paper-style figures, ``results.json``
    and ``results.md`` into ``out``.  Every config is validated before anything runs.

    Every run runs on its own program, so the results equal ``execute`` of each config to the
    last bit (:func:`~hyriso_jax.batch.share_programs` would run them on four programs, but
    agrees only to rounding: see there).  ``workers`` runs execute side by side
    (:func:`~hyriso_jax.runner.execute_each`; None: one per CPU core); the outputs are written
    from the calling thread as they finish, and the numbers do not depend on ``workers``.
    ``programs``: a :class:`~hyriso_jax.programs.ProgramCache` for the traced programs."""
    runs = load_paper_runs(config_dir, quick)  # raises before any output is written
    each = execute_each(runs, programs, workers)  # (so does a bad workers); the outputs are written here
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    metrics, arrays = {}, {}
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(runs), desc="paper runs", unit="run")
    try:
        for name, res in each:
            rc = runs[name]
            arrays[name] = trajectory_arrays(res, rc.scenario)
            save_run(out / name, res, rc.scenario, arrays[name])
            metrics[name] = res.metrics
            if bar is not None:
                bar.set_postfix_str(f"{name}: {res.metrics['status_name']}, {res.wall_s:.1f}s")
                bar.update()
    finally:
        each.close()
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - t0
    metrics = {n: metrics[n] for n in runs}  # in the runs' order, whichever finished first
    claims = judge_claims(metrics)
    kinds = runs["circle_adaptive"].scenario.plant.structure.kinds
    o = runs["lines_adaptive"].scenario.obstacles
    obst = (np.asarray(o.centers), np.asarray(o.r), np.asarray(o.R))
    circle = [n for n in RUN_NAMES if n.startswith("circle")]
    lines_ = [n for n in RUN_NAMES if n.startswith("lines")]
    save_pose_grid(out / "fig2_circle_poses.png", {n: arrays[n] for n in circle}, kinds)
    save_error_figure(out / "fig3_circle_errors.png", {n: arrays[n] for n in circle}, "circle: tracking error")
    save_pose_grid(out / "fig4_lines_poses.png", {n: arrays[n] for n in lines_}, kinds, obst)
    save_error_figure(out / "fig5_lines_errors.png", {n: arrays[n] for n in lines_}, "line segments: tracking error")
    payload = {n: to_jsonable({k: v for k, v in m.items()}) for n, m in metrics.items()}
    atomic_write_text(out / "results.json", json.dumps(payload, indent=2))
    atomic_write_text(out / "claims.json", json.dumps([dataclasses.asdict(c) for c in claims], indent=2))
    atomic_write_text(out / "results.md", results_markdown(metrics, claims, quick, wall))
    return {"metrics": metrics, "claims": claims, "wall_s": wall}
