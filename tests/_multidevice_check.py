"""Helper of tests/test_batch.py, run in subprocesses (started by that module).

``devices`` mode, with 4 forced CPU devices::

    XLA_FLAGS=--xla_force_host_platform_device_count=4 JAX_ENABLE_X64=1 \
        python tests/_multidevice_check.py devices OUT.npz HORIZON N_SAVE

asserts ``len(jax.devices()) == 4`` and writes to OUT.npz the flattened ``batch_metrics`` of
samples 0..7 with ``n_devices=1`` (keys ``dev1/...``) and with ``n_devices=4`` (keys
``dev4/...``), both computed in this one process.  If the 4-device call raises, its error is
saved as ``dev4_error`` (so that the single-device half is still checked).

``sweep`` mode (the default single device)::

    python tests/_multidevice_check.py sweep SWEEP_DIR SAMPLES CHUNK HORIZON N_SAVE PROGRAMS

runs ``run_sweep`` with chunk CHUNK over SAMPLES samples into SWEEP_DIR (chunk-size test), with
its chunk program kept in the ProgramCache folder PROGRAMS: first one chunk, then the rest with
a new cache object and tracing made to fail (set EQX_ON_ERROR=nan, so that the program can be
exported).

Both build the tests' small sweep: configs/sweeps/circle_pm20.toml, adaptive controller only,
horizon HORIZON with N_SAVE save points.
"""

import sys

import jax

jax.config.update("jax_enable_x64", True)

import traceback  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

import hyriso_jax.batch  # noqa: E402
import hyriso_jax.config  # noqa: E402
import hyriso_jax.runner  # noqa: E402
import hyriso_jax.sweep  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def make_cfg(samples, chunk, horizon, n_save):
    cfg = hyriso_jax.config.load_sweep(ROOT / "configs/sweeps/circle_pm20.toml", samples=samples, chunk=chunk)
    cfg.run = hyriso_jax.runner.with_horizon(cfg.run, horizon, n_save)
    cfg.controllers = {"adaptive": cfg.controllers["adaptive"]}
    return cfg


def flatten(res: dict) -> dict:
    """{"index": .., "params": .., name: {metric: ..}} -> {"index": .., "name/metric": ..}."""
    flat = {}
    for k, v in res.items():
        if isinstance(v, dict):
            flat.update({f"{k}/{m}": np.asarray(x) for m, x in v.items()})
        else:
            flat[k] = np.asarray(v)
    return flat


def devices(out_npz, horizon, n_save):
    n_dev = len(jax.devices())
    assert n_dev == 4, f"expected 4 forced CPU devices, got {jax.devices()}"
    cfg = make_cfg(8, 8, horizon, n_save)
    idx = np.arange(8)
    arrays = {"n_devices": np.asarray(n_dev)}
    for nd in (1, 4):
        try:
            res = hyriso_jax.batch.batch_metrics(cfg.run.scenario, cfg.controllers, cfg.model, cfg.seed, idx,
                                                 cfg.run.solver, n_devices=nd)
        except Exception:  # noqa: BLE001 - reported by the test
            if nd == 1:
                raise
            arrays["dev4_error"] = np.asarray(traceback.format_exc(limit=4))
            continue
        arrays.update({f"dev{nd}/{k}": v for k, v in flatten(res).items()})
    np.savez(out_npz, **arrays)


def sweep(sweep_dir, samples, chunk, horizon, n_save, programs):
    """The sweep through a ProgramCache in ``programs``: one chunk, then the rest with a new cache
    object (a later process would have one), under which tracing the batch raises."""
    from hyriso_jax.programs import ProgramCache

    cfg = make_cfg(samples, chunk, horizon, n_save)
    hyriso_jax.sweep.run_sweep(cfg, sweep_dir, progress=False, max_chunks=1, programs=ProgramCache(programs))

    def traced(*args, **kwargs):
        raise AssertionError("the batch was traced again: the program cache did not supply it")

    jax.clear_caches()  # so that only the file can supply the program without tracing
    hyriso_jax.batch._one_sample = traced
    hyriso_jax.sweep.run_sweep(cfg, sweep_dir, progress=False, programs=ProgramCache(programs))


if __name__ == "__main__":
    mode, a = sys.argv[1], sys.argv[2:]
    if mode == "devices":
        devices(a[0], float(a[1]), int(a[2]))
    elif mode == "sweep":
        sweep(a[0], int(a[1]), int(a[2]), float(a[3]), int(a[4]), a[5])
    else:
        raise SystemExit(f"unknown mode {mode!r}")
