"""Batches of sampled plants (``hyriso_jax.batch``) and the sweep's per-sample results.

Cost control: one small sweep (configs/sweeps/circle_pm20.toml, adaptive controller only,
horizon 1 s, 21 save points) and ONE chunk size B = 4 in this process, so ``batch_metrics``
compiles once; the single "hyriso run" solves compile once more.  The 4-device check (and the
chunk-8 sweep used for the chunk-size test) runs in a subprocess that is started when this module
starts, so that its two compilations overlap with the ones here.

Chunk-size choice: 16 samples, chunk 4 (this process, 1 device) against chunk 8 (the subprocess:
a chunk of 8 sharded over 4 forced CPU devices) and a batch of 8 on one device (also the
subprocess): 64 samples with chunks 8 / 32 would add two more compilations of ~50 s each.
"""

import jax

jax.config.update("jax_enable_x64", True)

import json  # noqa: E402
import os  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from conftest import assert_same_results  # noqa: E402

import hyriso_jax.batch  # noqa: E402
import hyriso_jax.config  # noqa: E402
import hyriso_jax.controllers  # noqa: E402
import hyriso_jax.runner  # noqa: E402
import hyriso_jax.sweep  # noqa: E402
import hyriso_jax.uncertainty  # noqa: E402
from hyriso_jax.metrics import status_name  # noqa: E402
from hyriso_jax.parameters import theta  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SWEEP_TOML = ROOT / "configs" / "sweeps" / "circle_pm20.toml"
HELPER = Path(__file__).resolve().parent / "_multidevice_check.py"
N, B, HORIZON, N_SAVE = 16, 4, 1.0, 21
B_SUB = 8  # the subprocess's chunk / batch size
FLOAT_KEYS = ("rms_error", "final_error", "effort", "min_singular_value_J", "t_end", "theta_error_norm")


def make_cfg(samples=N, chunk=B, seed=None, layout="vmap"):
    """The sweep of this module: vmapped (``auto`` would run a chunk of 4 sequentially, which the
    4-device subprocess and ``test_sequential_*`` run)."""
    cfg = hyriso_jax.config.load_sweep(SWEEP_TOML, samples=samples, chunk=chunk, seed=seed, layout=layout)
    cfg.run = hyriso_jax.runner.with_horizon(cfg.run, HORIZON, N_SAVE)
    cfg.controllers = {"adaptive": cfg.controllers["adaptive"]}
    return cfg


def single_solve(cfg, i, model=None, name="adaptive"):
    """Sample i solved alone, the way ``hyriso run`` / ``hyriso run-sample`` solve it."""
    model = cfg.model if model is None else model
    sc = model.sample_scenario(hyriso_jax.uncertainty.sample_key(cfg.seed, i), cfg.run.scenario)
    sc = eqx.tree_at(lambda s: s.controller, sc, cfg.controllers[name])
    res = hyriso_jax.runner.execute(hyriso_jax.runner.RunConfig(f"sample{i}", sc, cfg.run.solver, "test"))
    return sc, res.metrics


# ---------------------------------------------------------------------------------------------
# fixtures
# ---------------------------------------------------------------------------------------------
def _start(args, log, extra_env):
    env = dict(os.environ, JAX_ENABLE_X64="1", JAX_PLATFORMS="cpu", HYRISO_CACHE_DIR="off", **extra_env)
    with log.open("w") as fh:
        return subprocess.Popen([sys.executable, str(HELPER), *map(str, args)], env=env, stdout=fh,
                                stderr=subprocess.STDOUT, cwd=str(ROOT))


@pytest.fixture(scope="module", autouse=True)
def helpers(tmp_path_factory):
    """Start both helper subprocesses at once (they compile while the other tests run): the
    4-device check, and a single-device sweep with chunk 8."""
    d = tmp_path_factory.mktemp("helpers")
    flags = (os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=4").strip()
    info = {
        "devices": {"out": d / "devices.npz", "log": d / "devices.log"},
        "sweep": {"dir": d / "sweep_chunk8", "log": d / "sweep.log", "programs": d / "programs"},
    }
    info["devices"]["proc"] = _start(["devices", info["devices"]["out"], HORIZON, N_SAVE], info["devices"]["log"],
                                     {"XLA_FLAGS": flags})
    # the sweep as `hyriso sweep` runs it: equinox's checks in "nan" mode, the persistent
    # compilation cache on, and the chunk program through a ProgramCache
    cache_env = {"EQX_ON_ERROR": "nan", "JAX_COMPILATION_CACHE_DIR": str(d / "xla_cache"),
                 "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0", "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES": "0"}
    info["sweep"]["proc"] = _start(["sweep", info["sweep"]["dir"], N, B_SUB, HORIZON, N_SAVE, info["sweep"]["programs"]],
                                   info["sweep"]["log"], cache_env)
    yield info
    for h in info.values():  # only the processes started here
        if h["proc"].poll() is None:
            h["proc"].kill()
            h["proc"].wait()


def wait_helper(h):
    rc = h["proc"].wait(timeout=1200)
    assert rc == 0, f"helper subprocess failed (rc {rc}):\n{h['log'].read_text()[-4000:]}"


def device_results(helpers):
    wait_helper(helpers["devices"])
    with np.load(helpers["devices"]["out"]) as z:
        sub = {k: z[k] for k in z.files}
    assert int(sub["n_devices"]) == 4
    split = {nd: {k[5:]: v for k, v in sub.items() if k.startswith(f"dev{nd}/")} for nd in (1, 4)}
    return split[1], split[4], (str(sub["dev4_error"]) if "dev4_error" in sub else None)


@pytest.fixture(scope="module")
def cfg():
    return make_cfg()


@pytest.fixture(scope="module")
def sweep16(cfg, tmp_path_factory):
    d = tmp_path_factory.mktemp("sweep_chunk4")
    summary = hyriso_jax.sweep.run_sweep(cfg, d, progress=False)
    return {"dir": d, "summary": summary, "r": hyriso_jax.sweep.load_results(d)}


# ---------------------------------------------------------------------------------------------
# no retrace (first in the module, so that in a fresh process it sees the one compilation)
# ---------------------------------------------------------------------------------------------
def test_no_retrace_for_new_seeds_indices_gains_and_model_values(cfg, monkeypatch):
    traced = {"n": 0}
    original = hyriso_jax.batch._one_sample

    def counting(*args, **kwargs):  # runs only while _batch_sharded is being traced
        traced["n"] += 1
        return original(*args, **kwargs)

    monkeypatch.setattr(hyriso_jax.batch, "_one_sample", counting)
    events = []
    recording = {"on": False}

    def listener(name, *args, **kwargs):
        if recording["on"] and ("compile" in name or "trace" in name):
            events.append((name, args[0] if args else None))

    jax.monitoring.register_event_duration_secs_listener(listener)
    try:
        ctrl = cfg.controllers["adaptive"]
        r0 = hyriso_jax.batch.batch_metrics(cfg.run.scenario, {"adaptive": ctrl}, cfg.model, cfg.seed,
                                            np.arange(4), cfg.run.solver)
        n_first = traced["n"]
        assert n_first <= 1  # traced once (fresh process) or already compiled by an earlier test

        ctrl2 = eqx.tree_at(lambda c: (c.lam, c.ks), ctrl, (ctrl.lam * 1.5, ctrl.ks * 2.0))
        model2 = eqx.tree_at(lambda m: m.a, cfg.model, cfg.model.a * 0.5)
        nominal2 = eqx.tree_at(lambda s: s.q0, cfg.run.scenario, cfg.run.scenario.q0 + 0.01)
        idx3 = jnp.array([100, 3, 50, 9])
        jax.block_until_ready((ctrl2, model2, nominal2, idx3))
        recording["on"] = True  # from here on, only batch_metrics runs
        r1 = hyriso_jax.batch.batch_metrics(cfg.run.scenario, {"adaptive": ctrl}, cfg.model, cfg.seed + 1,
                                            np.array([4, 5, 6, 7]), cfg.run.solver)
        r2 = hyriso_jax.batch.batch_metrics(cfg.run.scenario, {"adaptive": ctrl2}, cfg.model, cfg.seed,
                                            np.arange(4), cfg.run.solver)
        r3 = hyriso_jax.batch.batch_metrics(nominal2, {"adaptive": ctrl}, model2, 12345, idx3,
                                            cfg.run.solver)
        jax.block_until_ready((r1, r2, r3))
        recording["on"] = False
        assert traced["n"] == n_first, "batch_metrics retraced for new numeric values"
        assert events == [], f"compilation events during calls that should hit the cache: {events}"

        # the listener does see a trace/compile (so the empty list above means something)
        recording["on"] = True
        jax.block_until_ready(jax.jit(lambda x: jnp.sin(x) * 3.0 + 0.25)(jnp.ones(7)))
        recording["on"] = False
        assert events, "the monitoring listener saw no compilation of a fresh jit"
    finally:
        jax.monitoring.unregister_event_duration_listener(listener)

    # ... and the new values were really used, not stale constants of the first call
    key = hyriso_jax.uncertainty.sample_key
    for res, model, seed, idx, nominal in ((r1, cfg.model, cfg.seed + 1, [4, 5, 6, 7], cfg.run.scenario),
                                           (r3, model2, 12345, [100, 3, 50, 9], nominal2)):
        for row, i in enumerate(idx):
            plant = model.sample_scenario(key(seed, i), nominal).plant
            expect = np.concatenate([plant.lengths, plant.values, plant.gains])
            np.testing.assert_allclose(np.asarray(res["params"][row]), expect, rtol=1e-15, atol=0)
        np.testing.assert_array_equal(np.asarray(res["index"]), np.asarray(idx))
    assert not np.allclose(r2["adaptive"]["rms_error"], r0["adaptive"]["rms_error"], rtol=1e-6)
    np.testing.assert_array_equal(r2["params"], r0["params"])  # same samples, other gains


# ---------------------------------------------------------------------------------------------
# batch == single solves
# ---------------------------------------------------------------------------------------------
def test_sweep_samples_equal_single_solves(cfg, sweep16):
    r = sweep16["r"]
    np.testing.assert_array_equal(r["index"], np.arange(N))
    ctrl = cfg.controllers["adaptive"]
    for i in (0, 6, 13):
        sc, m = single_solve(cfg, i)
        np.testing.assert_allclose(r["params"][i], np.concatenate([sc.plant.lengths, sc.plant.values, sc.plant.gains]),
                                   rtol=1e-15, atol=0)
        assert m["status"] == 0
        assert r["adaptive/status"][i] == m["status"]
        for k in ("rms_error", "final_error", "effort", "min_singular_value_J", "t_end"):
            np.testing.assert_allclose(r[f"adaptive/{k}"][i], m[k], rtol=1e-10, atol=1e-13, err_msg=f"sample {i}: {k}")
        assert r["adaptive/n_steps"][i] == m["n_steps"]
        np.testing.assert_allclose(r["adaptive/theta_error_norm"][i],
                                   np.linalg.norm(np.asarray(ctrl.theta0) - np.asarray(theta(sc.plant))), rtol=1e-12)
        # bound (11) is a metric of the robust law only (RobustController.sample_metrics), which
        # this sweep does not run: checked on the sample's true Θ₂ directly
        robust = hyriso_jax.controllers.RobustController(sc.plant, theta0=np.asarray(ctrl.theta0))
        rm = robust.sample_metrics(theta(sc.plant))
        np.testing.assert_allclose(float(rm["theta_error_norm"]), r["adaptive/theta_error_norm"][i], rtol=1e-12)
        assert bool(rm["bound_holds"]) == (r["adaptive/theta_error_norm"][i] <= float(robust.rho))
    assert "adaptive/bound_holds" not in r
    # the samples really are different plants with different outcomes
    assert np.unique(r["adaptive/rms_error"]).size == N
    assert np.all(np.ptp(r["params"][:, 4:], axis=0) > 0)


# ---------------------------------------------------------------------------------------------
# chunk size and device count
# ---------------------------------------------------------------------------------------------
def _result_keys(r):
    return [k for k in r if k == "params" or k == "index" or k.startswith("adaptive/")]


def test_results_independent_of_device_count(sweep16, helpers):
    """batch_metrics of samples 0..7 with n_devices=4 and n_devices=1 in one process with 4
    forced CPU devices, and against this process's single-device chunk-4 sweep."""
    dev1, dev4, dev4_error = device_results(helpers)
    r = sweep16["r"]
    # the single-device half in the 4-device process equals this process's results
    np.testing.assert_array_equal(dev1["index"], np.arange(8))
    assert set(_result_keys(r)) == set(dev1) and "adaptive/status" in dev1
    assert_same_results(dev1, r, dev1.keys(), rows_b=slice(0, 8))
    assert dev4_error is None, f"batch_metrics(..., n_devices=4) raised:\n{dev4_error}"
    assert set(dev4) == set(dev1)
    np.testing.assert_array_equal(dev4["index"], np.arange(8))
    assert_same_results(dev4, dev1, dev1.keys())  # 4 devices vs 1 device, same process
    assert_same_results(dev4, r, dev1.keys(), rows_b=slice(0, 8))


def test_results_independent_of_chunk_size(sweep16, helpers):
    """16 samples: a sweep with chunk 4 (here) vs chunk 8 (subprocess), and a batch of 8 on one
    device (the 4-device subprocess, n_devices=1) vs chunks of 4.  The chunk-8 sweep runs as
    ``hyriso sweep`` does, through a ProgramCache: it stops after one chunk and resumes with a
    new cache object, which must run the exported program from its file without tracing (the
    helper makes tracing raise)."""
    wait_helper(helpers["sweep"])
    assert len(list(helpers["sweep"]["programs"].glob("*.jaxexport"))) == 1
    r4 = sweep16["r"]
    d8 = helpers["sweep"]["dir"]
    r8 = hyriso_jax.sweep.load_results(d8)
    assert len(list((sweep16["dir"] / "chunks").glob("chunk_*.npz"))) == N // B
    assert len(list((d8 / "chunks").glob("chunk_*.npz"))) == N // B_SUB
    np.testing.assert_array_equal(r8["index"], np.arange(N))
    assert set(r8) == set(r4)
    assert_same_results(r8, r4, r4.keys())
    dev1, _, _ = device_results(helpers)
    assert_same_results(dev1, r4, dev1.keys(), rows_b=slice(0, 8))
    # the summaries agree too (everything but the wall time)
    s8 = json.loads((d8 / "summary.json").read_text())
    s4 = json.loads((sweep16["dir"] / "summary.json").read_text())
    s8.pop("wall_s"), s4.pop("wall_s")
    assert_nested_close(s8, s4)


def test_large_batch_equals_small_chunks(cfg, sweep16):
    """A batch of ``_PER_LEAF_MIN_BATCH`` samples, where the closed loop's fusion barrier takes its
    one-kernel-per-value form (``hyriso_jax._unrolled.barrier``), against the chunk-4 sweep,
    where it takes the stacked form: the same per-sample results."""
    from hyriso_jax._unrolled import _PER_LEAF_MIN_BATCH

    big = hyriso_jax.batch.batch_metrics(cfg.run.scenario, cfg.controllers, cfg.model, cfg.seed,
                                         np.arange(_PER_LEAF_MIN_BATCH), cfg.run.solver)
    big = {k: np.asarray(v) for k, v in hyriso_jax.sweep._flatten(big).items()}
    assert_same_results(big, sweep16["r"], _result_keys(sweep16["r"]), rows_a=slice(0, N))


def test_sub_batches_equal_one_vmap(cfg, sweep16, monkeypatch):
    """A device's slice run as consecutive vmapped sub-batches (what a CPU does with wide
    batches, ``batch._CPU_SUB_BATCH``, set to 4 here, and with slices narrower than that but
    wider than ``batch._LOOP_KERNEL_BATCH``) gives the per-sample results of one vmap."""
    from hyriso_jax.batch import _sub_batch

    assert [_sub_batch(w) for w in (16, 32, 64, 96, 100, 127, 128, 256, 384, 192, 1024)] == [
        None, None, 32, 32, 25, None, None, 128, 128, 32, 128]  # 127 is prime; 192 → 6 × 32, not 2 × 96
    monkeypatch.setattr(hyriso_jax.batch, "_LOOP_KERNEL_BATCH", 1)  # no narrow parts: the wide rule alone
    monkeypatch.setattr(hyriso_jax.batch, "_CPU_SUB_BATCH", 4)
    monkeypatch.setattr(hyriso_jax.batch, "_SUB_BATCH_MIN", 4)
    assert [_sub_batch(w) for w in (4, 8, 10, 12, 9, 6)] == [None, 4, 1, 4, 1, 1]  # 9 → 3 × 3 is too narrow
    monkeypatch.setattr(hyriso_jax.batch, "_SUB_BATCH_MIN", 3)
    assert [_sub_batch(w) for w in (4, 8, 10, 12, 9, 6)] == [None, 4, 1, 4, 3, 3]
    monkeypatch.setattr(hyriso_jax.batch, "_LOOP_KERNEL_BATCH", 2)
    assert [_sub_batch(w) for w in (2, 3, 4, 6, 8, 10, 9)] == [None, None, None, 3, 4, 2, 3]
    monkeypatch.setattr(hyriso_jax.batch, "_LOOP_KERNEL_BATCH", 1)
    sub = hyriso_jax.batch.batch_metrics(cfg.run.scenario, cfg.controllers, cfg.model, cfg.seed, np.arange(12),
                                         cfg.run.solver, n_devices=1, layout="vmap")
    sub = {k: np.asarray(v) for k, v in hyriso_jax.sweep._flatten(sub).items()}
    assert_same_results(sub, sweep16["r"], _result_keys(sweep16["r"]), rows_b=slice(0, 12))
    with pytest.raises(ValueError, match="sub_batch: 5 does not divide"):
        hyriso_jax.batch.sharded_vmap(lambda i, ops: i, jnp.arange(8), (), 1, sub_batch=5)


def test_sequential_equal_one_vmap_and_do_not_depend_on_the_order(cfg, sweep16):
    """``layout="sequential"`` (each sample its own solve, one after the other): the per-sample results
    of the vmapped chunk-4 sweep (to rounding), and a sample's result is the same to the last bit
    wherever it sits in the batch."""
    def sequential(idx):
        res = hyriso_jax.batch.batch_metrics(cfg.run.scenario, cfg.controllers, cfg.model, cfg.seed, idx,
                                             cfg.run.solver, n_devices=1, layout="sequential")
        return {k: np.asarray(v) for k, v in hyriso_jax.sweep._flatten(res).items()}

    a, b = sequential(np.arange(4)), sequential(np.array([3, 2, 1, 0]))
    keys = _result_keys(sweep16["r"])
    assert_same_results(a, sweep16["r"], keys, rows_b=slice(0, 4))
    for k in keys:
        np.testing.assert_array_equal(b[k][::-1], a[k], err_msg=k)


def test_layout_auto_and_bad_layout(cfg):
    """``auto`` on a CPU: sequential when a controller runs on an implicit solver (the robust
    loop's ESDIRK5 under ``solver = "auto"``, i.e. ``SolverConfig.solver`` None) or the batch is narrower than ``_CPU_SUB_BATCH``, vmap
    otherwise; an unknown layout is named with the allowed ones before anything is traced."""
    import dataclasses

    from hyriso_jax.batch import _CPU_SUB_BATCH as wide
    from hyriso_jax.batch import resolve_layout
    from hyriso_jax.solvers import Rodas4, Tsit5

    full = hyriso_jax.config.load_sweep(SWEEP_TOML, chunk=wide)  # adaptive and robust
    solver, adaptive = full.run.solver, {"a": full.controllers["adaptive"]}
    assert solver.solver is None and full.layout == "auto"  # "auto": each controller's default solver
    assert resolve_layout("auto", full.controllers, solver, wide) == "sequential"
    assert resolve_layout("auto", adaptive, solver, wide) == "vmap"
    assert resolve_layout("auto", adaptive, solver, wide - 1) == "sequential"
    assert resolve_layout("auto", full.controllers, dataclasses.replace(solver, solver=Tsit5()), wide) == "vmap"
    assert resolve_layout("auto", adaptive, dataclasses.replace(solver, solver=Rodas4()), wide) == "sequential"
    assert resolve_layout("vmap", full.controllers, solver, 4) == "vmap"
    assert resolve_layout("sequential", adaptive, solver, 1024) == "sequential"
    assert hyriso_jax.sweep.resolved_layout(full) == "sequential"
    full.controllers = adaptive
    assert hyriso_jax.sweep.resolved_layout(full) == "vmap"
    with pytest.raises(ValueError, match=r"layout: expected one of \['auto', 'vmap', 'sequential'\], got 'rows'"):
        hyriso_jax.batch.batch_metrics(cfg.run.scenario, cfg.controllers, cfg.model, cfg.seed, np.arange(4),
                                       cfg.run.solver, layout="rows")


def assert_nested_close(a, b, path="summary", rtol=1e-12):
    """Equal JSON trees, numbers to rtol (chunks of 4 and 8 differ in the last bits of sums)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), path
        for k in a:
            assert_nested_close(a[k], b[k], f"{path}.{k}", rtol)
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            assert_nested_close(x, y, f"{path}[{i}]", rtol)
    elif isinstance(a, float) and not isinstance(a, bool):
        assert b == pytest.approx(a, rel=rtol, abs=1e-15), path
    else:
        assert a == b, path


# ---------------------------------------------------------------------------------------------
# failing samples
# ---------------------------------------------------------------------------------------------
N_FAIL = 6  # not a multiple of B: the last chunk is padded


@pytest.fixture(scope="module")
def fail_cfg():
    """Some plants absurd: the bending-actuator gain a2 ~ 0.1 (1 + 3 U(-1, 1)) is negative for
    about a third of the samples (set on the model's leaves, bypassing make_uncertainty's
    validation, so that the compiled batch is reused)."""
    cfg = make_cfg(samples=N_FAIL)
    k = cfg.model.names.index("a2")
    cfg.model = eqx.tree_at(lambda m: m.a, cfg.model, cfg.model.a.at[k].set(3.0))
    return cfg


@pytest.fixture(scope="module")
def fail_sweep(fail_cfg, tmp_path_factory):
    d = tmp_path_factory.mktemp("sweep_fail")
    summary = hyriso_jax.sweep.run_sweep(fail_cfg, d, progress=False)
    return {"dir": d, "summary": summary, "r": hyriso_jax.sweep.load_results(d)}


def test_failed_samples_reported_and_others_correct(fail_cfg, fail_sweep):
    r, summary = fail_sweep["r"], fail_sweep["summary"]
    np.testing.assert_array_equal(r["index"], np.arange(N_FAIL))
    status = r["adaptive/status"]
    failed = np.flatnonzero(status != 0)
    assert 0 < failed.size < N_FAIL, f"the test needs a mix of failed and successful samples, got {status}"
    a2 = r["params"][:, fail_cfg.model.names.index("a2")]
    np.testing.assert_array_equal(status != 0, a2 < 0)  # exactly the plants with a reversed actuator

    entry = summary["controllers"]["adaptive"]
    assert entry["failures"] == [{"index": int(i), "reason": status_name(status[i])} for i in failed]
    assert entry["n_failed"] == failed.size == summary["n_failed"]
    assert entry["failure_rate"] == pytest.approx(failed.size / N_FAIL)
    assert summary["n_samples"] == N_FAIL

    for i in range(N_FAIL):
        _, m = single_solve(fail_cfg, i, fail_cfg.model)
        assert m["status"] == status[i], f"sample {i}"
        assert (status_name(m["status"]) in [f["reason"] for f in entry["failures"] if f["index"] == i]) == (status[i] != 0)
        if status[i] == 0:
            for k in ("rms_error", "final_error", "effort", "t_end"):
                np.testing.assert_allclose(r[f"adaptive/{k}"][i], m[k], rtol=1e-10, atol=1e-13, err_msg=f"sample {i}: {k}")
            assert r["adaptive/n_steps"][i] == m["n_steps"]


def test_failed_samples_excluded_from_statistics(fail_sweep):
    r, summary = fail_sweep["r"], fail_sweep["summary"]
    ok = r["adaptive/status"] == 0
    stats = summary["controllers"]["adaptive"]["metrics"]
    for m in ("rms_error", "final_error", "effort", "n_steps", "theta_error_norm"):
        x = r[f"adaptive/{m}"][ok].astype(float)
        expect = {"mean": np.mean(x), "std": np.std(x), "p5": np.percentile(x, 5), "p50": np.percentile(x, 50),
                  "p95": np.percentile(x, 95), "max": np.max(x)}
        for k, v in expect.items():
            assert stats[m][k] == pytest.approx(v, rel=1e-12, abs=1e-15), f"{m}.{k}"
    # final_error is finite for the failed samples too: including them would change the mean
    fe = r["adaptive/final_error"]
    assert np.all(np.isfinite(fe)) and not np.isclose(np.mean(fe), np.mean(fe[ok]), rtol=1e-9)
    # theta_error_norm depends on the plant only, so it separates "only successes" from "all"
    te = r["adaptive/theta_error_norm"]
    assert stats["theta_error_norm"]["max"] == pytest.approx(np.max(te[ok]))
    assert summary["controllers"]["adaptive"]["collision_rate"] == 0.0  # no obstacles in this scenario


def test_failed_sample_metrics_cover_their_valid_part(fail_sweep):
    """metrics.py documents that a run stopped by a terminal event counts up to its end.  A
    sample stopped after t = 0.05 s still has a valid part [0, t_end], so its RMS error and
    effort must be finite (the statistics exclude it anyway; this is about the reported row)."""
    r = fail_sweep["r"]
    late = np.flatnonzero((r["adaptive/status"] != 0) & (r["adaptive/t_end"] > 0))
    assert late.size > 0, "no failed sample with a non-empty valid part"
    for m in ("rms_error", "effort"):
        bad = [int(i) for i in late if not np.isfinite(r[f"adaptive/{m}"][i])]
        assert not bad, (f"{m} is not finite for samples {bad} stopped at t_end = "
                         f"{r['adaptive/t_end'][bad].tolist()} (status {r['adaptive/status'][bad].tolist()})")


# ---------------------------------------------------------------------------------------------
# seeds beyond 32 bits
# ---------------------------------------------------------------------------------------------
def test_large_seed_rejected_by_config_or_supported_by_batch(cfg):
    big = 2**32 + 5
    try:
        big_cfg = hyriso_jax.config.load_sweep(SWEEP_TOML, samples=4, chunk=4, seed=big)
    except hyriso_jax.config.ConfigError as exc:
        assert "seed" in str(exc)
        return
    # accepted by the config: the batch must then sample exactly sample_key(seed, i)
    res = hyriso_jax.batch.batch_metrics(cfg.run.scenario, cfg.controllers, big_cfg.model, big_cfg.seed,
                                         np.arange(4), cfg.run.solver)
    for i in range(4):
        plant = big_cfg.model.sample_scenario(hyriso_jax.uncertainty.sample_key(big, i), cfg.run.scenario).plant
        np.testing.assert_allclose(np.asarray(res["params"][i]),
                                   np.concatenate([plant.lengths, plant.values, plant.gains]), rtol=1e-15)
