"""The scripts in examples/ run as a user would run them (a subprocess, from an empty folder
outside the checkout) in their short form (``--quick``), and print what they promise.

The processes are started together when the module's first test asks for them (each
compiles its own programs; the tuning one, a reverse-mode gradient through the adaptive loop,
takes longest), and each test waits for its own.
"""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
SCRIPTS = {
    "custom_robot": [],
    "sweep_api": ["--out", "sweep_out"],
    "tune_two_gains": ["--out", "tune_out"],
    "new_controller": [],
    "spatial_robot": [],
}
TIMEOUT = 1800  # seconds, per script (shared CPUs: the tuning compile alone takes minutes)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    env = dict(os.environ, PYTHONPATH=str(ROOT), HYRISO_CACHE_DIR="off", JAX_PLATFORMS="cpu")
    procs = {}
    for name, extra in SCRIPTS.items():
        cwd = tmp_path_factory.mktemp(name)  # empty: the shipped configs come from the package
        log = (cwd / "log.txt").open("w")
        procs[name] = (subprocess.Popen([sys.executable, str(EXAMPLES / f"{name}.py"), "--quick", *extra], cwd=cwd,
                                        env=env, stdout=log, stderr=subprocess.STDOUT, text=True), cwd, log)
    done = {}

    def result(name):
        if name not in done:
            proc, cwd, log = procs[name]
            try:
                rc = proc.wait(timeout=TIMEOUT)
            except subprocess.TimeoutExpired:
                proc.kill()
                rc = proc.wait()
            log.close()
            done[name] = (rc, (cwd / "log.txt").read_text(), cwd)
        return done[name]

    yield result
    for proc, _, log in procs.values():
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        log.close()


def _ok(runs, name):
    rc, out, cwd = runs(name)
    assert rc == 0, f"examples/{name}.py --quick exited {rc}:\n{out[-4000:]}"
    return out, cwd


def test_every_example_is_tested():
    assert {p.stem for p in EXAMPLES.glob("*.py")} == set(SCRIPTS)


def test_custom_robot_from_toml(runs):
    out, _ = _ok(runs, "custom_robot")
    assert "robot 'three_link_RRS': 3 links, α = 3 configuration variables, β = 11" in out  # describe()
    m = re.search(r"^status 0, rms error (\S+) m, final error (\S+) m over 1 s$", out, re.M)
    assert m, out[-2000:]
    assert float(m.group(1)) < 0.05 and float(m.group(2)) < 0.05  # it tracks the reachable circle


def test_sweep_through_the_api(runs):
    out, cwd = _ok(runs, "sweep_api")
    for name in ("adaptive", "robust"):
        m = re.search(rf"^{name}: failure rate (\S+) over 2 samples", out, re.M)
        assert m, out[-2000:]
        assert 0.0 <= float(m.group(1)) <= 1.0
    summary = json.loads((cwd / "sweep_out" / "summary.json").read_text())
    assert summary["n_samples"] == 2 and set(summary["controllers"]) == {"adaptive", "robust"}


def test_tuning_two_gains(runs):
    out, cwd = _ok(runs, "tune_two_gains")
    m = re.search(r"^training loss (\S+) -> (\S+) \(best step (\d+)\)$", out, re.M)
    assert m, out[-2000:]
    assert float(m.group(2)) <= float(m.group(1))
    for gain in ("lam", "gamma"):
        assert re.search(rf"^  {gain}: \S+ -> \S+$", out, re.M), out[-2000:]
    assert (cwd / "tune_out" / "history.csv").is_file()


def test_new_controller_class(runs):
    out, _ = _ok(runs, "new_controller")
    m = re.search(r"^TaskPD: status 0, rms error (\S+) m", out, re.M)
    assert m, out[-2000:]
    assert float(m.group(1)) < 0.1


def test_spatial_robot(runs):
    out, cwd = _ok(runs, "spatial_robot")
    assert "spatial robot 'spatial_2R2S': 4 links, α = 6 configuration variables, β = 11" in out  # describe()
    m = re.search(r"^planar special case: max \|M_spatial - M_planar\| = (\S+)$", out, re.M)
    assert m and float(m.group(1)) < 1e-12, out[-2000:]
    m = re.search(r"^free swing over 1 s: (\d+) steps, relative energy drift (\S+)$", out, re.M)
    assert m and int(m.group(1)) > 10 and float(m.group(2)) < 1e-8, out[-2000:]
    png = cwd / "spatial_poses.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
