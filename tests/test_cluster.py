"""Sweeps on a real Dask ``LocalCluster`` of two worker processes (``hyriso_jax.cluster``).

- A sweep on the cluster writes the same chunk files, byte for byte, as a one-process
  ``hyriso sweep`` of the same config, although one worker is killed with SIGKILL while it runs a
  chunk (its task runs again; no partial or extra chunk is left).
- ``hyriso sweep --workers 2`` killed with SIGKILL (client, scheduler and workers: its whole
  process group) after its first chunk, and run again, completes the sweep with the same bytes.
- Without Dask, the option fails with the install command, before anything is written; a bad
  ``[cluster]`` table names its field.
"""

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from cluster_cases import write_sweep

pytest.importorskip("distributed")

ROOT = Path(__file__).resolve().parents[1]


def _env(**kw):
    return dict(os.environ, PYTHONPATH=str(ROOT), HYRISO_CACHE_DIR="off", JAX_PLATFORMS="cpu", **kw)


def _hyriso(*args):
    return [sys.executable, "-c", "import sys; from hyriso_jax.cli import main; sys.exit(main())", *args]


def _chunks(out: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted((out / "chunks").glob("*"))}


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> dict[str, bytes]:
    """The chunk files of a one-process ``hyriso sweep`` (one device, as each worker has)."""
    cfg = write_sweep(tmp_path_factory.mktemp("ref"))
    res = subprocess.run(_hyriso("sweep", str(cfg), "--out", str(cfg.parent / "out"), "--no-progress"),
                         env=_env(HYRISO_CPU_DEVICES="1"), capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    chunks = _chunks(cfg.parent / "out")
    assert len(chunks) == 4
    return chunks


def test_a_killed_worker_loses_nothing_and_the_chunks_equal_one_process(reference, tmp_path, monkeypatch):
    import functools

    from hyriso_jax.cli import _worker_setup
    from hyriso_jax.cluster import cluster_client, run_sweep_on_cluster
    from hyriso_jax.config import load_sweep

    cfg = load_sweep(write_sweep(tmp_path))
    out = tmp_path / "out"
    for k, v in _env().items():  # the workers are spawned with this process's environment
        monkeypatch.setenv(k, v)
    with cluster_client(workers=2) as client:
        pids = client.run(os.getpid)
        assert len(pids) == 2
        box = {}
        worker = threading.Thread(target=lambda: box.update(summary=run_sweep_on_cluster(
            cfg, out, client, progress=False, worker_setup=functools.partial(_worker_setup, None))))
        worker.start()
        victim = sorted(pids)[0]
        deadline = time.monotonic() + 120
        while not client.processing().get(victim) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert client.processing().get(victim), "the worker never got a chunk"
        time.sleep(1.0)  # inside its first chunk (tracing and compiling take seconds)
        assert not (out / "chunks").exists() or len(list((out / "chunks").glob("*.npz"))) < 4
        os.kill(pids[victim], signal.SIGKILL)
        worker.join(timeout=600)
        assert not worker.is_alive()
    assert box["summary"]["n_samples"] == 8
    assert _chunks(out) == reference  # no partial, duplicate or temporary file, and the same bytes


def test_cli_client_killed_then_resumed(reference, tmp_path):
    cfg = write_sweep(tmp_path)
    out = tmp_path / "out"
    cmd = _hyriso("sweep", str(cfg), "--out", str(out), "--workers", "2", "--no-progress")
    proc = subprocess.Popen(cmd, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    deadline = time.monotonic() + 300
    first = lambda: (out / "chunks").is_dir() and any((out / "chunks").glob("*.npz"))  # noqa: E731
    while time.monotonic() < deadline and proc.poll() is None and not first():
        time.sleep(0.05)
    assert proc.poll() is None, "the sweep ended before it could be killed"
    os.killpg(proc.pid, signal.SIGKILL)  # the client, its scheduler and its workers
    proc.wait(timeout=60)
    done = len(list((out / "chunks").glob("*.npz")))
    assert 1 <= done < 4, done
    res = subprocess.run(cmd, env=_env(), capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "wrote" in res.stdout
    assert _chunks(out) == reference


def test_without_dask_the_option_names_the_extra(tmp_path, monkeypatch, capsys):
    from hyriso_jax.cli import main

    cfg = write_sweep(tmp_path)
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    assert main(["sweep", str(cfg), "--out", str(tmp_path / "out"), "--workers", "2"]) == 2
    assert "pip install 'hyriso_jax[cluster]'" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("flag, message", [(["--workers", "0"], "--workers: expected a whole number >= 1"),
                                           (["--scheduler", " "], "--scheduler: expected an address")])
def test_bad_cluster_flags(tmp_path, flag, message):
    from hyriso_jax.cli import main

    with pytest.raises(SystemExit, match=message):
        main(["sweep", str(write_sweep(tmp_path)), "--out", str(tmp_path / "out"), *flag])
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("table, field", [
    ("[cluster]\nworkers = 0", "cluster.workers"),
    ("[cluster]\nworkers = 2\nscheduler = \"tcp://localhost:8786\"", "cluster: give one of"),
    ("[cluster]\nscheduler = 3", "cluster.scheduler"),
    ("[cluster]\nnodes = 3", "cluster: unknown key"),
])
def test_bad_cluster_table(tmp_path, table, field):
    from hyriso_jax.config import ConfigError, load_sweep

    with pytest.raises(ConfigError, match=field):
        load_sweep(write_sweep(tmp_path, extra=table))


def test_cluster_table_is_read_and_not_fingerprinted(tmp_path):
    from hyriso_jax.config import load_sweep
    from hyriso_jax.sweep import fingerprint

    a = load_sweep(write_sweep(tmp_path / "a", extra="[cluster]\nworkers = 3"))
    b = load_sweep(write_sweep(tmp_path / "b"))
    assert a.cluster == {"workers": 3} and b.cluster is None
    assert fingerprint(a) == fingerprint(b)
