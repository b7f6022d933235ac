"""A real SIGKILL of a ``hyriso sweep`` process, resumed: the per-sample results equal an
uninterrupted run's bit for bit, and no temporary file is left among the chunks."""

import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from hyriso_jax.sweep import load_results

ROOT = Path(__file__).resolve().parents[1]
SAMPLES, CHUNK = 8, 2


def _write_configs(tmp: Path) -> Path:
    run = tmp / "run.toml"
    run.write_text(f'base = "{ROOT / "configs" / "paper" / "circle_adaptive.toml"}"\n'
                   'name = "kill_resume_run"\nhorizon = 1.0\n\n[solver]\nn_save = 101\n')
    sweep = tmp / "sweep.toml"
    sweep.write_text(f'name = "kill_resume"\nrun = "{run}"\nsamples = {SAMPLES}\nchunk = {CHUNK}\nseed = 3\n\n'
                     '[controllers.adaptive]\nkind = "adaptive"\nlam = 18.0\nks = 1.0\ngamma = 2.75\ntheta0 = 0.05\n\n'
                     '[uncertainty]\ndefault = { dist = "uniform_rel", rel = 0.2 }\n')
    return sweep


def _cmd(cfg, out):
    return [sys.executable, "-m", "hyriso_jax.cli", "sweep", str(cfg), "--out", str(out), "--no-progress"]


def _env(cache):
    env = dict(os.environ, HYRISO_CACHE_DIR=str(cache), PYTHONPATH=str(ROOT))
    return env


def _chunks(out: Path):
    d = out / "chunks"
    return sorted(p.name for p in d.iterdir()) if d.exists() else []


def test_sigkill_and_resume_is_bit_identical(tmp_path):
    cfg = _write_configs(tmp_path)
    cache = tmp_path / "cache"
    env = _env(cache)
    a, b = tmp_path / "A", tmp_path / "B"
    ref = subprocess.run(_cmd(cfg, a), env=env, capture_output=True, text=True, timeout=300)
    assert ref.returncode == 0, ref.stderr[-2000:]
    n_chunks = -(-SAMPLES // CHUNK)
    assert len([c for c in _chunks(a) if c.endswith(".npz")]) == n_chunks

    rng = random.Random(int(time.time()))
    killed, t_first, n_before = False, None, 0
    for _attempt in range(4):
        if b.exists():
            shutil.rmtree(b)
        t0 = time.monotonic()
        proc = subprocess.Popen(_cmd(cfg, b), env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        if t_first is None:
            # first attempt: kill once the first chunk file appears, plus a random extra delay
            while proc.poll() is None and time.monotonic() - t0 < 120:
                if any(c.endswith(".npz") for c in _chunks(b)):
                    t_first = time.monotonic() - t0
                    time.sleep(rng.uniform(0.0, 0.02))
                    break
                time.sleep(0.002)
        else:
            # the process ran to the end before the kill: kill earlier, at a random moment
            # around the time the first chunk appeared last time
            time.sleep(t_first * rng.uniform(0.6, 0.95))  # mid-compute, before the first chunk
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        n_before = len([c for c in _chunks(b) if c.startswith("chunk_") and c.endswith(".npz")])
        if proc.returncode == -signal.SIGKILL and n_before < n_chunks:
            killed = True
            break
    assert killed, "the sweep always finished before it could be killed"
    assert not (b / "summary.json").exists()  # really interrupted
    assert n_before < n_chunks

    res = subprocess.run(_cmd(cfg, b), env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    assert (b / "summary.json").exists()

    ra, rb = load_results(a), load_results(b)
    assert set(ra) == set(rb) and "adaptive/rms_error" in ra
    np.testing.assert_array_equal(ra["index"], np.arange(SAMPLES))
    for k in ra:
        np.testing.assert_array_equal(ra[k], rb[k], err_msg=k)
    assert np.all(ra["adaptive/status"] == 0)
    # the finished chunks only: no temporary or partial file left behind by the kill
    names = _chunks(b)
    assert sorted(names) == sorted(_chunks(a))
    assert not any(n.endswith(".tmp") or n.startswith(".") for n in names)
    for n in names:
        with np.load(b / "chunks" / n) as z:
            assert len(z["index"]) == CHUNK
