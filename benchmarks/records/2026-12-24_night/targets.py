"""The tuning section's value and forward rows (no reverse mode, which takes minutes per row) for
both shipped jobs at B = 16 and 64, on the current tree: `python
benchmarks/records/2026-12-24_night/targets.py` from the repository root writes targets.json
beside this file."""
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
sys.path.insert(0, str(ROOT / "experiments"))
import benchmark  # noqa: E402

rows = benchmark.bench_tuning([16, 64], None, ("circle_adaptive", "circle_robust"), modes=("value", "forward"))
(Path(__file__).parent / "targets.json").write_text(json.dumps(rows, indent=2))
