"""Tune the adaptive controller on the paper's circle (with and without the tip disturbance) and on
the line task with the obstacle subtask, and the robust controller on the circle's transient;
summarise before/after.

    python experiments/tune_gains.py [--out tuning] [--only NAME ...] [--steps N]

Each job is ``hyriso tune configs/tuning/NAME.toml --out OUT/NAME`` (the same library call), so
an interrupted experiment resumes from each job's last checkpoint when run again.  Writes
``OUT/SUMMARY.md`` with the training and held-out numbers of every job.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# The shipped tuning jobs (configs/tuning/): the robust one on its own implicit solver with
# forward-mode gradients, and one job over three scenarios at once.
JOBS = ("circle_adaptive", "circle_adaptive_disturbed", "circle_robust", "lines_adaptive_subtask", "multi_task_adaptive")


def _fmt(x, spec=".4g"):
    try:
        return format(float(x), spec)
    except (TypeError, ValueError):
        return str(x)


def summary_markdown(results: dict[str, dict], wall_s: float) -> str:
    lines = ["# Gain tuning through the solve", "",
             f"{len(results)} jobs, {wall_s:.0f} s of wall time (compile included). Training loss on the "
             "training batch; held-out: the same objective and a sweep on samples of another seed.", "",
             "| job | steps | training loss: initial → best | held-out loss: initial → tuned | held-out RMS error p50: initial → tuned [m] | tuned better (paired RMS) | gains: initial → tuned |",
             "|---|---|---|---|---|---|---|"]
    for name, s in results.items():
        ev = s.get("evaluation") or {}
        p50 = lambda lab: (ev.get(f"{lab}_sweep", {}).get("rms_error") or {}).get("p50", float("nan"))  # noqa: E731
        gains = "; ".join(f"{k}: {_fmt(_first(s['initial_gains'][k]))} → {_fmt(_first(v))}" for k, v in s["best_gains"].items())
        lines.append(
            f"| {name} | {s['steps']} | {_fmt(s['initial_loss'])} → {_fmt(s['best_loss'])} | "
            f"{_fmt(ev.get('initial_loss'))} → {_fmt(ev.get('tuned_loss'))} | {_fmt(p50('initial'))} → {_fmt(p50('tuned'))} | "
            f"{_fmt(ev.get('paired_rms_error', {}).get('fraction_tuned_better'), '.2f')} | {gains} |")
    lines += ["", "Diagonal gains show their first entry; every value is in each job's `summary.json` and "
              "`best_gains.toml` (`hyriso run` / `hyriso sweep` accept it directly)."]
    return "\n".join(lines) + "\n"


def _first(v):
    return v[0] if isinstance(v, list) else v


def main(argv: list[str] | None = None) -> int:
    from hyriso_jax.cli import _setup_jax

    _setup_jax()  # first, as the CLI does (before equinox is imported)
    from hyriso_jax.config import gains_toml, load_tune
    from hyriso_jax.runner import atomic_write_text, to_jsonable
    from hyriso_jax.tune import run_tuning

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("tuning"))
    ap.add_argument("--only", nargs="*", choices=JOBS, help="run only these jobs")
    ap.add_argument("--steps", type=int, help="override every job's number of steps")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    jobs = args.only or JOBS
    cfgs = {j: load_tune(ROOT / "configs" / "tuning" / f"{j}.toml") for j in jobs}  # validate all first
    t0 = time.perf_counter()
    results = {}
    for j, cfg in cfgs.items():
        results[j] = run_tuning(cfg, args.out / j, steps=args.steps, progress=not args.no_progress, write_gains=gains_toml)
        print(f"{j}: loss {results[j]['initial_loss']:.4g} -> {results[j]['best_loss']:.4g}", flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out / "SUMMARY.md", summary_markdown(results, time.perf_counter() - t0))
    atomic_write_text(args.out / "summary.json", json.dumps(to_jsonable(results), indent=2))
    print(f"wrote {args.out}/SUMMARY.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
