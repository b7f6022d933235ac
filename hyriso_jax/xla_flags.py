"""Process-level XLA settings for the entry points: one call, before JAX's first computation.

XLA:CPU runs a compiled while loop as a sequence of kernels ("thunks"), one per fusion, and pays
a dispatch of ~70 ns for each: one Tsit5 step of the closed loop at B = 1 is ~1 300 of them,
so a single trajectory is dispatch-bound.  XLA's ``SmallWhileLoopHoistingPass`` instead compiles
a small loop, nested loops included, into one kernel; a loop counts as small below a byte
threshold (per iteration, by XLA's cost analysis) that is too low for the solver loop by
default, and within XLA's own limits on the number and size of the kernels it would merge.
:func:`enable_cpu_loop_kernels` lifts the byte threshold, so those limits decide: the solve of
one trajectory (and of vmapped batches up to about 16 samples) becomes one kernel, while wide
vmapped batches exceed the limits and run as before.  Adaptive circle, 24 s, one process
per setting, 2026-12-18: one trajectory 0.13–0.30 s → 0.009–0.012 s (Tsit5), robust on
ESDIRK5 0.26 → 0.027 s, B = 16 0.49 → 0.15 s, B = 64 and 256 unchanged (see the README).

Like ``jax_enable_x64``, this is the caller's choice for its process, not an import side effect
of the library: the CLI, the experiments and the tests call it first.  It only adds an entry
to ``XLA_FLAGS`` (read when JAX initialises its backends, at the first computation), and only
the CPU backend reads the option: other backends skip ``xla_``-prefixed extra options.
"""

from __future__ import annotations

import os
import re
import warnings

LOOP_KERNEL_OPTION = "xla_cpu_small_while_loop_byte_threshold"
_EXTRA = "--xla_backend_extra_options="
# XLA's limits on kernel count and size decide, not the bytes a loop touches per iteration
LOOP_KERNEL_THRESHOLD = 1 << 30


def with_cpu_loop_kernels(flags: str, threshold: int = LOOP_KERNEL_THRESHOLD) -> str:
    """``flags`` (an ``XLA_FLAGS`` string) with ``LOOP_KERNEL_OPTION=threshold`` among its backend
    extra options.  A value already there is the user's choice and is kept (``=0`` turns loop
    kernels off).  The entry joins the last ``--xla_backend_extra_options`` (a comma-separated
    ``key=value`` list) if there is one, rather than adding a second such flag that could
    replace the user's list."""
    if not isinstance(threshold, int) or isinstance(threshold, bool) or threshold < 0:
        raise ValueError(f"threshold: expected a whole number of bytes >= 0, got {threshold!r}")
    if LOOP_KERNEL_OPTION in flags:
        return flags
    entry = f"{LOOP_KERNEL_OPTION}={int(threshold)}"
    found = list(re.finditer(r"--xla_backend_extra_options=(\S*)", flags))
    if not found:
        return f"{flags} {_EXTRA}{entry}".strip()
    last = found[-1]
    merged = f"{last.group(1)},{entry}" if last.group(1) else entry
    return flags[: last.start()] + _EXTRA + merged + flags[last.end():]


def enable_cpu_loop_kernels(threshold: int = LOOP_KERNEL_THRESHOLD) -> bool:
    """Let XLA:CPU compile small solver loops into single kernels (see the module docstring).

    Call it before JAX's first computation (importing jax and ``jax.config.update`` are fine):
    it sets ``os.environ["XLA_FLAGS"]``, which XLA reads when JAX initialises its backends.
    Returns True if the setting is in ``XLA_FLAGS`` for backends initialised from now on;
    False, with a warning, if this process's backends are already running without it.
    """
    before = os.environ.get("XLA_FLAGS", "")
    after = with_cpu_loop_kernels(before, threshold)  # validates threshold
    if after == before:
        return True
    if _backends_running():
        warnings.warn("enable_cpu_loop_kernels: JAX's backends are already initialised, so XLA_FLAGS is no longer "
                      "read; call it before the first JAX computation (right after importing jax)",
                      RuntimeWarning, stacklevel=2)
        return False
    os.environ["XLA_FLAGS"] = after
    return True


def _backends_running() -> bool:
    try:
        from jax._src import xla_bridge
    except ImportError:  # pragma: no cover - JAX moved it: assume not yet initialised
        return False
    running = getattr(xla_bridge, "backends_are_initialized", None)
    return bool(running()) if running is not None else False
