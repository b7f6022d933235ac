"""The program cache never serves an old program: an edited file of the package, a changed
version of a dependency or a changed setting makes a new one; and ``hyriso run`` (like
``reproduce`` and ``sweep``) starts warm from it without tracing, with the numbers of a traced run."""

import jax

jax.config.update("jax_enable_x64", True)

import json  # noqa: E402
import os  # noqa: E402
import shutil  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import textwrap  # noqa: E402
from pathlib import Path  # noqa: E402

import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import hyriso_jax.programs as programs  # noqa: E402
from hyriso_jax.programs import ProgramCache  # noqa: E402

PACKAGE = Path(programs.__file__).resolve().parent
CONFIGS = PACKAGE.parent / "configs" / "paper"
TRACES = []


@eqx.filter_jit
def scaled(x, k: int):
    TRACES.append(k)
    return {"y": x * k}


def files(d):
    return sorted(p.name for p in Path(d).glob("*.jaxexport"))


def test_a_changed_version_is_never_served_an_old_program(tmp_path, monkeypatch):
    """The versions are read from the installed distributions, and a program stored under other
    versions is traced anew (not read back)."""
    monkeypatch.setattr(programs, "version", lambda dist: "0.0.1-other" if dist == "jax" else "1")
    assert "jax=0.0.1-other" in programs._versions().splitlines()
    monkeypatch.undo()
    x = jnp.asarray([1.0, 2.0])
    TRACES.clear()
    ProgramCache(tmp_path)(scaled, x, 3)
    jax.clear_caches()
    ProgramCache(tmp_path)(scaled, x, 3)  # a new process stand-in: read back, no trace
    assert TRACES == [3] and len(files(tmp_path)) == 1
    line = next(ln for ln in programs._ENVIRONMENT.splitlines() if ln.startswith("jax="))
    monkeypatch.setattr(programs, "_ENVIRONMENT", programs._ENVIRONMENT.replace(line, "jax=0.0.1-other"))
    jax.clear_caches()
    out = ProgramCache(tmp_path)(scaled, x, 3)
    np.testing.assert_array_equal(out["y"], [3.0, 6.0])
    assert TRACES == [3, 3] and len(files(tmp_path)) == 2


def test_a_changed_setting_is_never_served_an_old_program(tmp_path):
    x = jnp.asarray([1.0, 2.0])
    TRACES.clear()
    ProgramCache(tmp_path)(scaled, x, 2)
    before = jax.config.jax_numpy_rank_promotion
    try:
        jax.config.update("jax_numpy_rank_promotion", "warn")
        jax.clear_caches()
        ProgramCache(tmp_path)(scaled, x, 2)
    finally:
        jax.config.update("jax_numpy_rank_promotion", before)
    assert TRACES == [2, 2] and len(files(tmp_path)) == 2


EDITED = textwrap.dedent("""
    import json, sys, jax, jax.numpy as jnp, equinox as eqx
    jax.config.update("jax_enable_x64", True)
    from hyriso_jax.programs import ProgramCache
    from hyriso_jax.references import Circle
    traces = []

    @eqx.filter_jit
    def at(ref, t):
        traces.append(1)
        return ref(t)

    cache = ProgramCache(sys.argv[1])
    args = (Circle(), jnp.asarray(0.0))
    stored = cache.path(at, args).exists()
    x = [float(v) for v in cache(at, *args)]
    print(json.dumps(dict(stored=stored, traces=len(traces), x=x)))
""")


def test_an_edited_package_file_is_never_served_an_old_program(tmp_path):
    """A copy of the package; a program stored, then ``references.py`` edited: the next process
    traces the new code (three processes: store, edit, read back)."""
    shutil.copytree(PACKAGE, tmp_path / "src" / "hyriso_jax", ignore=shutil.ignore_patterns("__pycache__", "configs"))
    (tmp_path / "script.py").write_text(EDITED)
    ref = tmp_path / "src" / "hyriso_jax" / "references.py"
    original = ref.read_text()
    assert original.count("return self.center + self.radii") == 1
    env = dict(os.environ, JAX_PLATFORMS="cpu", EQX_ON_ERROR="nan", PYTHONPATH=str(tmp_path / "src"))
    outs = []
    for text in (original, original.replace("return self.center + self.radii", "return 2.0 * self.center + self.radii"), None):
        if text is not None:
            ref.write_text(text)
        r = subprocess.run([sys.executable, str(tmp_path / "script.py"), str(tmp_path / "programs")], capture_output=True,
                           text=True, env=env)
        assert r.returncode == 0, r.stderr[-3000:]
        outs.append(json.loads(r.stdout.strip().splitlines()[-1]))
    # X_d(0) = center + [0, ry] = (-0.75, 3.5); edited: 2 center + [0, ry] = (-1.5, 6.0)
    assert outs == [dict(stored=False, traces=1, x=[-0.75, 3.5]), dict(stored=False, traces=1, x=[-1.5, 6.0]),
                    dict(stored=True, traces=0, x=[-1.5, 6.0])]
    assert len(files(tmp_path / "programs")) == 2


RUN = textwrap.dedent("""
    import json, sys
    import hyriso_jax.runner as runner  # (EQX_ON_ERROR=nan is in the environment, as the CLI would set it)
    traces = []
    simulate = runner.simulate

    def counted(*args):  # called only while the closed loop is traced
        traces.append(1)
        return simulate(*args)

    runner.simulate = counted
    from hyriso_jax.cli import main
    code = main(["run", sys.argv[1], "--out", sys.argv[2], "--horizon", "0.5"])
    print(json.dumps(dict(code=code, traces=len(traces))))
""")


@pytest.mark.slow
def test_hyriso_run_starts_warm_without_tracing_and_a_changed_setting_traces_anew(tmp_path):
    """``hyriso run`` in new processes on one cache folder: the first traces and keeps its programs,
    the second reads them (no trace) and writes the same numbers as a run without caches; the
    config with another rtol (a static setting) is traced anew."""
    (tmp_path / "run.py").write_text(RUN)
    config = CONFIGS / "circle_adaptive.toml"
    other = tmp_path / "circle_adaptive.toml"  # the same run with another solver tolerance
    shutil.copy(CONFIGS / "_circle.toml", tmp_path / "_circle.toml")
    other.write_text(config.read_text() + "\n[solver]\nrtol = 1e-7\n")
    base = dict(os.environ, EQX_ON_ERROR="nan")

    def run(cfg, out, cache):
        r = subprocess.run([sys.executable, str(tmp_path / "run.py"), str(cfg), str(tmp_path / out)], capture_output=True,
                           text=True, env=dict(base, HYRISO_CACHE_DIR=str(cache)))
        assert r.returncode == 0, r.stderr[-3000:]
        return json.loads(r.stdout.strip().splitlines()[-1])

    cache = tmp_path / "cache"
    assert run(config, "cold", cache) == dict(code=0, traces=1)
    assert run(config, "warm", cache) == dict(code=0, traces=0)
    assert run(config, "traced", "off") == dict(code=0, traces=1)

    def kept(kind):
        return [f for f in files(cache / "programs") if f.startswith(f"{kind}-")]

    # the solve and its metrics, and the whole-body clearance, one program each
    assert len(kept("simulate_with_metrics")) == 1 and len(kept("body_metrics")) == 1
    assert len(files(cache / "programs")) == 2
    for out in ("warm", "traced"):
        with np.load(tmp_path / "cold" / "trajectory.npz") as a, np.load(tmp_path / out / "trajectory.npz") as b:
            assert sorted(a) == sorted(b)
            for k in a:
                np.testing.assert_array_equal(a[k], b[k], err_msg=f"{out}: {k}")
    assert run(other, "other", cache) == dict(code=0, traces=1)
    # another solve program; the clearance's inputs have the same structure: its program is reused
    assert len(kept("simulate_with_metrics")) == 2 and len(kept("body_metrics")) == 1
