"""mkdocs hook: the performance page's tables, rendered from the benchmark records at build time.

A page containing ``<!-- benchmark-tables: PATH -->`` (or ``… PATH level=4 -->`` for the headings' level) (PATH relative to the repository root, a
JSON record written by ``experiments/benchmark.py``) gets that marker replaced by the record's
meta data and one table per section, so the page never holds hand-copied figures.  Plain Python
(json only): the build imports neither jax nor the package.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
_MARKER = re.compile(r"<!--\s*benchmark-tables:\s*(\S+)(?:\s+level=(\d))?\s*-->")


def _fmt(x, digits=3) -> str:
    if x is None:
        return ""
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, int):
        return f"{x:,}".replace(",", " ")
    if isinstance(x, float):
        if x == 0:
            return "0"
        if abs(x) >= 100:
            return f"{x:.0f}"
        if abs(x) < 1e-3:
            return f"{x:.2g}"
        return f"{x:.{digits}g}"
    return str(x)


def _table(header: list[str], rows: list[list]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(_fmt(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def _meta(meta: dict) -> str:
    parts = [f"**{meta.get('date', '?')}**", f"machine: {meta.get('machine', '?')}",
             f"devices: {', '.join(meta.get('devices', [])) or '?'}", f"jax {meta.get('jax', '?')}"]
    if meta.get("quick"):
        parts.append("quick mode")
    line = "; ".join(parts)
    if meta.get("xla_flags"):
        line += f"; `XLA_FLAGS={meta['xla_flags']}`"
    if meta.get("compiler_options"):
        line += f"; compile options `{meta['compiler_options']}`"
    return line


def _section_meta(rec: dict, section: str) -> str:
    m = rec.get("section_meta", {}).get(section) or rec.get("meta", {})
    return f"Measured {_meta(m)}."


def _model(rec) -> str:
    rows = [[r["function"], r["compile_s"], r["one_call_us"], r["vmap1024_per_state_us"]] for r in rec["model"]]
    return _table(["function", "compile [s]", "one jitted call [µs]", "vmapped ×1024 [µs/state]"], rows)


def _solvers(rec) -> str:
    rows = [[r["controller"], r["solver"], r["rtol"], r["steps"], r["rejected"], r["wall_s"], r["max_tip_deviation_m"],
             r["status"]] for r in rec["solvers"]]
    return _table(["controller", "solver", "rtol", "steps", "rejected", "wall [s]",
                   "max tip deviation from the reference solve [m]", "status"], rows)


def _batch(rec) -> str:
    parts = []
    for name, b in rec["batch"].items():
        head = (f"**{name}**: solver `{b.get('solver', '?')}`, layout `{b.get('layout', 'vmap')}`, rtol {b.get('rtol')}, "
                f"atol {b.get('atol')}, horizon {_fmt(b.get('horizon_s'))} s. ")
        if "lsoda_per_sample_s" in b:
            diff = ", ".join(_fmt(x) for x in b.get("lsoda_tip_difference_m", []))
            head += (f"SciPy LSODA: {_fmt(b['lsoda_per_sample_s'])} s/sample (fastest of {b.get('lsoda_repeat', 1)} "
                     f"solves per sample; tip difference to the JAX solve {diff} m). ")
        if "python_loop_per_sample_s" in b:
            head += f"Python loop of single solves: {_fmt(b['python_loop_per_sample_s'])} s/sample."
        rows = [[r["B"], r.get("layout", b.get("layout", "vmap")), r["wall_s"], r["samples_per_s"], r["per_sample_s"],
                 r.get("speedup_vs_lsoda"), r.get("speedup_vs_python_loop"),
                 f"{_fmt(round(r['mean_steps']))} / {_fmt(r['max_steps'])}", r.get("failed"), r["compile_plus_first_s"]]
                for r in b["rows"]]
        parts.append(head + "\n\n" + _table(
            ["B", "layout", "wall [s]", "samples/s", "s/sample", "× LSODA", "× Python loop", "mean / max steps",
             "failed", "compile + first call [s]"], rows))
    return "\n\n".join(parts)


def _tuning(rec) -> str:
    rows = [r for r in rec["tuning"] if r.get("mode") != "cli" and "timed_out_after_s" not in r]
    if rows and "ratio_to_value" not in rows[0] and "n_scalars" not in rows[0]:  # records before forward mode
        return _table(["mode", "B", "horizon [s]", "checkpoints", "compile + first [s]", "wall [s]", "× forward",
                       "peak RSS [MB]", "loss equals forward"],
                      [[r["mode"], r["B"], r["horizon_s"], r["checkpoints"], r["compile_plus_first_s"], r["wall_s"],
                        r.get("ratio_to_forward"), r["peak_rss_mb"], r.get("loss_matches_forward")] for r in rows])
    out = _table(["config", "B", "gains", "scalars", "mode", "compile + first [s]", "wall [s]", "× value", "peak RSS [MB]",
                  "× value RSS", "forward vs reverse"],
                 [[r["config"], r["B"], r["shape"], r["n_scalars"], r["mode"], r["compile_plus_first_s"], r["wall_s"],
                   r.get("ratio_to_value"), r["peak_rss_mb"], r.get("rss_ratio_to_value"),
                   r.get("max_rel_difference_to_reverse")] for r in rows])
    stopped = [r for r in rec["tuning"] if "timed_out_after_s" in r]
    if stopped:
        out += "\n\nStopped: " + "; ".join(f"{r['config']} B = {r['B']} {r['mode']} after {r['timed_out_after_s']:.0f} s"
                                          for r in stopped) + "."
    cli = [r for r in rec["tuning"] if r.get("mode") == "cli"]
    if cli:
        out += "\n\n`hyriso tune` end to end (new process, no compilation cache, held-out evaluation included):\n\n" + _table(
            ["config", "steps", "gradient", "devices", "wall [s]", "of it tuning [s]", "initial loss", "best loss"],
            [[r["config"], r["steps"], r["gradient"], r.get("devices"), r["wall_s"], r.get("tuning_wall_s"), r.get("initial_loss"),
              r.get("best_loss")] for r in cli])
    return out


def _compile_cache(rec) -> str:
    cc = rec["compile_cache"]
    rows = [[r["cache"], r["what"], r["import_and_load_s"], r["first_result_from_call_s"], r["first_result_from_start_s"]]
            for r in cc["rows"]]
    note = f"\n\n{cc['note']}." if cc.get("note") else ""
    return _table(["caches", "what", "imports + config [s]", "first result from the call [s]",
                   "first result from process start [s]"], rows) + note


_SECTIONS = {"model": ("Model (the paper's 2R2S robot)", _model),
             "solvers": ("Solvers on the closed loop (circle, one trajectory)", _solvers),
             "batch": ("Batches (the paper's circle, ±20 % plants)", _batch),
             "tuning": ("Tuning: the gradient against the objective's value", _tuning),
             "compile_cache": ("Start-up: compilation cache and program cache", _compile_cache)}


def render(path: Path, level: int = 3) -> str:
    path = (ROOT / path).resolve()
    rec = json.loads(path.read_text(encoding="utf-8"))
    out = [f"Record `{path.relative_to(ROOT)}`: {_meta(rec.get('meta', {}))}."]
    for key, (title, fn) in _SECTIONS.items():
        if key in rec:
            out += [f"{'#' * level} {title}", _section_meta(rec, key), fn(rec)]
    return "\n\n".join(out) + "\n"


def on_page_markdown(markdown: str, page, config, files):
    def sub(m):
        path = (ROOT / m.group(1)).resolve()
        if not path.is_file():
            raise FileNotFoundError(f"{page.file.src_path}: benchmark record {m.group(1)} not found")
        return render(path, int(m.group(2) or 3))

    return _MARKER.sub(sub, markdown)
