"""Monte-Carlo sweeps (``hyriso_jax.sweep``, ``hyriso sweep``): resumption, refusal of a
different sweep, summary.json / report.md, and the command line.

Cost control: the resumption tests share one small sweep (configs/sweeps/circle_pm20.toml,
adaptive controller only, horizon 1 s, 21 save points, chunk B = 4), so ``batch_metrics``
compiles once (shared with tests/test_batch.py in the same session); refusals use
``max_chunks=0`` (the manifest check runs, nothing is computed).  The summary / report / CLI
tests share ONE tiny two-controller sweep run through ``hyriso_jax.cli.main`` (4 samples,
horizon 0.5 s; 21 save points rather than 11 so that its solver config matches the other
tests').
"""

import jax

jax.config.update("jax_enable_x64", True)

import contextlib  # noqa: E402
import dataclasses  # noqa: E402
import io  # noqa: E402
import json  # noqa: E402
import re  # noqa: E402
from pathlib import Path  # noqa: E402

import equinox as eqx  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from conftest import assert_same_results  # noqa: E402

import hyriso_jax.cli  # noqa: E402
import hyriso_jax.config  # noqa: E402
import hyriso_jax.runner  # noqa: E402
import hyriso_jax.sweep  # noqa: E402
from hyriso_jax.sweep import SweepError, load_results, run_sweep  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SWEEP_TOML = ROOT / "configs" / "sweeps" / "circle_pm20.toml"
CIRCLE_RUN = ROOT / "configs" / "paper" / "circle_adaptive.toml"
CIRCLE_BASE = ROOT / "configs" / "paper" / "_circle.toml"
ADAPTIVE_TABLE = """
[controller]
kind = "adaptive"
lam = 18.0
ks = 1.0
gamma = 2.75
rho = 8.0
eps = 0.1
theta0 = 0.05
"""
ROBOT_TOML = ROOT / "configs" / "robots" / "paper_2R2S.toml"
N, B, HORIZON, N_SAVE = 12, 4, 1.0, 21
STAT_KEYS = ("mean", "std", "p5", "p50", "p95", "max")


def make_cfg(path=SWEEP_TOML, samples=N, chunk=B, seed=None):
    cfg = hyriso_jax.config.load_sweep(path, samples=samples, chunk=chunk, seed=seed)
    cfg.run = hyriso_jax.runner.with_horizon(cfg.run, HORIZON, N_SAVE)
    cfg.controllers = {"adaptive": cfg.controllers["adaptive"]}
    return cfg


def strict_json(path):
    """summary.json must be standard JSON (no NaN / Infinity tokens)."""

    def bad(token):
        raise AssertionError(f"{path}: non-standard JSON constant {token}")

    return json.loads(Path(path).read_text(), parse_constant=bad)


def without_wall(summary):
    return {k: v for k, v in summary.items() if k != "wall_s"}


def chunk_state(d):
    return {p.name: (p.stat().st_mtime_ns, p.stat().st_size) for p in sorted((Path(d) / "chunks").glob("chunk_*.npz"))}


@pytest.fixture(scope="module")
def cfg():
    return make_cfg()


@pytest.fixture(scope="module")
def full(cfg, tmp_path_factory):
    """The uninterrupted sweep."""
    d = tmp_path_factory.mktemp("full")
    summary = run_sweep(cfg, d, progress=False)
    return d, summary


# ---------------------------------------------------------------------------------------------
# resumption
# ---------------------------------------------------------------------------------------------
def test_uninterrupted_sweep_has_every_sample_once(full):
    d, summary = full
    r = load_results(d)
    np.testing.assert_array_equal(r["index"], np.arange(N))
    assert len(chunk_state(d)) == -(-N // B)
    assert summary["n_samples"] == N
    assert without_wall(strict_json(d / "summary.json")) == without_wall(json.loads(json.dumps(hyriso_jax.runner.to_jsonable(summary))))


def test_resume_after_interrupt_and_kill_mid_write(cfg, full, tmp_path):
    d = tmp_path / "resumed"
    part = run_sweep(cfg, d, progress=False, max_chunks=1)  # "killed" after one chunk
    assert part == {"complete": False, "chunks_done": 1}
    assert len(chunk_state(d)) == 1 and not (d / "summary.json").exists()
    # kill -9 during the atomic write of the next chunk leaves its temporary file behind
    stray = d / "chunks" / ".chunk_00000004_00000008.npz.x1y2z3.tmp"
    stray.write_bytes(b"PK\x03\x04 truncated npz")
    part = run_sweep(cfg, d, progress=False, max_chunks=1)
    assert part == {"complete": False, "chunks_done": 2}
    summary = run_sweep(cfg, d, progress=False)  # the same command again: completes
    assert summary["n_samples"] == N

    r, r_full = load_results(d), load_results(full[0])
    np.testing.assert_array_equal(np.sort(r["index"]), np.arange(N))
    assert np.all(np.bincount(r["index"], minlength=N) == 1)
    assert set(r) == set(r_full)
    for k in r_full:
        np.testing.assert_array_equal(r[k], r_full[k], err_msg=k)
    assert without_wall(strict_json(d / "summary.json")) == without_wall(strict_json(full[0] / "summary.json"))
    timing = json.loads((d / "timing.json").read_text())
    assert timing["sessions"] == 3 and timing["wall_s"] > 0
    assert strict_json(d / "summary.json")["wall_s"] == pytest.approx(timing["wall_s"])


def test_rerun_of_complete_sweep_recomputes_nothing(cfg, full, monkeypatch):
    d, _ = full
    before = chunk_state(d)
    summary_before = without_wall(strict_json(d / "summary.json"))
    manifest = (d / "manifest.json").read_text()

    def no_compute(*args, **kwargs):
        raise AssertionError("a complete sweep computed a chunk again")

    monkeypatch.setattr(hyriso_jax.sweep, "batch_metrics", no_compute)
    summary = run_sweep(cfg, d, progress=False)
    assert chunk_state(d) == before
    assert without_wall(strict_json(d / "summary.json")) == summary_before
    assert summary["n_samples"] == N
    assert (d / "manifest.json").read_text() == manifest


def test_sweep_in_which_every_sample_fails_still_reports(tmp_path):
    """A nominal plant with a reversed bending actuator (a2 < 0, a leaf, so the compiled batch
    is reused): every sample runs away.  The sweep must still finish with its summary and
    report, listing every sample as failed."""
    cfg = make_cfg(samples=B)
    plant = cfg.run.scenario.plant
    k = plant.structure.group_names.index("a2")
    sc = eqx.tree_at(lambda s: s.plant.gains, cfg.run.scenario, plant.gains.at[k].set(-plant.gains[k]))
    cfg.run = dataclasses.replace(cfg.run, scenario=sc)  # RunConfig is frozen
    d = tmp_path / "all_failed"
    summary = run_sweep(cfg, d, progress=False)
    r = load_results(d)
    assert np.all(r["adaptive/status"] != 0)
    e = summary["controllers"]["adaptive"]
    assert e["n_failed"] == B and e["failure_rate"] == 1.0 and summary["n_failed"] == B
    assert [f["index"] for f in e["failures"]] == list(range(B))
    assert (d / "summary.json").is_file() and (d / "report.md").is_file()


# ---------------------------------------------------------------------------------------------
# a different sweep in the same folder
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("change", [{"seed": 1}, {"samples": N + 4}, {"samples": N - 4}, {"chunk": 8}],
                         ids=["seed", "more-samples", "fewer-samples", "chunk"])
def test_changed_seed_samples_or_chunk_refused(full, change):
    d, _ = full
    before, manifest = chunk_state(d), (d / "manifest.json").read_text()
    other = make_cfg(**change)
    with pytest.raises(SweepError, match="different sweep") as exc:
        run_sweep(other, d, progress=False, max_chunks=0)
    assert str(d) in str(exc.value)
    assert chunk_state(d) == before and (d / "manifest.json").read_text() == manifest


def _sweep_text(run=str(CIRCLE_RUN), rel="0.2", lam="18.0", comment=""):
    return f"""{comment}
name = "refusal_test"
run = "{run}"
samples = {N}
chunk = {B}
seed = 0

[controllers.adaptive]
kind = "adaptive"
lam = {lam}
ks = 1.0
gamma = 2.75
theta0 = 0.05

[uncertainty]
default = {{ dist = "uniform_rel", rel = {rel} }}
"""


def test_changed_toml_refused_and_comment_only_change_accepted(tmp_path):
    p, d = tmp_path / "sweep.toml", tmp_path / "out"
    p.write_text(_sweep_text())
    assert run_sweep(hyriso_jax.config.load_sweep(p), d, progress=False, max_chunks=0)["complete"] is False
    manifest = (d / "manifest.json").read_text()
    # same content, other comments: the same sweep
    p.write_text(_sweep_text(comment="# a note that changes nothing"))
    assert run_sweep(hyriso_jax.config.load_sweep(p), d, progress=False, max_chunks=0)["complete"] is False
    for text in (_sweep_text(rel="0.25"), _sweep_text(lam="20.0")):
        p.write_text(text)
        with pytest.raises(SweepError, match="different sweep"):
            run_sweep(hyriso_jax.config.load_sweep(p), d, progress=False, max_chunks=0)
    assert (d / "manifest.json").read_text() == manifest


def _run_text(extra=""):
    """A run config in another folder, on the paper's circle base (which has no base itself)."""
    return f'base = "{CIRCLE_BASE}"\n{extra}\n{ADAPTIVE_TABLE}'


def test_changed_run_config_refused(tmp_path):
    run, p, d = tmp_path / "run.toml", tmp_path / "sweep.toml", tmp_path / "out"
    run.write_text(_run_text("horizon = 0.5"))
    p.write_text(_sweep_text(run="run.toml"))
    run_sweep(hyriso_jax.config.load_sweep(p), d, progress=False, max_chunks=0)
    run.write_text(_run_text("horizon = 0.6"))
    with pytest.raises(SweepError, match="different sweep"):
        run_sweep(hyriso_jax.config.load_sweep(p), d, progress=False, max_chunks=0)


def test_changed_robot_file_refused(tmp_path):
    """The run config names a robot TOML; editing that file changes every result, so the old
    folder must be refused like any other config change."""
    robot, run, p, d = tmp_path / "robot.toml", tmp_path / "run.toml", tmp_path / "sweep.toml", tmp_path / "out"
    text = ROBOT_TOML.read_text()
    robot.write_text(text)
    run.write_text(_run_text('robot = "robot.toml"'))
    p.write_text(_sweep_text(run="run.toml"))
    cfg1 = hyriso_jax.config.load_sweep(p)
    run_sweep(cfg1, d, progress=False, max_chunks=0)
    assert "mass = 0.3\n" in text
    robot.write_text(text.replace("mass = 0.3\n", "mass = 0.6\n", 1))
    cfg2 = hyriso_jax.config.load_sweep(p)
    assert not np.array_equal(cfg1.run.scenario.plant.values, cfg2.run.scenario.plant.values)
    with pytest.raises(SweepError, match="different sweep"):
        run_sweep(cfg2, d, progress=False, max_chunks=0)


def test_run_config_extending_a_paper_run_from_another_folder(tmp_path):
    """``base`` is resolved relative to the file that names it (read_run_toml's docstring),
    so a run config outside configs/paper may extend circle_adaptive.toml, whose own base
    "_circle.toml" lies next to it."""
    run, p = tmp_path / "run.toml", tmp_path / "sweep.toml"
    run.write_text(f'base = "{CIRCLE_RUN}"\nhorizon = 0.5\n')
    p.write_text(_sweep_text(run="run.toml"))
    cfg = hyriso_jax.config.load_sweep(p)
    paper = hyriso_jax.config.load_run(CIRCLE_RUN)
    assert float(cfg.run.scenario.t1) == 0.5
    assert cfg.run.solver == paper.solver  # from _circle.toml, two bases up
    np.testing.assert_array_equal(np.asarray(cfg.run.scenario.q0), np.asarray(paper.scenario.q0))


def test_changed_python_level_config_refused(tmp_path):
    d = tmp_path / "out"
    run_sweep(make_cfg(), d, progress=False, max_chunks=0)
    other = make_cfg()
    other.run = hyriso_jax.runner.with_horizon(other.run, 0.5, N_SAVE)
    with pytest.raises(SweepError, match="different sweep"):
        run_sweep(other, d, progress=False, max_chunks=0)


def test_changed_meaning_of_auto_solver_refused(tmp_path, monkeypatch):
    """The results depend on the solver "auto" (``SolverConfig.solver`` None) resolves to, the
    controller's ``default_solver``, so a library whose choice for a controller changed must not
    resume an old folder; a solver given explicitly is hashed as given."""
    import diffrax

    from hyriso_jax.controllers import AdaptiveController
    from hyriso_jax.solvers import Tsit5

    d, d_named = tmp_path / "auto", tmp_path / "named"
    cfg = make_cfg()
    assert cfg.run.solver.solver is None
    named = make_cfg()
    named.run = dataclasses.replace(named.run, solver=dataclasses.replace(named.run.solver, solver=Tsit5()))
    assert named.run.solver == hyriso_jax.config.solver_config("tsit5", **{
        f.name: getattr(cfg.run.solver, f.name) for f in dataclasses.fields(cfg.run.solver) if f.name != "solver"})
    run_sweep(cfg, d, progress=False, max_chunks=0)
    run_sweep(named, d_named, progress=False, max_chunks=0)
    assert json.loads((d / "manifest.json").read_text())["solvers"] == {"adaptive": "tsit5"}
    assert json.loads((d_named / "manifest.json").read_text())["solvers"] == {"adaptive": "tsit5"}
    monkeypatch.setattr(AdaptiveController, "default_solver", lambda self, rtol, atol: diffrax.Dopri5())
    assert hyriso_jax.sweep.resolved_solvers(make_cfg()) == {"adaptive": "dopri5"}
    with pytest.raises(SweepError, match="different sweep"):
        run_sweep(make_cfg(), d, progress=False, max_chunks=0)
    assert run_sweep(named, d_named, progress=False, max_chunks=0)["complete"] is False  # accepted


def test_layout_in_the_fingerprint(tmp_path):
    """Sequential and vmap agree only to rounding, so a folder begun in one layout refuses the
    other; ``auto`` and the layout it stands for are the same sweep.  A folder from before
    layouts (an older manifest version, vmap, no layout in its manifest) is refused in the
    sequential layout as a different sweep, and in vmap with the hint to resume it with
    ``--upgrade`` (this version cannot recompute an older fingerprint)."""
    cfg = lambda layout: _with_layout(make_cfg(), layout)  # noqa: E731
    d = tmp_path / "out"
    run_sweep(cfg("auto"), d, progress=False, max_chunks=0)
    assert json.loads((d / "manifest.json").read_text())["layout"] == "sequential"  # chunk 4 on a CPU
    assert run_sweep(cfg("sequential"), d, progress=False, max_chunks=0)["complete"] is False  # the same sweep
    with pytest.raises(SweepError, match="different sweep") as exc:
        run_sweep(cfg("vmap"), d, progress=False, max_chunks=0)
    assert "--upgrade" not in str(exc.value)
    old = tmp_path / "old"
    run_sweep(cfg("vmap"), old, progress=False, max_chunks=0)
    man = json.loads((old / "manifest.json").read_text())
    del man["layout"]  # as written before layouts existed
    man["version"], man["fingerprint"] = 2, "0" * 64  # by an earlier version
    (old / "manifest.json").write_text(json.dumps(man))
    with pytest.raises(SweepError, match="different sweep"):
        run_sweep(cfg("auto"), old, progress=False, max_chunks=0)
    with pytest.raises(SweepError, match="--upgrade"):
        run_sweep(cfg("vmap"), old, progress=False, max_chunks=0)
    assert run_sweep(cfg("vmap"), old, progress=False, max_chunks=0, upgrade=True)["complete"] is False
    assert run_sweep(cfg("vmap"), old, progress=False, max_chunks=0)["complete"] is False  # re-stamped


def test_older_manifest_version_needs_upgrade_and_old_names_are_read(full, tmp_path):
    """MANIFEST_VERSION 3: a folder begun by an earlier version whose manifest records the same
    sweep (its layout under the old name "lanes" too) is refused with the hint to use
    ``--upgrade``, and resumed with it; a record that differs is a different sweep.  Chunk files
    with the metric names of before version 3 load under today's names."""
    assert hyriso_jax.sweep.MANIFEST_VERSION == 3
    d = tmp_path / "v2"
    run_sweep(make_cfg(), d, progress=False, max_chunks=0)  # auto: sequential on a CPU
    man = json.loads((d / "manifest.json").read_text())
    assert man["version"] == 3 and man["layout"] == "sequential"
    old = dict(man, version=2, fingerprint="0" * 64, layout="lanes")
    (d / "manifest.json").write_text(json.dumps(old))
    with pytest.raises(SweepError, match="--upgrade") as exc:
        run_sweep(make_cfg(), d, progress=False, max_chunks=0)
    assert "manifest version 2" in str(exc.value)
    with pytest.raises(SweepError, match="different sweep"):
        run_sweep(make_cfg(seed=1), d, progress=False, max_chunks=0, upgrade=True)
    assert json.loads((d / "manifest.json").read_text()) == old  # untouched by the refusals
    assert run_sweep(make_cfg(), d, progress=False, max_chunks=0, upgrade=True)["complete"] is False
    new = json.loads((d / "manifest.json").read_text())
    assert new["version"] == 3 and new["fingerprint"] == man["fingerprint"] and new["upgraded_from"] == old
    # a chunk written with the old metric names
    chunk = sorted((full[0] / "chunks").glob("chunk_*.npz"))[0]
    with np.load(chunk) as z:
        arrays = {k: z[k] for k in z.files}
    renamed = {"rms_error_after_transient": "rms_error_after_4s", "max_error_after_transient": "max_error_after_4s",
               "final_controller_state": "final_theta_hat"}
    assert all(f"adaptive/{k}" in arrays for k in renamed)
    legacy = {f"adaptive/{renamed[k[9:]]}" if k[9:] in renamed else k: v for k, v in arrays.items()}
    (d / "chunks").mkdir(exist_ok=True)
    np.savez(d / "chunks" / chunk.name, **legacy)
    r = load_results(d)
    assert set(r) == set(arrays)
    for k in arrays:
        np.testing.assert_array_equal(r[k], arrays[k], err_msg=k)


def test_folder_from_before_the_whole_body_metrics_loads_and_aggregates(cfg, full, tmp_path):
    """Chunk files without the whole-body metrics (written before they existed) load: the
    metrics are absent, or NaN on the samples of such chunks if other chunks hold them (a folder
    resumed after); the summary's body_collision_rate is then NaN, and the report is written."""
    body = ("adaptive/min_body_distance", "adaptive/min_body_clearance", "adaptive/body_collided")
    chunks = sorted((full[0] / "chunks").glob("chunk_*.npz"))
    new = load_results(full[0])
    assert all(k in new for k in body)
    for strip in (chunks, chunks[:1]):
        d = tmp_path / f"strip{len(strip)}"
        (d / "chunks").mkdir(parents=True)
        (d / "manifest.json").write_text((full[0] / "manifest.json").read_text())
        for c in chunks:
            with np.load(c) as z:
                arrays = {k: z[k] for k in z.files if not (c in strip and k.startswith("adaptive/") and "body" in k)}
            np.savez(d / "chunks" / c.name, **arrays)
        r = load_results(d)
        np.testing.assert_array_equal(r["adaptive/rms_error"], new["adaptive/rms_error"])
        s = hyriso_jax.sweep.aggregate(d, cfg)
        assert np.isnan(s["controllers"]["adaptive"]["body_collision_rate"])
        assert s["controllers"]["adaptive"]["collision_rate"] == pytest.approx(0.0)
        if len(strip) == len(chunks):
            assert not any(k in r for k in body)
        else:
            n_old = len(np.load(strip[0])["index"])
            for k in body:
                x = r[k]
                assert x.dtype == float and np.isnan(x[:n_old]).all(), k
                np.testing.assert_array_equal(x[n_old:], new[k][n_old:].astype(float))
        hyriso_jax.sweep.write_report(d, s)
        assert "| adaptive |" in (d / "report.md").read_text()


def test_lanes_is_the_old_name_of_sequential(tmp_path):
    """A sweep file with layout = "lanes" still loads, with a FutureWarning, as "sequential"."""
    p = tmp_path / "sweep.toml"
    p.write_text('layout = "lanes"\n' + _sweep_text())
    with pytest.warns(FutureWarning, match="sequential"):
        cfg = hyriso_jax.config.load_sweep(p)
    assert cfg.layout == "sequential" and cfg.raw["layout"] == "sequential"


def _with_layout(cfg, layout):
    cfg.layout = layout
    return cfg


# ---------------------------------------------------------------------------------------------
# the command line, a two-controller sweep, summary.json and report.md
# ---------------------------------------------------------------------------------------------
CLI_SAMPLES = 4


def _cli_files(d: Path):
    run = d / "short_run.toml"
    run.write_text(_run_text('name = "circle_short"\nhorizon = 0.5\n\n[solver]\nn_save = ' + str(N_SAVE)))
    sweep = d / "tiny_sweep.toml"
    text = SWEEP_TOML.read_text()
    text = re.sub(r'(?m)^run = .*$', 'run = "short_run.toml"', text)
    text = re.sub(r'(?m)^name = .*$', 'name = "tiny_two_controllers"', text)
    text = re.sub(r'(?m)^seed = .*$', 'seed = 3', text)
    assert 'run = "short_run.toml"' in text and "[controllers.robust]" in text and "seed = 3" in text
    sweep.write_text(text)
    return sweep


def _cli(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = hyriso_jax.cli.main(argv)
    return rc, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def cli_sweep(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    sweep = _cli_files(d)
    out = d / "out"
    argv = ["sweep", str(sweep), "--out", str(out), "--samples", str(CLI_SAMPLES), "--chunk", "4", "--no-progress"]
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("HYRISO_CACHE_DIR", "off")  # no persistent compilation cache from the tests
        rc, stdout, stderr = _cli(argv)
    return {"rc": rc, "stdout": stdout, "stderr": stderr, "out": out, "sweep": sweep, "argv": argv}


def test_cli_sweep_in_a_new_process_uses_one_device_per_core_with_the_same_results(cli_sweep, tmp_path):
    """``hyriso sweep`` makes each CPU core a device (here HYRISO_CPU_DEVICES=2, so the test does
    not depend on the machine); its per-sample results equal this process's single-device ones
    (same batch width per device).  The adaptive loop's to rounding; the robust loop on ESDIRK5
    only to about its tolerance: its effort moved by 2e-7 relative between one and two devices
    (3e-7 between chunk widths 2 and 4), rounding differences amplified by the switching law and
    the loose Newton test."""
    import os
    import subprocess
    import sys

    out = tmp_path / "out"
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    env.update(HYRISO_CPU_DEVICES="2", HYRISO_CACHE_DIR="off", JAX_PLATFORMS="cpu")
    argv = [sys.executable, "-m", "hyriso_jax.cli", "sweep", str(cli_sweep["sweep"]), "--out", str(out),
            "--samples", "8", "--chunk", "8", "--no-progress"]  # 4 per device, as wide as cli_sweep's chunks
    res = subprocess.run(argv, env=env, cwd=str(ROOT), capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr[-3000:]
    assert strict_json(out / "summary.json")["devices"] == 2
    assert strict_json(cli_sweep["out"] / "summary.json")["devices"] == len(jax.devices())
    two, one = load_results(out), load_results(cli_sweep["out"])
    assert set(two) == set(one) and any(k.startswith("robust/") for k in one)
    robust = [k for k in one if k.startswith("robust/")]
    robust_floats = [k for k in robust if one[k].dtype.kind == "f"]
    robust_steps = [k for k in robust if k.endswith(("n_steps", "n_rejected"))]
    first4 = slice(0, 4)
    assert_same_results(two, one, [k for k in one if k not in robust], rows_a=first4)  # adaptive: to rounding
    assert_same_results(two, one, robust_floats, rows_a=first4, rtol=1e-5)  # robust: to about its tolerance
    assert_same_results(two, one, [k for k in robust if k not in robust_floats + robust_steps], rows_a=first4)
    for k in robust_steps:
        a, b = two[k][first4].astype(int), one[k].astype(int)
        assert np.all(np.abs(a - b) <= 0.02 * b + 2), (k, a, b)


@pytest.mark.parametrize("value", ["0", "two", "-1"])
def test_cli_bad_cpu_device_count_names_the_variable(monkeypatch, value):
    monkeypatch.setenv("HYRISO_CPU_DEVICES", value)
    monkeypatch.delenv("XLA_FLAGS", raising=False)
    with pytest.raises(SystemExit, match="HYRISO_CPU_DEVICES: expected a whole number of devices >= 1"):
        hyriso_jax.cli._cpu_devices_per_core()

def test_cli_sweep_end_to_end(cli_sweep):
    assert cli_sweep["rc"] == 0, cli_sweep["stderr"]
    out = cli_sweep["out"]
    for f in ("manifest.json", "summary.json", "report.md", "timing.json", "ecdf_rms_error.png", "error_vs_parameters.png"):
        assert (out / f).is_file(), f
    man = json.loads((out / "manifest.json").read_text())
    assert (man["samples"], man["chunk"], man["seed"]) == (CLI_SAMPLES, 4, 3)  # CLI overrides, config seed
    assert man["controllers"] == ["adaptive", "robust"]
    np.testing.assert_array_equal(load_results(out)["index"], np.arange(CLI_SAMPLES))
    for c in ("adaptive", "robust"):
        assert re.search(rf"(?m)^{c}: failure rate", cli_sweep["stdout"])
    assert f"({CLI_SAMPLES} samples" in cli_sweep["stdout"]


def test_summary_json_contents(cli_sweep):
    out = cli_sweep["out"]
    s = strict_json(out / "summary.json")
    r = load_results(out)
    assert s["n_samples"] == CLI_SAMPLES
    assert isinstance(s["wall_s"], float) and s["wall_s"] > 0
    assert s["wall_s"] == pytest.approx(json.loads((out / "timing.json").read_text())["wall_s"])
    assert set(s["controllers"]) == {"adaptive", "robust"}
    ok_any_failed = np.zeros(CLI_SAMPLES, bool)
    ok = {}
    for c, e in s["controllers"].items():
        status = r[f"{c}/status"]
        ok[c] = status == 0
        ok_any_failed |= ~ok[c]
        assert e["n_failed"] == int((~ok[c]).sum())
        assert e["failure_rate"] == pytest.approx((~ok[c]).mean())
        assert 0.0 <= e["collision_rate"] <= 1.0
        assert e["collision_rate"] == pytest.approx(r[f"{c}/collided"][ok[c]].mean())
        assert e["body_collision_rate"] == pytest.approx(r[f"{c}/body_collided"][ok[c]].mean())
        for m in ("rms_error", "final_error", "effort", "n_steps", "theta_error_norm"):
            assert set(e["metrics"][m]) == set(STAT_KEYS), (c, m)
            x = r[f"{c}/{m}"][ok[c]].astype(float)
            expect = dict(zip(STAT_KEYS, (np.mean(x), np.std(x), np.percentile(x, 5), np.percentile(x, 50),
                                          np.percentile(x, 95), np.max(x))))
            for k in STAT_KEYS:
                assert e["metrics"][m][k] == pytest.approx(expect[k], rel=1e-12, abs=1e-15), (c, m, k)
            st = e["metrics"][m]
            assert st["p5"] <= st["p50"] <= st["p95"] <= st["max"]
    assert s["n_failed"] == int(ok_any_failed.sum())
    # the two controllers differ on the same samples
    assert not np.allclose(r["adaptive/rms_error"], r["robust/rms_error"])
    # paired comparisons of the two controllers on the samples both solved
    both = ok["adaptive"] & ok["robust"]
    assert both.any()
    for m in ("rms_error", "rms_error_after_transient"):
        p = s["paired"][f"adaptive vs robust: {m}"]
        # paired over the samples both solved where the metric is defined (the after-transient one is
        # undefined, NaN, for this 0.5 s horizon, so its comparison has n = 0)
        both_m = both & np.isfinite(r[f"adaptive/{m}"]) & np.isfinite(r[f"robust/{m}"])
        xa, xb = r[f"adaptive/{m}"][both_m], r[f"robust/{m}"][both_m]
        assert p["n"] == int(both_m.sum())
        if both_m.any():
            assert p["fraction_a_better"] == pytest.approx(np.mean(xa < xb))
            assert p["median_difference_a_minus_b"] == pytest.approx(np.median(xa - xb), rel=1e-12, abs=1e-15)
        else:
            assert p["fraction_a_better"] == "nan" and p["median_difference_a_minus_b"] == "nan"
    assert s["paired"]["adaptive vs robust: rms_error"]["n"] == int(both.sum())
    assert len(s["paired"]) == 2


def test_report_embeds_both_plots(cli_sweep):
    out = cli_sweep["out"]
    report = (out / "report.md").read_text()
    images = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", report)
    assert set(images) == {"ecdf_rms_error.png", "error_vs_parameters.png"}
    for img in images:
        assert (out / img).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", img
    assert re.search(r"(?m)^\| adaptive \|", report) and re.search(r"(?m)^\| robust \|", report)
    assert "adaptive vs robust: rms_error" in report
    assert f"{CLI_SAMPLES} samples" in report


def test_cli_rerun_resumes_without_recomputing(cli_sweep, monkeypatch):
    assert cli_sweep["rc"] == 0
    out = cli_sweep["out"]
    before = chunk_state(out)
    summary_before = without_wall(strict_json(out / "summary.json"))

    def no_compute(*args, **kwargs):
        raise AssertionError("a complete sweep computed a chunk again")

    monkeypatch.setattr(hyriso_jax.sweep, "batch_metrics", no_compute)
    monkeypatch.setenv("HYRISO_CACHE_DIR", "off")
    rc, _, stderr = _cli(cli_sweep["argv"])
    assert rc == 0, stderr
    assert chunk_state(out) == before
    assert without_wall(strict_json(out / "summary.json")) == summary_before


def test_cli_refuses_a_different_seed_in_the_same_folder(cli_sweep, monkeypatch):
    out = cli_sweep["out"]
    before = chunk_state(out)
    monkeypatch.setenv("HYRISO_CACHE_DIR", "off")
    rc, _, stderr = _cli(cli_sweep["argv"] + ["--seed", "4"])
    assert rc == 2
    assert "different sweep" in stderr and str(out) in stderr
    assert chunk_state(out) == before


@pytest.mark.parametrize("bad", [
    ("lognormal-sigma", '[uncertainty]\nparams = { m1 = { dist = "lognormal", sigma = -0.1 } }\n', ("m1", "sigma")),
    ("unknown-key", '[uncertainty]\ndefault = { dist = "uniform_rel", rel = 0.2 }\nbogus = 1\n', ("bogus",)),
    ("not-toml", '[uncertainty\n', ("TOML",)),
    ("layout", '[uncertainty]\ndefault = { dist = "uniform_rel", rel = 0.2 }\n',
     ("layout", "'auto', 'vmap', 'sequential'", "'rows'"), 'layout = "rows"\n'),
], ids=lambda b: b[0])
def test_cli_malformed_sweep_exits_2_and_writes_nothing(tmp_path, monkeypatch, bad):
    _, tail, words, *head = bad
    p = tmp_path / "bad_sweep.toml"
    p.write_text(f'name = "bad"\nrun = "{CIRCLE_RUN}"\n{"".join(head)}\n[controllers.adaptive]\nkind = "adaptive"\ntheta0 = 0.05\n\n' + tail)
    out = tmp_path / "out"
    monkeypatch.setenv("HYRISO_CACHE_DIR", "off")
    rc, _, stderr = _cli(["sweep", str(p), "--out", str(out), "--samples", "4", "--chunk", "4", "--no-progress"])
    assert rc == 2
    assert str(p) in stderr
    for w in words:
        assert w in stderr
    assert not out.exists()
