"""The multi-process batch path (``jax.distributed``, SPMD): two processes on localhost joined
with gloo collectives, one CPU device each, run ``batch_metrics`` over both, and their gathered
results equal, bit for bit, those of one process with two CPU devices (the same shards)."""

import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
from cluster_cases import write_sweep

ROOT = Path(__file__).resolve().parent
CHECK = str(ROOT / "_distributed_check.py")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def test_two_processes_with_gloo_equal_one_process(tmp_path):
    sweep = str(write_sweep(tmp_path))
    env = dict(os.environ, PYTHONPATH=str(ROOT.parent), JAX_PLATFORMS="cpu")
    one = subprocess.run([sys.executable, CHECK, "one", str(tmp_path / "one.npz"), sweep], env=env,
                         capture_output=True, text=True, timeout=600)
    assert one.returncode == 0, one.stderr[-3000:]
    port = str(_free_port())
    procs = [subprocess.Popen([sys.executable, CHECK, "two", str(tmp_path / "two.npz"), sweep, str(i), port], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for i in range(2)]
    for p in procs:
        _, err = p.communicate(timeout=600)
        assert p.returncode == 0, err[-3000:]
    a, b = np.load(tmp_path / "one.npz"), np.load(tmp_path / "two.npz")
    assert sorted(a) == sorted(b) and "adaptive/rms_error" in a
    np.testing.assert_array_equal(a["index"], np.arange(4))
    for k in a:
        assert np.array_equal(a[k], b[k], equal_nan=True), k
