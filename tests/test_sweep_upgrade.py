"""Sweep folders begun by an earlier version (manifest version 2, older metric names, layout
"lanes") are refused with a message that says what to do, and resume with ``upgrade=True`` to the
same results as a fresh sweep."""

import jax

jax.config.update("jax_enable_x64", True)

import json  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from hyriso_jax.config import load_run  # noqa: E402
from hyriso_jax.runner import with_horizon  # noqa: E402
from hyriso_jax.sweep import SweepConfig, SweepError, load_results, run_sweep  # noqa: E402
from hyriso_jax.uncertainty import make_uncertainty  # noqa: E402


def _cfg(seed=0):
    rc = with_horizon(load_run("configs/paper/circle_adaptive.toml"), 0.5, 51)
    model = make_uncertainty(rc.scenario.plant, default={"dist": "uniform_rel", "rel": 0.2})
    return SweepConfig("legacy", rc, {"adaptive": rc.scenario.controller}, model, samples=4, chunk=2, seed=seed,
                       raw={"what": "test"})


def _make_legacy(out):
    """Turn a folder of today's version into what version 2 wrote."""
    man = json.loads((out / "manifest.json").read_text())
    assert man["layout"] == "sequential"
    man.update(version=2, fingerprint="0" * 64, layout="lanes")
    (out / "manifest.json").write_text(json.dumps(man))
    for f in (out / "chunks").glob("*.npz"):
        data = dict(np.load(f))
        data = {k.replace("_after_transient", "_after_4s"): v for k, v in data.items()}
        np.savez(f, **data)


def test_a_legacy_folder_is_refused_with_the_fix_then_upgraded(tmp_path):
    old, fresh = tmp_path / "old", tmp_path / "fresh"
    run_sweep(_cfg(), old, progress=False, max_chunks=1, report=False)
    _make_legacy(old)
    assert "adaptive/rms_error_after_4s" in dict(np.load(next((old / "chunks").glob("*.npz"))))
    with pytest.raises(SweepError, match=r"earlier version.*manifest version 2.*--upgrade"):
        run_sweep(_cfg(), old, progress=False, report=False)
    summary = run_sweep(_cfg(), old, progress=False, report=False, upgrade=True)
    assert summary["n_samples"] == 4
    man = json.loads((old / "manifest.json").read_text())
    assert man["version"] == 3 and man["upgraded_from"]["version"] == 2
    run_sweep(_cfg(), fresh, progress=False, report=False)
    a, b = load_results(old), load_results(fresh)
    assert set(a) == set(b) and "adaptive/rms_error_after_transient" in a  # old names read as today's
    for k in b:
        np.testing.assert_array_equal(a[k], b[k])
    run_sweep(_cfg(), old, progress=False, report=False)  # re-stamped: resumes without upgrade now


def test_a_legacy_folder_of_another_sweep_is_refused_even_with_upgrade(tmp_path):
    run_sweep(_cfg(seed=0), tmp_path, progress=False, max_chunks=1, report=False)
    _make_legacy(tmp_path)
    with pytest.raises(SweepError, match="holds a different sweep"):
        run_sweep(_cfg(seed=1), tmp_path, progress=False, report=False, upgrade=True)


def test_a_resumed_sweep_removes_what_a_killed_write_left(tmp_path):
    run_sweep(_cfg(), tmp_path, progress=False, max_chunks=1, report=False)
    stale = tmp_path / "chunks" / ".chunk_00000002_00000004.npz.k1ll3d.tmp"  # as atomic_write_bytes names it
    stale.write_bytes(b"half a chunk")
    run_sweep(_cfg(), tmp_path, progress=False, report=False)
    assert not stale.exists()
    assert sorted(p.name for p in (tmp_path / "chunks").iterdir()) == [
        "chunk_00000000_00000002.npz", "chunk_00000002_00000004.npz"]
