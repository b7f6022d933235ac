"""XLA settings: the entry points' process setting (loop kernels) and the library's compile options.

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

The library's jit-compiled entry points (``simulate``, the batch, the tuner's loss; decorated
with :func:`filter_jit`) also compile with :func:`compiler_options`: on a CPU, XLA's older
kernel emitters instead of its MLIR "fusion emitters" (``xla_cpu_use_fusion_emitters=false``).
XLA:CPU emits each of a program's ~500 fusions separately, and the fusion emitters build an MLIR
context and pattern sets for each one, single-threaded.  Adaptive circle, 24 s, 2026-12-18, one
machine: XLA's compile of a batch of 64 took 8.2–8.6 s instead of 14.0–15.8 s (a new process per
setting, 3 rounds); the robust batch of 256 (ESDIRK5) 14.0 instead of 20.8 s (one process, one
after the other, XLA's defaults first); and the batch of
1024 ran in 4.9–5.8 s instead of 6.9–9.3 s (both programs in one process, alternating, either
compiled first), with the same step counts and per-sample metrics equal to 1e-12.  One
trajectory (a loop kernel) and the robust batch ran as fast either way.  Unlike an ``XLA_FLAGS``
entry, which a jaxlib that does not know it would reject by aborting the process, a compile option
is checked by compiling a trivial program once; if XLA refuses it, the library warns and compiles
with XLA's defaults.  ``--xla_cpu_use_fusion_emitters=…`` in your ``XLA_FLAGS`` is your choice and
is kept (the library then sets no option).
"""

from __future__ import annotations

import functools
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


FUSION_EMITTERS_OPTION = "xla_cpu_use_fusion_emitters"
# XLA:CPU debug options for the library's programs (see the module docstring)
CPU_COMPILER_OPTIONS = {FUSION_EMITTERS_OPTION: False}


@functools.cache
def compiler_options() -> dict:
    """The compile options of the library's entry points in this process: ``CPU_COMPILER_OPTIONS``
    on a CPU backend, unless ``XLA_FLAGS`` sets the option itself or XLA refuses it (a warning);
    ``{}`` on other backends.  Decided at the first call (it starts JAX's backends), then fixed,
    as the backends are."""
    import jax

    if jax.default_backend() != "cpu" or FUSION_EMITTERS_OPTION in os.environ.get("XLA_FLAGS", ""):
        return {}
    options = dict(CPU_COMPILER_OPTIONS)
    try:
        jax.jit(lambda x: x + 1, compiler_options=options).lower(0).compile()
    except Exception as exc:  # a jaxlib without the option: "No such compile option"
        warnings.warn(f"compiler_options: this jaxlib refuses {options} ({type(exc).__name__}: {exc}); the library "
                      "compiles with XLA's defaults", RuntimeWarning, stacklevel=2)
        return {}
    return options


class _FilterJit:
    """``equinox.filter_jit(fn, compiler_options=compiler_options())`` when called at the top
    level, built at the first such call, when the backend is known (importing the library starts
    no backend and compiles nothing).  Called inside a trace (the user's own ``jax.jit``,
    ``vmap`` or ``grad``), it is plain ``equinox.filter_jit(fn)``: JAX accepts compile options
    only on the outermost jit, whose own options then apply."""

    def __init__(self, fn):
        functools.update_wrapper(self, fn, updated=())
        self._jitted = {}

    def _jit(self):
        tuned = _top_level()
        if tuned not in self._jitted:
            import equinox as eqx

            options = compiler_options() if tuned else {}
            self._jitted[tuned] = eqx.filter_jit(self.__wrapped__, compiler_options=options or None)
        return self._jitted[tuned]

    def __call__(self, *args, **kwargs):
        return self._jit()(*args, **kwargs)

    def lower(self, *args, **kwargs):
        return self._jit().lower(*args, **kwargs)


def outside_loop_kernels(x):
    """``x``, passed through a sort of two copies of it: a loop whose body computes this is not
    compiled into one loop kernel (XLA:CPU does not hoist a loop that holds a sort), while the
    loops nested in it still can be.

    ``jax.lax.map`` over single trajectories would otherwise become one kernel with the solver
    loops of the sample, its sampling and its metrics in it, which LLVM optimises as one function
    on one thread: the robust batch of 16 (circle, 24 s, 2026-12-18) took 13.5 s of XLA compile
    that way and 8.1–9.0 s with the sort, and ran as fast (18–20 ms per sample).  On other
    backends the sort is one more tiny op."""
    import jax.numpy as jnp

    return jnp.sort(jnp.stack([x, x]))[0]


def _top_level() -> bool:
    """True outside every JAX transformation (no jit, vmap or grad is tracing)."""
    from jax._src import core

    clean = getattr(core, "trace_state_clean", None)  # private; a JAX without it: no options
    return bool(clean()) if clean is not None else False


def filter_jit(fn):
    """Decorator for the library's entry points: ``equinox.filter_jit`` with
    :func:`compiler_options`.  (Inside another jit, only the outermost program's options count.)"""
    return _FilterJit(fn)
