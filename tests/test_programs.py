"""The on-disk cache of traced programs (``hyriso_jax.programs``), on small functions.

A batch of the closed loop through the cache is checked against the jit path in test_batch.py.
"""

import jax

jax.config.update("jax_enable_x64", True)

import json  # noqa: E402
import os  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import textwrap  # noqa: E402
import warnings  # noqa: E402

import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from hyriso_jax.programs import ProgramCache, program_key  # noqa: E402

TRACES = []  # labels of the traces of `affine` (a Python side effect runs only while tracing)


class Affine(eqx.Module):
    a: jax.Array
    label: str = eqx.field(static=True)


@eqx.filter_jit
def affine(m: Affine, x, k: int):
    TRACES.append(m.label)
    return {"y": m.a * x + k, "n": jnp.asarray(len(m.label))}


def files(d):
    return sorted(p.name for p in d.glob("*.jaxexport"))


def test_a_new_cache_object_runs_the_stored_program_without_tracing(tmp_path):
    m, x = Affine(jnp.asarray([1.0, 2.0, 3.0]), "p"), jnp.asarray([0.5, -1.0, 2.0])
    out = ProgramCache(tmp_path)(affine, m, x, 2)
    np.testing.assert_array_equal(out["y"], np.array([2.5, 0.0, 8.0]))
    assert int(out["n"]) == 1 and len(files(tmp_path)) == 1
    # a new object on the same folder stands for a new process: new numbers, the same program
    # (JAX's in-memory caches cleared, so that a program not read from the file would be traced)
    jax.clear_caches()
    TRACES.clear()
    cache = ProgramCache(tmp_path)
    out = cache(affine, Affine(jnp.asarray([-1.0, 0.0, 4.0]), "p"), jnp.asarray([2.0, 3.0, 0.25]), 2)
    np.testing.assert_array_equal(out["y"], np.array([0.0, 2.0, 3.0]))
    assert TRACES == [] and len(files(tmp_path)) == 1
    # anything the trace depends on makes a new program: a static int, a static field, a shape, a dtype
    cache(affine, m, x, 3)
    cache(affine, Affine(m.a, "q"), x, 2)
    cache(affine, Affine(jnp.ones(4), "p"), jnp.ones(4), 2)
    out = cache(affine, Affine(m.a.astype(jnp.float32), "p"), x.astype(jnp.float32), 2)
    assert out["y"].dtype == jnp.float32
    assert len(files(tmp_path)) == 5 and TRACES == ["p", "q", "p", "p"]


def test_inputs_without_a_faithful_repr_are_not_cached(tmp_path):
    apply = eqx.filter_jit(lambda f, x: f(x))
    args = (lambda v: v + 1.0, jnp.arange(3.0))
    assert program_key(apply, args) is None
    np.testing.assert_array_equal(ProgramCache(tmp_path)(apply, *args), [1.0, 2.0, 3.0])
    assert files(tmp_path) == []


class Scaled(eqx.Module):
    a: jax.Array

    def f(self, x):
        return self.a * x


class StaticArray(eqx.Module):
    w: np.ndarray = eqx.field(static=True)


@pytest.mark.filterwarnings("ignore:A JAX array is being set as static")
def test_calls_the_key_cannot_describe_are_not_cached():
    """Closures, bound methods and static array fields (whose repr abbreviates the values)."""
    k = 2.0
    closure = eqx.filter_jit(lambda x: x + k)
    assert program_key(closure, (jnp.ones(2),)) is None
    assert program_key(eqx.filter_jit(Scaled(jnp.ones(2)).f), (jnp.ones(2),)) is None
    ident = eqx.filter_jit(lambda m, x: x)
    assert program_key(ident, (StaticArray(np.array([1.0, 2.0])), jnp.ones(2))) is None
    assert program_key(ident, ((1.0, "a"), jnp.ones(2))) is not None


def test_the_key_holds_jax_settings_and_the_package_source():
    import hashlib
    from pathlib import Path

    import hyriso_jax.programs as programs

    args = (Affine(jnp.ones(2), "p"), jnp.ones(2), 1)
    key = program_key(affine, args)
    before = jax.config.jax_default_matmul_precision
    try:
        jax.config.update("jax_default_matmul_precision", "highest")
        assert program_key(affine, args) != key
    finally:
        jax.config.update("jax_default_matmul_precision", before)
    assert program_key(affine, args) == key
    root = Path(programs.__file__).resolve().parent
    src = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        src.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes())
    assert f"hyriso_jax={src.hexdigest()}" in programs._ENVIRONMENT


def test_an_entry_that_cannot_be_written_costs_a_warning(tmp_path):
    (tmp_path / "file").write_text("")
    m, x = Affine(jnp.asarray([1.0, 2.0]), "p"), jnp.asarray([3.0, 4.0])
    with pytest.warns(RuntimeWarning, match="cannot write .*not kept"):
        out = ProgramCache(tmp_path / "file" / "programs")(affine, m, x, 0)
    np.testing.assert_array_equal(out["y"], [3.0, 8.0])


@eqx.filter_jit
def raises_while_tracing(x):
    raise ValueError("the function's own error")


def test_the_functions_own_errors_propagate(tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ValueError, match="the function's own error"):
            ProgramCache(tmp_path)(raises_while_tracing, jnp.ones(2))


def test_the_key_follows_the_source_of_the_function():
    """Defined in this file: its hash is in the key; without any source, no key."""
    ns = {}
    exec("import equinox as eqx\n@eqx.filter_jit\ndef g(x):\n    return x + 1\n", ns)  # no source to find
    assert program_key(ns["g"], (jnp.ones(2),)) is None
    key = program_key(affine, (Affine(jnp.ones(2), "p"), jnp.ones(2), 1))
    assert key is not None and key == program_key(affine, (Affine(jnp.zeros(2), "p"), jnp.zeros(2), 1))


def test_an_unreadable_entry_is_traced_again_and_replaced(tmp_path):
    m, x = Affine(jnp.asarray([1.0, 2.0]), "p"), jnp.asarray([3.0, 4.0])
    path = ProgramCache(tmp_path).path(affine, (m, x, 1))
    path.write_bytes(b"not a program")
    with pytest.warns(RuntimeWarning, match="cannot read .*tracing the program again"):
        out = ProgramCache(tmp_path)(affine, m, x, 1)
    np.testing.assert_array_equal(out["y"], [4.0, 9.0])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        np.testing.assert_array_equal(ProgramCache(tmp_path)(affine, m, x, 1)["y"], [4.0, 9.0])
    assert files(tmp_path) == [path.name]


@eqx.filter_jit
def with_host_callback(x):
    return jax.pure_callback(lambda v: np.asarray(v) * 2.0, jax.ShapeDtypeStruct(x.shape, x.dtype), x)


def test_a_program_that_cannot_be_exported_runs_traced_with_a_warning(tmp_path):
    with pytest.warns(RuntimeWarning, match="cannot export .*with_host_callback.*runs traced"):
        out = ProgramCache(tmp_path)(with_host_callback, jnp.arange(3.0))
    np.testing.assert_array_equal(out, [0.0, 2.0, 4.0])
    assert files(tmp_path) == []


USER_MODULE = textwrap.dedent("""
    import equinox as eqx, jax

    class Gain(eqx.Module):
        k: jax.Array

        def __call__(self, x):
            return self.k * x * FACTOR
""")

USER_SCRIPT = textwrap.dedent("""
    import sys, jax, jax.numpy as jnp, equinox as eqx
    sys.path.insert(0, sys.argv[1])
    from usermod import Gain
    from hyriso_jax.programs import ProgramCache

    @eqx.filter_jit
    def apply(g, x):
        return g(x)

    cache = ProgramCache(sys.argv[1])
    args = (Gain(jnp.asarray(2.0)), jnp.asarray([1.0, 3.0]))
    print(cache.path(apply, args).exists(), [float(v) for v in cache(apply, *args)])
""")


def test_editing_a_users_class_makes_a_new_program(tmp_path):
    """A class from outside the package among the inputs: its file is in the key, so an edited
    class is traced anew in the next process (three processes: store, edit, read back)."""
    (tmp_path / "script.py").write_text(USER_SCRIPT)
    outs = []
    for factor in (1.0, 100.0, 100.0):
        (tmp_path / "usermod.py").write_text(USER_MODULE.replace("FACTOR", repr(factor)))
        r = subprocess.run([sys.executable, str(tmp_path / "script.py"), str(tmp_path)], capture_output=True, text=True,
                           env=dict(os.environ, JAX_PLATFORMS="cpu", JAX_ENABLE_X64="1"))
        assert r.returncode == 0, r.stderr[-3000:]
        outs.append(r.stdout.strip().splitlines()[-1])
    assert outs == ["False [2.0, 6.0]", "False [200.0, 600.0]", "True [200.0, 600.0]"]
    assert len(files(tmp_path)) == 2


CHILD = textwrap.dedent("""
    import sys, jax, jax.numpy as jnp, numpy as np, equinox as eqx
    from jax.sharding import PartitionSpec as P
    from hyriso_jax.programs import ProgramCache
    assert len(jax.devices()) == 4, jax.devices()
    mesh = jax.make_mesh((4,), ("d",), axis_types=(jax.sharding.AxisType.Auto,))

    @eqx.filter_jit
    def f(x, w):
        return jax.shard_map(lambda xi, wi: jnp.sin(xi) * wi, mesh=mesh, in_specs=(P("d"), P()), out_specs=P("d"))(x, w)

    x, w = jnp.linspace(0.0, 1.0, 8), jnp.asarray(3.0)
    cache = ProgramCache(sys.argv[1])
    stored = cache.path(f, (x, w)).exists()
    out = cache(f, x, w)
    np.testing.assert_array_equal(np.asarray(out), np.asarray(f(x, w)))
    print(stored, len(out.sharding.device_set))
""")


def test_a_program_sharded_over_four_devices(tmp_path):
    """Exported in one process and run from the file in the next, on 4 forced CPU devices."""
    env = dict(os.environ, XLA_FLAGS=(os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=4"),
               JAX_PLATFORMS="cpu")
    child = tmp_path / "child.py"  # a file: the key holds a hash of the file defining the function
    child.write_text(CHILD)
    runs = [subprocess.run([sys.executable, str(child), str(tmp_path)], env=env, capture_output=True, text=True)
            for _ in range(2)]
    for r in runs:
        assert r.returncode == 0, r.stderr[-3000:]
    assert [r.stdout.split()[-2:] for r in runs] == [["False", "4"], ["True", "4"]]  # exported, then read
    assert len(files(tmp_path)) == 1


def test_the_cli_keeps_programs_in_its_cache_folder(monkeypatch, tmp_path):
    from hyriso_jax import cli

    monkeypatch.setenv("HYRISO_CACHE_DIR", "off")
    assert cli._program_cache() is None
    monkeypatch.setenv("HYRISO_CACHE_DIR", str(tmp_path))
    assert cli._program_cache().directory == tmp_path / "programs"


CHECKED = textwrap.dedent("""
    import json, sys, warnings, jax, jax.numpy as jnp, equinox as eqx
    from hyriso_jax.programs import ProgramCache, _error_mode, program_key

    @eqx.filter_jit
    def checked(x):
        return eqx.error_if(x, x < 0, "negative") * 2.0

    x = jnp.asarray([1.0, 2.0])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = ProgramCache(sys.argv[1])(checked, x)
    print(json.dumps(dict(mode=_error_mode(), key=program_key(checked, (x,)), out=[float(v) for v in out],
                          warnings=[str(w.message) for w in caught])))
""")


def test_the_error_mode_is_probed_and_keyed(tmp_path):
    """equinox's mode, found by tracing one check (public API): in ``nan`` mode a program with a
    run-time check is exported; in ``raise`` mode (host callbacks) it runs traced, with a
    warning that names EQX_ON_ERROR; the mode is in the key (one process per mode)."""
    script = tmp_path / "checked.py"  # a file: the key holds a hash of the file defining the function
    script.write_text(CHECKED)
    runs = {}
    for mode in ("nan", "raise"):
        r = subprocess.run([sys.executable, str(script), str(tmp_path / mode)], capture_output=True, text=True,
                           env=dict(os.environ, JAX_PLATFORMS="cpu", EQX_ON_ERROR=mode))
        assert r.returncode == 0, r.stderr[-3000:]
        runs[mode] = json.loads(r.stdout.strip().splitlines()[-1])
    nan, raise_ = runs["nan"], runs["raise"]
    assert not nan["mode"].startswith("callback") and raise_["mode"].startswith("callback:")
    assert nan["key"] != raise_["key"]
    assert nan["out"] == raise_["out"] == [2.0, 4.0]
    assert nan["warnings"] == [] and len(files(tmp_path / "nan")) == 1
    assert not (tmp_path / "raise").exists() or files(tmp_path / "raise") == []
    assert any("cannot export" in w and "EQX_ON_ERROR=nan" in w for w in raise_["warnings"]), raise_["warnings"]


@eqx.filter_jit
def with_weak_output(x):
    return x * 2, jnp.asarray(3.0) * x.sum().astype(jnp.int32)  # the second output weakly typed


def test_a_fresh_program_returns_what_a_warm_start_returns(tmp_path):
    """The process that exports a program runs it as the next process reads it back: the same
    output types, weak types included, so the keys of programs fed with its outputs (as
    ``execute``'s whole-body clearance is fed with the solve's) are the same in both."""
    x = jnp.asarray([1.0, 2.0])
    fresh = ProgramCache(tmp_path)(with_weak_output, x)
    jax.clear_caches()
    warm = ProgramCache(tmp_path)(with_weak_output, x)
    assert [str(jax.typeof(a)) for a in fresh] == [str(jax.typeof(a)) for a in warm]
    assert program_key(affine, (Affine(fresh[0], "p"), fresh[1], 2)) == program_key(affine, (Affine(warm[0], "p"), warm[1], 2))
    for a, b in zip(fresh, warm):
        np.testing.assert_array_equal(a, b)
