"""Gain tuning (hyriso_jax.tune, ``hyriso tune``): gradients against central differences, the
reparameterisation, a short tuning run that lowers the loss, resumption with an identical
history, best_gains.toml round trips (``hyriso run``, ``hyriso sweep``), config errors, no retrace.

Every test uses ONE small problem (the paper circle over 1 s, 2 sampled plants, tight solver
tolerances so that finite differences resolve the gradient to 1e-4), so the gradient compiles
once for the module.
"""

import jax

jax.config.update("jax_enable_x64", True)

import dataclasses  # noqa: E402
import json  # noqa: E402
import logging  # noqa: E402
import math  # noqa: E402
import os  # noqa: E402
import re  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from hyriso_jax import cli  # noqa: E402
from hyriso_jax import objective as O  # noqa: E402
from hyriso_jax import tune as T  # noqa: E402
from hyriso_jax.config import ConfigError, gains_toml, load_run, load_sweep, load_tune  # noqa: E402

PAPER = Path(__file__).resolve().parents[1] / "configs" / "paper"

RUN = f"""base = "{PAPER / 'circle_adaptive.toml'}"
name = "slow_circle"
horizon = 1.0
[controller]
kind = "adaptive"
lam = 3.0
ks = 1.0
gamma = 2.75
theta0 = 0.05
[solver]
rtol = 1e-10
atol = 1e-12
n_save = 201
"""

TUNE = """name = "small"
run = "run.toml"
samples = 2
seed = 0
eval_samples = 4
eval_seed = 7
[gains]
lam = { shape = "scalar", low = 1.0, high = 60.0 }
ks = { shape = "diagonal" }
gamma = { shape = "scalar", low = 0.1, high = 20.0 }
[objective]
w_error = 1.0
w_effort = 1e-5
[optimizer]
steps = 6
learning_rate = 0.3
schedule = "constant"
checkpoint_every = 2
[solver]
max_steps = 8192
checkpoints = 8192
[uncertainty]
default = { dist = "uniform_rel", rel = 0.2 }
"""


@pytest.fixture(autouse=True)
def _no_persistent_cache(monkeypatch):
    monkeypatch.setenv("HYRISO_CACHE_DIR", "off")


def _write(folder: Path, tune_text: str = TUNE, run_text: str = RUN) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "run.toml").write_text(run_text)
    (folder / "tune.toml").write_text(tune_text)
    return folder / "tune.toml"


@pytest.fixture(scope="module")
def cfg(tmp_path_factory):
    return load_tune(_write(tmp_path_factory.mktemp("tunecfg")))


@pytest.fixture(scope="module")
def grad0(cfg):
    z0 = T.initial_z(cfg.problem.specs, cfg.problem.nominal)
    (loss, (mean, per)), g = T.loss_and_grad(z0, cfg.problem, np.arange(cfg.samples))
    return z0, float(loss), mean, g


@pytest.fixture(scope="module")
def full_run(cfg, tmp_path_factory):
    out = tmp_path_factory.mktemp("tune_full")
    summary = T.run_tuning(cfg, out, progress=False, evaluate=True, write_gains=gains_toml)  # as `hyriso tune` does
    return out, summary


# ---------------------------------------------------------------------------------------------
# gradients and the reparameterisation
# ---------------------------------------------------------------------------------------------
def test_gradient_matches_central_differences(cfg, grad0):
    z0, loss0, _, g = grad0
    idx = np.arange(cfg.samples)
    h = 1e-4
    checked = 0
    for name in z0:
        flat = np.asarray(z0[name]).reshape(-1)
        for k in range(flat.size):
            def shifted(d):
                v = flat.copy()
                v[k] += d
                z = dict(z0, **{name: jnp.asarray(v.reshape(np.shape(z0[name])))})
                return float(T.batch_loss(z, cfg.problem, idx)[0])

            fd = (shifted(h) - shifted(-h)) / (2 * h)
            ad = float(np.asarray(g[name]).reshape(-1)[k])
            assert abs(ad) > 1e-7, f"{name}[{k}]: gradient too small to check ({ad})"
            assert abs(fd - ad) <= 1e-4 * abs(ad), f"{name}[{k}]: autodiff {ad} vs central differences {fd}"
            checked += 1
    assert checked == 1 + 4 + 1  # lam (scalar), ks (diagonal of 4), gamma (scalar)


def test_loss_and_grad_and_batch_loss_agree(cfg, grad0):
    z0, loss0, mean, _ = grad0
    loss, (mean2, per) = T.batch_loss(z0, cfg.problem, np.arange(cfg.samples))
    assert float(loss) == pytest.approx(loss0, rel=1e-12)
    # the mean of the per-sample totals is the loss, and it is made of its weighted terms
    assert float(np.mean(per["total"])) == pytest.approx(loss0, rel=1e-12)
    o = cfg.problem.objective
    recon = float(o.w_error) * float(mean["error"]) + float(o.w_effort) * float(mean["effort"]) + float(mean["failed"])
    assert recon == pytest.approx(loss0, rel=1e-12)
    assert np.all(np.asarray(per["status"]) == 0)


def test_batch_loss_lays_out_samples_as_the_sweeps_do(cfg):
    """On a CPU, below 128 samples, the value runs one sample after the other (the sweeps'
    "auto" rule), so a sample's terms do not depend on the batch around it, to the last bit."""
    if jax.default_backend() != "cpu":
        pytest.skip("the sequential layout is the CPU's")
    assert O.value_layout(cfg.problem, 4) == "sequential"
    assert O.value_layout(cfg.problem, 128) == "vmap"
    z0 = T.initial_z(cfg.problem.specs, cfg.problem.nominal)
    _, (_, wide) = T.batch_loss(z0, cfg.problem, np.arange(4), n_devices=1)
    _, (_, alone) = T.batch_loss(z0, cfg.problem, np.array([3]), n_devices=1)
    for k in ("total", "error", "effort"):
        assert np.asarray(wide[k])[3] == np.asarray(alone[k])[0], k


@pytest.mark.parametrize("low,high", [(0.0, math.inf), (0.5, math.inf), (1.0, 60.0)])
def test_reparameterisation_inverts_and_respects_bounds(low, high):
    g = T.GainSpec("lam", "scalar", low, high)
    for x in (low + 1e-3, low + 0.7, 5.0 if high > 5 else 0.9 * high):
        assert float(g.natural(g.unconstrained(x))) == pytest.approx(x, rel=1e-12)
    for z in (-40.0, 0.0, 40.0):
        v = float(g.natural(jnp.asarray(z)))
        assert np.isfinite(v) and low <= v <= high
    with pytest.raises(T.TuneError, match="not inside the bounds"):
        g.unconstrained(high if math.isfinite(high) else low)


def test_quadrature_costs_match_the_saved_trajectory(cfg):
    """∫‖e‖² and ∫‖p‖² integrated as ODE states agree with the trapezoidal rule on the run's
    save grid (an independent computation, from the same compiled run as `hyriso run`)."""
    from hyriso_jax.runner import RunConfig, execute

    sc = cfg.problem.nominal
    terms = T._nominal_terms(cfg.problem, T.initial_z(cfg.problem.specs, sc))
    traj = execute(RunConfig("nominal", sc, cfg.problem.solver, "test")).trajectory
    t, e, p = (np.asarray(a) for a in (traj.t, traj.e, traj.p))
    assert terms["error"] == pytest.approx(np.trapezoid(np.sum(e**2, 1), t), rel=2e-3)
    assert terms["effort"] == pytest.approx(np.trapezoid(np.sum(p**2, 1), t), rel=2e-3)


# ---------------------------------------------------------------------------------------------
# the tuning loop
# ---------------------------------------------------------------------------------------------
def test_short_tuning_lowers_the_loss_and_writes_everything(full_run):
    out, s = full_run
    hist = T.read_history(out / "history.csv")
    assert len(hist) == 6 and [r["step"] for r in hist] == list(range(6))
    assert s["best_loss"] < 0.8 * s["initial_loss"], (s["initial_loss"], s["best_loss"])
    for r in hist:
        assert all(np.isfinite(v) for v in r.values()), r
    assert 1.0 < s["best_gains"]["lam"] < 60.0 and s["best_gains"]["lam"] > 3.0  # it raised Λ from 3
    for f in ("best_gains.toml", "initial_gains.toml", "history.csv", "summary.json", "report.md", "loss.png",
              "before_after_ecdf.png", "checkpoint.npz"):
        assert (out / f).stat().st_size > 0, f
    ev = s["evaluation"]
    assert ev["eval_seed"] == 7 and ev["eval_samples"] == 4
    assert ev["tuned_loss"] < ev["initial_loss"]  # held-out samples improve too
    assert "Held-out evaluation" in (out / "report.md").read_text()
    assert json.loads((out / "summary.json").read_text())["best_step"] == s["best_step"]


def test_resume_gives_the_same_history(cfg, full_run, tmp_path):
    ref_out, _ = full_run
    out = tmp_path / "resumed"
    part = T.run_tuning(cfg, out, progress=False, evaluate=False, stop_after=3)  # killed after step 3
    assert part == {"complete": False, "step": 3}
    # the checkpoint of step 2 survives; step 3 was lost, as in a kill -9
    assert not (out / "history.csv").exists()
    T.run_tuning(cfg, out, progress=False, evaluate=False)
    assert T.read_history(out / "history.csv") == T.read_history(ref_out / "history.csv")
    # a checkpoint from another device count resumes with a warning (the numbers agree to rounding only)
    with np.load(out / "checkpoint.npz") as f:
        meta, state = json.loads(str(f["meta"])), f["state"]
    assert meta["devices"] == len(jax.devices())
    meta["devices"] = 7
    np.savez(out / "checkpoint.npz", meta=np.asarray(json.dumps(meta)), state=state)
    with pytest.warns(UserWarning, match=f"ran on 7 devices and these run on {len(jax.devices())}"):
        T.run_tuning(cfg, out, progress=False, evaluate=False)
    del meta["devices"]  # a checkpoint of an earlier version
    np.savez(out / "checkpoint.npz", meta=np.asarray(json.dumps(meta)), state=state)
    with pytest.warns(UserWarning, match="do not record their device count"):
        T.run_tuning(cfg, out, progress=False, evaluate=False)
    # the gain files are written only when asked for (write_gains; the CLI passes config.gains_toml)
    assert not (out / "best_gains.toml").exists() and not (out / "initial_gains.toml").exists()


_TWO_DEVICES = r"""
import json, logging, sys
import jax
jax.config.update("jax_num_cpu_devices", 2)
jax.config.update("jax_enable_x64", True)
jax.config.update("jax_log_compiles", True)
import numpy as np
from hyriso_jax import tune as T
from hyriso_jax.config import load_tune

compiled = []


class Count(logging.Handler):
    def emit(self, record):
        msg = record.getMessage()
        if msg.startswith("Finished XLA compilation of"):
            compiled.append(msg)


logging.getLogger("jax").addHandler(Count())
cfg = load_tune(sys.argv[1])
z0 = T.initial_z(cfg.problem.specs, cfg.problem.nominal)
idx = np.arange(cfg.samples)
out = {"devices": len(jax.devices())}
for name, f in (("_loss_jit", T.batch_loss), ("_value_and_grad", T.loss_and_grad)):
    r0 = f(z0, cfg.problem, idx)
    loss0 = r0[0] if name == "_loss_jit" else r0[0][0]
    z1 = {k: v * (1.0 + 0.0 * loss0) for k, v in z0.items()}  # the same gains, computed from the call's output
    r1 = f(z1, cfg.problem, idx)
    loss1 = r1[0] if name == "_loss_jit" else r1[0][0]
    out[name] = {"z1_devices": len(z1["lam"].sharding.device_set), "same": float(loss0) == float(loss1),
                 "compiled": sum(name in m for m in compiled)}
print(json.dumps(out))
"""


def test_gains_computed_on_two_devices_reuse_the_program(tmp_path):
    """On two devices a call's outputs are replicated over both; gains computed from them (what
    an optimiser does between steps) reach the next call in that placement, which must not
    compile the program again."""
    # the loop-kernel flags as here, without a device count a user may have forced
    flags = re.sub(r"--xla_force_host_platform_device_count=\S+", "", os.environ.get("XLA_FLAGS", ""))
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]), XLA_FLAGS=flags)
    res = subprocess.run([sys.executable, "-c", _TWO_DEVICES, str(_write(tmp_path))], env=env,
                         capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr[-3000:]
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out["devices"] == 2
    for name in ("_loss_jit", "_value_and_grad"):  # batch_loss, loss_and_grad
        assert out[name]["z1_devices"] == 2  # the case this test is about
        assert out[name]["compiled"] == 1, f"{name} compiled again for gains placed on both devices"
        assert out[name]["same"]


def test_evaluation_programs_compile_during_the_training(cfg, tmp_path, monkeypatch):
    """run_tuning compiles the held-out evaluation's programs in a thread while it trains, and the
    evaluation then runs those same programs: nothing of the nominal terms, the held-out loss or
    the held-out sweep compiles after the training.  (5 held-out samples, a batch width no other
    test uses, so that this test's held-out loss and sweep programs are new to the process.)"""
    one = dataclasses.replace(cfg, eval_samples=5)
    names = ("jit(_nominal_terms_jit)", "jit(_loss_jit)", "jit(_batch_sharded)")
    compiled, marks = [], []

    class Count(logging.Handler):
        def emit(self, record):
            msg = record.getMessage()
            if msg.startswith("Finished XLA compilation of"):
                compiled.append(msg)

    finish = T._finish

    def finishing(ahead, **kw):
        finish(ahead, **kw)
        marks.append((ahead is not None, len(compiled)))  # the training and the compiles ahead are done

    monkeypatch.setattr(T, "_finish", finishing)
    handler, logger, was = Count(), logging.getLogger("jax"), jax.config.jax_log_compiles
    logger.addHandler(handler)
    jax.config.update("jax_log_compiles", True)
    try:
        s = T.run_tuning(one, tmp_path / "out", steps=1, progress=False)
    finally:
        jax.config.update("jax_log_compiles", was)
        logger.removeHandler(handler)
    assert s["evaluation"]["eval_samples"] == 5 and np.isfinite(s["evaluation"]["tuned_loss"])
    assert len(marks) == 1 and marks[0][0], "no compile thread ran"
    ahead, after = compiled[: marks[0][1]], compiled[marks[0][1]:]
    for name in names[1:]:
        assert any(name in m for m in ahead), f"{name} was not compiled during the training"
    assert not [m for m in after if any(n in m for n in names)], f"the evaluation compiled again: {after}"
    assert sum("jit(_value_and_grad)" in m for m in compiled) <= 1  # compiled ahead of the first step, not again


def test_changed_config_refused_in_the_same_folder(cfg, full_run):
    out, _ = full_run
    other = dataclasses.replace(cfg, samples=3)
    with pytest.raises(T.TuneError, match="different tuning job"):
        T.run_tuning(other, out, progress=False, evaluate=False)


def test_best_gains_round_trip_through_run_and_sweep(cfg, full_run, tmp_path):
    out, s = full_run
    rc = load_run(out / "best_gains.toml")  # what `hyriso run best_gains.toml` simulates
    c = rc.scenario.controller
    assert float(c.lam[0, 0]) == pytest.approx(s["best_gains"]["lam"], rel=1e-12)
    np.testing.assert_allclose(np.asarray(c.ks), s["best_gains"]["ks"], rtol=1e-12)
    assert float(c.gamma[0, 0]) == pytest.approx(s["best_gains"]["gamma"], rel=1e-12)
    assert float(rc.scenario.t1) == 1.0 and rc.solver.rtol == 1e-10
    # the loss terms the tuner reported for the nominal plant, recomputed from the file
    again = T.solve_costs(rc.scenario, cfg.problem.objective, rc.solver)
    for k, v in s["nominal_terms"].items():
        assert float(again[k]) == pytest.approx(v, rel=1e-9, abs=1e-15), k
    # ... and from the outputs of `hyriso run` (trapezoidal rule on the saved grid)
    assert cli.main(["run", str(out / "best_gains.toml"), "--out", str(tmp_path / "run")]) == 0
    tr = np.load(tmp_path / "run" / "trajectory.npz")
    e2 = np.sum(tr["e"] ** 2, 1)
    assert np.trapezoid(e2, tr["t"]) == pytest.approx(s["nominal_terms"]["error"], rel=2e-3)
    # `hyriso sweep best_gains.toml` sweeps the held-out samples with the tuned controller
    sw = load_sweep(out / "best_gains.toml")
    assert list(sw.controllers) == ["adaptive"] and sw.samples == 4 and sw.seed == 7
    assert float(sw.controllers["adaptive"].lam[0, 0]) == pytest.approx(s["best_gains"]["lam"], rel=1e-12)
    ev = json.loads((out / "evaluation" / "tuned" / "summary.json").read_text())
    assert ev["n_samples"] == 4
    # the evaluation's sweep is built in memory (tune.held_out_sweep): the same samples as the file's
    held = T.held_out_sweep(cfg, rc.scenario, "held")
    assert (held.samples, held.seed, held.chunk) == (sw.samples, sw.seed, sw.chunk)
    assert len(held.controllers) == 1 and next(iter(held.controllers.values())) is rc.scenario.controller
    assert bool(eqx.tree_equal(held.model, sw.model)) and held.run.solver == cfg.problem.solver


def test_no_retrace_when_gains_seed_or_plant_values_change(cfg, grad0, monkeypatch):
    traced = {"n": 0}
    original = O._sample_terms  # the per-sample costs live in hyriso_jax.objective (re-exported by tune)

    def counting(*a, **k):
        traced["n"] += 1
        return original(*a, **k)

    monkeypatch.setattr(O, "_sample_terms", counting)
    z0 = grad0[0]
    z1 = {k: v + 0.1 for k, v in z0.items()}
    p2 = dataclasses.replace(cfg.problem, seed=jnp.asarray(99, jnp.uint32))
    p2 = eqx.tree_at(lambda p: (p.nominal.q0, p.objective.w_effort), p2,
                     (p2.nominal.q0 + 0.01, p2.objective.w_effort * 2))
    jax.block_until_ready(T.loss_and_grad(z1, p2, np.array([5, 9])))
    assert traced["n"] == 0, "loss_and_grad retraced for new numeric values"


# ---------------------------------------------------------------------------------------------
# config errors (before any compute)
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "edit,match",
    [
        (("lam = { shape", "lamda = { shape"), r"gains: unknown gain 'lamda'"),
        (('ks = { shape = "diagonal" }', 'ks = { shape = "full" }'), r"gains.ks.shape: unknown 'full'"),
        (('ks = { shape = "diagonal" }', 'rho = { shape = "scalar" }'), r"gains.rho: the AdaptiveController has no rho"),
        (("low = 1.0, high = 60.0", "low = 5.0, high = 60.0"), r"gains.lam: initial value .* not inside the bounds"),
        (("low = 0.1, high = 20.0", "low = 2.0, high = 1.0"), r"gains.gamma: need low < high"),
        (('schedule = "constant"', 'schedule = "linear"'), r"optimizer.schedule: unknown 'linear'"),
        (("learning_rate = 0.3", "learning_rate = -1"), r"optimizer.learning_rate: expected a number > 0"),
        (("w_effort = 1e-5", "w_effort = -1"), r"objective.w_effort: expected a finite number >= 0"),
        (("checkpoints = 8192", "checkpoints = 9000"), r"solver.checkpoints: must be in \[1, max_steps"),
        (("[objective]", "[objective]\nweight = 2"), r"objective: unknown key"),
        (('ks = { shape = "diagonal" }', 'obstacle_weight = { shape = "scalar" }'), r"gains.obstacle_weight: the scenario has no such subtask"),
    ],
)
def test_bad_tuning_configs_name_the_field(tmp_path, edit, match):
    old, new = edit
    assert old in TUNE
    with pytest.raises(ConfigError, match=match):
        load_tune(_write(tmp_path, TUNE.replace(old, new)))


def test_cli_refuses_a_bad_config_before_writing(tmp_path, capsys):
    path = _write(tmp_path, TUNE.replace("lam = { shape", "lamda = { shape"))
    assert cli.main(["tune", str(path), "--out", str(tmp_path / "out")]) == 2
    assert "unknown gain 'lamda'" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_summary_flags_no_suspect_gradient_on_a_sane_problem(full_run):
    _, s = full_run
    assert np.isfinite(s["max_grad_norm"]) and s["max_grad_norm"] < T.GRAD_NORM_WARNING
    assert s["gradient_suspect"] is False
