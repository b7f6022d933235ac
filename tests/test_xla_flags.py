"""``xla_flags``: each XLA:CPU setting of the library still has its effect on the installed JAX
(loop kernels: the XLA_FLAGS entry hoists a loop XLA's default does not; the compile option:
another kernel emitter; ``outside_loop_kernels``: the outer loop stays a while loop), the flag
string's edits, and the entry points' compile options (top level only, passed through to XLA)."""

import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hyriso_jax import xla_flags
from hyriso_jax.xla_flags import (
    LOOP_KERNEL_OPTION,
    LOOP_KERNEL_THRESHOLD,
    enable_cpu_loop_kernels,
    with_cpu_loop_kernels,
)

ENTRY = f"{LOOP_KERNEL_OPTION}={LOOP_KERNEL_THRESHOLD}"


@pytest.mark.parametrize(
    "flags, expected",
    [
        ("", f"--xla_backend_extra_options={ENTRY}"),
        ("--xla_force_host_platform_device_count=4", f"--xla_force_host_platform_device_count=4 --xla_backend_extra_options={ENTRY}"),
        # the entry joins the user's (last) --xla_backend_extra_options list
        ("--xla_backend_extra_options=a=1 --x=2", f"--xla_backend_extra_options=a=1,{ENTRY} --x=2"),
        ("--xla_backend_extra_options=a=1 --xla_backend_extra_options=b=2",
         f"--xla_backend_extra_options=a=1 --xla_backend_extra_options=b=2,{ENTRY}"),
        ("--xla_backend_extra_options=", f"--xla_backend_extra_options={ENTRY}"),
        # the user's own value wins (=0 turns loop kernels off)
        (f"--xla_backend_extra_options={LOOP_KERNEL_OPTION}=0", f"--xla_backend_extra_options={LOOP_KERNEL_OPTION}=0"),
    ],
)
def test_flag_string(flags, expected):
    assert with_cpu_loop_kernels(flags) == expected


@pytest.mark.parametrize("bad", [-1, 1.5, True, "100"])
def test_bad_threshold_named(bad):
    with pytest.raises(ValueError, match="threshold: expected a whole number of bytes >= 0"):
        with_cpu_loop_kernels("", bad)


def test_too_late_warns_and_leaves_flags(monkeypatch):
    jax.block_until_ready(jnp.ones(1) + 1)  # this process's backends are running
    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=1")
    with pytest.warns(RuntimeWarning, match="call it before the first JAX computation"):
        assert enable_cpu_loop_kernels() is False
    assert os.environ["XLA_FLAGS"] == "--xla_force_host_platform_device_count=1"
    monkeypatch.setenv("XLA_FLAGS", f"--xla_backend_extra_options={ENTRY}")
    assert enable_cpu_loop_kernels() is True  # already set: nothing to do, no warning


_PROBE = """
import sys, jax, jax.numpy as jnp
from hyriso_jax.xla_flags import enable_cpu_loop_kernels
if sys.argv[1] == "enable":
    enable_cpu_loop_kernels()  # after importing jax, before the first computation
body = lambda c: (c[0] * 1.0001 + jnp.sin(c[0]), c[1] + 1)
f = jax.jit(lambda x, k: jax.lax.while_loop(lambda c: c[1] < k, body, (x, 0))[0])
txt = f.lower(jnp.ones(4096), 5).compile().as_text()
entry = txt[txt.index("ENTRY"):]
entry = entry[: entry.index("\\n}")]
print("xla_cpu_small_call" in txt, " while(" in entry)
"""


@pytest.mark.parametrize(
    "flags, enable, hoisted",
    [
        ("", "enable", True),  # the library's setting
        ("", "-", False),  # XLA's default threshold: the loop is too large for it
        (f"--xla_backend_extra_options={LOOP_KERNEL_OPTION}=0", "enable", False),  # the user's =0 is kept
    ],
)
def test_flag_makes_xla_hoist_the_loop(flags, enable, hoisted):
    """The loop (a 4096-element carry: above XLA's default byte threshold, within its kernel
    limits) is compiled as one hoisted call (``xla_cpu_small_call``, no while loop left in the
    entry computation) with the entry, and as a plain while loop with XLA's default or ``=0``.
    This fails if XLA renames the option, drops the pass or hoists the loop by default; then
    ``enable_cpu_loop_kernels`` would silently do nothing (or nothing more than XLA)."""
    env = {**os.environ, "XLA_FLAGS": flags, "JAX_PLATFORMS": "cpu"}
    out = subprocess.run([sys.executable, "-c", _PROBE, enable], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == f"{hoisted} {not hoisted}"


@pytest.mark.parametrize("wrapped", [False, True])
def test_outside_loop_kernels_keeps_the_outer_loop_apart(wrapped):
    """``jax.lax.map`` over a function with a while loop in it: without the wrapper XLA hoists
    the map's own loop, the inner one included, into one kernel (no while loop left in the entry
    computation); with it the map's loop stays a while loop of the entry computation and only
    the inner loop becomes a kernel."""
    from hyriso_jax.xla_flags import outside_loop_kernels

    assert LOOP_KERNEL_OPTION in os.environ.get("XLA_FLAGS", ""), "conftest.py enables loop kernels for this process"
    def inner(x):
        return jax.lax.while_loop(lambda c: c[0] < 10, lambda c: (c[0] + 1, c[1] * 1.01 + jnp.sin(c[1])), (0, x))[1]

    f = jax.jit(lambda xs: jax.lax.map(lambda x: inner(outside_loop_kernels(x) if wrapped else x), xs))
    xs = jnp.linspace(0.0, 1.0, 5)
    txt = f.lower(xs).compile().as_text()
    entry = txt[txt.index("ENTRY"):]
    entry = entry[: entry.index("\n}")]
    assert (" while(" in entry) == wrapped
    assert "xla_cpu_small_call" in txt  # the inner loop is a kernel either way
    np.testing.assert_allclose(f(xs), jnp.stack([inner(x) for x in xs]), rtol=1e-15)


def test_cpu_compile_options_accepted():
    """On a CPU the entry points compile with ``CPU_COMPILER_OPTIONS``; this fails (the options
    come back empty, with a warning) if a jaxlib stops accepting them."""
    assert jax.default_backend() == "cpu" and "xla_cpu_use_fusion_emitters" not in os.environ.get("XLA_FLAGS", "")
    assert xla_flags.compiler_options() == {"xla_cpu_use_fusion_emitters": False}


def _kernel_modules(tmp_path, options):
    """The names of the LLVM modules XLA:CPU emits for a small program with two fusions (from
    XLA's dump, requested by compile option for this one program)."""
    x = jnp.ones((64, 64))
    jax.jit(lambda a: jnp.sin(a) * a + jnp.exp(a[::-1]).sum(0), compiler_options={**options, "xla_dump_to": str(tmp_path)}
            ).lower(x).compile()
    return sorted(p.name.split(".", 2)[-1] for p in tmp_path.glob("*.ir-no-opt.ll"))


def test_fusion_emitters_option_switches_the_kernel_emitter(tmp_path):
    """With ``CPU_COMPILER_OPTIONS`` XLA:CPU emits its fusions with the older elemental emitter
    (``*_elemental_kernel_module``); with its defaults, with the MLIR fusion emitters (none of
    those).  This fails if the installed XLA ignores the option or has made it its default, i.e.
    if the option has become a no-op."""
    tuned = _kernel_modules(tmp_path / "tuned", xla_flags.CPU_COMPILER_OPTIONS)
    default = _kernel_modules(tmp_path / "default", {})
    assert tuned and default, (tuned, default)
    assert all("elemental_kernel_module" in name for name in tuned), tuned
    assert not any("elemental_kernel_module" in name for name in default), default


def test_refused_option_warns_and_falls_back(monkeypatch):
    monkeypatch.setattr(xla_flags, "CPU_COMPILER_OPTIONS", {"xla_cpu_no_such_option": True})
    with pytest.warns(RuntimeWarning, match=r"refuses \{'xla_cpu_no_such_option': True\}.*XLA's defaults"):
        assert xla_flags.compiler_options.__wrapped__() == {}  # uncached: this process's answer stays


def test_user_flag_is_kept():
    """``--xla_cpu_use_fusion_emitters=…`` in XLA_FLAGS is the user's choice: no option is set."""
    env = {**os.environ, "XLA_FLAGS": "--xla_cpu_use_fusion_emitters=true", "JAX_PLATFORMS": "cpu"}
    code = "from hyriso_jax.xla_flags import compiler_options; print(compiler_options())"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "{}"


def test_entry_points_compile_with_the_options(monkeypatch):
    """The decorated entry points hand ``compiler_options()`` to XLA (an option XLA does not
    know makes the compile fail), chosen at the first call, not at import."""
    import hyriso_jax as hj
    from hyriso_jax import batch, objective, runner, tune

    for fn in (hj.simulate, batch._batch_sharded, runner._simulate_with_metrics, runner._body_metrics, objective._loss_jit,
               objective._value_and_grad, tune._nominal_terms_jit):
        assert isinstance(fn, xla_flags._FilterJit), fn
    monkeypatch.setattr(xla_flags, "compiler_options", lambda: {"xla_cpu_no_such_option": True})
    f = xla_flags.filter_jit(lambda x, n: x * n)
    with pytest.raises(Exception, match="xla_cpu_no_such_option"):
        f(jnp.ones(3), 2)
    monkeypatch.setattr(xla_flags, "compiler_options", lambda: {})
    g = xla_flags.filter_jit(lambda x, n: x * n)
    np_out = g(jnp.ones(3), 2)  # n is static (a Python int), as with equinox.filter_jit
    assert np_out.tolist() == [2.0, 2.0, 2.0]


def test_options_only_at_the_top_level(monkeypatch):
    """JAX refuses compile options on a nested jit: inside the user's jit (or vmap, grad) an
    entry point is a plain filter_jit, and the results agree.  Inputs that are tracers say so;
    inside a jit that closes over the inputs, JAX's own refusal does (the call is retried plain).
    An option XLA does not know, set for the top level only, shows which program each call got."""
    seen = []
    jax.jit(lambda x: seen.append(xla_flags._traced((x,), {})) or x)(1.0)
    assert seen == [True]
    assert not xla_flags._traced((jnp.ones(2), 3), {"k": np.ones(2)})
    f = xla_flags.filter_jit(lambda x: jnp.sin(x) * 2)
    x = jnp.linspace(0.0, 1.0, 5)
    top = f(x)
    nested = jax.jit(lambda y: f(y) + 0.0)(x)
    closed_over = jax.jit(lambda: f(x))()  # no tracer among the inputs
    vmapped = jax.vmap(f)(x)
    grad = jax.grad(lambda y: f(y).sum())(x)
    for out in (nested, closed_over, vmapped):
        np.testing.assert_allclose(np.asarray(out), np.asarray(top), rtol=1e-15)
    np.testing.assert_allclose(np.asarray(grad), 2 * np.cos(np.asarray(x)), rtol=1e-14)
    monkeypatch.setattr(xla_flags, "compiler_options", lambda: {"xla_cpu_no_such_option": True})
    g = xla_flags.filter_jit(lambda x: jnp.cos(x) * 3)
    np.testing.assert_allclose(np.asarray(jax.jit(lambda y: g(y))(x)), 3 * np.cos(np.asarray(x)), rtol=1e-15)
    np.testing.assert_allclose(np.asarray(jax.jit(lambda: g(x))()), 3 * np.cos(np.asarray(x)), rtol=1e-15)
    with pytest.raises(Exception, match="xla_cpu_no_such_option"):
        g(x)  # the top level does get the options
