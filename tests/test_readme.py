"""The README: a short front door whose library example runs as written."""

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def _block(heading: str, lang: str) -> str:
    section = README.split(f"## {heading}", 1)[1].split("\n## ", 1)[0]
    return re.search(rf"```{lang}\n(.*?)```", section, re.S).group(1)


def test_the_library_example_runs_and_tracks():
    code = _block("Library", "python")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    status, rms = out.stdout.split()[-2:]
    assert status == "success"
    assert 0 < float(rms) < 0.1  # the paper's adaptive circle tracks to a few centimetres


def test_the_first_screen_gives_two_commands():
    block = _block("hyriso_jax", "bash") if "## hyriso_jax" in README else re.search(r"```bash\n(.*?)```", README, re.S).group(1)
    commands = [line for line in block.splitlines() if line.strip() and not line.lstrip().startswith("#")]
    assert len(commands) == 2
    assert "hyriso reproduce" in commands[0] and "pip install -e ." in commands[0]
    assert "pytest" in commands[1]
    # the second command is the one CI runs
    ci = (ROOT / ".ci" / "run").read_text()
    assert commands[1].split("&& ")[-1] in ci


def test_the_readme_is_short():
    assert len(README.splitlines()) <= 150
