"""mkdocs hook: the committed reproduction-study report's figures, served beside the study page.

``docs/study.md`` includes ``benchmarks/reproduction_study_n1000/REPORT.md`` (pymdownx.snippets),
whose images are relative (``fig_claims.png``); this hook adds those figures to the site under
the same names next to the page, read from the report's folder, so nothing is copied into docs/.
"""

from __future__ import annotations

from pathlib import Path

from mkdocs.structure.files import File

ROOT = Path(__file__).resolve().parents[2]
REPORT_DIR = ROOT / "benchmarks" / "reproduction_study_n1000"


def on_files(files, config):
    for png in sorted(REPORT_DIR.glob("fig_*.png")):
        files.append(File.generated(config, png.name, abs_src_path=str(png)))
    return files
