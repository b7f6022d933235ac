"""``xla_flags``: the XLA_FLAGS entry that lets XLA:CPU compile small solver loops into one kernel."""

import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import pytest

from hyriso_jax.xla_flags import LOOP_KERNEL_OPTION, LOOP_KERNEL_THRESHOLD, enable_cpu_loop_kernels, with_cpu_loop_kernels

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
import jax, jax.numpy as jnp
from hyriso_jax.xla_flags import enable_cpu_loop_kernels
enable_cpu_loop_kernels()  # after importing jax, before the first computation
body = lambda c: (c[0] * 1.0001 + jnp.sin(c[0]), c[1] + 1)
f = jax.jit(lambda x, k: jax.lax.while_loop(lambda c: c[1] < k, body, (x, 0))[0])
print("xla_cpu_small_call" in f.lower(jnp.ones(4096), 5).compile().as_text())
"""


@pytest.mark.parametrize("flags, hoisted", [("", True), (f"--xla_backend_extra_options={LOOP_KERNEL_OPTION}=0", False)])
def test_flag_makes_xla_hoist_the_loop(flags, hoisted):
    """The loop (a 4096-element carry: above XLA's default byte threshold, within its kernel
    limits) is compiled as one hoisted call with the entry and as a plain while loop without it.
    This fails if XLA renames the option or drops the pass; then loop kernels silently stop."""
    env = {**os.environ, "XLA_FLAGS": flags, "JAX_PLATFORMS": "cpu"}
    out = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == str(hoisted)
