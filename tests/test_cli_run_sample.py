"""``hyriso run-sample SWEEP.toml INDEX`` (through the CLI, in a subprocess) reproduces the
sweep's own per-sample result for that index, and its summary.json agrees with its own saved
trajectory (RMS error recomputed in NumPy from trajectory.npz)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from hyriso_jax.sweep import load_results

ROOT = Path(__file__).resolve().parents[1]


def _configs(tmp: Path) -> Path:
    run = tmp / "run.toml"
    run.write_text(f'base = "{ROOT / "configs" / "paper" / "circle_adaptive.toml"}"\n'
                   'name = "run_sample_run"\nhorizon = 1.0\n\n[solver]\nn_save = 101\n')
    sweep = tmp / "sweep.toml"
    sweep.write_text(f'name = "run_sample"\nrun = "{run}"\nsamples = 2\nchunk = 2\nseed = 11\n\n'
                     '[controllers.adaptive]\nkind = "adaptive"\nlam = 18.0\nks = 1.0\ngamma = 2.75\ntheta0 = 0.05\n\n'
                     '[uncertainty]\ndefault = { dist = "uniform_rel", rel = 0.2 }\n')
    return sweep


def _hyriso(args, env):
    res = subprocess.run([sys.executable, "-m", "hyriso_jax.cli", *args], env=env, capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    return res


def test_run_sample_matches_sweep(tmp_path):
    cfg = _configs(tmp_path)
    env = dict(os.environ, HYRISO_CACHE_DIR=str(tmp_path / "cache"), PYTHONPATH=str(ROOT))
    _hyriso(["sweep", str(cfg), "--out", str(tmp_path / "sw"), "--no-progress"], env)
    r = load_results(tmp_path / "sw")
    np.testing.assert_array_equal(r["index"], [0, 1])
    # the two samples are different plants (otherwise the index would not matter)
    assert r["adaptive/rms_error"][0] != r["adaptive/rms_error"][1]
    for index in (1,):  # (one index: each run-sample process compiles its own program)
        out = tmp_path / f"sample{index}"
        _hyriso(["run-sample", str(cfg), str(index), "--out", str(out)], env)
        summary = json.loads((out / "adaptive" / "summary.json").read_text())
        m = summary["metrics"]
        assert m["status"] == 0
        for k in ("rms_error", "rms_error_after_transient", "final_error", "effort"):
            if isinstance(m[k], str):  # JSON-encoded nan / inf
                assert np.isnan(r[f"adaptive/{k}"][index]) == (m[k] == "nan")
                continue
            np.testing.assert_allclose(m[k], r[f"adaptive/{k}"][index], rtol=1e-9, err_msg=k)
        # summary.json against its own trajectory.npz, recomputed here (all points valid)
        z = np.load(out / "adaptive" / "trajectory.npz")
        t, e = z["t"], z["e"]
        en2 = np.sum(e**2, axis=1)
        rms = np.sqrt(np.sum(0.5 * (en2[1:] + en2[:-1]) * np.diff(t)) / (t[-1] - t[0]))
        np.testing.assert_allclose(m["rms_error"], rms, rtol=1e-12)
