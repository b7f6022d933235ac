"""Tuning jobs end to end: a multi-scenario job lowers its loss and reports each scenario; a real
SIGKILL of a ``hyriso tune`` process resumes to the history of an uninterrupted run; every shipped
tuning config loads and takes one step (shortened to a fraction of a second and one plant).
"""

import jax

jax.config.update("jax_enable_x64", True)

import dataclasses  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import signal  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from hyriso_jax import tune as T  # noqa: E402
from hyriso_jax.builtin_robots import configs_dir  # noqa: E402
from hyriso_jax.config import ConfigError, load_tune  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "configs" / "paper"

# slow gains on the paper circle, so that a few steps have much to gain
SLOW = """
[controller]
kind = "adaptive"
lam = 3.0
ks = 1.0
gamma = 2.75
theta0 = 0.05
[solver]
rtol = 1e-8
atol = 1e-10
n_save = 101
"""

MULTI = """name = "multi"
run = "circle.toml"
samples = 2
eval_samples = 2
eval_seed = 5
weight = 1.0

[[scenarios]]
name = "disturbed"
run = "disturbed.toml"
samples = 2
weight = 0.5
objective = { w_effort = 2e-5 }

[gains]
lam = { shape = "scalar", low = 1.0, high = 60.0 }
gamma = { shape = "scalar", low = 0.1, high = 20.0 }
[objective]
w_error = 1.0
w_effort = 1e-5
[optimizer]
steps = 8
learning_rate = 0.3
schedule = "constant"
checkpoint_every = 2
[solver]
max_steps = 8192
[uncertainty]
default = { dist = "uniform_rel", rel = 0.2 }
"""


@pytest.fixture(autouse=True)
def _no_persistent_cache(monkeypatch):
    monkeypatch.setenv("HYRISO_CACHE_DIR", "off")


def _multi_files(folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "circle.toml").write_text(f'base = "{PAPER / "circle_adaptive.toml"}"\nname = "c"\nhorizon = 1.0\n' + SLOW)
    # the disturbed circle with the force from t = 0.3 s
    (folder / "disturbed.toml").write_text(f'base = "{PAPER / "circle_adaptive_disturbed.toml"}"\nname = "d"\n'
                                           'horizon = 1.0\n[disturbance]\nonset = 0.3\n' + SLOW)
    (folder / "tune.toml").write_text(MULTI)
    return folder / "tune.toml"


def test_multi_scenario_job_lowers_its_loss(tmp_path):
    cfg = load_tune(_multi_files(tmp_path / "cfg"))
    assert [t.name for t in cfg.tasks()] == ["circle", "disturbed"]
    assert cfg.scenarios[0].problem.nominal.disturbance is not None and cfg.problem.nominal.disturbance is None
    # the scenario's objective overrides the job's, key by key
    assert float(cfg.scenarios[0].problem.objective.w_effort) == 2e-5 and float(cfg.problem.objective.w_effort) == 1e-5
    z0 = T.initial_z(cfg.problem.specs, cfg.problem.nominal)
    loss, mean, per, g = T.job_loss_and_grad(z0, cfg, n_devices=1)
    # the job's loss is the weighted sum of its scenarios' losses, each the single-scenario loss
    singles = {t.name: float(T.batch_loss(z0, t.problem, np.arange(t.samples), n_devices=1)[0]) for t in cfg.tasks()}
    assert float(per["circle"]) == pytest.approx(singles["circle"], rel=1e-12)
    assert float(loss) == pytest.approx(singles["circle"] + 0.5 * singles["disturbed"], rel=1e-12)
    summary = T.run_tuning(cfg, tmp_path / "out", progress=False, evaluate=True)
    hist = T.read_history(tmp_path / "out" / "history.csv")
    assert {"loss_circle", "loss_disturbed"} <= set(hist[0])
    for r in hist:
        assert r["loss"] == pytest.approx(r["loss_circle"] + 0.5 * r["loss_disturbed"], rel=1e-12)
    assert summary["best_loss"] < 0.8 * summary["initial_loss"], (summary["initial_loss"], summary["best_loss"])
    ev = summary["scenarios"]["disturbed"]["evaluation"]
    assert ev["tuned_loss"] < ev["initial_loss"]
    assert (tmp_path / "out" / "scenarios" / "disturbed" / "evaluation" / "tuned" / "summary.json").exists()
    assert "## Scenario disturbed" in (tmp_path / "out" / "report.md").read_text()


def test_multi_scenario_config_errors(tmp_path):
    path = _multi_files(tmp_path)
    text = path.read_text()
    cases = [
        (text.replace('name = "disturbed"', 'name = "circle"'), r"scenarios\[0\]\.name: 'circle' must be a unique identifier"),
        (text.replace("weight = 0.5", "weight = -1.0"), r"scenarios\[0\]\.weight: expected a finite number > 0"),
        (text.replace("objective = { w_effort = 2e-5 }", "objective = { w_efort = 2e-5 }"), r"scenarios\[0\]\.objective"),
        (text.replace('run = "disturbed.toml"', 'run = "disturbed.toml"\nhorizon = nan'), r"scenarios\[0\]\.horizon"),
        (text.replace("[gains]", "[gains]\nobstacle_weight = { shape = \"scalar\" }"), r"obstacle_weight"),
    ]
    for new, match in cases:
        path.write_text(new)
        with pytest.raises(ConfigError, match=match):
            load_tune(path)


def _shortened(cfg, horizon=0.3):
    def short(p):
        p = eqx.tree_at(lambda q: q.nominal.t1, p, jnp.asarray(horizon, p.nominal.t1.dtype))
        return p

    scen = tuple(dataclasses.replace(t, problem=short(t.problem), samples=1) for t in cfg.scenarios)
    return dataclasses.replace(cfg, problem=short(cfg.problem), samples=1, scenarios=scen)


SHIPPED = sorted(p.stem for p in (configs_dir() / "tuning").glob("*.toml"))


@pytest.mark.parametrize("name", SHIPPED)
def test_every_shipped_tuning_config_loads_and_takes_a_step(name, tmp_path):
    cfg = _shortened(load_tune(f"tuning/{name}"))
    summary = T.run_tuning(cfg, tmp_path, steps=1, progress=False, evaluate=False)
    hist = T.read_history(tmp_path / "history.csv")
    assert len(hist) == 1 and np.isfinite(hist[0]["loss"]) and np.isfinite(hist[0]["grad_norm"])
    assert hist[0]["grad_norm"] > 0
    assert summary["steps"] == 1 and (tmp_path / "checkpoint.npz").exists()


def _tune_files(tmp: Path) -> Path:
    (tmp / "circle.toml").write_text(f'base = "{PAPER / "circle_adaptive.toml"}"\nname = "c"\nhorizon = 0.5\n' + SLOW)
    single = MULTI.split("[[scenarios]]")[0] + "[gains]" + MULTI.split("[gains]")[1]
    (tmp / "tune.toml").write_text(single.replace('name = "multi"', 'name = "killed"').replace("steps = 8", "steps = 10"))
    return tmp / "tune.toml"


def test_sigkill_and_resume_gives_the_same_history(tmp_path):
    cfg = _tune_files(tmp_path)
    env = dict(os.environ, HYRISO_CACHE_DIR=str(tmp_path / "cache"), PYTHONPATH=str(ROOT))
    cmd = lambda out: [sys.executable, "-m", "hyriso_jax.cli", "tune", str(cfg), "--out", str(out),  # noqa: E731
                       "--no-eval", "--no-progress"]
    a, b = tmp_path / "A", tmp_path / "B"
    ref = subprocess.run(cmd(a), env=env, capture_output=True, text=True, timeout=900)
    assert ref.returncode == 0, ref.stderr[-2000:]
    # kill B once its first checkpoint (after step 2) is written, before the job ends
    proc = subprocess.Popen(cmd(b), env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t0 = time.monotonic()
    while proc.poll() is None and not (b / "checkpoint.npz").exists() and time.monotonic() - t0 < 600:
        time.sleep(0.005)
    killed = proc.poll() is None
    if killed:
        os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert killed and proc.returncode == -signal.SIGKILL, "the job ended before it could be killed"
    assert not (b / "summary.json").exists()
    res = subprocess.run(cmd(b), env=env, capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr[-2000:]
    ha, hb = T.read_history(a / "history.csv"), T.read_history(b / "history.csv")
    assert len(ha) == 10 and ha == hb  # every loss, term, gradient norm and gain, to the last bit
    # `hyriso tune` makes each core a device, as `hyriso sweep` does, and records the count it ran on
    if "xla_force_host_platform_device_count" not in os.environ.get("XLA_FLAGS", ""):
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
        assert json.loads((b / "summary.json").read_text())["devices"] == int(os.environ.get("HYRISO_CPU_DEVICES") or cores)
