"""Sweeps on a Dask cluster: every chunk of a sweep is one task (``pip install hyriso_jax[cluster]``).

:func:`run_sweep_on_cluster` runs the chunks that :func:`~hyriso_jax.sweep.run_sweep` would run,
with the same manifest, fingerprint, chunk files and summary, as tasks of a
``distributed.Client``.  What it guarantees:

- **The same folder as a one-process sweep.**  Each task writes its chunk into ``out``
  atomically, so ``out`` must be a folder every worker can write (a shared filesystem).  A chunk
  holds the same bytes whichever process computed it, provided that the processes compute alike:
  the same versions, float64 on (``worker_setup``), the same XLA flags and the same number of
  devices per process as the one-process sweep it is compared with (each worker of a
  ``LocalCluster`` has one CPU device; a one-process ``hyriso sweep`` makes one per core, so set
  ``HYRISO_CPU_DEVICES=1`` to compare bit for bit).
- **Faults.**  A worker killed mid-chunk leaves no partial chunk (the write is atomic); the
  scheduler runs its task again on another worker (Dask's own rescheduling of a lost worker's
  tasks), and a chunk computed twice is written twice with the same bytes.  If the client or the
  scheduler dies, running the same sweep again resumes from the chunks on disk, as a one-process
  sweep does.
- **Settings on the workers.**  A task first calls ``worker_setup`` (once per worker process and setup),
  before it unpickles the sweep: that is where float64, the XLA flags and the compilation cache
  are set (``hyriso sweep --workers/--scheduler`` passes the CLI's own settings).  A worker whose
  float64 setting differs from this process's refuses the task with an error saying so, rather
  than computing in another precision.

Importing this module imports neither Dask nor JAX; the functions import Dask when called and
raise :class:`ClusterError` with the install command if it is missing.
"""

from __future__ import annotations

import contextlib
import hashlib
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

_WORKER: dict[str, Any] = {"setups": set(), "configs": {}, "programs": {}}  # per worker process


class ClusterError(RuntimeError):
    """A cluster sweep cannot start: Dask is missing, or the cluster is not usable."""


def require_distributed():
    """The ``distributed`` module, or a :class:`ClusterError` naming the extra to install."""
    try:
        import distributed
    except ImportError:
        raise ClusterError("a sweep on a Dask cluster (--scheduler / --workers, or a [cluster] table) needs Dask's "
                           "distributed scheduler: pip install 'hyriso_jax[cluster]'") from None
    return distributed


def _chunk_task(setup: Callable[[], None] | None, setup_key: str, key: str, payload: bytes, x64: bool, out: str,
                start: int, stop: int, programs: str | None) -> int:
    """One chunk on a worker: the settings first (each distinct ``setup`` once per worker
    process), then the sweep (unpickled once per worker and sweep), then
    :func:`~hyriso_jax.sweep.compute_chunk` with one program cache per folder and worker."""
    if setup_key not in _WORKER["setups"]:
        if setup is not None:
            setup()
        _WORKER["setups"].add(setup_key)
    import jax

    mine = bool(jax.config.jax_enable_x64)
    if mine != x64:
        raise ClusterError(f"this worker computes with jax_enable_x64 = {mine}, the client built the sweep with "
                           f"jax_enable_x64 = {x64}: pass a worker_setup that sets jax_enable_x64 = {x64} "
                           "(hyriso sweep does)")
    cfg = _WORKER["configs"].get(key)
    if cfg is None:
        import cloudpickle

        cfg = _WORKER["configs"][key] = cloudpickle.loads(payload)
    from .programs import ProgramCache
    from .sweep import compute_chunk

    cache = None if programs is None else _WORKER["programs"].setdefault(programs, ProgramCache(programs))
    return compute_chunk(cfg, out, start, stop, cache)


def run_sweep_on_cluster(cfg, out: str | Path, client, progress: bool = True, report: bool = True,
                         programs: str | Path | None = None, upgrade: bool = False,
                         worker_setup: Callable[[], None] | None = None, retries: int = 2) -> dict:
    """Run (or resume) the sweep ``cfg`` (a :class:`~hyriso_jax.sweep.SweepConfig`) into ``out``
    with every chunk still to compute as a task of ``client`` (a ``distributed.Client``); returns
    the summary, as :func:`~hyriso_jax.sweep.run_sweep` does.

    ``programs``: a folder for the traced-program cache that every worker can read and write;
    ``worker_setup``: a picklable function each worker calls once before its first task (see the
    module docstring); ``retries``: how often a task that raised is tried again (a task lost with
    its worker is rescheduled by Dask regardless).  The progress bar counts finished chunks."""
    require_distributed()
    import cloudpickle
    import jax
    from distributed import as_completed

    from .sweep import fingerprint, finish_sweep, prepare_sweep

    out = Path(out).resolve()
    todo = prepare_sweep(cfg, out, upgrade)
    fp = fingerprint(cfg)
    payload = cloudpickle.dumps(cfg)
    key = hashlib.sha256(payload).hexdigest()[:16]
    setup_key = hashlib.sha256(cloudpickle.dumps(worker_setup)).hexdigest()[:16]
    where = hashlib.sha256(str(out).encode()).hexdigest()[:8]  # two folders of one sweep are two sets of tasks
    x64 = bool(jax.config.jax_enable_x64)
    t0 = time.perf_counter()
    bar = None
    if progress:
        from tqdm.auto import tqdm

        n_chunks = -(-cfg.samples // cfg.chunk)
        bar = tqdm(total=n_chunks, initial=n_chunks - len(todo), desc=cfg.name, unit="chunk")
    futures = [client.submit(_chunk_task, worker_setup, setup_key, key, payload, x64, str(out), s, e,
                             None if programs is None else str(Path(programs).resolve()),
                             key=f"hyriso-chunk-{fp[:16]}-{where}-{s:08d}-{e:08d}", pure=False, retries=retries)
               for s, e in todo]
    try:
        for fut in as_completed(futures):
            fut.result()  # a task's own error surfaces here; finished chunks stay on disk
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
        for fut in futures:
            fut.cancel()
    workers = len(client.scheduler_info().get("workers", {}))
    return finish_sweep(cfg, out, time.perf_counter() - t0, report, devices=workers)


@contextlib.contextmanager
def cluster_client(scheduler: str | None = None, workers: int | None = None):
    """A ``distributed.Client`` for a ``with`` block: connected to the scheduler at ``scheduler``,
    or to a new ``LocalCluster`` of ``workers`` single-threaded worker processes on this machine
    (closed with the block; an existing cluster is left running)."""
    distributed = require_distributed()
    if (scheduler is None) == (workers is None):
        raise ClusterError("cluster: give either a scheduler address or a number of workers, not both or neither")
    if scheduler is not None:
        if not (isinstance(scheduler, str) and scheduler.strip()):
            raise ClusterError(f"cluster.scheduler: expected an address such as 'tcp://host:8786', got {scheduler!r}")
        try:
            client = distributed.Client(scheduler, timeout=30)
        except (OSError, TimeoutError) as exc:
            raise ClusterError(f"cluster.scheduler: cannot reach the Dask scheduler at {scheduler!r}: {exc}") from None
        with client:
            yield client
        return
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ClusterError(f"cluster.workers: expected a whole number >= 1, got {workers!r}")
    with distributed.LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        yield client
